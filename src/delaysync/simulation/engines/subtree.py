"""Subtree engine: the compiled lane kernels over the tree in pieces, so memory is O(N) small, not O(N) large.

An agent's trajectory depends only on its ancestors' (a delay only sits on the coupling to the
parent), so the tree can be run piece by piece in depth-first preorder: the agents are cut into
*pieces*, consecutive ranges [a, b) of the preorder (children in index order). Every agent of a
piece whose parent lies before the piece is the child of an ancestor of the piece's first agent,
so a piece needs, besides its own agents, only the full-horizon (y, ξ) trajectories ("inflows",
one ring row of D + T + 1 steps each) of the earlier agents that still have children at or after
it. Those rows are copied out of a piece when it ends and dropped once their last child has run.

A piece runs through exactly the lane kernels of :mod:`.compiled_lanes` (each agent's operations
are those of the one-process compiled run, in the same order), with one *virtual* agent in front
(local index 0) whose children are the piece's agents with an outside parent; their reads are
pointed at the inflow rows instead (the real root's at the exosystem's region). The virtual agent
has no error (its first error step is T + 1) and its results are dropped. So the results — final
errors, the per-step maximum error, recordings — are bitwise those of the compiled engine.

Memory (bytes, N agents, T steps, q = p + n_shared, n the largest state):

* per agent, kept for the whole run: parent (4), κ and κ̂ (1 each for delays ≤ 255), the initial
  state (8 n), the final error (8), κ_ir (4), preorder position, agent and last child's position
  (4 each): 34 + 8 n, plus the caller's model groups (8, an index per agent);
* per piece in flight (``piece`` agents, default :data:`PIECE_AGENTS`): the lane kernels' own
  buffers, about :data:`PIECE_BYTES_PER_AGENT` per agent;
* inflow rows: at most (depth + 1) · 8 q (D + T + 1) — in a random recursive tree a few dozen,
  one for a path.
"""

from __future__ import annotations

import time

import numpy as np

from ...errors import DelaysyncError
from .base import EngineInput, EngineOutput
from .compiled_common import max_link_delay, numba, own
from .subtree_memory import PIECE_AGENTS, PIECE_BYTES_PER_AGENT, estimate_memory  # noqa: F401 - interface

__all__ = ["NAME", "run", "prepare", "estimate_memory", "preorder", "PIECE_AGENTS", "PIECE_BYTES_PER_AGENT"]

NAME = "subtree"

if numba is not None:

    @numba.njit(cache=True, nogil=True)
    def _preorder(parent):
        """(order, pos, last): depth-first preorder (children in index order), its inverse, and the
        preorder position of every agent's last child (−1 for a leaf); parent[i] < i, so two sweeps."""
        N = parent.size
        nxt = np.ones(N, np.int32)  # subtree sizes, then the next free preorder slot under each agent
        for i in range(N - 1, 0, -1):
            nxt[parent[i]] += nxt[i]
        pos = np.empty(N, np.int32)
        last = np.full(N, -1, np.int32)
        pos[0] = 0
        sz0 = nxt[0]
        nxt[0] = 1
        for i in range(1, N):
            p = parent[i]
            s = nxt[i]
            pos[i] = nxt[p]
            nxt[p] += s
            last[p] = pos[i]  # children in increasing index get increasing slots: the last one wins
            nxt[i] = pos[i] + 1
        order = nxt  # reuse the buffer
        for i in range(N):
            order[pos[i]] = i
        return order, pos, last, sz0

    @numba.njit(cache=True, nogil=True)
    def _local_depths(parent):
        d = np.zeros(parent.size, np.int64)
        for i in range(1, parent.size):
            d[i] = d[parent[i]] + 1
        return d


def preorder(parent: np.ndarray):
    """(order, pos, last) of :func:`_preorder` as int32 arrays (numba needed)."""
    order, pos, last, _ = _preorder(np.ascontiguousarray(parent))
    return order, pos, last


def prepare(groups, hetero: bool, nsig: int | None = None) -> None:
    """Load (or compile) the lane kernels a run will use, before the run's clock starts."""
    from . import compiled_lanes

    if nsig is None:
        nsig = groups[0].agent.p if hetero else groups[0].agent.n
    compiled_lanes.get_kernel(groups, hetero, nsig)


class _Local:
    """The piece as a tree for :func:`.compiled_lanes_schedule.lane_schedule` (parent, depths)."""

    def __init__(self, parent: np.ndarray):
        self.parent = parent
        self.n_agents = parent.size
        self.depths = _local_depths(parent)


