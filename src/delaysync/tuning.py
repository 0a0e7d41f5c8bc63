"""A protocol designed for string stability: the least hop gain under the all-networks certificate.

The family
----------
Observer-based protocols on the output channel alone (the ``compare-classic`` structure with both
gains free)::

    x̂(k+1) = A x̂ + B u + H (ζ̄ − C x̂),     u = −K x̂,     ξ = 0   (no protocol channel),

i.e. the generic form (13) with A_c = A − BK − HC, B_1 = H, F_c = −K, B_2 = 0, H_c = 0. The
parameters are the n·m + n·p entries of K and H, optimised directly (scipy's Nelder–Mead on a
penalised objective, polished by SLSQP), started from the classic low-gain design (K from the
Riccati equation with Q = q I, H the observer gain) for a few q.

Why this family. (1) Without ζ̂ a hop carries y alone: G_c = diag(T_c, 0) with
T_c = c L/(1 + c L) on single-output agents (L the loop of agent and controller), so the hop gain
is |T_c| and string stability is the Nyquist condition Re L(e^{jω}) ≥ −1/(2c): a shape the
optimiser can reach. The paper's ζ̂ channel cancels the parent's χ only with the nominal delay,
which makes its hop gain large (12.9 on Example 1) and no DARE weight repairs that (issue 18).
(2) Tracking forces T_c(e^{jω_r}) = 1 at the reference frequencies ω_r (A's unit-circle modes), so
no design has a hop gain below 1: the goal is 1, and the question is how fast the network may
then converge. (3) It is scale-free: K and H depend on the agent model and a range of c only.

The constraints: ρ(M(c)) < 1 on a grid of c ∈ (0, 1) (geometric near both ends: the
all-networks certificate, re-checked on its full grid by :func:`~delaysync.analysis.cascade.all_networks_certificate`
for every point returned) and ρ(M(c)) ≤ R for c in the weights' range [c_min, c_max]. The hop
gain is the supremum of σ_max(G_c(e^{jω})) over a frequency grid and c ∈ [c_min, c_max],
recomputed by :func:`~delaysync.analysis.string_stability.string_stability` for every point.

The trade-off (measured, see the theory page): the front is flat at hop gain 1 down to
ρ ≈ 0.75 on Example 1 with unit weights; a faster loop needs more loop gain near the reference
frequency, and the least hop gain found then rises above 1. Among the string-stable designs
(hop gain 1: a tie) the chosen one has the least *noise gain* ‖G_c‖₂, the H₂ norm of the hop,
which sets the error floor on jittered and lossy links (:mod:`~delaysync.analysis.floor`): a
slower loop passes less of the injected noise, so ``max_rho`` also bounds how much floor the
user trades for speed.

Heterogeneous agents (Protocol 3, :func:`tune_heterogeneous`): every compensated agent
behaves from v to y as the target model (Ǎ_r, B̌_r, Č_r) (Step 2, eqs. (43)–(45)), and the
pre-compensator only needs *some* v: so the family is tuned on the target model as if it were
an identical agent, and each model's controller is its pre-compensator driven by v = −K x̂ of
the tuned observer (x_c = (pre-compensator state, x̂), no protocol channel). Its local loops are
the target's tuned loops plus the hidden modes of the compensation (Schur), so the certificate
and the hop gain carry over. Python only: a scenario file has no generic form for several
models, so ``delaysync tune`` refuses heterogeneous scenarios.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .analysis.cascade import all_networks_certificate
from .analysis.string_stability import string_stability
from .design.base import GenericController
from .design.gains import dare_gain, observer_gain
from .design.generic import GenericProtocol, generic_protocol
from .errors import DesignError
from .models import Agent

__all__ = ["TunePoint", "TuneResult", "tune", "tune_heterogeneous", "observer_protocol", "DEFAULT_LEVELS"]

#: the ρ levels R of the Pareto front (the requested R is added)
DEFAULT_LEVELS = (0.7, 0.72, 0.74, 0.76, 0.8, 0.9, 0.99)


def observer_protocol(agent: Agent, K, H) -> GenericProtocol:
    """The family's member with gains K (m × n) and H (n × p), as a :class:`GenericProtocol`."""
    A, B, C = agent.A, agent.B, agent.C
    K = np.asarray(K, dtype=float).reshape(agent.m, agent.n)
    H = np.asarray(H, dtype=float).reshape(agent.n, agent.p)
    p = generic_protocol(agent, Ac=A - B @ K - H @ C, B1=H, Fc=-K, Hc=np.zeros((1, agent.n)), B2=np.zeros((agent.n, 1)))
    return p


