"""Compiled agent-major engine (numba): a tree is a cascade, so agents advance one after another.

Once a parent's outputs over a time block [t0, t0 + B) are known, each child runs that whole
block with its own state in a few cache lines, reading the parent's (y, ξ) history. Agents are
processed depth level by depth level (a level depends only on the one above it); wide levels are
split over threads (``prange``), runs of narrow levels go through one thread in parent-first
order.

Memory: every agent that has children keeps a ring of its last L = D + B outputs (y, ξ), with D
the largest non-root link delay; leaves keep nothing. The block length B is chosen from a
memory budget (a single block, i.e. the whole horizon per agent, when it fits), so memory is
O(N · (D + B)), never O(N · T), also on deep trees. Summary errors (per-agent final error and
the per-step maximum over agents) are reduced as the run goes.

numba is optional (``pip install delaysync[fast]``): :func:`numba_available` tells whether this
engine can run; the time-major numpy engine gives the same numbers (to rounding) without it.
Arithmetic is plain IEEE double (no fastmath), so the two engines agree to ~1e-12 relative.
"""

from __future__ import annotations

import time

import numpy as np

from .errors import DelaysyncError

try:  # pragma: no cover - depends on the environment
    import numba
    from numba import njit, prange

    _NUMBA_ERROR = None
except Exception as exc:  # pragma: no cover - depends on the environment
    numba = None
    _NUMBA_ERROR = exc

#: default cap on the bytes of the per-agent output rings (the block length B follows from it)
DEFAULT_HISTORY_BUDGET = 512 * 2**20
#: a level at least this wide is split over threads; narrower runs of levels go through one thread
PARALLEL_LEVEL_WIDTH = 512
#: below this many agent-steps ``engine="auto"`` keeps the numpy engine (JIT start-up would dominate)
AUTO_MIN_AGENT_STEPS = 2_000_000


def numba_available() -> bool:
    """True when numba can be imported (the compiled engine can run)."""
    return numba is not None


def require_numba() -> None:
    if numba is None:
        raise DelaysyncError(
            "engine 'compiled' needs numba, which is not installed (pip install 'delaysync[fast]'); "
            f"use engine='numpy' or 'auto' ({type(_NUMBA_ERROR).__name__}: {_NUMBA_ERROR})"
        )


def n_threads() -> int:
    return int(numba.get_num_threads()) if numba is not None else 1


# ----------------------------------------------------------------------------------- memory
def history_rows_bound(N: int) -> int:
    """Agents with children: at most N − 1 (a tree with N agents has N − 1 links)."""
    return max(N - 1, 0)


def fixed_bytes(N: int, steps: int, nw: int, q: int, n_state: int, p: int, record_errors: bool = False,
                n_recorded: int = 0) -> int:
    """Bytes the compiled engine needs besides the output rings."""
    per_agent = 8 * nw + 8 * 12 + 8 * n_state  # state W; 12 int64/float64 per-agent arrays; initial states
    rec = 8 * ((steps + 1) * (N if record_errors else 0) + (steps + 1) * n_recorded * (n_state + p + 1))
    ref = 8 * (steps + 1) * (n_state + p) * 3
    return int(N * per_agent + rec + ref + (1 << 20))


def ring_bytes(n_rows: int, q: int, length: int) -> int:
    return int(8 * n_rows * q * length)


def choose_block(steps: int, max_delay: int, n_rows: int, q: int, budget: int) -> int:
    """Block length B: the whole horizon (T + 1) if its rings fit in ``budget``, else the largest that fits."""
    per_slot = max(8 * n_rows * q, 1)
    L = budget // per_slot
    B = int(L - max_delay)
    return int(max(1, min(steps + 1, B)))


