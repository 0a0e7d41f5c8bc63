"""Protocol 3, Step 1: the target model (Ǎ_r, B̌_r, Č_r) that replaces the exosystem.

Lemma 1 of the paper (eq. (42)): an exosystem (A_r, C_r) with (C_r, A_r) observable can be
remodelled into x̌_r(k+1) = Ǎ_r x̌_r(k), y_r = Č_r x̌_r, where (Ǎ_r, B̌_r, Č_r) is invertible, of
uniform rank n_q ≥ n_ag and without invariant zeros. :func:`remodel_exosystem` builds it;
:func:`target_from_matrices` checks a given one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .._validate import as_matrix
from ..errors import DesignError
from ..linalg import design_tolerance, observability_indices
from ..models import Exosystem

__all__ = ["Target", "remodel_exosystem", "target_from_matrices"]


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


def _chain_form(mu: list[int], beta: list[dict], p: int, n_q: int):
    """(Ǎ, B̌, Č) in chain coordinates from the Luenberger data: Ǎ = (block shift) + B̌ M.

    The annihilator D′(z) has row j = z^{n_q−μ_j}[z^{μ_j} e_jᵀ − Σ β z^t e_lᵀ]; with Γ its unit
    lower triangular z^{n_q} coefficient, D(z) = Γ⁻¹D′(z) = z^{n_q} I − Σ_s M^{(s)} z^{s−1}.
    """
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
    return Ac, Bc, Cc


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
    tol = design_tolerance(Ar, np.zeros((r, 0)), Cr)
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
    Ac, Bc, Cc = _chain_form(mu, beta, p, n_q)
    N = p * n_q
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


def target_from_matrices(A, B, C, exosystem: Exosystem):
    """Accept a user-given target (Ǎ_r, B̌_r, Č_r) of Lemma 1 (paper eq. (42)), e.g. the paper's Example 2.

    It must be square (p inputs, p outputs, like the exosystem), of uniform rank n_q with p·n_q
    states (the first non-zero Markov parameter Č Ǎᵗ B̌ invertible), and generate the
    exosystem's output: some Π with Ǎ Π = Π A_r and Č Π = C_r, so x̌_r(0) = Π x_r(0).
    Each failure is a :class:`DesignError` naming ``protocol.target``.
    """
    A = as_matrix(A, "protocol.target.A", error=DesignError)
    nt = A.shape[0]
    if A.shape[1] != nt:
        raise DesignError(f"matrix protocol.target.A must be square; got shape {A.shape}")
    B = as_matrix(B, "protocol.target.B", rows=nt, error=DesignError)
    C = as_matrix(C, "protocol.target.C", cols=nt, error=DesignError)
    p = C.shape[0]
    if p != exosystem.p:
        raise DesignError(f"protocol.target.C has {p} outputs; the exosystem has {exosystem.p}")
    if B.shape[1] != p:
        raise DesignError(f"protocol.target.B must have {p} columns (square target)")
    M = B.copy()
    n_q = None
    for t in range(nt):
        CM = C @ M
        if np.linalg.norm(CM) > 1e-12 * max(1.0, np.linalg.norm(C) * np.linalg.norm(M)):
            if np.linalg.matrix_rank(CM) < p:
                raise DesignError(
                    "protocol.target is not of uniform rank: the first non-zero Markov parameter C A^t B is singular"
                )
            n_q = t + 1
            break
        M = A @ M
    if n_q is None or nt != p * n_q:
        raise DesignError("protocol.target must be invertible of uniform rank n_q with p·n_q states")
    # Π with Ǎ Π = Π A_r and Č Π = C_r: then x̌_r(0) = Π x_r(0) reproduces y_r
    Ar, Cr = exosystem.A, exosystem.C
    r = Ar.shape[0]
    lhs = np.vstack([np.kron(np.eye(r), A) - np.kron(Ar.T, np.eye(nt)), np.kron(np.eye(r), C)])
    rhs = np.concatenate([np.zeros(nt * r), Cr.reshape(-1, order="F")])
    sol, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    if np.linalg.norm(lhs @ sol - rhs) > 1e-8 * max(1.0, np.linalg.norm(rhs)):
        raise DesignError("protocol.target does not generate the exosystem's output (no Π with ǍΠ = ΠA_r, ČΠ = C_r)")
    Pi = sol.reshape(nt, r, order="F")
    return Target(
        A=A,
        B=B,
        C=C,
        n_q=n_q,
        Pi=Pi,
        x0=Pi @ exosystem.x0,
        observability_indices=tuple(observability_indices(Cr, Ar)),
        cond_Pi=float(np.linalg.cond(Pi)),
    )
