"""Time-major numpy engine: all agents advance one step at a time.

Agents are laid out group by group (a group = one model and its controller) so each group
is a contiguous block; per step and group the update (:mod:`.step`'s array form) is three matrix
products on the stacked state W = [x, x_c] plus one gather per delayed channel from the ring buffers.
"""

from __future__ import annotations

import numpy as np

from ...errors import DelaysyncError
from .base import EngineInput, EngineOutput, EngineState, MemorySpec
from .numpy_common import Recorder, group_layout, initial_W, report_progress
from .step import error_norms, group_matrices, protocol_step

__all__ = ["NAME", "run", "estimate_memory"]

NAME = "numpy"


def _delay_tables(kappa, par_node, L, Nn):
    """Flat ring-buffer indices for every slot k mod L: table[s][i] = ((s − κ_i) mod L)·Nn + parent_i."""
    slots = np.arange(L, dtype=np.int64)[:, None]
    dtype = np.int32 if L * Nn < 2**31 else np.int64
    return (((slots - kappa[None, :]) % L) * Nn + par_node[None, :]).astype(dtype)


def _without_root(kappa: np.ndarray, root: int) -> np.ndarray:
    """Ring delays: the root's channel (κ_1r) is left out, so κ_1r = 10⁸ costs no ring of 10⁸ slots."""
    out = kappa.copy()
    out[root] = 0
    return out


def _root_input(out: np.ndarray, yrT: np.ndarray, j: int, history: str) -> None:
    """The root hears y_r(k − κ_1r), looked up in the exosystem's trajectory (before k = κ_1r: y_r(0)
    with history "initial", else 0), into ``out``; its ξ from the exosystem is 0 (the ring's node 0)."""
    if j >= 0:
        out[:] = yrT[:, j]
    elif history == "initial":
        out[:] = yrT[:, 0]
    else:
        out[:] = 0.0


def estimate_memory(s: MemorySpec) -> int:
    """Peak bytes: ring buffers of max delay + 1 steps for all agents, states, temporaries, recordings.

    ``s.max_delay``/``s.max_protocol_delay`` are those of the rings: the root's delay κ_1r is not
    among them (its input is a lookup in the exosystem's trajectory, counted in ``ref``).
    """
    buffers = (s.max_delay + 1) * (s.N + 1) * s.p + (s.max_protocol_delay + 1) * (s.N + 1) * s.n_shared
    per_agent = 3 * (s.n_state + s.n_ctrl + s.p + s.n_shared) + 6 * (s.p + s.n_shared) + 4 * max(s.n_state, s.p) + 4
    rec = (s.steps + 1) * (s.N if s.record_errors else 0) + (s.steps + 1) * s.n_recorded * (s.n_state + s.p)
    ref = (s.steps + 1) * (s.n_state + s.p) * 2
    network = 12 * s.N  # parent, weight, delays, path delays, coefficients, indices
    return int(8 * (buffers + s.N * per_agent + network + rec + ref))


def _start_W(inp: EngineInput) -> list[np.ndarray]:
    """Per group the stacked states (dim, group size): from X0, or from the state a run continues."""
    if inp.state is None:
        return initial_W(inp.groups, inp.X0)
    return [np.ascontiguousarray(inp.state.W[g.index, : g.agent.n + g.controller.nc].T) for g in inp.groups]


def _start_step(inp: EngineInput, D: int) -> int:
    """k0: 0, or the step of the state this run continues (checked against the run)."""
    st = inp.state
    if st is None:
        return 0
    N, nwmax = inp.tree.n_agents, max(g.agent.n + g.controller.nc for g in inp.groups)
    if st.engine != NAME:
        raise DelaysyncError(
            f"resume_from: the numpy engine cannot continue a run of the {st.engine} engine (rounding differs)"
        )
    if not 0 <= st.step < inp.steps or st.W.shape != (N, nwmax) or st.max_delay != D:
        raise DelaysyncError(
            f"resume_from: the state (step {st.step}) of the numpy engine does not continue this run to T = {inp.steps}"
        )
    return int(st.step)


def _ring_steps(k0: int, D: int, L: int):
    """Steps k0 − D .. k0 − 1 the ring of length L still holds (the last L − 1 before k0), with their index."""
    steps = np.arange(k0 - D, k0)
    keep = steps > k0 - L
    return np.flatnonzero(keep), steps[keep]


def _load_rings(Yb, Xb, inp: EngineInput, pos, k0: int, D: int, Ly: int, Lx: int, Nn: int) -> None:
    """A continued run's rings: the parents' (y, ξ) and y_r of the steps before k0 that are still read."""
    st, p = inp.state, Yb.shape[0]
    nodes = pos[st.parents] + 1
    for buf, L, lo, hi, exo in ((Yb, Ly, 0, p, True), (Xb, Lx, p, st.history.shape[2], False)):
        for j, s in zip(*_ring_steps(k0, D, L)):
            col = (s % L) * Nn
            buf[:, col + nodes] = st.history[:, j, lo:hi].T
            if exo and (s >= 0 or inp.history == "initial"):
                buf[:, col] = inp.yr[max(s, 0)]
            elif exo:
                buf[:, col] = 0.0


