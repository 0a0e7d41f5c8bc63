"""The per-hop amplification of the error cascade down a tree, for a designed protocol.

For agent i with parent j and coefficient c = a_ij/(2 + a_ij) (c_i = 1 − d̄_ii of D̄, the paper's
eq. (9)), in deviation from the synchronized motion, the agent closed with its protocol in the
generic form is (see :func:`delaysync.closedloop.local_loop`, W_i = (x_i, x_c,i))::

    W_i(k+1) = M_c W_i(k) − c N [ y_j(k − κ_ij) ; ξ_j(k − κ̂_ij) ],     (y_i, ξ_i) = O W_i,

with M_c = M + c N O. The child passes on (y_i, ξ_i), so one hop is the square transfer matrix
G_c(z) D(z) with G_c(z) = −c O (zI − M_c)⁻¹ N and D(z) = diag(z^{−κ} I_p, z^{−κ̂} I_ξ).
The hop's frequency response, H∞ norm and growth rates are computed in
:mod:`delaysync.analysis.string_stability` (their one home); this module keeps the sweep's
:class:`Amplification` summary over a set of weights.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np

from .._docstrings import shared_sections
from ..closedloop import local_loop
from .string_stability import HOP_SECTIONS, hop_hinf, hop_response, spectral_growth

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

    See Also
    --------
    hop_amplification : computes it.

    Examples
    --------
    >>> import delaysync as ds
    >>> amp = ds.hop_amplification(ds.load_scenario("paper-ex1-case1").design())
    >>> type(amp).__name__, amp.hinf > 1
    ('Amplification', True)
    """

    hinf: float
    hinf_c: float | None
    hinf_omega: float | None
    growth_rate: float
    growth_rate_equal_delays: float
    c_range: tuple[float, float]

    def to_dict(self) -> dict:
        """The numbers under the JSON keys of ``sweep --json``'s ``hop_amplification``.

        Returns
        -------
        dict
            The fields by name, ``c_range`` as a list.
        """
        d = asdict(self)
        d["c_range"] = list(self.c_range)
        return d


@shared_sections(HOP_SECTIONS)
def hop_system(agent, controller, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One hop as a state-space system: the agent and its protocol driven by its parent's (y, ξ).

    Parameters
    ----------
    {HOP_PARAMETERS}

    Returns
    -------
    M_c, N_in, O : ndarray
        W⁺ = M_c W + N_in (y, ξ)_parent, (y, ξ) = O W, with (M_c, N, O) from
        :func:`delaysync.local_loop` and N_in = −c N.
    """
    M_c, N, O = local_loop(agent, controller, c)
    return M_c, -c * N, O


def freq_response(M: np.ndarray, Nin: np.ndarray, Cout: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The frequency response Cout (e^{jω} I − M)⁻¹ Nin on a grid.

    Parameters
    ----------
    M, Nin, Cout : ndarray
        A discrete-time system (no feedthrough).
    w : ndarray
        Frequencies ω in rad/sample.

    Returns
    -------
    ndarray, shape (len(w), outputs, inputs)
    """
    Z = np.exp(1j * w)[:, None, None] * np.eye(M.shape[0]) - M
    from ..linalg import resolvent_solve

    return Cout @ resolvent_solve(Z, np.broadcast_to(Nin, (w.size,) + Nin.shape))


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

    Returns
    -------
    Amplification
        The H∞ norm of one hop and the growth rates, maximised over the protocol's models and
        the c of ``weights``.

    Notes
    -----
    A hop is G_c(z) D(z), the child's transfer matrix from its parent's (y, ξ) to its own, with
    the delays D(z) = diag(z^{−κ} I, z^{−κ̂} I). The error cascade is stable for any delays
    (the certificate); this is the size of its transients, which grow like γ^depth. With
    κ = κ̂ on a link the two channels arrive together and the growth nearly disappears.

    Examples
    --------
    The paper's Example 1 with its gains and unit weights (c = 1/3): unequal delays may grow the
    transient 2.56 times per hop, equal ones hardly at all.

    >>> import delaysync as ds
    >>> from delaysync.examples import EX1_H, EX1_K, example1_agent
    >>> protocol = ds.design(example1_agent(), K=EX1_K, H=EX1_H)
    >>> amp = ds.hop_amplification(protocol, weights=[1.0])
    >>> round(amp.growth_rate, 2), round(amp.growth_rate_equal_delays, 2)
    (2.56, 1.0)
    >>> round(amp.hinf, 2)  # sup over ω of σ_max(G_c(e^{jω}))
    12.95
    """
    cs = sorted({float(a) / (2.0 + float(a)) for a in weights})
    hinf, hinf_c, hinf_om, rate, equal = 0.0, None, None, 0.0, 0.0
    wg = np.linspace(0.0, np.pi, max(64, n_freq // 4))
    for agent, ctrl in protocol.controllers():
        for c in cs:
            val, om = hop_hinf(agent, ctrl, c, n_freq)
            if val > hinf:
                hinf, hinf_c, hinf_om = val, c, om
            r, e = spectral_growth(hop_response(agent, ctrl, c, wg), agent.C.shape[0], n_phase)
            rate, equal = max(rate, r), max(equal, e)
    return Amplification(hinf, hinf_c, hinf_om, rate, equal, (cs[0], cs[-1]))
