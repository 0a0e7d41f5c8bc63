"""Protocol design from the agent model(s) alone — the "scale-free" part.

Nothing in this module accepts a graph, a number of agents or a delay: a protocol designed here
works unchanged for every directed spanning tree and all delays (the paper's Theorems 1–3).

Every protocol is returned in the generic form of SPEC §3::

    x_c(k+1) = A_c x_c(k) + B_1 ζ̄(k) + B_2 ζ̂(k) + B_z z(k)
    u(k)     = F_c x_c(k)
    ξ(k)     = H_c x_c(k)

=================  ==================================  ======================
paper              meaning                             code
=================  ==================================  ======================
ζ̄_i                output-channel information          ``zeta_bar``
ζ̂_i                protocol-channel information        ``zeta_hat``
χ_i, x̂_i           protocol states                     blocks of ``x_c``
ξ_i = χ_i          variable shared with children       ``H_c x_c``
K, H               gains (A − BK, A − HC Schur)        ``Protocol.K``, ``Protocol.H``
=================  ==================================  ======================
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from .errors import DesignError
from .models import Agent, as_matrix, spectral_radius

SCHUR_MARGIN = 1.0 - 1e-9


@dataclass(frozen=True)
class GenericController:
    """A linear protocol in the generic form (A_c, B_1, B_2, B_z, F_c, H_c) of SPEC §3."""

    Ac: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    Bz: np.ndarray
    Fc: np.ndarray
    Hc: np.ndarray

    @property
    def nc(self) -> int:
        """Controller state dimension n_c."""
        return self.Ac.shape[0]

    @property
    def n_shared(self) -> int:
        """Dimension of the shared variable ξ."""
        return self.Hc.shape[0]

    def to_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in ("Ac", "B1", "B2", "Bz", "Fc", "Hc")}

    def agent_loop(self, agent: Agent) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, N, O) of one agent closed with this controller, on W = (x, x_c).

        W⁺ = M W + N (ζ̄, ζ̂) and (y, ξ) = O W, with M = [[A, B F_c], [B_z C^m, A_c]],
        N = [[0, 0], [B_1, B_2]] and O = diag(C, H_c). Engines, the delay-free closed loop and the
        per-hop gain are all built from these blocks.
        """
        n, nc, p, nxi = agent.n, self.nc, agent.p, self.n_shared
        M = np.block([[agent.A, agent.B @ self.Fc], [self.Bz @ agent.Cm, self.Ac]])
        N = np.vstack([np.zeros((n, p + nxi)), np.hstack([self.B1, self.B2])])
        O = np.block([[agent.C, np.zeros((p, nc))], [np.zeros((nxi, n)), self.Hc]])
        return M, N, O

    def to_statespace(self, dt: float | bool = True):
        """A python-control ``StateSpace`` with inputs (ζ̄, ζ̂, z) and outputs (u, ξ).

        Requires the optional ``control`` package (``pip install delaysync[control]``).
        """
        try:
            import control
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("to_statespace needs python-control: pip install 'delaysync[control]'") from None
        Bc = np.hstack([self.B1, self.B2, self.Bz])
        Cc = np.vstack([self.Fc, self.Hc])
        return control.ss(self.Ac, Bc, Cc, np.zeros((Cc.shape[0], Bc.shape[1])), dt)


@dataclass(frozen=True)
class Protocol:
    """A designed homogeneous protocol (Protocol 1 or 2).

    Attributes
    ----------
    kind : {"full-state", "partial-state"}
    agent : Agent
        The model it was designed for.
    K, H : ndarray
        Gains; ``H`` is None for full-state coupling.
    controller : GenericController
        The same protocol in the generic form, used by the simulator.
    method : str
        ``"dare"``, ``"place"`` or ``"given"``.
    """

    kind: str
    agent: Agent
    K: np.ndarray
    H: np.ndarray | None
    controller: GenericController
    method: str = "dare"
    info: dict = field(default_factory=dict)

    @property
    def heterogeneous(self) -> bool:
        return False

    def controllers(self) -> list[tuple[Agent, GenericController]]:
        return [(self.agent, self.controller)]

    def certificate(self) -> dict:
        """Spectral radii that the theorem's conditions need (delay- and graph-free part)."""
        A, B, C = self.agent.A, self.agent.B, self.agent.C
        out = {"rho_A": spectral_radius(A), "rho_A_minus_BK": spectral_radius(A - B @ self.K)}
        if self.H is not None:
            out["rho_A_minus_HC"] = spectral_radius(A - self.H @ C)
        return out

    def to_dict(self) -> dict:
        d = {
            "kind": self.kind,
            "method": self.method,
            "gains": self.info.get("gains", {}),
            "K": self.K.tolist(),
            "H": None if self.H is None else self.H.tolist(),
            "generic": self.controller.to_dict(),
            "certificate": self.certificate(),
        }
        return d

    def to_json(self, **kw) -> str:
        return json.dumps(self.to_dict(), **kw)

    def to_statespace(self, dt: float | bool = True):
        """The protocol as a python-control StateSpace (inputs ζ̄, ζ̂, z; outputs u, ξ)."""
        return self.controller.to_statespace(dt)


