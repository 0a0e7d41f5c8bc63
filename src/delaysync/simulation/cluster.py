"""Reaching a Dask cluster for one run (``--scheduler ADDRESS | local:W``): the option checked, the
client connected — or a local cluster started beside the caller — and the workers warmed up.

A bad value names the option (``--scheduler`` from the command line, ``scheduler`` from Python) and
fails before any work; :mod:`.distributed` runs the tasks on what :func:`connect` returns.
"""

from __future__ import annotations

import warnings

from ..errors import DelaysyncError

__all__ = ["parse_scheduler", "connect", "warm_workers", "LocalRun"]


def parse_scheduler(spec, what: str = "scheduler"):
    """``("local", W)`` for ``"local:W"`` (W ≥ 1), ``("address", spec)`` for an address, or the Client itself."""
    if isinstance(spec, LocalRun):
        return ("conn", spec)
    if not isinstance(spec, str):
        if hasattr(spec, "submit") and hasattr(spec, "scheduler_info"):
            return ("client", spec)
        raise DelaysyncError(f"{what} must be an address, 'local:W' or a dask Client; got {spec!r}")
    text = spec.strip()
    if text.startswith("local"):
        _, _, w = text.partition(":")
        try:
            W = int(w)
        except ValueError:
            W = -1
        if W < 1 or str(W) != w.strip():
            raise DelaysyncError(f"{what}: 'local:W' needs a whole number of workers W ≥ 1; got {spec!r}")
        return ("local", W)
    if not text:
        raise DelaysyncError(f"{what}: empty address")
    return ("address", text)


class LocalRun:
    """A connected client (and the LocalCluster it started, closed with it).

    A ``local:W`` cluster is started on a thread (:meth:`starting`): the driver reads the scenario,
    builds the tree and plans the run while the W worker processes start (≈ 1 s), and waits for
    them only when it first needs the client.
    """

    def __init__(self, client, cluster=None, owned: bool = True, what: str = "scheduler"):
        self._client, self._cluster, self.owned, self.what = client, cluster, owned, what
        self._start = None  # (thread, box, W) while a local cluster is starting
        self._of = None  # the run this one is a view of

    @classmethod
    def starting(cls, W: int, what: str) -> LocalRun:
        """A LocalCluster of ``W`` one-thread workers started on a thread (joined by :attr:`client`)."""
        import threading

        run = cls(None, None, owned=True, what=what)
        box: dict = {}

        def start():
            try:
                box["cluster"], box["client"] = _start_local(W)
            except BaseException as exc:  # re-raised, naming ``what``, where the client is first needed
                box["error"] = exc
                return
            try:
                preload_workers(box["client"])
            except Exception:  # pragma: no cover - a warm-up only: the run loads what it needs anyway
                pass

        th = threading.Thread(target=start, name="delaysync-local-cluster", daemon=True)
        th.start()
        run._start = (th, box, W)
        return run

    def _join(self) -> None:
        if self._of is not None:
            self._client, self._cluster, self._of = self._of.client, self._of.cluster, None
        if self._start is None:
            return
        th, box, W = self._start
        th.join()
        if "error" in box:  # kept: every later use fails the same way
            exc = box["error"]
            raise DelaysyncError(
                f"{self.what}: cannot start a local cluster of {W} worker{'s' * (W != 1)} ({type(exc).__name__}: {exc})"
                + _guard_hint(exc)
            ) from None
        self._start = None
        self._cluster, self._client = box["cluster"], box["client"]

    @property
    def client(self):
        self._join()
        return self._client

    @property
    def cluster(self):
        self._join()
        return self._cluster

    def close(self) -> None:
        if not self.owned:
            return
        try:
            self._join()
        except DelaysyncError:
            return  # nothing was started
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()

    @property
    def pending(self) -> bool:
        """A local cluster is still being started (on its thread; not joined yet)."""
        return self._start is not None or (self._of is not None and self._of.pending)

    def expected_workers(self) -> int:
        """W of a local cluster still starting (without waiting for it), else the workers connected now."""
        if self._start is not None:
            return int(self._start[2])
        if self._of is not None:
            return self._of.expected_workers()
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def worker_memory(self) -> list[int]:
        info = self.client.scheduler_info().get("workers", {})
        return [int(w.get("memory_limit") or 0) for w in info.values()]