# ------------------------------------------------------------------------------- kernels
if numba is not None:

    @njit(cache=True, nogil=True)
    def _advance(a, t0, t1, T, L, init_hist, err_state, nsig, gid, cvec, kap, kaph, pd, par, hrow, W, hist,
                 ref, yr, optr, ocol, oval, uptr, ucol, uval, nwg, p, q, u, wn, o, maxe, ef, errors, rec_row,
                 states, outputs, ng_state):
        """Advance agent ``a`` over steps t0 .. t1-1 (computing outputs/errors at each k, updating to k+1)."""
        g = gid[a]
        nw = nwg[g]
        nst = ng_state[g]
        op = optr[g]
        oc = ocol[g]
        ov = oval[g]
        up = uptr[g]
        uc = ucol[g]
        uv = uval[g]
        for r in range(nw):
            u[r] = W[a, r]
        ca = cvec[a]
        ka = kap[a]
        kh = kaph[a]
        pda = pd[a]
        pa = par[a]
        hr = hrow[a]
        hp = hrow[pa] if pa >= 0 else -1
        rr = rec_row[a]
        rec_err = errors.shape[0] > 0
        nxi = q - p
        for k in range(t0, t1):
            # outputs (y, ξ) = O W
            for r in range(q):
                s = 0.0
                for j in range(op[r], op[r + 1]):
                    s += ov[j] * u[oc[j]]
                o[r] = s
            if hr >= 0:
                sl = k % L
                for r in range(q):
                    hist[hr, sl, r] = o[r]
            # delayed-regulation error, defined for k ≥ κ_ir
            if k >= pda:
                jr = k - pda
                e = 0.0
                if err_state:
                    for r in range(nsig):
                        d = u[r] - ref[jr, r]
                        e += d * d
                else:
                    for r in range(nsig):
                        d = o[r] - ref[jr, r]
                        e += d * d
                e = np.sqrt(e)
                if e > maxe[k - t0]:
                    maxe[k - t0] = e
                if k == T:
                    ef[a] = e
                if rec_err:
                    errors[k, a] = e
            if rr >= 0:
                for r in range(nst):
                    states[k, rr, r] = u[r]
                for r in range(p):
                    outputs[k, rr, r] = o[r]
            if k == T:
                break
            # what arrived from the parent (node -1 = exosystem: y = y_r, ξ = 0)
            jy = k - ka
            jx = k - kh
            if pa < 0:
                if jy >= 0:
                    for r in range(p):
                        u[nw + r] = ca * (o[r] - yr[jy, r])
                elif init_hist:
                    for r in range(p):
                        u[nw + r] = ca * (o[r] - yr[0, r])
                else:
                    for r in range(p):
                        u[nw + r] = ca * o[r]
                for r in range(nxi):
                    u[nw + p + r] = ca * o[p + r]
            else:
                if jy >= 0:
                    sy = jy % L
                    for r in range(p):
                        u[nw + r] = ca * (o[r] - hist[hp, sy, r])
                elif init_hist:
                    for r in range(p):
                        u[nw + r] = ca * (o[r] - hist[hp, 0, r])
                else:
                    for r in range(p):
                        u[nw + r] = ca * o[r]
                if jx >= 0:
                    sx = jx % L
                    for r in range(nxi):
                        u[nw + p + r] = ca * (o[p + r] - hist[hp, sx, p + r])
                elif init_hist:
                    for r in range(nxi):
                        u[nw + p + r] = ca * (o[p + r] - hist[hp, 0, p + r])
                else:
                    for r in range(nxi):
                        u[nw + p + r] = ca * o[p + r]
            # W⁺ = [M  B̄  B̂] [W; ζ̄; ζ̂]  (sparse rows)
            for r in range(nw):
                s = 0.0
                for j in range(up[r], up[r + 1]):
                    s += uv[j] * u[uc[j]]
                wn[r] = s
            for r in range(nw):
                u[r] = wn[r]
        for r in range(nw):
            W[a, r] = u[r]

    @njit(cache=True, parallel=True, nogil=True)
    def _run_block(t0, t1, T, L, init_hist, err_state, nsig, order, seg_lo, seg_hi, seg_par, nchunk, chunk_max,
                   gid, cvec, kap, kaph, pd, par, hrow, W, hist, ref, yr, optr, ocol, oval, uptr, ucol, uval, nwg,
                   p, q, ef, errors, rec_row, states, outputs, ng_state):
        nb = t1 - t0
        dim = uptr.shape[1] - 1 + q
        u0 = np.empty(dim)
        wn0 = np.empty(dim)
        o0 = np.empty(q)
        for s in range(seg_lo.size):
            lo = seg_lo[s]
            hi = seg_hi[s]
            if seg_par[s]:
                n = hi - lo
                for c in prange(nchunk):
                    a0 = lo + (n * c) // nchunk
                    a1 = lo + (n * (c + 1)) // nchunk
                    u = np.empty(dim)
                    wn = np.empty(dim)
                    o = np.empty(q)
                    mx = chunk_max[c, :nb]
                    for idx in range(a0, a1):
                        _advance(order[idx], t0, t1, T, L, init_hist, err_state, nsig, gid, cvec, kap, kaph, pd,
                                 par, hrow, W, hist, ref, yr, optr, ocol, oval, uptr, ucol, uval, nwg, p, q, u, wn,
                                 o, mx, ef, errors, rec_row, states, outputs, ng_state)
            else:
                mx = chunk_max[0, :nb]
                for idx in range(lo, hi):
                    _advance(order[idx], t0, t1, T, L, init_hist, err_state, nsig, gid, cvec, kap, kaph, pd, par,
                             hrow, W, hist, ref, yr, optr, ocol, oval, uptr, ucol, uval, nwg, p, q, u0, wn0, o0,
                             mx, ef, errors, rec_row, states, outputs, ng_state)


