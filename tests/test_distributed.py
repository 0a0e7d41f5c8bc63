"""Issue 19: one run over a Dask cluster (``simulate(..., scheduler=...)``, ``run --scheduler``).

The distributed run must give bitwise the one-process results (the same verdict, the same JSON
keys), also when a worker is killed mid-run (Dask reruns its tasks); bad values exit 2 naming the
option before any work.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from delaysync import Agent, Exosystem, design, random_tree, simulate
from delaysync.errors import DelaysyncError
from delaysync.simulation import cluster as cluster_mod
from delaysync.simulation import distributed

from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K, assert_unchanged_when_a_worker_dies

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("errors_final", "max_error", "errors", "states", "outputs")


def _cli(*args, timeout=600):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    return subprocess.run([sys.executable, "-m", "delaysync", *args], capture_output=True, text=True, env=env,
                          timeout=timeout)  # fmt: skip


@pytest.mark.parametrize("bad", ["local:0", "local:-1", "local:x", "local:", ""])
def test_bad_scheduler_values(bad):
    with pytest.raises(DelaysyncError, match="scheduler"):
        distributed.parse_scheduler(bad)


def test_cli_local0_exits_2_before_work():
    r = _cli("run", "paper-ex1-case3", "--json", "--scheduler", "local:0")
    assert r.returncode == 2 and "--scheduler" in r.stderr and "Traceback" not in r.stderr
    assert r.stdout == ""


@pytest.mark.slow
def test_cli_unreachable_exits_2():
    r = _cli("run", "paper-ex1-case3", "--json", "--scheduler", "tcp://127.0.0.1:9")
    assert r.returncode == 2 and "--scheduler" in r.stderr and "cannot connect" in r.stderr


@pytest.fixture(scope="module")
def cluster(dask_cluster):
    return dask_cluster


def _problem(N=20_000):
    protocol = design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H)
    exo = Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])
    return random_tree(N, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=1), protocol, exo


@pytest.mark.slow
def test_distributed_bitwise_one_process(cluster):
    _, client = cluster
    tree, protocol, exo = _problem(5000)
    kw = dict(record=[1, 17, 5000], record_errors=True, seed=3, initial={"17": [1.0, -2.0, 0.5]}, initial_scale=2.0)
    a = simulate(tree, protocol, exo, 150, engine="compiled", **kw)
    b = simulate(tree, protocol, exo, 150, scheduler=client, **kw)
    for k in KEYS:
        assert np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True), k
    sa, sb = (dict(x.summary()) if isinstance(x.summary(), dict) else x.summary().to_dict() for x in (a, b))
    assert sa.keys() == sb.keys()
    assert (a.verdict.status, a.settling_step) == (b.verdict.status, b.settling_step)

    # an ideal [links] table runs on the cluster too (it raised TypeError: with_links without the tree)
    c = simulate(tree, protocol, exo, 150, scheduler=client, links={"jitter": [0, 0], "loss": 0.0}, **kw)
    assert np.array_equal(c.errors_final, a.errors_final, equal_nan=True) and c.verdict.status == a.verdict.status
    # the same JSON keys as one process with that table, the predicted floor included (it was missing)
    d = simulate(tree, protocol, exo, 150, engine="compiled", links={"jitter": [0, 0], "loss": 0.0}, **kw)
    assert c.to_dict().keys() == d.to_dict().keys()
    assert c.extra["predicted_error_floor"] == d.extra["predicted_error_floor"]


@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("DELAYSYNC_PROCESS_TESTS", "") != "1",
    reason="kills a Dask worker; its killer thread outlived the test on a loaded machine: run with "
    "DELAYSYNC_PROCESS_TESTS=1",
)
def test_worker_killed_mid_run_same_result(cluster):
    """Kill one worker process while the chunk tasks run: Dask reruns them, the result is unchanged."""
    cl, client = cluster
    tree, protocol, exo = _problem(200_000)
    ref = simulate(tree, protocol, exo, 200, engine="compiled")
    run = lambda: simulate(tree, protocol, exo, 200, scheduler=client)  # noqa: E731
    assert_unchanged_when_a_worker_dies(client, "forest", ref, run, delay=0.5)


@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("DELAYSYNC_PROCESS_TESTS", "") != "1",
    reason="starts a LocalCluster from the CLI; it ran past 150 s on a loaded machine: run with "
    "DELAYSYNC_PROCESS_TESTS=1",
)
def test_cli_local2_same_json(tmp_path):
    text = (ROOT / "benchmarks" / "million.toml").read_text().replace("agents = 1000000", "agents = 3000")
    f = tmp_path / "s.toml"
    f.write_text(text)
    # the cluster runs the compiled lane kernels: bitwise the one-process compiled run (at 3 000 agents
    # engine="auto" would pick the numpy engine, which agrees only to rounding)
    a = _cli("run", str(f), "--json", "--engine", "compiled")
    b = _cli("run", str(f), "--json", "--scheduler", "local:2")
    assert a.returncode == b.returncode and b.stderr.strip() == "" or "Traceback" not in b.stderr
    ja, jb = json.loads(a.stdout), json.loads(b.stdout)
    assert ja.keys() == jb.keys()
    skip = {"simulate_seconds", "setup_seconds", "engine"}
    assert {k: v for k, v in ja.items() if k not in skip} == {k: v for k, v in jb.items() if k not in skip}


def test_cluster_too_small_is_refused():
    """A task that cannot fit the largest worker's memory limit: refused before any task runs."""

    class FakeClient:
        def submit(self, *a, **k):  # pragma: no cover - must not be reached
            raise AssertionError("work was submitted")

        def scheduler_info(self):
            return {"workers": {"w1": {"memory_limit": 2**28}, "w2": {"memory_limit": 2**28}}}

    from delaysync.simulation.engines import MemorySpec

    conn = distributed.LocalRun(FakeClient(), owned=False)
    spec = MemorySpec(10**8, 200, 3, 6, 1, 3, 10, 10)
    with pytest.raises(DelaysyncError, match="scheduler: a task of this run needs about"):
        distributed.check_cluster_memory(conn, spec, 2)


