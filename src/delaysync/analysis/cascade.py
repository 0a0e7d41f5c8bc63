"""The exact certificate of the delayed closed loop on any tree: the union of the local loops.

Written per agent (paper eqs. (8) and (10) on a tree), with W_i = (x_i, x_c,i), the loop of agent i is

    W_i(k+1) = (M + c_i N O) W_i(k) − c_i N (y_p(i)(k − κ_i), ξ_p(i)(k − κ̂_i)),

with (M, N, O) from :func:`delaysync.closedloop.local_loop` (Protocols 1–3, eqs. (14), (28) and (47) of
the paper, in the generic form (13)). Parent-first, a delay only ever sits on the coupling to the
parent, so the delayed error dynamics are block lower-triangular: their spectrum is the union of
the local loops M(model, c_i) = M + c_i N O over the distinct (model, c_i), plus zeros from the
delay lines (the documentation's page on the certificate has the proof). This module computes

* :func:`rho_network` — ρ of the delayed error dynamics on one network, any N and any delays;
* :func:`all_networks_certificate` — ρ(M(c)) on the whole coefficient range, for every tree;
* :func:`hop_gain` — the per-hop amplification sup_|z|=1 ‖c O (zI − M(c))⁻¹ N‖₂.

Speed: for Protocols 1–3 the paper's proofs separate the loop, eig M(c) = F ∪ (1 − c)·G with F
(ρ(A − BK), ρ(A − HC), hidden modes) and G (the model's eigenvalues) independent of c. That
identity is proven per design by comparing two polynomials in (z, c) on a grid large enough to
determine them (:func:`_separation`); then ρ(M(c_i)) = max(ρ(F), (1 − c_i) ρ(G)) costs nothing
per agent. Any other controller gets one batched ``np.linalg.eigvals`` call per chunk of
distinct coefficients (about 11 µs per 9 × 9 loop).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..closedloop import coupling_coefficients, local_loop
from ..linalg import cluster_values
from ..network.tree import is_constant

__all__ = [
    "LocalLoops",
    "CascadeCertificate",
    "AllNetworksCertificate",
    "local_loops",
    "rho_network",
    "all_networks_certificate",
    "hop_gain",
    "coefficient_range",
]

#: Matrices per batched eigvals call (bounds the stack to ~ CHUNK · n² · 8 bytes).
CHUNK = 1 << 16


def _match(a: np.ndarray, b: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy one-to-one matching of two eigenvalue lists: boolean masks of the matched entries."""
    used = np.zeros(b.size, bool)
    hit = np.zeros(a.size, bool)
    for i, v in enumerate(a):
        d = np.where(used, np.inf, np.abs(b - v))
        j = int(np.argmin(d)) if d.size else -1
        if j >= 0 and d[j] <= tol:
            used[j] = hit[i] = True
    return hit, used


