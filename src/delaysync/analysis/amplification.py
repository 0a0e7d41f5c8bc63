"""The per-hop amplification of the error cascade down a tree, for a designed protocol.

For agent i with parent j and coefficient c = a_ij/(2 + a_ij) (c_i = 1 − d̄_ii of the paper's
eq. (5)), in deviation from the synchronized motion, the agent closed with its protocol in the
generic form is (see :func:`delaysync.closedloop.local_loop`, W_i = (x_i, x_c,i))::

    W_i(k+1) = M_c W_i(k) − c N [ y_j(k − κ_ij) ; ξ_j(k − κ̂_ij) ],     (y_i, ξ_i) = O W_i,

with M_c = M + c N O. The child passes on (y_i, ξ_i), so one hop is the square transfer matrix
G_c(z) D(z) with G_c(z) = −c O (zI − M_c)⁻¹ N and D(z) = diag(z^{−κ} I_p, z^{−κ̂} I_ξ).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np

from ..closedloop import local_loop

__all__ = ["Amplification", "freq_response", "hop_amplification", "hop_system"]


@dataclass(frozen=True)
class Amplification:
    """The per-hop amplification numbers of a protocol (max over its models and the range of c).

    Attributes
    ----------
    hinf : float
        sup_ω σ_max(G_c(e^{jω})), the H∞ norm: on the unit circle D is unitary, so this is the
        ℓ2 gain of a hop for every pair of delays; the transient at depth d is bounded by a
        constant times hinf^d.
    hinf_c, hinf_omega : float or None
        The c and ω where the H∞ norm is attained.
    growth_rate : float
        sup over ω and the relative phase φ = ω(κ̂ − κ) of ρ(G_c(e^{jω}) diag(I, e^{jφ} I)): the
        per-hop growth of a long chain whose links share their delays (hinf bounds it).
    growth_rate_equal_delays : float
        The same with κ = κ̂ on every link (φ = 0).
    c_range : tuple of float
        The smallest and largest c considered.
    """

    hinf: float
    hinf_c: float | None
    hinf_omega: float | None
    growth_rate: float
    growth_rate_equal_delays: float
    c_range: tuple[float, float]

    def to_dict(self) -> dict:
        """The numbers under the JSON keys of ``sweep --json``'s ``hop_amplification``."""
        d = asdict(self)
        d["c_range"] = list(self.c_range)
        return d


def hop_system(agent, controller, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M_c, −c N, O): one agent and its protocol driven by its parent's (y, ξ) signals."""
    M_c, N, O = local_loop(agent, controller, c)
    return M_c, -c * N, O


def freq_response(M: np.ndarray, Nin: np.ndarray, Cout: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Cout (e^{jω} I − M)⁻¹ Nin for every ω of ``w`` (shape (len(w), outputs, inputs))."""
    Z = np.exp(1j * w)[:, None, None] * np.eye(M.shape[0]) - M
    return Cout @ np.linalg.solve(Z, np.broadcast_to(Nin, (w.size,) + Nin.shape))


def _hinf(M, Nin, Cout, w: np.ndarray) -> tuple[float, float]:
    """(sup_ω σ_max, its ω): the grid maximum refined by a bounded scalar search around it."""
    from scipy.optimize import minimize_scalar

    sv = np.linalg.svd(freq_response(M, Nin, Cout, w), compute_uv=False)[:, 0]
    k = int(np.argmax(sv))
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    val, om = float(sv[k]), float(w[k])
    if hi > lo:

        def neg_gain(x):
            return -np.linalg.svd(freq_response(M, Nin, Cout, np.array([x]))[0], compute_uv=False)[0]

        r = minimize_scalar(neg_gain, bounds=(lo, hi), method="bounded")
        if -r.fun > val:
            val, om = float(-r.fun), float(r.x)
    return val, om


def _growth(G: np.ndarray, p: int, n_phase: int) -> tuple[float, float]:
    """(max over ω and φ, at φ = 0) of ρ(G(e^{jω}) diag(I_p, e^{jφ} I))."""
    rate, equal = 0.0, 0.0
    for ph in np.linspace(0.0, 2 * np.pi, n_phase, endpoint=False):
        dvec = np.ones(G.shape[-1], complex)
        dvec[p:] = np.exp(1j * ph)
        rho = float(np.abs(np.linalg.eigvals(G * dvec)).max())
        rate = max(rate, rho)
        if ph == 0.0:
            equal = max(equal, rho)
    return rate, equal


def hop_amplification(
    protocol, weights: Iterable[float] = (1.0,), n_freq: int = 1024, n_phase: int = 24
) -> Amplification:
    """The per-hop amplification of the error cascade of a designed protocol.

    Parameters
    ----------
    protocol : designed protocol
        Anything with ``controllers()`` giving (Agent, GenericController) pairs.
    weights : iterable of float
        Link weights a_ij to consider (c = a/(2 + a)).
    n_freq : int
        Grid points of ω in [0, π] (the H∞ maximum is refined by scipy's bounded search).
    n_phase : int
        Relative phases φ tried for the growth rate.
    """
    cs = sorted({float(a) / (2.0 + float(a)) for a in weights})
    hinf, hinf_c, hinf_om, rate, equal = 0.0, None, None, 0.0, 0.0
    w = np.linspace(0.0, np.pi, n_freq)
    wg = np.linspace(0.0, np.pi, max(64, n_freq // 4))
    for agent, ctrl in protocol.controllers():
        for c in cs:
            M, Nin, Cout = hop_system(agent, ctrl, c)
            val, om = _hinf(M, Nin, Cout, w)
            if val > hinf:
                hinf, hinf_c, hinf_om = val, c, om
            r, e = _growth(freq_response(M, Nin, Cout, wg), agent.C.shape[0], n_phase)
            rate, equal = max(rate, r), max(equal, e)
    return Amplification(hinf, hinf_c, hinf_om, rate, equal, (cs[0], cs[-1]))
