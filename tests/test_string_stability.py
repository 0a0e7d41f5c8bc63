"""String stability (issue 18): the hop gain against independent computations, the floor bound, check/run keys."""

import dataclasses
import json
import math

import numpy as np
import pytest

import delaysync as ds
from delaysync.analysis.cascade import hop_gain
from delaysync.analysis.string_stability import (
    STRING_TOL,
    StringStability,
    depth_warning,
    hop_hinf,
    predicted_error_floor,
    string_stability,
)
from delaysync.cli import main
from delaysync.examples import EX1_H, EX1_K, example1_agent


@pytest.fixture(scope="module")
def paper():
    return ds.design(example1_agent(), K=EX1_K, H=EX1_H)


@pytest.fixture(scope="module")
def classic():
    return ds.load_scenario("compare-classic").design()


def _dense_hop_gain(agent, ctrl, c, points=40001):
    """An independent sweep: the hop written out by hand (no local_loop), inverted per frequency."""
    A, B, C = agent.A, agent.B, agent.C
    n, nc = A.shape[0], ctrl.Ac.shape[0]
    # W⁺ = [[A, B Fc], [Bz + c B1 C, Ac + c B2 Hc]] W − c [[0, 0], [B1, B2]] (y, ξ)_parent
    Mc = np.block([[A, B @ ctrl.Fc], [ctrl.Bz + c * ctrl.B1 @ C, ctrl.Ac + c * ctrl.B2 @ ctrl.Hc]])
    Nin = -c * np.vstack([np.zeros((n, C.shape[0] + ctrl.Hc.shape[0])), np.hstack([ctrl.B1, ctrl.B2])])
    Out = np.block([[C, np.zeros((C.shape[0], nc))], [np.zeros((ctrl.Hc.shape[0], n)), ctrl.Hc]])
    w = np.linspace(0.0, np.pi, points)
    inv = np.linalg.inv(np.exp(1j * w)[:, None, None] * np.eye(n + nc) - Mc)  # one inverse per frequency
    G = Out @ inv @ Nin
    return float(np.max(np.linalg.norm(G, 2, axis=(1, 2))))


@pytest.mark.slow
@pytest.mark.parametrize("which", ["paper", "classic"])
def test_hop_gain_against_a_dense_independent_sweep(which, paper, classic):
    proto = paper if which == "paper" else classic
    agent, ctrl = proto.controllers()[0]
    want = _dense_hop_gain(agent, ctrl, 1 / 3)
    got, _ = hop_hinf(agent, ctrl, 1 / 3)
    assert got == pytest.approx(want, rel=1e-6)
    assert got >= want * (1 - 1e-12)  # the refined maximum is never below a grid's


@pytest.mark.slow
def test_hop_gain_against_python_control_hinfnorm(paper, classic):
    control = pytest.importorskip("control")
    pytest.importorskip("slycot")
    for proto, c in ((paper, 1 / 3), (classic, 1 / 3), (classic, 1 / 2)):
        agent, ctrl = proto.controllers()[0]
        Mc, N, O = ds.local_loop(agent, ctrl, c)
        sys = control.ss(Mc, -c * N, O, np.zeros((O.shape[0], N.shape[1])), True)
        want = control.norm(sys, "inf")
        got, _ = hop_hinf(agent, ctrl, c)
        assert got == pytest.approx(want, rel=1e-5), (c, got, want)