def test_lost_scattered_data_is_sent_again():
    """A task whose scattered arrays went down with a worker (Dask forgets it): the driver resubmits it,
    and gives up with an error naming the scheduler after RESUBMITS tries."""
    dd = pytest.importorskip("distributed")
    from distributed.client import FutureCancelledError

    class Lost:
        def result(self):
            raise FutureCancelledError("k", reason="already forgotten")

    class Done:
        def result(self):
            return {"ok": 1}

    calls = []
    got = distributed._result(Lost(), 3, lambda t: calls.append(t) or (Lost() if len(calls) < 2 else Done()))
    assert got == {"ok": 1} and calls == [3, 3]
    with pytest.raises(DelaysyncError, match="scheduler: task 2 was lost"):
        distributed._result(Lost(), 2, lambda t: Lost())
    assert dd is not None


def test_local_cluster_starts_beside_the_caller_and_a_failed_start_names_the_option(monkeypatch):
    """``local:W`` returns before the cluster is up (the driver plans meanwhile); a start that fails
    is one error naming the option where the client is first needed, and closing it is quiet."""
    import threading

    gate = threading.Event()
    calls = []

    def start(W):
        calls.append(W)
        gate.wait(5)
        raise OSError("no ports left")

    monkeypatch.setattr(cluster_mod, "_start_local", start)
    conn = distributed.connect("local:3", "--scheduler")
    assert calls == [3] or calls == []  # the thread may not have begun yet: connect did not wait
    view = distributed.connect(conn, "scheduler")  # a caller's run: a view that neither waits nor closes
    gate.set()
    with pytest.raises(DelaysyncError, match=r"^--scheduler: cannot start a local cluster of 3 workers \(OSError"):
        _ = view.client
    conn.close()  # nothing was started: no error
    assert calls == [3]


def test_warm_up_loads_the_models_kernels():
    """The warm-up task leaves the lane kernels of the run's models loaded in the worker's process."""
    from delaysync.closedloop import Group
    from delaysync.simulation.distributed_tasks import warm
    from delaysync.simulation.engines.compiled import lanes

    pytest.importorskip("numba")
    _, protocol, _ = _problem(10)
    models = [(protocol.agent, protocol.controller)]
    lanes._KERNELS.clear()
    warm(models, False, 1)
    assert len(lanes._KERNELS) == 1
    mod = next(iter(lanes._KERNELS.values()))
    groups = [Group(a, k, np.zeros(0, np.int64)) for a, k in models]
    assert lanes.get_kernel(groups, False, 1) is mod  # the forest task finds it: nothing loads twice


