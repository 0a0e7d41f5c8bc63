"""Schedules of the compiled engine: in which order agents run and which ring each one writes.

Two schedules (see :mod:`delaysync.simulation.engines.compiled`): breadth-first levels
(:func:`schedule`) and depth-first subtrees with rings reused by depth (:func:`subtree_schedule`).
Both return a :class:`~delaysync.simulation.engines.base.Schedule`; both need numba (the
engine checks for it before it schedules).
"""

from __future__ import annotations

import heapq

import numpy as np

from ....errors import DelaysyncError
from ....network.paths import subtree_sizes
from ..base import Schedule
from .common import numba  # None without numba (or with DELAYSYNC_DISABLE_NUMBA)
from .memory import choose_block, ring_bytes

__all__ = [
    "schedule",
    "subtree_schedule",
    "pick_schedule",
    "even_chunks",
    "children",
    "local_depths",
    "preorder",
    "chunk_bounds",
    "PARALLEL_LEVEL_WIDTH",
    "MAX_TOP",
    "PARALLEL_MIN_WORK",
]

#: a level at least this wide is split over threads; narrower runs of levels go through one thread
PARALLEL_LEVEL_WIDTH = 512
#: the depth-first schedule opens up at most this many subtrees (deep chains use the level schedule)
MAX_TOP = 20_000
#: a level is also split over threads when it holds at least this many agent-steps of one block
PARALLEL_MIN_WORK = 20_000


if numba is not None:

    @numba.njit(cache=True, nogil=True)
    def children(parent):
        """Children of every agent in index order, as CSR: kids[start[u]:start[u + 1]]."""
        N = parent.size
        start = np.zeros(N + 1, np.int64)
        for i in range(1, N):
            start[parent[i] + 1] += 1
        for i in range(N):
            start[i + 1] += start[i]
        fill = start[:-1].copy()
        kids = np.empty(max(N - 1, 1), np.int64)
        for i in range(1, N):
            kids[fill[parent[i]]] = i
            fill[parent[i]] += 1
        return start, kids

    @numba.njit(cache=True, nogil=True)
    def _bfs(parent):
        """Breadth-first order (levels in turn, siblings together, in their parents' order) and depths."""
        N = parent.size
        start, kids = children(parent)
        order = np.empty(N, np.int64)
        depth = np.zeros(N, np.int64)
        order[0] = 0
        tail = 1
        for head in range(N):
            u = order[head]
            for j in range(start[u], start[u + 1]):
                c = kids[j]
                depth[c] = depth[u] + 1
                order[tail] = c
                tail += 1
        return order, depth[order], start[1:] - start[:-1]


if numba is not None:

    @numba.njit(cache=True, nogil=True)
    def _forest_preorder(parent):
        """(order, pos, last) of a forest (parent[i] < i; roots have parent −1, taken in index order):
        depth-first preorder with children in index order, its inverse, and the preorder position of
        every agent's last child (−1 for a leaf)."""
        N = parent.size
        nxt = np.ones(N, np.int32)  # subtree sizes, then the next free preorder slot under each agent
        for i in range(N - 1, -1, -1):
            if parent[i] >= 0:
                nxt[parent[i]] += nxt[i]
        pos = np.empty(N, np.int32)
        last = np.full(N, -1, np.int32)
        off = 0
        for i in range(N):
            p = parent[i]
            s = nxt[i]
            if p < 0:
                pos[i] = off
                off += s
            else:
                pos[i] = nxt[p]
                nxt[p] += s
                last[p] = pos[i]  # children in increasing index get increasing slots: the last one wins
            nxt[i] = pos[i] + 1
        order = nxt  # reuse the buffer
        for i in range(N):
            order[pos[i]] = i
        return order, pos, last

    @numba.njit(cache=True, nogil=True)
    def _local_depths(parent):
        """Depths of a forest whose parents come first (parent[i] < i, roots −1)."""
        d = np.zeros(parent.size, np.int64)
        for i in range(parent.size):
            if parent[i] >= 0:
                d[i] = d[parent[i]] + 1
        return d


def preorder(parent: np.ndarray):
    """(order, pos, last) of :func:`_forest_preorder` as int32 arrays (numba needed)."""
    return _forest_preorder(np.ascontiguousarray(parent))


def local_depths(parent: np.ndarray) -> np.ndarray:
    """Depth of every agent of a forest with parent[i] < i (roots −1 are depth 0), int64 (numba needed)."""
    return _local_depths(np.ascontiguousarray(parent))


