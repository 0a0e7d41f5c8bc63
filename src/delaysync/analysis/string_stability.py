"""String stability of the error cascade that a tree is: the hop gain, its growth and the error floor.

One hop
-------
For agent i with parent j and coefficient c = a_ij/(2 + a_ij) (c_i = 1 − d̄_ii of D̄, the paper's
eq. (9)), in deviation from the synchronized motion, the agent closed with its protocol in the
generic form (13) is (:func:`delaysync.closedloop.local_loop`, W_i = (x_i, x_c,i))::

    W_i(k+1) = M_c W_i(k) − c N [ y_j(k − κ_ij) ; ξ_j(k − κ̂_ij) ] + (disturbance),   (y_i, ξ_i) = O W_i,

with M_c = M + c N O. The child passes on (y_i, ξ_i), so one hop is the square transfer matrix
G_c(z) D(z), G_c(z) = −c O (zI − M_c)⁻¹ N, D(z) = diag(z^{−κ} I_p, z^{−κ̂} I_ξ). This module is
the one home of the hop's frequency response (:func:`hop_response`); :mod:`.cascade` and
:mod:`.amplification` use it.

The three numbers of :class:`StringStability`
----------------------------------------------
* ``hop_gain`` = sup over ω and c of σ_max(G_c(e^{jω})): on the unit circle D is unitary, so this
  is the ℓ2 gain of one hop for *every* pair of delays (unequal ones included).
* ``hop_gain_aligned`` = sup over ω and c of ρ(G_c(e^{jω})): with aligned channels (κ = κ̂, or
  ``[links] align``) D(z) = z^{−κ} I is scalar and commutes with G_c, so d hops are
  z^{−Σκ} G_c^d and ‖G_c^d‖∞^{1/d} → sup_ω ρ(G_c(e^{jω})) (Gelfand): the per-hop growth of a long
  aligned chain.
* ``growth_per_hop`` = sup over ω, c and a relative phase φ of ρ(G_c(e^{jω}) diag(I, e^{jφ} I)):
  the per-hop growth of a long chain whose links share unequal delays (φ = ω(κ̂ − κ)); it lies
  between the two gains above.

``string_stable`` is ``hop_gain ≤ 1 + 1e-6``: then no error, injected anywhere, is amplified on
its way down, whatever the depth and the delays.

The error floor on non-ideal links (:func:`predicted_error_floor`)
------------------------------------------------------------------
A link with jitter in [lo, hi] and loss p delivers s(k − κ − m(k)) instead of s(k − κ), with an
extra age m(k) ∈ [lo, hi + ℓ] (ℓ: the loss bursts, below). Write the parent's signal s as its
synchronized part s* (y_r(k − κ_jr), ξ = 0) plus its deviation s̃; the received signal is the
nominal s(k − κ) plus a disturbance

    w(k) = [s*(k − κ − m) − s*(k − κ)] + [s̃(k − κ − m) − s̃(k − κ)].

The first term is the reference's own lag mismatch, of size at most
W = max_{m ∈ [lo, hi+ℓ]} sup_k ‖y_r(k − m) − y_r(k)‖ (computed from the exosystem's trajectory);
it is injected at *every* hop. The second is the parent's deviation seen through the
time-varying part of the channel. A hop passes what it receives through G_c, and a chain of
hops whose two channels do not carry one common, constant delay grows at most like
``growth_per_hop`` per hop (the spectral radius of G_c diag(I, e^{jφ} I), maximised over the
relative phase φ). That includes κ = κ̂ with jitter: a time-varying common delay mixes the
frequencies ω and ω + π (``jitter_pattern = [0, 1]`` is a hold at half rate), which realises
relative phases between the y and ξ components just as unequal delays do. With γ =
``growth_per_hop``, the deviation at depth d (the d hops below the root, plus the root's own
link) is at most

    E_d = W · Σ_{h=0}^{d} γ^h                      (each hop's injection, amplified by the hops below it).

Second, the agents only ever receive re-timed copies of their parents' signals, so the input
of an agent at depth d has an amplitude of at most hop_gain^d ‖y_r‖, its output hop_gain^{d+1}
‖y_r‖ and its state ``state_gain``·hop_gain^d ‖y_r‖ (``state_gain``: the map from the parent's y
to the child's state); its error is at most its own amplitude plus the reference's. The
predicted floor is the smaller of the two (the first times max ‖x_r‖/max ‖y_r‖ for state
errors). For a string-stable design (γ ≤ hop gain ≤ 1) the second caps the floor whatever the
depth; for the paper's design (γ = 2.56 on Example 1) the first grows geometrically.

Loss: a burst of b lost samples ages the held sample by b more steps; over the last quarter of a
run of T steps on E links the longest burst is about ℓ = ln(E T / 4)/ln(1/p) (at most T), and
the lag window becomes [lo, hi + ℓ].

This is a bound under a model (a linear cascade of per-hop gains in the frequency domain, a
quasi-stationary floor), not a theorem. It is loose by what the channel's averaging gives away
(a time-varying delay also smooths: ½(1 + z⁻¹) for the pattern [0, 1], gain cos(ω/2) < 1) and by
the gap between ``growth_per_hop`` and the growth the draws actually realise (a random tree's
links rarely line up in the worst relative phase); it is tight when they do.

For homogeneous protocols :func:`delaysync.analysis.floor.network_floor` (what ``run``/``check``
report) uses the model of :mod:`delaysync.analysis.floor` instead, which follows each link's own delays and coefficient
(20 random cases: 0.23–1.4 times the observed floor, against up to 324 for this bound); the bound
stays for heterogeneous protocols and as ``FloorPrediction.bound_by_depth``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .._docstrings import shared_sections
from ..closedloop import local_loop
from ..linalg import resolvent_solve, stack_sigma_max, stack_spectral_radius

__all__ = [
    "StringStability",
    "FloorPrediction",
    "hop_matrices",
    "hop_response",
    "hop_gain_curve",
    "hop_hinf",
    "spectral_growth",
    "string_stability",
    "predicted_error_floor",
    "network_c_range",
    "string_stability_cached",
    "cache_key",
    "remember",
    "depth_warning",
    "STRING_TOL",
]

#: ``string_stable`` allows the hop gain this much above 1 (round-off of a gain that touches 1).
STRING_TOL = 1e-6


def hop_matrices(agent, controller, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M_c, N, O) of one hop: W⁺ = M_c W − c N (y, ξ)_parent, (y, ξ) = O W (:func:`~delaysync.local_loop`)."""
    Mc, N, O = (np.asarray(m, dtype=float) for m in local_loop(agent, controller, c))
    return Mc, N, O


