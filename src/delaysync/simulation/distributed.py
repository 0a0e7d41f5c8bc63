"""One run over a Dask cluster: the tree cut into subtrees, each a task (``simulate(..., scheduler=...)``).

The cascade only flows from parents to children, so the tree is cut as the compiled engine cuts
it for threads (:func:`~delaysync.simulation.engines.compiled.schedule.subtree_split`): a small
*top* around the root, and independent subtrees below it dealt to balanced *chunks*. Tasks:

* **draws** — the initial states, one slice of the random stream each: the driver walks the
  stream once, keeping only the generator's state at each slice (O(1) memory), and a task redraws
  its slice from that state (the same numbers as :func:`~delaysync.simulation.run.initial_states`)
  and hands each chunk its rows;
* **top** — the top as a forest (:func:`~.engines.subtree.run_forest`); it returns its agents'
  results and the full-horizon (y, ξ) rows of the top agents whose children start a chunk;
* **chunks** — each chunk's subtrees as one forest whose roots read those rows; each returns its
  agents' final errors, its per-step maximum error and its recordings.

Every agent runs exactly the compiled lane kernels' operations, so the results are bitwise those
of the one-process run; the driver merges per-agent results and the per-step maximum (a maximum,
exact in any order). Tasks are pure functions of their arguments, so Dask recomputes the ones of a
lost worker and the result does not change. The driver holds the tree (6 bytes per agent for a
compact tree), the task of each agent and the per-agent results, never the agents' states.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import DelaysyncError
from ..network.paths import subtree_sizes
from .cluster import LocalRun, connect, parse_scheduler, spread, warm_workers
from .distributed_tasks import draw_task as _draw_task
from .distributed_tasks import forest_task as _forest_task
from .distributed_tasks import pick as _pick
from .engines import EngineInput, EngineOutput

__all__ = ["parse_scheduler", "connect", "run", "warm_workers", "LocalRun", "DRAW_SLICE"]

#: agents per initial-state slice (one draw task each)
DRAW_SLICE = 1 << 22
#: chunks per worker: a lost worker's share is redone in smaller parts
CHUNKS_PER_WORKER = 2


# ---------------------------------------------------------------------------------- driver side
def _split(tree, W: int):
    """(task of every agent: 0 the top, 1.. the chunks; number of chunks).

    As :func:`~.engines.compiled.schedule.subtree_split` but lean (the driver's memory is the
    point): subtree sizes as int32, the largest subtree opened up (its children found by one scan
    of the parent array: the top holds a few dozen agents) until none exceeds N / (4 · chunks),
    then the subtrees dealt largest first onto the least loaded chunk, and one parent-first sweep
    gives every agent its subtree's task.
    """
    import heapq

    from .engines.compiled.common import numba

    parent = np.ascontiguousarray(tree.parent)
    N = parent.size
    nchunk = max(1, CHUNKS_PER_WORKER * W)
    size = subtree_sizes(parent, np.int32)
    target = max(N // (4 * nchunk), 1)
    heap = [(-int(size[0]), 0)]
    top = []
    while heap and -heap[0][0] > target and len(top) < 20_000:
        _, v = heapq.heappop(heap)
        top.append(v)
        for c in np.flatnonzero(parent == v):
            heapq.heappush(heap, (-int(size[c]), int(c)))
    roots = sorted((v for _, v in heap), key=lambda v: (-int(size[v]), v))
    load = [(0, c) for c in range(nchunk)]
    task_of_root = {}
    for r in roots:
        ld, c = heapq.heappop(load)
        task_of_root[r] = c + 1
        heapq.heappush(load, (ld + int(size[r]), c))
    size = None  # freed before the sweep
    task = np.zeros(N, np.int16)
    is_root = np.zeros(N, np.bool_)
    rs = np.asarray(roots, np.int64)
    is_root[rs] = True
    task[rs] = [task_of_root[r] for r in roots]
    _driver_kernels(numba)["sweep"](parent, is_root, task)
    return task, nchunk


_KERNELS: dict = {}


def _driver_kernels(numba) -> dict:
    """The driver's O(N) passes in numba (one scan each instead of several numpy passes of gathers)."""
    if not _KERNELS:

        @numba.njit(cache=True, nogil=True)
        def sweep(parent, is_root, task):
            for i in range(1, parent.size):
                if not is_root[i]:
                    task[i] = task[parent[i]]

        @numba.njit(cache=True, nogil=True)
        def top_parents(parent, task):
            """Which top agents (task 0) have a child in a chunk."""
            mark = np.zeros(parent.size, np.bool_)
            for i in range(1, parent.size):
                if task[i] > 0 and task[parent[i]] == 0:
                    mark[parent[i]] = True
            return mark

        @numba.njit(cache=True, nogil=True)
        def cut(parent, task, t, ids, local, lpar, outside):
            """Local ids of task t's agents ``ids`` (sorted, so parents come first) and their local
            parents (−1: none in the task); ``outside`` marks those whose parent is in another task."""
            for j in range(ids.size):
                local[ids[j]] = j
            for j in range(ids.size):
                pa = parent[ids[j]]
                if pa >= 0 and task[pa] == t:
                    lpar[j] = local[pa]
                else:
                    lpar[j] = -1
                    outside[j] = pa >= 0

        _KERNELS.update(sweep=sweep, top_parents=top_parents, cut=cut)
    return _KERNELS


