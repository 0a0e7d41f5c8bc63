"""delaysync tune (issue 18): bad options, the written scenario, and a smaller floor than the paper's."""

import dataclasses
import json
import tomllib

import numpy as np
import pytest

import delaysync as ds
from delaysync.cli import _tuned_text, main
from delaysync.examples import EX1_H, EX1_K, example1_agent


@pytest.mark.parametrize("value", ["1.5", "0", "-0.2", "1", "nan", "abc"])
def test_max_rho_outside_the_open_unit_interval_exits_2_naming_the_option(value, capsys):
    try:
        code = main(["tune", "paper-ex1-case1", "--max-rho", value])
    except SystemExit as exc:  # argparse's own refusal of a non-number
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert "--max-rho" in err and err.count("\n") == 1


def test_heterogeneous_and_bad_paths_exit_2(tmp_path, capsys):
    assert main(["tune", "paper-ex2-case1"]) == 2
    assert "heterogeneous" in capsys.readouterr().err
    assert main(["tune", "paper-ex1-case1", "--write-scenario", str(tmp_path / "no" / "x.toml")]) == 2
    assert "--write-scenario" in capsys.readouterr().err
    with pytest.raises(ds.DesignError, match="max_rho"):
        ds.tune(example1_agent(), max_rho=1.0)


@pytest.fixture(scope="module")
def quick():
    """One level (R = 0.95), a short search: enough for a certified design below the paper's floor."""
    return ds.tune(
        example1_agent(), max_rho=0.95, c_range=(1 / 3, 1 / 2), gain_range=(1 / 3, 1 / 3), levels=(), H0=EX1_H,
        maxiter=120, n_starts=1,
    )  # fmt: skip


def _M(K, H, c):
    """The family's local loop written out by hand: state (x, x̂), x̂ driven by c(y − y_parent) = c C x."""
    a = example1_agent()
    A, B, C = a.A, a.B, a.C
    return np.block([[A, -B @ K], [c * H @ C, A - B @ K - H @ C]])


@pytest.mark.slow
def test_tune_result_and_its_numbers(quick):
    assert dataclasses.is_dataclass(quick) and quick.__dataclass_params__.frozen
    ch = quick.chosen
    rho = max(max(abs(np.linalg.eigvals(_M(ch.K, ch.H, c)))) for c in np.linspace(1 / 3, 1 / 2, 9))
    assert ch.rho == pytest.approx(rho, rel=1e-9) and rho <= 0.95
    # every c in (0, 1): a positive weight never destabilises it
    cs = np.concatenate([np.geomspace(1e-5, 0.01, 30), np.linspace(0.01, 0.99, 200), 1 - np.geomspace(0.01, 1e-5, 30)])
    assert max(max(abs(np.linalg.eigvals(_M(ch.K, ch.H, c)))) for c in cs) < 1
    d = quick.to_dict()
    assert {"front", "chosen", "family", "generic"} <= set(d)
    assert {"rho", "hop_gain", "parameters"} <= set(d["front"][0])
    json.dumps(d)
    # far below the paper's 12.9
    assert ch.hop_gain < 1.1


