"""Subtree engine: the compiled lane kernels over the tree in pieces, so memory is O(N) small, not O(N) large.

An agent's trajectory depends only on its ancestors' (a delay only sits on the coupling to the
parent), so the tree can be run piece by piece in depth-first preorder: the agents are cut into
*pieces*, consecutive ranges [a, b) of the preorder (children in index order). Every agent of a
piece whose parent lies before the piece is the child of an ancestor of the piece's first agent,
so a piece needs, besides its own agents, only the full-horizon (y, ξ) trajectories ("inflows",
one ring row of D + T + 1 steps each) of the earlier agents that still have children at or after
it. Those rows are copied out of a piece when it ends and dropped once their last child has run.

A piece runs through exactly the lane kernels of :mod:`.compiled.lanes` (each agent's operations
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
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ...errors import DelaysyncError
from .base import EngineInput, EngineOutput
from .compiled.common import check_groups, max_link_delay, own
from .compiled.schedule import preorder
from .subtree_memory import PIECE_AGENTS, PIECE_BYTES_PER_AGENT, estimate_memory  # noqa: F401 - interface

__all__ = ["NAME", "run", "prepare", "estimate_memory", "preorder", "PIECE_AGENTS", "PIECE_BYTES_PER_AGENT"]

NAME = "subtree"


def prepare(groups, hetero: bool, nsig: int | None = None) -> None:
    """Load (or compile) the lane kernels a run will use, before the run's clock starts."""
    from .compiled import lanes as compiled_lanes

    if nsig is None:
        nsig = groups[0].agent.p if hetero else groups[0].agent.n
    compiled_lanes.get_kernel(groups, hetero, nsig)


def _group_rows(inp: EngineInput):
    """gid per agent (None: one group), int8 while there are fewer than 128 models."""
    groups = inp.groups
    if len(groups) == 1:
        return None
    gid = np.empty(inp.tree.n_agents, np.int8 if len(groups) < 128 else np.int32)
    for gi, g in enumerate(groups):
        gid[g.index] = gi
    return gid


@dataclass
class Forest:
    """Agents to run together, in local indices 0..M−1 with every parent before its children.

    ``parent`` is local (−1: outside the forest, or the exosystem for the tree's root); ``ext[i]``
    says where a root's inputs come from: −2 the exosystem (the tree's root), k ≥ 0 the row
    ``inflows[k]`` (its parent's (y, ξ) over the horizon), −1 an agent whose parent is inside.
    ``init(idx, out)`` writes the stacked initial states [x_i(0), 0] of local agents ``idx`` into
    ``out`` (zeros: only the x_i part is written; no second piece-sized array); ``pd`` the
    path delays κ_ir; ``keep_out`` the agents whose rows the caller wants back (parents of agents
    in other forests); ``rec`` (sorted local indices, their recording rows) or None.
    """

    parent: np.ndarray
    delay: np.ndarray
    protocol_delay: np.ndarray
    weight: np.ndarray
    pd: np.ndarray
    gid: np.ndarray | None
    init: Callable
    ext: np.ndarray
    inflows: list
    keep_out: np.ndarray | None = None
    rec: tuple | None = None


@dataclass
class Setting:
    """What every forest of one run shares: sizes, kernels, the exosystem's region, options, outputs."""

    T: int
    D: int
    q: int
    nwmax: int
    kern: object
    ref: np.ndarray
    exo: np.ndarray
    root_reads: tuple  #: (D0, κ_1r, κ̂_1r) of the exosystem region, clipped at T + 1
    init_hist: bool
    record_errors: bool
    states: np.ndarray
    outputs: np.ndarray
    threads: int
    piece: int

    @property
    def R(self) -> int:
        """Doubles of one full-horizon ring row: D slots of history, then steps 0..T."""
        return (self.D + self.T + 1) * self.q


