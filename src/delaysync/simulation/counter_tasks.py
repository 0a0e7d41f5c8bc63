"""The worker side of a cluster run on a ``"random-counter"`` tree (:mod:`.distributed_counter`).

A chunk task builds its forest from the recipe (its subtrees as (root, size, parent) triples),
runs it as any forest (:func:`.distributed_tasks.forest_task`) and reduces over its agents what the
verdict needs; a draw task finds each row's task from the chunks' label ranges. The driver
imports the array builders too: the top is built the same way.
"""

from __future__ import annotations

import numpy as np

from ..network.counter import CounterTree
from ..network.paths import path_sums
from . import distributed_tasks as tasks


def _pd_dtype(rec: CounterTree):
    """int32 for κ_ir where the largest possible sum fits (the rule of :func:`~delaysync.network.paths.path_sums`)."""
    return np.int32 if rec.root_delay + rec.delay[1] * (rec.n - 1) < 2**31 else np.int64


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
        "pd": cat["pd"].astype(_pd_dtype(rec)),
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
        "c_unique": _by_group(c, ids, fa["gid"]),
        "c_kids": (float(c[kid].min()), float(c[kid].max())) if (kid := ids != 0).any() else None,
    }


def _by_group(c: np.ndarray, ids: np.ndarray, gid) -> dict:
    """{group: (distinct c, first agent of each)} of these agents."""
    if gid is None:
        return {0: _first_of_each(c, ids)}
    g = np.asarray(gid)
    return {int(k): _first_of_each(c[g == k], ids[g == k]) for k in np.unique(g)}


def _first_of_each(c: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distinct values of ``c``, sorted; the smallest of ``ids`` with each), ``ids`` sorted."""
    cu, first = np.unique(c, return_index=True)
    return cu, np.asarray(ids, np.int64)[first]


def _chunk_task(common: dict, rec: CounterTree, roots: list, above: dict, x0_parts, top_result):
    fa, depth, H = chunk_forest_args(rec, roots, above, common["rec_idx"])
    if common["n_models"] > 1:
        fa["gid"] = _gid(fa["ids"], common["n_models"])
    red = _reduce(fa, depth, H)
    del depth, H
    out = tasks.forest_task(common, fa, x0_parts, top_result)
    out["pd"] = fa["pd"]
    out["reduced"] = red
    return out


def _top_task(common: dict, fa: dict, red: dict, x0_parts):
    out = tasks.forest_task(common, fa, x0_parts, None)
    out["pd"] = fa["pd"]
    out["reduced"] = red
    return out


def _rows_task(lo, hi, starts: np.ndarray, ends: np.ndarray, chunk: np.ndarray, g: int = 0, M: int = 1):
    """The task of rows lo..hi−1 of group g (agents g + r·M): the chunk whose label range holds it (1..), else 0."""
    i = g + np.arange(lo, hi, dtype=np.int64) * M
    if starts.size == 0:  # the root alone: every agent in the top
        return np.zeros(i.size, np.int16)
    k = np.searchsorted(starts, i, side="right") - 1
    kk = np.maximum(k, 0)
    inside = (k >= 0) & (i < ends[kk])
    return np.where(inside, chunk[kk], 0).astype(np.int16)


def _draw_task(state, lo: int, hi: int, n: int, scale: float, ranges, n_tasks: int, override, g: int = 0, M: int = 1):
    """Rows lo..hi−1 of group g (agents g + r·M) redrawn; each row's task from the chunks' label ranges."""
    return tasks.draw_task(state, hi - lo, n, scale, _rows_task(lo, hi, *ranges, g, M), n_tasks, override)


def _gid(ids: np.ndarray, M: int) -> np.ndarray:
    """The group (model) of agents ``ids`` when M label-less models are dealt in turn: i mod M."""
    return (np.asarray(ids, np.int64) % M).astype(np.int8 if M < 128 else np.int32)