@pytest.mark.slow
def test_written_scenario_passes_all_networks_and_has_a_smaller_floor(quick, tmp_path, capsys):
    sc = ds.load_scenario("paper-ex1-case1")
    f = tmp_path / "tuned.toml"
    f.write_text(_tuned_text(sc, quick))
    t = tomllib.loads(f.read_text())
    assert t["protocol"]["kind"] == "generic"
    assert main(["check", str(f), "--all-networks", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["all_networks"]["all_below_one"] and d["rho_network"] <= 0.95
    assert main(["run", str(f), "--json", "--steps", "1500"]) == 0  # it synchronizes on the paper's tree
    capsys.readouterr()
    # a path of depth 8, κ̂ = κ, one step of time-varying delay: the floor of the tuned design is far below
    tuned = ds.load_scenario(str(f)).design()
    paper = ds.design(example1_agent(), K=EX1_K, H=EX1_H)
    rng = np.random.default_rng(4)
    k = rng.integers(1, 11, 8)
    tree = ds.Tree.from_edges([(i + 1, i + 2, 1.0, int(k[i]), int(k[i])) for i in range(8)], root_delay=2)
    exo = ds.Exosystem.for_agent(example1_agent(), x0=[0.3, 0.1, 0.1])
    links = {"jitter_pattern": [0, 1]}
    f_t = ds.simulate(tree, tuned, exo, 2000, links=links).error_floor
    f_p = ds.simulate(tree, paper, exo, 2000, links=links).error_floor
    assert f_t < 1.0 < 100 * f_t < f_p


@pytest.mark.slow
def test_protocol_3_tuned_on_its_target_model():
    from delaysync.analysis.cascade import all_networks_certificate
    from delaysync.tuning import tune_heterogeneous

    sc = ds.load_scenario("paper-ex2-case3")
    p = sc.design()
    res, tp = tune_heterogeneous(p, max_rho=0.95, gain_range=(1 / 3, 1 / 3), levels=(), maxiter=60, n_starts=1)
    # each compensated model behaves as the target: the composed loops' hop gain is the target's
    got = ds.string_stability(tp, 1 / 3, 1 / 3).hop_gain
    assert got == pytest.approx(res.chosen.hop_gain, rel=1e-6) and got < 1.1 < 6.3
    assert all_networks_certificate(tp).all_below_one
    r = ds.simulate(sc.tree, tp, sc.exosystem, 2000, models=sc.models_arg(), seed=0)
    assert r.synchronized, r.message


def test_noise_gain_is_the_hops_h2_norm_by_parseval():
    """The Gramian route of _Loop.noise_gain against the mean of |G(e^{jω})|² over the circle (Parseval)."""
    from delaysync.design.gains import dare_gain, observer_gain
    from delaysync.tuning import _Loop

    a = example1_agent()
    K, H = dare_gain(a.A, a.B, 0.1 * np.eye(3)), observer_gain(a.A, a.C)
    loop = _Loop(a, (1 / 3, 1 / 2), (1 / 3, 1 / 3))
    got = loop.noise_gain(np.concatenate([K.ravel(), H.ravel()]))
    c = 1 / 3
    M = _M(K, H, c)
    w = 2 * np.pi * np.arange(4096) / 4096
    Nin = np.vstack([np.zeros((3, 1)), c * H])
    G = [np.hstack([a.C, np.zeros((1, 3))]) @ np.linalg.solve(np.exp(1j * x) * np.eye(6) - M, Nin) for x in w]
    want = np.sqrt(np.mean([abs(g[0, 0]) ** 2 for g in G]))
    assert got == pytest.approx(want, rel=1e-9) and got > 0


def _pt(rho, gain, noise):
    from delaysync.tuning import TunePoint

    z = np.zeros((1, 1))
    return TunePoint(rho, rho, gain, gain <= 1 + 1e-6, True, noise, z, z)


def test_choice_among_string_stable_designs_is_the_least_noise_gain():
    from delaysync.tuning import TuneResult, _choose

    fast, slow, unstable = _pt(0.76, 1 + 1e-8, 0.6), _pt(0.94, 1 + 4e-7, 0.24), _pt(0.70, 1.004, 0.55)
    assert _choose([fast, slow, unstable]) is slow
    assert _choose([unstable, _pt(0.72, 1.002, 0.5)]).hop_gain == 1.002  # none stable: the least hop gain
    assert _choose([fast, _pt(0.8, 1.0, 0.6)]) is fast  # equal noise gains: the faster one
    res = TuneResult((unstable, fast, slow), slow, None, 0.95, (1 / 3, 1 / 2), (1 / 3, 1 / 3))
    # each is best in something: speed, speed among string-stable designs, noise
    assert res.pareto == (True, True, True)
    worse = _pt(0.95, 1.0, 0.3)  # slower than `slow` and noisier
    assert TuneResult((fast, slow, worse), slow, None, 0.95, (0, 1), (0, 1)).pareto == (True, True, False)
