"""Protocol 3, Steps 1 and 2: remodelling the exosystem and the agents' pre-compensators.

HETEROGENEOUS.md §B and §C. Step 1 (:func:`remodel_exosystem`) turns the exosystem
(A_r, C_r) into a target model (Ǎ_r, B̌_r, Č_r) that generates the same outputs, is
invertible, of uniform rank n_q and has no invariant zeros. Step 2
(:func:`design_precompensator`) builds for each agent a pre-compensator

    ξ(k+1) = A_h ξ(k) + B_h z(k) + E_h v(k),    u(k) = C_h ξ(k) + D_h v(k)

that turns the agent into the target model plus a Schur-stable, autonomous residual ρ:

    x^h(k+1) = Ǎ_r x^h(k) + B̌_r (v(k) + ρ(k)),    y(k) = Č_r x^h(k).

=====================  =========================================  =============================
paper / notes          meaning                                    code
=====================  =========================================  =============================
Ǎ_r, B̌_r, Č_r          target model                               ``Target.A``, ``.B``, ``.C``
n_q                    uniform rank of the target                 ``Target.n_q``
Π (Step 1)             x̌_r(0) = Π x_r(0)                          ``Target.Pi``
A_h … E_h              pre-compensator (paper eq. pre_con)        ``Precompensator.A_h`` …
Π, Γ, G, Δ, H_z        model-matching solution (Step 2)           ``Precompensator.Pi`` …
Z, F, Θ                V* basis and stabilising friend            ``Precompensator.Z``, ``.F``
K_i, L_i               A + B K_i, A − L_i C^m Schur               ``Precompensator.K``, ``.L``
=====================  =========================================  =============================
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from . import structure
from .design import dare_gain
from .errors import DesignError, ModelError
from .models import (
    UNIT_TOL,
    Agent,
    Exosystem,
    _fmt_eigs,
    spectral_radius,
    uncontrollable_unstable_modes,
    unobservable_unstable_modes,
)

__all__ = [
    "Target",
    "Precompensator",
    "remodel_exosystem",
    "design_precompensator",
    "verify_precompensator",
    "max_infinite_zero_order",
]

#: Relative residual accepted for the model-matching equations of Step 2.
MATCH_TOL = 1e-8


# ----------------------------------------------------------------------------------------------
# Step 1: the target model
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Target:
    """Target model (Ǎ_r, B̌_r, Č_r) from Step 1, in chain coordinates.

    Attributes
    ----------
    A, B, C : numpy.ndarray
        Ǎ_r (p n_q × p n_q), B̌_r (p n_q × p), Č_r (p × p n_q). State (j, s), stored at index
        j·n_q + s − 1, is y_j(k + s − 1).
    n_q : int
        Uniform rank: Č Ǎᵗ B̌ = 0 for t < n_q − 1 and Č Ǎ^{n_q−1} B̌ = I.
    Pi : numpy.ndarray
        p n_q × r map with x̌_r(0) = Π x_r(0) (rows c_j A_r^{s−1}); Ǎ Π = Π A_r, Č Π = C_r.
    x0 : numpy.ndarray
        x̌_r(0) = Π x_r(0).
    observability_indices : tuple of int
        Luenberger indices μ_j of (C_r, A_r), one per output in output order.
    cond_Pi : float
        2-norm condition number of Π (large values mean the remodelling is ill-conditioned).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    n_q: int
    Pi: np.ndarray
    x0: np.ndarray
    observability_indices: tuple[int, ...]
    cond_Pi: float

    @property
    def p(self) -> int:
        """Number of outputs."""
        return self.C.shape[0]

    @property
    def n(self) -> int:
        """State dimension p·n_q."""
        return self.A.shape[0]