# ---------------------------------------------------------------- gains
def dare_gain(A, B, Q=None, R=None) -> np.ndarray:
    """The LQR gain K = (R + BᵀPB)⁻¹BᵀPA of the DARE (Q = I, R = I by default); scipy's errors pass through."""
    n, m = B.shape
    Q = np.eye(n) if Q is None else Q
    R = np.eye(m) if R is None else R
    P = sla.solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def dlqr_gain(A, B, Q=None, R=None) -> np.ndarray:
    """K with A − BK Schur, from the discrete algebraic Riccati equation (Q = I, R = I by default)."""
    n, m = B.shape
    Q = None if Q is None else as_matrix(Q, "protocol.Q", rows=n, cols=n)
    R = None if R is None else as_matrix(R, "protocol.R", rows=m, cols=m)
    try:
        return dare_gain(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"protocol.K: the Riccati equation for (A, B) has no stabilising solution ({exc})") from None


def observer_gain(A, C, Q=None, R=None) -> np.ndarray:
    """H with A − HC Schur, from the dual Riccati equation."""
    return dlqr_gain(A.T, C.T, Q, R).T


def place_gain(A, B, poles, name: str = "K") -> np.ndarray:
    """K with eig(A − BK) = poles (scipy.signal.place_poles)."""
    from scipy.signal import place_poles

    try:
        poles = np.asarray(poles, dtype=complex).reshape(-1)
    except (TypeError, ValueError):
        raise DesignError(f"protocol.poles_{name} must be a list of numbers") from None
    if poles.size != A.shape[0]:
        raise DesignError(f"protocol.poles_{name}: need {A.shape[0]} poles, got {poles.size}")
    if np.any(np.abs(poles) >= 1):
        raise DesignError(f"protocol.poles_{name}: poles must lie strictly inside the unit circle")
    try:
        return np.real(place_poles(A, B, poles).gain_matrix)
    except ValueError as exc:
        raise DesignError(f"protocol.poles_{name}: pole placement failed ({exc})") from None


def check_schur(M: np.ndarray, what: str) -> float:
    """Raise :class:`DesignError` with the spectral radius unless M is Schur."""
    rho = spectral_radius(M)
    if not rho < SCHUR_MARGIN:
        raise DesignError(f"{what} is not Schur stable: spectral radius {rho:.6g} ≥ 1")
    return rho


def gain_K(A, B, K, method: str, poles, Q, R, what: str = "A − BK") -> tuple[np.ndarray, str]:
    """K with ``what`` = A − BK Schur: checked if given, else by pole placement or DARE; and how."""
    if K is not None:
        K = as_matrix(K, "protocol.K", rows=B.shape[1], cols=A.shape[0])
        check_schur(A - B @ K, f"{what} with the given protocol.K")
        return K, "given"
    if method == "place":
        if poles is None:
            raise DesignError(f"protocol.poles_K: pole placement needs poles for {what}")
        return place_gain(A, B, poles, "K"), "place"
    if method != "dare":
        raise DesignError(f"protocol.method: unknown method {method!r}; choose 'dare' or 'place'")
    return dlqr_gain(A, B, Q, R), "dare"


def gain_H(A, C, H, method: str, poles, Q, R, what: str = "A − HC") -> tuple[np.ndarray, str]:
    """H with ``what`` = A − HC Schur (the dual of :func:`gain_K`); and how it was obtained."""
    if H is not None:
        H = as_matrix(H, "protocol.H", rows=A.shape[0], cols=C.shape[0])
        check_schur(A - H @ C, f"{what} with the given protocol.H")
        return H, "given"
    if method == "place":
        if poles is None:
            raise DesignError(f"protocol.poles_H: pole placement needs poles for {what}")
        return place_gain(A.T, C.T, poles, "H").T, "place"
    if method != "dare":
        raise DesignError(f"protocol.method: unknown method {method!r}; choose 'dare' or 'place'")
    return observer_gain(A, C, Q, R), "dare"