# ------------------------------------------------------------------------------ preparation
def _csr_rows(M: np.ndarray):
    """Row pointers, columns and values of the non-zeros of M (exact zeros skipped)."""
    ptr = [0]
    col, val = [], []
    for r in range(M.shape[0]):
        nz = np.flatnonzero(M[r] != 0.0)
        col.extend(nz.tolist())
        val.extend(M[r, nz].tolist())
        ptr.append(len(col))
    return ptr, col, val


def group_operators(groups):
    """Per-group sparse operators, padded to common sizes.

    Output rows: [y; ξ] = O W. Update rows: W⁺ = [M, B̄, B̂] [W; ζ̄; ζ̂] with the input part of the
    working vector starting right after the group's own state (column nw_g).
    """
    G = len(groups)
    p = groups[0].agent.p
    q = p + groups[0].controller.n_shared
    nwg = np.array([g.agent.n + g.controller.nc for g in groups], np.int64)
    nwmax = int(nwg.max())
    outs, ups = [], []
    for g in groups:
        a, k = g.agent, g.controller
        n, nc = a.n, k.nc
        M = np.block([[a.A, a.B @ k.Fc], [k.Bz @ a.Cm, k.Ac]])
        Bbar = np.vstack([np.zeros((n, k.B1.shape[1])), k.B1])
        Bhat = np.vstack([np.zeros((n, k.B2.shape[1])), k.B2])
        O = np.block([[a.C, np.zeros((a.p, nc))], [np.zeros((k.n_shared, n)), k.Hc]])
        outs.append(_csr_rows(O))
        ups.append(_csr_rows(np.hstack([M, Bbar, Bhat])))

    def pack(rows, nrows):
        nnz = max(1, max(len(c) for _, c, _ in rows))
        ptr = np.zeros((G, nrows + 1), np.int64)
        col = np.zeros((G, nnz), np.int64)
        val = np.zeros((G, nnz), np.float64)
        for i, (pt, c, v) in enumerate(rows):
            ptr[i, : len(pt)] = pt
            ptr[i, len(pt):] = pt[-1]
            col[i, : len(c)] = c
            val[i, : len(v)] = v
        return ptr, col, val

    optr, ocol, oval = pack(outs, q)
    uptr, ucol, uval = pack(ups, nwmax)
    ng_state = np.array([g.agent.n for g in groups], np.int64)
    return dict(optr=optr, ocol=ocol, oval=oval, uptr=uptr, ucol=ucol, uval=uval, nwg=nwg, ng_state=ng_state,
                p=p, q=q, nwmax=nwmax)


