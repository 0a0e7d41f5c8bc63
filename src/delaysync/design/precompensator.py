"""Protocol 3, Step 2: one pre-compensator per agent model (paper eq. (43)).

For each agent a pre-compensator

    ξ(k+1) = A_h ξ(k) + B_h z(k) + E_h v(k),    u(k) = C_h ξ(k) + D_h v(k)

turns the agent into the target model plus a Schur-stable, autonomous residual ρ (paper eqs.
(sys_homo) and (sys-rho)):

    x^h(k+1) = Ǎ_r x^h(k) + B̌_r (v(k) + ρ(k)),    y(k) = Č_r x^h(k).

=====================  =========================================  =============================
paper / notes          meaning                                    code
=====================  =========================================  =============================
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

from .. import linalg
from ..errors import DesignError, ModelError
from ..models import (
    UNIT_TOL,
    Agent,
    _fmt_eigs,
    spectral_radius,
    uncontrollable_unstable_modes,
    unobservable_unstable_modes,
)
from .gains import dare_gain
from .target import Target

__all__ = ["Precompensator", "design_precompensator", "verify_precompensator", "max_infinite_zero_order", "MATCH_TOL"]

#: Relative residual accepted for the model-matching equations of Step 2.
MATCH_TOL = 1e-8


@dataclass(frozen=True, eq=False)
class Precompensator:
    """Pre-compensator for one agent (paper eq. (43)), ξ = (x_m, x_z, x̂).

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
        best = max(best, linalg.max_infinite_zero_order(ag.A, ag.B, ag.C))
    return best


def _model_matching(A, B, C, Z, Ac, Bc, Cc):
    """Minimum-norm least-squares solution of AΠ + BΓ = ΠǍ + ZG, CΠ = Č, BΔ = ΠB̌ + ZH_z (Step 2)."""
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
    M[:rows1, off[0] : off[1]] = np.kron(IN, A) - np.kron(Ac.T, In)
    M[:rows1, off[1] : off[2]] = np.kron(IN, B)
    M[:rows1, off[2] : off[3]] = -np.kron(IN, Z)
    # C Π = Č
    M[rows1 : rows1 + rows2, off[0] : off[1]] = np.kron(IN, C)
    b[rows1 : rows1 + rows2] = Cc.reshape(-1, order="F")
    # B Δ − Π B̌ − Z Hz = 0
    r3 = rows1 + rows2
    M[r3:, off[0] : off[1]] = -np.kron(Bc.T, In)
    M[r3:, off[3] : off[4]] = np.kron(Ip, B)
    M[r3:, off[4] : off[5]] = -np.kron(Ip, Z)
    x = sla.lstsq(M, b, cond=1e-12)[0]
    rel = float(np.linalg.norm(M @ x - b) / max(np.linalg.norm(b), 1e-300))

    def part(i, shape):
        return x[off[i] : off[i + 1]].reshape(shape, order="F")

    return part(0, (n, N)), part(1, (m, N)), part(2, (d, N)), part(3, (m, p)), part(4, (d, p)), rel


def _check_requirements(agent: Agent, A, B, C, Cm, target: Target, tol: float):
    """Assumption 2.1 and requirements R1–R5 of Step 2, each failure naming the agent; (orders, zeros)."""
    nm = agent.name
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
    izs = linalg.infinite_zero_structure(A, B, C, tol=tol)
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
    zeros = linalg.invariant_zeros(A, B, C, tol=tol)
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
    return izs, zeros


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
        :func:`delaysync.linalg.design_tolerance` of (A, B, C).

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
    tol = linalg.design_tolerance(A, B, C) if tol is None else float(tol)
    izs, zeros = _check_requirements(agent, A, B, C, Cm, target, tol)
    try:
        Z, F, Theta = linalg.stabilizing_friend(A, B, C, tol=tol)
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
    # the same unit-weight DARE as Protocols 1–2, in this construction's sign: A + B K_i Schur
    K = -dare_gain(A, B, what=f"{nm}.K")
    L = dare_gain(A.T, Cm.T, what=f"{nm}.L").T
    n, N, d = A.shape[0], target.n, Z.shape[1]
    Ch = np.hstack([Gam - K @ Pi, Theta - K @ Z, K])
    Ah = np.zeros((N + d + n, N + d + n))
    Ah[:N, :N] = target.A
    Ah[N : N + d, :N] = G
    Ah[N : N + d, N : N + d] = F
    Ah[N + d :, N + d :] = A - L @ Cm
    Ah[N + d :, :] += B @ Ch
    Bh = np.vstack([np.zeros((N + d, Cm.shape[0])), L])
    Eh = np.vstack([target.B, Hz, B @ Delta])
    mats = dict(
        A_h=Ah,
        B_h=Bh,
        C_h=Ch,
        D_h=Delta,
        E_h=Eh,
        K=K,
        L=L,
        Pi=Pi,
        Gamma=Gam,
        Z=Z,
        F=F,
        Theta=Theta,
        G=G,
        Delta=Delta.copy(),
        Hz=Hz,
    )
    for M in mats.values():
        M.setflags(write=False)
    zeros.setflags(write=False)
    return Precompensator(**mats, orders=izs.orders, zeros=zeros)


