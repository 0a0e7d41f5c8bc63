"""Every claim ``run`` prints holds (issue 17, SPEC §8 "Verdicts").

* A failed certificate condition (ρ_network ≥ 1) is ``unstable``, never "synchronized" — a generic
  controller with a barely excited unstable mode looked settled at T = 150 in 0.2 and diverged by 600.
* The property: synchronized at T ⇒ synchronized at 4T with the same settling step, and the error
  stays below the bound over [T, 4T] — on random trees with Protocols 1–3 and generic protocols with
  ρ_network on both sides of 1 (``DELAYSYNC_VERDICT_EXAMPLES`` sets the count for a campaign).
* ``steps = "auto"`` continues the run from its state until the verdict is decided, up to a cap
  from the certificate; ``run --json`` gives ``steps_needed``; the predictions are labelled estimates.

The truth each claim is held against is the errors of one longer run (a causal run's prefix is
the shorter run), never the verdict code itself.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from verdict_cases import EXO, cases, hidden, run, scaled

from delaysync import simulate
from delaysync.analysis.cascade import rho_network
from delaysync.analysis.horizon import AUTO_CAP_FACTOR, HorizonInfo, auto_cap, decay_steps
from delaysync.analysis.verdict import DECIDED, STATUSES, verdict_from_errors
from delaysync.cli import main
from delaysync.closedloop import make_groups
from delaysync.io.scenario import load_scenario

from conftest import HAVE_NUMBA

EXAMPLES = int(os.environ.get("DELAYSYNC_VERDICT_EXAMPLES", "0")) or 30
PAPER = load_scenario("paper-ex1-case3")


def _rho(case) -> float:
    return rho_network(case["tree"], make_groups(case["tree"], case["protocol"], case["agents"])).rho_network


# ------------------------------------------------------------------ unstable, never synchronized
def test_a_barely_excited_unstable_mode_is_unstable_not_synchronized():
    g = hidden(1.03, 1e-12)  # η⁺ = 1.03 η + 1e-12 ζ̄: ρ_network = 1.03
    long = simulate(PAPER.tree, g, EXO, 600, seed=0, engine="numpy")
    assert long.max_error_final > 1e3 * long.bound  # the truth: it diverges
    assert np.nanmax(long.max_error[80:151]) < long.bound  # and looks settled up to T = 150 (0.2: "synchronized")
    short = simulate(PAPER.tree, g, EXO, 150, seed=0, engine="numpy")
    assert not short.synchronized and short.verdict.status == "unstable" and short.verdict.decided
    assert "rho_network = 1.03" in short.message and short.verdict.exit_code == 1
    assert short.summary()["verdict"] == "unstable" and short.summary()["steps_needed"] is None


def _generic_toml(tmp_path, protocol, steps="150", links=""):
    c = protocol.controller
    mats = "\n".join(f"{k} = {np.asarray(getattr(c, k)).tolist()}" for k in ("Ac", "B1", "B2", "Bz", "Fc", "Hc"))
    text = PAPER.text.split("[protocol]")[0]
    text += f'[protocol]\nkind = "generic"\n{mats}\n[simulation]\nsteps = {steps}\nseed = 0\n{links}'
    path = tmp_path / "generic.toml"
    path.write_text(text)
    return str(path)


def test_cli_unstable_exit_1_with_rho(tmp_path, capsys):
    path = _generic_toml(tmp_path, scaled(1.6))  # ρ_network = 1.068 (``check``: conditions_met false)
    assert main(["run", path, "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["verdict"] == "unstable" and d["synchronized"] is False and d["rho_network"] > 1
    assert f"rho_network = {d['rho_network']:.6g}" in d["message"]
    assert main(["check", path, "--json"]) == 1 and json.loads(capsys.readouterr().out)["conditions_met"] is False
    assert main(["run", path]) == 1 and "unstable: rho_network = 1.06" in capsys.readouterr().out


def test_pure_verdict_unstable_and_decided():
    e = np.full(201, 1e-9)
    hi = HorizonInfo(30, 2, "protocol", 1, 0, 1, np.array([0, 30]))
    assert verdict_from_errors(e, 1e-6, hi, 20).synchronized
    for rho in (1.0, 1.2, float("nan")):
        v = verdict_from_errors(e, 1e-6, hi, 20, rho=rho)
        assert (v.status, v.synchronized, v.decided, v.steps_needed) == ("unstable", False, True, None)
    v = verdict_from_errors(e, 1e-6, hi, 20, rho=0.5, stable=False, reason="model x: hidden modes' radius = 1.2 >= 1")
    assert v.status == "unstable" and "hidden modes" in v.message and "rho_network = 0.5" in v.message
    assert set(DECIDED) <= set(STATUSES) and "unstable" in STATUSES


# ------------------------------------------------------------------ the property, generic ρ ≥ 1 included
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(case=cases())
def test_synchronized_at_T_holds_at_4T(case):
    T = case["T"]
    rho = _rho(case)
    short = run(case, T)
    long = run(case, 4 * T, look_ahead=False)
    event(f"{case['kind']}: {short.verdict.status}")
    assert (short.verdict.status == "unstable") == (not rho < 1)
    if short.synchronized:
        assert long.synchronized, (short.message, long.message)
        assert long.settling_step == short.settling_step
        assert np.all(long.max_error[T:] <= short.bound), float(np.nanmax(long.max_error[T:]))
    if not short.verdict.decided:
        assert short.verdict.steps_needed > T  # a hint beyond the horizon that was run
    else:
        assert short.verdict.status in DECIDED


# ------------------------------------------------------------------ steps = "auto"
def test_auto_cap_by_hand():
    # d = 0: 0.5^20 = 9.5e-7 ≤ 1e-6 < 0.5^19, so k = 20; w = max(10, 1, ⌈ln 1e6 / ln 2⌉ = 20) = 20
    assert decay_steps(1.0, 1e-6, 0.5, 0) == 20
    assert auto_cap(10, 5, 0, 0.5, 1e-6, 1.0) == 10 + AUTO_CAP_FACTOR * (20 + 20)
    # ρ ≥ 1 (unstable, decided at once): no continuation beyond the shortest window
    assert auto_cap(10, 5, 3, 1.05, 1e-6, 1.0) == 10 + 10


@pytest.mark.parametrize("kind,steps", [("p2", None), ("scaled-0.8", None), ("scaled-1.6", None)])
def test_auto_decides_and_equals_one_run(kind, steps):
    protocol = PAPER.design() if kind == "p2" else scaled(float(kind.split("-")[1]))
    res = simulate(PAPER.tree, protocol, EXO, "auto", seed=3, engine="numpy")
    assert res.verdict.decided, res.message
    auto = res.extra["steps_auto"]
    assert auto["decided"] and res.steps <= auto["cap"]
    one = simulate(PAPER.tree, protocol, EXO, res.steps, seed=3, engine="numpy", look_ahead=False)
    assert np.array_equal(one.max_error, res.max_error, equal_nan=True)  # continued = one run, bit for bit
    assert (one.verdict.status, one.settling_step) == (res.verdict.status, res.settling_step)
    if res.synchronized:  # the shortest deciding horizon: steps_needed; one step less does not decide
        need = res.verdict.steps_needed
        assert need <= res.steps
        before = simulate(PAPER.tree, protocol, EXO, need - 1, seed=3, engine="numpy", look_ahead=False)
        assert (
            not before.verdict.decided
            and simulate(PAPER.tree, protocol, EXO, need, seed=3, engine="numpy", look_ahead=False).synchronized
        )


def test_auto_in_toml_and_cli(tmp_path, capsys):
    path = _generic_toml(tmp_path, scaled(0.9), steps='"auto"')
    assert main(["run", path, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["verdict"] == "synchronized" and d["steps_auto"]["decided"] and d["steps"] >= d["steps_needed"]
    # check reads the same file: the reference is evaluated over the first "auto" segment, not a string
    assert main(["check", path, "--json"]) == 0
    c = json.loads(capsys.readouterr().out)
    assert c["conditions_met"] and c["string_stability"]["hop_gain"] > 0
    assert main(["run", "paper-ex1-case1", "--steps", "auto", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["synchronized"] and d["steps"] == d["steps_needed"] < 200  # stops where it is decided
    out_npz = tmp_path / "r.npz"
    assert main(["run", "paper-ex1-case1", "--steps", "auto", "--out", str(out_npz), "--quiet"]) == 0
    assert "steps = auto, cap" in capsys.readouterr().out
    assert np.load(out_npz)["errors"].shape[0] == d["steps"] + 1  # recorded over the horizon reached


@pytest.mark.parametrize(
    "argv,field",
    [
        (["--steps", "soon"], "--steps"),
        (["--steps", "-3"], "--steps"),
    ],
)
def test_bad_steps_on_the_command_line(capsys, argv, field):
    try:
        code = main(["run", "paper-ex1-case1", *argv])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and field in err


def test_bad_steps_in_toml_and_auto_with_links(tmp_path, capsys):
    path = _generic_toml(tmp_path, scaled(0.9), steps='"soon"')
    assert main(["run", path]) == 2 and "simulation.steps" in capsys.readouterr().err
    path = _generic_toml(tmp_path, scaled(0.9), steps='"auto"', links="[links]\nloss = 0.1\nseed = 1\n")
    assert main(["run", path]) == 2 and "ideal links" in capsys.readouterr().err


# ------------------------------------------------------------------ hints and labelled estimates
def test_hint_is_a_horizon_that_decides_on_the_paper_tree():
    pr = PAPER.design()
    for T in (20, 40, 60, 70):  # settles at 75 (seed 1)
        v = simulate(PAPER.tree, pr, EXO, T, seed=1, engine="numpy").verdict
        assert not v.decided and v.steps_needed > T
        assert simulate(PAPER.tree, pr, EXO, v.steps_needed, seed=1, engine="numpy").verdict.decided, (T, v.message)


def test_look_ahead_decides_a_run_that_has_settled():
    pr = PAPER.design()
    full = simulate(PAPER.tree, pr, EXO, 400, seed=1, engine="numpy", look_ahead=False)
    s, w = full.settling_step, full.settling_window
    T = s + w // 2  # settled, but the window not yet over at T
    plain = simulate(PAPER.tree, pr, EXO, T, seed=1, engine="numpy", look_ahead=False)
    assert plain.verdict.status == "not_settled" and plain.verdict.steps_needed == max(s, 14) + w
    ahead = simulate(PAPER.tree, pr, EXO, T, seed=1, engine="numpy")
    assert ahead.synchronized and ahead.settling_step == s and ahead.steps == T
    assert np.array_equal(ahead.max_error, plain.max_error, equal_nan=True)  # still the run to T
    assert "checked by continuing the run" in ahead.message


def test_predictions_are_labelled_estimates(capsys):
    assert main(["run", "paper-ex2-case1", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["prediction_kind"] == "estimate" and math.isfinite(d["predicted_transient_peak"])
    # synchronized: the shortest deciding horizon, max(s, H) + window
    assert d["steps_needed"] == max(d["settling_step"], d["information_horizon"]) + d["settling_window"]


@pytest.mark.skipif(not HAVE_NUMBA, reason="needs numba")
def test_auto_continues_on_the_compiled_engine_past_the_crossover(monkeypatch):
    """steps = "auto" with engine="auto": once the next segment is past the crossover N·(T + 1), the run
    restarts on the compiled engine (a continuation would keep the numpy engine, stepping in Python)."""
    from delaysync.simulation import engines

    protocol = scaled(0.9)
    first = simulate(PAPER.tree, protocol, EXO, "auto", seed=1, engine="numpy")
    assert first.engine == "numpy" and first.extra["steps_auto"]["segments"] > 1  # it needs continuations
    monkeypatch.setattr(engines, "AUTO_MIN_AGENT_STEPS", PAPER.tree.n_agents * (first.steps // 2))
    res = simulate(PAPER.tree, protocol, EXO, "auto", seed=1)
    assert res.engine == "compiled" and res.verdict.status == first.verdict.status == "synchronized"
    plain = simulate(PAPER.tree, protocol, EXO, res.steps, seed=1, engine="compiled", look_ahead=False)
    assert np.array_equal(plain.max_error, res.max_error, equal_nan=True)  # one compiled run, bit for bit
