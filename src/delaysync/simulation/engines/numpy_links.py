"""The time-major numpy engine on non-ideal links (jitter, loss; :mod:`delaysync.simulation.links`).

The same loop as :mod:`.numpy_engine` (the step of :mod:`.step`, the helpers of :mod:`.numpy_common`),
except for what a receiver reads: per link and channel a *held sample* (its send step and value)
replaces the gather at k − κ.
At step k the candidates are the samples s = k − κ − d, d = lo .. hi (older ones arrived earlier
and were accepted or superseded then); the newest one that has arrived (δ(s) ≤ d) and was not
lost replaces the held one if it is newer. The rings hold κ + hi + 1 samples. Draws come from
:func:`~delaysync.simulation.links.draws_array`, the vectorised :func:`link_draws`.

``packets = "joint"`` gives both channels channel 0's keys. ``align = true`` runs on the aligned
tree (κ = κ̂ = m := max(κ, κ̂)): both channels of a paired link (every link but the exosystem's)
see the pair's draws, δ_a(s) = max(κ − m + δ_0(s), κ̂ − m + δ_1(s)), lost_a = lost_0 ∨ lost_1, so
both pick the same send step s (with joint packets δ_a = δ_0: the own draws already are the pair's).
"""

from __future__ import annotations

import numpy as np

from ..links import Links, best_lag_errors, draws_array, effective_jitter, link_keys
from .base import EngineInput, EngineOutput
from .numpy_common import Recorder, group_layout, initial_W, report_progress
from .step import error_norms, group_matrices, protocol_step

__all__ = ["NAME", "run"]

NAME = "numpy"


