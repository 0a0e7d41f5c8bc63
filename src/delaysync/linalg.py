"""Structural invariants of discrete-time linear systems, by orthogonal transformations (``delaysync.linalg``).

Every function works on the state-space data of

    x(k+1) = A x(k) + B u(k),    y(k) = C x(k) + D u(k)

with n states, m inputs and p outputs (D = 0 when omitted), and uses only orthogonal
transformations (SVD, QZ) with a single absolute rank tolerance ``tol`` so that successive
rank decisions agree with each other. No Markov-parameter (Toeplitz)
ranks and no symbolic algebra are used: both fail on badly scaled models.

=====================================  ==========================================
invariant                              function
=====================================  ==========================================
rank tolerance                         :func:`design_tolerance`
infinite-zero orders, normal rank      :func:`infinite_zero_structure`, :func:`normal_rank`
right-invertibility                    :func:`is_right_invertible`
largest infinite-zero order            :func:`max_infinite_zero_order`
invariant (finite) zeros               :func:`invariant_zeros`
observability indices of (C, A)        :func:`observability_indices`, :func:`is_observable`
V* (output-nulling controlled inv.)    :func:`vstar`
stabilising friend on V*               :func:`stabilizing_friend`
multiple eigenvalues (Jordan clusters) :func:`eigenvalue_clusters`
=====================================  ==========================================

Algorithms
----------
The infinite-zero structure is computed with Silverman's structure algorithm in the
numerically stable form of Emami-Naeini and Van Dooren (Automatica 18, 1982): compress the
rows of the feed-through, compress the columns of the remaining output rows, and pass to a
reduced system whose new "outputs" are the next shifts. The reduction keeps the finite zeros,
so running it on the system and then on its dual leaves a system with a square invertible
feed-through whose zeros are the generalized eigenvalues of a regular pencil (computed by QZ).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ._docstrings import shared_sections
from ._validate import as_matrix
from .errors import DesignError, ModelError

__all__ = [
    "CLUSTER_FACTOR",
    "MEAN_FACTOR",
    "InfiniteZeroStructure",
    "cluster_values",
    "eigenvalue_clusters",
    "design_tolerance",
    "infinite_zero_structure",
    "normal_rank",
    "is_right_invertible",
    "max_infinite_zero_order",
    "invariant_zeros",
    "observability_indices",
    "is_observable",
    "vstar",
    "stabilizing_friend",
    "resolvent_solve",
    "stack_sigma_max",
    "stack_spectral_radius",
]


# ----------------------------------------------------------------------------------------------
# input handling
# ----------------------------------------------------------------------------------------------


#: The parameters the functions of one system (A, B, C[, D]) document alike (``{NAME}`` lines)
_SYSTEM_DOC = shared_sections(
    {
        "ABC": "A, B, C : array_like\n    State, input and output matrices (n×n, n×m, p×n).",
        "SYSTEM": "{ABC}\nD : array_like, optional\n    Feed-through (p×m); zero when omitted.",
        "TOL": "tol : float, optional\n    Absolute rank tolerance; default :func:`design_tolerance`.",
        "PARAMETERS": "Parameters\n----------\n{SYSTEM}\n{TOL}",
        "PARAMETERS_ABC": "Parameters\n----------\n{ABC}\n{TOL}",
    }
)


def _system(A, B, C, D=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Validate and return (A, B, C, D) as float arrays with consistent shapes."""
    A = as_matrix(A, "A")
    n = A.shape[0]
    if A.shape != (n, n):
        raise ModelError(f"matrix A must be square; got shape {A.shape}")
    if np.ndim(B) == 1 and np.size(B) == n:
        B = np.reshape(B, (n, 1))
    B = as_matrix(B, "B") if np.size(B) else np.zeros((n, 0))
    if B.shape[0] != n:
        raise ModelError(f"matrix B has {B.shape[0]} rows, expected {n}")
    m = B.shape[1]
    if np.ndim(C) == 1 and np.size(C) == n:
        C = np.reshape(C, (1, n))
    C = as_matrix(C, "C") if np.size(C) else np.zeros((0, n))
    if C.shape[1] != n:
        raise ModelError(f"matrix C has {C.shape[1]} columns, expected {n}")
    p = C.shape[0]
    if D is None:
        D = np.zeros((p, m))
    else:
        D = as_matrix(D, "D") if np.size(D) else np.zeros((p, m))
        if D.shape != (p, m):
            raise ModelError(f"matrix D has shape {D.shape}, expected {(p, m)}")
    return A, B, C, D


