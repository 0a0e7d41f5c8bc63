"""Tests of delaysync.structure: infinite zeros, invariant zeros, observability indices, V*."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from delaysync.errors import ModelError
from delaysync.linalg import (
    InfiniteZeroStructure,
    design_tolerance,
    infinite_zero_structure,
    invariant_zeros,
    is_observable,
    is_right_invertible,
    max_infinite_zero_order,
    normal_rank,
    observability_indices,
    stabilizing_friend,
    vstar,
)

# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------


def chain(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return A, B, C


def companion(coeffs) -> np.ndarray:
    """Companion matrix of z^n + c_{n-1} z^{n-1} + … + c_0 (coeffs = [c_0, …, c_{n-1}])."""
    n = len(coeffs)
    A = np.diag(np.ones(n - 1), 1)
    A[-1] = -np.asarray(coeffs, float)
    return A


def same_zeros(z, w, rtol=1e-6) -> bool:
    """Equal multisets of zeros, robust to clusters (multiple zeros are ill-conditioned)."""
    z, w = np.asarray(z, complex), np.asarray(w, complex)
    if z.size != w.size:
        return False
    if z.size == 0:
        return True
    D = np.abs(z[:, None] - w[None, :]) / np.maximum(1.0, np.abs(z[:, None]))
    r, c = linear_sum_assignment(D)
    if D[r, c].max() <= rtol:
        return True
    pz, pw = np.poly(z), np.poly(w)
    return bool(np.allclose(pz, pw, rtol=1e-6, atol=1e-8 * max(1.0, np.abs(pz).max())))


def random_system(rng, n, m, p):
    return rng.standard_normal((n, n)), rng.standard_normal((n, m)), rng.standard_normal((p, n))


def orth(rng, n):
    return np.linalg.qr(rng.standard_normal((n, n)))[0]


def well_conditioned(rng, n):
    """A random invertible matrix with condition number ≤ 4."""
    return orth(rng, n) @ np.diag(rng.uniform(0.5, 2.0, n)) @ orth(rng, n)


# ----------------------------------------------------------------------------------------------
# hand-derived cases
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6])
def test_chain_of_delays(n):
    A, B, C = chain(n)
    izs = infinite_zero_structure(A, B, C)
    assert izs == InfiniteZeroStructure((n,), 1)
    assert max_infinite_zero_order(A, B, C) == n
    assert invariant_zeros(A, B, C).size == 0
    assert is_right_invertible(A, B, C)
    assert vstar(A, B, C).shape == (n, 0)
    Z, F, Th = stabilizing_friend(A, B, C)
    assert Z.shape == (n, 0) and F.shape == (0, 0) and Th.shape == (1, 0)


def test_badly_scaled_chain():
    """A diagonal scaling (entries from 1e-1 to 1e4) does not change the decisions."""
    A, B, C = chain(5)
    T = np.diag(10.0 ** np.arange(5))
    Ti = np.linalg.inv(T)
    izs = infinite_zero_structure(T @ A @ Ti * 1.0, T @ B, C @ Ti)
    assert izs.orders == (5,)


def test_known_siso_zero():
    # G(z) = (z - 0.5) / (z^3 - z + 2): relative degree 2, one zero at 0.5
    A = companion([2.0, -1.0, 0.0])
    B = np.array([[0.0], [0.0], [1.0]])
    C = np.array([[-0.5, 1.0, 0.0]])
    assert infinite_zero_structure(A, B, C).orders == (2,)
    z = invariant_zeros(A, B, C)
    np.testing.assert_allclose(z, [0.5], atol=1e-12)
    Z, F, Th = stabilizing_friend(A, B, C)
    assert Z.shape == (3, 1)
    np.testing.assert_allclose(F, [[0.5]], atol=1e-12)


def test_complex_and_multiple_zeros():
    # numerator (z - 0.2)^2 (z^2 + 0.25), denominator of degree 6
    num = np.polymul(np.poly([0.2, 0.2]), [1.0, 0.0, 0.25])
    A = companion([0.1, 0.0, -0.3, 0.2, 0.0, 0.5])
    B = np.zeros((6, 1))
    B[-1] = 1
    C = np.zeros((1, 6))
    C[0, :5] = num[::-1]
    assert infinite_zero_structure(A, B, C).orders == (2,)
    assert same_zeros(invariant_zeros(A, B, C), [0.2, 0.2, 0.5j, -0.5j])


def test_mimo_mixed_orders_with_zero():
    # y1 = a: a+ = 0.5a + c + u1 (order 1); y2 = b1: b1+ = b2, b2+ = a + u2 (order 2);
    # c+ = 0.3c + b1: zero dynamics c+ = 0.3c -> one zero at 0.3; n = 1 + (1 + 2)
    A = np.array([[0.5, 0, 0, 1], [0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0.3]])
    B = np.array([[1, 0], [0, 0], [0, 1], [0, 0.0]])
    C = np.array([[1, 0, 0, 0], [0, 1, 0, 0.0]])
    izs = infinite_zero_structure(A, B, C)
    assert izs.orders == (1, 2) and izs.normal_rank == 2
    np.testing.assert_allclose(invariant_zeros(A, B, C), [0.3], atol=1e-12)
    Z, F, Th = stabilizing_friend(A, B, C)
    np.testing.assert_allclose(np.linalg.eigvals(F), [0.3], atol=1e-12)


def test_non_square_more_inputs():
    rng = np.random.default_rng(3)
    A, B, C = random_system(rng, 5, 3, 2)
    izs = infinite_zero_structure(A, B, C)
    assert izs.orders == (1, 1) and izs.normal_rank == 2
    assert is_right_invertible(A, B, C)
    assert invariant_zeros(A, B, C).size == 0  # a generic fat system has no zeros
    Z, F, Th = stabilizing_friend(A, B, C)
    assert Z.shape == (5, 3)
    assert np.max(np.abs(np.linalg.eigvals(F))) < 1  # every mode on V* is free


def test_input_decoupling_zero_of_fat_system():
    # uncontrollable mode 0.7 is an invariant zero even though the system has more inputs
    rng = np.random.default_rng(4)
    A = rng.standard_normal((4, 4))
    A[3, :3] = 0
    A[3, 3] = 0.7
    B = rng.standard_normal((4, 3))
    B[3] = 0
    C = rng.standard_normal((2, 4))
    np.testing.assert_allclose(invariant_zeros(A, B, C), [0.7], atol=1e-10)


def test_not_right_invertible():
    # more outputs than inputs
    A, B, _ = chain(3)
    C = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    izs = infinite_zero_structure(A, B, C)
    assert izs.normal_rank == 1 and izs.orders == (2,)
    assert not is_right_invertible(A, B, C)
    # square but with dependent outputs
    rng = np.random.default_rng(5)
    A, B, C = random_system(rng, 4, 2, 1)
    C2 = np.vstack([C, 2 * C])
    assert normal_rank(A, B, C2) == 1
    assert not is_right_invertible(A, B, C2)
    # zero output
    assert normal_rank(A, B, np.zeros((1, 4))) == 0


def test_feedthrough_and_direct_zeros():
    rng = np.random.default_rng(6)
    A, B, C = random_system(rng, 4, 1, 1)
    D = np.array([[2.0]])
    izs = infinite_zero_structure(A, B, C, D)
    assert izs.orders == (0,) and izs.normal_rank == 1
    expected = np.linalg.eigvals(A - B @ C / 2.0)
    assert same_zeros(invariant_zeros(A, B, C, D), expected)


def test_design_tolerance_and_bad_input():
    A, B, C = chain(3)
    assert design_tolerance(A, B, C) == pytest.approx(1e-10 * 3 * 1.0)
    assert design_tolerance(100 * A, B, C) == pytest.approx(3e-8)
    with pytest.raises(ModelError, match="matrix A must be square"):
        infinite_zero_structure(np.ones((2, 3)), B, C)
    with pytest.raises(ModelError, match="matrix B has 2 rows"):
        invariant_zeros(A, np.ones((2, 1)), C)
    with pytest.raises(ModelError, match="matrix D has shape"):
        invariant_zeros(A, B, C, np.ones((2, 2)))


# ----------------------------------------------------------------------------------------------
# observability indices
# ----------------------------------------------------------------------------------------------


def test_observability_indices_hand():
    A = companion([-1.0, 1.0, -1.0])  # the exosystem of the paper's Example 2
    assert observability_indices([[1, 0, 0]], A) == (3,)
    assert is_observable([[1, 0, 0]], A)
    # two chains of lengths 3 and 2, output = heads
    A = sla.block_diag(np.diag(np.ones(2), 1), np.diag(np.ones(1), 1))
    C = np.zeros((2, 5))
    C[0, 0] = C[1, 3] = 1
    assert observability_indices(C, A) == (3, 2)
    # a dependent output contributes a zero index
    assert observability_indices(np.vstack([C, C[0] + C[1]]), A) == (3, 2, 0)
    # unobservable
    assert not is_observable([[1, 0]], np.diag([1.0, -1.0]))
    assert observability_indices([[1, 0]], np.diag([1.0, -1.0])) == (1,)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 7), p=st.integers(1, 3))
def test_observability_indices_random(seed, n, p):
    rng = np.random.default_rng(seed)
    A, C = rng.standard_normal((n, n)), rng.standard_normal((p, n))
    mu = observability_indices(C, A)
    # generic pair: indices as equal as possible, summing to n
    q, r = divmod(n, p)
    expected = tuple(sorted([q + 1] * r + [q] * (p - r), reverse=True)) if p <= n else (1,) * n + (0,) * (p - n)
    assert mu == expected
    # invariant under state and output changes of basis
    T, W = well_conditioned(rng, n), well_conditioned(rng, p)
    assert observability_indices(W @ C @ np.linalg.inv(T), T @ A @ np.linalg.inv(T)) == mu


# ----------------------------------------------------------------------------------------------
# Example 2 agents (HETEROGENEOUS.md §E)
# ----------------------------------------------------------------------------------------------

EX2 = {
    "1,6": (
        [[0, 0, 1, 0], [0, 0, 0, 1], [0, 2, 1, 1], [1, 1, 1, 0]],
        [[0, 0], [0, 0], [1, 0], [0, 1]],
        [[0, 0, 1, 0]],
        (1,),
        [0.0],
    ),
    "2,7": ([[0, 1, 0], [0, 0, 1], [0, 0, 0]], [[0], [0], [1]], [[1, 0, 0]], (3,), []),
    "3,4,8,9": (
        [[0, 0, 0, 1, 0], [0, 1, -1, 0, 1], [0, 1, 0, 0, 0], [0, 0, 1, 0, 0], [1, 1, 0, 0, 1]],
        [[0, 0], [1, 0], [0, 0], [0, 0], [0, 1]],
        [[0, 0, 1, 0, 0]],
        (2,),
        [0.0, 0.0],
    ),
    "5,10": ([[0, 1, 0], [0, 0, 1], [-2, 1, 0]], [[0], [0], [1]], [[1, 0, 0]], (3,), []),
}


@pytest.mark.parametrize("key", list(EX2))
def test_example2_agents(key):
    A, B, C, orders, zeros = (np.asarray(v, float) if i < 3 else v for i, v in enumerate(EX2[key]))
    izs = infinite_zero_structure(A, B, C)
    assert izs.orders == orders and izs.normal_rank == 1
    z = invariant_zeros(A, B, C)
    assert z.size == len(zeros)
    np.testing.assert_allclose(np.abs(z), np.zeros(len(zeros)), atol=1e-7)
    Z, F, Th = stabilizing_friend(A, B, C)
    if Z.shape[1]:
        np.testing.assert_allclose(A @ Z + B @ Th, Z @ F, atol=1e-12)
        np.testing.assert_allclose(C @ Z, 0, atol=1e-12)
        assert np.max(np.abs(np.linalg.eigvals(F))) < 1


# ----------------------------------------------------------------------------------------------
# properties on random systems
# ----------------------------------------------------------------------------------------------


def structured_square(rng, n, m):
    """Square system with C B = 0 exactly before an orthogonal change of basis (orders ≥ 2)."""
    A, B, C = random_system(rng, n, m, m)
    if n > m:
        B[: n - m] = 0
        C[:, n - m :] = 0
    Q = orth(rng, n)
    return Q @ A @ Q.T, Q @ B, C @ Q.T


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 7), m=st.integers(1, 3), p=st.integers(1, 3))
def test_zeros_invariant_under_transformations(seed, n, m, p):
    rng = np.random.default_rng(seed)
    A, B, C = random_system(rng, n, m, p)
    z = invariant_zeros(A, B, C)
    izs = infinite_zero_structure(A, B, C)
    T, V, W = well_conditioned(rng, n), well_conditioned(rng, m), well_conditioned(rng, p)
    Ti = np.linalg.inv(T)
    A2, B2, C2 = T @ A @ Ti, T @ B @ V, W @ C @ Ti
    assert same_zeros(invariant_zeros(A2, B2, C2), z, rtol=1e-6)
    assert infinite_zero_structure(A2, B2, C2) == izs
    # zeros are invariant under state feedback and output injection too
    Fb, Ho = rng.standard_normal((m, n)), rng.standard_normal((n, p))
    assert same_zeros(invariant_zeros(A + B @ Fb + Ho @ C, B, C), z, rtol=1e-5)
    # and each zero makes the Rosenbrock matrix lose rank
    nr = n + izs.normal_rank
    for lam in z:
        R = np.block([[A - lam * np.eye(n), B], [C, np.zeros((p, m))]])
        s = np.linalg.svd(R, compute_uv=False)
        assert s[nr - 1] <= 1e-6 * s[0]


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 7), m=st.integers(1, 3), structured=st.booleans())
def test_square_invertible_counts(seed, n, m, structured):
    rng = np.random.default_rng(seed)
    m = min(m, n)
    A, B, C = structured_square(rng, n, m) if structured else random_system(rng, n, m, m)
    izs = infinite_zero_structure(A, B, C)
    if izs.normal_rank < m:  # pragma: no cover - rare degenerate draw
        return
    z = invariant_zeros(A, B, C)
    assert len(izs.orders) == m
    assert n == z.size + sum(izs.orders)
    # dim V* = number of finite zeros for a square invertible system, and F carries them
    Z, F, Th = stabilizing_friend(A, B, C)
    assert Z.shape[1] == z.size
    if z.size:
        np.testing.assert_allclose(A @ Z + B @ Th, Z @ F, atol=1e-8 * max(1, np.linalg.norm(A)))
        np.testing.assert_allclose(C @ Z, 0, atol=1e-8 * max(1, np.linalg.norm(C)))
        assert same_zeros(np.linalg.eigvals(F), z, rtol=1e-5)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 7), m=st.integers(1, 3), p=st.integers(1, 3))
def test_vstar_properties(seed, n, m, p):
    rng = np.random.default_rng(seed)
    A, B, C = random_system(rng, n, m, p)
    Z = vstar(A, B, C)
    d = Z.shape[1]
    np.testing.assert_allclose(Z.T @ Z, np.eye(d), atol=1e-12)
    np.testing.assert_allclose(C @ Z, 0, atol=1e-9)
    # controlled invariance: A Z ⊆ im Z + im B
    M = np.hstack([Z, B])
    res = A @ Z - M @ np.linalg.lstsq(M, A @ Z, rcond=None)[0]
    assert np.linalg.norm(res) < 1e-8 * max(1, np.linalg.norm(A))
    # generic dimension: V* = ker C when C B has full row rank
    if p <= min(m, n):
        assert d == n - p
    Z2, F, Th = stabilizing_friend(A, B, C)
    if d:
        np.testing.assert_allclose(A @ Z2 + B @ Th, Z2 @ F, atol=1e-8 * max(1, np.linalg.norm(A)))
        if p < m and p <= n:  # no zeros: every mode is free, so F is Schur
            assert np.max(np.abs(np.linalg.eigvals(F))) < 1


def test_friend_keeps_unstable_zero():
    A = companion([2.0, -1.0, 0.0])
    B = np.array([[0.0], [0.0], [1.0]])
    C = np.array([[-2.0, 1.0, 0.0]])  # zero at 2
    Z, F, Th = stabilizing_friend(A, B, C)
    np.testing.assert_allclose(np.linalg.eigvals(F), [2.0], atol=1e-10)


# ----------------------------------------------------------------------------------------------
# agreement with SLICOT AB08ND
# ----------------------------------------------------------------------------------------------


def _ab08nd(slycot, A, B, C):
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    s = max(m, p, 1)
    ldwork = 2 * (max(s, n) + max(3 * s - 1, n + s)) + 10
    nu, rank, dinfz, _, _, infz, _, _, Af, Bf = slycot.ab08nd(
        n, m, p, A.copy(), B.copy(), C.copy(), np.zeros((p, m)), tol=1e-10, ldwork=ldwork
    )
    z = sla.eigvals(Af[:nu, :nu], Bf[:nu, :nu]) if nu else np.zeros(0, complex)
    orders = tuple(k + 1 for k in range(dinfz) for _ in range(int(infz[k])))
    return z, int(rank), orders


def _rank_by_evaluation(rng, A, B, C) -> int:
    """Independent oracle: the normal rank is the rank of G(z) at generic points z."""
    n = A.shape[0]
    best = 0
    for _ in range(3):
        z = 2.0 * np.exp(2j * np.pi * rng.uniform())
        G = C @ np.linalg.solve(z * np.eye(n) - A, B)
        s = np.linalg.svd(G, compute_uv=False)
        best = max(best, int(np.count_nonzero(s > 1e-8 * max(1.0, s.max(initial=0.0)))))
    return best


def test_agreement_with_slycot_ab08nd():
    slycot = pytest.importorskip("slycot")
    rng = np.random.default_rng(2024)
    kinds = ["square", "non-square", "uncontrollable", "unobservable", "sparse integer"]
    counts = dict.fromkeys(kinds, 0)
    ab08nd_wrong = 0
    for trial in range(400):
        kind = kinds[trial % 5]
        n, m, p = int(rng.integers(1, 8)), int(rng.integers(1, 4)), int(rng.integers(1, 4))
        if kind == "sparse integer":
            A, B, C = (
                rng.integers(-1, 2, shape) * (rng.random(shape) < 0.4) + 0.0 for shape in ((n, n), (n, m), (p, n))
            )
        else:
            if kind == "square":
                p = m
            A, B, C = random_system(rng, n, m, p)
            if kind in ("uncontrollable", "unobservable") and n >= 2:
                k = int(rng.integers(1, n))
                A[k:, :k] = 0
                B[k:] = 0
                if kind == "unobservable":
                    A, B, C = A.T.copy(), C.T.copy(), B.T.copy()
                    m, p = p, m
                Q = orth(rng, n)
                A, B, C = Q @ A @ Q.T, Q @ B, C @ Q.T
        z_ref, rank_ref, orders_ref = _ab08nd(slycot, A, B, C)
        izs = infinite_zero_structure(A, B, C)
        z = invariant_zeros(A, B, C)
        oracle = _rank_by_evaluation(rng, A, B, C)
        assert izs.normal_rank == oracle, (kind, n, m, p)
        if rank_ref != oracle:
            # AB08ND (slycot 0.7.1) misjudges the normal rank of a few exactly structured integer
            # systems, e.g. A=[[-1,0,0],[-1,0,1],[1,0,0]], B=[[0,-1],[1,0],[1,0]], C=[[0,-1,-1],[0,-1,0]]
            # has det G(z) = 2/(z²(z+1)) but AB08ND reports rank 1.
            assert kind == "sparse integer"
            ab08nd_wrong += 1
            continue
        assert izs.normal_rank == rank_ref, (kind, n, m, p)
        assert izs.orders == orders_ref, (kind, n, m, p)
        assert same_zeros(z, z_ref), (kind, n, m, p, z, z_ref)
        counts[kind] += 1
    assert ab08nd_wrong <= 4
    assert all(c == 80 for k, c in counts.items() if k != "sparse integer")
    assert counts["sparse integer"] >= 76


def test_ab08nd_misjudged_case_by_hand():
    A = np.array([[-1.0, 0, 0], [-1, 0, 1], [1, 0, 0]])
    B = np.array([[0, -1.0], [1, 0], [1, 0]])
    C = np.array([[0, -1.0, -1], [0, -1, 0]])
    # y1 - 2 y2 = [0, 1, -1] x has C B = 0 and C A B = [1, 2], independent of the CB row [-1, 0]
    assert infinite_zero_structure(A, B, C) == InfiniteZeroStructure((1, 2), 2)
    assert invariant_zeros(A, B, C).size == 0
    for z in (2.0, 3.0, 10.0):
        G = C @ np.linalg.solve(z * np.eye(3) - A, B)
        assert np.linalg.det(G) == pytest.approx(2 / (z**2 * (z + 1)))
