"""One run over a Dask cluster of a tree no process holds: ``generator = "random-counter"``.

:mod:`.distributed` cuts a tree the driver holds. A :class:`~delaysync.network.counter.CounterTree`
is only a recipe (N, the link ranges, the seed), and its subtrees are label ranges that a worker
builds alone, so here the driver never builds the tree:

* **the cut** opens the largest subtree of a heap, starting at the root, exactly as
  :func:`.distributed._split` does on a built tree (the children of a node and their subtree
  sizes come from the recipe's draws: O(ln s) work per node opened), and deals the subtrees left
  to the chunks the same way — so the tasks are those of the built tree's run;
* **the top** (a few dozen agents) is built on the driver from the recipe, path delays included;
* **a chunk task** gets its subtrees as (root, size, parent) triples and its parents' path
  delays, depths and horizons; it builds its forest (:meth:`CounterTree.subtree`), runs it with
  the same code as :mod:`.distributed`, and returns, besides its final errors and per-step
  maximum, its agents' κ_ir and what the verdict reduces over agents: the information horizon
  (maximum and where), the depth, the coupling coefficients' distinct values;
* **the initial states** are the one-process draws (one numpy stream, sliced as in
  :mod:`.distributed`): a draw task finds each row's task from the chunks' label ranges itself.

So the results are bitwise those of ``simulate(recipe.build(), ...)`` in one process. The driver
holds per agent only the final errors (8 bytes) and κ_ir (4 bytes). Identical agents only (one
model): heterogeneous scenarios with this generator build their tree on the driver.
"""

from __future__ import annotations

import heapq
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import DelaysyncError
from ..network.counter import CounterTree
from ..network.paths import path_sums
from . import distributed as dist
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
    while heap and -heap[0][0] > target and len(top) < 20_000:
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


def _compact_delays(d: np.ndarray) -> np.ndarray:
    hi = int(d.max(initial=0))
    dt = next((t for t in (np.uint8, np.uint16, np.uint32) if hi <= np.iinfo(t).max), np.int64)
    return d.astype(dt)


def _rec_map(ids: np.ndarray, rec_idx: np.ndarray):
    """(sorted local positions, recording rows) of the recorded agents among ``ids`` (sorted), or None."""
    if not rec_idx.size:
        return None
    by = np.argsort(rec_idx, kind="stable")
    rs, rr = np.asarray(rec_idx, np.int64)[by], by.astype(np.int64)
    at = np.minimum(np.searchsorted(ids, rs), max(ids.size - 1, 0))
    hit = ids[at] == rs if ids.size else np.zeros(rs.size, bool)
    if not hit.any():
        return None
    pos = at[hit]
    k = np.argsort(pos, kind="stable")
    return pos[k].astype(np.int64), rr[hit][k]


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
        "pd": pd.astype(np.int32),
        "gid": None,
        "ext": ext,
        "need": np.zeros(0, np.int64),
        "keep_out": np.isin(top, keep),
        "rec": _rec_map(top, rec_idx),
    }
    return fa, {int(v): (int(pd[k]), int(depth[k]), int(H[k])) for k, v in enumerate(top)}


def chunk_forest_args(rec: CounterTree, roots: list, above: dict, rec_idx: np.ndarray):
    """One chunk's forest arrays, built from the recipe (on a worker), and its agents' depths and H_i.

    ``roots`` are (v, s, parent) triples sorted by v; ``above`` maps each parent to its
    (κ_ir, depth, H_i). The arrays are what :func:`.distributed._forest_args` cuts out of the built tree.
    """
    need = np.array(sorted({p for _, _, p in roots}), np.int64)
    parts = {k: [] for k in ("ids", "parent", "delay", "protocol_delay", "weight", "pd", "depth", "H", "ext")}
    off = 0
    for v, s, p in roots:
        sub = rec.subtree(v, s, p)
        lp = (sub.parent - v + off).astype(np.int32)
        lp[0] = -1
        ppd, pdepth, pH = above[p]
        loc = (sub.parent - v).astype(np.int32)
        loc[0] = -1
        parts["ids"].append(np.arange(v, v + s, dtype=np.int64))
        parts["parent"].append(lp)
        parts["delay"].append(sub.delay)
        parts["protocol_delay"].append(sub.protocol_delay)
        if sub.weight is not None:
            parts["weight"].append(sub.weight)
        parts["pd"].append(path_sums(loc, sub.delay, ppd + int(sub.delay[0])))
        hop = np.maximum(sub.delay, sub.protocol_delay)
        parts["H"].append(path_sums(loc, hop, pH + int(hop[0])))
        parts["depth"].append(sub.depth.astype(np.int64) + (pdepth + 1))
        e = np.full(s, -1, np.int32)
        e[0] = int(np.searchsorted(need, p))
        parts["ext"].append(e)
        off += s
        del sub
    cat = {k: np.concatenate(v) if v else None for k, v in parts.items()}
    ids = cat["ids"]
    fa = {
        "ids": ids.astype(np.int32 if rec.n < 2**31 else np.int64),
        "parent": cat["parent"],
        "delay": _compact_delays(cat["delay"]),
        "protocol_delay": _compact_delays(cat["protocol_delay"]),
        "weight": ("const", rec.constant_weight) if cat["weight"] is None else cat["weight"],
        "pd": cat["pd"].astype(np.int32),
        "gid": None,
        "ext": cat["ext"],
        "need": need,
        "keep_out": None,
        "rec": _rec_map(ids, rec_idx),
    }
    return fa, cat["depth"], cat["H"]