#: the numpydoc parameters of every function of one hop (``{HOP_PARAMETERS}`` in its docstring)
HOP_SECTIONS = {
    "HOP_PARAMETERS": """agent : Agent
controller : GenericController
c : float
    The child's coefficient c_i = 1 − d̄_ii (D̄ of the paper's eq. (9)).""",
}


@shared_sections(HOP_SECTIONS)
def hop_response(agent, controller, c: float, w) -> np.ndarray:
    """c O (e^{jω} I − M_c)⁻¹ N on the frequencies ``w``: the hop G_c(e^{jω}) up to its sign.

    Parameters
    ----------
    {HOP_PARAMETERS}
    w : array_like
        Frequencies ω in rad/sample.

    Returns
    -------
    ndarray, shape (len(w), p + n_ξ, p + n_ξ)
        The hop is −(this); singular values and spectral radii do not see the sign.
    """
    Mc, N, O = hop_matrices(agent, controller, c)
    w = np.asarray(w, dtype=float).reshape(-1)
    n = Mc.shape[0]
    z = np.exp(1j * w)
    if n > SCHUR_MIN:
        return _hop_response_schur(Mc, N, O, c, z)
    R = resolvent_solve(z[:, None, None] * np.eye(n)[None] - Mc[None], np.broadcast_to(N, (w.size,) + N.shape))
    return c * np.einsum("ij,kjl->kil", O, R)


