"""Where the batches of a sweep run: in this process, on joblib workers, or on a Dask cluster.

All three run the same pure function (:func:`~delaysync.sweep.trials.run_batch`) on the same
batches, so they give identical rows (apart from the ``seconds`` column). Batches are taken
lazily from an iterator, and at most a bounded number is in flight, so the to-do list of a
large sweep is never built in memory.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterable, Iterator
from itertools import islice

from .row import TrialRow
from .schema import SweepError
from .trials import Context, prepare_worker, run_batch

__all__ = ["iter_dask", "iter_joblib", "iter_sequential", "run_batches", "watch_parent"]

#: Batches in flight per worker (joblib's pre-dispatch, Dask's submission window).
IN_FLIGHT_PER_WORKER = 4

#: Seconds an idle joblib (loky) worker waits for work before it exits (loky's default is 300).
WORKER_IDLE_TIMEOUT = 10

#: Seconds between two looks of a worker at its parent (see :func:`watch_parent`).
PARENT_POLL = 0.5

_watched: int | None = None


def watch_parent(parent: int, poll: float = PARENT_POLL) -> None:
    """In a worker process: exit at once when the process ``parent`` is gone.

    A SIGKILLed sweep cannot shut its loky workers down, and they would keep running their batch,
    then wait for loky's idle timeout, holding the terminal's pipes. A daemon thread compares
    ``os.getppid()`` (which changes to a reaper when the parent dies) with ``parent``; it is
    started once per worker, and never in the parent itself (sequential runs).
    """
    global _watched
    if parent == os.getpid() or _watched == parent:
        return
    _watched = parent

    def _loop() -> None:
        while os.getppid() == parent:
            time.sleep(poll)
        os._exit(1)

    threading.Thread(target=_loop, name="delaysync-parent-watch", daemon=True).start()


def one_thread_per_worker() -> None:
    """In a worker process: compiled kernels on one thread (the workers already fill the cores)."""
    import sys

    numba = sys.modules.get("numba")
    if numba is not None and numba.get_num_threads() != 1:
        numba.set_num_threads(1)


def _quiet_worker() -> None:
    """In a worker: leave Ctrl-C to the parent, which stops the sweep and the workers with it.

    A terminal's Ctrl-C reaches the whole process group; a worker that took it printed a
    KeyboardInterrupt traceback of whatever it was doing (issue 17).
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _guarded_batch(parent: int, ctx: Context, batch: list[int]) -> list[TrialRow]:
    if parent != os.getpid():
        _quiet_worker()
    watch_parent(parent)
    prepare_worker(ctx)  # imports numba and loads the kernels (once per process), then one thread each
    one_thread_per_worker()
    return run_batch(ctx, batch)


def iter_sequential(ctx: Context, batches: Iterable[list[int]]) -> Iterator[list[TrialRow]]:
    """One batch after another, in this process."""
    for b in batches:
        yield run_batch(ctx, b)


def iter_joblib(ctx: Context, batches: Iterable[list[int]], jobs: int) -> Iterator[list[TrialRow]]:
    """joblib workers (``jobs``: their number, −1 all cores); in order of completion."""
    try:
        from joblib import Parallel, delayed
    except ImportError:  # joblib is optional (extra "parallel"): same batches, one after another
        yield from iter_sequential(ctx, batches)
        return
    if jobs == 1:
        yield from iter_sequential(ctx, batches)
        return
    par = Parallel(
        n_jobs=jobs,
        backend="loky",
        return_as="generator_unordered",
        pre_dispatch=f"{IN_FLIGHT_PER_WORKER}*n_jobs",
        idle_worker_timeout=WORKER_IDLE_TIMEOUT,
    )
    parent = os.getpid()
    _quiet_loky_threads()
    # workers started while SIGINT is ignored inherit that (an ignored signal survives exec), so a
    # Ctrl-C during their start-up (imports) prints no traceback from them; the parent takes it
    with _sigint_ignored():
        rows = par(delayed(_guarded_batch)(parent, ctx, b) for b in batches)  # dispatches (starts workers)
    try:
        yield from rows
    except BaseException:  # Ctrl-C, SIGTERM (the CLI turns it into an exception), or a failure
        STOPPING.set()
        _stop_workers()
        raise


@contextlib.contextmanager
def _sigint_ignored():
    on_main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if on_main else None
    try:
        yield
    finally:
        if on_main:
            signal.signal(signal.SIGINT, old)


#: Set when the sweep is being stopped (Ctrl-C, SIGTERM: :func:`stopping`); loky's manager threads
#: then race the shutdown (KeyError, BrokenProcessPool) and their tracebacks are not news.
STOPPING = threading.Event()
_LOKY_THREADS = ("ExecutorManagerThread", "QueueManagerThread", "QueueFeederThread")


def stopping() -> None:
    """Called by the CLI's signal handlers before they unwind the run."""
    STOPPING.set()


def _quiet_loky_threads() -> None:
    """Once stopping, drop the exceptions of loky's manager threads; any other thread's still print."""
    previous = threading.excepthook
    if getattr(previous, "_delaysync_quiet", False):
        return

    def hook(args) -> None:
        name = getattr(args.thread, "name", "") or ""
        if not (STOPPING.is_set() and any(k in name for k in _LOKY_THREADS)):
            previous(args)

    hook._delaysync_quiet = True
    threading.excepthook = hook


def _stop_workers() -> None:
    """Kill loky's workers now and release its semaphores (no "leaked semlock" warnings at exit)."""
    _quiet_loky_threads()
    try:
        from joblib.externals.loky import get_reusable_executor

        get_reusable_executor().shutdown(wait=True, kill_workers=True)
    except Exception:  # noqa: BLE001 - best effort on the way out; the interrupt is what matters
        pass


def iter_dask(ctx: Context, batches: Iterable[list[int]], scheduler: str) -> Iterator[list[TrialRow]]:
    """A Dask distributed cluster at ``scheduler`` (extra ``delaysync[dask]``); in order of completion."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SweepError("--scheduler needs Dask: pip install 'delaysync[dask]'") from None
    try:
        client = Client(scheduler, timeout=30)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f"--scheduler: cannot connect to {scheduler!r} ({exc})") from None
    try:
        cfut = client.scatter(ctx, broadcast=True)
        window = IN_FLIGHT_PER_WORKER * max(len(client.scheduler_info().get("workers", {})), 1)
        it = iter(batches)
        pending = as_completed([client.submit(run_batch, cfut, b, pure=False) for b in islice(it, window)])
        for fut in pending:
            yield fut.result()
            for b in islice(it, 1):
                pending.add(client.submit(run_batch, cfut, b, pure=False))
    finally:
        client.close()


def run_batches(
    ctx: Context, batches: Iterable[list[int]], jobs: int = -1, scheduler: str | None = None
) -> Iterator[list[TrialRow]]:
    """The rows of every batch, from the executor that ``jobs``/``scheduler`` choose."""
    if scheduler:
        return iter_dask(ctx, batches, scheduler)
    return iter_joblib(ctx, batches, jobs)
