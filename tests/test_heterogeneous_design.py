"""Tests of Protocol 3 Steps 1–2 (delaysync.heterogeneous): target model and pre-compensators."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st

from delaysync.design import (
    Precompensator,
    Target,
    design_precompensator,
    max_infinite_zero_order,
    remodel_exosystem,
    verify_precompensator,
)
from delaysync.errors import DesignError, ModelError
from delaysync.linalg import invariant_zeros
from delaysync.models import Agent, Exosystem


def rot(t: float) -> np.ndarray:
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


EX2_EXO = Exosystem([[0, 1, 0], [0, 0, 1], [1, -1, 1]], [[1, 0, 0]], [1.0, 0.0, 0.0])

EX2_AGENTS = {
    "1,6": Agent(
        [[0, 0, 1, 0], [0, 0, 0, 1], [0, 2, 1, 1], [1, 1, 1, 0]],
        [[0, 0], [0, 0], [1, 0], [0, 1]],
        [[0, 0, 1, 0]],
        name="agents[1]",
    ),
    "2,7": Agent([[0, 1, 0], [0, 0, 1], [0, 0, 0]], [[0], [0], [1]], [[1, 0, 0]], name="agents[2]"),
    "3,4,8,9": Agent(
        [[0, 0, 0, 1, 0], [0, 1, -1, 0, 1], [0, 1, 0, 0, 0], [0, 0, 1, 0, 0], [1, 1, 0, 0, 1]],
        [[0, 0], [1, 0], [0, 0], [0, 0], [0, 1]],
        [[0, 0, 1, 0, 0]],
        name="agents[3]",
    ),
    "5,10": Agent([[0, 1, 0], [0, 0, 1], [-2, 1, 0]], [[0], [0], [1]], [[1, 0, 0]], name="agents[5]"),
}
EX2_EXPECTED = {"1,6": ((1,), [0.0]), "2,7": ((3,), []), "3,4,8,9": ((2,), [0.0, 0.0]), "5,10": ((3,), [])}

EXOSYSTEMS = {
    "example2": EX2_EXO,
    "oscillator": Exosystem(rot(np.sqrt(2.0)), [[1.0, 0.0]], [1.0, 0.5]),
    "ramp+sinusoid": Exosystem(
        sla.block_diag([[1.0, 1.0], [0.0, 1.0]], rot(1.0)), [[1.0, 0.0, 1.0, 0.0]], [0.0, 1.0, 1.0, 0.0]
    ),
    "two-output": Exosystem(
        sla.block_diag(rot(0.7), [[1.0, 1.0], [0.0, 1.0]], [[-1.0]]),
        [[1, 0, 1, 0, 0], [0, 1, 0, 0, 1]],
        [1.0, -1.0, 0.5, 0.2, 1.0],
    ),
    "rank-deficient C": Exosystem([[0, 1, 0], [0, 0, 1], [1, -1, 1]], [[1, 0, 0], [2, 0, 0]], [1.0, 2.0, 3.0]),
    "two oscillators": Exosystem(sla.block_diag(rot(0.3), rot(2.0)), [[1, 0, 0, 0], [0, 0, 1, 0]], np.ones(4)),
}


def siso_zero_agent(zero: float | complex | None = 0.5, name="agent", Cm=None, numerator=None) -> Agent:
    """(z − zero)/(z³ − z + 2) in controllable canonical form (poles outside the unit disc)."""
    A = [[0, 1, 0], [0, 0, 1], [-2, 1, 0]]
    C = [[-zero, 1.0, 0.0]] if numerator is None else [numerator]
    return Agent(A, [[0], [0], [1]], C, Cm=Cm, name=name)


def mixed_order_agent(name="mimo") -> Agent:
    """2×2 agent with infinite-zero orders (1, 2) and one invariant zero at 0.3."""
    A = [[0.5, 0, 0, 1], [0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0.3]]
    B = [[1, 0], [0, 0], [0, 1], [0, 0]]
    C = [[1, 0, 0, 0], [0, 1, 0, 0]]
    return Agent(A, B, C, name=name)


def random_min_phase_agent(rng, n, m, p, name="random") -> Agent:
    for _ in range(2000):
        A, B, C = rng.standard_normal((n, n)), rng.standard_normal((n, m)), rng.standard_normal((p, n))
        z = invariant_zeros(A, B, C)
        if z.size == 0 or np.max(np.abs(z)) < 0.9:
            return Agent(A, B, C, name=name)
    raise AssertionError("no minimum-phase draw")  # pragma: no cover


def check_target(exo: Exosystem, t: Target) -> None:
    p, r, nq = exo.p, exo.n, t.n_q
    assert t.A.shape == (p * nq, p * nq) and t.B.shape == (p * nq, p) and t.C.shape == (p, p * nq)
    for k in range(nq - 1):
        np.testing.assert_array_equal(t.C @ np.linalg.matrix_power(t.A, k) @ t.B, 0)
    np.testing.assert_array_equal(t.C @ np.linalg.matrix_power(t.A, nq - 1) @ t.B, np.eye(p))
    # det(zI − Ǎ) = z^{p n_q − r} det(zI − A_r)
    expected = np.polymul(np.poly(exo.A), np.r_[1.0, np.zeros(p * nq - r)])
    np.testing.assert_allclose(np.poly(t.A), expected, atol=1e-9)
    scale = max(1.0, np.linalg.norm(t.Pi))
    np.testing.assert_allclose(t.A @ t.Pi, t.Pi @ exo.A, atol=1e-12 * scale)
    np.testing.assert_allclose(t.C @ t.Pi, exo.C, atol=1e-12 * scale)
    np.testing.assert_allclose(t.x0, t.Pi @ exo.x0)
    # the target generates exactly the reference output
    x, xc = exo.x0.copy(), t.x0.copy()
    for _ in range(40):
        np.testing.assert_allclose(t.C @ xc, exo.C @ x, atol=1e-9)
        x, xc = exo.A @ x, t.A @ xc
    assert sum(t.observability_indices) == r
    assert 1.0 <= t.cond_Pi < 1e9


# ----------------------------------------------------------------------------------------------
# Step 1
# ----------------------------------------------------------------------------------------------


def test_example2_target_is_exactly_the_papers():
    agents = [EX2_AGENTS[k] for k in ("1,6", "2,7", "3,4,8,9", "3,4,8,9", "5,10")] * 2
    n_ag = max_infinite_zero_order(agents)
    assert n_ag == 3
    t = remodel_exosystem(EX2_EXO, n_ag)
    assert t.n_q == 3 and t.observability_indices == (3,)
    np.testing.assert_array_equal(t.A, [[0, 1, 0], [0, 0, 1], [1, -1, 1]])
    np.testing.assert_array_equal(t.B, [[0], [0], [1]])
    np.testing.assert_array_equal(t.C, [[1, 0, 0]])
    np.testing.assert_array_equal(t.Pi, np.eye(3))
    assert t.cond_Pi == pytest.approx(1.0)
    check_target(EX2_EXO, t)


@pytest.mark.parametrize("name", list(EXOSYSTEMS))
@pytest.mark.parametrize("n_ag", [1, 3, 5])
def test_remodel_exactness(name, n_ag):
    exo = EXOSYSTEMS[name]
    t = remodel_exosystem(exo, n_ag)
    assert t.n_q == max(n_ag, max(t.observability_indices))
    check_target(exo, t)


def test_remodel_indices_and_user_n_q():
    assert remodel_exosystem(EXOSYSTEMS["two-output"]).observability_indices == (3, 2)
    assert remodel_exosystem(EXOSYSTEMS["rank-deficient C"]).observability_indices == (3, 0)
    assert remodel_exosystem(EXOSYSTEMS["ramp+sinusoid"]).observability_indices == (4,)
    t = remodel_exosystem(EX2_EXO, n_ag=1, n_q=6)
    assert t.n_q == 6
    check_target(EX2_EXO, t)
    assert np.max(np.abs(np.linalg.eigvals(t.A))) == pytest.approx(1.0)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), p=st.integers(1, 3), n_blocks=st.integers(1, 3), n_ag=st.integers(1, 4))
def test_remodel_random_marginally_stable(seed, p, n_blocks, n_ag):
    """Random rotations (and a ±1 mode), mixed by a random basis change, random outputs."""
    rng = np.random.default_rng(seed)
    blocks = [rot(rng.uniform(0.1, 3.0)) for _ in range(n_blocks)] + [np.array([[rng.choice([-1.0, 1.0])]])]
    Ar = sla.block_diag(*blocks)
    r = Ar.shape[0]
    T = np.linalg.qr(rng.standard_normal((r, r)))[0] @ np.diag(rng.uniform(0.7, 1.4, r))
    exo = Exosystem(T @ Ar @ np.linalg.inv(T), rng.standard_normal((p, r)), rng.standard_normal(r))
    t = remodel_exosystem(exo, n_ag)
    check_target(exo, t)


def test_jordan_block_in_random_basis_is_accepted():
    """A triple Jordan block at 1 computes as a ring of radius ~1e-5; it must not count as |λ| > 1."""
    rng = np.random.default_rng(8)
    Ar = sla.block_diag([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]], rot(0.9))
    T = np.linalg.qr(rng.standard_normal((5, 5)))[0] @ np.diag([1.0, 2.0, 0.5, 1.5, 1.0])
    exo = Exosystem(T @ Ar @ np.linalg.inv(T), rng.standard_normal((1, 5)), rng.standard_normal(5))
    assert np.max(np.abs(np.linalg.eigvals(exo.A))) > 1 + 1e-9  # the naive test would reject it
    t = remodel_exosystem(exo, 2)
    assert t.n_q == 5
    check_target(exo, t)
    agent = siso_zero_agent(0.5)
    check_precompensator(agent, t, design_precompensator(agent, t))


def test_exosystem_rejections():
    with pytest.raises(ModelError, match=r"exosystem\.A has eigenvalues outside the closed unit disc"):
        remodel_exosystem(Exosystem([[1.1]], [[1.0]], [1.0]))
    with pytest.raises(ModelError, match=r"ref\.A .*1\.05"):
        remodel_exosystem(Exosystem(1.05 * rot(0.4), [[1.0, 0.0]], [1.0, 0.0], name="ref"))
    with pytest.raises(ModelError, match=r"exosystem\.C does not observe all of exosystem\.A.*dimension 1"):
        remodel_exosystem(Exosystem(np.diag([1.0, -1.0]), [[1.0, 0.0]], [1.0, 1.0]))
    with pytest.raises(DesignError, match=r"n_q = 2 is too small: .* = 3"):
        remodel_exosystem(EX2_EXO, n_ag=1, n_q=2)
    with pytest.raises(DesignError, match=r"n_q = 3 is too small: it must be at least max\(n_ag = 4"):
        remodel_exosystem(EX2_EXO, n_ag=4, n_q=3)


# ----------------------------------------------------------------------------------------------
# Step 2
# ----------------------------------------------------------------------------------------------


def check_precompensator(agent: Agent, target: Target, pre: Precompensator) -> dict:
    A, B, C = agent.A, agent.B, agent.C
    d = pre.Z.shape[1]
    assert pre.A_h.shape == (target.n + d + agent.n,) * 2
    assert pre.C_h.shape == (agent.m, pre.A_h.shape[0]) and pre.D_h.shape == (agent.m, target.p)
    assert pre.B_h.shape == (pre.A_h.shape[0], agent.q) and pre.E_h.shape == (pre.A_h.shape[0], target.p)
    # model-matching equations and the friend
    np.testing.assert_allclose(A @ pre.Pi + B @ pre.Gamma, pre.Pi @ target.A + pre.Z @ pre.G, atol=1e-9)
    np.testing.assert_allclose(C @ pre.Pi, target.C, atol=1e-9)
    np.testing.assert_allclose(B @ pre.Delta, pre.Pi @ target.B + pre.Z @ pre.Hz, atol=1e-9)
    np.testing.assert_allclose(A @ pre.Z + B @ pre.Theta, pre.Z @ pre.F, atol=1e-9)
    np.testing.assert_allclose(C @ pre.Z, 0, atol=1e-9)
    assert max(np.abs(np.linalg.eigvals(A + B @ pre.K))) < 1
    assert max(np.abs(np.linalg.eigvals(A - pre.L @ agent.Cm))) < 1
    res = verify_precompensator(agent, target, pre)
    assert res["tf_deviation"] < 1e-8
    assert res["hidden_spectral_radius"] < 1
    assert res["decoupling"] < 1e-8
    assert res["closed_loop"]["omega_residual"] < 1e-8
    return res


def simulate_compensated(agent: Agent, pre: Precompensator, target: Target, steps: int, seed: int = 1):
    """Agent + pre-compensator driven by random v from random initial states: y − Č x_m → 0."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(agent.n)
    xi = rng.standard_normal(pre.A_h.shape[0])
    errs = []
    for _ in range(steps):
        v = rng.standard_normal(target.p)
        y = agent.C @ x
        errs.append(np.max(np.abs(y - target.C @ xi[: target.n])))
        u = pre.C_h @ xi + pre.D_h @ v
        x, xi = agent.A @ x + agent.B @ u, pre.A_h @ xi + pre.B_h @ (agent.Cm @ x) + pre.E_h @ v
    return np.array(errs)