#: Above this loop size :func:`hop_response` goes through one Schur form (O(n³ + points · n² · r))
#: instead of a dense solve per frequency (O(points · n³): minutes for a 300-state controller).
SCHUR_MIN = 64


def _hop_response_schur(Mc, N, O, c: float, z: np.ndarray) -> np.ndarray:
    """c O (zI − Mc)⁻¹ N from Mc = U T Uᴴ: one triangular solve per frequency (backward stable)."""
    import scipy.linalg as sla

    T, U = sla.schur(Mc, output="complex")
    Nt, Ot = U.conj().T @ N, O @ U
    work, d, diag = -T, np.diag_indices(T.shape[0]), np.diag(T).copy()
    out = np.empty((z.size, O.shape[0], N.shape[1]), complex)
    for k, zk in enumerate(z):
        work[d] = zk - diag  # zI − T without forming it anew (O(n) per frequency)
        out[k] = c * (Ot @ sla.solve_triangular(work, Nt, check_finite=False))
    return out


def hop_gain_curve(agent, controller, c: float, w) -> np.ndarray:
    """σ_max(G_c(e^{jω})) on the frequencies ``w`` (the hop's gain over frequency, any delays)."""
    return stack_sigma_max(hop_response(agent, controller, c, w))


def hop_hinf(agent, controller, c: float, points: int = 1024, refine: bool = True) -> tuple[float, float]:
    """(sup_ω σ_max(G_c(e^{jω})), the ω attaining it): grid on [0, π], then a bounded scalar search.

    Parameters
    ----------
    points : int
        Grid points on [0, π] (real matrices: the gain at −ω equals the gain at ω).
    refine : bool
        Refine the grid maximum with scipy's bounded search between its neighbours.
    """
    w = np.linspace(0.0, np.pi, points)
    sv = hop_gain_curve(agent, controller, c, w)
    k = int(np.argmax(sv))
    val, om = float(sv[k]), float(w[k])
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    if refine and hi > lo:
        from scipy.optimize import minimize_scalar

        r = minimize_scalar(lambda x: -hop_gain_curve(agent, controller, c, [x])[0], bounds=(lo, hi), method="bounded")
        if -r.fun > val:
            val, om = float(-r.fun), float(r.x)
    return val, om


def spectral_growth(G: np.ndarray, p: int, n_phase: int = 24) -> tuple[float, float]:
    """(max over ω and φ, max over ω at φ = 0) of ρ(G(e^{jω}) diag(I_p, e^{jφ} I)).

    Parameters
    ----------
    G : ndarray, shape (len(w), p + n_ξ, p + n_ξ)
        A hop's response (:func:`hop_response`).
    p : int
        Outputs y (the rest of the channels is ξ).
    n_phase : int
        Relative phases φ tried in [0, 2π).
    """
    rate, equal = 0.0, 0.0
    if not np.all(np.isfinite(G)):  # a pole on the unit circle: the hop's growth is unbounded
        return float("inf"), float("inf")
    for ph in np.linspace(0.0, 2 * np.pi, n_phase, endpoint=False):
        dvec = np.ones(G.shape[-1], complex)
        dvec[p:] = np.exp(1j * ph)
        rho = float(np.abs(np.linalg.eigvals(G * dvec)).max())
        rate = max(rate, rho)
        if ph == 0.0:
            equal = max(equal, rho)
    return rate, equal


def _aligned_peak(agent, ctrl, c: float, n_freq: int) -> float:
    """sup_ω ρ(G_c(e^{jω})): the grid maximum, zoomed on three times between its neighbours."""
    w = np.linspace(0.0, np.pi, n_freq)
    r = stack_spectral_radius(hop_response(agent, ctrl, c, w))
    k = int(np.argmax(r))
    val, lo, hi = float(r[k]), w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    for _ in range(3):
        ww = np.linspace(lo, hi, 17)
        rz = stack_spectral_radius(hop_response(agent, ctrl, c, ww))
        j = int(np.argmax(rz))
        val = max(val, float(rz[j]))
        lo, hi = ww[max(j - 1, 0)], ww[min(j + 1, ww.size - 1)]
    return val