#: rows drawn (and dropped) at a time while the driver walks the stream: a few MB, not a slice's 100
WALK_ROWS = 1 << 18


def _draw_plan(groups, seed):
    """Per group, the generator state at every :data:`DRAW_SLICE` rows (the stream walked once).

    The stream is walked :data:`WALK_ROWS` rows at a time: standard normals are drawn one after the
    other with nothing carried between calls, so blocks consume it exactly as one (rows, n) draw.
    """
    rng = np.random.default_rng(seed)
    plan = []
    for gi, g in enumerate(groups):
        n, rows = g.agent.n, int(g.index.size)
        for lo in range(0, rows, DRAW_SLICE):
            hi = min(rows, lo + DRAW_SLICE)
            plan.append((gi, lo, hi, rng.bit_generator.state))
            for a in range(lo, hi, WALK_ROWS):
                rng.standard_normal((min(hi, a + WALK_ROWS) - a, n))
    return plan


def _forest_args(tree, task, t: int, pd, gid, rec_idx, rows_from_top, local: np.ndarray):
    """The arrays of task ``t``'s forest (global ids sorted, so parents come first).

    ``local`` (N entries, reused for every task) maps global ids to the task's local ones by one
    scatter and one gather: a binary search of 5·10⁶ parents took 4 s of the driver's time per task.
    """
    from .engines.compiled.common import numba

    ids = np.flatnonzero(task == t)
    small = np.int32 if tree.n_agents < 2**31 else np.int64
    lpar = np.empty(ids.size, small)
    out_mask = np.zeros(ids.size, np.bool_)
    _driver_kernels(numba)["cut"](np.ascontiguousarray(tree.parent), task, t, ids, local, lpar, out_mask)
    outside = np.flatnonzero(out_mask).astype(small)
    par_out = np.asarray(tree.parent[ids[outside]]).astype(np.int64)
    need = np.unique(par_out)
    roots = np.flatnonzero(lpar < 0).astype(small)  # the outside parents' children and the tree's root
    w = tree.weight
    from ..network.tree import is_constant

    weight = ("const", float(w[1]) if w.size > 1 else 1.0) if is_constant(np.asarray(w)) else w[ids]
    rec = None
    if rec_idx.size:
        by = np.argsort(rec_idx, kind="stable")
        rs, rr = np.asarray(rec_idx, np.int64)[by], by.astype(np.int64)
        if rs.size <= ids.size:  # the recorded agents searched among the task's sorted ids (a dozen searches)
            at = np.minimum(np.searchsorted(ids, rs), max(ids.size - 1, 0))
            hit = (ids[at] == rs) if ids.size else np.zeros(rs.size, np.bool_)
            rec = (at[hit].astype(np.int64), rr[hit])
        else:  # more recorded agents than the task has (record="all"): the task's ids among them
            at = np.minimum(np.searchsorted(rs, ids), rs.size - 1)
            hit = rs[at] == ids
            rec = (np.flatnonzero(hit).astype(np.int64), rr[at[hit]])
    keep = None
    if rows_from_top is not None:
        keep = np.isin(ids, rows_from_top)
    # κ_ir and ext only where the forest cannot work them out (its roots): a task rebuilds the rest
    # (distributed_tasks._forest_reads), and a chunk's ids stay here (the merge finds them again)
    return {
        "ids": ids.astype(small) if t == 0 else None,
        "parent": lpar,
        "delay": np.asarray(tree.delay[ids]),
        "protocol_delay": np.asarray(tree.protocol_delay[ids]),
        "weight": weight,
        "roots": roots,
        "root_pd": np.asarray(pd[ids[roots]]).astype(np.int64),
        "outside": outside,
        "ext_out": np.searchsorted(need, par_out).astype(small),
        "tree_root": bool(ids.size and ids[0] == 0),
        "gid": None if gid is None else gid[ids],
        "need": need,
        "keep_out": keep,
        "rec": rec,
    }


