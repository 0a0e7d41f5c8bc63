"""One run over a Dask cluster of a tree no process holds: ``generator = "random-counter"``.

:mod:`.distributed` cuts a tree the driver holds. A :class:`~delaysync.network.counter.CounterTree`
is only a recipe (N, the link ranges, the seed), and its subtrees are label ranges that a worker
builds alone, so here the driver never builds the tree:

* **the cut** opens the largest subtree of a heap, starting at the root, exactly as
  :func:`.distributed._split` does on a built tree (the children of a node and their subtree
  sizes come from the recipe's draws: O(ln s) work per node opened), and deals the subtrees left
  to the chunks the same way — so the tasks are those of the built tree's run;
* **the top** (about four agents per chunk) is built on the driver from the recipe, path delays included;
* **a chunk task** gets its subtrees as (root, size, parent) triples and its parents' path
  delays, depths and horizons; it builds its forest (:meth:`CounterTree.subtree`), runs it with
  the same code as :mod:`.distributed`, and returns, besides its final errors and per-step
  maximum, its agents' κ_ir and what the verdict reduces over agents: the information horizon
  (maximum and where), the depth, the coupling coefficients' distinct values;
* **the initial states** are the one-process draws (one numpy stream, sliced as in
  :mod:`.distributed`): a draw task finds each row's task from the chunks' label ranges itself.

So the results are bitwise those of ``simulate(recipe.build(), ...)`` in one process (the
recordings too, unless ``record="auto"``: the deepest agents are known only from the whole tree);
an undecided verdict is decided by a longer run, as one process does (:mod:`.run`). The driver
holds per agent the final errors (8 bytes), κ_ir (4) and the result's model index (1; 4 with
several models), plus all errors when asked for (``record_errors``). Identical agents, or
heterogeneous ones given as a list of M models dealt in turn (agent i has model i mod M, as
label-less ``[[models]]`` are dealt); models given per agent (by label, or ``(models,
model_index)``) need the tree, which the driver then builds.
"""

from __future__ import annotations

import dataclasses
import heapq
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import DelaysyncError
from ..network.counter import CounterTree
from . import distributed as dist
from . import distributed_tasks as tasks
from .counter_tasks import (  # noqa: F401 - the worker side; the tests reach them here too
    _chunk_task,
    _compact_delays,
    _draw_task,
    _gid,
    _pd_dtype,
    _rec_map,
    _reduce,
    _top_task,
    chunk_forest_args,
)
from .engines import EngineOutput

__all__ = ["CounterSummary", "split", "run", "chunk_forest_args"]


