"""Issue 10, item 7: Assumption 1 (|λ| ≤ 1) decided by the structure of the eigenvalues.

delaysync 0.1 merged computed eigenvalues closer than 1e-4 and judged their mean, so it accepted
diag(1.00004, 0.99996) (ρ = 1.00004) and printed a scalar 1.000000002 as "1".
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from delaysync.errors import ModelError
from delaysync.models import Agent, Exosystem, outside_unit_disc


def _agent(A):
    A = np.asarray(A, float)
    n = A.shape[0]
    return Agent(A=A, B=np.eye(n), C=np.eye(n))


@pytest.mark.parametrize(
    ("A", "modulus"),
    [
        (np.diag([1.00004, 0.99996]), "1.00004"),
        ([[1.000000002]], "1.000000002"),
        (np.diag([1 + 1e-6, 1 - 1e-6]), "1.000001"),
        (np.diag([1.0003, 0.9999, 0.9999, 0.9999]), "1.0003"),
        (np.diag([-1.00004, -0.99996]), "1.00004"),
    ],
)
def test_an_eigenvalue_just_outside_the_disc_is_refused_with_its_true_modulus(A, modulus):
    with pytest.raises(ModelError, match=r"outside the closed unit disc") as exc:
        _agent(A).check_homogeneous()
    assert f"max |λ| = {modulus})" in str(exc.value)


def test_the_exosystem_check_uses_the_same_rule():
    ex = Exosystem(A=np.diag([1.00004, 0.99996]), C=[[1.0, 1.0]], x0=[1.0, 1.0])
    with pytest.raises(ModelError, match=r"max \|λ\| = 1\.00004\)"):
        ex.check_heterogeneous()


def _jordan_real(lam: complex, m: int, shift: float = 0.0) -> np.ndarray:
    """Real Jordan form of an m-fold eigenvalue λ (1×1 or 2×2 rotation blocks chained by identities);
    the first diagonal block is scaled by 1 + shift (one eigenvalue, or a conjugate pair, moved radially)."""
    if abs(lam.imag) < 1e-12:
        blk = np.array([[lam.real]])
    else:
        r, th = abs(lam), np.angle(lam)
        blk = r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    b = blk.shape[0]
    J = np.zeros((b * m, b * m))
    for k in range(m):
        J[b * k : b * k + b, b * k : b * k + b] = blk * ((1 + shift) if k == 0 else 1.0)
        if k + 1 < m:
            J[b * k : b * k + b, b * k + b : b * k + 2 * b] = np.eye(b)
    return J


def test_jordan_blocks_on_the_circle_are_accepted():
    for J in (
        [[1.0, 1.0], [0.0, 1.0]],
        _jordan_real(1, 4),
        _jordan_real(-1, 4),
        _jordan_real(np.exp(0.7j), 3),
        _jordan_real(1j, 2),
    ):
        assert outside_unit_disc(np.asarray(J)).size == 0


_POINT = st.one_of(
    st.sampled_from([1.0, -1.0]).map(complex),
    st.floats(0.05, 3.1).map(lambda th: complex(np.exp(1j * th))),
)


@st.composite
def _marginal(draw, shift: float = 0.0):
    """S · blkdiag(Jordan blocks on the unit circle, a stable part) · S⁻¹, cond(S) ≤ 100."""
    lam = draw(_POINT)
    m = draw(st.integers(1, 4 if lam.imag == 0 else 3))
    blocks = [_jordan_real(lam, m, shift)]
    if draw(st.booleans()):
        lam2 = draw(_POINT)
        blocks.append(_jordan_real(lam2, draw(st.integers(1, 2))))
    stable = draw(st.lists(st.floats(-0.9, 0.9), max_size=2))
    blocks += [np.array([[v]]) for v in stable]
    n = sum(b.shape[0] for b in blocks)
    J = np.zeros((n, n))
    i = 0
    for b in blocks:
        J[i : i + b.shape[0], i : i + b.shape[0]] = b
        i += b.shape[0]
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    S = Q * np.exp(rng.uniform(np.log(0.1), np.log(10.0), n))
    return S @ J @ np.linalg.inv(S), lam, shift


@settings(max_examples=300, deadline=None, derandomize=True)
@given(case=_marginal())
def test_similar_jordan_blocks_at_unit_modulus_points_are_accepted(case):
    A, _, _ = case
    assert outside_unit_disc(A).size == 0, np.linalg.eigvals(A)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(data=st.data())
def test_a_jordan_block_pushed_out_by_1e_6_or_more_is_refused(data):
    shift = data.draw(st.sampled_from([1e-6, 3e-6, 1e-5, 1e-4, 1e-2]))
    A, lam, _ = data.draw(_marginal(shift=shift))
    out = outside_unit_disc(A)
    assert out.size, np.linalg.eigvals(A)
    # the reported values are cluster means; the clusters at λ average to λ(1 + shift/multiplicity)
    assert np.max(np.abs(out)) >= 1 + shift / A.shape[0] * 0.99