def _tiny_forest(tree, plan: _Plan, n: int = 16):
    """(common, fa, x0_parts) of a chain of ``n`` agents reading the exosystem, with the array types of
    this run's chunks (so the warm-up loads the compiled helpers' very specialisations)."""
    small = np.int32 if tree.n_agents < 2**31 else np.int64
    w = tree.weight
    from ..network.tree import is_constant

    fa = {
        "ids": None,
        "parent": np.arange(-1, n - 1, dtype=small),
        "delay": np.ones(n, np.asarray(tree.delay).dtype),
        "protocol_delay": np.ones(n, np.asarray(tree.protocol_delay).dtype),
        "weight": ("const", 1.0) if is_constant(np.asarray(w)) else np.ones(n, np.asarray(w).dtype),
        "roots": np.zeros(1, small),
        "root_pd": np.full(1, plan.common["root_reads"][1], np.int64),  # κ_1r: its reads of y_r
        "outside": np.zeros(0, small),
        "ext_out": np.zeros(0, small),
        "tree_root": True,
        "gid": None if plan.gid is None else np.zeros(n, plan.gid.dtype),
        "need": np.zeros(0, np.int64),
        "keep_out": None,
        "rec": None,
    }
    models = plan.common["models"]
    common = dict(plan.common, n_rec=0, record_errors=False, draw_groups=list(range(len(models))))
    x0 = [np.zeros((n if gi == 0 else 0, a.n)) for gi, (a, _) in enumerate(models)]
    return common, fa, x0


def _estimate_task_bytes(n_agents: int, spec) -> int:
    """Peak bytes of one chunk task: its forest's arrays, its initial states, one piece in flight."""
    from .engines import subtree_memory as sm

    D = max(spec.max_delay, spec.max_protocol_delay)
    row = 8 * (spec.p + spec.n_shared) * (D + spec.steps + 1)
    piece = min(sm.PIECE_AGENTS, n_agents)
    per = 8 + 8 + 2 + 8 + 8 + 12 + 8 * (spec.n_state + spec.n_ctrl) + 8 * spec.n_state
    rec = 8 * (spec.steps + 1) * n_agents if spec.record_errors else 0
    return int(n_agents * per + rec + piece * sm.PIECE_BYTES_PER_AGENT + sm.INFLOW_ROWS_BOUND * row + (200 << 20))