@dataclass(frozen=True)
class StringStability:
    """The string-stability numbers of a protocol over a range of coefficients c.

    Attributes
    ----------
    hop_gain : float
        sup over ω and c of σ_max(G_c(e^{jω})): the ℓ2 gain of one hop for any delays.
    hop_gain_aligned : float
        sup over ω and c of ρ(G_c(e^{jω})): the per-hop growth of a long chain of aligned links
        (κ = κ̂).
    growth_per_hop : float
        sup over ω, c and φ of ρ(G_c(e^{jω}) diag(I, e^{jφ} I)): the per-hop growth of a long chain
        with unequal delays.
    string_stable : bool
        ``hop_gain ≤ 1 + 1e-6``.
    c_at_max, omega_at_max : float
        Where ``hop_gain`` is attained.
    c_range : tuple of float
        The coefficients considered (smallest, largest).
    state_gain : float
        sup over ω and c of σ_max of the map from the parent's y to the child's *state* x
        (the agent block of (zI − M_c)⁻¹ c N): bounds an agent's state amplitude by its input's.
    """

    hop_gain: float
    hop_gain_aligned: float
    growth_per_hop: float
    string_stable: bool
    c_at_max: float
    omega_at_max: float
    c_range: tuple[float, float]
    state_gain: float = float("nan")

    def to_dict(self) -> dict:
        """The four keys of ``check --json``'s ``string_stability`` (the rest with ``full=True``)."""
        return {k: getattr(self, k) for k in ("hop_gain", "hop_gain_aligned", "growth_per_hop", "string_stable")}

    def to_full_dict(self) -> dict:
        d = asdict(self)
        d["c_range"] = list(self.c_range)
        return d


def _pairs(protocol) -> list:
    return list(protocol.controllers()) if hasattr(protocol, "controllers") else list(protocol)


def _c_samples(c_min: float, c_max: float, n: int) -> np.ndarray:
    if c_max - c_min <= 1e-12:
        return np.array([c_min])
    return np.unique(np.concatenate([np.linspace(c_min, c_max, n), [c_min, c_max]]))