@pytest.mark.parametrize("key", list(EX2_AGENTS))
def test_example2_precompensators(key):
    agent = EX2_AGENTS[key]
    target = remodel_exosystem(EX2_EXO, 3)
    pre = design_precompensator(agent, target)
    orders, zeros = EX2_EXPECTED[key]
    assert pre.orders == orders
    np.testing.assert_allclose(np.abs(pre.zeros), np.zeros(len(zeros)), atol=1e-7)
    check_precompensator(agent, target, pre)
    errs = simulate_compensated(agent, pre, target, 200)
    assert errs[-1] < 1e-10 * max(1.0, errs[0])


@pytest.mark.parametrize(
    "agent, exo",
    [
        (mixed_order_agent(), "two-output"),
        (mixed_order_agent(), "two oscillators"),
        (random_min_phase_agent(np.random.default_rng(11), 5, 2, 2, "mimo5"), "two-output"),
        (
            Agent(
                np.random.default_rng(12).standard_normal((4, 4)),
                np.random.default_rng(13).standard_normal((4, 3)),
                np.random.default_rng(14).standard_normal((2, 4)),
                name="fat",
            ),
            "two-output",
        ),
        (
            Agent(
                np.random.default_rng(15).standard_normal((5, 5)),
                np.random.default_rng(16).standard_normal((5, 3)),
                np.random.default_rng(17).standard_normal((1, 5)),
                name="fat-siso",
            ),
            "ramp+sinusoid",
        ),
        (siso_zero_agent(0.5), "example2"),
        (siso_zero_agent(-0.8), "ramp+sinusoid"),
        (siso_zero_agent(0.5, Cm=[[-0.5, 1.0, 0.0]]), "oscillator"),
        (
            Agent(
                EX2_AGENTS["1,6"].A,
                EX2_AGENTS["1,6"].B,
                EX2_AGENTS["1,6"].C,
                Cm=[[1, 0, 0, 0], [0, 0, 1, 0]],
                name="partial",
            ),
            "example2",
        ),
        (mixed_order_agent(), "rank-deficient C"),
    ],
    ids=[
        "mimo-orders-1-2",
        "mimo-two-osc",
        "mimo-random",
        "non-square-3x2",
        "non-square-3x1",
        "stable-zero",
        "stable-zero-ramp",
        "output-measurement",
        "partial-measurement",
        "rank-deficient-target",
    ],
)
def test_precompensator_cases(agent, exo):
    target = remodel_exosystem(EXOSYSTEMS[exo], max_infinite_zero_order([agent]))
    pre = design_precompensator(agent, target)
    check_precompensator(agent, target, pre)
    errs = simulate_compensated(agent, pre, target, 300)
    assert errs[-1] < 1e-8 * max(1.0, errs[0])