def _group_rows(inp: EngineInput):
    """Per group: its sorted internal indices (to find an agent's row of X0); gid per agent (None: one group)."""
    groups = inp.groups
    if len(groups) == 1:
        return None
    N = inp.tree.n_agents
    gid = np.empty(N, np.int8 if len(groups) < 128 else np.int32)
    for gi, g in enumerate(groups):
        gid[g.index] = gi
    return gid


def run(inp: EngineInput, *, piece: int | None = None, threads: int | None = None, history_budget=None,
        layout: str = "auto") -> EngineOutput:  # fmt: skip
    """Run ``inp`` piece by piece (see the module notes); same results as the compiled engine, bit for bit.

    ``piece``: agents per piece (default :data:`PIECE_AGENTS`). ``extra`` of the result: ``pieces``,
    ``piece_agents``, ``max_inflow_rows`` (most full-horizon rows held at once), ``threads``,
    ``schedule`` ("subtree").
    """
    from . import compiled, compiled_lanes
    from .compiled_lanes_schedule import LANES, lane_schedule

    compiled.require_numba()
    if inp.state is not None or inp.keep_state:
        raise DelaysyncError("subtree engine: continuing a run (keep_state, resume_from) needs engine 'compiled'")
    tree, groups = inp.tree, inp.groups
    N, T = tree.n_agents, int(inp.steps)
    ref = own(inp.reference, np.float64)
    nsig = ref.shape[1]
    p, q = compiled._check_groups(inp, nsig)
    kern = compiled_lanes.get_kernel(groups, inp.hetero, nsig, LANES)
    threads = compiled.n_threads() if threads is None else max(1, int(threads))
    piece = PIECE_AGENTS if piece is None else max(1, int(piece))
    t_setup = time.perf_counter()
    D = max_link_delay(tree)
    R = (D + T + 1) * q
    nwmax = max(g.agent.n + g.controller.nc for g in groups)
    parent = np.ascontiguousarray(tree.parent)
    order, pos, last = preorder(parent)
    gid_all = _group_rows(inp)
    pd_all = tree.path_delays
    init_hist = inp.history == "initial"
    kap0, kaph0 = min(int(tree.delay[0]), T + 1), min(int(tree.protocol_delay[0]), T + 1)
    D0 = max(kap0, kaph0)
    exo = compiled_lanes._exo_region(own(inp.yr, np.float64), D0, T, 0, q, init_hist)
    ef_all = np.full(N, np.nan)
    m_all = np.full(T + 1, -1.0)
    errors_all = np.full((T + 1, N), np.nan) if inp.record_errors else None
    n_rec = int(inp.rec_idx.size)
    rec_sorted = rec_rows = None
    if n_rec:
        if np.unique(inp.rec_idx).size != n_rec:
            raise DelaysyncError("subtree engine: recorded agents must be distinct")
        by = np.argsort(inp.rec_idx, kind="stable")
        rec_sorted, rec_rows = np.asarray(inp.rec_idx, np.int64)[by], by.astype(np.int64)
    n_max = max(g.agent.n for g in groups)
    states = np.full((T + 1, n_rec, n_max), np.nan) if n_rec else np.zeros((0, 0, 0))
    outputs = np.empty((T + 1, n_rec, p)) if n_rec else np.zeros((0, 0, 0))
    inflow: dict[int, np.ndarray] = {}  # agent → its (y, ξ) ring row over the horizon (D slots first)
    most = 0
    setup_seconds = time.perf_counter() - t_setup
    n_pieces = 0
    for a in range(0, N, piece):
        b = min(N, a + piece)
        n_pieces += 1
        agents = order[a:b].astype(np.int64)
        S = agents.size
        par = parent[agents].astype(np.int64)
        ppos = np.where(par >= 0, pos[np.maximum(par, 0)], -1).astype(np.int64)
        inside = ppos >= a
        lpar = np.empty(S + 1, np.int64)
        lpar[0] = -1
        lpar[1:] = np.where(inside, ppos - a + 1, 0)
        gid = np.zeros(S + 1, np.int64)
        if gid_all is not None:
            gid[1:] = gid_all[agents]
        keep = np.zeros(S + 1, np.bool_)
        keep[1:] = last[agents] >= b  # a child after this piece: the ring is copied out at the end
        sch = lane_schedule(_Local(lpar), gid, threads if S * (T + 1) >= 100_000 else 1, LANES, keep)
        row = sch["row"]
        n_rows = int(sch["n_rows"])
        ext = [int(u) for u in np.unique(par[~inside]) if u >= 0]
        missing = [u for u in ext if u not in inflow]
        if missing:  # pragma: no cover - the preorder guarantees every outside parent was kept
            raise DelaysyncError(f"subtree engine: internal error, no inflow for agent {missing[0]}")
        exo_at = n_rows * R
        in_at = exo_at + exo.size
        hist = np.zeros(in_at + len(ext) * R)
        hist[exo_at:in_at] = exo
        for j, u in enumerate(ext):
            hist[in_at + j * R : in_at + (j + 1) * R] = inflow[u]
        kap = np.minimum(np.asarray(tree.delay[agents], np.int64), T + 1)
        kaph = np.minimum(np.asarray(tree.protocol_delay[agents], np.int64), T + 1)
        base = np.empty(S, np.int64)
        li = np.flatnonzero(inside)
        base[li] = row[lpar[1:][li]] * R
        lo_ = np.flatnonzero(~inside & (par >= 0))
        if lo_.size:
            ext_a = np.asarray(ext, np.int64)
            base[lo_] = in_at + np.searchsorted(ext_a, par[lo_]) * R  # ext is sorted (np.unique)
        base[~inside & (par < 0)] = -1  # the real root: its reads are set below
        ybase = np.empty(S + 1, np.int64)
        xbase = np.empty(S + 1, np.int64)
        ybase[0] = xbase[0] = exo_at
        ybase[1:] = base + (D - kap) * q
        xbase[1:] = base + (D - kaph) * q
        is_root = agents == 0
        if is_root.any():
            r = int(np.flatnonzero(is_root)[0]) + 1
            ybase[r] = exo_at + (D0 - kap0) * q
            xbase[r] = exo_at + (D0 - kaph0) * q
        W = np.zeros((S + 1, nwmax))
        for gi, (g, x0) in enumerate(zip(groups, inp.X0)):
            sel = np.flatnonzero(gid[1:] == gi)
            if sel.size:
                rows_ = agents[sel] if len(groups) == 1 else np.searchsorted(g.index, agents[sel])
                W[1 + sel, : g.agent.n] = x0[rows_]
        w = np.asarray(tree.weight[agents], dtype=float)
        cvec = np.empty(S + 1)
        cvec[0] = 0.5
        cvec[1:] = w / (2.0 + w)  # coupling_coefficients, elementwise: the same bits
        cvec[1:][is_root] = 0.5
        pd = np.empty(S + 1, np.int64)
        pd[0] = T + 1
        pd[1:] = pd_all[agents]
        srow = np.full(S + 1, -1, np.int64)
        ef = np.full(S + 1, np.nan)
        errors = np.full((T + 1, S + 1), np.nan) if inp.record_errors else np.zeros((0, 0))
        rec_row = np.full(S + 1, -1, np.int64)
        if rec_sorted is not None:
            at = np.minimum(np.searchsorted(rec_sorted, agents), rec_sorted.size - 1)
            hit = rec_sorted[at] == agents
            rec_row[1:][hit] = rec_rows[at[hit]]
        cb_lo, cb_hi = sch["cb_lo"], sch["cb_hi"]
        cm = np.full((max(cb_lo.size, 1), T + 1), -1.0)
        t0, t1 = sch["top_batches"]
        kern.run_lanes(t0, t1, cb_lo, cb_hi, sch["bat_g"], T, 0, D, init_hist, False, sch["seq"], sch["bat_ptr"], W,
                       hist, ref.ravel(), cvec, ybase, xbase, pd, row, srow, np.zeros(0), np.zeros(0), cm, ef, errors,
                       rec_row, states, outputs, LANES)  # fmt: skip
        ef_all[agents] = ef[1:]
        np.maximum(m_all, cm.max(axis=0), out=m_all)
        if errors_all is not None:
            errors_all[:, agents] = errors[:, 1:]
        for u in [u for u in inflow if last[u] < b]:  # every child has run: the row is no longer read
            del inflow[u]
        for k_ in np.flatnonzero(keep[1:]):
            j = int(row[k_ + 1])
            inflow[int(agents[k_])] = hist[j * R : (j + 1) * R].copy()
        most = max(most, len(inflow))
        if inp.progress is not None and b < N:
            inp.progress(int(T * b // N), T)
        del hist, W, sch, errors
    if inp.progress is not None:
        inp.progress(T, T)
    max_error = np.where(m_all >= 0.0, m_all, np.nan)
    return EngineOutput(ef_all, max_error, NAME, errors=errors_all, states=states if n_rec else None,
                        outputs=outputs if n_rec else None, setup_seconds=setup_seconds,
                        extra={"pieces": n_pieces, "piece_agents": piece, "max_inflow_rows": most,
                               "threads": threads, "schedule": "subtree"})  # fmt: skip