def schedule(tree, threads: int, width: int = PARALLEL_LEVEL_WIDTH):
    """Processing order (by depth, children grouped by parent) and segments (parallel levels / serial runs)."""
    N = tree.n_agents
    depth = np.asarray(tree.depths)
    parent = np.asarray(tree.parent)
    counts = np.bincount(depth)
    starts = np.concatenate([[0], np.cumsum(counts)])
    # rows in the ring array go to agents with children, in processing order; a level's agents are
    # sorted by their parent's row, so siblings run back to back and reuse the parent's history in cache
    has_child = np.zeros(N, bool)
    has_child[parent[1:]] = True
    order = np.empty(N, np.int64)
    hrow = np.full(N, -1, np.int64)
    by_depth = np.argsort(depth, kind="stable")
    nrows = 0
    for d in range(counts.size):
        lvl = by_depth[starts[d]:starts[d + 1]]
        if d > 0:
            lvl = lvl[np.argsort(hrow[parent[lvl]], kind="stable")]
        order[starts[d]:starts[d + 1]] = lvl
        hc = lvl[has_child[lvl]]
        hrow[hc] = np.arange(nrows, nrows + hc.size)
        nrows += hc.size
    lo, hi, par = [], [], []
    for d in range(counts.size):
        s, e = int(starts[d]), int(starts[d + 1])
        wide = threads > 1 and e - s >= width
        if not wide and par and not par[-1]:
            hi[-1] = e  # extend the current serial run
        else:
            lo.append(s)
            hi.append(e)
            par.append(wide)
    return order, hrow, nrows, np.array(lo, np.int64), np.array(hi, np.int64), np.array(par, np.bool_)


def _max_link_delay(tree) -> int:
    if tree.n_agents <= 1:
        return 0
    return int(max(tree.delay[1:].max(), tree.protocol_delay[1:].max()))


def plan(tree, groups, steps: int, history_budget: int | None = None):
    """Block length and ring sizes the run would use (for estimates and tests)."""
    q = groups[0].agent.p + groups[0].controller.n_shared
    D = _max_link_delay(tree)
    nrows = int(np.count_nonzero(np.bincount(tree.parent[1:], minlength=tree.n_agents))) if tree.n_agents > 1 else 0
    budget = DEFAULT_HISTORY_BUDGET if history_budget is None else int(history_budget)
    B = choose_block(steps, D, nrows, q, budget)
    return {"block": B, "ring_length": D + B, "ring_rows": nrows, "ring_bytes": ring_bytes(nrows, q, D + B),
            "max_link_delay": D}


