"""Tests of ``delaysync sweep`` (issue 5): schema, seeds, horizons, resume after SIGKILL, engines."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import delaysync
from delaysync.analysis.amplification import freq_response, hop_amplification, hop_system
from delaysync.cli import main
from delaysync.errors import DelaysyncError
from delaysync.io import load_scenario, parse_scenario
from delaysync.plotting import plot_sweep
from delaysync.sweep import (
    COLUMNS,
    Context,
    load_sweep,
    observed_growth,
    parse_sweep,
    rerun_trial,
    run_sweep,
    run_trial,
    summarize,
    trial_params,
    trial_scenario_text,
    trial_seed_sequence,
)

from conftest import HAVE_NUMBA
from reference_loop import reference_simulation

SRC = str(Path(delaysync.__file__).resolve().parents[1])

SMALL = """
name = "small"
base = "paper-ex1-case3"
trials = 10
seed = 11
batch = 3
[ranges]
generator = ["random", "kary", "path", "star"]
agents = [3, 60]
log_uniform = true
branching = [2, 4]
delay = [1, 20]
protocol_delay = [0, 20]
root_delay = [0, 200]
weight = [0.5, 2.0]
initial_scale = [0.1, 10]
[ranges.path]
agents = [3, 8]
"""

HET = """
name = "het"
base = "paper-ex2-case3"
trials = 6
seed = 3
batch = 2
[ranges]
generator = ["random", "path"]
agents = [3, 30]
delay = [1, 15]
protocol_delay = [1, 15]
root_delay = [0, 30]
weight = [0.5, 2.0]
models = "{dealing}"
[ranges.path]
agents = [3, 6]
"""


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("CI", None)
    return env


def _strip(rows):
    return [{k: v for k, v in (r if isinstance(r, dict) else r.to_dict()).items() if k != "seconds"} for r in rows]


def _read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def small():
    sw = parse_sweep(SMALL, "small")
    return sw, sw.scenario.design()


# ------------------------------------------------------------------ schema
@pytest.mark.parametrize(
    "text,needle",
    [
        ('trials = 3\nbase = "paper-ex1-case3"\ntrails = 4\n', "'trails'"),
        ('base = "paper-ex1-case3"\n[ranges]\nagent = [3, 5]\n', "'agent'"),
        ('base = "paper-ex1-case3"\n[ranges]\ngenerator = ["path"]\n[ranges.path]\ndelays = 3\n', "'delays'"),
        ('base = "paper-ex1-case3"\n[simulation]\nsteps = 3\n', "'steps'"),
        ('base = "paper-ex1-case3"\n[ranges]\ngenerator = ["tree"]\n', "'tree'"),
        ('base = "paper-ex1-case3"\n[ranges]\ndelay = [5, 2]\n', "ranges.delay"),
        ('base = "paper-ex1-case3"\n[ranges]\nweight = [0, 2]\n', "ranges.weight"),
        ('base = "paper-ex1-case3"\n[ranges]\ndelay = -1\n', "ranges.delay"),
        ('base = "paper-ex1-case3"\n[ranges]\nmodels = "shuffle"\n', "ranges.models"),
        ('base = "paper-ex1-case3"\ntrials = 0\n', "sweep.trials"),
        ('base = "no-such-scenario"\n', "no-such-scenario"),
        ("trials = 3\n", "agent model"),
        (
            'base = "paper-ex1-case3"\n[agent]\nA = [[1.0, 0.0], [0.0, 1.0]]\nB = [[1.0], [0.0]]\nC = [[1.0, 0.0]]\n',
            "exosystem",
        ),
    ],
)
def test_schema_errors_name_the_field(text, needle):
    with pytest.raises(DelaysyncError) as exc:
        parse_sweep(text)
    assert needle in str(exc.value)


def test_explicit_tables_without_base():
    sc = load_scenario("paper-ex1-case3")
    A, B, C = (sc.agent.A.tolist(), sc.agent.B.tolist(), sc.agent.C.tolist())
    text = (
        f'name = "explicit"\ntrials = 2\n[agent]\nA = {A}\nB = {B}\nC = {C}\n'
        f"[exosystem]\nx0 = [0.3, 0.1, 0.1]\n[ranges]\nagents = 5\ndelay = 3\n"
    )
    sw = parse_sweep(text)
    assert not sw.heterogeneous
    assert sw.scenario.design().kind == "partial-state"  # DARE gains, from the model alone


def test_builtin_sweeps_load():
    hom = load_sweep("sweep-homogeneous")
    het = load_sweep("sweep-heterogeneous", trials=7)
    assert hom.trials == 10_000 and hom.ranges["random"].agents == (3, 10_000)
    assert hom.ranges["random"].delay == [1, 100] and not hom.heterogeneous
    assert het.trials == 7 and het.heterogeneous and het.n_models == 4


def test_cli_bad_input_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "paper-ex1-case3"\n[ranges]\nagnets = 4\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'agnets'" in err
    assert main(["sweep", "nothing-here", "--out", str(tmp_path / "x.csv")]) == 2
    assert main(["sweep", "sweep-homogeneous", "--trials", "0"]) == 2


# ------------------------------------------------------------------ seeds, horizon
def test_trial_seeds_come_from_seedsequence_spawn(small):
    sw, _ = small
    children = np.random.SeedSequence(sw.seed).spawn(sw.trials)
    for t in (0, 4, 9):
        assert trial_seed_sequence(sw, t).spawn_key == children[t].spawn_key == (t,)
        assert np.array_equal(trial_seed_sequence(sw, t).generate_state(4), children[t].generate_state(4))
    # trial t's numbers do not depend on how many trials the sweep has
    big = parse_sweep(SMALL.replace("trials = 10", "trials = 5000"))
    assert trial_params(sw, 7) == trial_params(big, 7)
    assert trial_params(sw, 7) != trial_params(sw, 8)


def test_horizon_covers_path_delays_and_extends(small):
    sw, proto = small
    row = run_trial(Context(sw, proto), 1)
    assert row.horizon >= row.information_horizon + 60 + 25 * row.depth
    # H from its definition, by a plain walk up the trial's tree: κ_1r + Σ max(κ, κ̂) along the path
    tree = parse_scenario(trial_scenario_text(sw, 1, row.horizon)).tree  # the trial as an ordinary scenario
    H = 0
    for i in range(tree.n_agents):
        h, j = 0, i
        while j > 0:
            h, j = h + max(int(tree.delay[j]), int(tree.protocol_delay[j])), int(tree.parent[j])
        H = max(H, h + int(tree.root_delay))
    assert row.information_horizon == H >= row.max_path_delay
    # a rule with (almost) no settle margin: trials are extended until they synchronize
    tight = parse_sweep(SMALL + "[simulation]\nsettle_base = 0\nsettle_per_depth = 0\nmax_extensions = 8\n")
    rows = [run_trial(Context(tight, proto), t) for t in range(4)]
    assert all(r.synchronized for r in rows)
    assert any(r.extensions > 0 for r in rows)
    for r in rows:
        assert r.horizon >= r.information_horizon + 10 * 2**r.extensions  # or the verdict's steps_needed
        assert r.settling_step >= r.max_path_delay and r.verdict == "synchronized"


# ------------------------------------------------------------------ run, rerun, scenario round trip
def _independent_final_error(scenario_path):
    """max_i ‖e_i(T)‖ and the bound of a trial scenario, from the plain reference loop of Protocol 2.

    The initial agent states are taken from the library's run (they come from its seeded draw);
    everything after k = 0 — the protocol equations, the delays, the path delays κ_ir, the
    reference x_r(k) = A^k x_r(0) and the bound — is computed here, independently.
    """
    sc = load_scenario(scenario_path)
    proto = sc.design()
    tree = sc.tree
    labels = list(tree.labels)
    res = sc.simulate(proto, record=labels)
    x0 = {lab: res.states[0, r] for r, lab in enumerate(res.recorded_labels)}
    edges = {
        tree.labels[i]: (
            tree.labels[int(tree.parent[i])],
            float(tree.weight[i]),
            int(tree.delay[i]),
            int(tree.protocol_delay[i]),
        )
        for i in range(1, tree.n_agents)
    }
    root = tree.labels[0]
    A, C = sc.agent.A, sc.agent.C
    x, xr = reference_simulation(
        edges,
        root,
        tree.root_delay,
        A,
        sc.agent.B,
        C,
        proto.K,
        proto.H,
        sc.exosystem.x0,
        x0,
        sc.steps,
        history=sc.history,
    )
    kappa = {root: tree.root_delay}
    todo = list(edges)
    while todo:  # path delays by walking up to the root, not from the library's accumulation
        lab = todo.pop(0)
        par = edges[lab][0]
        if par in kappa:
            kappa[lab] = kappa[par] + edges[lab][2]
        else:
            todo.append(lab)
    T = sc.steps
    assert res.error_kind == "state"
    errs = [np.linalg.norm(x[lab][T] - xr[T - kappa[lab]]) for lab in kappa]
    bound = sc.tolerance * (1 + max(np.linalg.norm(v) for v in xr))
    return max(errs), bound, max(kappa.values())


def test_small_sweep_cli_json_plot_rerun(tmp_path, capsys):
    import matplotlib.image as mpimg

    f = tmp_path / "small.toml"
    f.write_text(SMALL)
    out, png = tmp_path / "res.csv", tmp_path / "res.png"
    rc = main(["sweep", str(f), "--out", str(out), "--plot", str(png), "--json", "--jobs", "1"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert summary["trials"] == 10 and summary["synchronized"] == 10 and summary["failed"] == []
    rows = _read_csv(out)
    assert [int(r["trial"]) for r in rows] == list(range(10)) and tuple(rows[0]) == COLUMNS
    # the summary's worst trial is the largest error relative to its bound, read off the table
    ratios = [float(r["final_error"]) / float(r["bound"]) for r in rows]
    assert summary["worst_trial"] == int(np.argmax(ratios)) and summary["worst_error_over_bound"] == max(ratios)
    amp = summary["hop_amplification"]
    assert amp["hinf"] >= amp["growth_rate"] >= amp["growth_rate_equal_delays"] > 0
    # the two smallest trials, re-run alone and recomputed by the independent loop: below the bound
    for t in sorted(range(10), key=lambda k: int(rows[k]["N"]) * int(rows[k]["horizon"]))[:2]:
        scen = tmp_path / f"t{t}.toml"
        assert main(["sweep", str(f), "--rerun", str(t), "--write-scenario", str(scen), "--json"]) == 0
        again = json.loads(capsys.readouterr().out)
        err, bound, kmax = _independent_final_error(scen)
        assert err <= bound and kmax == int(rows[t]["max_path_delay"]) == again["max_path_delay"]
        assert err == pytest.approx(float(rows[t]["final_error"]), rel=1e-6, abs=1e-3 * bound)
        assert bound == pytest.approx(float(rows[t]["bound"]), rel=1e-12)
        assert again["horizon"] == int(rows[t]["horizon"]) and again["final_error"] == float(rows[t]["final_error"])
        # bit for bit on the sweep's engine (a plain `run` of a trial this small takes numpy: equal to rounding)
        assert main(["run", str(scen), "--json", "--engine", "compiled" if HAVE_NUMBA else "numpy"]) == 0
        run = json.loads(capsys.readouterr().out)
        assert run["max_error_final"] == again["final_error"] and run["steps"] == again["horizon"]
    # the figure: a decodable PNG of the requested size (16 × 4.8 in at 200 dpi, the default) with drawn content
    img = mpimg.imread(png)
    assert img.shape[:2] == (960, 3200)
    rgb = img[..., :3]
    assert (rgb.min(axis=2) < 0.9).mean() > 0.01  # not blank: axes, labels and points
    blue = (rgb[..., 2] > rgb[..., 0] + 0.25) & (rgb[..., 2] > 0.5)  # tab:blue points of synchronized trials
    assert blue.sum() > 50
    # an existing table is never overwritten without --resume
    assert main(["sweep", str(f), "--out", str(out), "--jobs", "1"]) == 2


@pytest.mark.parametrize("dealing", ["cycle", "random"])
def test_heterogeneous_sweep_and_rerun_scenario(tmp_path, dealing):
    sw = parse_sweep(HET.format(dealing=dealing))
    proto = sw.scenario.design()
    rows = run_sweep(sw, tmp_path / "h.csv", jobs=1, protocol=proto)
    assert len(rows) == 6 and all(r.synchronized for r in rows)
    row, text = rerun_trial(sw, 2, proto)
    p = tmp_path / "h2.toml"
    p.write_text(text)
    # bit for bit on the engine the sweep ran every trial on (compiled when numba is there; "auto" would
    # take numpy for a run this small, equal to rounding only)
    res = load_scenario(p).simulate(engine="compiled" if HAVE_NUMBA else "numpy")
    assert res.max_error_final == row.final_error == rows[2].final_error
    assert res.n_agents == row.N and res.steps == row.horizon


# ------------------------------------------------------------------ resume after SIGKILL
def test_resume_after_sigkill_loses_and_repeats_nothing(tmp_path):
    text = (
        SMALL.replace("trials = 10", "trials = 30")
        .replace("batch = 3", "batch = 2")
        .replace("agents = [3, 60]", "agents = [150, 400]")
        .replace('generator = ["random", "kary", "path", "star"]', 'generator = "random"')
    )
    text = text.replace("[ranges.path]\nagents = [3, 8]\n", "")
    f = tmp_path / "k.toml"
    f.write_text(text)
    out = tmp_path / "k.csv"
    cmd = [sys.executable, "-m", "delaysync", "sweep", str(f), "--out", str(out), "--jobs", "1", "--quiet"]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    killed_at = None
    t0 = time.time()
    while time.time() - t0 < 60:
        if out.exists():
            n = len(_read_csv(out))
            if n >= 4:
                os.kill(proc.pid, signal.SIGKILL)
                killed_at = n
                break
        if proc.poll() is not None:
            break
        time.sleep(0.005)
    proc.wait(timeout=30)
    stderr = proc.stderr.read().decode()
    proc.stderr.close()
    assert killed_at is not None, stderr
    partial = _read_csv(out)
    assert 4 <= len(partial) < 30, "the sweep finished before it could be killed"
    assert proc.returncode == -signal.SIGKILL
    rc = subprocess.run(cmd + ["--resume"], env=_env(), capture_output=True, timeout=120)
    assert rc.returncode == 0, rc.stderr.decode()
    resumed = _read_csv(out)
    ids = [int(r["trial"]) for r in resumed]
    assert ids == list(range(30))  # each trial exactly once
    for r in partial:  # rows written before the kill are kept as they were
        assert resumed[int(r["trial"])] == r
    ref = run_sweep(parse_sweep(text), tmp_path / "ref.csv", jobs=1)
    ref_rows = _read_csv(tmp_path / "ref.csv")
    assert _strip(resumed) == _strip(ref_rows) and len(ref) == 30


def test_resume_refuses_another_sweep(tmp_path, small):
    sw, proto = small
    out = tmp_path / "r.csv"
    run_sweep(parse_sweep(SMALL.replace("trials = 10", "trials = 3")), out, jobs=1, protocol=proto)
    other = parse_sweep(SMALL.replace("seed = 11", "seed = 12"))
    with pytest.raises(DelaysyncError, match="different sweep"):
        run_sweep(other, out, resume=True, jobs=1, protocol=proto)
    rows = run_sweep(sw, out, resume=True, jobs=1, protocol=proto)  # extends 3 → 10 trials
    assert [r.trial for r in rows] == list(range(10))


# ------------------------------------------------------------------ engines
def test_joblib_parallel_and_dask_give_identical_results(tmp_path, small):
    distributed = pytest.importorskip("distributed")
    sw, proto = small
    seq = run_sweep(sw, tmp_path / "seq.csv", jobs=1, protocol=proto)
    par = run_sweep(sw, tmp_path / "par.csv", jobs=2, protocol=proto)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0") as cl:
        dsk = run_sweep(sw, tmp_path / "dask.csv", scheduler=cl.scheduler_address, protocol=proto)
    assert _strip(seq) == _strip(par) == _strip(dsk)
    assert _strip(_read_csv(tmp_path / "seq.csv")) == _strip(_read_csv(tmp_path / "dask.csv"))


# ------------------------------------------------------------------ amplification, summary, plot
def _one_hop_by_simulation(agent, K, H, c, omega, v, steps=4000):
    """The child's (x, χ) response to its parent's (y, χ) = v e^{jωk}, from Protocol 2's own equations.

    One agent with parent signals given (no delays: D(z) is a separate factor), written straight
    from the paper's protocol (as in tests/reference_loop.py); complex signals, since the loop is
    linear with real matrices. Returns lim e^{−jωk} (y_i(k), χ_i(k)): the transfer times v.
    """
    A, B, C = agent.A, agent.B, agent.C
    n, p = A.shape[0], C.shape[0]
    x, xh, chi = (np.zeros(n, complex) for _ in range(3))
    for k in range(steps):
        par = v * np.exp(1j * omega * k)
        zbar = c * (C @ x - par[:p])
        zhat = c * (chi - par[p:])
        u = -K @ chi
        x, xh, chi = A @ x + B @ u, A @ xh - B @ K @ zhat + H @ (zbar - C @ xh), A @ chi + B @ u + A @ xh - A @ zhat
    return np.concatenate([C @ x, chi]) * np.exp(-1j * omega * steps)


@pytest.mark.parametrize("name", ["paper-ex1-case2", "paper-ex1-case3"])
def test_hop_transfer_matches_a_simulated_hop(name):
    """G_c(e^{jω}) of the amplification analysis against one hop simulated with a sinusoidal parent."""
    sc = load_scenario(name)
    proto = sc.design()
    agent, ctrl = proto.controllers()[0]
    rng = np.random.default_rng(4)
    for c, omega in ((1.5 / 3.5, 0.7), (0.2, 2.1)):
        M, Nin, Cout = hop_system(agent, ctrl, c)
        G = freq_response(M, Nin, Cout, np.array([omega]))[0]
        v = rng.normal(size=G.shape[1]) + 1j * rng.normal(size=G.shape[1])
        sim = _one_hop_by_simulation(agent, proto.K, proto.H, c, omega, v)
        assert np.max(np.abs(np.linalg.eigvals(M))) < 1
        assert np.allclose(G @ v, sim, rtol=1e-7, atol=1e-9 * np.abs(sim).max())


def test_amplification_predicts_peak_growth_on_paths(small):
    sw, proto = small
    amp = hop_amplification(proto, [0.5, 1.0, 2.0])
    assert amp.growth_rate > 1.5  # mismatched κ, κ̂ phases amplify per hop
    assert amp.growth_rate_equal_delays <= 1.0 + 1e-6
    paths = parse_sweep(
        SMALL.replace('generator = ["random", "kary", "path", "star"]', 'generator = "path"')
        .replace("agents = [3, 8]", "agents = [2, 14]")
        .replace("trials = 10", "trials = 14")
    )
    rows = [run_trial(Context(paths, proto), t) for t in range(14)]
    assert all(r.synchronized for r in rows)
    g = observed_growth(rows)
    assert 1.0 < g <= amp.hinf
    s = summarize(paths, rows, amp)
    assert s.observed_growth_per_hop == g and s.synchronized == 14


def test_plot_sweep_writes_png(tmp_path, small):
    sw, proto = small
    rows = [run_trial(Context(sw, proto), t) for t in range(5)]
    rows[0] = replace(rows[0], synchronized=False, settling_step=None)
    plot_sweep(rows, tmp_path / "p.png", {"growth_rate": 3.0}, title="t")
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    s = summarize(sw, rows)
    assert s.failed == [0] and s.synchronized == 4 and s.pass_rate == 0.8


def test_bad_jobs_and_rerun_out_of_range_are_bad_input(tmp_path, capsys):
    from delaysync.cli import main

    assert main(["sweep", "sweep-homogeneous", "--trials", "2", "--jobs", "0", "--out", str(tmp_path / "t.csv")]) == 2
    assert "--jobs" in capsys.readouterr().err
    assert main(["sweep", "sweep-homogeneous", "--trials", "3", "--rerun", "5"]) == 2
    assert "trial 5 does not exist" in capsys.readouterr().err


def test_sweep_runs_without_joblib(tmp_path, monkeypatch):
    import builtins

    from delaysync.sweep import load_sweep, run_sweep

    real_import = builtins.__import__

    def no_joblib(name, *a, **k):
        if name == "joblib" or name.startswith("joblib."):
            raise ImportError("no joblib here")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_joblib)
    sw = load_sweep("sweep-homogeneous", trials=3)
    rows = run_sweep(sw, tmp_path / "t.csv", jobs=-1)
    assert sorted(r.trial for r in rows) == [0, 1, 2] and all(r.synchronized for r in rows)


def test_names_moved_out_of_sweep_still_resolve_with_a_deprecation_warning():
    import delaysync.sweep as sweep_pkg
    from delaysync import plotting
    from delaysync.analysis import amplification

    with pytest.warns(DeprecationWarning, match="analysis.amplification"):
        assert sweep_pkg.hop_amplification is amplification.hop_amplification
    with pytest.warns(DeprecationWarning, match="plotting"):
        assert sweep_pkg.plot_sweep is plotting.plot_sweep
    with pytest.raises(AttributeError):
        sweep_pkg.no_such_name  # noqa: B018
