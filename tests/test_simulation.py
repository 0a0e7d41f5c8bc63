import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from delaysync import Agent, Exosystem, Tree, design, random_tree, simulate
from delaysync.io import load_scenario
from delaysync.models import spectral_radius

from conftest import EX1_A, random_assumption1_agent
from reference_loop import reference_simulation


@pytest.mark.parametrize("case", [1, 2, 3])
def test_paper_example1_cases_synchronize(case):
    sc = load_scenario(f"paper-ex1-case{case}")
    res = sc.simulate()
    assert res.synchronized and res.max_error_final < 1e-12
    assert res.settling_step is not None and res.settling_step < 150
    # the error really decays: large early, tiny late
    assert np.nanmax(res.max_error[:20]) > 1e-2
    assert res.n_agents == {1: 3, 2: 5, 3: 10}[case]


@pytest.mark.parametrize("history", ["zero", "initial"])
@pytest.mark.parametrize("full", [False, True])
def test_agrees_with_an_independent_per_agent_loop(history, full, ex1_agent):
    rng = np.random.default_rng(7)
    agent = Agent(ex1_agent.A, ex1_agent.B, np.eye(3)) if full else ex1_agent
    proto = design(agent)
    edges = {2: (1, 1.0, 3, 2), 3: (1, 0.5, 0, 4), 4: (3, 2.0, 5, 0), 5: (3, 1.5, 1, 1), 6: (2, 3.0, 2, 7)}
    tree = Tree.from_edges([(p, ch, w, d, dh) for ch, (p, w, d, dh) in edges.items()], root=1, root_delay=2)
    x0 = {lab: rng.standard_normal(3) for lab in tree.labels}
    T = 60
    xr0 = [0.3, 0.1, 0.1]
    res = simulate(
        tree, proto, Exosystem.for_agent(agent, xr0), T, initial=x0, history=history, record="all", record_errors=True
    )
    x, xr = reference_simulation(edges, 1, 2, agent.A, agent.B, agent.C, proto.K, proto.H, xr0, x0, T, history)
    pd = dict(zip(tree.labels, tree.path_delays))
    for r, lab in enumerate(res.recorded_labels):
        ref = np.array(x[lab])
        assert np.max(np.abs(res.states[:, r, :] - ref)) <= 1e-10 * max(1, np.max(np.abs(ref)))
        e = np.array([np.linalg.norm(x[lab][k] - xr[k - pd[lab]]) if k >= pd[lab] else np.nan for k in range(T + 1)])
        col = res.errors[:, tree.index(lab)]
        assert np.array_equal(np.isnan(col), np.isnan(e))
        assert np.nanmax(np.abs(col - e)) <= 1e-10 * max(1, np.nanmax(e))


def _delay_case(data):
    seed = data.draw(st.integers(0, 10**6))
    rng = np.random.default_rng(seed)
    full = data.draw(st.booleans())
    agent = random_assumption1_agent(rng, full_state=full)
    N = data.draw(st.integers(1, 250))
    maxd = data.draw(st.integers(0, 30))
    return agent, N, maxd, seed


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_one_design_synchronizes_random_trees_with_random_delays(data):
    agent, N, maxd, seed = _delay_case(data)
    proto = design(agent)  # made before any network exists
    tree = random_tree(
        N, delay=[0, maxd], protocol_delay=[0, maxd], root_delay=int(seed % (maxd + 1)), weight=[0.5, 3.0], seed=seed
    )
    ex = Exosystem.for_agent(agent, np.random.default_rng(seed + 1).standard_normal(agent.n))
    # the slowest delay-free mode is that of A − BK, A − HC or d̄_ii A (d̄_ii ≤ 0.8 for weights ≥ 0.5): run long
    # enough for it to decay by e^-30, plus the path delays and a margin per hop
    rho = max(spectral_radius(agent.A - agent.B @ proto.K), 0.8)
    if proto.H is not None:
        rho = max(rho, spectral_radius(agent.A - proto.H @ agent.C))
    T = int(tree.path_delays.max()) + 40 * tree.depth + 150 + int(30 / -np.log(rho))
    res = simulate(tree, proto, ex, T, seed=seed, tolerance=1e-6)
    assert res.synchronized, (res.message, tree.depth, res.max_error_final, res.bound)
    # synchronizing is not enough (the protocol is scale-free: a wrong c_i or delay still converges):
    # the first steps must be those of the independent per-agent loop written from the paper's equations
    _assert_matches_reference_loop(tree, agent, proto, ex.x0, seed)