def _luenberger_scan(Ar: np.ndarray, Cr: np.ndarray, tol: float):
    """Scan rows c_j A_r^s (s-major); return μ_j and, per output, the coefficients β.

    ``beta[j]`` maps (l, t) to the coefficient of c_l A_r^t in c_j A_r^{μ_j}.
    """
    p, r = Cr.shape
    kept: list[tuple[int, int]] = []
    rows: list[np.ndarray] = []
    Q = np.zeros((r, 0))
    mu: list[int | None] = [None] * p
    beta: list[dict[tuple[int, int], float]] = [{} for _ in range(p)]
    current = [Cr[j].copy() for j in range(p)]
    s = 0
    while any(v is None for v in mu):
        if s > r:  # pragma: no cover - cannot happen: at most r independent rows
            raise DesignError("remodel_exosystem: Luenberger scan did not terminate (numerical trouble)")
        for j in range(p):
            if mu[j] is not None:
                continue
            row = current[j]
            res = row.copy()
            for _ in range(2):
                res = res - Q @ (Q.T @ res)
            if np.linalg.norm(res) > tol * max(1.0, np.linalg.norm(row)):
                kept.append((j, s))
                rows.append(row)
                Q = np.hstack([Q, (res / np.linalg.norm(res))[:, None]])
            else:
                mu[j] = s
                if rows:
                    coef = sla.lstsq(np.array(rows).T, row)[0]
                    beta[j] = {kt: float(c) for kt, c in zip(kept, coef) if c != 0.0}
        current = [c @ Ar for c in current]
        s += 1
    return [int(v) for v in mu], beta