def gains_method(how_K: str, how_H: str) -> str:
    """One word when both gains came the same way, else e.g. "K given, H dare"."""
    return how_K if how_K == how_H else f"K {how_K}, H {how_H}"


# ------------------------------------------------------------- protocols
def full_state_controller(A, B, K) -> GenericController:
    """Protocol 1 in generic form: χ⁺ = (A − BK)χ + Aζ̄ − Aζ̂, u = −Kχ, ξ = χ."""
    n = A.shape[0]
    return GenericController(
        Ac=A - B @ K, B1=A.copy(), B2=-A, Bz=np.zeros((n, n)), Fc=-K, Hc=np.eye(n)
    )


def partial_state_controller(A, B, C, K, H) -> GenericController:
    """Protocol 2 in generic form, x_c = (x̂, χ).

    x̂⁺ = (A − HC)x̂ − BKζ̂ + Hζ̄;  χ⁺ = Ax̂ + (A − BK)χ − Aζ̂;  u = −Kχ;  ξ = χ.
    """
    n = A.shape[0]
    Z = np.zeros((n, n))
    Ac = np.block([[A - H @ C, Z], [A, A - B @ K]])
    B1 = np.vstack([H, np.zeros((n, C.shape[0]))])
    B2 = np.vstack([-B @ K, -A])
    Fc = np.hstack([np.zeros((K.shape[0], n)), -K])
    Hc = np.hstack([Z, np.eye(n)])
    return GenericController(Ac=Ac, B1=B1, B2=B2, Bz=np.zeros((2 * n, n)), Fc=Fc, Hc=Hc)


def design(agent: Agent, kind: str = "auto", *, K=None, H=None, method: str = "dare", poles_K=None,
           poles_H=None, Q=None, R=None, Q_H=None, R_H=None) -> Protocol:
    """Design Protocol 1 or 2 for identical agents (A, B, C) — from the agent model only.

    Parameters
    ----------
    agent : Agent
        The agent model; Assumption 1 is checked.
    kind : {"auto", "full-state", "partial-state"}
        ``"auto"`` picks full-state coupling (Protocol 1) when C = I, else Protocol 2.
    K, H : array_like, optional
        User-given gains, accepted after checking that A − BK and A − HC are Schur.
    method : {"dare", "place"}
        How missing gains are computed: Riccati (Q = I, R = I by default) or pole placement.
    poles_K, poles_H : array_like, optional
        Desired eigenvalues of A − BK and A − HC for ``method="place"``.
    Q, R, Q_H, R_H : array_like, optional
        Riccati weights for K and for H.

    Returns
    -------
    Protocol
        With its generic form in ``Protocol.controller``.

    Notes
    -----
    The signature admits no network, N or delay on purpose: that is what makes the protocol
    scale-free.
    """
    if not isinstance(agent, Agent):
        raise TypeError("design() takes an Agent (the model alone); networks are not part of a design")
    agent.check_homogeneous()
    if kind == "auto":
        kind = "full-state" if agent.full_state else "partial-state"
    if kind == "full-state":
        if not agent.full_state:
            raise DesignError("protocol.kind: full-state coupling needs C = I (use 'partial-state')")
        if H is not None or poles_H is not None or Q_H is not None or R_H is not None:
            raise DesignError("protocol.H: full-state coupling (Protocol 1) has no observer; remove H")
        Kg, how = gain_K(agent.A, agent.B, K, method, poles_K, Q, R)
        ctrl = full_state_controller(agent.A, agent.B, Kg)
        return Protocol("full-state", agent, Kg, None, ctrl, how, info={"gains": {"K": how}})
    if kind == "partial-state":
        Kg, how = gain_K(agent.A, agent.B, K, method, poles_K, Q, R)
        Hg, how_H = gain_H(agent.A, agent.C, H, method, poles_H, Q_H, R_H)
        ctrl = partial_state_controller(agent.A, agent.B, agent.C, Kg, Hg)
        return Protocol("partial-state", agent, Kg, Hg, ctrl, gains_method(how, how_H),
                        info={"gains": {"K": how, "H": how_H}})
    raise DesignError(f"protocol.kind: unknown kind {kind!r}; choose 'auto', 'full-state' or 'partial-state'")