def make_setting(inp: EngineInput, threads: int, piece: int, n_rec: int | None = None) -> Setting:
    """The :class:`Setting` of ``inp`` (loads the lane kernels)."""
    from .compiled import lanes as compiled_lanes
    from .compiled.lanes_schedule import LANES

    tree, groups = inp.tree, inp.groups
    T = int(inp.steps)
    ref = own(inp.reference, np.float64)
    nsig = ref.shape[1]
    p, q = check_groups(inp, nsig)
    kern = compiled_lanes.get_kernel(groups, inp.hetero, nsig, LANES)
    D = max_link_delay(tree)
    init_hist = inp.history == "initial"
    kap0, kaph0 = min(int(tree.delay[0]), T + 1), min(int(tree.protocol_delay[0]), T + 1)
    D0 = max(kap0, kaph0)
    exo = compiled_lanes.exo_region(own(inp.yr, np.float64), D0, T, 0, q, init_hist)
    n_rec = int(inp.rec_idx.size) if n_rec is None else n_rec
    n_max = max(g.agent.n for g in groups)
    states = np.full((T + 1, n_rec, n_max), np.nan) if n_rec else np.zeros((0, 0, 0))
    outputs = np.empty((T + 1, n_rec, p)) if n_rec else np.zeros((0, 0, 0))
    nwmax = max(g.agent.n + g.controller.nc for g in groups)
    return Setting(
        T,
        D,
        q,
        nwmax,
        kern,
        ref,
        exo,
        (D0, kap0, kaph0),
        init_hist,
        bool(inp.record_errors),
        states,
        outputs,
        threads,
        piece,
    )


@dataclass
class _Piece:
    """One piece planned ahead (:func:`_plan_piece`): all but its rings' contents, which come from the
    inflow rows of the pieces before it."""

    agents: np.ndarray  #: the piece's agents (global indices), in preorder
    keep: np.ndarray  #: slot-indexed (0: the virtual agent): the ring is copied out after the run
    sch: dict  #: the lane schedule of the piece
    prev: np.ndarray  #: outside parents from earlier pieces of the forest (sorted), in ring order
    ext_k: np.ndarray  #: the forest's own inflows the piece reads (sorted), after ``prev``
    ybase: np.ndarray
    xbase: np.ndarray
    params: dict  #: ``W``, ``cvec``, ``pd``, ``rec_row`` (:func:`_piece_parameters`)


def _ring_layout(f: Forest, st: Setting, agents, par, inside, prow, n_rows: int):
    """Where a piece's rings sit and each agent's y/ξ read bases (slot 0: the virtual agent).

    After the piece's own ``n_rows`` rings (``prow``: the own-ring row of each agent's parent
    inside the piece) come the exosystem's region, then the rows of outside parents: earlier
    pieces of this forest (``prev``) or the forest's own inflows (``ext_k``). Returns (prev,
    ext_k, ybase, xbase, is_root).
    """
    T, D, q, R = st.T, st.D, st.q, st.R
    D0, kap0, kaph0 = st.root_reads
    S = agents.size
    ext = f.ext[agents]
    prev = np.unique(par[~inside & (par >= 0)])
    ext_k = np.unique(ext[~inside & (par < 0) & (ext >= 0)])
    exo_at = n_rows * R
    in_at = exo_at + st.exo.size
    kappa = np.minimum(np.asarray(f.delay[agents], np.int64), T + 1)
    kappa_hat = np.minimum(np.asarray(f.protocol_delay[agents], np.int64), T + 1)
    base = np.empty(S, np.int64)
    li = np.flatnonzero(inside)
    base[li] = prow[li] * R
    sel = np.flatnonzero(~inside & (par >= 0))
    base[sel] = in_at + np.searchsorted(prev, par[sel]) * R  # prev is sorted (np.unique)
    sel = np.flatnonzero(~inside & (par < 0) & (ext >= 0))
    base[sel] = in_at + prev.size * R + np.searchsorted(ext_k, ext[sel]) * R
    ybase = np.empty(S + 1, np.int64)
    xbase = np.empty(S + 1, np.int64)
    ybase[0] = xbase[0] = exo_at
    ybase[1:] = base + (D - kappa) * q
    xbase[1:] = base + (D - kappa_hat) * q
    is_root = ext == -2  # the tree's root: reads the exosystem's region
    for r in np.flatnonzero(is_root) + 1:
        ybase[r] = exo_at + (D0 - kap0) * q
        xbase[r] = exo_at + (D0 - kaph0) * q
    return prev, ext_k, ybase, xbase, is_root