def remodel_exosystem(exosystem: Exosystem, n_ag: int = 1, n_q: int | None = None) -> Target:
    """Step 1 of Protocol 3: the target model (Ǎ_r, B̌_r, Č_r) of uniform rank n_q.

    Parameters
    ----------
    exosystem : Exosystem
        (A_r, C_r, x_r(0)); (C_r, A_r) must be observable and |λ(A_r)| ≤ 1.
    n_ag : int, optional
        Largest infinite-zero order over the network's agent models
        (:func:`max_infinite_zero_order`); default 1.
    n_q : int, optional
        Uniform rank to use; default and minimum ``max(n_ag, max μ_j)``.

    Returns
    -------
    Target

    Raises
    ------
    ModelError
        If A_r has an eigenvalue outside the closed unit disc or (C_r, A_r) is unobservable.
    DesignError
        If ``n_q`` is smaller than needed, or the remodelling fails its own checks.

    Notes
    -----
    A Luenberger scan of the rows c_j A_r^s gives μ_j and c_j A_r^{μ_j} = Σ β c_l A_r^t. Row j of
    the annihilator D′(z) is z^{n_q−μ_j}[z^{μ_j} e_jᵀ − Σ β z^t e_lᵀ]; with Γ its (unit lower
    triangular) z^{n_q} coefficient, D(z) = Γ⁻¹D′(z) = z^{n_q} I − Σ_s M^{(s)} z^{s−1}. In chain
    coordinates Ǎ = (block shift) + B̌ M, so det(zI − Ǎ) = z^{p n_q − r} det(zI − A_r).
    """
    nm = exosystem.name
    Ar, Cr = np.asarray(exosystem.A, float), np.asarray(exosystem.C, float)
    p, r = Cr.shape
    obs = exosystem.check_heterogeneous()  # |λ| ≤ 1 and observable, else a ModelError naming the matrix
    tol = structure.design_tolerance(Ar, np.zeros((r, 0)), Cr)
    n_ag = int(n_ag)
    if n_ag < 1:
        raise DesignError(f"n_ag must be a positive integer (largest infinite-zero order); got {n_ag}")
    mu, beta = _luenberger_scan(Ar, Cr, tol)
    if sum(mu) != r or sorted(mu, reverse=True) != list(obs):
        raise DesignError(
            f"remodel_exosystem: Luenberger indices {mu} disagree with the observability indices {obs} "
            f"of ({nm}.C, {nm}.A): the exosystem is numerically ill-conditioned"
        )
    need = max(n_ag, max(mu))
    if n_q is None:
        n_q = need
    n_q = int(n_q)
    if n_q < need:
        raise DesignError(
            f"n_q = {n_q} is too small: it must be at least max(n_ag = {n_ag}, observability indices "
            f"{tuple(mu)}) = {need}"
        )
    # coefficients of D'(z): Dp[t] is p×p, t = 0..n_q
    Dp = np.zeros((n_q + 1, p, p))
    for j in range(p):
        shift = n_q - mu[j]
        Dp[n_q, j, j] += 1.0
        for (l_, t), b in beta[j].items():
            Dp[t + shift, j, l_] -= b
    Gam = Dp[n_q]
    if not np.allclose(np.triu(Gam, 1), 0.0, rtol=0, atol=0) or not np.all(np.diag(Gam) == 1.0):
        raise DesignError("remodel_exosystem: Γ is not unit lower triangular (numerical trouble)")  # pragma: no cover
    N = p * n_q
    Mt = np.zeros((p, N))  # Mt[j, l*n_q + s-1] = M^{(s)}[j, l]
    for s in range(1, n_q + 1):
        Ms = -sla.solve_triangular(Gam, Dp[s - 1], lower=True, unit_diagonal=True)
        Mt[:, [l_ * n_q + s - 1 for l_ in range(p)]] = Ms
    Bc = np.zeros((N, p))
    Cc = np.zeros((p, N))
    S = np.zeros((N, N))
    for j in range(p):
        Cc[j, j * n_q] = 1.0
        Bc[j * n_q + n_q - 1, j] = 1.0
        for s in range(n_q - 1):
            S[j * n_q + s, j * n_q + s + 1] = 1.0
    Ac = S + Bc @ Mt
    Pi = np.zeros((N, r))
    for j in range(p):
        row = Cr[j].copy()
        for s in range(n_q):
            Pi[j * n_q + s] = row
            row = row @ Ar
    scale = max(1.0, float(np.linalg.norm(Pi, 2)) * max(1.0, float(np.linalg.norm(Ar, 2))))
    err = max(float(np.linalg.norm(Ac @ Pi - Pi @ Ar)), float(np.linalg.norm(Cc @ Pi - Cr)))
    if err > 1e-8 * scale:
        raise DesignError(
            f"remodel_exosystem: check ǍΠ = ΠA_r, ČΠ = C_r failed (residual {err:.3g}); "
            f"the exosystem is numerically ill-conditioned"
        )
    sv = np.linalg.svd(Pi, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    for M in (Ac, Bc, Cc, Pi):
        M.setflags(write=False)
    x0 = Pi @ np.asarray(exosystem.x0, float)
    x0.setflags(write=False)
    return Target(Ac, Bc, Cc, n_q, Pi, x0, tuple(mu), cond)


# ----------------------------------------------------------------------------------------------
# Step 2: pre-compensators
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Precompensator:
    """Pre-compensator for one agent (HETEROGENEOUS.md §C.4), ξ = (x_m, x_z, x̂).

    ``ξ⁺ = A_h ξ + B_h z + E_h v`` and ``u = C_h ξ + D_h v``, where x_m (p n_q) runs a copy of
    the target model, x_z (dim V*) runs the friend dynamics and x̂ (n) is an observer of the
    agent state from z = C^m x.

    Attributes
    ----------
    A_h, B_h, C_h, D_h, E_h : numpy.ndarray
        The pre-compensator in the paper's form (eq. pre_con).
    K, L : numpy.ndarray
        A + B K and A − L C^m Schur.
    Pi, Gamma, G, Delta, Hz : numpy.ndarray
        Model-matching solution: A Π + B Γ = Π Ǎ + Z G, C Π = Č, B Δ = Π B̌ + Z H_z.
    Z, F, Theta : numpy.ndarray
        V* basis and stabilising friend: A Z + B Θ = Z F, C Z = 0, F Schur.
    orders : tuple of int
        Infinite-zero orders of the agent.
    zeros : numpy.ndarray
        Invariant zeros of the agent (all strictly inside the unit disc).
    """

    A_h: np.ndarray
    B_h: np.ndarray
    C_h: np.ndarray
    D_h: np.ndarray
    E_h: np.ndarray
    K: np.ndarray
    L: np.ndarray
    Pi: np.ndarray
    Gamma: np.ndarray
    Z: np.ndarray
    F: np.ndarray
    Theta: np.ndarray
    G: np.ndarray
    Delta: np.ndarray
    Hz: np.ndarray
    orders: tuple[int, ...]
    zeros: np.ndarray

    @property
    def n_xi(self) -> int:
        """Pre-compensator state dimension p·n_q + dim V* + n."""
        return self.A_h.shape[0]


def max_infinite_zero_order(agents: Iterable[Agent]) -> int:
    """Largest infinite-zero order over a set of agent models (n_ag for :func:`remodel_exosystem`)."""
    best = 0
    seen: list[Agent] = []
    for ag in agents:
        if any(ag.same_model(o) for o in seen):
            continue
        seen.append(ag)
        best = max(best, structure.max_infinite_zero_order(ag.A, ag.B, ag.C))
    return best


def _model_matching(A, B, C, Z, Ac, Bc, Cc):
    """Minimum-norm least-squares solution of the model-matching equations (§C.2)."""
    n, m = B.shape
    d = Z.shape[1]
    N, p = Bc.shape
    In, IN, Ip = np.eye(n), np.eye(N), np.eye(p)
    # unknown x = [vec Π (nN), vec Γ (mN), vec G (dN), vec Δ (mp), vec Hz (dp)]  (column-major vec)
    sizes = [n * N, m * N, d * N, m * p, d * p]
    off = np.cumsum([0] + sizes)
    rows1, rows2, rows3 = n * N, p * N, n * p
    M = np.zeros((rows1 + rows2 + rows3, off[-1]))
    b = np.zeros(M.shape[0])
    # A Π + B Γ − Π Ǎ − Z G = 0
    M[:rows1, off[0]:off[1]] = np.kron(IN, A) - np.kron(Ac.T, In)
    M[:rows1, off[1]:off[2]] = np.kron(IN, B)
    M[:rows1, off[2]:off[3]] = -np.kron(IN, Z)
    # C Π = Č
    M[rows1:rows1 + rows2, off[0]:off[1]] = np.kron(IN, C)
    b[rows1:rows1 + rows2] = Cc.reshape(-1, order="F")
    # B Δ − Π B̌ − Z Hz = 0
    r3 = rows1 + rows2
    M[r3:, off[0]:off[1]] = -np.kron(Bc.T, In)
    M[r3:, off[3]:off[4]] = np.kron(Ip, B)
    M[r3:, off[4]:off[5]] = -np.kron(Ip, Z)
    x = sla.lstsq(M, b, cond=1e-12)[0]
    rel = float(np.linalg.norm(M @ x - b) / max(np.linalg.norm(b), 1e-300))

    def part(i, shape):
        return x[off[i]:off[i + 1]].reshape(shape, order="F")

    return part(0, (n, N)), part(1, (m, N)), part(2, (d, N)), part(3, (m, p)), part(4, (d, p)), rel


def design_precompensator(agent: Agent, target: Target, tol: float | None = None) -> Precompensator:
    """Step 2 of Protocol 3: a pre-compensator that turns ``agent`` into the target model.

    Parameters
    ----------
    agent : Agent
        (A, B, C, C^m); ``agent.name`` is used in error messages.
    target : Target
        Result of :func:`remodel_exosystem`.
    tol : float, optional
        Rank tolerance for all structural decisions on this agent; default
        :func:`delaysync.structure.design_tolerance` of (A, B, C).

    Returns
    -------
    Precompensator

    Raises
    ------
    DesignError
        When a requirement fails: R1 (p outputs, like the target), R2 (right-invertible),
        R3 (infinite-zero orders ≤ n_q), R4 (every invariant zero strictly inside the unit
        disc), R5 ((C^m, A) detectable), or the model-matching equations are not solvable.
    ModelError
        When (A, B) is not stabilizable or (C, A) not detectable (Assumption 2.1).
    """
    nm = agent.name
    A, B, C, Cm = (np.asarray(M, float) for M in (agent.A, agent.B, agent.C, agent.Cm))
    p = target.p
    if agent.p != p:
        raise DesignError(
            f"{nm}: requirement R1 failed: the agent has {agent.p} output(s) but the target model has {p}"
        )
    bad = uncontrollable_unstable_modes(A, B)
    if bad:
        raise ModelError(
            f"({nm}.A, {nm}.B) is not stabilizable: mode(s) {_fmt_eigs(bad)} cannot be reached by {nm}.B "
            "(Assumption 2.1)"
        )
    bad = unobservable_unstable_modes(A, C)
    if bad:
        raise ModelError(
            f"({nm}.A, {nm}.C) is not detectable: mode(s) {_fmt_eigs(bad)} are not seen by {nm}.C (Assumption 2.1)"
        )
    tol = structure.design_tolerance(A, B, C) if tol is None else float(tol)
    izs = structure.infinite_zero_structure(A, B, C, tol=tol)
    if izs.normal_rank != p:
        raise DesignError(
            f"{nm}: requirement R2 failed: the agent is not right-invertible (normal rank {izs.normal_rank} "
            f"< {p} outputs), so it cannot follow an arbitrary reference"
        )
    if izs.max_order > target.n_q:
        raise DesignError(
            f"{nm}: requirement R3 failed: its largest infinite-zero order is {izs.max_order} > n_q = "
            f"{target.n_q}; re-run Step 1 with n_q ≥ {izs.max_order}"
        )
    zeros = structure.invariant_zeros(A, B, C, tol=tol)
    bad_z = zeros[np.abs(zeros) >= 1 - UNIT_TOL]
    if bad_z.size:
        raise DesignError(
            f"{nm}: requirement R4 failed: the agent is not minimum phase, invariant zero(s) {_fmt_eigs(bad_z)} "
            f"(of {_fmt_eigs(zeros)}) lie on or outside the unit circle, so no pre-compensator can exist"
        )
    bad = unobservable_unstable_modes(A, Cm)
    if bad:
        raise DesignError(
            f"{nm}: requirement R5 failed: ({nm}.Cm, {nm}.A) is not detectable, mode(s) {_fmt_eigs(bad)} are "
            f"not seen by the local measurement {nm}.Cm"
        )
    try:
        Z, F, Theta = structure.stabilizing_friend(A, B, C, tol=tol)
    except DesignError as exc:
        raise DesignError(f"{nm}: {exc}") from None
    if F.size and spectral_radius(F) >= 1 - UNIT_TOL:  # pragma: no cover - excluded by R4
        raise DesignError(f"{nm}: the friend on V* is not Schur (spectral radius {spectral_radius(F):.6g})")
    Pi, Gam, G, Delta, Hz, rel = _model_matching(A, B, C, Z, target.A, target.B, target.C)
    if not rel < MATCH_TOL:
        raise DesignError(
            f"{nm}: the model-matching equations AΠ + BΓ = ΠǍ + ZG, CΠ = Č, BΔ = ΠB̌ + ZH_z have no solution "
            f"(relative residual {rel:.3g})"
        )
    try:  # the same unit-weight DLQR as Protocols 1–2, in this construction's sign: A + B K_i Schur
        K = -dare_gain(A, B)
        L = dare_gain(A.T, Cm.T).T
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"{nm}: the Riccati equation for K or L has no stabilising solution ({exc})") from None
    n, N, d = A.shape[0], target.n, Z.shape[1]
    Ch = np.hstack([Gam - K @ Pi, Theta - K @ Z, K])
    Ah = np.zeros((N + d + n, N + d + n))
    Ah[:N, :N] = target.A
    Ah[N:N + d, :N] = G
    Ah[N:N + d, N:N + d] = F
    Ah[N + d:, N + d:] = A - L @ Cm
    Ah[N + d:, :] += B @ Ch
    Bh = np.vstack([np.zeros((N + d, Cm.shape[0])), L])
    Eh = np.vstack([target.B, Hz, B @ Delta])
    mats = dict(A_h=Ah, B_h=Bh, C_h=Ch, D_h=Delta, E_h=Eh, K=K, L=L, Pi=Pi, Gamma=Gam, Z=Z, F=F, Theta=Theta,
                G=G, Delta=Delta.copy(), Hz=Hz)
    for M in mats.values():
        M.setflags(write=False)
    zeros.setflags(write=False)
    return Precompensator(**mats, orders=izs.orders, zeros=zeros)