def test_a_chunks_arrays_rebuild_its_path_delays_and_inflows():
    """A chunk is sent its local parents and delays, κ_ir and the inflow index only for its roots: the
    worker's rebuild gives the tree's own κ_ir and the parent of every root (independent of the cut)."""
    pytest.importorskip("numba")
    from delaysync.simulation.distributed_tasks import _forest_reads

    tree = random_tree(30_000, delay=[0, 9], protocol_delay=[1, 4], root_delay=3, seed=4)
    task, nchunk = distributed._split(tree, 2)
    local = np.empty(tree.n_agents, np.int32)
    seen = np.zeros(tree.n_agents, bool)
    for t in range(nchunk + 1):
        fa = distributed._forest_args(tree, task, t, tree.path_delays, None, np.zeros(0, np.int64), None, local)
        ids = np.flatnonzero(task == t)
        assert (fa["ids"] is None) == (t > 0) and fa["parent"].size == ids.size
        pd, ext = _forest_reads(fa)
        assert np.array_equal(pd, tree.path_delays[ids])
        outside = fa["parent"] < 0
        roots = ids[outside & (ids > 0)]
        assert np.array_equal(fa["need"][ext[outside & (ids > 0)]], tree.parent[roots])
        assert np.all(ext[~outside] == -1) and (ext[0] == -2) == (ids[0] == 0)
        seen[ids] = True
    assert seen.all()


def test_a_tasks_recorded_agents_are_found_whichever_side_is_searched():
    """``rec`` of a task: (local position, record row) of every recorded agent in it, each once — with a
    few recorded agents (searched among the task's ids) and with every agent (the other way round)."""
    pytest.importorskip("numba")
    tree = random_tree(5_000, delay=[1, 5], seed=2)
    task, nchunk = distributed._split(tree, 2)
    local = np.empty(tree.n_agents, np.int32)
    rng = np.random.default_rng(5)
    for rec_idx in (rng.permutation(tree.n_agents)[:7], rng.permutation(tree.n_agents), np.array([0, 4_999])):
        rows = 0
        for t in range(nchunk + 1):
            fa = distributed._forest_args(tree, task, t, tree.path_delays, None, rec_idx, None, local)
            ids = np.flatnonzero(task == t)
            j, r = fa["rec"]
            want = np.flatnonzero(np.isin(rec_idx, ids))  # the record rows whose agent is in task t
            assert np.array_equal(np.sort(r), want) and np.array_equal(ids[j], rec_idx[r])
            assert np.all(np.diff(j) > 0)  # in the task's order
            rows += r.size
        assert rows == rec_idx.size


def test_the_warm_up_forest_is_a_chain_with_the_runs_array_types():
    """The warm-up's tiny forest runs through the forest task (every helper a chunk calls) with the
    types of this run's chunks, and its chain tracks the exosystem like one process's path would."""
    pytest.importorskip("numba")
    from delaysync.closedloop import make_groups
    from delaysync.simulation.distributed_tasks import forest_task
    from delaysync.simulation.engines import EngineInput

    tree, protocol, exo = _problem(3000)
    groups = make_groups(tree, protocol)
    T = 400
    xr = exo.trajectory(0, T + 1)
    inp = EngineInput(tree, groups, None, xr, xr @ exo.C.T, T, False, "zero", np.zeros(0, np.int64), False)
    plan = distributed._plan(inp, 2, 0, None)
    common, fa, x0 = distributed._tiny_forest(tree, plan)
    chunk = distributed._forest_args(tree, plan.task, 1, plan.pd, None, np.zeros(0, np.int64), None,
                                     np.empty(tree.n_agents, np.int32))  # fmt: skip
    for key in ("parent", "delay", "protocol_delay", "roots", "outside"):
        assert fa[key].dtype == chunk[key].dtype, key
    from delaysync.simulation.engines.compiled.common import numba

    threads = numba.get_num_threads()
    try:
        out = forest_task(common, fa, x0, None)  # (a worker's: it sets one numba thread)
    finally:
        numba.set_num_threads(threads)  # the rest of this process's tests keep theirs
    assert out["ef"].shape == (16,) and np.all(out["ef"] < 1e-6)  # a 16-agent chain from zero states settles


@pytest.mark.slow
def test_a_script_without_the_main_guard_is_told_to_add_it(tmp_path):
    """A script that starts a local cluster at its top level: its spawned workers import it again and
    Dask says only "Nanny failed to start"; the error names the guard the script lacks."""
    script = tmp_path / "unguarded.py"
    script.write_text(
        "from delaysync import Agent, Exosystem, design, random_tree, simulate\n"
        "from delaysync.examples import example1_agent\n"
        "a = example1_agent()\n"
        "p = design(a, 'partial-state')\n"
        "simulate(random_tree(50, delay=2, seed=0), p, Exosystem(a.A, a.C, [0.3, 0.1, 0.1]), 20, scheduler='local:1')\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode != 0
    last = r.stderr.strip().splitlines()[-1]
    assert "scheduler: cannot start a local cluster of 1 worker (" in last
    assert 'if __name__ == "__main__":' in last and str(script) in last