def _piece_rings(f: Forest, st: Setting, pc: _Piece, inflow: dict) -> np.ndarray:
    """The piece's flat ring array: its own rings (zero), the exosystem's region, then the inflow rows."""
    R = st.R
    exo_at = int(pc.sch["n_rows"]) * R
    in_at = exo_at + st.exo.size
    hist = np.zeros(in_at + (pc.prev.size + pc.ext_k.size) * R)
    hist[exo_at:in_at] = st.exo
    for j, u in enumerate(pc.prev):
        hist[in_at + j * R : in_at + (j + 1) * R] = inflow[int(u)]
    at_ext = in_at + pc.prev.size * R
    for j, k in enumerate(pc.ext_k):
        hist[at_ext + j * R : at_ext + (j + 1) * R] = f.inflows[int(k)]
    return hist


def _piece_parameters(f: Forest, st: Setting, agents: np.ndarray, is_root: np.ndarray) -> dict:
    """A piece's per-agent lane-kernel arguments ``W``, ``cvec``, ``pd``, ``rec_row`` (slot 0: the
    virtual agent in front, which feeds nothing and has no error)."""
    S, T = agents.size, st.T
    W = np.zeros((S + 1, st.nwmax))
    f.init(agents, W[1:])
    w = np.asarray(f.weight[agents], dtype=float)
    cvec = np.empty(S + 1)
    cvec[0] = 0.5
    cvec[1:] = w / (2.0 + w)  # coupling_coefficients, elementwise: the same bits
    cvec[1:][is_root] = 0.5
    pd = np.empty(S + 1, np.int64)
    pd[0] = T + 1
    pd[1:] = f.pd[agents]
    recorded = f.rec is not None and f.rec[0].size
    rec_row = np.full(S + 1, -1, np.int64) if recorded else np.zeros(0, np.int64)  # empty: the kernel reads none
    if recorded:
        rs, rr = f.rec
        at = np.minimum(np.searchsorted(rs, agents), rs.size - 1)
        hit = rs[at] == agents
        rec_row[1:][hit] = rr[at[hit]]
    return {"W": W, "cvec": cvec, "pd": pd, "rec_row": rec_row}


def _plan_piece(f: Forest, st: Setting, order, pos, last, a: int, b: int) -> _Piece:
    """Everything of piece [a, b) of the preorder that does not depend on the pieces before it."""
    from .compiled.lanes_schedule import LANES, ParentTree, lane_schedule, lock_step_safe

    T = st.T
    agents = order[a:b].astype(np.int64)
    S = agents.size
    par = f.parent[agents].astype(np.int64)
    ppos = np.where(par >= 0, pos[np.maximum(par, 0)], -1).astype(np.int64)
    inside = ppos >= a
    lpar = np.empty(S + 1, np.int64)
    lpar[0] = -1
    lpar[1:] = np.where(inside, ppos - a + 1, 0)
    gid = np.zeros(S + 1, np.int64)
    if f.gid is not None:
        gid[1:] = f.gid[agents]
    keep = np.zeros(S + 1, np.bool_)
    keep[1:] = last[agents] >= b  # a child after this piece: the ring is copied out at the end
    if f.keep_out is not None:
        keep[1:] |= f.keep_out[agents]
    threads = st.threads if S * (T + 1) >= 100_000 else 1
    # links delayed by κ, κ̂ ≥ 1 may share a batch (a chain in lock-step lanes); the virtual agent's
    # children read complete inflow rows (or the exosystem), never its ring
    delayed = np.ones(S + 1, np.bool_)
    delayed[1:] = ~inside | lock_step_safe(f.delay[agents], f.protocol_delay[agents])
    sch = lane_schedule(ParentTree(lpar, delayed), gid, threads, LANES, keep, relabel=False)
    prev, ext_k, ybase, xbase, is_root = _ring_layout(
        f, st, agents, par, inside, sch["row"][lpar[1:]], int(sch["n_rows"])
    )
    return _Piece(agents, keep, sch, prev, ext_k, ybase, xbase, _piece_parameters(f, st, agents, is_root))