# ----------------------------------------------------------------------------------------------
# verification (§C.5)
# ----------------------------------------------------------------------------------------------


def _sample_points(rng, n_points: int, avoid: np.ndarray) -> list[complex]:
    pts: list[complex] = []
    n_in = n_points // 3
    for i in range(n_points):
        for _ in range(100):
            if i < n_in:
                z = rng.uniform(0.2, 0.9) * np.exp(2j * np.pi * rng.uniform())
                if avoid.size == 0 or np.min(np.abs(avoid - z)) > 0.1:
                    break
            else:
                z = rng.uniform(1.5, 3.0) * np.exp(2j * np.pi * rng.uniform())
                if avoid.size == 0 or np.min(np.abs(avoid - z)) > 0.1:
                    break
        else:
            z = 3.5 * np.exp(2j * np.pi * rng.uniform())
        pts.append(complex(z))
    return pts


def verify_precompensator(agent: Agent, target: Target, pre: Precompensator, n_points: int = 20,
                          seed: int = 0) -> dict:
    """Check the compensated agent numerically (HETEROGENEOUS.md §C.5).

    Parameters
    ----------
    agent, target, pre
        The agent, the target model and its pre-compensator.
    n_points : int, optional
        Number of random test points z for the transfer function (about a third inside the unit
        disc at radius 0.2–0.9, the rest at radius 1.5–3; all at distance > 0.1 from the poles).
    seed : int, optional
        Seed of the random points.

    Returns
    -------
    dict
        ``tf_deviation``: max |T(z) − Č(zI − Ǎ)⁻¹B̌| over the points, T the v → y transfer
        function of the agent with its pre-compensator; ``hidden_spectral_radius``: spectral
        radius of the closed-loop modes other than those of Ǎ, read off the closed loop in the
        coordinates (x_m, x_z, e, ε), e = x − Πx_m − Zx_z, ε = x̂ − x; ``decoupling``: size of the
        blocks that must vanish in those coordinates; ``closed_loop``: dict with the closed loop
        (A, B, C) in state (x, ξ), A_s, and (Π_ω, Γ_ω) with x^h = x_m + Π_ω ω, ρ = Γ_ω ω, and
        ``omega_residual``, the residual of ǍΠ_ω + B̌Γ_ω = Π_ωA_s, ČΠ_ω = [C 0].
    """
    A, B, C, Cm = (np.asarray(M, float) for M in (agent.A, agent.B, agent.C, agent.Cm))
    n = A.shape[0]
    N, d = target.n, pre.Z.shape[1]
    nx = pre.A_h.shape[0]
    Acl = np.block([[A, B @ pre.C_h], [pre.B_h @ Cm, pre.A_h]])
    Bcl = np.vstack([B @ pre.D_h, pre.E_h])
    Ccl = np.hstack([C, np.zeros((C.shape[0], nx))])
    # coordinates w = (x_m, x_z, e, ε) = T (x, x_m, x_z, x̂)
    I_n = np.eye(n)
    T = np.zeros((n + nx, n + nx))
    T[:N, n:n + N] = np.eye(N)
    T[N:N + d, n + N:n + N + d] = np.eye(d)
    T[N + d:N + d + n, :n] = I_n
    T[N + d:N + d + n, n:n + N] = -pre.Pi
    T[N + d:N + d + n, n + N:n + N + d] = -pre.Z
    T[N + d + n:, :n] = -I_n
    T[N + d + n:, n + N + d:] = I_n
    Aw = T @ Acl @ np.linalg.inv(T)
    Bw = T @ Bcl
    top = N + d
    decoupling = max(
        float(np.max(np.abs(Aw[:top, top:]), initial=0.0)),
        float(np.max(np.abs(Aw[top:, :top]), initial=0.0)),
        float(np.max(np.abs(Aw[:N, N:top]), initial=0.0)),
        float(np.max(np.abs(Bw[top:]), initial=0.0)),
    )
    hidden = np.zeros((nx + n - N, nx + n - N))
    hidden[:d, :d] = Aw[N:top, N:top]
    hidden[d:, d:] = Aw[top:, top:]
    hidden_rho = spectral_radius(hidden)
    # the paper's ω-form
    As = np.block([[A + B @ pre.K, B @ pre.K], [np.zeros((n, n)), A - pre.L @ Cm]])
    p = target.p
    n2 = 2 * n
    IN, I2 = np.eye(N), np.eye(n2)
    Mw = np.zeros((N * n2 + p * n2, N * n2 + p * n2))
    Mw[:N * n2, :N * n2] = np.kron(I2, target.A) - np.kron(As.T, IN)
    Mw[:N * n2, N * n2:] = np.kron(I2, target.B)
    Mw[N * n2:, :N * n2] = np.kron(I2, target.C)
    bw = np.concatenate([np.zeros(N * n2), np.hstack([C, np.zeros_like(C)]).reshape(-1, order="F")])
    sol = sla.lstsq(Mw, bw)[0]
    Pi_w = sol[:N * n2].reshape((N, n2), order="F")
    Gam_w = sol[N * n2:].reshape((p, n2), order="F")
    omega_res = float(np.linalg.norm(Mw @ sol - bw))
    # transfer functions at random points
    rng = np.random.default_rng(seed)
    poles = np.concatenate([np.linalg.eigvals(Acl), np.linalg.eigvals(target.A)])
    dev = 0.0
    for z in _sample_points(rng, n_points, poles):
        Tcl = Ccl @ np.linalg.solve(z * np.eye(n + nx) - Acl, Bcl)
        Tt = target.C @ np.linalg.solve(z * np.eye(N) - target.A, target.B)
        dev = max(dev, float(np.max(np.abs(Tcl - Tt))))
    return {
        "tf_deviation": dev,
        "hidden_spectral_radius": hidden_rho,
        "decoupling": decoupling,
        "closed_loop": {"A": Acl, "B": Bcl, "C": Ccl, "A_s": As, "Pi_omega": Pi_w, "Gamma_omega": Gam_w,
                        "omega_residual": omega_res},
    }