def _reduce(fa: dict, depth: np.ndarray, H: np.ndarray) -> dict:
    """What the verdict needs of these agents: H's maximum (first agent), the depth, κ_ir, the coefficients."""
    from ..network.weights import coupling_coefficients

    ids = np.asarray(fa["ids"], np.int64)
    k = int(np.argmax(H))
    w = fa["weight"]
    if isinstance(w, tuple):  # one weight: one a/(2 + a), by the tree's own formula
        c = np.full(ids.size, coupling_coefficients(np.array([1.0, float(w[1])]))[1])
    else:
        c = coupling_coefficients(np.concatenate([[1.0], np.asarray(w, float)]))[1:]
    if ids[0] == 0:
        c[0] = coupling_coefficients(np.ones(1))[0]  # the root's 1/2
    lp = int(fa["parent"][k])
    return {
        "H": int(H[k]),
        "H_agent": int(ids[k]),
        "H_kappa": (int(fa["delay"][k]), int(fa["protocol_delay"][k])),
        "H_parent": -1 if ids[k] == 0 else (int(ids[lp]) if lp >= 0 else int(fa["need"][fa["ext"][k]])),
        "depth": int(depth.max()),
        "max_pd": int(np.max(fa["pd"])),
        "c_unique": _first_of_each(c, ids),
    }