# ----------------------------------------------------------------------------------------------
# verification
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


def _omega_form(A, B, C, Cm, target: Target, pre: Precompensator):
    """The paper's ω-form (eq. (45)): A_s and (Π_ω, Γ_ω) with ǍΠ_ω + B̌Γ_ω = Π_ωA_s, ČΠ_ω = [C 0]."""
    n, N = A.shape[0], target.n
    As = np.block([[A + B @ pre.K, B @ pre.K], [np.zeros((n, n)), A - pre.L @ Cm]])
    p = target.p
    n2 = 2 * n
    IN, I2 = np.eye(N), np.eye(n2)
    Mw = np.zeros((N * n2 + p * n2, N * n2 + p * n2))
    Mw[: N * n2, : N * n2] = np.kron(I2, target.A) - np.kron(As.T, IN)
    Mw[: N * n2, N * n2 :] = np.kron(I2, target.B)
    Mw[N * n2 :, : N * n2] = np.kron(I2, target.C)
    bw = np.concatenate([np.zeros(N * n2), np.hstack([C, np.zeros_like(C)]).reshape(-1, order="F")])
    sol = sla.lstsq(Mw, bw)[0]
    Pi_w = sol[: N * n2].reshape((N, n2), order="F")
    Gam_w = sol[N * n2 :].reshape((p, n2), order="F")
    omega_res = float(np.linalg.norm(Mw @ sol - bw))
    return As, Pi_w, Gam_w, omega_res


def _tf_deviation(Acl, Bcl, Ccl, target: Target, n_points: int, seed: int) -> float:
    """max |T(z) − Č(zI − Ǎ)⁻¹B̌| over random points z away from the poles."""
    rng = np.random.default_rng(seed)
    poles = np.concatenate([np.linalg.eigvals(Acl), np.linalg.eigvals(target.A)])
    dev = 0.0
    for z in _sample_points(rng, n_points, poles):
        Tcl = Ccl @ np.linalg.solve(z * np.eye(Acl.shape[0]) - Acl, Bcl)
        Tt = target.C @ np.linalg.solve(z * np.eye(target.n) - target.A, target.B)
        dev = max(dev, float(np.max(np.abs(Tcl - Tt))))
    return dev


def verify_precompensator(agent: Agent, target: Target, pre: Precompensator, n_points: int = 20, seed: int = 0) -> dict:
    """Check the compensated agent numerically: it must behave as the target model (paper eq. (44)).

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
    T[:N, n : n + N] = np.eye(N)
    T[N : N + d, n + N : n + N + d] = np.eye(d)
    T[N + d : N + d + n, :n] = I_n
    T[N + d : N + d + n, n : n + N] = -pre.Pi
    T[N + d : N + d + n, n + N : n + N + d] = -pre.Z
    T[N + d + n :, :n] = -I_n
    T[N + d + n :, n + N + d :] = I_n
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
    As, Pi_w, Gam_w, omega_res = _omega_form(A, B, C, Cm, target, pre)
    dev = _tf_deviation(Acl, Bcl, Ccl, target, n_points, seed)
    return {
        "tf_deviation": dev,
        "hidden_spectral_radius": hidden_rho,
        "decoupling": decoupling,
        "closed_loop": {
            "A": Acl,
            "B": Bcl,
            "C": Ccl,
            "A_s": As,
            "Pi_omega": Pi_w,
            "Gamma_omega": Gam_w,
            "omega_residual": omega_res,
        },
    }
