import numpy as np

from delaysync import Exosystem, Tree, design, random_tree, simulate
from delaysync.analysis import certify, closed_loop_matrix, error_bound, settling_step
from delaysync.simulation import make_groups


def test_closed_loop_matrix_is_the_delay_free_simulation(ex1_agent):
    proto = design(ex1_agent)
    tree = random_tree(7, delay=0, protocol_delay=0, root_delay=0, weight=[0.5, 2], seed=3)
    groups = [(g.agent, g.controller, g.index) for g in make_groups(tree, proto)]
    M = closed_loop_matrix(tree, groups)
    rng = np.random.default_rng(0)
    x0 = {lab: rng.standard_normal(3) for lab in tree.labels}
    res = simulate(tree, proto, Exosystem.for_agent(ex1_agent, np.zeros(3)), 25, initial=x0, record="all")
    w = np.concatenate([np.concatenate([x0[lab], np.zeros(6)]) for lab in tree.labels])
    for k in range(26):
        xs = w.reshape(7, 9)[:, :3]
        assert np.allclose(res.states[k], xs, atol=1e-10 * max(1, np.abs(xs).max()))
        w = M @ w


def test_certificate_numbers(ex1_agent):
    proto = design(ex1_agent)
    tree = Tree.from_edges([(1, 2, 0.5, 3), (2, 3, 4.0, 1)], root_delay=1)
    c = certify(tree, proto)
    assert np.isclose(c["rho_A_minus_BK"], max(abs(np.linalg.eigvals(ex1_agent.A - ex1_agent.B @ proto.K))))
    # d̄_ii = 1 − c_i: root 1/2, weight 0.5 → 2/2.5 = 0.8, weight 4 → 1/3
    assert np.isclose(c["max_dbar_ii"], 0.8) and np.isclose(c["max_dbar_ii_times_rho_A"], 0.8)
    assert c["conditions_met"] and 0.8 - 1e-9 <= c["rho_closed_loop_delay_free"] < 1
    big = random_tree(300, seed=1)
    assert certify(big, proto)["rho_closed_loop_delay_free"] is None  # dense check only for N ≤ 200


def test_settling_step_and_bound():
    ref = np.array([[3.0, 4.0], [0.0, 1.0]])
    assert error_bound(1e-3, ref) == 1e-3 * 6
    e = np.array([np.nan, 1.0, 0.1, 1e-9, 0.5, 1e-9, 1e-10])
    assert settling_step(e, 1e-6, 0) == 5
    assert settling_step(e, 1e-6, 6) == 6  # never before every agent has an error
    assert settling_step(e, 1e-6, 7) is None
    assert settling_step(np.array([1.0, 1.0]), 1e-6, 0) is None
