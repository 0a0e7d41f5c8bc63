"""Non-ideal links (jitter, loss): the draw formula, the ideal path bitwise, both engines against an
independent per-agent loop (tests/reference_links.py), error floor, and bad ``[links]`` values."""

import numpy as np
import pytest
from reference_links import reference_links

import delaysync as ds
from delaysync.errors import DelaysyncError, ScenarioError
from delaysync.io.scenario import parse_scenario, read_scenario_text
from delaysync.simulation.links import Links, draws_array, link_draws, link_keys, mix64

M64 = (1 << 64) - 1


def splitmix64_next(state):
    """Vigna's splitmix64.c, written out: state += golden gamma; return the mixed state."""
    state = (state + 0x9E3779B97F4A7C15) & M64
    z = state
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return state, z ^ (z >> 31)


def test_mix_is_splitmix64():
    # the published first outputs of splitmix64 seeded with 1234567
    _, first = splitmix64_next(1234567)
    assert first == 6457827717110365317
    assert mix64(1234567 + 0x9E3779B97F4A7C15) == first


@pytest.mark.parametrize("links", [Links((1, 4), None, 0.2, 9), Links((0, 2), (0, 2, 1), 0.5, 3)])
def test_link_draws_follow_the_documented_formula(links):
    for link, ch in ((0, 0), (5, 1), (123456, 0)):
        key = mix64(mix64(links.seed ^ 0x9E3779B97F4A7C15) ^ (2 * link + ch))
        state = key
        for s in range(50):
            state, h = splitmix64_next(state)  # the (s+1)-th output of splitmix64 seeded with key
            delta, lost = link_draws(links, link, ch, s)
            assert lost == ((h >> 32) / 2**32 < links.loss)
            if links.pattern is None:
                assert delta == links.lo + (((h & 0xFFFFFFFF) * (links.hi - links.lo + 1)) >> 32)
            else:
                assert delta == links.pattern[s % len(links.pattern)]


def test_vectorised_draws_match_and_have_the_stated_law():
    links = Links((0, 3), None, 0.1, 4)
    idx = np.arange(2000)
    keys = link_keys(links.seed, idx)
    s = np.full(idx.size, 17)
    d, lost = draws_array(links, keys[:, 1], s)
    assert [(int(a), bool(b)) for a, b in zip(d[:50], lost[:50])] == [link_draws(links, i, 1, 17) for i in range(50)]
    assert abs(lost.mean() - 0.1) < 0.03
    assert set(d.tolist()) == {0, 1, 2, 3} and abs(d.mean() - 1.5) < 0.1


def _case3(steps=200):
    sc = ds.load_scenario("paper-ex1-case3")
    p = sc.design()
    x0 = {lab: np.random.default_rng(7).standard_normal(3) * (1 + i % 3) for i, lab in enumerate(sc.tree.labels)}
    return sc, p, x0, steps


def _engines():
    from delaysync.simulation.engines import compiled_available

    return ["numpy"] + (["compiled"] if compiled_available() else [])


