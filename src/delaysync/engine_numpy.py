"""Time-major numpy engine: all agents advance one step at a time.

Agents are laid out group by group (a group = one model and its controller) so each group
is a contiguous block; per step and group the update is two matrix products on the stacked
state W = [x, x_c] plus one gather per delayed channel from the ring buffers.
"""

from __future__ import annotations

import numpy as np

from .closedloop import local_loop


def _layout(tree, groups):
    perm = np.concatenate([g.index for g in groups]).astype(np.int64)
    N = perm.size
    pos = np.empty(N, np.int64)
    pos[perm] = np.arange(N)
    parent = tree.parent[perm]
    par_node = np.where(parent >= 0, pos[np.maximum(parent, 0)] + 1, 0)  # node 0 = exosystem
    bounds = np.concatenate([[0], np.cumsum([g.index.size for g in groups])])
    return perm, pos, par_node, bounds


def _group_matrices(g):
    M, N, O = local_loop(g.agent, g.controller)  # W⁺ = M W + N (ζ̄, ζ̂), (y, ξ) = O W
    p = g.agent.p
    return tuple(np.ascontiguousarray(m) for m in (M, N[:, :p], N[:, p:], O))


def _delay_tables(kap, par_node, L, Nn):
    """Flat ring-buffer indices for every slot k mod L: table[s][i] = ((s − κ_i) mod L)·Nn + parent_i."""
    slots = np.arange(L, dtype=np.int64)[:, None]
    dtype = np.int32 if L * Nn < 2**31 else np.int64
    return (((slots - kap[None, :]) % L) * Nn + par_node[None, :]).astype(dtype)


def run_time_major(tree, groups, X0, xr, yr, steps, hetero, history, rec_idx, record_errors, progress=None):
    """Run the closed loop; returns per-agent final errors, per-step max error and recordings.

    Layout is component-major (arrays of shape (dim, N)) so each step is a handful of long
    BLAS products and gathers.
    """
    N = tree.n_agents
    perm, pos, par_node, bounds = _layout(tree, groups)
    p = groups[0].agent.p
    nxi = groups[0].controller.n_shared
    c = tree.coefficients[perm][None, :]
    kap = tree.delay[perm]
    kaph = tree.protocol_delay[perm]
    pd = tree.path_delays[perm]
    pd_max = int(pd.max())
    Ly = int(kap.max()) + 1
    Lx = int(kaph.max()) + 1
    Nn = N + 1
    tab_y = _delay_tables(kap, par_node, Ly, Nn)
    tab_x = _delay_tables(kaph, par_node, Lx, Nn)

    mats = [_group_matrices(g) for g in groups]
    W = []
    for g, x0 in zip(groups, X0):
        w = np.zeros((g.agent.n + g.controller.nc, g.index.size))
        w[: g.agent.n] = x0.T
        W.append(w)
    Wn = [np.empty_like(w) for w in W]
    yxi = np.empty((p + nxi, N))
    # ring buffers, slot-major: node j at slot s sits in column s·Nn + j (node 0 = exosystem)
    Yb = np.zeros((p, Ly * Nn))
    Xb = np.zeros((nxi, Lx * Nn))
    zbar = np.empty((p, N))
    zhat = np.empty((nxi, N))
    ypar = np.empty((p, N))
    xipar = np.empty((nxi, N))
    tmp = [np.empty_like(w) for w in W]
    refT = np.ascontiguousarray((yr if hetero else xr).T)
    yrT = np.ascontiguousarray(yr.T)

    n_rec = rec_idx.size
    rec_pos = pos[rec_idx] if n_rec else rec_idx
    n_max = max(g.agent.n for g in groups)
    states = np.full((steps + 1, n_rec, n_max), np.nan) if n_rec else None
    outputs = np.empty((steps + 1, n_rec, p)) if n_rec else None
    rec_group = np.searchsorted(bounds, rec_pos, side="right") - 1 if n_rec else None
    errors = np.empty((steps + 1, N)) if record_errors else None
    max_error = np.full(steps + 1, np.nan)
    errors_final = None
    homog_single = not hetero  # identical agents form one group
    n0 = groups[0].agent.n
    tick = max(1, steps // 100)
    diff = np.empty((refT.shape[0], N))
    sq = np.empty(N)

    for k in range(steps + 1):
        for gi, (w, m) in enumerate(zip(W, mats)):
            np.matmul(m[3], w, out=yxi[:, bounds[gi]:bounds[gi + 1]])
        y = yxi[:p]
        xi = yxi[p:]
        sy = (k % Ly) * Nn
        sx = (k % Lx) * Nn
        if k == 0 and history == "initial":
            for s in range(Ly):
                Yb[:, s * Nn + 1:(s + 1) * Nn] = y
                Yb[:, s * Nn] = yrT[:, 0]
        Yb[:, sy + 1:sy + Nn] = y
        Yb[:, sy] = yrT[:, k]
        Xb[:, sx + 1:sx + Nn] = xi
        Xb[:, sx] = 0.0
        # delayed-regulation errors e_i(k) = signal_i(k) − ref(k − κ_ir), for k ≥ κ_ir
        sig = W[0][:n0] if homog_single else y
        j = k - pd
        if k >= pd_max:
            np.take(refT, j, axis=1, out=diff)
            np.subtract(sig, diff, out=diff)
            np.einsum("ij,ij->j", diff, diff, out=sq)
            nrm = np.sqrt(sq)
            max_error[k] = nrm.max()
        else:
            valid = j >= 0
            np.take(refT, np.maximum(j, 0), axis=1, out=diff)
            np.subtract(sig, diff, out=diff)
            nrm = np.sqrt(np.einsum("ij,ij->j", diff, diff))
            nrm[~valid] = np.nan
            if valid.any():
                max_error[k] = nrm[valid].max()
        if errors is not None:
            errors[k] = nrm[pos]
        if n_rec:
            outputs[k] = y[:, rec_pos].T
            for r, (sp, gi) in enumerate(zip(rec_pos, rec_group)):
                n_g = groups[gi].agent.n
                states[k, r, :n_g] = W[gi][:n_g, sp - bounds[gi]]
        if k == steps:
            errors_final = nrm[pos].copy()
            break
        np.take(Yb, tab_y[k % Ly], axis=1, out=ypar)
        np.take(Xb, tab_x[k % Lx], axis=1, out=xipar)
        np.subtract(y, ypar, out=zbar)
        zbar *= c
        np.subtract(xi, xipar, out=zhat)
        zhat *= c
        for gi, (w, wn, m, t) in enumerate(zip(W, Wn, mats, tmp)):
            s, e = bounds[gi], bounds[gi + 1]
            np.matmul(m[0], w, out=wn)
            np.matmul(m[1], zbar[:, s:e], out=t)
            wn += t
            np.matmul(m[2], zhat[:, s:e], out=t)
            wn += t
        W, Wn = Wn, W
        if progress is not None and k % tick == 0:
            progress(k, steps)
    if progress is not None:
        progress(steps, steps)
    out = {"errors_final": errors_final, "max_error": max_error, "engine": "numpy"}
    if errors is not None:
        out["errors"] = errors
    if n_rec:
        out["states"] = states
        out["outputs"] = outputs
    return out