def _final_state(inp: EngineInput, W, Yb, Xb, pos, D: int, Ly: int, Lx: int, Nn: int, max_error) -> EngineState:
    """The state at T: stacked agent states and the parents' last D outputs that the rings still hold."""
    tree, groups, T = inp.tree, inp.groups, inp.steps
    N = tree.n_agents
    Wst = np.zeros((N, max(g.agent.n + g.controller.nc for g in groups)))
    for g, w in zip(groups, W):
        Wst[g.index, : w.shape[0]] = w.T
    kids = np.bincount(tree.parent[1:], minlength=N) if N > 1 else np.zeros(N, np.int64)
    parents = np.flatnonzero(kids)
    p = Yb.shape[0]
    hist = np.zeros((parents.size, D, p + Xb.shape[0]))
    nodes = pos[parents] + 1
    for buf, L, lo in ((Yb, Ly, 0), (Xb, Lx, p)):
        for j, s in zip(*_ring_steps(T, D, L)):
            hist[:, j, lo : lo + buf.shape[0]] = buf[:, (s % L) * Nn + nodes].T
    return EngineState(int(T), Wst, parents, hist, max_error.copy(), NAME)


def run(inp: EngineInput) -> EngineOutput:
    """Run the closed loop; per-agent final errors, per-step max error and recordings.

    Layout is component-major (arrays of shape (dim, N)) so each step is a handful of long
    BLAS products and gathers.
    """
    tree, groups, steps = inp.tree, inp.groups, inp.steps
    N = tree.n_agents
    perm, pos, par_node, bounds = group_layout(tree, groups)
    p = groups[0].agent.p
    nxi = groups[0].controller.n_shared
    c = tree.coefficients[perm][None, :]
    kappa, kappa_hat, pd = tree.delay[perm], tree.protocol_delay[perm], tree.path_delays[perm]
    pd_max = int(pd.max())
    root, kr = int(pos[0]), tree.root_delay
    kap_ring, kaph_ring = _without_root(kappa, root), _without_root(kappa_hat, root)
    Ly, Lx, Nn = int(kap_ring.max()) + 1, int(kaph_ring.max()) + 1, N + 1
    tab_y = _delay_tables(kap_ring, par_node, Ly, Nn)
    tab_x = _delay_tables(kaph_ring, par_node, Lx, Nn)
    mats = [group_matrices(g) for g in groups]
    D = max(Ly, Lx) - 1
    k0 = _start_step(inp, D)
    W = _start_W(inp)
    Wn = [np.empty_like(w) for w in W]
    tmp = [np.empty_like(w) for w in W]
    yxi = np.empty((p + nxi, N))
    # ring buffers, slot-major: node j at slot s sits in column s·Nn + j (node 0 = exosystem)
    Yb, Xb = np.zeros((p, Ly * Nn)), np.zeros((nxi, Lx * Nn))
    zbar, ypar = np.empty((p, N)), np.empty((p, N))
    zhat, xipar = np.empty((nxi, N)), np.empty((nxi, N))
    refT = np.ascontiguousarray(inp.reference.T)
    yrT = np.ascontiguousarray(inp.yr.T)
    rec = Recorder(inp, pos, bounds, p)
    max_error = np.full(steps + 1, np.nan)
    if k0:
        max_error[:k0] = inp.state.max_error[:k0]
        _load_rings(Yb, Xb, inp, pos, k0, D, Ly, Lx, Nn)
    n0 = groups[0].agent.n  # identical agents (state errors) form one group
    tick = max(1, steps // 100)
    diff, sq = np.empty((refT.shape[0], N)), np.empty(N)
    for k in range(k0, steps + 1):
        for gi, (w, m) in enumerate(zip(W, mats)):
            np.matmul(m[3], w, out=yxi[:, bounds[gi] : bounds[gi + 1]])
        y, xi = yxi[:p], yxi[p:]
        sy, sx = (k % Ly) * Nn, (k % Lx) * Nn
        if k == 0 and inp.history == "initial":
            for s in range(Ly):
                Yb[:, s * Nn + 1 : (s + 1) * Nn] = y
                Yb[:, s * Nn] = yrT[:, 0]
        Yb[:, sy + 1 : sy + Nn] = y
        Yb[:, sy] = yrT[:, k]
        Xb[:, sx + 1 : sx + Nn] = xi
        Xb[:, sx] = 0.0
        nrm = error_norms(k, y if inp.hetero else W[0][:n0], refT, pd, pd_max, diff, sq, max_error)
        rec.record(k, nrm, y, W)
        if k == steps:
            errors_final = nrm[pos].copy()
            break
        np.take(Yb, tab_y[k % Ly], axis=1, out=ypar)
        _root_input(ypar[:, root], yrT, k - kr, inp.history)
        np.take(Xb, tab_x[k % Lx], axis=1, out=xipar)
        protocol_step(W, Wn, mats, tmp, bounds, c, y, ypar, xi, xipar, zbar, zhat)
        W, Wn = Wn, W
        report_progress(inp, k, tick)
    report_progress(inp, steps, tick)
    state = _final_state(inp, W, Yb, Xb, pos, D, Ly, Lx, Nn, max_error) if inp.keep_state else None
    out = EngineOutput(
        errors_final, max_error, NAME, errors=rec.errors, states=rec.states, outputs=rec.outputs, state=state
    )
    out.extra.update(rec.extra())
    return out