def test_precompensator_details():
    agent = mixed_order_agent()
    target = remodel_exosystem(EXOSYSTEMS["two-output"], 2)
    pre = design_precompensator(agent, target)
    assert pre.orders == (1, 2)
    np.testing.assert_allclose(pre.zeros, [0.3], atol=1e-12)
    np.testing.assert_allclose(np.linalg.eigvals(pre.F), [0.3], atol=1e-12)
    assert pre.n_xi == target.n + 1 + agent.n
    # larger n_q than needed also works
    target6 = remodel_exosystem(EXOSYSTEMS["two-output"], 2, n_q=5)
    check_precompensator(agent, target6, design_precompensator(agent, target6))
    with pytest.raises(ValueError):
        pre.A_h[0, 0] = 1.0  # read-only


def test_max_infinite_zero_order():
    assert max_infinite_zero_order(EX2_AGENTS.values()) == 3
    assert max_infinite_zero_order([mixed_order_agent()]) == 2
    assert max_infinite_zero_order([EX2_AGENTS["1,6"]]) == 1
    assert max_infinite_zero_order([]) == 0


# ----------------------------------------------------------------------------------------------
# rejections
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ex2_target():
    return remodel_exosystem(EX2_EXO, 3)


def test_reject_non_minimum_phase(ex2_target):
    with pytest.raises(DesignError, match=r"bad: requirement R4 failed: the agent is not minimum phase") as e:
        design_precompensator(siso_zero_agent(2.0, name="bad"), ex2_target)
    msg = str(e.value)
    assert "2+0j" in msg and "no pre-compensator can exist" in msg and "\n" not in msg