def _chunk_task_bytes(spec, W: int) -> int:
    """Peak bytes of the largest chunk task of a run on W workers (chunks of ⌈N / (2W)⌉ + 1 agents)."""
    return _estimate_task_bytes(-(-spec.N // max(1, CHUNKS_PER_WORKER * W)) + 1, spec)


def _fits_local(spec, W: int) -> bool:
    """Whether a task fits the memory a local cluster of W workers gives each (the machine's / W, as
    Dask's ``memory_limit="auto"``): only then is the run planned before the workers are up."""
    if spec is None:
        return True
    try:
        from distributed.system import MEMORY_LIMIT
    except ImportError:  # pragma: no cover - Dask is there when a local cluster starts
        return False
    return _chunk_task_bytes(spec, W) <= MEMORY_LIMIT / max(W, 1)


def check_cluster_memory(conn: LocalRun, spec, W: int, what: str = "scheduler") -> None:
    """Refuse (naming ``what``) a run whose chunk tasks cannot fit the workers' memory limits."""
    mem = [m for m in conn.worker_memory() if m > 0]
    if not mem:
        return
    per_task = _chunk_task_bytes(spec, W)
    if per_task > max(mem):
        raise DelaysyncError(
            f"{what}: a task of this run needs about {per_task / 2**30:.3g} GiB but the largest worker has "
            f"{max(mem) / 2**30:.3g} GiB (cluster total {sum(mem) / 2**30:.3g} GiB); use more workers"
        )


@dataclass
class _Plan:
    """What the driver works out before sending anything: the cut, the forests' inputs, the draws."""

    N: int
    T: int
    task: np.ndarray  # task of every agent: 0 the top, 1.. the chunks
    nchunk: int
    gid: np.ndarray | None  # group of every agent (None: one group)
    pd: np.ndarray  # path delays
    rec_idx: np.ndarray  # recorded agents
    from_top: np.ndarray  # top agents with a child in a chunk: their rows go to the chunks
    common: dict  # what every forest task shares
    draws: list  # (group, lo, hi, generator state) per initial-state slice
    over: dict  # explicit initial states {(group, row): vector}


def run(
    inp: EngineInput, conn: LocalRun, *, seed=0, initial=None, scale: float = 1.0, spec=None, what: str = "scheduler"
) -> EngineOutput:
    """The run of ``inp`` on the cluster of ``conn`` (ideal links, no continuation): bitwise one process.

    ``inp.X0`` is not used: the initial states are drawn on the workers from ``seed`` (standard
    normal × ``scale``, explicit ``initial`` states by label), as :func:`~.run.initial_states` draws them.
    Steps: check the run and the cluster, plan it (the cut, the forests' shared inputs, the draws),
    submit the draws, scatter every forest's arrays, submit the forest tasks, merge their results.
    """
    _check_input(inp, what)
    t_setup = time.perf_counter()
    plan = None
    W0 = conn.expected_workers()
    if conn.pending and _fits_local(spec, W0):  # plan on the driver while the local cluster starts
        plan = _plan(inp, W0, seed, initial)
    client = conn.client
    W = _check_run(inp, conn, spec, what)  # the workers' own limits, before anything is sent
    if plan is None or W != W0:  # (fewer workers came up than asked for: cut for those)
        plan = _plan(inp, W, seed, initial)
    # after the plan, which keeps both cores busy: the workers load while the driver cuts and sends
    models = [(g.agent, g.controller) for g in inp.groups]
    warm = warm_workers(client, models, inp.hetero, inp.reference.shape[1], _tiny_forest(inp.tree, plan))
    setup_seconds = time.perf_counter() - t_setup
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Ll]arge object.*")
        warnings.filterwarnings("ignore", message=".*[Ss]ending large graph.*")
        draws = _submit_draws(client, plan, inp.groups, scale)
        rec_of, fa_futs = _scatter_forests(client, inp.tree, plan)
        futs = _submit_forests(client, plan, draws, fa_futs)
        redo = _Resubmit(client, inp.tree, plan, draws, futs, fa_futs)
        ef, m, errors, states, outputs = _merge(futs, rec_of, plan, bool(inp.record_errors), redo)
    for f in warm:
        f.release()
    n_rec = int(plan.rec_idx.size)
    return EngineOutput(
        ef,
        np.where(m >= 0.0, m, np.nan),
        "subtree",
        errors=errors,
        states=states if n_rec else None,
        outputs=outputs if n_rec else None,
        setup_seconds=setup_seconds,
        extra={"tasks": plan.nchunk + 1, "workers": W, "schedule": "subtree (dask)"},
    )


def _check_input(inp: EngineInput, what: str) -> None:
    """A run the cluster can take at all: numba for the kernels, no continuation."""
    from .engines.compiled import common as compiled_common

    if compiled_common.numba is None:
        raise DelaysyncError(f"{what}: a distributed run needs numba (the compiled kernels)")
    if inp.state is not None or inp.keep_state:
        raise DelaysyncError(f"{what}: continuing a run (keep_state, resume_from) runs in one process only")


def _check_run(inp: EngineInput, conn: LocalRun, spec, what: str) -> int:
    """The number of workers, once the cluster can take the run (its workers' memory)."""
    W = max(1, len(conn.client.scheduler_info().get("workers", {})))
    if spec is not None:
        check_cluster_memory(conn, spec, W, what)
    return W


def _plan(inp: EngineInput, W: int, seed, initial) -> _Plan:
    """The tree cut into a top and chunks for ``W`` workers, what the forest tasks share, the draws."""
    from concurrent.futures import ThreadPoolExecutor

    tree, groups = inp.tree, inp.groups
    N, T = tree.n_agents, int(inp.steps)
    with ThreadPoolExecutor(max_workers=1) as pool:  # the stream walk (numpy drops the GIL) beside the cut
        walk = pool.submit(_draw_plan, groups, seed)
        task, nchunk = _split(tree, W)
        plan = _plan_rest(inp, tree, groups, N, T, task, nchunk, initial)
        draws = walk.result()
    plan.common["draw_groups"] = [gi for gi, *_ in draws]
    plan.draws = draws
    return plan


def _plan_rest(inp: EngineInput, tree, groups, N: int, T: int, task, nchunk: int, initial) -> _Plan:
    """:func:`_plan` after the cut: groups, path delays, the top's rows for the chunks, shared inputs."""
    from .engines.compiled import lanes as compiled_lanes
    from .engines.compiled.common import max_link_delay, own

    gid = None
    if len(groups) > 1:
        gid = np.empty(N, np.int8 if len(groups) < 128 else np.int32)
        for gi, g in enumerate(groups):
            gid[g.index] = gi
    pd = tree.path_delays
    rec_idx = np.asarray(inp.rec_idx, np.int64)
    # which top agents have a child in a chunk: their rows go to the chunks
    from .engines.compiled.common import numba

    from_top = np.zeros(0, np.int64)
    if N > 1:
        from_top = np.flatnonzero(_driver_kernels(numba)["top_parents"](np.ascontiguousarray(tree.parent), task))
    nsig = inp.reference.shape[1]
    p = groups[0].agent.p
    q = p + groups[0].controller.n_shared
    D = max_link_delay(tree)
    kap0, kaph0 = min(int(tree.delay[0]), T + 1), min(int(tree.protocol_delay[0]), T + 1)
    D0 = max(kap0, kaph0)
    exo = compiled_lanes.exo_region(own(inp.yr, np.float64), D0, T, 0, q, inp.history == "initial")
    models = [(g.agent, g.controller) for g in groups]
    common = {
        "models": models,
        "hetero": bool(inp.hetero),
        "nsig": nsig,
        "T": T,
        "D": D,
        "q": q,
        "exo": exo,
        "root_reads": (D0, kap0, kaph0),
        "init_hist": inp.history == "initial",
        "record_errors": bool(inp.record_errors),
        "ref": own(inp.reference, np.float64),
        "n_rec": int(rec_idx.size),
        "n_max": max(g.agent.n for g in groups),
        "nwmax": max(g.agent.n + g.controller.nc for g in groups),
    }
    over = _overrides(tree, groups, initial)
    return _Plan(N, T, task, nchunk, gid, pd, rec_idx, from_top, common, [], over)


def _submit_draws(client, plan: _Plan, groups, scale: float) -> list:
    """One draw task per initial-state slice, each returning its rows per task."""
    draws = []
    for gi, lo, hi, state in plan.draws:
        g = groups[gi]
        rows_task = plan.task[g.index[lo:hi]]
        mine = {r - lo: v for (gj, r), v in plan.over.items() if gj == gi and lo <= r < hi}
        draws.append(
            client.submit(
                _draw_task,
                state,
                hi - lo,
                g.agent.n,
                float(scale),
                rows_task,
                plan.nchunk + 1,
                mine,
                pure=False,
                retries=3,
            )
        )
    return draws


def _scatter_forests(client, tree, plan: _Plan):
    """Every forest's arrays on the workers before any forest task starts: (rec, futures) per task.

    All of them first, on purpose: a worker lost while a broadcast scatter is under way can leave
    that data nowhere, and the task reading it is then forgotten rather than rerun (submitting task
    by task to overlap the cutting with the first tasks failed the kill test 1 time in 4).

    The tasks' global ids are not kept here, nor sent: the merge finds a task's again from the task
    array (one scan), and a chunk gets only what its forest cannot work out from its own parents
    (κ_ir and the inflow of its roots), so its arrays are 6 bytes per agent plus the models' index.
    """
    rec_of, fa_futs = [], []
    local = np.empty(plan.N, np.int32 if plan.N < 2**31 else np.int64)  # global → local ids, reused per task
    for t in range(plan.nchunk + 1):
        top_rows = plan.from_top if t == 0 else None
        fa = _forest_args(tree, plan.task, t, plan.pd, plan.gid, plan.rec_idx, top_rows, local)
        rec_of.append(fa["rec"])
        fa_futs.append(_scatter(client, fa))
        del fa
    return rec_of, fa_futs


def _submit_forests(client, plan: _Plan, draws: list, fa_futs: list) -> list:
    """The forest tasks: the top first, each chunk reading the top's rows."""
    futs = []
    top = None
    for t in range(plan.nchunk + 1):
        x0 = [client.submit(_pick, d, t, pure=False, retries=3) for d in draws]
        where = spread(client, t) if t else {}
        fut = client.submit(_forest_task, plan.common, fa_futs[t], x0, top, pure=False, retries=3, **where)
        top = fut if t == 0 else top
        futs.append(fut)
    return futs


class _Resubmit:
    """A forest task sent again when its scattered arrays were lost with a worker (Dask cannot redo those).

    Dask reruns the tasks of a lost worker from their inputs, but scattered data it cannot recompute:
    its active memory manager keeps one replica of a broadcast, and when that worker dies the task
    reading it is forgotten. The driver still has the tree, so it cuts the task's arrays again,
    scatters them and resubmits — after the top, whose rows a chunk reads (it is small).
    """

    def __init__(self, client, tree, plan: _Plan, draws: list, futs: list, fa_futs: list):
        self.client, self.tree, self.plan, self.draws, self.futs, self.fa_futs = (
            client,
            tree,
            plan,
            draws,
            futs,
            fa_futs,
        )
        self.local = None

    def __call__(self, t: int):
        plan, client = self.plan, self.client
        if self.local is None:
            self.local = np.empty(plan.N, np.int32 if plan.N < 2**31 else np.int64)
        for u in [0] if t == 0 else [0, t]:  # a chunk reads the top's rows: the top again first
            rows = plan.from_top if u == 0 else None
            fa = _forest_args(self.tree, plan.task, u, plan.pd, plan.gid, plan.rec_idx, rows, self.local)
            self.fa_futs[u] = _scatter(client, fa)
            del fa
            x0 = [client.submit(_pick, d, u, pure=False, retries=3) for d in self.draws]
            top = None if u == 0 else self.futs[0]
            self.futs[u] = client.submit(_forest_task, plan.common, self.fa_futs[u], x0, top, pure=False, retries=3)
        return self.futs[t]


#: how often one forest task is sent again after its data was lost with a worker
RESUBMITS = 3


def _result(fut, t: int, redo):
    """The result of task ``t``, sending it again (``redo``) when a lost worker took its data along."""
    from distributed.client import FutureCancelledError

    for k in range(RESUBMITS + 1):
        try:
            return fut.result()
        except FutureCancelledError:
            if redo is None or k == RESUBMITS:
                raise DelaysyncError(f"scheduler: task {t} was lost with its workers {k + 1} times") from None
            fut = redo(t)
    raise AssertionError("unreachable")  # pragma: no cover


def _merge(futs: list, rec_of: list, plan: _Plan, record_errors: bool, redo=None):
    """The per-agent results and the per-step maximum of every task, each released once merged."""
    N, T, rec_idx = plan.N, plan.T, plan.rec_idx
    ef = np.full(N, np.nan)
    m = np.full(T + 1, -1.0)
    errors = np.full((T + 1, N), np.nan) if record_errors else None
    states = outputs = None
    for t in range(len(futs)):  # ``redo`` may replace an entry: read it each time
        r = _result(futs[t], t, redo)
        ids = r["ids"] if r["ids"] is not None else np.flatnonzero(plan.task == t)
        ef[ids] = r["ef"]
        np.maximum(m, r["m"], out=m)
        if errors is not None:
            errors[:, ids] = r["errors"]
        if rec_idx.size:
            if states is None:
                states, outputs = r["states"], r["outputs"]
            else:
                if rec_of[t] is not None:
                    rows = rec_of[t][1]
                    states[:, rows] = r["states"][:, rows]
                    outputs[:, rows] = r["outputs"][:, rows]
        del r, ids  # before the next task's result arrives: one task's arrays in the driver at a time
        futs[t].release()
    return ef, m, errors, states, outputs


def _scatter(client, data, tries: int = 5):
    """``data`` replicated on every worker (not held by the driver): it survives a lost worker.

    A worker lost during the scatter itself is retried with the workers that are left.
    """
    for k in range(tries):
        try:
            [fut] = client.scatter([data], broadcast=True, hash=False)
            return fut
        except (OSError, Exception) as exc:  # CommClosedError and the like: a worker went away
            if k == tries - 1:
                raise DelaysyncError(f"scheduler: cannot send a task's data to the workers ({exc})") from None
            time.sleep(1.0)
    raise AssertionError("unreachable")  # pragma: no cover


def _overrides(tree, groups, initial) -> dict:
    """Explicit initial states: {(group, row): vector}, checked as :func:`~.run.initial_states` checks them."""
    from .._validate import as_vector
    from .labels import find_label as _find_label
    from .labels import group_row as _group_row

    out = {}
    for lab, vec in (initial or {}).items():
        gi, row = _group_row(groups, _find_label(tree, lab))
        out[(gi, row)] = as_vector(vec, f"simulation.initial[{str(lab)!r}]", size=groups[gi].agent.n)
    return out