def test_issue_numbers_and_structure(paper, classic):
    s = string_stability(paper, 1 / 3, 1 / 3)
    assert s.hop_gain == pytest.approx(12.9458, rel=1e-4)  # issue 18: 12.9 at ω = 0
    assert s.omega_at_max == pytest.approx(0.0, abs=1e-9)
    assert s.hop_gain_aligned == pytest.approx(1.0, abs=1e-6)  # κ = κ̂: the peak stays 1.78 at any depth
    assert s.growth_per_hop == pytest.approx(2.564, rel=1e-3)
    assert not s.string_stable
    k = string_stability(classic, 1 / 3, 1 / 3)
    assert k.hop_gain == pytest.approx(1.02715, rel=1e-4)  # issue 18: the classic protocol's 1.027
    # no protocol channel: the hop is diag(T_c, 0), so its norm is its spectral radius at every ω
    assert k.hop_gain_aligned == pytest.approx(k.hop_gain, rel=1e-8)
    assert k.growth_per_hop == pytest.approx(k.hop_gain, rel=1e-8)
    # cascade.hop_gain (the run's prediction) is the unrefined grid maximum of the same response
    agent, ctrl = paper.controllers()[0]
    assert hop_gain(agent, ctrl, 1 / 3) == pytest.approx(s.hop_gain, rel=1e-9)


def test_one_transfer_stands_for_the_models_that_realise_it(paper):
    # Protocol 3: every model realises the target's hop, so the design's numbers are each model's alone
    proto = ds.load_scenario("paper-ex2-case3").design()
    pairs = list(proto.controllers())
    each = [string_stability([pair], 0.2, 0.5, n_c=3) for pair in pairs]
    whole = string_stability(proto, 0.2, 0.5, n_c=3)
    for field in ("hop_gain", "hop_gain_aligned", "growth_per_hop", "state_gain"):
        assert getattr(whole, field) == pytest.approx(max(getattr(s, field) for s in each), rel=1e-12), field
    assert len({round(s.state_gain, 6) for s in each}) > 1  # the states are the models' own: not one number
    # two different transfers of the same sizes (Example 1, the paper's gains and the default design:
    # hop gains 12.9 and 7.4) are both counted, in either order
    other = ds.design(example1_agent()).controllers()[0]
    assert string_stability([other], 1 / 3, 1 / 3).hop_gain < 8.0
    mixed = [other, paper.controllers()[0]]
    for pairs in (mixed, mixed[::-1]):
        s = string_stability(pairs, 1 / 3, 1 / 3)
        assert s.hop_gain == pytest.approx(12.9458, rel=1e-4)
        assert s.growth_per_hop == pytest.approx(2.564, rel=1e-3)


def _ss(gain, growth):
    return StringStability(gain, 1.0, growth, gain <= 1 + STRING_TOL, 1 / 3, 0.0, (1 / 3, 1 / 3))


def test_floor_bound_by_hand():
    # reference y_r(k) = cos(π k / 2) = 1, 0, −1, 0, …: a lag of one step changes it by exactly 1
    k = np.arange(401)
    y = np.round(np.cos(np.pi * k / 2))[:, None]
    f = predicted_error_floor(_ss(3.0, 2.0), 3, y, jitter=(0, 1))
    W = 1.0
    assert f.injected == pytest.approx(W, rel=1e-12)
    # E_d = W (1 + 2 + … + 2^d), capped by (1 + 3^{d+1}) Y
    assert list(f.by_depth) == pytest.approx([min(W * (2 ** (d + 1) - 1), 1 + 3 ** (d + 1)) for d in range(4)])
    # a string-stable design: the cap 2·Y holds at any depth
    g = predicted_error_floor(_ss(1.0, 1.0), 40, y, jitter=(0, 1))
    assert g.deepest == pytest.approx(2.0) and g.by_depth[0] == pytest.approx(W)
    # state errors: the first term scaled by max‖x_r‖/max‖y_r‖ = 2, the cap X + state_gain · g^d · Y
    s2 = dataclasses.replace(_ss(1.0, 1.0), state_gain=0.5)
    x = np.hstack([2 * y, 0 * y])
    g2 = predicted_error_floor(s2, 40, y, x, jitter=(0, 1))
    assert g2.by_depth[0] == pytest.approx(2 * W) and g2.deepest == pytest.approx(2 + 0.5)
    # ideal links: nothing is injected
    assert predicted_error_floor(_ss(3.0, 2.0), 5, y).deepest == 0.0
    # loss lengthens the lag window by the longest burst
    h = predicted_error_floor(_ss(3.0, 2.0), 1, y, loss=0.1, links=100, steps=400)
    assert h.max_extra_age == math.ceil(math.log(100 * 400 / 4) / math.log(1 / 0.1))


