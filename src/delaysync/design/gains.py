"""The gains K and H: given (and checked), by pole placement, or by the DARE.

K makes A − BK Schur and H makes A − HC Schur (the paper's Theorems 1–3 need nothing else of
them). The one Riccati route is :func:`dare_gain` (Q = I, R = I by default), used by
Protocols 1–3 and by Protocol 3's pre-compensators.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .._validate import as_matrix
from ..errors import DesignError
from ..models import spectral_radius

__all__ = [
    "SCHUR_MARGIN",
    "dare_gain",
    "observer_gain",
    "place_gain",
    "check_schur",
    "gain_K",
    "gain_H",
    "gains_method",
]

SCHUR_MARGIN = 1.0 - 1e-9


def dare_gain(A, B, Q=None, R=None, what: str = "protocol.K") -> np.ndarray:
    """K = (R + BᵀPB)⁻¹BᵀPA from the DARE AᵀPA − P − AᵀPB(R + BᵀPB)⁻¹BᵀPA + Q = 0, so A − BK is Schur.

    Q = I and R = I by default; a given Q or R is checked (named after ``what``: Q, R for K; Q_H, R_H for H). A DARE
    without a stabilising solution raises :class:`DesignError` naming ``what``.
    """
    n, m = B.shape
    field, gain = what.rsplit(".", 1) if "." in what else ("protocol", what)
    qn, rn = ("Q", "R") if gain == "K" else (f"Q_{gain}", f"R_{gain}")
    Q = np.eye(n) if Q is None else as_matrix(Q, f"{field}.{qn}", rows=n, cols=n, error=DesignError)
    R = np.eye(m) if R is None else as_matrix(R, f"{field}.{rn}", rows=m, cols=m, error=DesignError)
    try:
        P = _solve_dare(A, B, Q, R)
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"{what}: the Riccati equation has no stabilising solution ({exc})") from None
    if not np.all(np.isfinite(K)):
        raise DesignError(f"{what}: the Riccati equation has no finite solution (badly scaled model)")
    return K


def _solve_dare(A, B, Q, R) -> np.ndarray:
    """scipy's DARE solver; without its balancing when that breaks down (entries near the underflow
    limit, such as 1e-300, give non-finite balancing scales and a cast warning)."""
    try:
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            return sla.solve_discrete_are(A, B, Q, R)
    except FloatingPointError:
        with np.errstate(all="ignore"):
            return sla.solve_discrete_are(A, B, Q, R, balanced=False)


def observer_gain(A, C, Q=None, R=None, what: str = "protocol.H") -> np.ndarray:
    """H with A − HC Schur: the dual DARE (:func:`dare_gain` on (Aᵀ, Cᵀ), transposed)."""
    return dare_gain(A.T, C.T, Q, R, what).T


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
    return _gain(
        "K",
        K,
        (B.shape[1], A.shape[0]),
        lambda K: A - B @ K,
        lambda: place_gain(A, B, poles, "K"),
        lambda: dare_gain(A, B, Q, R, "protocol.K"),
        method,
        poles,
        what,
    )


def gain_H(A, C, H, method: str, poles, Q, R, what: str = "A − HC") -> tuple[np.ndarray, str]:
    """H with ``what`` = A − HC Schur (the dual of :func:`gain_K`); and how it was obtained."""
    return _gain(
        "H",
        H,
        (A.shape[0], C.shape[0]),
        lambda H: A - H @ C,
        lambda: place_gain(A.T, C.T, poles, "H").T,
        lambda: observer_gain(A, C, Q, R, "protocol.H"),
        method,
        poles,
        what,
    )


def _gain(name: str, given, shape, closed_loop, place, dare, method: str, poles, what: str):
    """The rule of :func:`gain_K` and :func:`gain_H`: a given gain (``shape``) is checked to make
    ``closed_loop(gain)`` Schur; else ``place()`` (which needs poles) or ``dare()`` computes it."""
    if given is not None:
        G = as_matrix(given, f"protocol.{name}", rows=shape[0], cols=shape[1], error=DesignError)
        check_schur(closed_loop(G), f"{what} with the given protocol.{name}")
        return G, "given"
    if method == "place":
        if poles is None:
            raise DesignError(f"protocol.poles_{name}: pole placement needs poles for {what}")
        return place(), "place"
    if method != "dare":
        raise DesignError(f"protocol.method: unknown method {method!r}; choose 'dare' or 'place'")
    return dare(), "dare"


def gains_method(how_K: str, how_H: str) -> str:
    """One word when both gains came the same way, else e.g. "K given, H dare"."""
    return how_K if how_K == how_H else f"K {how_K}, H {how_H}"