def _guard_hint(exc: BaseException) -> str:
    """Why a script's local cluster may not start: its workers, spawned, import the script again.

    A worker process of a LocalCluster starts by importing the caller's main module (the
    ``spawn`` method of :mod:`multiprocessing`); a script that calls ``simulate(...,
    scheduler="local:W")`` at its top level then starts a cluster inside each worker, which
    multiprocessing refuses, and all the caller sees is Dask's "Nanny failed to start".
    """
    import sys

    main = sys.modules.get("__main__")
    if "Nanny failed to start" not in str(exc) or not getattr(main, "__file__", None):
        return ""
    return (
        f"; if {main.__file__} calls simulate at its top level, put that code under "
        "'if __name__ == \"__main__\":' (the workers import the script again)"
    )


def _start_local(W: int):
    """(LocalCluster, Client) of ``W`` one-thread worker processes, their chatter silenced."""
    import logging

    from distributed import Client, LocalCluster

    # the nannies' start-up and shut-down chatter (stderr) is not the user's concern
    logging.getLogger("distributed").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # dashboard port in use etc.
        cluster = LocalCluster(
            n_workers=W, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=logging.ERROR
        )
    try:
        return cluster, Client(cluster)
    except BaseException:
        cluster.close()
        raise


def connect(spec, what: str = "scheduler", timeout: float = 10.0) -> LocalRun:
    """Connect to ``spec`` (see :func:`parse_scheduler`) before any work; a bad value names ``what``.

    ``local:W`` returns at once: the cluster starts on a thread while the caller goes on
    (:meth:`LocalRun.starting`); an address is reached here, so an unreachable one fails before any work.
    """
    kind, val = parse_scheduler(spec, what)
    if kind == "conn":  # a view that does not close it (nor wait for a local cluster still starting)
        view = LocalRun(None, owned=False, what=val.what)
        view._of = val
        return view
    if kind == "client":
        return LocalRun(val, owned=False, what=what)
    try:
        from distributed import Client
    except ImportError:
        raise DelaysyncError(f"{what} needs Dask: pip install 'delaysync[dask]'") from None
    if kind == "local":
        return LocalRun.starting(val, what)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            client = Client(val, timeout=timeout)
    except Exception as exc:
        raise DelaysyncError(f"{what}: cannot connect to {val!r} ({type(exc).__name__}: {exc})") from None
    return LocalRun(client, what=what)


def preload_workers(client) -> None:
    """Import the forest engine and numba on every worker as soon as the cluster is up (≈ 0.7 s each).

    The driver is then still reading the scenario and designing (one core), so the import costs the
    run nothing; later it would compete with the plan, the draws and the cutting for both cores.
    Fire and forget: nothing waits for it, and a worker that never ran it imports on its first task.
    """
    from distributed import fire_and_forget

    from .distributed_tasks import preload

    for addr in client.scheduler_info().get("workers", {}):
        fire_and_forget(client.submit(preload, workers=[addr], allow_other_workers=False, pure=False))


def spread(client, k: int) -> dict:
    """Where chunk ``k`` (1, 2, …) should run: worker (k − 1) mod W, others allowed (a lost worker's share moves).

    Left to itself the scheduler puts a chunk where most of its inputs lie (the draws' rows), which
    piled three chunks of four on one worker in one run of ``local:2`` (30 s instead of 24), and
    did not steal them back.
    """
    addrs = sorted(client.scheduler_info().get("workers", {}))
    if not addrs:
        return {}
    return {"workers": [addrs[(k - 1) % len(addrs)]], "allow_other_workers": True}


def warm_workers(client, models, hetero: bool, nsig: int, forest=None) -> list:
    """One task per worker loading the lane kernels of ``models`` (and running the tiny ``forest``,
    see :func:`.distributed_tasks.warm`) while the driver cuts and sends.

    The top's forest task would otherwise load them first, and every chunk waits on the top.
    The futures are released once the run is merged (a lost worker's warm-up may run elsewhere: harmless).
    """
    from .distributed_tasks import warm

    futs = []
    for addr in client.scheduler_info().get("workers", {}):
        kw = {"workers": [addr], "allow_other_workers": True, "pure": False}
        futs.append(client.submit(warm, models, bool(hetero), int(nsig), forest, **kw))
    return futs