def test_reject_zero_on_unit_circle(ex2_target):
    with pytest.raises(DesignError, match=r"z1: requirement R4 failed.*1\+0j.*on or outside the unit circle"):
        design_precompensator(siso_zero_agent(1.0, name="z1"), ex2_target)
    # complex pair e^{±jπ/3}: numerator z² − z + 1
    with pytest.raises(DesignError, match=r"pair: requirement R4 failed.*0\.5\+0\.866j.*0\.5-0\.866j"):
        design_precompensator(siso_zero_agent(name="pair", numerator=[1.0, -1.0, 1.0]), ex2_target)


def test_reject_wrong_output_count(ex2_target):
    with pytest.raises(DesignError, match=r"mimo: requirement R1 failed: the agent has 2 output\(s\) but the target"):
        design_precompensator(mixed_order_agent(), ex2_target)


def test_reject_not_right_invertible():
    target = remodel_exosystem(EXOSYSTEMS["two-output"], 3)
    agent = Agent([[0, 1, 0], [0, 0, 1], [0, 0, 0]], [[0], [0], [1]], [[1, 0, 0], [0, 1, 0]], name="thin")
    with pytest.raises(
        DesignError,
        match=r"thin: requirement R2 failed: the agent is not right-invertible \(normal "
        r"rank 1 < 2 outputs\)",
    ):
        design_precompensator(agent, target)