def _first_of_each(c: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distinct values of ``c``, sorted; the smallest of ``ids`` with each), ``ids`` sorted."""
    cu, first = np.unique(c, return_index=True)
    return cu, np.asarray(ids, np.int64)[first]


# ---------------------------------------------------------------------------------- worker side
def _chunk_task(common: dict, rec: CounterTree, roots: list, above: dict, x0_parts, top_result):
    fa, depth, H = chunk_forest_args(rec, roots, above, common["rec_idx"])
    red = _reduce(fa, depth, H)
    del depth, H
    out = dist._forest_task(common, fa, x0_parts, top_result)
    out["pd"] = fa["pd"]
    out["reduced"] = red
    return out


def _top_task(common: dict, fa: dict, red: dict, x0_parts):
    out = dist._forest_task(common, fa, x0_parts, None)
    out["pd"] = fa["pd"]
    out["reduced"] = red
    return out


def _rows_task(lo: int, hi: int, starts: np.ndarray, ends: np.ndarray, chunk: np.ndarray) -> np.ndarray:
    """The task of agents lo..hi−1: the chunk whose label range holds it (1..), else the top (0)."""
    i = np.arange(lo, hi, dtype=np.int64)
    k = np.searchsorted(starts, i, side="right") - 1
    kk = np.maximum(k, 0)
    inside = (k >= 0) & (i < ends[kk])
    return np.where(inside, chunk[kk], 0).astype(np.int16)


def _draw_task(state, lo: int, hi: int, n: int, scale: float, ranges, n_tasks: int, override):
    return dist._draw_task(state, hi - lo, n, scale, _rows_task(lo, hi, *ranges), n_tasks, override)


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
    c_unique: tuple  #: (distinct c_i sorted, the first agent with each)


def run(
    rec: CounterTree,
    agent,
    controller,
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
    """The run of ``rec`` on the cluster of ``conn``; (EngineOutput with κ_ir in ``extra``, CounterSummary)."""
    from .engines.compiled import lanes as compiled_lanes
    from .engines.compiled.common import own

    client = conn.client
    W = max(1, len(client.scheduler_info().get("workers", {})))
    if spec is not None:
        dist.check_cluster_memory(conn, spec, W, what)
    t_setup = time.perf_counter()
    N, T = rec.n, int(steps)
    top, top_par, chunks, nchunk = split(rec, W)
    keep = np.array(sorted({p for ch in chunks for _, _, p in ch}), np.int64)
    rec_idx = np.asarray(rec_idx, np.int64)
    top_fa, above = top_forest_args(rec, top, top_par, keep, rec_idx)
    q = agent.p + controller.n_shared
    D = max(rec.delay[1], (rec.protocol_delay or rec.delay)[1]) if N > 1 else 0
    kap0 = min(rec.root_delay, T + 1)
    exo = compiled_lanes.exo_region(own(yr, np.float64), kap0, T, 0, q, history == "initial")
    common = {
        "models": [(agent, controller)],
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
        "n_max": agent.n,
        "nwmax": agent.n + controller.nc,
        "rec_idx": rec_idx,
    }
    draws = dist._draw_plan([_Rows(N, agent)], seed)
    common["draw_groups"] = [0] * len(draws)
    over = {r: v for (_, r), v in (initial or {}).items()}
    starts = np.array([v for ch in chunks for v, _, _ in ch], np.int64)
    ends = np.array([v + s for ch in chunks for v, s, _ in ch], np.int64)
    which = np.array([c + 1 for c, ch in enumerate(chunks) for _ in ch], np.int64)
    o = np.argsort(starts)
    ranges = (starts[o], ends[o], which[o])
    setup_seconds = time.perf_counter() - t_setup
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Ll]arge object.*")
        warnings.filterwarnings("ignore", message=".*[Ss]ending large graph.*")
        rng_f = client.scatter(ranges, broadcast=True, hash=False)
        dfuts = []
        for _, lo, hi, state in draws:
            mine = {r - lo: v for r, v in over.items() if lo <= r < hi}
            dfuts.append(
                client.submit(
                    _draw_task, state, lo, hi, agent.n, float(scale), rng_f, nchunk + 1, mine, pure=False, retries=3
                )
            )
        top_red = _reduce(top_fa, np.array([above[int(v)][1] for v in top]), np.array([above[int(v)][2] for v in top]))
        x0 = [client.submit(dist._pick, d, 0, pure=False, retries=3) for d in dfuts]
        topf = client.submit(_top_task, common, top_fa, top_red, x0, pure=False, retries=3)
        futs = [topf]
        for c, ch in enumerate(chunks):
            ab = {p: above[p] for p in {p for _, _, p in ch}}
            x0 = [client.submit(dist._pick, d, c + 1, pure=False, retries=3) for d in dfuts]
            futs.append(client.submit(_chunk_task, common, rec, ch, ab, x0, topf, pure=False, retries=3))
        out, summary = _merge(futs, [None] + chunks, top, N, T, rec_idx, bool(record_errors))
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


def _merge(futs, chunks, top, N: int, T: int, rec_idx, record_errors: bool):
    ef = np.full(N, np.nan)
    pd = np.zeros(N, np.int32)
    m = np.full(T + 1, -1.0)
    errors = np.full((T + 1, N), np.nan) if record_errors else None
    states = outputs = None
    best = None
    depth = max_pd = 0
    cu = []
    for t, fut in enumerate(futs):
        r = fut.result()
        if t == 0:
            slots = [(np.asarray(top, np.int64), None)]
        else:
            slots = [(v, s) for v, s, _ in chunks[t]]
        np.maximum(m, r["m"], out=m)
        if t == 0:
            ef[top] = r["ef"]
            pd[top] = r["pd"]
            if errors is not None:
                errors[:, top] = r["errors"]
        else:
            off = 0
            for v, s in slots:
                ef[v : v + s] = r["ef"][off : off + s]
                pd[v : v + s] = r["pd"][off : off + s]
                if errors is not None:
                    errors[:, v : v + s] = r["errors"][:, off : off + s]
                off += s
        if rec_idx.size:
            if states is None:
                states, outputs = r["states"], r["outputs"]
            else:
                got = np.isfinite(r["states"][:, :, 0]).any(axis=0)
                states[:, got] = r["states"][:, got]
                outputs[:, got] = r["outputs"][:, got]
        red = r["reduced"]
        key = (red["H"], -red["H_agent"])
        if best is None or key > (best["H"], -best["H_agent"]):
            best = red
        depth, max_pd = max(depth, red["depth"]), max(max_pd, red["max_pd"])
        cu.append(red["c_unique"])
        del r
        fut.release()
    vals = np.concatenate([v for v, _ in cu])
    who = np.concatenate([i for _, i in cu])
    o = np.lexsort((who, vals))  # by value, then the smallest agent first
    vals, who = vals[o], who[o]
    lead = np.ones(vals.size, bool)
    lead[1:] = vals[1:] != vals[:-1]
    summary = CounterSummary(
        best["H"], best["H_agent"], best["H_kappa"], best["H_parent"], depth, max_pd, (vals[lead], who[lead])
    )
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


def require_homogeneous(protocol, what: str) -> None:
    if protocol.heterogeneous:
        raise DelaysyncError(f"{what}: a counter-based tree runs over a cluster for identical agents only")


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
    return np.array([as_int(lab, "record", low=1, high=rec.n) - 1 for lab in record], np.int64)


def _initial(rec: CounterTree, agent, initial) -> dict:
    """Explicit initial states {(0, internal index): vector}, labels 1..N."""
    from .._validate import as_int, as_vector

    return {
        (0, as_int(lab, "simulation.initial", low=1, high=rec.n) - 1): as_vector(
            vec, f"simulation.initial[{lab!r}]", size=agent.n
        )
        for lab, vec in (initial or {}).items()
    }


def memory_spec(rec: CounterTree, agent, controller, steps: int, record_errors: bool, n_rec: int):
    """The run's sizes from the recipe (the largest delays the ranges allow)."""
    from .engines import MemorySpec

    return MemorySpec(
        rec.n,
        steps,
        agent.n,
        controller.nc,
        agent.p,
        controller.n_shared,
        rec.delay[1] if rec.n > 1 else 0,
        rec.max_protocol_delay,
        record_errors,
        n_rec,
    )