_WARM = {"done": False, "seconds": 0.0}


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernels on a two-agent run; returns the seconds it took."""
    require_numba()
    if _WARM["done"]:
        return 0.0
    from types import SimpleNamespace

    from .network import Tree

    t = time.perf_counter()
    tree = Tree.from_parents([-1, 0], delay=[0, 1], protocol_delay=[0, 1], root_delay=1)
    I1 = np.eye(1)
    ag = SimpleNamespace(A=I1 * 0.5, B=I1, C=I1, Cm=I1, n=1, p=1)
    ct = SimpleNamespace(Ac=I1 * 0.5, B1=I1, B2=I1, Bz=I1 * 0, Fc=I1, Hc=I1, nc=1, n_shared=1)
    g = SimpleNamespace(agent=ag, controller=ct, index=np.arange(2))
    xr = np.ones((4, 1))
    for hetero in (False, True):
        run_agent_major(tree, [g], [np.ones((2, 1))], xr, xr, 3, hetero, "zero", np.zeros(0, np.int64), False,
                        None, _warm=True, history_budget=64)
    _WARM["done"] = True
    _WARM["seconds"] = time.perf_counter() - t
    return _WARM["seconds"]


def run_agent_major(tree, groups, X0, xr, yr, steps, hetero, history, rec_idx, record_errors, progress=None, *,
                    history_budget: int | None = None, threads: int | None = None, _warm: bool = False):
    """Same contract as :func:`delaysync.engine_numpy.run_time_major` (the compiled, agent-major engine)."""
    require_numba()
    if not _warm:
        warm_up()
    N = tree.n_agents
    T = int(steps)
    gp = group_operators(groups)
    p, q, nwmax = gp["p"], gp["q"], gp["nwmax"]
    gid = np.empty(N, np.int64)
    W = np.zeros((N, nwmax))
    for gi, (g, x0) in enumerate(zip(groups, X0)):
        gid[g.index] = gi
        W[g.index, : g.agent.n] = x0
    threads = n_threads() if threads is None else int(threads)
    order, hrow, nrows, seg_lo, seg_hi, seg_par = schedule(tree, threads)
    D = _max_link_delay(tree)
    budget = DEFAULT_HISTORY_BUDGET if history_budget is None else int(history_budget)
    B = choose_block(T, D, nrows, q, budget)
    L = D + B
    hist = np.zeros((max(nrows, 1), L, q))
    cvec = np.ascontiguousarray(tree.coefficients, dtype=np.float64)
    kap = np.ascontiguousarray(tree.delay, dtype=np.int64)
    kaph = np.ascontiguousarray(tree.protocol_delay, dtype=np.int64)
    pd = np.ascontiguousarray(tree.path_delays, dtype=np.int64)
    par = np.ascontiguousarray(tree.parent, dtype=np.int64)
    ref = np.ascontiguousarray(yr if hetero else xr, dtype=np.float64)
    yr_c = np.ascontiguousarray(yr, dtype=np.float64)
    err_state = not hetero
    nsig = ref.shape[1]
    if err_state and any(g.agent.n != nsig for g in groups):
        raise DelaysyncError("compiled engine: state errors need every agent's state to match the exosystem's")
    ef = np.full(N, np.nan)
    errors = np.full((T + 1, N), np.nan) if record_errors else np.zeros((0, 0))
    n_rec = int(rec_idx.size)
    rec_row = np.full(N, -1, np.int64)
    if n_rec:
        if np.unique(rec_idx).size != n_rec:
            raise DelaysyncError("compiled engine: recorded agents must be distinct")
        rec_row[rec_idx] = np.arange(n_rec)
    n_max = max(g.agent.n for g in groups)
    states = np.full((T + 1, n_rec, n_max), np.nan) if n_rec else np.zeros((0, 0, 0))
    outputs = np.empty((T + 1, n_rec, p)) if n_rec else np.zeros((0, 0, 0))
    nchunk = max(1, 4 * threads)
    chunk_max = np.empty((nchunk, B))
    max_error = np.full(T + 1, np.nan)
    init_hist = history == "initial"
    for t0 in range(0, T + 1, B):
        t1 = min(T + 1, t0 + B)
        chunk_max.fill(-1.0)
        _run_block(t0, t1, T, L, init_hist, err_state, nsig, order, seg_lo, seg_hi, seg_par, nchunk, chunk_max,
                   gid, cvec, kap, kaph, pd, par, hrow, W, hist, ref, yr_c, gp["optr"], gp["ocol"], gp["oval"],
                   gp["uptr"], gp["ucol"], gp["uval"], gp["nwg"], p, q, ef, errors, rec_row, states, outputs,
                   gp["ng_state"])
        m = chunk_max[:, : t1 - t0].max(axis=0)
        max_error[t0:t1] = np.where(m >= 0.0, m, np.nan)
        if progress is not None and t1 <= T:
            progress(t1 - 1, T)
    if progress is not None:
        progress(T, T)
    out = {"errors_final": ef, "max_error": max_error, "engine": "compiled",
           "block": B, "ring_bytes": int(hist.nbytes), "threads": threads}
    if record_errors:
        out["errors"] = errors
    if n_rec:
        out["states"] = states
        out["outputs"] = outputs
    return out