def test_depth_warning():
    assert depth_warning(_ss(1.0, 1.0), 100, 0.5, 0.5) is None  # string-stable: never
    assert depth_warning(_ss(12.9, 2.56), 2, None, 0.5) is None  # 2.56² < 10
    line = depth_warning(_ss(12.9, 2.56), 3, None, 0.5)
    assert line.startswith("warning: the design is not string-stable") and "\n" not in line
    assert "floor" in depth_warning(_ss(12.9, 1.5), 2, 100.0, 0.5)


def test_check_json_keys_and_warning(tmp_path, capsys):
    assert main(["check", "paper-ex1-case1", "--json"]) == 0
    out = capsys.readouterr()
    d = json.loads(out.out)
    assert set(d["string_stability"]) == {"hop_gain", "hop_gain_aligned", "growth_per_hop", "string_stable"}
    assert "predicted_error_floor" not in d  # no [links]
    assert out.err == ""  # depth 1: 2.56 < 10
    assert main(["check", "paper-ex1-case3"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not string-stable" in err  # depth 4: 2.56⁴ = 43 > 10
    text = ds.io.scenario.builtin_text("paper-ex1-case3") + "\n[links]\njitter_pattern = [0, 1]\n"
    f = tmp_path / "links.toml"
    f.write_text(text)
    assert main(["check", str(f), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["predicted_error_floor"] > 0


def test_run_json_predicted_floor_with_links(tmp_path, capsys):
    text = ds.io.scenario.builtin_text("paper-ex1-case1") + "\n[links]\njitter_pattern = [0, 1]\n"
    f = tmp_path / "links.toml"
    f.write_text(text)
    main(["run", str(f), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert d["predicted_error_floor"] > 0 and d["error_floor"] > 0
    # within the bound's stated accuracy on this shallow tree
    assert d["error_floor"] / 10 <= d["predicted_error_floor"] <= 10 * d["error_floor"]


def test_a_deep_path_overflowing_the_growth_warns_and_does_not_crash(tmp_path, capsys):
    """2.56 per hop over 1 000 hops is past any float: `run` and `check` warned with exit 3 (OverflowError)."""
    assert depth_warning(_ss(12.9, 2.56), 10_000, None, 0.5).count("beyond 1e308x") == 1
    f = predicted_error_floor(_ss(12.9, 2.56), 1000, np.ones((50, 1)) * np.cos(np.arange(50))[:, None], jitter=(0, 1))
    assert math.isfinite(f.by_depth[10]) and f.by_depth[-1] == math.inf  # capped by the amplitude, also past floats
    text = ds.io.scenario.builtin_text("paper-ex1-case1")
    net = text.index("[network]")
    end = text.index("\n[protocol]")
    body = '[network]\ngenerator = "path"\nagents = 1000\ndelay = [2, 2]\nprotocol_delay = [3, 3]\nroot_delay = 1\n'
    scen = tmp_path / "deep.toml"
    scen.write_text(text[:net] + body + text[end:])
    for cmd in (["run", str(scen), "--json", "--steps", "30"], ["check", str(scen)]):
        code = main(cmd)
        out = capsys.readouterr()
        assert code in (0, 1), out.err
        assert out.err.count("\n") == 1 and "beyond 1e308x from the root to depth 999" in out.err
    scen.write_text(scen.read_text() + "\n[links]\njitter = [0, 1]\n")
    assert main(["check", str(scen), "--json"]) == 0
    assert "internal error" not in capsys.readouterr().err
