"""The error floor on non-ideal links, path by path: a mean-square model of the tree's own hops.

Why a second model
------------------
:func:`~delaysync.analysis.string_stability.predicted_error_floor` bounds the floor with one
per-hop factor, ``growth_per_hop`` γ = sup over ω, c and a relative phase φ of
ρ(G_c(e^{jω}) diag(I, e^{jφ} I)). A real tree does not realise the worst phase on every link: on
a random tree with κ ≠ κ̂ the phases ω(κ̂ − κ) differ from link to link, and the paper's design
(γ = 2.56 on Example 1) grows by ≈ 1.7 per hop, so at depth 14 the bound is 300× the floor
observed. This module follows the hops that the tree actually has.

The model (one hop, in deviation from the synchronized motion)
--------------------------------------------------------------
Agent i with parent j receives, on each channel (y with κ, ξ with κ̂), the newest sample that
has arrived: the parent's signal s_j delayed by κ + A(k), with a random extra age A ≥ lo. Under
independent draws per sample (jitter δ uniform on [lo, hi] or a ``jitter_pattern``'s values,
loss p, hold-newest) the age has the exact distribution

    P(A ≥ a) = Π_{b=lo}^{a−1} [ p + (1 − p) P(δ > b) ],

(the sample of age b is usable iff it is not lost and δ ≤ b). Write the received signal as its
mean plus a fluctuation: r = D F̄ s_j + n_j, with D = diag(z^{−κ} I_p, z^{−κ̂} I_ξ) and the mean
filter F̄(z) = Σ_a P(A = a) z^{−a}; n_j is taken white with covariance

    N_j = ∫ (1 − |F̄(e^{jω})|²) D S_j D^* dω/2π      (block-diagonal for independent packets,
                                                     full for ``packets = "joint"``),

S_j the spectrum of the whole signal s_j = s*_j + s̃_j (the synchronized part s*_j = (y_r(k − κ_jr),
0) has spectral lines at the exosystem's unit-circle modes). With G = −c O (zI − M_c)⁻¹ N the hop
of :mod:`.string_stability` and X = −c [I_n 0](zI − M_c)⁻¹ N its map to the child's state, the
child's deviation (its error e_i = x_i − x_r(k − κ_ir)) is driven by

    v_i = D F̄ s̃_j + D (F̄ − 1) s*_j + n_j :    s̃_i = G v_i,   e_i = X v_i.

The term D (F̄ − 1) s*_j is deterministic (the mean extra lag of the reference, at the modes'
frequencies) and is propagated as complex amplitudes; the rest as spectra on a frequency grid:

    S̃_i = G (|F̄|² D S̃_j D^* + N_j) G^*.

The predicted floor of agent i is Σ_l ‖e_i^l‖ + k_p √(∫ tr S_e,i dω/2π): the deterministic
amplitude plus k_p = √(2 ln(T/4)) standard deviations (the largest of T/4 samples of a Gaussian),
and per depth the largest over the agents followed.

Which agents
------------
The root paths of up to :data:`MAX_PATHS` deepest agents (the first in the tree's order), so the
work is O(paths · depth · grid) whatever N: every depth from the root down is on them.

What it is and is not
---------------------
An estimate under a model (stationary, white fluctuations, linear), not a bound: the ages of
consecutive steps are correlated (a held sample ages by one per step), a ``jitter_pattern`` is
periodic rather than random, and the peak factor assumes Gaussian fluctuations. Measured against
simulation in ``benchmarks/study_string_stability.py`` (the note of issue 18). Homogeneous
protocols with an exosystem whose modes are simple; otherwise :func:`path_floor` returns None
and the callers keep the bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..linalg import resolvent_solve
from .string_stability import (
    FloorPrediction,
    hop_matrices,
    network_c_range,
    predicted_error_floor,
    string_stability_cached,
)

__all__ = [
    "network_floor",
    "age_distribution",
    "mean_filter",
    "pattern_ages",
    "reference_modes",
    "path_floor",
    "MAX_PATHS",
    "GRID",
]

#: root paths followed (the deepest agents first)
MAX_PATHS = 64
#: frequency points on the unit circle for the spectra
GRID = 1024
#: ages whose probability falls below this are dropped (the distribution is renormalised)
AGE_TAIL = 1e-12
#: longest age tail considered beyond hi (a loss probability near 1)
MAX_AGE_TAIL = 4096


def age_distribution(lo: int, hi: int, loss: float, pattern=None, pair: bool = False) -> tuple[int, np.ndarray]:
    """(lo, P(A = lo + t) for t = 0, 1, …): the extra age of the newest usable sample.

    Parameters
    ----------
    lo, hi : int
        The jitter window (``jitter = [lo, hi]``, uniform), or the range of ``pattern``.
    loss : float
        Probability p that a sample is lost.
    pattern : sequence of int, optional
        ``jitter_pattern``: δ takes each value with its frequency in the pattern.
    pair : bool
        ``align = true`` with independent packets: a sample pair is usable when both of its
        samples are (P(δ ≤ b) squared, loss 1 − (1 − p)²).

    Returns
    -------
    lo : int
    probabilities : ndarray
        Summing to 1 (the tail below :data:`AGE_TAIL` dropped and renormalised).
    """
    if pattern is not None:
        vals = np.asarray(pattern, dtype=np.int64)
        lo, hi = int(vals.min()), int(vals.max())

        def p_le(b):  # P(δ ≤ b)
            return float(np.mean(vals <= b))
    else:
        span = hi - lo + 1

        def p_le(b):
            return min(max((b - lo + 1) / span, 0.0), 1.0)

    p = 1.0 - (1.0 - loss) ** 2 if pair else float(loss)
    surv = [1.0]  # P(A ≥ lo + t)
    b = lo
    while surv[-1] > AGE_TAIL and b < hi + MAX_AGE_TAIL:
        q = p_le(b) ** 2 if pair else p_le(b)
        surv.append(surv[-1] * (p + (1.0 - p) * (1.0 - q)))
        b += 1
    s = np.asarray(surv)
    prob = s[:-1] - s[1:]
    prob = np.append(prob, s[-1]) if s[-1] > 0 else prob
    return int(lo), prob / prob.sum()


def mean_filter(lo: int, prob: np.ndarray, z: np.ndarray) -> np.ndarray:
    """F̄(z) = Σ_a P(A = a) z^{−a} on the points ``z`` of the unit circle."""
    ages = lo + np.arange(prob.size)
    return np.exp(-1j * np.angle(z)[:, None] * ages[None, :]) @ prob


def reference_modes(A: np.ndarray, C: np.ndarray, x0: np.ndarray, tol: float = 1e-9):
    """The exosystem's persistent modes: (λ_l, state amplitudes V_l c_l, output amplitudes C V_l c_l).

    x_r(k) = Σ_l V_l c_l λ_l^k; the modes with |λ_l| = 1 stay, the others decay (|λ| < 1) or make
    no floor (|λ| > 1). None when a mode grows or the eigenvectors are (nearly) defective.
    """
    lam, V = np.linalg.eig(np.asarray(A, dtype=float))
    if np.any(np.abs(lam) > 1 + tol) or np.linalg.cond(V) > 1e8:
        return None
    coef = np.linalg.solve(V, np.asarray(x0, dtype=float).astype(complex))
    keep = np.abs(np.abs(lam) - 1.0) <= tol
    xs = V[:, keep] * coef[keep][None, :]
    return lam[keep], xs.T, (np.asarray(C, dtype=float) @ xs).T


def _followed(parent: np.ndarray, depths: np.ndarray) -> np.ndarray:
    """The agents on the root paths of up to MAX_PATHS deepest agents, parents first."""
    deepest = np.flatnonzero(depths == depths.max())[:MAX_PATHS]
    keep = np.zeros(parent.size, bool)
    for i in deepest:
        while i >= 0 and not keep[i]:
            keep[i] = True
            i = parent[i]
    idx = np.flatnonzero(keep)
    return idx[np.argsort(depths[idx], kind="stable")]


def path_floor(agent, controller, tree, links, exosystem, steps: int) -> tuple | None:
    """The predicted floor per depth (0 … depth) of the tree's own hops (module notes), or None.

    Random jitter or loss: the mean-square model. A ``jitter_pattern`` without loss: the periodic
    model (exact for the linear periodic loop it is, up to the peak of a sum of sinusoids).

    Parameters
    ----------
    agent, controller
        The homogeneous protocol's agent model and generic controller.
    tree : Tree
        The network (κ, κ̂, the root delay κ_1r and the coefficients c_i); with ``links.align``
        its links act as κ = κ̂ = max(κ, κ̂).
    links : Links
        ``jitter``/``jitter_pattern``, ``loss``, ``packets``, ``align``.
    exosystem : Exosystem
        For the reference's modes.
    steps : int
        The run's horizon T (the peak factor over its last quarter).

    Returns
    -------
    tuple of float or None
        None when the model does not apply (a growing or defective exosystem, an unbounded hop).
    """
    modes = reference_modes(exosystem.A, exosystem.C, exosystem.x0)
    if modes is None:
        return None
    paths = _paths(tree, links)
    if links.pattern is not None and float(links.loss) == 0.0:
        return _periodic_floor(agent, controller, paths, links.pattern, modes)
    return _mean_square_floor(agent, controller, paths, links, modes, steps)


@dataclass(frozen=True)
class _Paths:
    """The followed agents (parents first) and their links' numbers under the rule in force."""

    order: np.ndarray
    parent: np.ndarray
    depths: np.ndarray
    kappa: np.ndarray  # κ per link (the root's: κ_1r)
    kappa_hat: np.ndarray  # κ̂ per link (the root's: κ_1r; it carries ξ_r ≡ 0)
    path_delay: np.ndarray  # κ_ir on the followed agents
    coef: np.ndarray  # c_i


