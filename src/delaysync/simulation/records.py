"""Whose trajectories a run keeps: ``record="auto"``, ``"all"``, labels, and the readable subset.

``simulate(record=...)`` and the CLI's ``--plot``/``--out`` choose here; nothing here grows with N × T
(the auto rule caps the recorded values at :data:`AUTO_RECORD_FLOATS`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ModelError
from ..network import Tree
from .labels import find_label

__all__ = [
    "DEFAULT_RECORD_LIMIT",
    "AUTO_RECORD_AGENTS",
    "AUTO_RECORD_FLOATS",
    "default_record",
    "readable_subset",
    "record_indices",
    "at_ranks",
]

DEFAULT_RECORD_LIMIT = 50  #: "all" trajectories are recorded by default only up to this many agents
AUTO_RECORD_AGENTS = 12  #: ``record="auto"`` on a larger network: this many agents (:func:`readable_subset`)
AUTO_RECORD_FLOATS = 4_000_000  #: ``record="auto"`` keeps at most this many recorded state values (32 MB)


def record_indices(tree: Tree, record, steps: int, n: int, resume: bool) -> np.ndarray:
    """Internal indices of the agents whose trajectories are recorded (``record`` of :func:`~.run.simulate`)."""
    if isinstance(record, str) and record == "auto":
        return _auto_record(tree, steps, n, resume)
    if record == "all":
        return np.arange(tree.n_agents)
    if record is None:
        return np.zeros(0, np.int64)
    idx = np.array([find_label(tree, lab, "record") for lab in record], dtype=np.int64)
    _, first, counts = np.unique(idx, return_index=True, return_counts=True)
    if counts.size and counts.max() > 1:  # the engines keep one row per recorded agent
        k = int(np.argmax(counts > 1))
        lab = list(record)[int(first[k])]
        raise ModelError(f"record: node {lab!r} is listed {int(counts[k])} times; list each agent once")
    return idx


def default_record(tree: Tree, limit: int = DEFAULT_RECORD_LIMIT) -> Sequence | str:
    """ "all" for small networks, else the root and a handful of the deepest agents."""
    if tree.n_agents <= limit:
        return "all"
    deepest = np.argsort(tree.path_delays)[-(limit - 1) :]
    return [tree.labels[0]] + [tree.labels[i] for i in deepest if i != 0]


def readable_subset(path_delays: np.ndarray, count: int = AUTO_RECORD_AGENTS) -> np.ndarray:
    """Internal indices of a few agents worth drawing: the root, the deepest, and some in between.

    Half of ``count`` are the agents with the largest path delay κ_ir (the last to synchronize),
    the rest spread evenly over the others ranked by κ_ir, the root (index 0) first.

    Parameters
    ----------
    path_delays : ndarray (N,)
        κ_ir of every agent, internal order.
    count : int
        How many to pick (all of them when N ≤ count).

    Returns
    -------
    ndarray of int
        Sorted internal indices.
    """
    N = len(path_delays)
    if N <= count:
        return np.arange(N)
    n_deep = count // 2
    # ranks in the stable ascending order of κ_ir: the last n_deep, and an even spread over the rest
    spread = np.linspace(0, N - n_deep - 1, count - n_deep).round().astype(np.int64)
    ranks = np.concatenate([spread, np.arange(N - n_deep, N)])
    picked = at_ranks(np.asarray(path_delays), ranks)
    return np.unique(np.concatenate([[0], picked]))[:count]


#: :func:`at_ranks` counts (bincounts) up to this many distinct values; above, it sorts
MAX_COUNTED_VALUE = 1 << 24
#: values :func:`at_ranks` scans at a time (its temporaries are a block's, not N's)
SCAN_BLOCK = 1 << 22


def at_ranks(values: np.ndarray, ranks: np.ndarray) -> np.ndarray:
    """``np.argsort(values, kind="stable")[ranks]`` without sorting N values, for integers ≥ 0.

    κ_ir are small integers (a few hundred on a random tree of 10⁸ agents): counting them (a
    bincount per block of :data:`SCAN_BLOCK` values) gives the value at each rank, and one more scan,
    block by block, the index — the k-th occurrence of that value, ties in index order as the stable
    sort has them. At 10⁸ agents the sort took about 10 s of ``record="auto"``'s choice of a dozen
    agents; one bincount of all N values and a scan per value picked 0.3–0.45 s at 2·10⁷, these two
    scans in blocks ≈ 0.075 s. Other values (negative, float, larger than
    :data:`MAX_COUNTED_VALUE`) are sorted. Ranks outside 0 .. N − 1 raise IndexError.
    """
    ranks = np.asarray(ranks, np.int64)
    if ranks.size and (ranks.min() < 0 or ranks.max() >= values.size):
        raise IndexError(f"at_ranks: ranks must lie in 0 .. {values.size - 1}; got {ranks.min()} .. {ranks.max()}")
    if values.dtype.kind not in "iu" or values.size == 0 or values.min() < 0 or values.max() > MAX_COUNTED_VALUE:
        return np.argsort(values, kind="stable")[ranks]
    # counted block by block: bincount copies int32 values into int64 first, and N at once were
    # 8 N fresh bytes (0.2 s of page faults at 2·10⁷, more than the counting)
    counts = np.zeros(int(values.max()) + 1, np.int64)
    for lo in range(0, values.size, SCAN_BLOCK):
        counts += np.bincount(values[lo : lo + SCAN_BLOCK], minlength=counts.size)
    first = np.concatenate([[0], np.cumsum(counts)])  # first[v]: rank of the first value v
    value_at = np.searchsorted(first, ranks, side="right") - 1
    need = ranks - first[value_at]  # the occurrence of its value each rank wants (0: the first)
    picked = np.unique(value_at)
    last = np.zeros(first.size, np.int64)  # the last occurrence wanted, per value
    np.maximum.at(last, value_at, need)
    wanted = np.zeros(first.size, np.bool_)
    wanted[picked] = True
    seen = np.zeros(first.size, np.int64)  # occurrences of each picked value before the block
    out = np.empty(ranks.size, np.int64)
    for lo in range(0, values.size, SCAN_BLOCK):
        blk = values[lo : lo + SCAN_BLOCK]
        hit = np.flatnonzero(wanted[blk])
        hv = blk[hit]
        here = np.bincount(hv, minlength=first.size)
        for v in np.flatnonzero(wanted):  # the values some rank still waits for
            sel = np.flatnonzero((value_at == v) & (need >= seen[v]) & (need < seen[v] + here[v]))
            if sel.size:
                out[sel] = lo + hit[hv == v][need[sel] - seen[v]]
            seen[v] += here[v]
            wanted[v] = seen[v] <= last[v]
        if not wanted.any():  # every rank found: the rest of the values need no scan
            break
    return out


def _auto_record(tree: Tree, steps: int, n: int, resume: bool) -> np.ndarray:
    """``record="auto"``: every agent up to :data:`DEFAULT_RECORD_LIMIT`, else :func:`readable_subset`,
    as many as :data:`AUTO_RECORD_FLOATS` allows over T + 1 steps (none when continuing a run)."""
    if resume:
        return np.zeros(0, np.int64)
    fit = AUTO_RECORD_FLOATS // max(1, (steps + 1) * max(n, 1))
    idx = np.arange(tree.n_agents) if tree.n_agents <= DEFAULT_RECORD_LIMIT else readable_subset(tree.path_delays)
    return idx[: min(idx.size, fit)].astype(np.int64)
