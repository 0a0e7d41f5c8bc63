import os

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
os.environ.setdefault("CI", "1")

from delaysync import examples

#: the opt-out of the compiled tests: a separate no-numba job sets it (the suite then passes with skips)
NO_NUMBA_ENV = "DELAYSYNC_DISABLE_NUMBA"


def _numba_usable() -> bool:
    from delaysync.simulation.engines.compiled import common as compiled_common

    return compiled_common.numba is not None


#: whether the compiled engine can run here (False when numba is missing or DELAYSYNC_DISABLE_NUMBA is set)
HAVE_NUMBA = _numba_usable()


def need_numba() -> None:
    """Skip the calling test when the compiled engine cannot run (only reachable with the opt-out set)."""
    if not HAVE_NUMBA:
        pytest.skip(f"the compiled engine needs numba ({NO_NUMBA_ENV} is set)")


def pytest_configure(config):
    """Refuse to run without numba unless asked to: the compiled tests would skip and the suite stay green.

    numba is a core dependency, and about ten test files exercise the compiled engine only when it
    imports; a broken or missing numba made them skip silently (issue 16). Set
    ``DELAYSYNC_DISABLE_NUMBA=1`` to run the suite on the numpy engine alone, with those skips.
    """
    if os.environ.get(NO_NUMBA_ENV, "").strip() not in ("", "0"):
        return
    from delaysync.simulation.engines.compiled import common as compiled_common

    if not HAVE_NUMBA:
        raise pytest.UsageError(
            f"numba cannot be imported ({compiled_common.NUMBA_ERROR}): the compiled-engine tests would be "
            f"skipped. Install numba (a core dependency), or set {NO_NUMBA_ENV}=1 for a no-numba run with skips."
        )


# the paper's Example 1 (delaysync.examples is the one copy of the paper's numbers)
EX1_A, EX1_B, EX1_C, EX1_K, EX1_H = (
    examples.matrix(M) for M in (examples.EX1_A, examples.EX1_B, examples.EX1_C, examples.EX1_K, examples.EX1_H)
)


@pytest.fixture
def ex1_agent():
    from delaysync import Agent

    return Agent(EX1_A, EX1_B, EX1_C)


@pytest.fixture
def ex1_protocol(ex1_agent):
    from delaysync import design

    return design(ex1_agent, K=EX1_K, H=EX1_H)


def random_assumption1_agent(rng, full_state=False):
    """A random (A, B, C) satisfying Assumption 1 with modes on the unit circle, at −1 and a
    Jordan block at 1, mixed by a random similarity."""
    from delaysync import Agent

    blocks = []
    kinds = rng.permutation(["rot", "minus1", "jordan", "stable"])[: rng.integers(1, 4)]
    for kd in kinds:
        if kd == "rot":
            th = rng.uniform(0.1, np.pi - 0.1)
            blocks.append(np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]))
        elif kd == "minus1":
            blocks.append(np.array([[-1.0]]))
        elif kd == "jordan":
            blocks.append(np.array([[1.0, 1.0], [0.0, 1.0]]))
        else:
            blocks.append(np.array([[rng.uniform(-0.9, 0.9)]]))
    n = sum(b.shape[0] for b in blocks)
    J = np.zeros((n, n))
    o = 0
    for b in blocks:
        J[o : o + b.shape[0], o : o + b.shape[0]] = b
        o += b.shape[0]
    T = rng.standard_normal((n, n)) + 2 * np.eye(n)
    A = T @ J @ np.linalg.inv(T)
    m = int(rng.integers(1, 3))
    B = rng.standard_normal((n, m))
    C = np.eye(n) if full_state else rng.standard_normal((int(rng.integers(1, 3)), n))
    return Agent(A, B, C)


def kill_a_worker_during(client, task_name: str, delay: float = 0.3):
    """Start a thread that SIGKILLs the worker process running a task whose key contains ``task_name``.

    Returns (thread, killed): ``killed`` gets the pid once a worker was killed (Dask's nanny restarts it).
    """
    import signal
    import threading
    import time

    pids = client.run(os.getpid)
    killed: list = []

    def killer():
        t_end = time.time() + 300
        while time.time() < t_end and not killed:
            busy = [w for w, tasks in client.processing().items() if any(task_name in str(t) for t in tasks)]
            if busy:
                time.sleep(delay)
                pid = pids.get(busy[0])
                if pid is not None:
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                return
            time.sleep(0.02)

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    return th, killed


@pytest.fixture(scope="session")
def dask_cluster():
    """(LocalCluster, Client) of 2 worker processes, one per test process (xdist worker), shared by the
    cluster tests. ``dashboard_address=":0"``: a free port — None still binds 8787, and two test
    processes starting a cluster at once then failed ("Port 8787 is already in use")."""
    dd = pytest.importorskip("distributed")
    pytest.importorskip("numba")
    with dd.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cl:
        with dd.Client(cl) as client:
            yield cl, client


def assert_unchanged_when_a_worker_dies(client, task_name: str, ref, run, delay: float = 0.3) -> None:
    """``run()`` on the cluster of ``client`` while a worker running ``task_name`` is killed: a worker
    really died, and the final errors, the per-step maximum and the verdict's message are ``ref``'s."""
    th, killed = kill_a_worker_during(client, task_name, delay)
    got = run()
    th.join(5)
    assert killed, "no worker was killed while the run's tasks ran"
    assert np.array_equal(ref.errors_final, got.errors_final, equal_nan=True)
    assert np.array_equal(ref.max_error, got.max_error, equal_nan=True)
    assert ref.message == got.message
