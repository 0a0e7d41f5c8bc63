"""Aligned channels (``[links] align``), joint packets (``packets = "joint"``) and the observed error
floor per depth: both engines against the independent loop of tests/reference_links.py (written
from the semantics), the aligned path delays by hand, and the paper's design made to behave on deep
trees with κ ≠ κ̂ (issue 18)."""

import warnings

import numpy as np
import pytest
from reference_links import reference_links

import delaysync as ds
from delaysync import examples
from delaysync.errors import DelaysyncError, ScenarioError
from delaysync.io.scenario import parse_scenario, read_scenario_text
from delaysync.simulation.engines import compiled_available
from delaysync.simulation.links import Links

ENGINES = ["numpy"] + (["compiled"] if compiled_available() else [])


def _case3(steps):
    sc = ds.load_scenario("paper-ex1-case3")  # κ ≠ κ̂ on several links, κ_1r = 2
    p = sc.design()
    x0 = {lab: np.random.default_rng(7).standard_normal(3) * (1 + i % 3) for i, lab in enumerate(sc.tree.labels)}
    return sc, p, x0, steps


_REFERENCE: dict = {}  # (table, history, T) → the loop's states: each loop runs once for both engines


def _reference_states(sc, p, x0, T, table, history):
    key = (repr(sorted(table.items())), history, T)
    if key not in _REFERENCE:
        _REFERENCE[key] = _loop_states(sc, p, x0, T, table, history)
    return _REFERENCE[key]


def _loop_states(sc, p, x0, T, table, history):
    xs, _ = reference_links(
        sc.tree, Links.from_table(table), sc.agent.A, sc.agent.B, sc.agent.C, p.K, p.H, sc.exosystem.x0,
        [x0[lab] for lab in sc.tree.labels], T, history,
    )  # fmt: skip
    return np.array([[xs[i][k] for i in range(sc.tree.n_agents)] for k in range(T + 1)])


TABLES = [
    {"jitter": [1, 3], "loss": 0.3, "seed": 11, "align": True},  # paired draws: max of both arrivals, either lost
    {"jitter": [1, 3], "loss": 0.3, "seed": 11, "packets": "joint"},  # one draw for y and ξ, unaligned
    {"jitter": [1, 3], "loss": 0.3, "seed": 11, "packets": "joint", "align": True},
    {"jitter_pattern": [0, 2, 1], "loss": 0.2, "seed": 2, "align": True},
]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("table", TABLES)
@pytest.mark.parametrize("history", ["zero", "initial"])
def test_align_and_joint_packets_match_the_independent_loop(engine, table, history):
    sc, p, x0, T = _case3(120)
    res = ds.simulate(sc.tree, p, sc.exosystem, T, initial=x0, record="all", engine=engine, links=table,
                      history=history)  # fmt: skip
    want = _reference_states(sc, p, x0, T, table, history)
    assert np.abs(res.states - want).max() <= 1e-12 * max(1.0, float(np.abs(want).max()))
    assert res.summary()["path_delay_rule"] == ("aligned" if table.get("align") else "nominal")


@pytest.mark.skipif(not compiled_available(), reason="numba not installed")
@pytest.mark.parametrize("table", [TABLES[0], {"jitter": [2, 13], "loss": 0.2, "seed": 4, "align": True}])
def test_compiled_paired_kernel_in_time_blocks_matches_the_loop(table):
    """The per-step kernel (``ladv``) in short time blocks, register slots and (hi − lo + 1 = 12) the array."""
    from delaysync.simulation.engines.base import EngineInput
    from delaysync.simulation.engines.compiled import links as compiled_links
    from delaysync.simulation.links import aligned_tree

    sc, p, x0, T = _case3(100)
    links = Links.from_table(table)
    tree = aligned_tree(sc.tree)
    X0 = [np.array([x0[lab] for lab in sc.tree.labels])]
    xr = sc.exosystem.trajectory(0, T + 1)
    inp = EngineInput(tree, ds.make_groups(tree, p), X0, xr, xr @ sc.exosystem.C.T, T, False, "zero",
                      rec_idx=np.arange(tree.n_agents), links=links, nominal_tree=sc.tree)  # fmt: skip
    out = compiled_links.run(inp, layout="levels", history_budget=1)  # the smallest blocks
    assert out.extra["schedule"] == "levels" and out.extra["block"] < T
    want = _reference_states(sc, p, x0, T, table, "zero")
    assert np.abs(out.states - want).max() <= 1e-12 * max(1.0, float(np.abs(want).max()))


def _by_hand_aligned_path_delays(tree):
    """κ_1r + Σ max(κ, κ̂) along each root path, walking parents one by one."""
    out = []
    for i in range(tree.n_agents):
        total, j = 0, i
        while tree.parent[j] >= 0:
            total += max(int(tree.delay[j]), int(tree.protocol_delay[j]))
            j = int(tree.parent[j])
        out.append(total + int(tree.delay[0]))
    return np.array(out)