def _separation(M: np.ndarray, NO: np.ndarray, tol: float = 1e-8):
    """(F, G) with eig(M + cNO) = F ∪ (1 − c)·G for every c, or None.

    This is the separation of the paper's proofs (Protocols 1–3: F = eig(A − BK) ∪ eig(A − HC)
    ∪ hidden modes, G = eig of the (target) model). F and G are read off two coefficients, then
    the identity of p(z, c) = det(zI − M − cNO) and q(z, c) = Π(z − f)·Π(z − (1 − c)g) is checked
    on a grid of (z, c) large enough to determine both polynomials: both are monic of degree n in
    z, and of degree ≤ r = rank(NO) (p: NO = UVᵀ gives p = det(zI − M)·det(I − cVᵀ(zI − M)⁻¹U))
    and ≤ |G| (q) in c, so n + 1 points z times max(r, |G|) + 1 points c prove it for all (z, c),
    up to the relative tolerance ``tol``.

    Cost O((r + |G|) n³): at each c one eigenvalue problem gives p(·, c) = Π(z − λ_i) at every z
    (backward stable; at |z| = R, well outside the spectrum, the product is well-conditioned even
    for a defective λ). 0.2 took a determinant per (z, c) on an (n + 1)² grid, O(n⁵): a 300-state
    generic controller ran for minutes (issue 17).
    """
    n = M.shape[0]
    c1, c2 = 0.1234567, 0.2718281
    # each computed eigenvalue replaced by the mean of its cluster: a defective one (a triple
    # integrator's Jordan block, the double roots of a symmetric design) computes as a ring of
    # radius ~ε^{1/m} that differs between c1 and c2, while the mean is accurate to ~ε (issue 17)
    (e1, raw1), (e2, raw2) = _snapped_eigvals(M + c1 * NO, raw=True), _snapped_eigvals(M + c2 * NO, raw=True)
    scale = max(1.0, float(np.max(np.abs(e1))))
    hit1, _ = _match(e1, e2, 1e-7 * scale)
    F = e1[hit1]
    G = e1[~hit1] / (1.0 - c1)
    R = 1.5 * max(scale, float(np.max(np.abs(np.concatenate([F, G, [0.0]])))))
    z = R * np.exp(2j * np.pi * (np.arange(n + 1) + 0.25) / (n + 1))
    rank = int(np.linalg.matrix_rank(NO)) if NO.size else 0
    m = max(rank, G.size) + 1
    # any m distinct c determine the polynomials: c1 and c2 (their raw eigenvalues are at hand), then
    # Chebyshev points in (0, 1)
    known = {c1: raw1, c2: raw2}
    cs = [c1, c2, *(0.5 + 0.5 * np.cos(np.pi * (np.arange(max(m - 2, 0)) + 0.5) / max(m - 2, 1)))]
    for c in cs:
        lam = known[c] if c in known else np.linalg.eigvals(M + c * NO)
        roots = np.concatenate([F, (1.0 - c) * G])
        # p / q in log form: Π over n factors of size ~R overflows for large n or R (entries up to
        # 1e100 are allowed); a non-finite comparison is a failed proof, silently (issue 17)
        with np.errstate(all="ignore"):
            d = np.sum(np.log(z[:, None] - lam[None, :]), axis=1) - np.sum(np.log(z[:, None] - roots[None, :]), axis=1)
            if not np.all(np.abs(np.expm1(d)) <= tol):
                return None
    return F, G


def _snapped_eigvals(X: np.ndarray, raw: bool = False):
    """Eigenvalues of X, each replaced by the mean of its cluster (:func:`~delaysync.linalg.cluster_values`).

    A multiple eigenvalue computes as m values on a ring of radius ≈ (ε‖X‖)^{1/m} around it
    (6e-6 for a Jordan block of size 3), so their largest modulus is off by that much; the mean
    of the ring is accurate to ~ε‖X‖. Simple eigenvalues are returned as computed; with ``raw``
    the computed ones too, as a pair (snapped, raw).
    """
    eigs = np.linalg.eigvals(X).astype(complex)
    snapped = _snap(eigs, _scale(X))
    return (snapped, eigs) if raw else snapped


def _scale(X: np.ndarray) -> float:
    """‖X‖_F: the clusters' backward-error scale (≥ ‖X‖₂, so at worst a little more lenient; no SVD)."""
    return float(np.linalg.norm(X)) if X.size else 1.0


def _snap(eigs: np.ndarray, scale: float) -> np.ndarray:
    out = np.empty(np.shape(eigs), complex)  # the clusters, in their order (a multiset)
    pos = 0
    for members in cluster_values(eigs, scale, max_size=MAX_CLUSTER):
        out[pos : pos + members.size] = members.mean()
        pos += members.size
    return out


#: Largest multiple eigenvalue looked for (a ring of m > 8 has radius (ε‖M‖)^{1/m} ≳ 4 % of ‖M‖:
#: no longer a round-off effect to undo); keeps the clustering O(n²) for large controllers.
MAX_CLUSTER = 8

#: ρ(M(c)) computed above 1 − NEAR_ONE is recomputed from cluster means (round-off of a defective
#: eigenvalue on the unit circle, ~ε^{1/m}, would otherwise decide ρ < 1 for small c).
NEAR_ONE = 1e-3