def _paths(tree, links) -> _Paths:
    parent = np.asarray(tree.parent, dtype=np.int64)
    depths = np.asarray(tree.depths, dtype=np.int64)
    kappa = np.asarray(tree.delay, dtype=np.int64).copy()
    kappa_hat = np.asarray(tree.protocol_delay, dtype=np.int64).copy()
    if links.align:  # the paired link acts as κ = κ̂ = max(κ, κ̂) (the root link is not paired)
        kappa = kappa_hat = np.maximum(kappa, kappa_hat)
    order = _followed(parent, depths)
    path_delay = np.zeros(parent.size, dtype=np.int64)
    for i in order:  # parents first
        path_delay[i] = int(tree.root_delay) if parent[i] < 0 else path_delay[parent[i]] + int(kappa[i])
    kappa, kappa_hat = kappa.copy(), kappa_hat.copy()
    kappa[order[0]] = kappa_hat[order[0]] = int(tree.root_delay)
    return _Paths(order, parent, depths, kappa, kappa_hat, path_delay, np.asarray(tree.coefficients, dtype=float))


def _hop_maps(agent, controller, z: np.ndarray):
    """c ↦ (G, X) on the points ``z``: the hop −c O (zI − M_c)⁻¹ N and its map to the child's state, memoised."""
    maps: dict = {}
    nx = agent.n

    def hop(c: float):
        if c not in maps:
            Mc, N, O = hop_matrices(agent, controller, c)
            n, m = N.shape
            R = resolvent_solve(z[:, None, None] * np.eye(n)[None] - Mc[None], np.broadcast_to(N, (z.size, n, m)))
            maps[c] = (-c * np.einsum("ij,kjl->kil", O, R), -c * R[:, :nx, :])
        return maps[c]

    return hop