#: pieces are planned one ahead on a thread while the kernels run (they release the GIL)
PLAN_AHEAD = True


def run_forest(f: Forest, st: Setting, progress=None):
    """Run forest ``f`` piece by piece; (errors_final, max_error raw, errors or None, rows kept out, most rows).

    ``max_error`` raw holds −1 where no agent of the forest had an error yet; ``rows`` maps local
    agents of ``keep_out`` to their full-horizon (y, ξ) row. The next piece is planned
    (:func:`_plan_piece`: its schedule, ring layout, parameters and initial states, mostly scattered
    reads of N-sized arrays) on a thread while the lane kernels run the current one; only its rings'
    inflow rows wait for the current piece.
    """
    from concurrent.futures import ThreadPoolExecutor

    from .compiled import lanes as compiled_lanes
    from .compiled.lanes import RUN_ARGS
    from .compiled.lanes_schedule import LANES

    T, R = st.T, st.R
    M = f.parent.size
    order, pos, last = preorder(f.parent)
    ef_all = np.full(M, np.nan)
    m_all = np.full(T + 1, -1.0)
    errors_all = np.full((T + 1, M), np.nan) if st.record_errors else None
    lane_ref = compiled_lanes.lane_reference(st.ref, T)
    inflow: dict[int, np.ndarray] = {}  # agent → its (y, ξ) ring row over the horizon (D slots first)
    rows_out: dict[int, np.ndarray] = {}
    most = 0
    starts = list(range(0, M, st.piece))
    ahead = PLAN_AHEAD and len(starts) > 1
    with ThreadPoolExecutor(max_workers=1) if ahead else _Inline() as pool:
        nxt = pool.submit(_plan_piece, f, st, order, pos, last, 0, min(M, st.piece))
        for a in starts:
            b = min(M, a + st.piece)
            pc = nxt.result()
            if b < M:
                nxt = pool.submit(_plan_piece, f, st, order, pos, last, b, min(M, b + st.piece))
            agents, sch, S = pc.agents, pc.sch, pc.agents.size
            hist = _piece_rings(f, st, pc, inflow)
            ef = np.full(S + 1, np.nan)
            errors = np.full((T + 1, S + 1), np.nan) if st.record_errors else np.zeros((0, 0))
            cm = compiled_lanes.error_maxima(sch, T, LANES)
            top_b0, top_b1 = sch["top_batches"]
            # the lane kernel's arguments by name (tail maxima: none, tq = T + 1)
            values = dict(top_b0=top_b0, top_b1=top_b1, cb_lo=sch["cb_lo"], cb_hi=sch["cb_hi"], bat_g=sch["bat_g"])
            values.update(T=T, k0=0, D=st.D, R=st.R, init_hist=st.init_hist, cont=False, seq=sch["seq"])
            values.update(bat_ptr=sch["bat_ptr"], hist=hist, ref=lane_ref, ybase=pc.ybase, xbase=pc.xbase)
            values.update(row=sch["row"], srow=np.zeros(0, np.int64), sv_in=np.zeros(0), sv_out=np.zeros(0), cm=cm)
            values.update(ef=ef, errors=errors, states=st.states, outputs=st.outputs, tq=T + 1)
            values.update(tm=np.full(S + 1, -1.0), lanes=LANES)
            st.kern.run_lanes(*RUN_ARGS.bind(values, **pc.params))
            ef_all[agents] = ef[1:]
            np.maximum(m_all, compiled_lanes.largest_errors(cm, T, LANES), out=m_all)
            if errors_all is not None:
                errors_all[:, agents] = errors[:, 1:]
            for u in [u for u in inflow if last[u] < b]:  # every child has run: the row is no longer read
                del inflow[u]
            row = sch["row"]
            for k_ in np.flatnonzero(pc.keep[1:]):
                j, u = int(row[k_ + 1]), int(agents[k_])
                r_ = hist[j * R : (j + 1) * R].copy()
                if last[u] >= b:
                    inflow[u] = r_
                if f.keep_out is not None and f.keep_out[u]:
                    rows_out[u] = r_
            most = max(most, len(inflow))
            if progress is not None and b < M:
                progress(int(st.T * b // M), st.T)
            del hist, sch, errors, pc
    return ef_all, m_all, errors_all, rows_out, most


class _Inline:
    """A stand-in for a one-thread pool that runs every task at once (one piece: nothing to overlap)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def submit(self, fn, *args):
        from concurrent.futures import Future

        fut: Future = Future()
        fut.set_result(fn(*args))
        return fut


def whole_tree(inp: EngineInput) -> Forest:
    """The tree of ``inp`` as one :class:`Forest` (global indices; the root reads the exosystem)."""
    tree, groups = inp.tree, inp.groups
    N = tree.n_agents
    gid_all = _group_rows(inp)

    def init(agents: np.ndarray, W: np.ndarray) -> None:
        # np.take gathers the rows 3x faster than fancy indexing (a preorder piece reads them scattered)
        if gid_all is None:
            W[:, : groups[0].agent.n] = np.take(inp.X0[0], agents, axis=0)
            return
        gl = gid_all[agents]
        for gi, (g, x0) in enumerate(zip(groups, inp.X0)):
            sel = np.flatnonzero(gl == gi)
            if sel.size:
                W[sel, : g.agent.n] = np.take(x0, np.searchsorted(g.index, agents[sel]), axis=0)

    ext = _ExtRoot(N)
    rec = None
    if inp.rec_idx.size:
        if np.unique(inp.rec_idx).size != inp.rec_idx.size:
            raise DelaysyncError("subtree engine: recorded agents must be distinct")
        by = np.argsort(inp.rec_idx, kind="stable")
        rec = (np.asarray(inp.rec_idx, np.int64)[by], by.astype(np.int64))
    return Forest(
        np.ascontiguousarray(tree.parent),
        tree.delay,
        tree.protocol_delay,
        tree.weight,
        tree.path_delays,
        gid_all,
        init,
        ext,
        [],
        None,
        rec,
    )


class _ExtRoot:
    """``Forest.ext`` of a whole tree without an N-sized array: −2 for agent 0 (the root), else −1."""

    def __init__(self, N: int):
        self.N = N

    def __getitem__(self, idx):
        idx = np.asarray(idx)
        return np.where(idx == 0, -2, -1).astype(np.int64)


def run(
    inp: EngineInput, *, piece: int | None = None, threads: int | None = None, history_budget=None, layout: str = "auto"
) -> EngineOutput:
    """Run ``inp`` piece by piece (see the module notes); same results as the compiled engine, bit for bit.

    ``piece``: agents per piece (default :data:`PIECE_AGENTS`). ``extra`` of the result: ``pieces``,
    ``piece_agents``, ``max_inflow_rows`` (most full-horizon rows held at once), ``threads``,
    ``schedule`` ("subtree").
    """
    from .compiled import engine as compiled

    compiled.require_numba()
    if inp.state is not None or inp.keep_state:
        raise DelaysyncError("subtree engine: continuing a run (keep_state, resume_from) needs engine 'compiled'")
    threads = compiled.n_threads() if threads is None else max(1, int(threads))
    piece = PIECE_AGENTS if piece is None else max(1, int(piece))
    t_setup = time.perf_counter()
    st = make_setting(inp, threads, piece)
    f = whole_tree(inp)
    setup_seconds = time.perf_counter() - t_setup
    ef, m, errors, _, most = run_forest(f, st, inp.progress)
    if inp.progress is not None:
        inp.progress(st.T, st.T)
    n_rec = int(inp.rec_idx.size)
    return EngineOutput(
        ef,
        np.where(m >= 0.0, m, np.nan),
        NAME,
        errors=errors,
        states=st.states if n_rec else None,
        outputs=st.outputs if n_rec else None,
        setup_seconds=setup_seconds,
        extra={
            "pieces": -(-inp.tree.n_agents // piece),
            "piece_agents": piece,
            "max_inflow_rows": most,
            "threads": threads,
            "schedule": "subtree",
        },
    )