@dataclass(frozen=True)
class LocalLoops:
    """The local loops M(c) = M + c N O of one (agent, controller) pair.

    Attributes
    ----------
    M, NO : ndarray
        The loop without coupling and the coupling direction N O (:func:`~delaysync.closedloop.local_loop`).
    fixed, scaled : ndarray or None
        When the separation holds: eig(M(c)) = ``fixed`` ∪ (1 − c)·``scaled`` for every c, so
        ρ(M(c)) = max(ρ(fixed), (1 − c)·ρ(scaled)) in closed form. None otherwise: then every
        distinct c costs one eigenvalue problem of M(c) (batched).
    """

    M: np.ndarray
    NO: np.ndarray
    fixed: np.ndarray | None
    scaled: np.ndarray | None

    @property
    def separated(self) -> bool:
        return self.fixed is not None

    @property
    def rho_fixed(self) -> float:
        """Largest c-independent eigenvalue modulus (0 when the separation does not hold)."""
        return float(np.max(np.abs(self.fixed), initial=0.0)) if self.separated else 0.0

    def radius(self, c) -> np.ndarray:
        """ρ(M(c)) for every entry of ``c`` (1-D)."""
        c = np.asarray(c, dtype=float).reshape(-1)
        if self.separated:
            rho_g = float(np.max(np.abs(self.scaled), initial=0.0))
            return np.maximum(self.rho_fixed, np.abs(1.0 - c) * rho_g)
        out = np.empty(c.size)
        for s in range(0, c.size, CHUNK):
            cs = c[s : s + CHUNK]
            stack = self.M[None] + cs[:, None, None] * self.NO[None]
            ev = np.linalg.eigvals(stack)
            out[s : s + CHUNK] = np.max(np.abs(ev), axis=1)
            for i in np.flatnonzero(out[s : s + CHUNK] > 1.0 - NEAR_ONE):  # near the unit circle: structure,
                out[s + i] = np.max(np.abs(_snap(ev[i], _scale(stack[i]))))  # not round-off, decides
        return out

    def full_radius(self, c: float) -> float:
        """ρ(M + c N O) from the full matrix, a multiple eigenvalue counted by its cluster's mean."""
        return float(np.max(np.abs(_snapped_eigvals(self.M + c * self.NO))))


def local_loops(agent, controller, *, separation: bool = True) -> LocalLoops:
    """The local loops M(c) = M + c N O of one agent model closed with one controller.

    Parameters
    ----------
    agent : Agent
    controller : GenericController
    separation : bool
        Look for (and prove, see :func:`_separation`) eig M(c) = F ∪ (1 − c)·G; with False
        every c is solved as a full eigenvalue problem.
    """
    M, N, O = (np.asarray(m, dtype=float) for m in local_loop(agent, controller))
    NO = N @ O
    if not separation:
        return LocalLoops(M, NO, None, None)
    # keyed by the matrices' bytes, not the objects: a sweep re-checks one design per trial otherwise
    key = (M.shape, M.tobytes(), NO.tobytes())
    sep = _SEPARATIONS.get(key, False)
    if sep is False:
        sep = _SEPARATIONS[key] = _read_only(_separation(M, NO))
        if len(_SEPARATIONS) > _CACHE_SIZE:
            _SEPARATIONS.pop(next(iter(_SEPARATIONS)))
    if sep is None:
        return LocalLoops(M, NO, None, None)
    return LocalLoops(M, NO, sep[0], sep[1])


def _read_only(sep):
    for a in sep or ():
        a.setflags(write=False)
    return sep


_SEPARATIONS: dict = {}  #: (F, G) or None per loop, by content (oldest dropped first)
_CACHE_SIZE = 256


def _as_groups(groups) -> list[tuple]:
    """(agent, controller, internal indices) from Group objects or plain triples."""
    out = []
    for g in groups:
        if hasattr(g, "controller"):
            out.append((g.agent, g.controller, np.asarray(g.index)))
        else:
            a, k, idx = g
            out.append((a, k, np.asarray(idx)))
    return out


@dataclass(frozen=True)
class CascadeCertificate:
    """ρ of the delayed error dynamics on one network (the union of its local loops).

    Attributes
    ----------
    rho_network : float
        max over the distinct (model, c_i) of ρ(M(model, c_i)); zeros of the delay lines
        never matter since ρ_network > 0 whenever any agent exists.
    distinct_local_loops : int
        Number of distinct (model, c_i) pairs.
    worst_agent : label
        An agent whose local loop attains ``rho_network``.
    worst_coefficient : float
        Its c_i.
    worst_model : int
        Index of its model group.
    rho_fixed : float
        The largest c-independent eigenvalue modulus over the models (ρ(A − BK), ρ(A − HC) …).
    stable : bool
        ``rho_network < 1``.
    seconds : float
        Time to compute it.
    """

    rho_network: float
    distinct_local_loops: int
    worst_agent: object
    worst_coefficient: float
    worst_model: int
    rho_fixed: float
    stable: bool
    seconds: float
    per_model: tuple = field(default=(), repr=False)

    def to_dict(self) -> dict:
        lab = self.worst_agent
        return {
            "rho_network": self.rho_network,
            "distinct_local_loops": self.distinct_local_loops,
            "worst_agent": lab if isinstance(lab, (int, str)) else str(lab),
            "worst_coefficient": self.worst_coefficient,
            "worst_model": self.worst_model,
            "rho_fixed": self.rho_fixed,
            "stable": self.stable,
            "seconds": self.seconds,
        }