def test_reject_n_q_too_small():
    target = remodel_exosystem(EXOSYSTEMS["oscillator"], 1)
    assert target.n_q == 2
    with pytest.raises(
        DesignError,
        match=r"agents\[2\]: requirement R3 failed: .*order is 3 > n_q = 2; re-run Step 1 "
        r"with n_q ≥ 3",
    ):
        design_precompensator(EX2_AGENTS["2,7"], target)


def test_reject_undetectable_measurement():
    target = remodel_exosystem(EXOSYSTEMS["oscillator"], 2)
    agent = Agent([[1.5, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], Cm=[[0.0, 1.0]], name="blind")
    with pytest.raises(
        DesignError,
        match=r"blind: requirement R5 failed: \(blind\.Cm, blind\.A\) is not detectable, "
        r"mode\(s\) 1\.5\+0j",
    ):
        design_precompensator(agent, target)
    # the same agent measuring its output is fine
    ok = Agent(agent.A, agent.B, agent.C, Cm=[[1.0, 0.0]], name="ok")
    check_precompensator(ok, target, design_precompensator(ok, target))


def test_reject_assumption_2_1():
    target = remodel_exosystem(EXOSYSTEMS["oscillator"], 2)
    agent = Agent(np.diag([2.0, 0.5]), [[0.0], [1.0]], [[1.0, 1.0]], name="a")
    with pytest.raises(ModelError, match=r"\(a\.A, a\.B\) is not stabilizable: mode\(s\) 2\+0j"):
        design_precompensator(agent, target)
    agent = Agent(np.diag([2.0, 0.5]), [[1.0], [1.0]], [[0.0, 1.0]], name="b")
    with pytest.raises(ModelError, match=r"\(b\.A, b\.C\) is not detectable: mode\(s\) 2\+0j"):
        design_precompensator(agent, target)


# ------------------------------------------------------------------ Protocol 3 in generic form
def test_protocol_3_generic_form_is_the_papers_equations():
    """x_c = (ξ, x̂, χ): pre-compensator (eq. (pre_con)) driven by v = −Kχ, and Protocol 2 on the target."""
    from delaysync import design_heterogeneous, examples

    proto = design_heterogeneous(
        examples.example2_models(),
        examples.example2_exosystem(),
        target=examples.EX2_TARGET,
        K=examples.EX2_K,
        H=examples.EX2_H,
    )
    Ar, Br, Cr = (np.array(examples.EX2_TARGET[k], float) for k in ("A", "B", "C"))
    K, H = np.array(examples.EX2_K), np.array(examples.EX2_H)
    assert np.array_equal(proto.K, K) and np.array_equal(proto.H, H)
    rng = np.random.default_rng(7)
    for agent, pre, g in zip(proto.models, proto.precompensators, proto.controllers_):
        nh = pre.A_h.shape[0]
        xi, xh, chi = rng.standard_normal(nh), rng.standard_normal(3), rng.standard_normal(3)
        zb, zh, z = rng.standard_normal(1), rng.standard_normal(3), rng.standard_normal(agent.q)
        v = -K @ chi
        xi1 = pre.A_h @ xi + pre.B_h @ z + pre.E_h @ v
        xh1 = Ar @ xh - Br @ K @ zh + H @ (zb - Cr @ xh)
        chi1 = Ar @ chi + Br @ v + Ar @ xh - Ar @ zh
        u = pre.C_h @ xi + pre.D_h @ v
        xc = np.concatenate([xi, xh, chi])
        nxt = g.Ac @ xc + g.B1 @ zb + g.B2 @ zh + g.Bz @ z
        assert np.allclose(nxt, np.concatenate([xi1, xh1, chi1]), atol=1e-12), agent.name
        assert np.allclose(g.Fc @ xc, u, atol=1e-12) and np.allclose(g.Hc @ xc, chi)  # u and ξ_shared = χ


# ------------------------------------------------------------------ given targets
EXO1 = Exosystem([[0, 1, 0], [0, 0, 1], [1, -1, 1]], [[1, 0, 0]], [1.0, 0.0, 0.0])
CHAIN_A = [[0, 1, 0], [0, 0, 1], [1, -1, 1]]


@pytest.mark.parametrize(
    "A, B, C, exo, pattern",
    [
        ([[0, 1, 0], [0, 0, 1]], [[0], [1]], [[1, 0, 0]], EXO1, r"matrix protocol\.target\.A must be square"),
        (
            CHAIN_A,
            [[0], [0], [1]],
            [[1, 0, 0], [0, 1, 0]],
            EXO1,
            r"protocol\.target\.C has 2 outputs; the exosystem has 1",
        ),
        (CHAIN_A, [[0, 0], [0, 0], [1, 0]], [[1, 0, 0]], EXO1, r"protocol\.target\.B must have 1 columns"),
        (CHAIN_A, [[0], [0], [0]], [[1, 0, 0]], EXO1, r"must be invertible of uniform rank n_q with p·n_q states"),
        (CHAIN_A, [[1], [0], [0]], [[1, 0, 0]], EXO1, r"must be invertible of uniform rank n_q with p·n_q states"),
        (
            [[0, 1, 0], [0, 0, 1], [0.5, 0, 0]],
            [[0], [0], [1]],
            [[1, 0, 0]],
            EXO1,
            r"does not generate the exosystem's output",
        ),
        (
            np.eye(2),
            [[1, 1], [1, 1]],
            np.eye(2),
            Exosystem(np.eye(2), np.eye(2), [1, 1]),
            r"not of uniform rank: the first non-zero Markov parameter C A\^t B is singular",
        ),
        (CHAIN_A, [[0], [0], ["1"]], [[1, 0, 0]], EXO1, r"matrix protocol\.target\.B must hold numbers, not strings"),
    ],
)
def test_target_from_matrices_rejects(A, B, C, exo, pattern):
    from delaysync.design import target_from_matrices

    with pytest.raises(DesignError, match=pattern):
        target_from_matrices(A, B, C, exo)


def test_target_from_matrices_accepts_the_papers_target():
    from delaysync import examples
    from delaysync.design import target_from_matrices

    t = target_from_matrices(examples.EX2_TARGET["A"], examples.EX2_TARGET["B"], examples.EX2_TARGET["C"], EXO1)
    assert t.n_q == 3 and np.allclose(t.A @ t.Pi, t.Pi @ EXO1.A) and np.allclose(t.C @ t.Pi, EXO1.C)
    assert np.allclose(t.x0, t.Pi @ EXO1.x0)