def _mean_square_floor(agent, controller, paths: _Paths, links, modes, steps: int) -> tuple | None:
    """The mean-square model of the module notes on the followed agents."""
    lam, _, yamp = modes
    lo, prob = age_distribution(links.lo, links.hi, float(links.loss), links.pattern, links.align and not links.joint)
    p = agent.C.shape[0]
    zg = np.exp(2j * np.pi * np.arange(GRID) / GRID)  # the whole circle: real signals, no symmetry to track
    z = np.concatenate([zg, lam])  # grid, then the modes' points
    Fz = mean_filter(lo, prob, z)
    fluct = 1.0 - np.abs(Fz[:GRID]) ** 2
    hop = _hop_maps(agent, controller, z)
    m = hop(0.5)[0].shape[-1]
    kp = math.sqrt(2.0 * math.log(max(steps / 4.0, 2.0)))
    spec = {}  # agent -> S̃ on the grid (GRID, m, m)
    det = {}  # agent -> deterministic deviation amplitudes (modes, m)
    best = np.zeros(int(paths.depths.max()) + 1)
    last = 0
    for i in paths.order:
        G, X = hop(float(paths.coef[i]))
        if not (np.all(np.isfinite(G)) and np.all(np.isfinite(X))):
            return None
        dvec = np.empty((z.size, m), complex)
        dvec[:, :p] = z[:, None] ** (-int(paths.kappa[i]))
        dvec[:, p:] = z[:, None] ** (-int(paths.kappa_hat[i]))
        j = int(paths.parent[i])
        # the parent's synchronized signal s*_j = (y_r(k − κ_jr), 0) per mode; the exosystem for the root
        star = np.zeros((lam.size, m), complex)
        star[:, :p] = yamp * (lam ** (-int(paths.path_delay[j]) if j >= 0 else 0))[:, None]
        u_par = det[j] if j >= 0 else np.zeros((lam.size, m), complex)
        S_par = spec[j] if j >= 0 else np.zeros((GRID, m, m), complex)
        dm, Fm = dvec[GRID:], Fz[GRID:]
        v_det = dm * (Fm[:, None] * u_par + (Fm - 1.0)[:, None] * star)
        # white fluctuation covariance: the stochastic part on the grid plus the lines of the modes
        dg = dvec[:GRID]
        DSD = dg[:, :, None] * S_par * dg.conj()[:, None, :]
        Ncov = np.einsum("k,kab->ab", fluct, DSD) / GRID
        tot = dm * (u_par + star)
        Ncov = Ncov + np.einsum("l,la,lb->ab", 1.0 - np.abs(Fm) ** 2, tot, tot.conj())
        if not links.joint and not links.align:
            Ncov[:p, p:] = 0.0
            Ncov[p:, :p] = 0.0
        V = (np.abs(Fz[:GRID]) ** 2)[:, None, None] * DSD + Ncov[None]
        Gg, Xg = G[:GRID], X[:GRID]
        spec[i] = Gg @ V @ Gg.conj().transpose(0, 2, 1)
        det[i] = np.einsum("lab,lb->la", G[GRID:], v_det)
        e_det = np.einsum("lab,lb->la", X[GRID:], v_det)
        var = float(np.real(np.einsum("kab,kbc,kac->", Xg, V, Xg.conj()))) / GRID
        floor = float(np.sum(np.linalg.norm(e_det, axis=1))) + kp * math.sqrt(max(var, 0.0))
        d = int(paths.depths[i])
        best[d] = max(best[d], floor)
        if d > last:  # a new depth: the spectra two levels up are no longer read (memory ∝ paths, not depth)
            for k in [k for k in spec if paths.depths[k] < d - 1]:
                del spec[k], det[k]
            last = d
    return tuple(float(v) for v in best)


