import numpy as np
import pytest
import scipy.linalg as sla

from delaysync import Exosystem, Tree, design, random_tree, simulate
from delaysync.analysis import certify, error_bound, settling_step
from delaysync.closedloop import closed_loop_matrix, local_loop, make_groups

from conftest import EX1_A, EX1_B, EX1_C
from reference_loop import reference_simulation


def protocol2_by_hand(A, B, C, K, H, c):
    """Agent + Protocol 2 (paper eq. (pscps)) on (x, x̂, χ), written out from the equations.

    With ζ̄ = c (C x − y_par), ζ̂ = c (χ − χ_par):
        x⁺ = A x − B K χ
        x̂⁺ = A x̂ − B K ζ̂ + H (ζ̄ − C x̂)   = c H C x + (A − H C) x̂ − c B K χ  − c H y_par + c B K χ_par
        χ⁺ = A χ − B K χ + A x̂ − A ζ̂     = A x̂ + (A − B K − c A) χ          + c A χ_par
    Returns (M_c, P) with P the map of (y_par, χ_par).
    """
    n, p = A.shape[0], C.shape[0]
    Z = np.zeros((n, n))
    M = np.block([[A, Z, -B @ K], [c * H @ C, A - H @ C, -c * B @ K], [Z, A, A - B @ K - c * A]])
    P = np.block([[np.zeros((n, p)), Z], [-c * H, c * B @ K], [np.zeros((n, p)), c * A]])
    return M, P


@pytest.mark.parametrize("c", [0.5, 0.2, 2 / 3])
def test_local_loop_is_protocol_2_written_out(ex1_agent, c):
    proto = design(ex1_agent)
    Mc, N, O = local_loop(ex1_agent, proto.controller, c)
    M_hand, P_hand = protocol2_by_hand(EX1_A, EX1_B, EX1_C, proto.K, proto.H, c)
    assert np.allclose(Mc, M_hand, atol=1e-12)
    assert np.allclose(-c * N, P_hand, atol=1e-12)  # the parent's (y, ξ = χ) enter through −c N
    assert np.allclose(O[:1, :3], EX1_C) and np.allclose(O[1:, 6:], np.eye(3))  # (y, ξ) = (C x, χ)


def test_closed_loop_matrix_is_the_papers_delay_free_loop(ex1_agent):
    """Powers of the dense closed loop against the independent per-agent loop of tests/reference_loop.py."""
    proto = design(ex1_agent)
    tree = random_tree(7, delay=0, protocol_delay=0, root_delay=0, weight=[0.5, 2], seed=3)
    M = closed_loop_matrix(tree, make_groups(tree, proto))
    rng = np.random.default_rng(0)
    x0 = {lab: rng.standard_normal(3) for lab in tree.labels}
    edges = {tree.labels[i]: (tree.labels[tree.parent[i]], float(tree.weight[i]), 0, 0) for i in range(1, 7)}
    x, _ = reference_simulation(edges, tree.labels[0], 0, EX1_A, EX1_B, EX1_C, proto.K, proto.H, np.zeros(3), x0, 25)
    w = np.concatenate([np.concatenate([x0[lab], np.zeros(6)]) for lab in tree.labels])
    for k in range(26):
        for i, lab in enumerate(tree.labels):
            assert np.allclose(w[9 * i : 9 * i + 3], x[lab][k], atol=1e-10 * max(1.0, np.abs(w).max()))
        w = M @ w


def test_certificate_numbers_against_scipy_and_the_paper(ex1_agent):
    proto = design(ex1_agent)
    A, B, C = EX1_A, EX1_B, EX1_C
    # K and H are the unit-weight DARE gains, solved here straight from scipy
    P = sla.solve_discrete_are(A, B, np.eye(3), np.eye(1))
    assert np.allclose(proto.K, sla.solve(np.eye(1) + B.T @ P @ B, B.T @ P @ A), atol=1e-10)
    tree = Tree.from_edges([(1, 2, 0.5, 3), (2, 3, 4.0, 1)], root_delay=1)
    c = certify(tree, proto)
    rho_bk = max(abs(sla.eigvals(A - B @ proto.K)))
    rho_hc = max(abs(sla.eigvals(A - proto.H @ C)))
    assert c.rho_A_minus_BK == pytest.approx(rho_bk, rel=1e-12) and c.rho_A_minus_HC == pytest.approx(rho_hc, rel=1e-12)
    assert c.rho_A == pytest.approx(1.0, abs=1e-12)  # eigenvalues 0.5 and e^{±iπ/6}
    # d̄_ii = 1 − c_i = 2/(2 + a): root 1/2, weight 0.5 → 0.8, weight 4 → 1/3
    assert c.max_dbar_ii == pytest.approx(0.8) and c.max_dbar_ii_times_rho_A == pytest.approx(0.8)
    # delay-free, the loop is block triangular in a tree: its modes are those of each agent's own loop
    modes = np.concatenate(
        [sla.eigvals(protocol2_by_hand(A, B, C, proto.K, proto.H, ci)[0]) for ci in (0.5, 0.5 / 2.5, 4 / 6)]
    )
    assert c.rho_network == pytest.approx(max(abs(modes)), rel=1e-9)
    # ... which are A − BK, A − HC and d̄_ii A (the paper's proof of Theorem 2)
    assert c.rho_network == pytest.approx(max(rho_bk, rho_hc, 0.8), rel=1e-9)
    assert c.distinct_local_loops == 3
    assert c.conditions_met
    d = c.to_dict()
    assert list(d) == [
        "rho_A",
        "rho_A_minus_BK",
        "rho_A_minus_HC",
        "max_dbar_ii",
        "max_dbar_ii_times_rho_A",
        "rho_network",
        "distinct_local_loops",
        "conditions_met",
        "network",
    ]
    assert c["conditions_met"] is True and "rho_A_minus_HC" in c  # read like the 0.1 dict
    big = random_tree(300, seed=1)  # exact for any N (0.1 formed a dense matrix for N ≤ 200 only)
    assert certify(big, proto).rho_network == pytest.approx(max(rho_bk, rho_hc, 2 / 3), rel=1e-9)  # c = 1/3
    assert "rho_closed_loop_delay_free" not in certify(big, proto).to_dict()