def schedule(
    tree, threads: int, width: int = PARALLEL_LEVEL_WIDTH, block_of=None, nchunk: int | None = None
) -> Schedule:
    """The breadth-first ("levels") :class:`Schedule`.

    ``order`` is breadth-first (every level after the one above it, siblings together in their
    parents' order); every parent has a ring row of its own. Segments cover positions: a wide
    level is one parallel segment (cut into ``nchunk`` chunks, default 4 per thread),
    consecutive narrow levels one serial run.
    """
    N = tree.n_agents
    parent = np.ascontiguousarray(tree.parent, dtype=np.int64)
    order, depth_o, nkids = _bfs(parent)
    pos = np.empty(N, np.int64)
    pos[order] = np.arange(N)
    has_child = nkids[order] > 0
    hrow = np.full(N, -1, np.int64)
    nrows = int(np.count_nonzero(has_child))
    hrow[has_child] = np.arange(nrows)
    hpar = np.full(N, -1, np.int64)
    if N > 1:
        hpar[1:] = hrow[pos[parent[order[1:]]]]
    counts = np.bincount(depth_o)
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    if block_of is not None:  # long blocks: narrower levels are worth a parallel launch too
        width = min(width, max(4 * threads, -(-PARALLEL_MIN_WORK // int(block_of(nrows)))))
    wide = (counts >= width) if threads > 1 else np.zeros(counts.size, bool)
    # a new segment starts at every wide level and at a narrow level that follows a wide one
    new = wide.copy()
    new[0] = True
    new[1:] |= wide[:-1]
    first = np.flatnonzero(new)
    seg_lo = starts[first]
    seg_hi = np.append(starts[first[1:]], N).astype(np.int64)
    seg_par = wide[first].astype(np.bool_)
    chunk_ptr, chunk_lo, chunk_hi = even_chunks(
        seg_lo, seg_hi, seg_par, max(1, 4 * threads) if nchunk is None else nchunk
    )
    return Schedule(
        order,
        pos,
        hrow,
        hpar,
        nrows,
        seg_lo,
        seg_hi,
        seg_par,
        chunk_ptr,
        chunk_lo,
        chunk_hi,
        np.ones(N, np.bool_),
        "levels",
    )


def even_chunks(seg_lo, seg_hi, seg_par, nchunk: int):
    """(chunk_ptr, chunk_lo, chunk_hi): every parallel segment cut into ``nchunk`` equal position ranges."""
    ptr = [0]
    lo, hi = [], []
    for s in range(seg_lo.size):
        if seg_par[s]:
            n = int(seg_hi[s] - seg_lo[s])
            for c in range(nchunk):
                lo.append(int(seg_lo[s]) + (n * c) // nchunk)
                hi.append(int(seg_lo[s]) + (n * (c + 1)) // nchunk)
        ptr.append(len(lo))
    return (np.asarray(ptr, np.int64), np.asarray(lo or [0], np.int64), np.asarray(hi or [0], np.int64))


if numba is not None:

    @numba.njit(cache=True, nogil=True)
    def _preorder(start, kids, roots):
        """Depth-first preorder of the subtrees under ``roots`` (children in index order), and sizes."""
        N = start.size - 1
        out = np.empty(N, np.int64)
        sizes = np.zeros(roots.size, np.int64)
        stack = np.empty(N, np.int64)
        n = 0
        for r in range(roots.size):
            top = 0
            stack[0] = roots[r]
            first = n
            while top >= 0:
                u = stack[top]
                top -= 1
                out[n] = u
                n += 1
                for j in range(start[u + 1] - 1, start[u] - 1, -1):  # push in reverse: pop in index order
                    top += 1
                    stack[top] = kids[j]
            sizes[r] = n - first
        return out[:n], sizes


def subtree_schedule(tree, threads: int, chunks_per_thread: int = 1) -> Schedule:
    """Depth-first schedule whose rings are reused by depth, so they stay in cache.

    The tree is split into a small *top* (run first, breadth-first, on one thread, every parent
    with a ring of its own) and independent subtrees below it: starting from the root, the
    largest subtree is opened up (its root joins the top, its children become subtrees) until
    none holds more than N / (4 · chunks). The subtrees are dealt to ``chunks_per_thread · threads``
    chunks, largest first onto the least loaded chunk, and the chunks run in parallel. Inside a
    chunk agents go in depth-first preorder, so when an agent at depth d runs, every earlier agent
    at depth d has finished its subtree and the chunk's ring for depth d can be reused: memory is
    (top parents + chunks · depth) rings instead of one per parent.

    Returns a :class:`Schedule` with ``mode = "subtrees"``.
    """
    N = tree.n_agents
    parent = np.ascontiguousarray(tree.parent, dtype=np.int64)
    depth = np.asarray(tree.depths)
    top, sub, sizes, assign, roots, kid_start, _ = subtree_split(parent, depth, threads, chunks_per_thread)
    order = np.concatenate([top, sub]).astype(np.int64)
    pos = np.empty(N, np.int64)
    pos[order] = np.arange(N)
    base = top.size
    chunk_lo, chunk_hi = chunk_bounds(base, sizes, assign)
    nkids = kid_start[1:] - kid_start[:-1]
    hrow = np.full(N, -1, np.int64)
    top_par = nkids[top] > 0 if top.size else np.zeros(0, bool)
    n_top_rows = int(np.count_nonzero(top_par))
    hrow[pos[top[top_par]]] = np.arange(n_top_rows)
    dmin = int(depth[roots].min()) if roots.size else 0
    per_chunk = max(int(depth.max()) - dmin + 1, 1) if N else 1
    for ci in range(chunk_lo.size):
        seg = order[chunk_lo[ci] : chunk_hi[ci]]
        has = nkids[seg] > 0
        hrow[chunk_lo[ci] + np.flatnonzero(has)] = n_top_rows + ci * per_chunk + (depth[seg[has]] - dmin)
    nrows = n_top_rows + chunk_lo.size * per_chunk
    hpar = np.full(N, -1, np.int64)
    if N > 1:
        par_o = parent[order]
        has_par = par_o >= 0
        hpar[has_par] = hrow[pos[par_o[has_par]]]
    # two lanes in lockstep are safe unless the second overwrites the ring the first reads
    pair_ok = np.ones(N, np.bool_)
    if N > 1:
        pair_ok[:-1] = ~((hrow[1:] >= 0) & (hrow[1:] == hpar[:-1]))
    seg_lo = np.asarray([0, base], np.int64)
    seg_hi = np.asarray([base, N], np.int64)
    parallel = threads > 1 and chunk_lo.size > 1
    seg_par = np.asarray([False, parallel], np.bool_)
    chunk_ptr = np.asarray([0, 0, chunk_lo.size if parallel else 0], np.int64)
    if not chunk_lo.size:
        chunk_lo = chunk_hi = np.zeros(1, np.int64)
    return Schedule(
        order, pos, hrow, hpar, nrows, seg_lo, seg_hi, seg_par, chunk_ptr, chunk_lo, chunk_hi, pair_ok, "subtrees"
    )


def subtree_split(parent: np.ndarray, depth: np.ndarray, threads: int, chunks_per_thread: int = 1):
    """The split of :func:`subtree_schedule`: (top, sub, sizes, assign, roots, kid_start, kids).

    ``top`` is the opened-up top (parents before children), ``sub`` the preorder of the
    subtrees under ``roots`` (``sizes`` agents each, dealt to chunk ``assign``, grouped by chunk),
    ``kid_start``/``kids`` the children as CSR (the lane schedule reuses them).
    """
    N = parent.size
    size = subtree_sizes(parent)
    nchunk = max(1, chunks_per_thread * threads)
    target = max(N // (4 * nchunk), 1)
    kid_start, kids_order = children(parent)
    heap = [(-int(size[0]), 0)]
    top = []
    while heap and -heap[0][0] > target and len(top) < MAX_TOP:
        _, v = heapq.heappop(heap)
        top.append(v)
        for c in kids_order[kid_start[v] : kid_start[v + 1]]:
            heapq.heappush(heap, (-int(size[c]), int(c)))
    roots = np.asarray(sorted((v for _, v in heap), key=lambda v: -size[v]), np.int64)
    # largest subtree first onto the least loaded chunk
    load = [(0, c) for c in range(nchunk)]
    assign = np.empty(roots.size, np.int64)
    for i, r in enumerate(roots):
        ld, c = heapq.heappop(load)
        assign[i] = c
        heapq.heappush(load, (ld + int(size[r]), c))
    by_chunk = np.argsort(assign, kind="stable")
    roots = roots[by_chunk]
    assign = assign[by_chunk]
    top = np.asarray(top, np.int64)
    top = top[np.argsort(depth[top], kind="stable")] if top.size else top  # parents before children
    if roots.size:
        sub, sizes = _preorder(kid_start, kids_order, roots)
    else:
        sub, sizes = np.zeros(0, np.int64), np.zeros(0, np.int64)
    return top, sub, sizes, assign, roots, kid_start, kids_order


def chunk_bounds(base: int, sizes: np.ndarray, assign: np.ndarray):
    """Position ranges [lo, hi) of the chunks that got subtrees (``assign`` sorted), after the top."""
    csum = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    used = np.unique(assign)
    chunk_lo = np.asarray([base + csum[np.searchsorted(assign, c, "left")] for c in used], np.int64)
    chunk_hi = np.asarray([base + csum[np.searchsorted(assign, c, "right")] for c in used], np.int64)
    return chunk_lo, chunk_hi


def pick_schedule(tree, threads: int, T: int, D: int, q: int, budget: int, layout: str) -> Schedule:
    """Depth-first subtrees with rings reused by depth (they stay in cache) when the whole horizon fits
    for every ring; else breadth-first levels in time blocks, one ring per parent."""
    if layout not in ("auto", "subtrees", "levels"):
        raise DelaysyncError(f"compiled engine: layout must be 'auto', 'subtrees' or 'levels'; got {layout!r}")
    sub = subtree_schedule(tree, threads) if layout != "levels" else None
    if sub is not None and (layout == "subtrees" or ring_bytes(max(sub.nrows, 1), q, D + T + 1) <= budget):
        return sub
    return schedule(tree, threads, block_of=lambda rows: choose_block(T, D, rows, q, budget))