def pattern_ages(pattern, kappa: int) -> np.ndarray:
    """A(q), q = k mod P: the extra age of the newest arrived sample under δ(s) = pattern[s mod P], no loss.

    The sample sent at k − κ − b has arrived iff pattern[(k − κ − b) mod P] ≤ b; A is the least such b.
    """
    pat = np.asarray(pattern, dtype=np.int64)
    P = pat.size
    out = np.empty(P, dtype=np.int64)
    for q in range(P):
        b = 0
        while pat[(q - kappa - b) % P] > b:
            b += 1
        out[q] = b
    return out


def _channel_operator(pattern, kappa: int, nu: np.ndarray) -> np.ndarray:
    """T[m2, m1]: the received amplitude at ν_{m2} from a sent one at ν_{m1}, ν_m = ν_0 + 2πm/P.

    r(k) = s(k − κ − A(k mod P)) takes S e^{jνk} to S e^{−jνκ} Σ_r ĝ_r(ν) e^{j(ν + 2πr/P)k}, with ĝ_r(ν) the
    DFT over one period of e^{−jν A(q)}.
    """
    A = pattern_ages(pattern, kappa)
    P = A.size
    q = np.arange(P)
    T = np.empty((P, P), complex)
    for m1, v in enumerate(nu):
        ghat = np.fft.fft(np.exp(-1j * v * A)) / P  # ĝ_r = (1/P) Σ_q g(q) e^{−j2πrq/P}
        T[(m1 + q) % P, m1] = np.exp(-1j * v * kappa) * ghat
    return T