def string_stability(
    protocol, c_min: float = 1 / 3, c_max: float = 1 / 3, *, n_c: int = 5, n_freq: int = 1024, n_phase: int = 24
) -> StringStability:
    """The hop gain (unequal and aligned delays), the growth per hop and the string-stability verdict.

    Parameters
    ----------
    protocol : designed protocol or list of (Agent, GenericController)
    c_min, c_max : float
        The range of the children's coefficients c = a/(2 + a) (the hops of a tree); the default
        is unit weights, c = 1/3 (:func:`network_c_range` gives a tree's).
    n_c : int
        Coefficients sampled in [c_min, c_max] (both ends included).
    n_freq : int
        Frequencies on [0, π]; the H∞ maximum is refined by a bounded scalar search.
    n_phase : int
        Relative phases for ``growth_per_hop``.

    Returns
    -------
    StringStability

    Examples
    --------
    The paper's Example 1 gains with unit weights: a hop may amplify 12.9 times, the aligned chain
    not at all, the unequal chain 2.56 times per hop.

    >>> import delaysync as ds
    >>> from delaysync.analysis.string_stability import string_stability
    >>> from delaysync.examples import EX1_H, EX1_K, example1_agent
    >>> s = string_stability(ds.design(example1_agent(), K=EX1_K, H=EX1_H))
    >>> round(s.hop_gain, 2), round(s.hop_gain_aligned, 3), round(s.growth_per_hop, 2), s.string_stable
    (12.95, 1.0, 2.56, False)
    """
    if not (0.0 < c_min <= c_max < 1.0 + 1e-12):
        raise ValueError(f"c range must satisfy 0 < c_min ≤ c_max ≤ 1; got [{c_min}, {c_max}]")
    wg = np.linspace(0.0, np.pi, max(64, n_freq // 4))
    best = (-1.0, c_min, 0.0)
    aligned = growth = state = 0.0
    pairs, cs = _pairs(protocol), _c_samples(c_min, c_max, n_c)
    for agent, ctrl, c, G in _distinct_hops(pairs, cs, wg):
        val, om = hop_hinf(agent, ctrl, c, n_freq)
        if val > best[0]:
            best = (val, c, om)
        growth = max(growth, spectral_growth(G, agent.C.shape[0], n_phase)[0])
        aligned = max(aligned, _aligned_peak(agent, ctrl, c, n_freq))
    for agent, ctrl in pairs:  # the agents' states are their own: every model counts
        state = max([state] + [_state_peak(agent, ctrl, float(c), wg) for c in cs])
    growth = max(growth, aligned)  # φ = 0 is one of the relative phases
    gain, c_at, om = best
    return StringStability(
        hop_gain=gain,
        hop_gain_aligned=aligned,
        growth_per_hop=growth,
        string_stable=bool(gain <= 1.0 + STRING_TOL),
        c_at_max=c_at,
        omega_at_max=om,
        c_range=(float(c_min), float(c_max)),
        state_gain=state,
    )


#: Two hops whose responses differ by at most this (relative to their size) on the grid are one transfer.
SAME_HOP_RTOL = 1e-10


def _distinct_hops(pairs, cs, w):
    """(agent, controller, c, G_c on ``w``) for each hop, less those whose transfer is one already seen.

    Protocol 3 gives every model the target's transfer from the parent's (y, ξ) to its own
    (``check``'s ``tf_deviation``, about 1e-14): one hop stands for all of them, a quarter of the cost
    of a 4-model run's up-front line. Two rational responses of McMillan degrees n₁, n₂ that agree
    at more than n₁ + n₂ points on the circle are equal, so the check is made on the grid only when
    it has that many points, and the y and ξ sizes must match. The numbers kept are the first hop's:
    they differ from the skipped hops' in the last bits only. (``state_gain`` is not a property of
    the transfer: it is taken over every model.)
    """
    seen: list = []  # (c, G, order) of the hops evaluated
    for agent, ctrl in pairs:
        order = agent.n + ctrl.Ac.shape[0]
        for c in cs:
            G = hop_response(agent, ctrl, float(c), w)
            if any(_same_hop(G, order, G2, o2) for c2, G2, o2 in seen if c2 == c):
                continue
            seen.append((c, G, order))
            yield agent, ctrl, float(c), G


def _same_hop(G: np.ndarray, order: int, G2: np.ndarray, order2: int) -> bool:
    if G.shape != G2.shape or order + order2 >= G.shape[0] or not np.all(np.isfinite(G)):
        return False
    scale = float(np.max(np.abs(G))) if G.size else 0.0
    return float(np.max(np.abs(G - G2), initial=0.0)) <= SAME_HOP_RTOL * scale


def _state_peak(agent, ctrl, c: float, w) -> float:
    """sup_ω σ_max of c [I_n 0] (e^{jω} I − M_c)⁻¹ N_y: the parent's y to the child's state (grid maximum)."""
    Mc, N, _ = hop_matrices(agent, ctrl, c)
    n, p = agent.n, agent.C.shape[0]
    z = np.exp(1j * np.asarray(w, dtype=float))
    R = resolvent_solve(
        z[:, None, None] * np.eye(Mc.shape[0])[None] - Mc[None], np.broadcast_to(N[:, :p], (z.size,) + N[:, :p].shape)
    )
    return float(np.max(stack_sigma_max(c * R[:, :n, :])))


# ------------------------------------------------------------------ error floor on non-ideal links
@dataclass(frozen=True)
class FloorPrediction:
    """The predicted steady-state error floor per depth (see the module notes for the bound).

    Attributes
    ----------
    by_depth : tuple of float
        Predicted floor of the state (or output) error at depth 0 (the root), 1, …, depth.
    injected : float
        W: the reference's lag mismatch injected at every hop.
    growth : float
        γ: the per-hop factor used.
    max_extra_age : int
        hi + ℓ: the largest extra age of a received sample assumed.
    reference_amplitude : float
        max ‖y_r‖ (the output reference) used for the cap.
    state_factor : float
        max ‖x_r‖ / max ‖y_r‖: from output deviations to state errors (1 for output errors).
    model : {"bound", "paths"}
        Where ``by_depth`` comes from: the bound of the module notes, or the mean-square model of
        the tree's own hops (:mod:`.floor`, homogeneous protocols).
    bound_by_depth : tuple of float or None
        With ``model = "paths"``: the bound per depth, kept for comparison.
    """

    by_depth: tuple
    injected: float
    growth: float
    max_extra_age: int
    reference_amplitude: float
    state_factor: float
    model: str = "bound"
    bound_by_depth: tuple | None = None

    @property
    def deepest(self) -> float:
        return float(self.by_depth[-1])

    def to_dict(self) -> dict:
        d = asdict(self)
        d["by_depth"] = list(self.by_depth)
        d["bound_by_depth"] = None if self.bound_by_depth is None else list(self.bound_by_depth)
        return d


def loss_burst(loss: float, links: int, steps: int) -> int:
    """ℓ ≈ ln(links · steps / 4) / ln(1/p): the longest burst of lost samples in a run's last quarter."""
    if loss <= 0.0:
        return 0
    n = max(links * max(steps, 4) / 4.0, 1.0)
    return int(min(max(steps, 1), math.ceil(math.log(n) / math.log(1.0 / loss))))


def lag_mismatch(reference_outputs: np.ndarray, m_lo: int, m_hi: int) -> float:
    """W = max over m ∈ [m_lo, m_hi] and k of ‖y_r(k − m) − y_r(k)‖ over the last half of ``reference_outputs``."""
    y = np.asarray(reference_outputs, dtype=float)
    y = y.reshape(y.shape[0], -1)
    T = y.shape[0] - 1
    start = max(T // 2, m_hi)
    best = 0.0
    for m in range(max(m_lo, 0), m_hi + 1):
        if m == 0 or start - m < 0 or start > T:
            continue
        d = np.linalg.norm(y[start:] - y[start - m : T + 1 - m], axis=1)
        best = max(best, float(d.max(initial=0.0)))
    return best


def predicted_error_floor(
    stab: StringStability,
    depth: int,
    reference_outputs: np.ndarray,
    reference_states: np.ndarray | None = None,
    *,
    jitter: tuple[int, int] = (0, 0),
    loss: float = 0.0,
    links: int = 1,
    steps: int = 0,
) -> FloorPrediction:
    """The predicted error floor per depth on non-ideal links (the bound of the module notes).

    Parameters
    ----------
    stab : StringStability
        Of the protocol over the network's coefficient range.
    depth : int
        Links below the root on the longest path.
    reference_outputs : ndarray, shape (T + 1, p)
        y_r(k) over the run.
    reference_states : ndarray, optional
        x_r(k) over the run, for state errors (identical agents); None for output errors.
    jitter : (lo, hi)
        The links' extra delay window (of ``jitter`` or ``jitter_pattern``).
    loss : float
        The links' loss probability.
    links, steps : int
        Number of links (agents) and the run's horizon, for the longest loss burst.

    Returns
    -------
    FloorPrediction
        ``by_depth[d]`` = min(f W Σ_{h=0}^{d} γ^h, cap_d), with W the injected lag mismatch,
        γ = ``growth_per_hop``, f = max ‖x_r‖/max ‖y_r‖ (1 for output errors) and the amplitude
        cap cap_d = X + g_x g^d Y for state errors (X = max ‖x_r‖, g_x = ``state_gain``) or
        (1 + g^{d+1}) Y for output errors (g = ``hop_gain``, Y = max ‖y_r‖). Ideal links (no
        jitter, no loss) give zeros.
    """
    lo, hi = int(jitter[0]), int(jitter[1])
    ell = loss_burst(loss, links, steps)
    m_hi = hi + ell
    yo = np.asarray(reference_outputs, dtype=float)
    yo = yo.reshape(yo.shape[0], -1)
    Y = float(np.max(np.linalg.norm(yo, axis=1)))
    W = lag_mismatch(yo, lo, m_hi) if (m_hi > lo or lo > 0) else 0.0
    sf, X = 1.0, None
    if reference_states is not None and Y > 0:
        X = float(np.max(np.linalg.norm(np.asarray(reference_states, dtype=float), axis=1)))
        sf = X / Y
    g, G = float(stab.growth_per_hop), float(stab.hop_gain)
    gx = float(stab.state_gain) if np.isfinite(stab.state_gain) else sf * G
    out = []
    for d in range(int(depth) + 1):
        total = W * (d + 1) if abs(g - 1.0) <= STRING_TOL else W * (_power(g, d + 1) - 1.0) / (g - 1.0)
        # the agent's amplitude: its input is a re-timed copy of its parent's output, ≤ G^d · Y
        cap = (Y + _power(G, d + 1) * Y) if X is None else (X + gx * _power(G, d) * Y)
        cap = cap if W > 0 else 0.0
        out.append(min(sf * total, cap) if np.isfinite(total) else cap)
    return FloorPrediction(tuple(out), W, g, int(m_hi), Y, float(sf))


# ------------------------------------------------------------------ on one network
def network_c_range(tree) -> tuple[float, float]:
    """(min, max) of the children's coefficients c_i (the hops of the tree); the root's 1/2 for one agent."""
    c = np.asarray(tree.coefficients, dtype=float)
    kids = c[1:] if c.size > 1 else c
    return float(kids.min()), float(kids.max())


_CACHE: dict = {}
#: the coefficients sampled by :func:`string_stability_cached` (part of what it memoises)
CACHED_N_C = 3


def cache_key(pairs, c_min: float, c_max: float) -> tuple:
    """What :func:`string_stability_cached` knows a result by: the range and every controller's matrices."""
    return (c_min, c_max) + tuple(
        m.tobytes() + str(m.shape).encode()
        for a, k in pairs
        for m in (a.A, a.B, a.C, a.Cm, k.Ac, k.B1, k.B2, k.Bz, k.Fc, k.Hc)
    )


def remember(key: tuple, stab: StringStability) -> None:
    """Put a result found elsewhere (an on-disk memo, :mod:`delaysync.io.memo`) into the memo."""
    if len(_CACHE) > 64:
        _CACHE.clear()
    _CACHE[key] = stab


def string_stability_cached(pairs, c_min: float, c_max: float) -> StringStability:
    """:func:`string_stability` memoised by the controllers' matrices and the range (a sweep repeats them)."""
    key = cache_key(pairs, c_min, c_max)
    hit = _CACHE.get(key)
    if hit is None:
        hit = string_stability(pairs, c_min, c_max, n_c=CACHED_N_C)
        remember(key, hit)
    return hit


def _power(x: float, k: int) -> float:
    """x**k, inf past the largest float (Python's float power raises OverflowError there)."""
    try:
        return x**k
    except OverflowError:
        return math.inf


def depth_warning(stab: StringStability, depth: int, floor: float | None, amplitude: float) -> str | None:
    """The one up-front line of ``check``/``run`` when the design is not string-stable and the depth matters.

    Said when ``hop_gain`` > 1 + 1e-6 and either the predicted transient growth
    ``growth_per_hop``^depth or the predicted floor exceeds 10 × the reference amplitude.
    """
    if stab.string_stable or amplitude <= 0:
        return None
    growth = _power(stab.growth_per_hop, int(depth))  # a path of 10⁴ hops at 2.56 per hop: past any float
    if growth <= 10.0 and (floor is None or floor <= 10.0 * amplitude):
        return None
    size = f"{growth:.3g}x" if math.isfinite(growth) else "beyond 1e308x"
    what = f"transients may grow {size} from the root to depth {depth}"
    if floor is not None and floor > 10.0 * amplitude:
        what += f", predicted error floor {floor:.3g} on these links"
    return (
        f"warning: the design is not string-stable (hop gain {stab.hop_gain:.4g} > 1, growth {stab.growth_per_hop:.3g} "
        f"per hop): {what}, against a reference amplitude {amplitude:.3g} (see 'delaysync tune')"
    )