@dataclass(frozen=True)
class TunePoint:
    """One design of the front.

    Attributes
    ----------
    max_rho : float
        The level R it was optimised for.
    rho : float
        max of ρ(M(c)) over the weights' range [c_min, c_max].
    hop_gain : float
        Its hop gain over that range (:class:`~delaysync.analysis.string_stability.StringStability`).
    string_stable : bool
    all_networks : bool
        ρ(M(c)) < 1 on the all-networks certificate's full grid of (0, 1).
    noise_gain : float
        The hop's H₂ norm ‖G_c‖₂ (max over the weights' range): how much white noise injected at a
        hop (jitter, loss: :mod:`~delaysync.analysis.floor`) reaches the child's output; in that
        module's mean-square model a string-stable chain's floor grows with it.
    K, H : ndarray
        The gains (u = −K x̂, observer gain H).
    """

    max_rho: float
    rho: float
    hop_gain: float
    string_stable: bool
    all_networks: bool
    noise_gain: float
    K: np.ndarray = field(repr=False)
    H: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        return {
            "max_rho": self.max_rho,
            "rho": self.rho,
            "hop_gain": self.hop_gain,
            "noise_gain": self.noise_gain,
            "string_stable": self.string_stable,
            "all_networks": self.all_networks,
            "parameters": {"K": self.K.tolist(), "H": self.H.tolist()},
        }


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` found: the Pareto front (ρ against hop gain) and the chosen design.

    Attributes
    ----------
    front : tuple of TunePoint
        Per level R (sorted), the best design found with ρ ≤ R (optimised at that level or a
        tighter one); non-dominated ones are flagged in ``pareto``.
    chosen : TunePoint
        The least hop gain with ρ ≤ ``max_rho`` that passes the all-networks certificate; the
        string-stable designs (hop gain ≤ 1 + 1e-6, a tie) are ranked by their noise gain (the
        least error floor on jittered and lossy links), then by ρ.
    protocol : GenericProtocol
        ``chosen`` in the generic form.
    max_rho : float
        The R asked for.
    c_range, gain_range : (float, float)
        Where ρ ≤ R was required and where the hop gain was minimised.
    family : str
        The design family searched.
    """

    front: tuple
    chosen: TunePoint
    protocol: GenericProtocol
    max_rho: float
    c_range: tuple
    gain_range: tuple
    family: str = "observer-based, output channel only (x̂⁺ = A x̂ + B u + H(ζ̄ − C x̂), u = −K x̂, ξ = 0)"

    @property
    def pareto(self) -> tuple:
        """Flags: the front's points that no other point beats in ρ, hop gain and noise gain.

        String-stable hop gains (1 within 1e-6) count as equal, so that among string-stable designs
        the trade-off left is speed (ρ) against the floor on noisy links (noise gain).
        """
        pts = [(p.rho, 1.0 if p.string_stable else p.hop_gain, p.noise_gain) for p in self.front]
        return tuple(
            not any(all(b <= a for a, b in zip(x, y)) and any(b < a for a, b in zip(x, y)) for y in pts) for x in pts
        )

    def to_dict(self) -> dict:
        return {
            "family": self.family,
            "max_rho": self.max_rho,
            "c_range": list(self.c_range),
            "gain_range": list(self.gain_range),
            "front": [dict(p.to_dict(), pareto=f) for p, f in zip(self.front, self.pareto)],
            "chosen": self.chosen.to_dict(),
            "generic": self.protocol.controller.to_dict(),
        }


# ------------------------------------------------------------------ fast evaluation for the optimiser
class _Loop:
    """Vectorised evaluation of the family's local loops for one agent (no checks: the optimiser's inner loop)."""

    def __init__(self, agent: Agent, c_range, gain_range, n_freq: int = 160):
        self.A, self.B, self.C = agent.A, agent.B, agent.C
        self.n, self.m, self.p = agent.n, agent.m, agent.p
        self.c_rng = np.unique(np.linspace(c_range[0], c_range[1], 3))
        self.c_gain = np.unique(np.linspace(gain_range[0], gain_range[1], 3))
        # all-networks grid: geometric towards 0 and 1, where ρ(M(c)) approaches its limits
        # all-networks grid: geometric towards 0 and 1 (where ρ(M(c)) approaches its limits), and c = 1 itself:
        # ρ(M(1)) < 1 keeps the heaviest weights inside too (the certificate checks up to 1 − 1e-6)
        self.c_all = np.unique(
            np.concatenate(
                [np.geomspace(1e-6, 0.05, 7), np.linspace(0.05, 0.95, 10), 1 - np.geomspace(0.05, 1e-6, 6), [1.0]]
            )
        )
        w = np.linspace(0.0, np.pi, n_freq)
        # denser near A's unit-circle frequencies, where T_c touches 1
        wr = np.abs(np.angle(np.linalg.eigvals(self.A)[np.abs(np.abs(np.linalg.eigvals(self.A)) - 1) < 1e-6]))
        extra = [np.clip(r + np.linspace(-0.3, 0.3, 61), 0, np.pi) for r in wr]
        self.w = np.unique(np.concatenate([w, *extra]))
        self.z = np.exp(1j * self.w)
        self.Cout = np.hstack([self.C, np.zeros((self.p, self.n))])

    def unpack(self, theta):
        K = theta[: self.m * self.n].reshape(self.m, self.n)
        H = theta[self.m * self.n :].reshape(self.n, self.p)
        return K, H

    def mats(self, theta, cs) -> np.ndarray:
        """M(c) = [[A, −BK], [c HC, A − BK − HC]] for every c of ``cs``: shape (len(cs), 2n, 2n)."""
        K, H = self.unpack(theta)
        A, B, C = self.A, self.B, self.C
        n = self.n
        cs = np.asarray(cs, dtype=float)
        out = np.empty((cs.size, 2 * n, 2 * n))
        out[:, :n, :n] = A
        out[:, :n, n:] = -B @ K
        out[:, n:, :n] = cs[:, None, None] * (H @ C)[None]
        out[:, n:, n:] = A - B @ K - H @ C
        return out

    def rho(self, theta, cs) -> np.ndarray:
        return np.max(np.abs(np.linalg.eigvals(self.mats(theta, cs))), axis=1)

    def _sv(self, Mc, H, c, z) -> np.ndarray:
        """σ_max of the hop c C (zI − M_c)⁻¹ [0; H] at the points z (modal form when it is well conditioned)."""
        nn = 2 * self.n
        Nin = np.vstack([np.zeros((self.n, self.p)), c * H])
        lam, V = np.linalg.eig(Mc)
        if np.linalg.cond(V) < 1e8:
            left, right = self.Cout @ V, np.linalg.solve(V, Nin)  # G(z) = Σ_k left_k right_k / (z − λ_k)
            G = np.einsum("ik,zk,kj->zij", left, 1.0 / (z[:, None] - lam[None, :]), right)
        else:
            R = np.linalg.solve(
                z[:, None, None] * np.eye(nn)[None] - Mc[None], np.broadcast_to(Nin, (z.size, nn, self.p))
            )
            G = np.einsum("ij,kjl->kil", self.Cout, R)
        return np.linalg.svd(G, compute_uv=False)[:, 0] if self.p > 1 else np.abs(G[:, 0, 0])

    def noise_gain(self, theta) -> float:
        """max over the weights' range of the hop's H₂ norm: ‖c C_out (zI − M_c)⁻¹ [0; H]‖₂ by the Gramian.

        P = M_c P M_cᵀ + N Nᵀ (the controllability Gramian), ‖G‖₂² = tr(C_out P C_outᵀ).
        """
        from scipy.linalg import solve_discrete_lyapunov

        _, H = self.unpack(theta)
        best = 0.0
        for c, Mc in zip(self.c_gain, self.mats(theta, self.c_gain)):
            Nin = np.vstack([np.zeros((self.n, self.p)), c * H])
            P = solve_discrete_lyapunov(Mc, Nin @ Nin.T)
            best = max(best, float(np.sqrt(max(np.trace(self.Cout @ P @ self.Cout.T), 0.0))))
        return best

    def gain(self, theta) -> float:
        """sup over the grid and c of σ_max(G_c), each grid maximum refined by three zooms."""
        best = 0.0
        _, H = self.unpack(theta)
        for c, Mc in zip(self.c_gain, self.mats(theta, self.c_gain)):
            s = self._sv(Mc, H, c, self.z)
            k = int(np.argmax(s))
            val, lo, hi = float(s[k]), self.w[max(k - 1, 0)], self.w[min(k + 1, self.w.size - 1)]
            for _ in range(3):  # zoom on the peak: the optimiser must not hide a peak between grid points
                ww = np.linspace(lo, hi, 9)
                sz = self._sv(Mc, H, c, np.exp(1j * ww))
                j = int(np.argmax(sz))
                val = max(val, float(sz[j]))
                lo, hi = ww[max(j - 1, 0)], ww[min(j + 1, 8)]
            best = max(best, val)
        return best

    def objective(self, theta, R: float) -> float:
        with np.errstate(all="ignore"):
            r_all = self.rho(theta, self.c_all)
            r_rng = self.rho(theta, self.c_rng)
            if not (np.all(np.isfinite(r_all)) and np.all(np.isfinite(r_rng))):
                return 1e9
            pen = 1e3 * max(0.0, float(np.max(r_all)) - (1.0 - 1e-7)) + 1e3 * max(0.0, float(np.max(r_rng)) - R)
            if pen > 0:
                return 1e3 + pen  # infeasible: first reach the feasible set
            g = self.gain(theta)
            return g if np.isfinite(g) else 1e9


def _starts(agent: Agent, H0) -> list[np.ndarray]:
    """The classic low-gain designs: K from the DARE with Q = q I (R = I), H given or from the dual DARE."""
    Hs = [np.asarray(H0, dtype=float)] if H0 is not None else []
    Hs.append(observer_gain(agent.A, agent.C))
    out = []
    for H in Hs:
        for q in (0.01, 0.1, 1.0):
            K = dare_gain(agent.A, agent.B, q * np.eye(agent.n))
            out.append(np.concatenate([K.ravel(), H.ravel()]))
    return out


def _nm(loop: _Loop, x0, R: float, maxiter: int, tol: float):
    from scipy.optimize import minimize

    opts = {"maxiter": maxiter, "xatol": tol, "fatol": tol * 1e-2, "adaptive": True}
    r = minimize(loop.objective, x0, args=(R,), method="Nelder-Mead", options=opts)
    return r.x, float(r.fun)


def _optimise(loop: _Loop, starts, R: float, maxiter: int, n_starts: int = 2) -> np.ndarray | None:
    """Nelder–Mead from the ``n_starts`` best starts, then one restart from the best (it stalls on a max's kinks)."""
    scored = sorted((loop.objective(x0, R), i) for i, x0 in enumerate(starts))
    best, best_f = None, np.inf
    for f0, i in scored[:n_starts]:
        x, f = _nm(loop, starts[i], R, maxiter, 1e-9)
        x, f = (x, f) if f < f0 else (starts[i], f0)
        if f < best_f:
            best, best_f = x, f
    if best is not None and best_f < 1e3:
        x, f = _nm(loop, best, R, maxiter, 1e-10)
        if f < best_f:
            best, best_f = x, f
    return best if best_f < 1e3 else None


def _point(agent: Agent, theta, R: float, loop: _Loop, c_range, gain_range) -> TunePoint:
    K, H = loop.unpack(theta)
    proto = observer_protocol(agent, K, H)
    s = string_stability(proto, gain_range[0], gain_range[1], n_c=3, n_freq=2048)
    rho = float(np.max(loop.rho(theta, np.unique(np.linspace(c_range[0], c_range[1], 9)))))
    ok = all_networks_certificate(proto).all_below_one
    return TunePoint(float(R), rho, s.hop_gain, s.string_stable, bool(ok), loop.noise_gain(theta), K.copy(), H.copy())


def _envelope(points: list[TunePoint], levels) -> list[TunePoint]:
    """Per level R the best design found at any level with ρ ≤ R (a looser level may not beat a tighter one's)."""
    out = []
    for L in sorted(levels):
        fit = [p for p in points if p.rho <= L + 1e-9 and p.all_networks]
        if fit:
            b = _choose(fit)
            out.append(replace(b, max_rho=float(L)))
    return out


def _choose(points: list[TunePoint]) -> TunePoint:
    """The least hop gain; among string-stable designs (hop gain 1 within 1e-6: a tie) the least noise gain.

    Why the noise gain: string-stable designs all pass a disturbance with gain ≤ 1, so the floor on
    jittered or lossy links is what the hops add, white noise filtered by G_c: ∝ ‖G_c‖₂ per hop. On
    Example 1 (10⁴ agents, random jitter [0, 1], loss 0.1, joint packets) the fastest string-stable
    design (ρ 0.760, noise gain 0.596) has a floor of 1.19, the one with the least noise gain (ρ 0.942,
    noise gain 0.240) 0.64. Ties there (within 1e-9) go to the fastest.
    """
    stable = [p for p in points if p.string_stable]
    if stable:
        return min(stable, key=lambda p: (round(p.noise_gain, 9), p.rho))
    return min(points, key=lambda p: (p.hop_gain, p.rho))


def tune(
    agent: Agent,
    *,
    max_rho: float = 0.95,
    c_range: tuple[float, float] = (1 / 3, 1 / 2),
    gain_range: tuple[float, float] | None = None,
    levels=DEFAULT_LEVELS,
    H0=None,
    maxiter: int = 600,
    n_starts: int = 2,
) -> TuneResult:
    """Search the family for the least hop gain with ρ(M(c)) < 1 on (0, 1) and ρ(M(c)) ≤ R on the range.

    Parameters
    ----------
    agent : Agent
        The (identical) agents' model: the only input besides the weights' range.
    max_rho : float
        R of the chosen design, in (0, 1).
    c_range : (float, float)
        The range of the coefficients c = a/(2 + a) of every agent, the root's 1/2 included (unit
        weights: [1/3, 1/2]): ρ(M(c)) ≤ R is required there, so ρ_network ≤ R on any such tree.
    gain_range : (float, float), optional
        The children's coefficients, where the hop gain is minimised (default ``c_range``).
    levels : iterable of float
        The levels R of the front (``max_rho`` is added).
    H0 : array_like, optional
        An observer gain to start from as well (e.g. the paper's H).
    maxiter : int
        Nelder–Mead iterations per start (and per restart).
    n_starts : int
        How many of the best starting designs are optimised per level.

    Returns
    -------
    TuneResult

    Raises
    ------
    DesignError
        ``max_rho`` outside (0, 1), a heterogeneous model list, or no feasible design at ``max_rho``.
    """
    if isinstance(agent, (list, tuple)):
        raise DesignError("tune: heterogeneous agents (Protocol 3) are not tuned; give one Agent")
    if not isinstance(agent, Agent):
        raise DesignError(f"tune: agent must be an Agent, not {type(agent).__name__}")
    R = float(max_rho)
    if not (0.0 < R < 1.0):
        raise DesignError(f"max_rho must lie in (0, 1); got {max_rho!r}")
    c_range = (float(c_range[0]), float(c_range[1]))
    gain_range = c_range if gain_range is None else (float(gain_range[0]), float(gain_range[1]))
    loop = _Loop(agent, c_range, gain_range)
    lv = sorted({float(x) for x in levels if 0 < float(x) < 1} | {R}, reverse=True)
    starts = _starts(agent, H0)
    points: list[TunePoint] = []
    prev = None
    for L in lv:  # loosest first: each level warm-starts the next, tighter one
        # after the first level: the previous solution and the best classic start compete, one is optimised
        cands = starts if prev is None else [prev, *starts]
        th = _optimise(loop, cands, L, maxiter, n_starts if prev is None else 1)
        if th is None:
            continue
        prev = th
        points.append(_point(agent, th, L, loop, c_range, gain_range))
    points = _envelope(points, lv)
    ok = [p for p in points if p.rho <= R + 1e-9 and p.all_networks]
    if not ok:
        raise DesignError(f"max_rho: no design of the family reaches rho <= {R} with the all-networks certificate")
    chosen = _choose(ok)
    return TuneResult(tuple(points), chosen, observer_protocol(agent, chosen.K, chosen.H), R, c_range, gain_range)


def _compensated_controller(pre, K: np.ndarray, H: np.ndarray, target) -> GenericController:
    """Pre-compensator driven by v = −K x̂ of the tuned observer on the target: x_c = (ξ, x̂), ξ_shared = 0.

    ξ⁺ = A_h ξ + B_h z − E_h K x̂,  x̂⁺ = (Ǎ_r − B̌_r K − H Č_r) x̂ + H ζ̄,  u = C_h ξ − D_h K x̂.
    """
    Ar, Br, Cr = target.A, target.B, target.C
    nh, nt, p = pre.A_h.shape[0], Ar.shape[0], Cr.shape[0]
    q = pre.B_h.shape[1]
    Z = np.zeros
    Ac = np.block([[pre.A_h, -pre.E_h @ K], [Z((nt, nh)), Ar - Br @ K - H @ Cr]])
    return GenericController(
        Ac=Ac,
        B1=np.vstack([Z((nh, p)), H]),
        B2=Z((nh + nt, 1)),
        Bz=np.vstack([pre.B_h, Z((nt, q))]),
        Fc=np.hstack([pre.C_h, -pre.D_h @ K]),
        Hc=Z((1, nh + nt)),
    )


def tune_heterogeneous(protocol, *, max_rho: float = 0.95, c_range=(1 / 3, 1 / 2), gain_range=None, **kw):
    """Tune Protocol 3 on its target model: (TuneResult of the target, the tuned HeterogeneousProtocol).

    Parameters
    ----------
    protocol : HeterogeneousProtocol
        A designed Protocol 3 (its target model and pre-compensators are kept).
    max_rho, c_range, gain_range, **kw
        As for :func:`tune`, applied to the target model (Ǎ_r, B̌_r, Č_r).

    Returns
    -------
    (TuneResult, HeterogeneousProtocol)
        The target's front and chosen gains, and the protocol with one tuned controller per model
        (``method = "tuned"``, ``K``, ``H`` the tuned gains: A − BK, A − HC are *not* required to
        be Schur in this family; certify it by ``rho_network`` and the all-networks certificate).
    """
    import dataclasses

    if not getattr(protocol, "heterogeneous", False):
        raise DesignError("tune_heterogeneous: give a designed Protocol 3 (design_heterogeneous)")
    t = protocol.target
    target_agent = Agent(t.A, t.B, t.C, name="target")
    res = tune(target_agent, max_rho=max_rho, c_range=c_range, gain_range=gain_range, H0=protocol.H, **kw)
    K, H = res.chosen.K, res.chosen.H
    ctrls = tuple(_compensated_controller(pre, K, H, t) for pre in protocol.precompensators)
    tuned = dataclasses.replace(protocol, K=K, H=H, controllers_=ctrls, method="tuned")
    return res, tuned