class _Channel:
    """One channel of every link: nominal delays, draw keys, ring buffer and held samples."""

    def __init__(self, kappa: np.ndarray, keys: np.ndarray, hi: int, dim: int, Nn: int, pair=None):
        self.kappa, self.keys = kappa, keys
        self.pair = pair  # None, or (paired mask, keys of both channels (N, 2), offsets κ − m, κ̂ − m (N, 2))
        self.kap_min = int(kappa.min()) if kappa.size else 0
        self.L = int(kappa.max()) + hi + 1 if kappa.size else hi + 1
        self.Nn = Nn
        self.buf = np.zeros((dim, self.L * Nn))  # node j at slot s sits in column s·Nn + j (node 0 = exosystem)
        self.held_s = np.full(kappa.size, -1, np.int64)
        self.held = np.zeros((dim, kappa.size))

    def write(self, k: int, own: np.ndarray, exo) -> None:
        s = (k % self.L) * self.Nn
        self.buf[:, s + 1 : s + self.Nn] = own
        self.buf[:, s] = exo

    def hold_initial(self, par_node: np.ndarray) -> None:
        """history = "initial": before any arrival the receiver holds the sender's value at step 0."""
        self.held[:] = self.buf[:, par_node]

    def draws(self, links: Links, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(δ(s), lost(s)) of this channel's links; of the pair (y_j(s), ξ_j(s)) where they are paired.

        ``s`` is (N,) or (N, b): b window offsets per link, drawn at once.
        """

        def col(a):
            return a[:, None] if s.ndim == 2 else a

        delta, lost = draws_array(links, col(self.keys), s)
        if self.pair is None:
            return delta, lost
        paired, keys, off = self.pair
        d0, l0 = draws_array(links, col(keys[:, 0]), s)
        d1, l1 = draws_array(links, col(keys[:, 1]), s)
        d = np.maximum(col(off[:, 0]) + d0, col(off[:, 1]) + d1)
        return np.where(col(paired), d, delta), np.where(col(paired), l0 | l1, lost)

    def receive(self, k: int, links: Links, par_node: np.ndarray) -> np.ndarray:
        """The held values after the arrivals of step k (newest arrived sample wins)."""
        base = k - self.kappa
        best = np.full(self.kappa.size, -1, np.int64)
        # the smallest d that arrived wins (the largest s); d > k − min κ would be a sample s < 0, sent
        # before the run: the window is cut there, exactly (issue 17: cost ∝ min(hi, T), not hi). The
        # window is scanned in blocks of d, ascending, each block in one vectorised draw
        d_all = np.arange(links.lo, min(links.hi, k - self.kap_min) + 1)
        step = max(1, _SCAN_BLOCK // max(self.kappa.size, 1))
        for b in range(0, d_all.size, step):
            d = d_all[None, b : b + step]
            s = base[:, None] - d
            ok = (s >= 0) & (s > self.held_s[:, None]) & (best < 0)[:, None]
            if not ok.any():
                continue
            delta, lost = self.draws(links, np.maximum(s, 0))
            ok &= (delta <= d) & ~lost
            hit = np.flatnonzero(ok.any(axis=1))
            best[hit] = s[hit, ok[hit].argmax(axis=1)]
            if np.all(best >= 0):
                break
        idx = np.flatnonzero(best >= 0)
        if idx.size:
            s_new = best[idx]
            self.held[:, idx] = self.buf[:, (s_new % self.L) * self.Nn + par_node[idx]]
            self.held_s[idx] = s_new
        return self.held


def _pairing(inp: EngineInput, perm: np.ndarray, keys: np.ndarray):
    """Aligned links with independent packets: (paired, keys, offsets) for :meth:`_Channel.draws`, else None.

    With joint packets both channels already draw alike, and the aligned tree's κ = κ̂ = m makes
    each channel's newest arrival the pair's; the exosystem → root link is never paired.
    """
    links = inp.links
    if not links.align or links.joint:
        return None
    nom, m = inp.nominal_tree, inp.tree.delay[perm].astype(np.int64)
    off = np.stack([nom.delay[perm] - m, nom.protocol_delay[perm] - m], axis=1)
    return inp.tree.parent[perm] >= 0, keys, off


#: Entries (links × window offsets) drawn at once when a receiver scans its jitter window.
_SCAN_BLOCK = 1 << 16


def run(inp: EngineInput) -> EngineOutput:
    """Run the closed loop on the links ``inp.links``; as :func:`.numpy_engine.run` plus ``best_lag_error``."""
    tree, groups, steps, links = inp.tree, inp.groups, inp.steps, inp.links
    N = tree.n_agents
    perm, pos, par_node, bounds = group_layout(tree, groups)
    p, nxi = groups[0].agent.p, groups[0].controller.n_shared
    c = tree.coefficients[perm][None, :]
    pd = tree.path_delays[perm]
    pd_max = int(pd.max())
    keys = link_keys(links.seed, perm)  # link i is the link into internal agent i
    if links.joint:  # one packet carries y and ξ: channel 0's draws for both
        keys[:, 1] = keys[:, 0]
    pair = _pairing(inp, perm, keys)
    hi = effective_jitter(links, steps)  # a ring needs no slot for a sample sent before step 0
    chy = _Channel(tree.delay[perm], keys[:, 0], hi, p, N + 1, pair)
    chx = _Channel(tree.protocol_delay[perm], keys[:, 1], hi, nxi, N + 1, pair)
    mats = [group_matrices(g) for g in groups]
    W = initial_W(groups, inp.X0)
    Wn, tmp = [np.empty_like(w) for w in W], [np.empty_like(w) for w in W]
    yxi = np.empty((p + nxi, N))
    zbar, zhat = np.empty((p, N)), np.empty((nxi, N))
    refT = np.ascontiguousarray(inp.reference.T)
    yrT = np.ascontiguousarray(inp.yr.T)
    rec = Recorder(inp, pos, bounds, p)
    max_error = np.full(steps + 1, np.nan)
    n0 = groups[0].agent.n
    tick = max(1, steps // 100)
    diff, sq = np.empty((refT.shape[0], N)), np.empty(N)
    for k in range(steps + 1):
        for gi, (w, m) in enumerate(zip(W, mats)):
            np.matmul(m[3], w, out=yxi[:, bounds[gi] : bounds[gi + 1]])
        y, xi = yxi[:p], yxi[p:]
        chy.write(k, y, yrT[:, k])
        chx.write(k, xi, 0.0)
        if k == 0 and inp.history == "initial":
            chy.hold_initial(par_node)
            chx.hold_initial(par_node)
        sig = y if inp.hetero else W[0][:n0]
        nrm = error_norms(k, sig, refT, pd, pd_max, diff, sq, max_error)
        rec.record(k, nrm, y, W)
        if k == steps:
            errors_final = nrm[pos].copy()
            sig_T = np.ascontiguousarray(sig[:, pos].T)
            break
        ypar, xipar = chy.receive(k, links, par_node), chx.receive(k, links, par_node)
        protocol_step(W, Wn, mats, tmp, bounds, c, y, ypar, xi, xipar, zbar, zhat)
        W, Wn = Wn, W
        report_progress(inp, k, tick)
    report_progress(inp, steps, tick)
    best = best_lag_errors(sig_T, inp.reference, tree.path_delays, tree.depths, links.lo, links.hi)
    extra = {"best_lag_errors": best, **rec.extra()}
    return EngineOutput(
        errors_final, max_error, NAME, errors=rec.errors, states=rec.states, outputs=rec.outputs, extra=extra
    )