def rho_network(tree, groups) -> CascadeCertificate:
    """The exact spectral radius of the delayed closed loop's error dynamics on ``tree``.

    Parameters
    ----------
    tree : Tree
        Any directed spanning tree, any delays κ, κ̂ (they do not enter: see the module notes).
    groups : sequence
        ``Group`` objects (``.agent``, ``.controller``, ``.index``) or triples
        (agent, controller, internal indices) covering every agent.

    Returns
    -------
    CascadeCertificate

    Notes
    -----
    Duplicates are removed by exact float value (``np.unique``): two agents whose c_i differ in
    the last bit get two loops, which is exact and, with continuous weights, costs one small
    eigenvalue problem per agent.
    """
    t0 = time.perf_counter()
    # one broadcast weight (a compact tree's unit weights): two coefficients, no N-sized array
    c_all = None if is_constant(np.asarray(tree.weight)) else np.asarray(tree.coefficients, dtype=float)
    entries = []
    for gi, (agent, ctrl, idx) in enumerate(_as_groups(groups)):
        if idx.size == 0:
            continue
        cu, first = np.unique(c_all[idx], return_index=True) if c_all is not None else _constant_unique(tree, idx)
        entries.append((gi, agent, ctrl, cu, np.asarray(idx)[first]))
    return certificate_of_coefficients(entries, lambda i: tree.labels[i], t0)


def certificate_of_coefficients(entries, label_of, t0: float | None = None) -> CascadeCertificate:
    """The certificate from each model's distinct coefficients: what :func:`rho_network` reduces a tree to.

    Parameters
    ----------
    entries : list of (model index, agent, controller, distinct c (sorted), first agent of each c)
        Per model with agents: the distinct c_i of its agents and, for each, the internal index
        of the first agent that has it (the worst agent reported).
    label_of : callable
        Internal index → label.
    t0 : float, optional
        ``time.perf_counter()`` at the start (the certificate's ``seconds``).

    Returns
    -------
    CascadeCertificate
    """
    t0 = time.perf_counter() if t0 is None else t0
    best = (-1.0, 0, 0.0, 0)  # (ρ, model, c, internal index)
    count = 0
    rho_fixed = 0.0
    per_model = []
    for gi, agent, ctrl, cu, first in entries:
        loops = local_loops(agent, ctrl)
        r = loops.radius(cu)
        j = int(np.argmax(r))
        count += cu.size
        rho_fixed = max(rho_fixed, loops.rho_fixed)
        per_model.append({"model": gi, "distinct": int(cu.size), "rho": float(r[j]), "separated": loops.separated})
        if r[j] > best[0]:
            best = (float(r[j]), gi, float(cu[j]), int(first[j]))
    rho, gi, c, i = best
    return CascadeCertificate(
        rho_network=rho,
        distinct_local_loops=count,
        worst_agent=label_of(i),
        worst_coefficient=c,
        worst_model=gi,
        rho_fixed=rho_fixed,
        stable=bool(rho < 1.0),
        seconds=time.perf_counter() - t0,
        per_model=tuple(per_model),
    )


