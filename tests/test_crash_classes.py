"""Issue 17, "what breaks": the last crash classes, each seen failing on delaysync 0.2.

Each test names the reproducer it holds; all are bad input (exit 2, one line naming the file,
field or argument) or a clean recovery, never exit 3 or a traceback.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from delaysync.cli import main


def _builtin(name: str = "paper-ex1-case1") -> str:
    from delaysync.io.scenario import builtin_text

    return builtin_text(name)


def _cli(capsys, *args):
    code = main([str(a) for a in args])
    return code, capsys.readouterr()


# -- scenario and sweep files: regular files only, size-capped ---------------------------------------


@pytest.mark.parametrize("command", ["run", "check", "sweep"])
def test_a_device_file_is_refused_without_reading_it(capsys, command):
    """`delaysync run /dev/zero` read without a cap (MemoryError, exit 3, or all RAM)."""
    code, o = _cli(capsys, command, "/dev/zero")
    assert code == 2
    assert "/dev/zero" in o.err and "regular file" in o.err and len(o.err.strip().splitlines()) == 1


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_refused_instead_of_hanging(tmp_path):
    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    p = subprocess.run(
        [sys.executable, "-m", "delaysync", "run", str(fifo)], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 2, p.stderr
    assert str(fifo) in p.stderr and "regular file" in p.stderr


def test_an_oversized_scenario_file_is_refused(tmp_path, capsys):
    from delaysync.io.toml import MAX_TOML_BYTES

    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:  # sparse: costs no disk
        fh.truncate(MAX_TOML_BYTES + 1)
    code, o = _cli(capsys, "run", big)
    assert code == 2 and str(big) in o.err and "MiB" in o.err
    ok = tmp_path / "ok.toml"
    ok.write_text(_builtin())
    code, o = _cli(capsys, "check", ok)
    assert code == 0, o.err


# -- the memory check honours RLIMIT_AS and cgroup limits ----------------------------------------------

BIG = """
name = "big"
[agent]
A = [[0.5, 1.0, 1.0], [0.0, 0.8660254037844386, -0.5], [0.0, 0.5, 0.8660254037844386]]
B = [[1.0], [1.0], [0.0]]
C = [[1.0, 0.0, 1.0]]
[exosystem]
A = [[0.5, 1.0, 1.0], [0.0, 0.8660254037844386, -0.5], [0.0, 0.5, 0.8660254037844386]]
C = [[1.0, 0.0, 1.0]]
x0 = [0.3, 0.1, 0.1]
[network]
generator = "random"
agents = 4000000
delay = [1, 40]
[protocol]
kind = "partial-state"
K = [[0.0695, 1.7625, 1.2051]]
H = [[1.4327], [0.4143], [0.6993]]
[simulation]
steps = 100
"""


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_AS and /proc are Linux's")
def test_a_run_over_rlimit_as_is_refused_up_front(tmp_path):
    """Under `ulimit -v 3000000` this 4-million-agent run exited 3 (MemoryError) after 25 s."""
    import resource

    f = tmp_path / "big.toml"
    f.write_text(BIG)
    limit = 3 * 2**30

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    p = subprocess.run(
        [sys.executable, "-m", "delaysync", "run", str(f), "--engine", "numpy", "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=cap,
    )
    assert p.returncode == 2, p.stderr
    assert "GiB" in p.stderr and "available" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def _fake_cgroup(tmp_path, monkeypatch, proc_lines: str, files: dict):
    from delaysync.simulation import memory

    root = tmp_path / "cgroup"
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    proc = tmp_path / "proc_cgroup"
    proc.write_text(proc_lines)
    monkeypatch.setattr(memory, "CGROUP_ROOT", str(root))
    monkeypatch.setattr(memory, "PROC_CGROUP", str(proc))
    return memory


def test_cgroup_v2_limit_counts(tmp_path, monkeypatch):
    m = _fake_cgroup(
        tmp_path,
        monkeypatch,
        "0::/job/step\n",
        {
            "job/memory.max": f"{6 * 2**30}\n",
            "job/memory.current": f"{1 * 2**30}\n",
            "job/step/memory.max": "max\n",
            "job/step/memory.current": f"{2**20}\n",
        },
    )
    assert m.cgroup_available() == 5 * 2**30  # the tightest level: the parent's 6 GiB minus its 1 GiB
    assert m.available_memory() <= 5 * 2**30


def test_cgroup_v1_limit_counts(tmp_path, monkeypatch):
    m = _fake_cgroup(
        tmp_path,
        monkeypatch,
        "4:memory:/box\n0::/\n",
        {
            "memory/box/memory.limit_in_bytes": f"{2 * 2**30}\n",
            "memory/box/memory.usage_in_bytes": f"{2**29}\n",
            "memory/memory.limit_in_bytes": "9223372036854771712\n",  # v1's "unlimited"
            "memory/memory.usage_in_bytes": f"{2**33}\n",
        },
    )
    assert m.cgroup_available() == 2 * 2**30 - 2**29


def test_no_cgroup_files_means_no_cgroup_limit(tmp_path, monkeypatch):
    m = _fake_cgroup(tmp_path, monkeypatch, "0::/\n", {})
    assert m.cgroup_available() is None


def test_a_cgroup_limit_refuses_a_scenario_with_exit_2(tmp_path, monkeypatch, capsys):
    _fake_cgroup(tmp_path, monkeypatch, "0::/\n", {"memory.max": f"{2**30}\n", "memory.current": f"{2**29}\n"})
    f = tmp_path / "big.toml"
    f.write_text(BIG)
    code, o = _cli(capsys, "check", f)
    assert code == 2 and "0.5 GiB is available" in o.err


# -- sweeps: names and resumed rows ------------------------------------------------------------------------

TINY = """
name = "{name}"
base = "paper-ex1-case3"
trials = {trials}
seed = 5
batch = 2
[ranges]
generator = "path"
agents = [2, 4]
delay = [1, 3]
"""


def _tiny(tmp_path, name="tiny", trials=4):
    import tomli_w

    f = tmp_path / "s.toml"
    f.write_text(TINY.format(name="X", trials=trials).replace('"X"', tomli_w.dumps({"n": name})[4:].strip()))
    return f


@pytest.mark.parametrize("name", ["-rf", "--out", "a\u202ecod.exe", "tab\there", "bell\x07", "zw\u200bsp", "x\x7f"])
def test_a_sweep_name_with_a_leading_dash_control_or_bidi_character_is_refused(tmp_path, monkeypatch, capsys, name):
    monkeypatch.chdir(tmp_path)
    f = _tiny(tmp_path, name=name)
    code, o = _cli(capsys, "sweep", f, "--jobs", "1", "--json")
    assert code == 2 and "sweep.name" in o.err and len(o.err.strip().splitlines()) == 1, o.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def _edit_table(path, edit):
    import csv

    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    fields = list(rows[0])
    edit(rows)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda rows: rows[0].update(trial="-3"), "trial -3"),
        (lambda rows: rows[1].update(seed=str(int(rows[1]["seed"]) + 1)), "seed"),
        (lambda rows: rows[1].update(state_seed="12345"), "seed"),
    ],
)
def test_resume_refuses_rows_that_are_not_this_sweeps_trials(tmp_path, capsys, edit, needle):
    f = _tiny(tmp_path, trials=3)
    out = tmp_path / "t.csv"
    assert _cli(capsys, "sweep", f, "--out", out, "--jobs", "1", "--trials", "2")[0] == 0
    _edit_table(out, edit)
    code, o = _cli(capsys, "sweep", f, "--out", out, "--resume", "--jobs", "1")
    assert code == 2 and needle in o.err and str(out) in o.err and len(o.err.strip().splitlines()) == 1, o.err


# -- output folders: checked the way the write will happen ---------------------------------------------


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc")
@pytest.mark.parametrize("plot", [False, True])
def test_an_output_in_a_folder_that_refuses_new_files_is_refused_before_simulating(monkeypatch, capsys, plot):
    """/proc passes os.access(W_OK) but refuses new files: 0.2 simulated first, then failed."""
    from delaysync.io.scenario import Scenario

    def boom(*a, **k):
        raise AssertionError("simulated before checking the output folder")

    monkeypatch.setattr(Scenario, "simulate", boom)
    args = ["--plot", "/proc/x.png"] if plot else ["--out", "/proc/x.npz"]
    code, o = _cli(capsys, "run", "paper-ex1-case1", *args)
    assert code == 2 and "/proc" in o.err and ("--plot" if plot else "--out") in o.err, o.err


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc")
def test_a_sweep_table_in_a_folder_that_refuses_new_files_is_refused_up_front(monkeypatch, capsys):
    from delaysync.io.scenario import Scenario

    def boom(*a, **k):
        raise AssertionError("designed before checking the output folder")

    monkeypatch.setattr(Scenario, "design", boom)
    code, o = _cli(capsys, "sweep", "sweep-homogeneous", "--out", "/proc/x.csv", "--jobs", "1")
    assert code == 2 and "--out" in o.err and "/proc" in o.err, o.err


# -- the Python API: bad arguments are refused at the boundary, naming the argument ------------------------


@pytest.fixture(scope="module")
def ex1():
    from delaysync.io.scenario import load_scenario

    sc = load_scenario("paper-ex1-case1")
    return sc, sc.design()


def _raises_naming(exc_types, needle, f):
    with pytest.raises(exc_types) as info:
        f()
    assert needle in str(info.value), str(info.value)
    assert not isinstance(info.value, (AttributeError, IndexError)), info.value


def test_simulate_names_a_missing_or_wrong_argument(ex1):
    import delaysync as ds

    sc, P = ex1
    _raises_naming(TypeError, "tree", lambda: ds.simulate(None, P, sc.exosystem, 10))
    _raises_naming(TypeError, "protocol", lambda: ds.simulate(sc.tree, None, sc.exosystem, 10))
    _raises_naming(TypeError, "exosystem", lambda: ds.simulate(sc.tree, P, None, 10))
    _raises_naming(TypeError, "initial", lambda: ds.simulate(sc.tree, P, sc.exosystem, 10, initial=[1, 2, 3]))
    _raises_naming(TypeError, "tree", lambda: ds.simulate(P, sc.tree, sc.exosystem, 10))


def test_certify_and_plot_name_a_missing_argument(ex1):
    import delaysync as ds
    from delaysync.plotting import plot_result

    sc, P = ex1
    _raises_naming(TypeError, "tree", lambda: ds.certify(None, P))
    _raises_naming(TypeError, "protocol", lambda: ds.certify(sc.tree, None))
    r = ds.simulate(sc.tree, P, sc.exosystem, 10, engine="numpy")
    _raises_naming(TypeError, "result", lambda: plot_result(None, sc.tree))
    _raises_naming(TypeError, "tree", lambda: plot_result(r, "not a tree"))


@pytest.mark.parametrize("gen", ["random_tree", "path_tree", "star_tree", "kary_tree"])
@pytest.mark.parametrize("seed", [-1, 1.5, "x", True])
def test_a_generator_names_a_bad_seed(gen, seed):
    import delaysync as ds
    from delaysync.errors import DelaysyncError

    _raises_naming((DelaysyncError, TypeError), "seed", lambda: getattr(ds, gen)(5, seed=seed))


def test_generators_still_take_none_ints_and_generators():
    import delaysync as ds

    a = ds.random_tree(6, delay=[1, 5], seed=3)
    b = ds.random_tree(6, delay=[1, 5], seed=np.random.default_rng(3))
    assert np.array_equal(a.parent, b.parent) and np.array_equal(a.delay, b.delay)
    ds.random_tree(6, seed=None)
    ds.random_tree(6, seed=np.int64(2**62))


def test_a_complex_model_is_refused_not_silently_made_real():
    import delaysync as ds
    from delaysync.errors import ModelError

    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B, C = np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])
    _raises_naming(ModelError, "A", lambda: ds.Agent(A * 1j, B, C))
    _raises_naming(ModelError, "C", lambda: ds.Agent(A, B, C + 0.5j))
    assert ds.Agent(A + 0j, B, C).A.dtype == np.float64  # a zero imaginary part is a real matrix


@pytest.mark.parametrize(
    "mutate",
    [
        lambda s: {"parents": s.parents.astype(float)},
        lambda s: {"parents": s.parents[:-1]},
        lambda s: {"history": s.history[:, :1]},
        lambda s: {"history": s.history[..., :1]},
        lambda s: {"history": np.full_like(s.history, np.nan)},
        lambda s: {"W": np.full_like(s.W, np.nan)},
        lambda s: {"W": s.W[:, :1]},
        lambda s: {"W": s.W.astype(complex)},
        lambda s: {"max_error": s.max_error[:3]},
        lambda s: {"step": 3.0},
        lambda s: {"step": True},
        lambda s: {"engine": None},
    ],
)
def test_a_mutated_engine_state_is_refused_naming_resume_from(ex1, mutate):
    import dataclasses

    import delaysync as ds
    from delaysync.errors import DelaysyncError

    sc, P = ex1
    r = ds.simulate(sc.tree, P, sc.exosystem, 20, keep_state=True, engine="numpy")
    bad = dataclasses.replace(r.engine_state, **mutate(r.engine_state))
    _raises_naming(
        (DelaysyncError, TypeError), "resume_from", lambda: ds.simulate(sc.tree, P, sc.exosystem, 40, resume_from=bad)
    )


def test_an_internal_invariant_is_an_internal_error_exit_3(monkeypatch, capsys):
    """compiled.py raised the bad-input DelaysyncError for broken invariants: a bug exited 2."""
    from types import SimpleNamespace

    from delaysync.errors import DelaysyncError, InternalError
    from delaysync.simulation.engines.compiled import engine as compiled

    assert issubclass(InternalError, RuntimeError) and not issubclass(InternalError, DelaysyncError)
    m = np.eye(1)
    g1 = SimpleNamespace(agent=SimpleNamespace(n=1, p=1), controller=SimpleNamespace(n_shared=1))
    g2 = SimpleNamespace(agent=SimpleNamespace(n=1, p=2), controller=SimpleNamespace(n_shared=1))
    with pytest.raises(InternalError):
        compiled.check_groups(SimpleNamespace(groups=[g1, g2], hetero=True), 1)
    del m

    def broken(*a, **k):
        raise InternalError("an invariant")

    import delaysync.io.scenario as scen

    monkeypatch.setattr(scen.Scenario, "design", broken)
    code, o = _cli(capsys, "check", "paper-ex1-case1")
    assert code == 3 and "internal error" in o.err


# -- the all-networks check on a defective model (a triple integrator) ----------------------------------

TRIPLE = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    "gains",
    [
        {},
        # pole placement imports python-control (seconds on a cold start)
        pytest.param(
            {"method": "place", "poles_K": [0.5, 0.6, 0.7], "poles_H": [0.2, 0.3, 0.4]}, marks=pytest.mark.slow
        ),
        pytest.param(
            {"method": "place", "poles_K": [0.1, 0.2, 0.3], "poles_H": [0.1, 0.2, 0.3]}, marks=pytest.mark.slow
        ),
    ],
)
def test_all_networks_on_a_triple_integrator_is_not_failed_by_round_off(gains):
    """0.2: "FAILED: ρ(M(c)) ≥ 1 from c = 1e-06 … about 1 - -2.31·c" for a valid design.

    The separation eig M(c) = F ∪ (1 − c)·eig(A) (paper, proof of Theorem 1) gives ρ(M(c)) =
    1 − c for small c here (A's only eigenvalue is 1, ρ(F) < 1): slope exactly 1.
    """
    import delaysync as ds
    from delaysync.analysis.cascade import all_networks_certificate

    P = ds.design(ds.Agent(TRIPLE, [[0.0], [0.0], [1.0]], [[1.0, 0.0, 0.0]]), **gains)
    a = all_networks_certificate(P)
    assert a.all_below_one and a.first_violation is None
    assert abs(a.slope_c0 - 1.0) < 1e-4, a.slope_c0
    assert abs(a.rho_limit_c0 - 1.0) < 1e-12


def test_all_networks_still_fails_a_loop_that_leaves_the_disc_for_small_c():
    """The structure-aware radius must not hide true instability: M(c) = 1 + c (scalar) is ≥ 1 everywhere."""
    from delaysync.analysis.cascade import LocalLoops

    loops = LocalLoops(np.array([[1.0]]), np.array([[1.0]]), None, None)
    c = np.array([1e-6, 1e-4, 0.5])
    assert np.allclose(loops.radius(c), 1.0 + c, rtol=0, atol=1e-15)
    J = np.array([[1.0, 1.0], [0.0, 1.0]])  # Jordan block pushed outward: eigenvalues 1 ± sqrt(c)
    loops = LocalLoops(J, np.array([[0.0, 0.0], [1.0, 0.0]]), None, None)
    assert np.allclose(loops.radius(c), 1.0 + np.sqrt(c), rtol=1e-9)


@pytest.mark.slow
def test_check_all_networks_cli_on_a_triple_integrator(tmp_path, capsys):
    f = tmp_path / "triple.toml"
    f.write_text(
        """
name = "triple"
[agent]
A = [[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]]
B = [[0.0], [0.0], [1.0]]
C = [[1.0, 0.0, 0.0]]
[exosystem]
A = [[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]]
C = [[1.0, 0.0, 0.0]]
x0 = [1.0, 0.1, 0.0]
[network]
generator = "path"
agents = 4
delay = 2
[protocol]
kind = "partial-state"
method = "place"
poles_K = [0.5, 0.6, 0.7]
poles_H = [0.2, 0.3, 0.4]
"""
    )
    code, o = _cli(capsys, "check", f, "--all-networks")
    assert code == 0 and "FAILED" not in o.out, o.out


# -- a large generic controller: the certificate in polynomial time of low degree ----------------------


def _padded_generic(n: int, seed: int = 0):
    """Protocol 2 of a double integrator padded to n controller states by a stable block the loop never sees."""
    import delaysync as ds
    from delaysync.design import generic_protocol

    rng = np.random.default_rng(seed)
    A, B, C = np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])
    ((_, k),) = ds.design(ds.Agent(A, B, C)).controllers()
    m = n - k.Ac.shape[0]
    Q, _ = np.linalg.qr(rng.standard_normal((m, m)))
    Ac = np.block([[k.Ac, np.zeros((k.Ac.shape[0], m))], [np.zeros((m, k.Ac.shape[0])), 0.5 * Q]])

    def pad(X):
        return np.vstack([X, 0.1 * rng.standard_normal((m, X.shape[1]))])

    def padc(X):
        return np.hstack([X, np.zeros((X.shape[0], m))])

    return generic_protocol(
        ds.Agent(A, B, C), Ac=Ac, B1=pad(k.B1), B2=pad(k.B2), Bz=pad(k.Bz), Fc=padc(k.Fc), Hc=padc(k.Hc)
    )


def test_a_large_generic_controller_is_separated_and_its_radius_matches_the_full_eigenvalues():
    """0.2 proved the separation with an (n + 1)² grid of determinants (O(n⁵): > 60 s at n = 300)."""
    from delaysync.analysis.cascade import local_loops

    P = _padded_generic(80)
    ((a, k),) = P.controllers()
    loops = local_loops(a, k)
    assert loops.separated  # the padding is invisible to the loop: F gains 0.5·Q's modes
    for c in (1e-3, 0.05, 0.25):  # (1 − c)·ρ(A) = 1 − c dominates; where it meets |0.5·Q| = 0.5, full
        full = np.max(np.abs(np.linalg.eigvals(loops.M + c * loops.NO)))  # eigvals blur the collision
        assert abs(loops.radius([c])[0] - (1.0 - c)) < 1e-12 and abs(full - (1.0 - c)) < 1e-6
    assert sorted(np.round(np.abs(loops.scaled), 9)) == [1.0, 1.0]  # G = eig(A) of the double integrator


def test_a_loop_that_does_not_separate_is_not_claimed_to():
    from delaysync.analysis.cascade import _separation

    rng = np.random.default_rng(3)
    M, NO = rng.standard_normal((6, 6)) * 0.3, rng.standard_normal((6, 6)) * 0.3
    assert _separation(M, NO) is None


def test_hop_gain_of_a_large_loop_matches_the_dense_frequency_sweep():
    from delaysync.analysis import cascade, string_stability
    from delaysync.closedloop import local_loop

    P = _padded_generic(string_stability.SCHUR_MIN + 10)
    ((a, k),) = P.controllers()
    c = 0.4
    Mc, N, O = (np.asarray(m) for m in local_loop(a, k, c))
    z = np.exp(1j * np.linspace(0.0, np.pi, 512))
    dense = max(np.linalg.norm(c * O @ np.linalg.solve(zk * np.eye(Mc.shape[0]) - Mc, N), 2) for zk in z)
    assert abs(cascade.hop_gain(a, k, c) - dense) < 1e-9 * dense


# -- a jitter window far beyond the horizon --------------------------------------------------------------


def _case_links(T):
    import delaysync as ds

    sc = ds.load_scenario("paper-ex1-case3")
    p = sc.design()
    x0 = {lab: np.random.default_rng(7).standard_normal(3) * (1 + i % 3) for i, lab in enumerate(sc.tree.labels)}
    return sc, p, x0, T


@pytest.mark.parametrize("table", [{"jitter": [0, 65536], "seed": 3}, {"jitter": [5, 2**20], "loss": 0.3, "seed": 9}])
def test_a_jitter_window_beyond_the_horizon_matches_the_independent_loop(monkeypatch, table):
    """0.2: [0, 65536] on 300 steps ran > 100 s on the numpy engine, its rings sized by hi."""
    from reference_links import reference_links

    import delaysync as ds
    from delaysync.simulation.engines import numpy_links
    from delaysync.simulation.links import Links

    sc, p, x0, T = _case_links(60)
    rings = []
    real = numpy_links._Channel

    def spy(kap, keys, hi, dim, Nn, pair=None):
        ch = real(kap, keys, hi, dim, Nn, pair)
        rings.append(ch.L)
        return ch

    monkeypatch.setattr(numpy_links, "_Channel", spy)
    res = ds.simulate(sc.tree, p, sc.exosystem, T, initial=x0, record="all", engine="numpy", links=table)
    assert rings and max(rings) <= max(sc.tree.max_delay, sc.tree.max_protocol_delay) + T + 1
    xs, _ = reference_links(
        sc.tree, Links.from_table(table), sc.agent.A, sc.agent.B, sc.agent.C, p.K, p.H, sc.exosystem.x0,
        [x0[lab] for lab in sc.tree.labels], T, "zero",
    )  # fmt: skip
    want = np.array([[xs[i][k] for i in range(sc.tree.n_agents)] for k in range(T + 1)])
    assert np.abs(res.states - want).max() <= 1e-12 * max(1.0, float(np.abs(want).max()))


def test_auto_takes_the_compiled_links_engine_for_a_wide_window(monkeypatch):
    from delaysync.simulation import engines
    from delaysync.simulation import run as simrun

    monkeypatch.setattr(engines, "compiled_loaded", lambda: False)  # a fresh process: no kernels loaded yet

    spec = engines.MemorySpec(3, 300, 3, 6, 1, 3, 2, 2)
    name, _ = simrun._choose_engine("auto", spec, 2**40, None, jitter_steps=301 * 300)
    assert name == ("compiled" if engines.compiled_available() else "numpy")
    name, _ = simrun._choose_engine("auto", spec, 2**40, None, jitter_steps=301 * 3)
    assert name == "numpy"  # a narrow window on a small run: numpy, no kernels to load


# -- extreme (allowed) generic entries: no stray warnings ---------------------------------------------------


def _generic_1e100(tmp_path):
    import tomllib

    import tomli_w

    doc = tomllib.loads(_builtin())
    Z = [[0.0] * 3 for _ in range(3)]
    doc["protocol"] = {
        "kind": "generic",
        "Ac": [[1e100, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.5]],
        "B1": [[1.0]] * 3,
        "B2": Z,
        "Bz": Z,
        "Fc": [[1e100, 0.0, 0.0]],
        "Hc": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    }
    f = tmp_path / "g.toml"
    f.write_text(tomli_w.dumps(doc))
    return f


@pytest.mark.parametrize("args", [["check"], ["check", "--all-networks"], ["run", "--engine", "numpy", "--quiet"]])
def test_generic_entries_of_1e100_give_a_verdict_without_warnings(tmp_path, capsys, args):
    """0.2 printed six numpy RuntimeWarning lines (overflow in exp/reduce) with file paths."""
    f = _generic_1e100(tmp_path)
    code, o = _cli(capsys, args[0], f, *args[1:])  # pytest turns any warning into an error (exit 3)
    assert code == 1 and o.err == "", o.err


def test_the_certificate_of_1e100_entries_warns_nothing_from_the_library(tmp_path):
    import warnings

    from delaysync.analysis import certify
    from delaysync.analysis.cascade import all_networks_certificate
    from delaysync.io.scenario import load_scenario

    sc = load_scenario(_generic_1e100(tmp_path))
    P = sc.design()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not certify(sc.tree, P).conditions_met
        assert not all_networks_certificate(P).all_below_one


# -- Ctrl-C and SIGTERM during a parallel sweep ------------------------------------------------------------


@pytest.mark.skipif(
    os.environ.get("DELAYSYNC_PROCESS_TESTS", "") != "1",
    reason="signals a parallel sweep; on a loaded machine loky's resource tracker may still print: "
    "run with DELAYSYNC_PROCESS_TESTS=1",
)
@pytest.mark.slow
@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_parallel_sweep_stops_quietly_on_ctrl_c_and_sigterm(tmp_path, signame):
    """0.2: Ctrl-C printed worker/loky thread tracebacks (17 lines); SIGTERM "leaked semlock" warnings."""
    pytest.importorskip("joblib")
    import signal
    import time

    out = tmp_path / "t.csv"
    p = subprocess.Popen(
        [sys.executable, "-m", "delaysync", "sweep", "sweep-homogeneous", "--trials", "2000", "--jobs", "2",
         "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not out.exists() and time.monotonic() < deadline:  # the table is written before the workers start
        time.sleep(0.2)
    time.sleep(3.0)  # workers starting or running
    if signame == "SIGINT":
        os.killpg(p.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole process group
    else:
        p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    time.sleep(1.0)  # loky's resource tracker reports leaks after the parent exits
    assert p.returncode == (130 if signame == "SIGINT" else 143), err
    assert err.strip().splitlines() == ["delaysync: " + ("interrupted" if signame == "SIGINT" else "terminated")], err


def test_sigterm_is_restored_after_an_in_process_main(capsys):
    import signal

    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    assert main(["examples"]) == 0
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before