def _periodic_floor(agent, controller, paths: _Paths, pattern, modes) -> tuple | None:
    """A ``jitter_pattern`` without loss: every link is the same P-periodic re-timing, so each reference
    mode ω_l excites the harmonics ω_l + 2πm/P only; their amplitudes are followed down the paths exactly
    (the harmonic transfer of a linear periodic loop), and the floor is the sum of the error's harmonics."""
    lam, _, yamp = modes
    P = len(pattern)
    p = agent.C.shape[0]
    shift = np.exp(2j * np.pi * np.arange(P) / P)
    z = (lam[:, None] * shift[None, :]).reshape(-1)  # mode l, harmonic m at l·P + m
    nu = np.angle(lam)[:, None] + 2 * np.pi * np.arange(P)[None, :] / P
    hop = _hop_maps(agent, controller, z)
    m = hop(0.5)[0].shape[-1]
    L = lam.size
    dev: dict = {}  # agent -> (L, P, m) deviation amplitudes at the harmonics
    best = np.zeros(int(paths.depths.max()) + 1)
    ops: dict = {}
    for i in paths.order:
        G, X = hop(float(paths.coef[i]))
        if not (np.all(np.isfinite(G)) and np.all(np.isfinite(X))):
            return None
        G, X = G.reshape(L, P, m, m), X.reshape(L, P, X.shape[1], m)
        j = int(paths.parent[i])
        star = np.zeros((L, P, m), complex)  # s*_j: harmonic 0 only
        star[:, 0, :p] = yamp * (lam ** (-int(paths.path_delay[j]) if j >= 0 else 0))[:, None]
        tot = star + (dev[j] if j >= 0 else 0.0)
        V = np.empty((L, P, m), complex)
        for rows, kappa in ((slice(0, p), int(paths.kappa[i])), (slice(p, m), int(paths.kappa_hat[i]))):
            for ll in range(L):
                key = (kappa, ll)
                if key not in ops:
                    ops[key] = _channel_operator(pattern, kappa, nu[ll])
                V[ll, :, rows] = ops[key] @ tot[ll, :, rows]
            V[:, 0, rows] -= lam[:, None] ** (-kappa) * star[:, 0, rows]  # what the synchronized motion receives
        dev[i] = np.einsum("lmab,lmb->lma", G, V)
        err = np.einsum("lmab,lmb->lma", X, V)
        d = int(paths.depths[i])
        best[d] = max(best[d], float(np.sum(np.linalg.norm(err, axis=2))))
    return tuple(float(v) for v in best)


def network_floor(
    pairs, tree, links, reference_states, reference_outputs, steps: int, hetero: bool, exosystem=None
) -> FloorPrediction:
    """The predicted floor of a protocol (its (agent, controller) pairs) on ``tree`` with ``links``.

    ``links`` is a :class:`~delaysync.simulation.links.Links`-like object (``jitter``, ``loss``,
    ``pattern``, ``packets``, ``align``); the reference trajectories are x_r, y_r over the run (state
    errors for identical agents, output errors for heterogeneous ones). With ``exosystem`` and a
    homogeneous protocol the floor is the mean-square model of the tree's own hops
    (:func:`delaysync.analysis.floor.path_floor`, ``model = "paths"``), which follows the phases the
    links realise; otherwise, or where that model does not apply, :func:`predicted_error_floor`.
    """
    pairs = list(pairs)
    stab = string_stability_cached(pairs, *network_c_range(tree))
    bound = predicted_error_floor(
        stab,
        tree.depth,
        reference_outputs,
        None if hetero else reference_states,
        jitter=tuple(links.jitter),
        loss=float(links.loss),
        links=tree.n_agents,
        steps=int(steps),
    )
    if exosystem is None or hetero or len(pairs) != 1 or bound.injected == 0.0:
        return bound
    by_depth = path_floor(pairs[0][0], pairs[0][1], tree, links, exosystem, int(steps))
    if by_depth is None or not all(np.isfinite(by_depth)):
        return bound
    return replace(bound, by_depth=by_depth, model="paths", bound_by_depth=bound.by_depth)