def simulate(rec: CounterTree, protocol, exosystem, opt, o, conn, what: str, xr, yr):
    """:func:`delaysync.simulate` of a :class:`CounterTree` on a cluster: the judged :class:`SimulationResult`."""
    from ..analysis.cascade import certificate_of_coefficients
    from ..analysis.horizon import HorizonInfo
    from .engines import EngineInput
    from .judge import judge_reduced, make_result

    require_homogeneous(protocol, what)
    agent, ctrl = protocol.controllers()[0]
    agent = agent if agent is not None else o.models
    if agent is None or not hasattr(agent, "n"):
        raise DelaysyncError(f"{what}: the protocol's agent model is needed")
    rec_idx = _record(rec, o.record)
    spec = memory_spec(rec, agent, ctrl, opt.steps, o.record_errors, rec_idx.size)
    hetero = False
    reference = xr
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):
        out, summ = run(
            rec,
            agent,
            ctrl,
            conn,
            steps=opt.steps,
            xr=xr,
            yr=yr,
            reference=reference,
            hetero=hetero,
            history=opt.history,
            rec_idx=rec_idx,
            record_errors=o.record_errors,
            seed=opt.seed,
            initial=_initial(rec, agent, o.initial),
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
    cu, first = summ.c_unique
    cascade = certificate_of_coefficients([(0, agent, ctrl, cu, first)], lambda k: k + 1)
    groups = [_LazyGroup(agent, ctrl, rec.n)]
    j = judge_reduced(hinfo, cascade, lambda: cu, pd, groups, out, reference, opt.tolerance, protocol)
    inp = EngineInput(
        _Labels(rec.n, pd), groups, None, xr, yr, opt.steps, hetero, opt.history, rec_idx, o.record_errors, None
    )
    return make_result(_Labels(rec.n, pd), protocol, opt, inp, out, j, secs, rec_idx, yr)


@dataclass(frozen=True)
class _LazyGroup:
    """A group of all N agents whose index is never stored (one model)."""

    agent: object
    controller: object
    N: int

    @property
    def index(self):
        return np.broadcast_to(np.int64(0), (self.N,))


@dataclass(frozen=True)
class _Labels:
    """What :func:`.judge.make_result` reads of a tree: its labels 1..N and κ_ir."""

    n_agents: int
    path_delays: np.ndarray

    @property
    def labels(self):
        return range(1, self.n_agents + 1)