def split(rec: CounterTree, W: int):
    """(top nodes sorted, their parents, [(root, size, parent)] per chunk sorted by root, number of chunks).

    :func:`.distributed._split` without the tree: the same heap, the same targets, the same deal.
    """
    N = rec.n
    nchunk = max(1, dist.CHUNKS_PER_WORKER * W)
    target = max(N // (4 * nchunk), 1)
    heap = [(-N, 0)]
    parent_of = {0: -1}
    top = []
    while heap and (-heap[0][0] > target or not top) and len(top) < 20_000:  # the root always (N = 1)
        negs, v = heapq.heappop(heap)
        top.append(v)
        for c, k in rec.children(v, -negs):
            parent_of[c] = v
            heapq.heappush(heap, (-k, c))
    size_of = {v: -negs for negs, v in heap}
    roots = sorted(size_of, key=lambda v: (-size_of[v], v))
    load = [(0, c) for c in range(nchunk)]
    chunks: list[list] = [[] for _ in range(nchunk)]
    for r in roots:
        ld, c = heapq.heappop(load)
        chunks[c].append((r, size_of[r], parent_of[r]))
        heapq.heappush(load, (ld + size_of[r], c))
    top = np.asarray(sorted(top), np.int64)
    return top, np.array([parent_of[int(v)] for v in top], np.int64), [sorted(ch) for ch in chunks], nchunk


def top_forest_args(rec: CounterTree, top: np.ndarray, par: np.ndarray, keep: np.ndarray, rec_idx: np.ndarray):
    """The top's forest arrays and its agents' (κ_ir, depth, H_i) — built on the driver, O(len(top))."""
    kappa, kappa_hat, w = rec.links_of(top)
    local = {int(v): k for k, v in enumerate(top)}
    lpar = np.array([local.get(int(p), -1) for p in par], np.int32)
    pd = np.zeros(top.size, np.int64)
    depth = np.zeros(top.size, np.int64)
    H = np.zeros(top.size, np.int64)
    for k in range(top.size):  # parents first (labels increase along every path)
        step, hstep = int(kappa[k]), max(int(kappa[k]), int(kappa_hat[k]))
        if lpar[k] < 0:
            pd[k], H[k] = step, step  # the root: κ_1r (its protocol channel carries nothing)
        else:
            pd[k], depth[k], H[k] = pd[lpar[k]] + step, depth[lpar[k]] + 1, H[lpar[k]] + hstep
    ext = np.where(lpar < 0, -2, -1).astype(np.int32)
    fa = {
        "ids": top.astype(np.int32 if rec.n < 2**31 else np.int64),
        "parent": lpar,
        "delay": _compact_delays(np.asarray(kappa)),
        "protocol_delay": _compact_delays(np.asarray(kappa_hat)),
        "weight": ("const", rec.constant_weight) if w is None else w,
        "pd": pd.astype(_pd_dtype(rec)),
        "gid": None,
        "ext": ext,
        "need": np.zeros(0, np.int64),
        "keep_out": np.isin(top, keep),
        "rec": _rec_map(top, rec_idx),
    }
    return fa, {int(v): (int(pd[k]), int(depth[k]), int(H[k])) for k, v in enumerate(top)}


# ---------------------------------------------------------------------------------- driver side
@dataclass(frozen=True)
class CounterSummary:
    """What the driver learns of a tree it never builds: the horizon, the depth, the coefficients."""

    horizon: int
    horizon_agent: int  #: internal index
    horizon_kappa: tuple
    horizon_parent: int
    depth: int
    max_path_delay: int
    c_unique: dict  #: per group: (distinct c_i sorted, the first agent with each)
    c_kids: tuple | None  #: (min, max) of the children's c_i (None: the root alone)


def _common(rec: CounterTree, pairs: list, T: int, yr, reference, hetero, history, rec_idx, record_errors) -> dict:
    """What every forest task of the run shares (the arguments :func:`.distributed._forest_task` reads)."""
    from .engines.compiled import lanes as compiled_lanes
    from .engines.compiled.common import own

    N, M = rec.n, len(pairs)
    agent, controller = pairs[0]
    q = agent.p + controller.n_shared
    D = max(rec.delay[1], (rec.protocol_delay or rec.delay)[1]) if N > 1 else 0
    kap0 = min(rec.root_delay, T + 1)
    exo = compiled_lanes.exo_region(own(yr, np.float64), kap0, T, 0, q, history == "initial")
    return {
        "models": list(pairs),
        "n_models": M,
        "hetero": bool(hetero),
        "nsig": reference.shape[1],
        "T": T,
        "D": D,
        "q": q,
        "exo": exo,
        "root_reads": (kap0, kap0, 0),
        "init_hist": history == "initial",
        "record_errors": bool(record_errors),
        "ref": own(reference, np.float64),
        "n_rec": int(rec_idx.size),
        "n_max": max(a.n for a, _ in pairs),
        "nwmax": max(a.n + k.nc for a, k in pairs),
        "rec_idx": rec_idx,
    }


def run(
    rec: CounterTree,
    pairs: list,
    conn,
    *,
    steps,
    xr,
    yr,
    reference,
    hetero,
    history,
    rec_idx,
    record_errors,
    seed,
    initial,
    scale,
    spec,
    what="scheduler",
):
    """The run of ``rec`` on the cluster of ``conn``; (EngineOutput with κ_ir in ``extra``, CounterSummary).

    ``pairs``: (agent, controller) per model; with M > 1 models, agent i has model i mod M (label-less
    ``[[models]]`` dealt in turn), so group g's row r is agent g + r·M.
    """

    client = conn.client
    W = max(1, len(client.scheduler_info().get("workers", {})))
    if spec is not None:
        dist.check_cluster_memory(conn, spec, W, what)
    warm = dist.warm_workers(client, pairs, hetero, reference.shape[1])
    t_setup = time.perf_counter()
    N, T = rec.n, int(steps)
    top, top_par, chunks, nchunk = split(rec, W)
    keep = np.array(sorted({p for ch in chunks for _, _, p in ch}), np.int64)
    rec_idx = np.asarray(rec_idx, np.int64)
    M = len(pairs)
    top_fa, above = top_forest_args(rec, top, top_par, keep, rec_idx)
    if M > 1:
        top_fa["gid"] = _gid(top_fa["ids"], M)
    common = _common(rec, pairs, T, yr, reference, hetero, history, rec_idx, record_errors)
    draws = dist._draw_plan([_Rows((N - g + M - 1) // M, a) for g, (a, _) in enumerate(pairs)], seed)
    common["draw_groups"] = [gi for gi, *_ in draws]
    over = dict(initial or {})  # {(group, row): vector}
    starts = np.array([v for ch in chunks for v, _, _ in ch], np.int64)
    ends = np.array([v + s for ch in chunks for v, s, _ in ch], np.int64)
    which = np.array([c + 1 for c, ch in enumerate(chunks) for _ in ch], np.int64)
    o = np.argsort(starts)
    ranges = (starts[o], ends[o], which[o])
    setup_seconds = time.perf_counter() - t_setup
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Ll]arge object.*")
        warnings.filterwarnings("ignore", message=".*[Ss]ending large graph.*")
        dfuts = []
        for gi, lo, hi, state in draws:
            mine = {r - lo: v for (gj, r), v in over.items() if gj == gi and lo <= r < hi}
            n = pairs[gi][0].n
            # the ranges go in the tasks' arguments, not scattered: Dask can rerun every task of a lost worker
            args = (state, lo, hi, n, float(scale), ranges, nchunk + 1, mine, gi, M)
            dfuts.append(client.submit(_draw_task, *args, pure=False, retries=3))
        top_red = _reduce(top_fa, np.array([above[int(v)][1] for v in top]), np.array([above[int(v)][2] for v in top]))
        x0 = [client.submit(tasks.pick, d, 0, pure=False, retries=3) for d in dfuts]
        topf = client.submit(_top_task, common, top_fa, top_red, x0, pure=False, retries=3)
        futs = [topf]
        live = [(c, ch) for c, ch in enumerate(chunks) if ch]  # a small tree leaves chunks empty: no task
        for c, ch in live:
            ab = {p: above[p] for p in {p for _, _, p in ch}}
            x0 = [client.submit(tasks.pick, d, c + 1, pure=False, retries=3) for d in dfuts]
            where = dist.spread(client, c + 1)
            futs.append(client.submit(_chunk_task, common, rec, ch, ab, x0, topf, pure=False, retries=3, **where))
        pd_dtype = _pd_dtype(rec)
        out, summary = _merge(futs, [None] + [ch for _, ch in live], top, N, T, rec_idx, bool(record_errors), pd_dtype)
    for f in warm:
        f.release()
    out.setup_seconds = setup_seconds
    out.extra.update({"tasks": nchunk + 1, "workers": W, "schedule": "subtree (dask, counter-based tree)"})
    return out, summary


@dataclass
class _Rows:
    """A stand-in group for :func:`.distributed._draw_plan`: N rows of the agent's n states."""

    N: int
    agent: object

    @property
    def index(self):
        return np.broadcast_to(np.int64(0), (self.N,))


def _merge_first(parts: list) -> tuple[np.ndarray, np.ndarray]:
    """Merge (distinct c, first agent) pairs of several tasks: each value once, with its smallest agent."""
    vals = np.concatenate([v for v, _ in parts])
    who = np.concatenate([i for _, i in parts])
    o = np.lexsort((who, vals))  # by value, then the smallest agent first
    vals, who = vals[o], who[o]
    lead = np.ones(vals.size, bool)
    lead[1:] = vals[1:] != vals[:-1]
    return vals[lead], who[lead]


def _merge(futs, chunks, top, N: int, T: int, rec_idx, record_errors: bool, pd_dtype=np.int32):
    ef = np.full(N, np.nan)
    pd = np.zeros(N, pd_dtype)
    m = np.full(T + 1, -1.0)
    errors = np.full((T + 1, N), np.nan) if record_errors else None
    states = outputs = None
    best = None
    depth = max_pd = 0
    cu: dict = {}
    c_kids = None
    for t, fut in enumerate(futs):
        r = fut.result()
        np.maximum(m, r["m"], out=m)
        if t == 0:
            ef[top] = r["ef"]
            pd[top] = r["pd"]
            if errors is not None:
                errors[:, top] = r["errors"]
            mine = np.isin(rec_idx, top)
        else:
            off = 0
            mine = np.zeros(rec_idx.size, bool)
            for v, s, _ in chunks[t]:
                mine |= (rec_idx >= v) & (rec_idx < v + s)
                ef[v : v + s] = r["ef"][off : off + s]
                pd[v : v + s] = r["pd"][off : off + s]
                if errors is not None:
                    errors[:, v : v + s] = r["errors"][:, off : off + s]
                off += s
        if rec_idx.size:
            if states is None:
                states, outputs = r["states"], r["outputs"]
            else:  # this task's recorded agents (the other rows of its arrays are not theirs)
                states[:, mine] = r["states"][:, mine]
                outputs[:, mine] = r["outputs"][:, mine]
        red = r["reduced"]
        key = (red["H"], -red["H_agent"])
        if best is None or key > (best["H"], -best["H_agent"]):
            best = red
        depth, max_pd = max(depth, red["depth"]), max(max_pd, red["max_pd"])
        if red["c_kids"] is not None:
            lo, hi = red["c_kids"]
            c_kids = (lo, hi) if c_kids is None else (min(c_kids[0], lo), max(c_kids[1], hi))
        for g, pair in red["c_unique"].items():
            cu.setdefault(g, []).append(pair)
        del r
        fut.release()
    summary = CounterSummary(
        best["H"], best["H_agent"], best["H_kappa"], best["H_parent"], depth, max_pd,
        {g: _merge_first(parts) for g, parts in sorted(cu.items())},
        c_kids,
    )  # fmt: skip
    out = EngineOutput(
        ef,
        np.where(m >= 0.0, m, np.nan),
        "subtree",
        errors=errors,
        states=states if rec_idx.size else None,
        outputs=outputs if rec_idx.size else None,
    )
    out.extra["path_delays"] = pd
    return out, summary


def _record(rec: CounterTree, record) -> np.ndarray:
    """Internal indices recorded: explicit labels (1..N) or "all"; "auto" and None record none here.

    "auto" picks the deepest agents, which only the whole tree knows: a run whose tree no process
    holds records what it is told to.
    """
    from .._validate import as_int

    if record is None or (isinstance(record, str) and record == "auto"):
        return np.zeros(0, np.int64)
    if isinstance(record, str) and record == "all":
        return np.arange(rec.n, dtype=np.int64)
    found = [rec.find(lab) for lab in record]
    for lab, i in zip(record, found):
        if i is None:
            as_int(lab, "record", low=1, high=rec.n)  # names the field, as one process does
            raise DelaysyncError(f"record: node {lab!r} is not in the network")
    return np.array(found, np.int64)


def _initial(rec: CounterTree, pairs: list, initial) -> dict:
    """Explicit initial states {(group, row): vector}: label u is agent i = u − 1, group i mod M, row i // M."""
    from .._validate import as_int, as_vector

    M, out = len(pairs), {}
    for lab, vec in (initial or {}).items():
        i = rec.find(lab)
        if i is None:
            as_int(lab, "simulation.initial", low=1, high=rec.n)  # names the field; a label outside 1..N
            raise DelaysyncError(f"simulation.initial: node {lab!r} is not in the network")
        out[(i % M, i // M)] = as_vector(vec, f"simulation.initial[{lab!r}]", size=pairs[i % M][0].n)
    return out


def memory_spec(rec: CounterTree, pairs: list, steps: int, record_errors: bool, n_rec: int):
    """The run's sizes from the recipe (the largest delays the ranges allow)."""
    from .engines import MemorySpec

    return MemorySpec(
        rec.n,
        steps,
        max(a.n for a, _ in pairs),
        max(k.nc for _, k in pairs),
        pairs[0][0].p,
        pairs[0][1].n_shared,
        rec.delay[1] if rec.n > 1 else 0,
        rec.max_protocol_delay,
        record_errors,
        n_rec,
    )


def simulate(rec: CounterTree, pairs: list, protocol, opt, o, conn, what: str, xr, yr):
    """:func:`delaysync.simulate` of a :class:`CounterTree` on a cluster: the judged :class:`SimulationResult`.

    ``pairs``: (agent, controller) per model (agent i has model i mod M); ``opt``/``o`` the checked
    options of :func:`~.run.simulate`; ``xr``, ``yr`` the exosystem's trajectory.
    """
    from ..analysis.cascade import certificate_of_coefficients
    from ..analysis.horizon import HorizonInfo
    from .engines import EngineInput
    from .judge import judge_reduced, make_result

    M = len(pairs)
    hetero = bool(protocol.heterogeneous)
    rec_idx = _record(rec, o.record)
    spec = memory_spec(rec, pairs, opt.steps, o.record_errors, rec_idx.size)
    groups = [_LazyGroup(a, k, rec.n, g, M) for g, (a, k) in enumerate(pairs)]
    labels = _Labels(rec.n, np.zeros(0, np.int32))
    inp = EngineInput(labels, groups, None, xr, yr, opt.steps, hetero, opt.history, rec_idx, o.record_errors, None)
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):
        out, summ = run(
            rec,
            pairs,
            conn,
            steps=opt.steps,
            xr=xr,
            yr=yr,
            reference=inp.reference,
            hetero=hetero,
            history=opt.history,
            rec_idx=rec_idx,
            record_errors=o.record_errors,
            seed=opt.seed,
            initial=_initial(rec, pairs, o.initial),
            scale=o.initial_scale,
            spec=spec,
            what=what,
        )
    secs = time.perf_counter() - t0 - out.setup_seconds
    pd = out.extra.pop("path_delays")
    i = summ.horizon_agent
    kap, kaph = summ.horizon_kappa
    hinfo = HorizonInfo(
        horizon=summ.horizon,
        agent=i + 1,
        channel="protocol" if i and kaph > kap else "output",
        sender="exosystem" if i == 0 else summ.horizon_parent + 1,
        max_path_delay=summ.max_path_delay,
        depth=summ.depth,
        per_agent=np.zeros(0, np.int64),
    )
    entries = [(g, *pairs[g], cu, first) for g, (cu, first) in summ.c_unique.items()]
    cascade = certificate_of_coefficients(entries, lambda k: k + 1)
    every_c = np.concatenate([cu for cu, _ in summ.c_unique.values()])
    j = judge_reduced(hinfo, cascade, lambda: every_c, pd, groups, out, inp.reference, opt.tolerance, protocol)
    labels = _Labels(rec.n, pd)
    res = make_result(labels, protocol, opt, dataclasses.replace(inp, tree=labels), out, j, secs, rec_idx, yr)
    c_range = summ.c_kids if summ.c_kids is not None else (0.5, 0.5)  # as network_c_range: the root's 1/2 alone
    return dataclasses.replace(res, network_c_range=c_range)


@dataclass(frozen=True)
class _LazyGroup:
    """Group g of M models dealt in turn (agents g, g + M, …); its index is made only when read."""

    agent: object
    controller: object
    N: int
    g: int = 0
    M: int = 1

    @property
    def index(self):
        return np.arange(self.g, self.N, self.M, dtype=np.int64)


@dataclass(frozen=True)
class _Labels:
    """What :func:`.judge.make_result` reads of a tree: its labels 1..N and κ_ir."""

    n_agents: int
    path_delays: np.ndarray

    @property
    def labels(self):
        return range(1, self.n_agents + 1)
