"""Batches of the lane kernels (:mod:`.lanes`): which agents run together, which ring each writes.

Per model a stack of *ready* agents (parent done); the fullest stack gives the next batch of up to
``lanes`` agents, popped from the top so the walk stays depth-first and few rings are alive at a
time. A batch left short (a chain has one ready agent at a time) takes its agents' children, then
theirs, over delayed links (κ, κ̂ ≥ 1): in lock-step the child reads its parent's step k − κ, which
an earlier step of the loop wrote. A ring holds an agent's (y, ξ) over the whole horizon and goes
back to a free list once all the agent's children have run, so the rings in use stay few and in
cache. Independent subtrees (the split of :func:`.schedule.subtree_schedule`) are phases of their
own, run in parallel, one pool of rings each.
"""

from __future__ import annotations

import numpy as np

from . import schedule as cs  # its numba helpers exist only with numba
from .common import numba

__all__ = ["LANES", "ParentTree", "lane_schedule"]

#: agents per batch: two AVX2 registers (or one AVX-512 register) of doubles per quantity
LANES = 8

if numba is not None:

    @numba.njit(cache=True, nogil=True)
    def _stack_of(a, gid, kid_start, keep):
        """The ready stack of agent a: 2·model, + 1 for a leaf (no children, not kept)."""
        leaf = kid_start[a + 1] == kid_start[a] and not (keep.size > 0 and keep[a])
        return 2 * gid[a] + (1 if leaf else 0)

    @numba.njit(cache=True, nogil=True)
    def _next_stack(top, lanes):
        """The stack the next batch comes from: a full batch of leaves first (their parents' rings go
        back soonest), else the fullest stack."""
        for h in range(1, top.size, 2):
            if top[h] >= lanes:
                return h
        g = 0
        for h in range(1, top.size):
            if top[h] > top[g]:
                g = h
        return g

    @numba.njit(cache=True, nogil=True)
    def _chain_fill(seq, at, m, lanes, g, kid_start, kids, gid, member, chained, delayed):
        """Fill a batch of m < lanes agents with their children (then grandchildren …) of model g over
        delayed links (``delayed[c]``: κ, κ̂ ≥ 1, so in lock-step lanes the child reads its parent's
        step k − κ, already written); returns the new size. ``chained[c]`` marks the ones taken."""
        j = 0
        while j < m and m < lanes:
            a = seq[at + j]
            for t in range(kid_start[a], kid_start[a + 1]):
                c = kids[t]
                if m < lanes and member[c] and gid[c] == g and delayed[c]:
                    seq[at + m] = c
                    chained[c] = True
                    m += 1
            j += 1
        return m

    @numba.njit(cache=True, nogil=True)
    def _lane_batches(
        agents, seeds, parent, kid_start, kids, gid, G, lanes, member, permanent, row, rem, keep, delayed, chained
    ):
        """Batches of up to ``lanes`` ready agents of one model, and ring rows from a free list.

        Ready agents wait in two stacks per model, leaves (no ring: nothing reads their outputs)
        apart from agents with children, so that most batches are all leaves or all parents and a
        batch of leaves skips the ring writes altogether.

        ``agents`` are this phase's agents (``member[a]``), ``seeds`` those whose parent ran
        before the phase. Returns (seq, bat_n, bat_g, row, n_rows): the agents in batch order, each
        batch's size and model, and fills ``row[a]`` (numbered from 0) for every phase agent with
        children; ``rem`` counts children still to run. With ``permanent`` rows are never reused (the
        top of the tree, read by later phases); n_rows is the number of rows taken. An agent with
        ``keep[a]`` (``keep`` empty: none) counts one child more, never run: it gets a row even as a
        leaf and its row is never reused (the subtree engine copies such rings out after the run).
        A batch that would leave lanes empty takes its agents' children over delayed links
        (``delayed``, empty: none; :func:`_chain_fill`), so a chain runs eight agents at a time.
        """
        G2 = 2 * G  # stack 2g: model g's agents with a ring, 2g + 1: its leaves
        cnt = np.zeros(G2 + 1, np.int64)
        for a in agents:
            cnt[_stack_of(a, gid, kid_start, keep) + 1] += 1
        for g in range(G2):
            cnt[g + 1] += cnt[g]
        stack = np.empty(max(agents.size, 1), np.int64)
        top = np.zeros(G2, np.int64)
        for a in seeds:
            g = _stack_of(a, gid, kid_start, keep)
            stack[cnt[g] + top[g]] = a
            top[g] += 1
        nmax = agents.size
        seq = np.empty(max(nmax, 1), np.int64)
        bat_n = np.empty(max(nmax, 1), np.int64)
        bat_g = np.empty(max(nmax, 1), np.int64)
        free = np.empty(max(agents.size, 1), np.int64)
        nfree = 0
        n_rows = 0
        nb = 0
        done = 0
        release = np.empty(lanes, np.int64)
        while done < agents.size:
            g = _next_stack(top, lanes)
            m = min(lanes, top[g])
            top[g] -= m
            base = cnt[g] + top[g]
            for l in range(m):
                seq[done + l] = stack[base + l]
            if m < lanes and delayed.size > 0:
                m = _chain_fill(seq, done, m, lanes, g // 2, kid_start, kids, gid, member, chained, delayed)
            bat_n[nb] = m
            bat_g[nb] = g // 2
            nb += 1
            nrel = 0
            for l in range(m):
                a = seq[done + l]
                nk = kid_start[a + 1] - kid_start[a]
                if keep.size > 0 and keep[a]:
                    nk += 1
                if nk > 0:
                    if nfree > 0:
                        nfree -= 1
                        row[a] = free[nfree]
                    else:
                        row[a] = n_rows
                        n_rows += 1
                    rem[a] = nk
                pa = parent[a]
                if not permanent and pa >= 0 and member[pa]:
                    rem[pa] -= 1
                    if rem[pa] == 0:
                        release[nrel] = row[pa]
                        nrel += 1
            for j in range(nrel):  # after this batch's own rows: a ring is never read and written at once
                free[nfree] = release[j]
                nfree += 1
            for l in range(m):
                a = seq[done + l]
                for j in range(kid_start[a], kid_start[a + 1]):
                    c = kids[j]
                    if member[c] and not (delayed.size > 0 and chained[c]):
                        h = _stack_of(c, gid, kid_start, keep)
                        stack[cnt[h] + top[h]] = c
                        top[h] += 1
            done += m
        return seq[: agents.size], bat_n[:nb].copy(), bat_g[:nb].copy(), n_rows


def _phases(tree, parent: np.ndarray, threads: int) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """The top of the tree (serial), then every non-empty chunk of independent subtrees (parallel).

    Also the children as CSR (kid_start, kids), computed once by the split. Only the split of
    :func:`.schedule.subtree_schedule` is needed, not its rings.
    """
    N = tree.n_agents
    top, sub, sizes, assign, _, kid_start, kids = cs.subtree_split(parent, np.asarray(tree.depths), threads, 1)
    order, base = np.concatenate([top, sub]).astype(np.int64), top.size
    chunk_lo, chunk_hi = cs.chunk_bounds(base, sizes, assign)
    phases = [order[:base]] + [order[lo:hi] for lo, hi in zip(chunk_lo, chunk_hi) if hi > lo and N > base]
    if sum(ph.size for ph in phases) != N:  # the split left agents out: one serial phase after the top
        phases = [order[:base], order[base:]]
    return phases, kid_start, kids


#: below this many agents the chunks' batches are made one after the other (threads cost more)
_PARALLEL_MIN = 1 << 16


def _phase_batches(agents, permanent, member, parent, kid_start, kids, gid, G, lanes, row, rem, keep_, delayed):
    """One phase's batches (:func:`_lane_batches`), its rows numbered from 0; ``member`` is all False
    before and after (a phase marks its own agents), so one array serves phases run in turn."""
    agents = np.ascontiguousarray(agents, dtype=np.int64)
    member[agents] = True
    par = parent[agents]
    seeds = agents[(par < 0) | ~member[np.maximum(par, 0)]]
    chained = np.zeros(parent.size if delayed.size else 0, np.bool_)
    out = _lane_batches(
        agents, seeds, parent, kid_start, kids, gid, G, lanes, member, permanent, row, rem, keep_, delayed, chained
    )
    member[agents] = False
    return out


def _phases_in_turn(phases, member, shared):
    return [_phase_batches(ph, False, member, *shared) for ph in phases]


#: from this many agents the schedule is made on the tree relabelled in preorder (see :func:`lane_schedule`)
_RELABEL_MIN = 1 << 15


class ParentTree:
    """A forest given by its parent array (parent[i] < i, roots −1), as :func:`lane_schedule` reads a
    tree: ``parent``, ``n_agents``, ``depths`` and ``delayed`` (agents whose link to their parent is
    delayed, κ, κ̂ ≥ 1; None: unknown, no chains in batches) — a tree relabelled in preorder, a piece."""

    def __init__(self, parent: np.ndarray, delayed: np.ndarray | None = None):
        self.parent = parent
        self.n_agents = parent.size
        self.depths = cs.local_depths(parent)
        self.delayed = delayed


def lock_step_safe(kappa, kappa_hat) -> np.ndarray:
    """Links with κ ≥ 1 and κ̂ ≥ 1: a child may share its parent's batch (it reads step k − κ, written)."""
    return (np.asarray(kappa) >= 1) & (np.asarray(kappa_hat) >= 1)


def delayed_links(tree) -> np.ndarray | None:
    """Per agent whether its link to its parent has κ ≥ 1 and κ̂ ≥ 1 (a ``ParentTree``'s own, or a Tree's)."""
    if isinstance(tree, ParentTree):
        return tree.delayed
    return lock_step_safe(tree.delay, tree.protocol_delay)


def lane_schedule(tree, gid, threads: int, lanes: int = LANES, keep=None, relabel: bool | None = None) -> dict:
    """Batches and ring rows: the top of the tree first (one thread), then subtree chunks in parallel.

    On one thread the whole tree is one phase (no split to compute, every ring reused).

    ``relabel`` (default: from :data:`_RELABEL_MIN` agents) makes the schedule on the tree
    relabelled in depth-first preorder and maps it back: the walk is the same (preorder keeps
    every agent's children in their order), but a subtree's agents are neighbours in memory, so
    the walk reads its arrays nearly in order instead of one cache miss per access in a tree
    labelled at random (10⁶ agents: 0.45 → 0.2 s). A tree already in preorder (the subtree
    engine's pieces) passes ``relabel=False``.

    The top's ring rows come first, then one pool per chunk. Returns a dict
    with ``seq`` (agents in batch order), ``bat_ptr`` (batch b is ``seq[bat_ptr[b]:bat_ptr[b + 1]]``),
    ``bat_n``, ``bat_g`` (its model), ``top_batches``, ``cb_lo``/``cb_hi`` (each chunk's
    batch range), ``row`` (own ring row of every agent, −1 for a leaf), ``n_rows``, ``fill``
    (mean occupied lanes).
    """
    N = tree.n_agents
    if relabel if relabel is not None else N >= _RELABEL_MIN:
        order, pos, _ = cs.preorder(np.ascontiguousarray(tree.parent, dtype=np.int64))
        par = np.asarray(tree.parent)[order]
        lpar = np.where(par >= 0, pos[np.maximum(par, 0)], -1).astype(np.int64)
        del par, pos
        kp = None if keep is None else np.asarray(keep)[order]
        dl = delayed_links(tree)
        sub = ParentTree(lpar, None if dl is None else dl[order])
        sch = lane_schedule(sub, np.asarray(gid)[order], threads, lanes, kp, relabel=False)
        sch["seq"] = order[sch["seq"]].astype(np.int64)
        row = np.empty(N, np.int64)
        row[order] = sch["row"]
        sch["row"] = row
        return sch
    parent = np.ascontiguousarray(tree.parent, dtype=np.int64)
    G = int(gid.max()) + 1 if N else 1
    if threads > 1:
        phases, kid_start, kids = _phases(tree, parent, threads)
    else:
        kid_start, kids = cs.children(parent)
        phases = [np.arange(N, dtype=np.int64)]
    row = np.full(N, -1, np.int64)
    rem = np.zeros(N, np.int64)
    keep_ = np.zeros(0, np.bool_) if keep is None else np.ascontiguousarray(keep, dtype=np.bool_)
    dl = delayed_links(tree)
    delayed = np.zeros(0, np.bool_) if dl is None else np.ascontiguousarray(dl, dtype=np.bool_)
    # the top's rows are read by later phases: never reused
    shared = (parent, kid_start, kids, gid, G, lanes, row, rem, keep_, delayed)
    member = np.zeros(N, np.bool_)
    results = [_phase_batches(phases[0], len(phases) > 1, member, *shared)]
    chunks = phases[1:]
    if len(chunks) > 1 and N >= _PARALLEL_MIN:  # independent subtrees: their batches on threads (nogil)
        from concurrent.futures import ThreadPoolExecutor

        W = min(threads, len(chunks))  # worker w makes chunks w, w + W, ... with a member array of its own
        with ThreadPoolExecutor(max_workers=W) as pool:
            parts = list(pool.map(lambda w: _phases_in_turn(chunks[w::W], np.zeros(N, np.bool_), shared), range(W)))
        results += [parts[i % W][i // W] for i in range(len(chunks))]
    else:
        results += _phases_in_turn(chunks, member, shared)
    ba, bn, bg, bounds = [], [], [], []
    nb = n_rows = 0
    for ph, (a_, n_, g_, nr) in zip(phases, results):
        if n_rows:  # each phase numbered its rows from 0: shift them after the earlier phases'
            mine = ph[row[ph] >= 0]
            row[mine] += n_rows
        n_rows += int(nr)
        ba.append(a_)
        bn.append(n_)
        bg.append(g_)
        bounds.append((nb, nb + n_.size))
        nb += n_.size
    bat_n = np.concatenate(bn).astype(np.int64)
    return {
        "seq": np.ascontiguousarray(np.concatenate(ba), dtype=np.int64),
        "bat_ptr": np.concatenate([[0], np.cumsum(bat_n)]).astype(np.int64),
        "bat_n": bat_n,
        "bat_g": np.concatenate(bg).astype(np.int64),
        "top_batches": bounds[0],
        "cb_lo": np.asarray([b[0] for b in bounds[1:]] or [0], np.int64)[: max(len(bounds) - 1, 0)],
        "cb_hi": np.asarray([b[1] for b in bounds[1:]] or [0], np.int64)[: max(len(bounds) - 1, 0)],
        "row": row,
        "n_rows": n_rows,
        "fill": float(bat_n.mean()) if bat_n.size else 0.0,
    }