def _constant_unique(tree, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(c[idx], return_index=True)`` when every link has the same weight a (sorted ``idx``).

    The root's c is 1/2, every other agent's a/(2 + a) (:func:`~delaysync.closedloop.coupling_coefficients`).
    """
    w = np.asarray(tree.weight)[:2]
    c = coupling_coefficients(np.array([1.0, float(w[1]) if w.size > 1 else 1.0]))
    vals, where = [], []
    if idx.size and idx[0] == 0:
        vals.append(float(c[0]))
        where.append(0)
    rest = 1 if (idx.size and idx[0] == 0) else 0
    if idx.size > rest:
        vals.append(float(c[1]))
        where.append(rest)
    cu, k = np.unique(np.asarray(vals), return_index=True)
    return cu, np.asarray(where, np.int64)[k]


# ------------------------------------------------------------------ every tree at once
#: Default range of the all-networks certificate: c = a/(2 + a) lies in (0, 1) for any weight a > 0.
C_MIN, C_MAX = 1e-6, 1.0 - 1e-6


def coefficient_range(points: int = 4001, c_max: float = C_MAX, c_min: float = C_MIN) -> np.ndarray:
    """A grid of c ∈ [c_min, c_max] with 1/2 on it: geometric near 0 (where ρ → 1) and near 1, uniform between."""
    lo_end, hi_end = min(1e-2, c_max), max(min(0.99, c_max), min(1e-2, c_max))
    parts = [np.geomspace(c_min, lo_end, max(2, points // 4)), np.linspace(lo_end, hi_end, max(2, points // 2))]
    if c_max > hi_end:  # a → ∞: 1 − c geometric down to 1 − c_max
        parts.append(1.0 - np.geomspace(1.0 - hi_end, 1.0 - c_max, max(2, points // 4)))
    grid = np.concatenate(parts + ([np.array([0.5])] if c_min <= 0.5 <= c_max else []))
    return np.unique(grid[(grid >= c_min) & (grid <= c_max)])


@dataclass(frozen=True)
class AllNetworksCertificate:
    """ρ(M(c)) < 1 over a coefficient range: what holds for every tree, before any network exists.

    Attributes
    ----------
    c_min, c_max : float
        The range checked (grid plus refinement near the maximum); by default (0, 1) — every
        weight a > 0 gives c = a/(2 + a) there, the root c = 1/2.
    rho_max, c_at_max : float
        max of ρ(M(model, c)) over the range and all models, and where it is attained (the
        smallest c of the grid when ρ rises towards 1 as c → 0).
    rho_max_half, c_at_max_half : float
        The same over (0, 1/2] (weights a ≤ 2, the paper's unit weights included).
    rho_at_half : float
        ρ(M(1/2)): the root's loop (and a child with weight 2).
    rho_limit_c0 : float
        ρ(M(0)): the loop with the network cut, whose modes include A's (on the unit circle under
        Assumption 1). ρ(M(c)) → ρ_limit_c0 as c → 0, so the supremum over (0, c_max] is 1 but
        never attained: tiny weights converge slowly, they never destabilise.
    rho_limit_c1 : float
        ρ(M(1)): the limit of infinitely heavy weights.
    slope_c0 : float
        (1 − ρ(M(c))) / c at the smallest c: ρ(M(c)) ≈ 1 − slope·c for small weights.
    closed_form : bool
        Every model's loop separates, eig M(c) = F ∪ (1 − c)·G (proven per design): then
        ρ(M(c)) = max(ρ(F), (1 − c)·ρ(G)) exactly, and the grid only illustrates it.
    all_below_one : bool
        Every coefficient evaluated has ρ(M(c)) < 1.
    first_violation : float or None
        The smallest c evaluated with ρ ≥ 1, if any.
    points : int
        Number of coefficients evaluated.
    """

    c_min: float
    c_max: float
    rho_max: float
    c_at_max: float
    rho_max_half: float
    c_at_max_half: float
    rho_at_half: float
    rho_limit_c0: float
    rho_limit_c1: float
    slope_c0: float
    closed_form: bool
    all_below_one: bool
    first_violation: float | None
    points: int
    per_model: tuple = field(default=(), repr=False)

    def to_dict(self) -> dict:
        d = {f: getattr(self, f) for f in self.__dataclass_fields__ if f != "per_model"}
        d["per_model"] = list(self.per_model)
        return d


def _pairs(protocol_or_pairs) -> list[tuple]:
    if hasattr(protocol_or_pairs, "controllers"):
        return list(protocol_or_pairs.controllers())
    return list(protocol_or_pairs)


def _refine(loops: LocalLoops, grid: np.ndarray, r: np.ndarray, mask=None, rounds: int = 3):
    """Add points around the maximum of r (within ``mask``): a local bump between grid points."""
    for _ in range(rounds):
        sel = np.ones(grid.size, bool) if mask is None else mask(grid)
        j = int(np.flatnonzero(sel)[np.argmax(r[sel])])
        lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
        extra = np.linspace(lo, hi, 65)
        grid = np.concatenate([grid, extra])
        r = np.concatenate([r, loops.radius(extra)])
        order = np.argsort(grid, kind="stable")
        grid, r = grid[order], r[order]
    return grid, r


def _model_entry(mi: int, loops: LocalLoops, grid0: np.ndarray) -> dict:
    """The numbers of one model's loop over the grid (refined near both maxima)."""
    grid, r = _refine(loops, grid0, loops.radius(grid0))
    if grid[0] <= 0.5:
        grid, r = _refine(loops, grid, r, mask=lambda g: g <= 0.5)
    j = int(np.argmax(r))
    half = grid <= 0.5
    jh = int(np.flatnonzero(half)[np.argmax(r[half])]) if half.any() else j
    bad = np.flatnonzero(r >= 1.0)
    return {
        "model": mi,
        "rho_max": float(r[j]),
        "c_at_max": float(grid[j]),
        "rho_max_half": float(r[jh]) if half.any() else float("nan"),
        "c_at_max_half": float(grid[jh]) if half.any() else float("nan"),
        "rho_at_half": loops.full_radius(0.5),
        "rho_limit_c0": loops.full_radius(0.0),
        "rho_limit_c1": loops.full_radius(1.0),
        "slope_c0": float((1.0 - r[0]) / grid[0]),
        "closed_form": loops.separated,
        "first_violation": float(grid[bad[0]]) if bad.size else None,
        "points": int(grid.size),
    }


def all_networks_certificate(protocol, c_grid=None, *, c_max: float = C_MAX) -> AllNetworksCertificate:
    """Check ρ(M(model, c)) < 1 for every coefficient c the weights can give.

    Parameters
    ----------
    protocol : designed protocol or list of (Agent, GenericController)
    c_grid : array_like, optional
        Coefficients to check; default :func:`coefficient_range` up to ``c_max``.
    c_max : float
        Upper end of the default range. The root has c = 1/2 and a child c = a/(2 + a) ∈ (0, 1):
        the default (just below 1) covers every positive weight; the summary over (0, 1/2]
        (weights a ≤ 2) is reported as well.

    Returns
    -------
    AllNetworksCertificate
        Since every tree's delayed error dynamics have spectrum ∪_i eig M(model_i, c_i) ∪ {0}
        (any delays), ``all_below_one`` certifies the design for every tree whose coefficients
        lie in the range.
    """
    grid0 = coefficient_range(c_max=c_max) if c_grid is None else np.unique(np.asarray(c_grid, dtype=float))
    if grid0.size == 0 or np.any(grid0 <= 0) or np.any(~np.isfinite(grid0)):
        raise ValueError("c_grid: coefficients must be finite and > 0")
    per_model = [_model_entry(mi, local_loops(a, k), grid0) for mi, (a, k) in enumerate(_pairs(protocol))]
    worst = max(per_model, key=lambda m: m["rho_max"])
    half = [m for m in per_model if np.isfinite(m["rho_max_half"])]
    worst_half = max(half, key=lambda m: m["rho_max_half"]) if half else worst
    violations = [m["first_violation"] for m in per_model if m["first_violation"] is not None]
    return AllNetworksCertificate(
        c_min=float(grid0[0]),
        c_max=float(grid0[-1]),
        rho_max=worst["rho_max"],
        c_at_max=worst["c_at_max"],
        rho_max_half=worst_half["rho_max_half"] if half else float("nan"),
        c_at_max_half=worst_half["c_at_max_half"] if half else float("nan"),
        rho_at_half=max(m["rho_at_half"] for m in per_model),
        rho_limit_c0=max(m["rho_limit_c0"] for m in per_model),
        rho_limit_c1=max(m["rho_limit_c1"] for m in per_model),
        slope_c0=min(m["slope_c0"] for m in per_model),
        closed_form=all(m["closed_form"] for m in per_model),
        all_below_one=not violations,
        first_violation=min(violations) if violations else None,
        points=sum(m["points"] for m in per_model),
        per_model=tuple(per_model),
    )


# ------------------------------------------------------------------ per-hop amplification
def hop_gain(agent, controller, c: float, points: int = 512) -> float:
    """max over a grid of |z| = 1 of ‖c O (zI − M(c))⁻¹ N‖₂: how much one link amplifies (y, ξ) of the parent.

    Along a path the child's (y, ξ) is the parent's filtered by this transfer function (delays
    are all-pass and do not change the norm), so the transient of an agent at depth d can reach
    about hop_gain^d times the root's. The grid maximum (``points`` frequencies on [0, π], not
    refined) of :func:`delaysync.analysis.string_stability.hop_gain_curve`, the one home of the
    hop's frequency response; the refined H∞ norm is
    :func:`~delaysync.analysis.string_stability.hop_hinf`.
    """
    from .string_stability import hop_gain_curve

    return float(np.max(hop_gain_curve(agent, controller, c, np.linspace(0.0, np.pi, points))))