@pytest.mark.parametrize("engine", _engines())
@pytest.mark.parametrize("table", [{"jitter": [0, 0], "loss": 0.0, "seed": 5}, {"jitter_pattern": [0, 0]}, {}])
def test_zero_jitter_and_loss_is_bitwise_the_ideal_run(engine, table):
    sc, p, x0, T = _case3()
    kw = dict(initial=x0, record="all", record_errors=True, engine=engine)
    a = ds.simulate(sc.tree, p, sc.exosystem, T, **kw)
    b = ds.simulate(sc.tree, p, sc.exosystem, T, links=table, **kw)
    for f in ("errors", "max_error", "errors_final", "states", "outputs"):
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f
    assert b.summary()["error_floor"] == pytest.approx(np.nanmax(a.max_error[-(-3 * T // 4) :]))


def _check_against_reference(sc, p, x0, T, table, engine, history="zero"):
    links = Links.from_table(table)
    res = ds.simulate(
        sc.tree, p, sc.exosystem, T, initial=x0, record="all", engine=engine, links=table, history=history
    )
    xs, _ = reference_links(
        sc.tree, links, sc.agent.A, sc.agent.B, sc.agent.C, p.K, p.H, sc.exosystem.x0,
        [x0[lab] for lab in sc.tree.labels], T, history,
    )  # fmt: skip
    want = np.array([[xs[i][k] for i in range(sc.tree.n_agents)] for k in range(T + 1)])
    scale = max(1.0, float(np.abs(want).max()))
    assert np.abs(res.states - want).max() <= 1e-12 * scale
    return res


@pytest.mark.parametrize("engine", _engines())
def test_deterministic_pattern_matches_the_independent_loop(engine):
    sc, p, x0, T = _case3(150)
    _check_against_reference(sc, p, x0, T, {"jitter_pattern": [0, 2, 1]}, engine)


@pytest.mark.parametrize("engine", _engines())
@pytest.mark.parametrize("history", ["zero", "initial"])
def test_random_jitter_and_loss_match_the_independent_loop(engine, history):
    sc, p, x0, T = _case3(150)
    res = _check_against_reference(sc, p, x0, T, {"jitter": [1, 3], "loss": 0.3, "seed": 11}, engine, history)
    assert not res.synchronized and "error floor" in res.message


@pytest.mark.parametrize("engine", _engines())
@pytest.mark.parametrize("table", [{"jitter": [0, 1], "loss": 0.9, "seed": 2}, {"loss": 0.5, "seed": 8}])
def test_a_long_loss_burst_keeps_the_last_accepted_sample(engine, table):
    sc, p, x0, T = _case3(120)
    _check_against_reference(sc, p, x0, T, table, engine)


@pytest.mark.parametrize("engine", _engines())
def test_a_wide_jitter_window_and_time_blocks(engine):
    """hi − lo + 1 = 12 > 8 pending slots (the compiled kernel's array variant), short time blocks."""
    sc, p, x0, T = _case3(100)
    table = {"jitter": [2, 13], "loss": 0.2, "seed": 4}
    _check_against_reference(sc, p, x0, T, table, engine)
    if engine == "compiled":
        from delaysync.simulation.engines.base import EngineInput
        from delaysync.simulation.engines.compiled import links as compiled_links

        a = ds.simulate(sc.tree, p, sc.exosystem, T, initial=x0, links=table, engine="numpy", record_errors=True)
        groups = ds.make_groups(sc.tree, p)
        X0 = [np.array([x0[lab] for lab in sc.tree.labels])]
        xr = sc.exosystem.trajectory(0, T + 1)
        inp = EngineInput(sc.tree, groups, X0, xr, xr @ sc.exosystem.C.T, T, False, "zero", record_errors=True,
                          links=Links.from_table(table))  # fmt: skip
        out = compiled_links.run(inp, layout="levels", history_budget=1)  # the smallest blocks
        assert out.extra["schedule"] == "levels" and out.extra["block"] < T
        assert np.nanmax(np.abs(out.errors - a.errors)) <= 1e-12 * max(1.0, a.transient_peak)


def test_pattern_by_hand_on_one_link():
    """κ = 1, pattern [0, 2, 1]: sample s arrives at s + 1 + δ(s); the newest arrived wins."""
    links = Links.from_table({"jitter_pattern": [0, 2, 1]})
    arrive = {s: s + 1 + link_draws(links, 0, 0, s)[0] for s in range(9)}
    assert [arrive[s] for s in range(6)] == [1, 4, 4, 4, 7, 7]
    newest = [max((s for s in arrive if arrive[s] <= k), default=None) for k in range(8)]
    assert newest == [None, 0, 0, 0, 3, 3, 3, 6]


def test_engines_agree_on_a_random_tree():
    from delaysync.simulation.engines import compiled_available

    if not compiled_available():
        pytest.skip("numba not installed")
    tree = ds.random_tree(300, delay=[0, 4], protocol_delay=[1, 5], root_delay=2, seed=3)
    sc = ds.load_scenario("paper-ex1-case1")
    p = sc.design()
    table = {"jitter": [0, 3], "loss": 0.1, "seed": 1}
    a = ds.simulate(tree, p, sc.exosystem, 120, links=table, engine="numpy", record_errors=True)
    b = ds.simulate(tree, p, sc.exosystem, 120, links=table, engine="compiled", record_errors=True)
    scale = max(1.0, a.transient_peak)
    assert np.nanmax(np.abs(a.errors - b.errors)) <= 1e-12 * scale
    assert a.error_floor == pytest.approx(b.error_floor, rel=1e-12)
    assert np.allclose(a.best_lag_errors, b.best_lag_errors, rtol=1e-10, atol=1e-12 * scale)


def test_best_lag_error_is_the_nominal_error_without_jitter_and_never_larger():
    sc, p, x0, T = _case3(100)
    r = ds.simulate(sc.tree, p, sc.exosystem, T, initial=x0, links={"jitter": [0, 2], "loss": 0.0}, engine="numpy")
    assert np.all(r.best_lag_errors <= r.errors_final + 1e-15)
    r0 = ds.simulate(sc.tree, p, sc.exosystem, T, initial=x0, links={"loss": 0.2, "seed": 1}, engine="numpy")
    assert np.array_equal(r0.best_lag_errors, r0.errors_final)


BAD = [
    ("loss = 1.0", "links.loss"),
    ("loss = -0.1", "links.loss"),
    ('loss = "a"', "links.loss"),
    ("jitter = [-1, 2]", "links.jitter"),
    ("jitter = [3, 1]", "links.jitter"),
    ("jitter = [1, 2, 3]", "links.jitter"),
    ("jitter = [0.5, 2]", "links.jitter"),
    ("jitter_pattern = [0, 1.5]", "links.jitter_pattern[1]"),
    ("jitter_pattern = []", "links.jitter_pattern"),
    ("jitter_pattern = [0, -1]", "links.jitter_pattern[1]"),
    ("jitter = [0, 1]\njitter_pattern = [0, 1]", "links.jitter_pattern"),
    ("seed = -3", "links.seed"),
    ("los = 0.1", "links.los"),
]


@pytest.mark.parametrize("line, field", BAD)
def test_bad_links_values_are_one_line_errors_naming_the_field(line, field):
    text = read_scenario_text("paper-ex1-case1")[0] + f"\n[links]\n{line}\n"
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(field), msg


def test_links_from_the_api_are_checked_too():
    sc = ds.load_scenario("paper-ex1-case1")
    with pytest.raises(DelaysyncError, match="links.loss"):
        ds.simulate(sc.tree, sc.design(), sc.exosystem, 10, links={"loss": 1.5})