@_SYSTEM_DOC
def design_tolerance(A, B, C, D=None) -> float:
    """Absolute rank tolerance for all decisions about one system.

    Parameters
    ----------
    {SYSTEM}

    Returns
    -------
    float
        ``1e-10 · max(n, m, p) · max(1, ‖[A B; C D]‖₂)``.
    """
    A, B, C, D = _system(A, B, C, D)
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    big = np.block([[A, B], [C, D]])
    nrm = float(np.linalg.norm(big, 2)) if big.size else 0.0
    return 1e-10 * max(n, m, p, 1) * max(1.0, nrm)


def _tol(A, B, C, D, tol: float | None) -> float:
    return design_tolerance(A, B, C, D) if tol is None else float(tol)


def _system_tol(A, B, C, D, tol: float | None):
    """:func:`_system` and the rank tolerance of the system (``tol``, else :func:`design_tolerance`)."""
    A, B, C, D = _system(A, B, C, D)
    return A, B, C, D, _tol(A, B, C, D, tol)


def _rank(s: np.ndarray, tol: float) -> int:
    return int(np.count_nonzero(s > tol))


def _svd_full(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Full SVD that also accepts empty matrices."""
    r, c = M.shape
    if r == 0 or c == 0:
        return np.eye(r), np.zeros(0), np.eye(c)
    return sla.svd(M, full_matrices=True, lapack_driver="gesvd")


# ----------------------------------------------------------------------------------------------
# A.1 – A.3: structure algorithm, infinite zeros, normal rank, invariant zeros
# ----------------------------------------------------------------------------------------------


def _structure_reduce(A, B, C, D, tol):
    """Orthogonal structure algorithm (Silverman; Emami-Naeini and Van Dooren, Automatica 18, 1982).

    Returns the reduced system (A, B, C, D), whose D has full row rank, and the list
    ``rhos`` with rhos[k] = ρ_k = number of infinite zeros of order ≤ k.
    """
    rhos: list[int] = []
    while True:
        p_cur = C.shape[0]
        U, s, _ = _svd_full(D)
        rho = _rank(s, tol)
        rhos.append(rho)
        Ct, Dt = U.T @ C, U.T @ D
        C1, C2, D1 = Ct[:rho], Ct[rho:], Dt[:rho]
        if rho == p_cur:
            return A, B, C1, D1, rhos
        n_cur = A.shape[0]
        if n_cur == 0:
            return A, B, C1, D1, rhos  # remaining rows are identically zero: drop them
        _, sc, Vt = _svd_full(C2)
        tau = _rank(sc, tol)
        if tau == 0:
            return A, B, C1, D1, rhos  # C2 = 0: drop those rows and stop
        V = Vt.T
        W = np.hstack([V[:, tau:], V[:, :tau]])  # C2 W = [0, C̄2], C̄2 of full column rank τ
        At, Bt, C1t = W.T @ A @ W, W.T @ B, C1 @ W
        k = n_cur - tau
        A, B = At[:k, :k], Bt[:k]
        C = np.vstack([At[k:, :k], C1t[:, :k]])
        D = np.vstack([Bt[k:], D1])


@dataclass(frozen=True)
class InfiniteZeroStructure:
    """Infinite-zero structure of a system.

    Attributes
    ----------
    orders : tuple of int
        One entry per infinite zero, sorted ascending (an order-k zero is a k-step delay;
        entries 0 only occur with a nonzero feed-through D and count its rank).
    normal_rank : int
        Normal rank of the transfer matrix (equals ``len(orders)``).
    """

    orders: tuple[int, ...]
    normal_rank: int

    @property
    def max_order(self) -> int:
        """Largest order (0 when there is no infinite zero)."""
        return max(self.orders, default=0)


@_SYSTEM_DOC
def infinite_zero_structure(A, B, C, D=None, tol: float | None = None) -> InfiniteZeroStructure:
    """Orders of the infinite zeros and the normal rank, by the orthogonal structure algorithm.

    {PARAMETERS}

    Returns
    -------
    InfiniteZeroStructure
        ``orders`` (ascending, one entry per infinite zero) and ``normal_rank``.

    Examples
    --------
    A chain of three unit delays has one infinite zero of order 3:

    >>> A = [[0, 1, 0], [0, 0, 1], [0, 0, 0]]
    >>> infinite_zero_structure(A, [[0], [0], [1]], [[1, 0, 0]]).orders
    (3,)
    """
    A, B, C, D, tol = _system_tol(A, B, C, D, tol)
    *_, rhos = _structure_reduce(A, B, C, D, tol)
    orders: list[int] = []
    prev = 0
    for k, rho in enumerate(rhos):
        orders.extend([k] * (rho - prev))
        prev = rho
    return InfiniteZeroStructure(tuple(orders), int(rhos[-1]))


def normal_rank(A, B, C, D=None, tol: float | None = None) -> int:
    """Normal rank of the transfer matrix C(zI − A)⁻¹B + D (see :func:`infinite_zero_structure`)."""
    return infinite_zero_structure(A, B, C, D, tol).normal_rank


def is_right_invertible(A, B, C, D=None, tol: float | None = None) -> bool:
    """True when the normal rank equals the number of outputs p."""
    C = as_matrix(C, "C")
    return normal_rank(A, B, C, D, tol) == C.shape[0]


def max_infinite_zero_order(A, B, C, D=None, tol: float | None = None) -> int:
    """Largest infinite-zero order of (A, B, C, D) (0 when there is none)."""
    return infinite_zero_structure(A, B, C, D, tol).max_order


@_SYSTEM_DOC
def invariant_zeros(A, B, C, D=None, tol: float | None = None) -> np.ndarray:
    """Invariant zeros: finite z where the Rosenbrock matrix drops below its normal rank.

    Works for square and non-square systems and includes input- and output-decoupling zeros
    (uncontrollable or unobservable modes), like SLICOT's AB08ND.

    {PARAMETERS}

    Returns
    -------
    numpy.ndarray
        The zeros (complex, with multiplicity), sorted by real then imaginary part.

    Notes
    -----
    The structure algorithm runs on the system (leaving a full-row-rank feed-through) and then
    on its dual (leaving a square invertible D̄); after the column compression
    ``[C D] W = [0 D̄]`` the zeros are the generalized eigenvalues of the regular pencil
    ``([A B] W₁, [I 0] W₁)`` with W₁ the first n_f columns of W (QZ).
    """
    A, B, C, D, tol = _system_tol(A, B, C, D, tol)
    A1, B1, C1, D1, _ = _structure_reduce(A, B, C, D, tol)
    A2, B2, C2, D2, _ = _structure_reduce(A1.T, C1.T, B1.T, D1.T, tol)
    Af, Bf, Cf, Df = A2.T, C2.T, B2.T, D2.T
    nf = Af.shape[0]
    if nf == 0:
        return np.zeros(0, dtype=complex)
    mf = Df.shape[1]
    if mf == 0 or Cf.shape[0] == 0:
        z = sla.eigvals(Af)
    else:
        M = np.hstack([Cf, Df])
        _, s, Vt = _svd_full(M)
        r = _rank(s, tol)
        if r != mf or Df.shape[0] != mf:  # pragma: no cover - guarded by the theory
            raise DesignError("invariant_zeros: the reduced feed-through is not square invertible (check tol)")
        W = np.hstack([Vt[r:].T, Vt[:r].T])
        W1 = W[:, :nf]
        z = sla.eigvals(np.hstack([Af, Bf]) @ W1, W1[:nf])
    return np.sort_complex(np.asarray(z, dtype=complex))


# ----------------------------------------------------------------------------------------------
# A.4: observability indices
# ----------------------------------------------------------------------------------------------


def _krylov_ranks(A: np.ndarray, B: np.ndarray, tol: float) -> tuple[np.ndarray, list[int]]:
    """Orthogonal block-Krylov staircase: basis of im[B, AB, …] and the rank increments r_k."""
    n = A.shape[0]
    basis = np.zeros((n, 0))
    ranks: list[int] = []
    Wk = B
    while basis.shape[1] < n and Wk.shape[1] > 0:
        for _ in range(2):  # re-orthogonalise
            Wk = Wk - basis @ (basis.T @ Wk)
        U, s, _ = _svd_full(Wk)
        r = _rank(s, tol)
        if r == 0:
            break
        Uk = U[:, :r]
        ranks.append(r)
        basis = np.hstack([basis, Uk])
        Wk = A @ Uk
    return basis, ranks


def observability_indices(C, A, tol: float | None = None) -> tuple[int, ...]:
    """Observability indices of (C, A) by an orthogonal block-Krylov staircase on (Aᵀ, Cᵀ).

    Parameters
    ----------
    C : array_like
        Output matrix (p×n).
    A : array_like
        State matrix (n×n).
    tol : float, optional
        Absolute rank tolerance; default ``design_tolerance(A, 0, C)``.

    Returns
    -------
    tuple of int
        μ_1 ≥ μ_2 ≥ … ≥ μ_p (length p; zeros for outputs that are combinations of others).
        Their sum is the dimension of the observable subspace.
    """
    A = as_matrix(A, "A")
    C = as_matrix(C, "C")
    n = A.shape[0]
    if C.shape[1] != n or A.shape != (n, n):
        raise ModelError(f"observability_indices: C has shape {C.shape}, A has shape {A.shape}")
    tol = _tol(A, np.zeros((n, 0)), C, None, tol)
    _, ranks = _krylov_ranks(A.T, C.T, tol)
    p = C.shape[0]
    return tuple(sum(1 for r in ranks if r >= j) for j in range(1, p + 1))


def is_observable(C, A, tol: float | None = None) -> bool:
    """True when the observability indices of (C, A) sum to n."""
    A = as_matrix(A, "A")
    return sum(observability_indices(C, A, tol)) == A.shape[0]


# ----------------------------------------------------------------------------------------------
# A.5 – A.6: V* and a stabilising friend
# ----------------------------------------------------------------------------------------------


@_SYSTEM_DOC
def vstar(A, B, C, tol: float | None = None) -> np.ndarray:
    """Orthonormal basis of V*, the largest output-nulling controlled-invariant subspace.

    V₀ = ℝⁿ, V_{k+1} = ker [C; Q_kᵀ A] with Q_k spanning (V_k + im B)^⊥, until the dimension
    stops falling.

    {PARAMETERS_ABC}

    Returns
    -------
    numpy.ndarray
        Z, n×d with orthonormal columns (d may be 0).
    """
    A, B, C, D, tol = _system_tol(A, B, C, None, tol)
    n = A.shape[0]
    Z = np.eye(n)
    while True:
        U, s, _ = _svd_full(np.hstack([Z, B]))
        Q = U[:, _rank(s, tol) :]
        _, sN, Vt = _svd_full(np.vstack([C, Q.T @ A]))
        Znew = Vt[_rank(sN, tol) :].T
        if Znew.shape[1] >= Z.shape[1]:
            return Znew
        Z = Znew
        if Z.shape[1] == 0:
            return Z


@_SYSTEM_DOC
def stabilizing_friend(A, B, C, tol: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Basis of V* and a friend that makes the motion on V* as stable as possible.

    {PARAMETERS_ABC}

    Returns
    -------
    Z : numpy.ndarray
        n×d orthonormal basis of V* (:func:`vstar`).
    F : numpy.ndarray
        d×d with A Z + B Θ = Z F. Its spectrum is the invariant zeros (the modes that cannot
        be moved) together with freely assigned modes chosen by a DARE, so F is Schur iff the
        system is minimum phase (for a right-invertible system).
    Theta : numpy.ndarray
        m×d; the state feedback u = Θ x_z keeps x = Z x_z in V* with C x = 0.

    Notes
    -----
    [Z, −B][F₀; Θ₀] = AZ is solved by least squares; with [N₁; N₂] spanning ker[Z, −B], all
    solutions are F = F₀ + N₁W, Θ = Θ₀ + N₂W. W is a DARE (LQ) gain for the controllable part
    of (F₀, N₁), found by an orthogonal controllability staircase; the uncontrollable part keeps
    its eigenvalues (the invariant zeros).
    """
    A, B, C, D, tol = _system_tol(A, B, C, None, tol)
    m = B.shape[1]
    Z = vstar(A, B, C, tol)
    d = Z.shape[1]
    if d == 0:
        return Z, np.zeros((0, 0)), np.zeros((m, 0))
    M = np.hstack([Z, -B])
    sol = sla.lstsq(M, A @ Z, cond=None)[0]
    F0, Th0 = sol[:d], sol[d:]
    _, s, Vt = _svd_full(M)
    N = Vt[_rank(s, tol) :].T
    N1, N2 = N[:d], N[d:]
    Tc, _ = _krylov_ranks(F0, N1, tol)
    W = np.zeros((N.shape[1], d))
    if Tc.shape[1] > 0:
        Fc, Nc = Tc.T @ F0 @ Tc, Tc.T @ N1
        k = Nc.shape[1]
        try:
            P = sla.solve_discrete_are(Fc, Nc, np.eye(Fc.shape[0]), np.eye(k))
        except (np.linalg.LinAlgError, ValueError) as exc:
            msg = f"stabilizing_friend: the Riccati equation on V* has no stabilising solution ({exc})"
            raise DesignError(msg) from None
        Wc = -np.linalg.solve(np.eye(k) + Nc.T @ P @ Nc, Nc.T @ P @ Fc)
        W = Wc @ Tc.T
    return Z, F0 + N1 @ W, Th0 + N2 @ W


# ----------------------------------------------------------------------------------------------
# multiple eigenvalues from computed ones
# ----------------------------------------------------------------------------------------------

#: Backward-error factor of :func:`eigenvalue_clusters`: computed eigenvalues are exact for some
#: A + E with ‖E‖ ≲ CLUSTER_FACTOR · n · ε · ‖A‖ (measured ≤ 4 · ε · ‖A‖ on Jordan blocks up to 4×4
#: under similarity transforms of condition up to 100; the factor leaves a margin of 25 · n).
CLUSTER_FACTOR = 100.0

#: The mean of a cluster (and a simple eigenvalue) is accurate to MEAN_FACTOR · ε · ‖A‖
#: (measured ≤ 10 · ε · ‖A‖ on the same matrices).
MEAN_FACTOR = 16.0


def _coefficients_small(mu: np.ndarray, eta: float) -> bool:
    """Whether ∏ (x − μ_k) = x^m + c_1 x^{m−1} + … + c_m has |c_j| ≤ η for every j ≥ 2 (μ scaled by ‖A‖)."""
    return bool(np.all(np.abs(np.poly(mu)[2:]) <= eta))


def eigenvalue_clusters(A) -> list[np.ndarray]:
    """The computed eigenvalues of A grouped into the multiple eigenvalues they come from.

    A Jordan block of size m at λ computes as m eigenvalues on a ring of radius ≈ (ε‖A‖)^{1/m}
    around λ (1 ± 1.5e-8 for [[1, 1], [0, 1]]), so the computed moduli alone say nothing about
    |λ| ≤ 1. Deciding by a fixed distance (delaysync 0.1 merged eigenvalues closer than 1e-4) also
    swallows true instability: diag(1.00004, 0.99996) has ρ = 1.00004. Here m computed eigenvalues
    λ_k form one cluster only when they are what a perturbation of backward size
    τ = CLUSTER_FACTOR · n · ε · s (s = max(1, ‖A‖₂)) of a single m-fold eigenvalue produces: with
    μ_k = λ_k − mean(λ), the polynomial ∏ (x − μ_k) must be x^m + O(τ s^{j−1}) coefficient by
    coefficient (for an m-fold eigenvalue every coefficient but the leading one is a sum of
    principal minors of a perturbed nilpotent matrix, each carrying a factor of E). A ring around
    λ passes; two simple eigenvalues 1 ± δ pass only for δ ≲ √τ ≈ 2e-7 · s (they are then also
    eigenvalues of a matrix within τ of a Jordan block), three coincident and one distant one fail.
    The mean of a cluster (the trace of A restricted to its invariant subspace, divided by m) is
    accurate to ~ε‖A‖ even for a Jordan block, so it stands for the cluster's eigenvalue.

    Clusters are grown greedily: from the unassigned eigenvalue of largest modulus, the largest m
    for which it and its m − 1 nearest unassigned neighbours pass the test.

    Returns
    -------
    list of complex ndarray
        The clusters (each a 1-D array of computed eigenvalues), singletons included.
    """
    A = np.asarray(A, dtype=float)
    eigs = np.linalg.eigvals(A).astype(complex) if A.size else np.zeros(0, complex)
    scale = max(1.0, float(np.linalg.norm(A, 2))) if eigs.size else 1.0
    return cluster_values(eigs, scale)


def cluster_values(eigs, scale: float, max_size: int | None = None) -> list[np.ndarray]:
    """:func:`eigenvalue_clusters` of already computed eigenvalues of an n × n matrix of 2-norm ≈ ``scale``.

    The same test (backward size τ = CLUSTER_FACTOR · n · ε · max(1, scale)); for callers that
    computed the eigenvalues themselves, e.g. batched over many matrices. ``max_size`` caps the
    multiplicity looked for (None: up to n).
    """
    eigs = np.asarray(eigs).astype(complex).reshape(-1)
    n = eigs.size
    scale = max(1.0, float(scale))
    eta = CLUSTER_FACTOR * n * np.finfo(float).eps  # τ / s: the test runs on μ / s (no overflow for huge A)
    left = np.argsort(-np.abs(eigs), kind="stable")
    clusters = []
    while left.size:
        seed = left[0]
        dist = np.abs(eigs[left] - eigs[seed])
        order = np.argsort(dist, kind="stable")
        near, dist = left[order], dist[order]
        chosen = near[:1]
        for m in range(near.size if max_size is None else min(near.size, max_size), 1, -1):
            radius = 2.0 * eta ** (1.0 / m)
            if dist[m - 1] > 2.0 * radius * scale:  # cannot pass: both lie within radius of the mean
                continue
            members = eigs[near[:m]]
            mu = (members - members.mean()) / scale
            if np.max(np.abs(mu)) <= radius and _coefficients_small(mu, eta):
                chosen = near[:m]
                break
        clusters.append(eigs[chosen])
        left = left[~np.isin(left, chosen)]
    return clusters


# ----------------------------------------------------------------------------------------------
# stacks of frequency responses (the hop's, :mod:`delaysync.analysis.string_stability`)
def stack_sigma_max(G: np.ndarray) -> np.ndarray:
    """σ_max of each matrix of a stack; inf where an entry is not finite (an unbounded gain)."""
    out = np.full(G.shape[0], np.inf)
    ok = np.all(np.isfinite(G), axis=(1, 2))
    if ok.any():
        out[ok] = np.linalg.svd(G[ok], compute_uv=False)[:, 0]
    return out


def stack_spectral_radius(G: np.ndarray) -> np.ndarray:
    """Spectral radius of each matrix of a stack; inf where an entry is not finite."""
    out = np.full(G.shape[0], np.inf)
    ok = np.all(np.isfinite(G), axis=(1, 2))
    if ok.any():
        out[ok] = np.max(np.abs(np.linalg.eigvals(G[ok])), axis=1)
    return out


def resolvent_solve(Z: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(zI − M)⁻¹ B for a stack of frequencies; a frequency where zI − M is singular (a pole on the
    unit circle: an unbounded gain) gives inf instead of numpy's LinAlgError."""
    try:
        return np.linalg.solve(Z, B)
    except np.linalg.LinAlgError:
        out = np.empty(np.broadcast_shapes(Z.shape[:-2], B.shape[:-2]) + (Z.shape[-1], B.shape[-1]), complex)
        for k in range(out.shape[0]):
            try:
                out[k] = np.linalg.solve(Z[k], B[k])
            except np.linalg.LinAlgError:
                out[k] = np.inf
        return out