def _assert_matches_reference_loop(tree, agent, proto, xr0, seed, steps=40):
    """States of a short run (the prefix of any longer one) against tests/reference_loop.py, label by label."""
    rng = np.random.default_rng(seed + 2)
    x0 = {lab: rng.standard_normal(agent.n) for lab in tree.labels}
    labels = list(tree.labels)
    labels = labels[:: max(1, len(labels) // 12)]  # a spread of agents, root first
    res = simulate(tree, proto, Exosystem.for_agent(agent, xr0), steps, initial=x0, record=labels, engine="numpy")
    edges = {ch: (par, w, d, dh) for par, ch, w, d, dh in tree.edges()}
    x, _ = reference_simulation(
        edges, tree.root, tree.root_delay, agent.A, agent.B, agent.C, proto.K, proto.H, xr0, x0, steps
    )
    for r, lab in enumerate(res.recorded_labels):
        ref = np.array(x[lab])
        assert np.max(np.abs(res.states[:, r, :] - ref)) <= 1e-9 * max(1.0, np.max(np.abs(ref))), lab


def test_the_error_uses_the_path_delays(ex1_agent):
    # the reference of Example 1 rotates by pi/6 per step (period 12): use a non-periodic
    # reference instead, a rotation at an irrational angle plus a ramp (Jordan block at 1)
    th = np.sqrt(2)
    A = np.array([[np.cos(th), -np.sin(th), 0, 0], [np.sin(th), np.cos(th), 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]])
    B = np.array([[1.0], [0.0], [0.0], [1.0]])
    C = np.array([[1.0, 0, 1, 0]])
    agent = Agent(A, B, C)
    proto = design(agent)
    tree = Tree.from_edges([(1, 2, 1.0, 3, 1), (2, 3, 1.0, 4, 6), (1, 4, 1.0, 2, 2)], root_delay=2)
    ex = Exosystem.for_agent(agent, [1.0, 0.0, 0.5, 0.1])
    res = simulate(tree, proto, ex, 400, record="all")
    assert res.synchronized
    # recompute errors with path delays shifted by one step: no longer converges
    pd = dict(zip(tree.labels, tree.path_delays))
    for r, lab in enumerate(res.recorded_labels):
        k = np.arange(pd[lab] + 1, 401)
        right = np.linalg.norm(res.states[k, r] - res.reference[k - pd[lab]], axis=1)
        wrong = np.linalg.norm(res.states[k, r] - res.reference[k - pd[lab] - 1], axis=1)
        assert right[-1] < 1e-8 and wrong[-50:].min() > 1e-2


def test_horizon_shorter_than_path_delay_is_not_synchronized(ex1_protocol, ex1_agent):
    tree = Tree.from_edges([(1, 2, 1.0, 50)], root_delay=2)
    res = simulate(tree, ex1_protocol, Exosystem.for_agent(ex1_agent, [1, 0, 0]), 30)
    assert not res.synchronized and "shorter than the longest path delay" in res.message
    assert np.isnan(res.errors_final[1]) and res.summary()["errors_final"]["2"] is None


def test_default_memory_does_not_grow_with_N_times_T(ex1_protocol, ex1_agent):
    from delaysync.simulation import estimate_memory

    a = estimate_memory(1000, 100, 3, 6, 1, 3, 10, 10)
    b = estimate_memory(1000, 100_000, 3, 6, 1, 3, 10, 10)
    assert b - a < 100_000 * 100  # only the O(T) reference grows with T
    # the default record="auto" keeps a readable subset (at most 12 agents above 50), never N × T
    res = simulate(random_tree(500, delay=[1, 3], seed=1), ex1_protocol, Exosystem.for_agent(ex1_agent, [1, 0, 0]), 100)
    assert res.errors is None and res.max_error.shape == (101,)
    assert res.states is not None and res.states.shape[:2] == (101, 12)


def test_initial_states_seeded_and_explicit(ex1_protocol, ex1_agent):
    tree = random_tree(20, delay=[1, 3], seed=1)
    ex = Exosystem.for_agent(ex1_agent, [1, 0, 0])
    r1 = simulate(tree, ex1_protocol, ex, 50, seed=3, record=[1])
    r2 = simulate(tree, ex1_protocol, ex, 50, seed=3, record=[1])
    r3 = simulate(tree, ex1_protocol, ex, 50, seed=4, record=[1])
    assert np.array_equal(r1.states, r2.states) and not np.array_equal(r1.states, r3.states)
    r4 = simulate(tree, ex1_protocol, ex, 5, initial={1: [1.0, 2.0, 3.0]}, record=[1])
    assert np.array_equal(r4.states[0, 0], [1.0, 2.0, 3.0])
    assert np.allclose(r4.states[1, 0], EX1_A @ [1.0, 2.0, 3.0])  # controller starts at 0 → u(0) = 0