@pytest.mark.parametrize("engine", ENGINES)
def test_align_on_ideal_links_is_the_ideal_run_with_kappa_equal_kappa_hat_equal_max(engine):
    """Ideal links: pair s arrives at s + max(κ, κ̂), so the run is the ideal one on that tree, bitwise."""
    sc, p, x0, T = _case3(150)
    t = sc.tree
    m = [max(int(a), int(b)) for a, b in zip(t.delay, t.protocol_delay)]
    edges = [(t.labels[int(t.parent[i])], t.labels[i], float(t.weight[i]), m[i], m[i]) for i in range(1, t.n_agents)]
    by_hand = ds.Tree.from_edges(edges, root=t.root, root_delay=t.root_delay)
    kw = dict(initial=x0, record="all", record_errors=True, engine=engine)
    a = ds.simulate(by_hand, p, sc.exosystem, T, **kw)
    b = ds.simulate(t, p, sc.exosystem, T, links={"align": True}, **kw)
    for lab in t.labels:  # internal orders may differ: compare by label
        i, j = by_hand.index(lab), t.index(lab)
        assert np.array_equal(a.errors[:, i], b.errors[:, j], equal_nan=True)
    assert np.array_equal(a.max_error, b.max_error, equal_nan=True)
    assert np.array_equal(b.path_delays, _by_hand_aligned_path_delays(t))
    s = b.summary()
    assert s["path_delay_rule"] == "aligned" and s["max_path_delay"] == int(_by_hand_aligned_path_delays(t).max())
    assert s["information_horizon"] == ds.simulate(t, p, sc.exosystem, T, initial=x0).summary()["information_horizon"]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("table", [{"jitter": [0, 2], "loss": 0.1, "seed": 3, "align": True}, {}])
def test_error_floor_by_depth_is_the_tail_max_per_depth(engine, table):
    """Per depth, max over k ≥ ⌈3T/4⌉ of the recorded errors of that depth's agents (ideal links too)."""
    tree = ds.random_tree(60, delay=[1, 4], protocol_delay=[1, 4], root_delay=1, seed=2)
    sc = ds.load_scenario("paper-ex1-case1")
    T = 90  # short: the errors have not died out, so the floor is not round-off
    r = ds.simulate(tree, sc.design(), sc.exosystem, T, links=table, engine=engine, record_errors=True)
    got = r.summary()["error_floor_by_depth"]
    tail = r.errors[-(-3 * T // 4) :]
    want = []
    for d in range(tree.depth + 1):
        cols = tail[:, tree.depths == d]
        want.append(float(np.max(cols[np.isfinite(cols)])) if np.isfinite(cols).any() else None)
    assert len(got) == tree.depth + 1
    assert [g is None for g in got] == [w is None for w in want]
    assert np.allclose([g for g in got if g is not None], [w for w in want if w is not None], rtol=0, atol=0)
    assert max(g for g in got if g is not None) == r.summary()["error_floor"]
    # the same numbers without recording the errors (the engines' own tail maxima)
    r2 = ds.simulate(tree, sc.design(), sc.exosystem, T, links=table, engine=engine)
    assert r2.summary()["error_floor_by_depth"] == got


def test_no_links_table_no_floor_keys():
    sc, p, x0, T = _case3(40)
    s = ds.simulate(sc.tree, p, sc.exosystem, T, initial=x0).summary()
    assert "error_floor_by_depth" not in s and "path_delay_rule" not in s


BAD = [
    ("align = 1", "links.align"),
    ('align = "true"', "links.align"),
    ('packets = "both"', "links.packets"),
    ("packets = 1", "links.packets"),
    ("packet = 'joint'", "links.packet"),
]


@pytest.mark.parametrize("line, field", BAD)
def test_bad_align_and_packets_are_one_line_errors_naming_the_field(line, field):
    text = read_scenario_text("paper-ex1-case1")[0] + f"\n[links]\n{line}\n"
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(field), msg


def test_bad_align_from_the_api_and_the_table_round_trip():
    sc = ds.load_scenario("paper-ex1-case1")
    with pytest.raises(DelaysyncError, match="links.align"):
        ds.simulate(sc.tree, sc.design(), sc.exosystem, 10, links={"align": "yes"})
    lk = Links.from_table({"jitter": [0, 1], "packets": "joint", "align": True})
    assert Links.from_table(lk.to_dict()) == lk
    assert "align" not in Links.from_table({}).to_dict() and "packets" not in Links.from_table({}).to_dict()


def _paper_design(ex1_protocol):
    return ex1_protocol, examples.example1_exosystem()


def test_aligned_channels_make_the_paper_design_behave_on_a_deep_path(ex1_protocol):
    """Path of depth 40, κ and κ̂ drawn independently in [1, 10]: unaligned the error grows along the
    path; aligned the transient stays at the root's own (≤ 5) and the run synchronizes."""
    p, exo = _paper_design(ex1_protocol)
    tree = ds.path_tree(41, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=1)
    T = 1500
    plain = ds.simulate(tree, p, exo, T, seed=1, engine="numpy")
    aligned = ds.simulate(tree, p, exo, T, seed=1, engine="numpy", links={"align": True})
    assert aligned.synchronized and aligned.transient_peak <= 5.0
    assert plain.transient_peak > 10 * aligned.transient_peak  # the growth along the path that align removes


@pytest.mark.slow
def test_aligned_channels_make_the_paper_design_behave_on_a_random_tree_of_1e4_agents(ex1_protocol):
    p, exo = _paper_design(ex1_protocol)
    tree = ds.random_tree(10_000, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        aligned = ds.simulate(tree, p, exo, 2000, seed=1, links={"align": True})
    assert aligned.synchronized and aligned.transient_peak <= 5.0