def _settling_by_hand(max_error, bound, first):
    """First k ≥ first with max_error[j] ≤ bound for every j ≥ k: a plain backwards scan."""
    k = len(max_error)
    while k > first and max_error[k - 1] <= bound:
        k -= 1
    return k if k < len(max_error) else None


def test_simulation_verdict_against_hand_computation(ex1_agent):
    """The verdict's numbers from their definitions (SPEC §5, §7), not from the code that made them."""
    proto = design(ex1_agent)
    tree = random_tree(5, delay=[0, 2], seed=1)
    xr0 = np.array([0.3, 0.1, 0.1])
    T = 150
    res = simulate(tree, proto, Exosystem.for_agent(ex1_agent, xr0), T, record_errors=True)
    v = res.verdict
    # the bound: tolerance · (1 + max_k ‖x_r(k)‖), x_r(k) = A^k x_r(0)
    xr = [xr0]
    for _ in range(T):
        xr.append(ex1_agent.A @ xr[-1])
    bound = 1e-6 * (1 + max(np.linalg.norm(x) for x in xr))
    assert v.bound == pytest.approx(bound, rel=1e-12)
    assert res.summary()["error_bound"] == pytest.approx(bound, rel=1e-12)
    # the settling step: first k from which every agent's recorded error stays within the bound
    first = int(tree.path_delays.max())
    per_step = np.nanmax(np.where(np.isnan(res.errors), -np.inf, res.errors), axis=1)
    s = _settling_by_hand(per_step, bound, first)
    assert s is not None and v.settling_step == s and res.summary()["settling_step"] == s
    # synchronized: T covers the information horizon (here max over paths of Σ max(κ, κ̂)) plus the window,
    # w = max(10, depth + 1, ⌈ln(peak/bound)/ln(1/ρ)⌉), ρ = max(ρ(A−BK), ρ(A−HC), max(1 − c_i)·ρ(A))
    eig = lambda M: max(abs(np.linalg.eigvals(M)))  # noqa: E731
    c = np.array([0.5] + [w / (2 + w) for w in tree.weight[1:]])
    A, B, C = ex1_agent.A, ex1_agent.B, ex1_agent.C
    rho = max(eig(A - B @ proto.K), eig(A - proto.H @ C), max(1 - c) * eig(A))
    peak = float(np.nanmax(res.errors))
    w = max(10, int(tree.depth) + 1, int(np.ceil(np.log(peak / bound) / np.log(1 / rho))))
    H = max(_path_sum(tree, i) for i in range(tree.n_agents))
    assert v.information_horizon == H and v.window == w
    assert v.synchronized is (T >= max(s, H) + w) is True
    assert v.status == "synchronized" and v.transient_peak == peak


def _path_sum(tree, i):
    """κ_1r + Σ max(κ, κ̂) along agent i's path, walking parents one by one."""
    total = 0
    while i != 0:
        total += max(int(tree.delay[i]), int(tree.protocol_delay[i]))
        i = int(tree.parent[i])
    return total + int(tree.root_delay)


def test_settling_step_and_bound():
    ref = np.array([[3.0, 4.0], [0.0, 1.0]])
    assert error_bound(1e-3, ref) == 1e-3 * 6
    e = np.array([np.nan, 1.0, 0.1, 1e-9, 0.5, 1e-9, 1e-10])
    assert settling_step(e, 1e-6, 0) == 5
    assert settling_step(e, 1e-6, 6) == 6  # never before every agent has an error
    assert settling_step(e, 1e-6, 7) is None
    assert settling_step(np.array([1.0, 1.0]), 1e-6, 0) is None
