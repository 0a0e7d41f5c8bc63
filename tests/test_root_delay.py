"""Issue 10, item 8: the exosystem → root delay κ_1r sizes no buffer.

delaysync 0.1 kept κ_1r + 1 slots of every node's output in a ring (and a κ_1r × N index table):
root_delay = 10⁸ with T = 200 took 63 s and 16.5 GB before saying the horizon was too short. The
root's input y_r(k − κ_1r) is now a lookup in the exosystem's trajectory, in both engines.
Memory is measured with tracemalloc (numpy's buffers are traced), never with a clock.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from delaysync import Agent, Exosystem, Tree, design, simulate

from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K, HAVE_NUMBA
from reference_loop import reference_simulation

XR0 = np.array([0.3, 0.1, 0.1])
ENGINES = ["numpy", pytest.param("compiled", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="needs numba"))]


def _tree(root_delay: int) -> Tree:
    return Tree.from_edges([(1, 2, 1.0, 3, 2), (1, 3, 1.0, 2), (2, 4, 0.5, 1, 1)], root=1, root_delay=root_delay)


def _run(root_delay: int, steps: int, engine: str, **kw):
    agent = Agent(EX1_A, EX1_B, EX1_C)
    proto = design(agent, K=EX1_K, H=EX1_H)
    return simulate(_tree(root_delay), proto, Exosystem.for_agent(agent, XR0), steps, engine=engine, **kw)


def _peak(fn) -> tuple[object, int]:
    tracemalloc.start()
    try:
        out = fn()
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.fixture(autouse=True)
def _warm(request):
    """Load the kernels (and numba's own start-up allocations) before anything is measured."""
    if "engine" in request.fixturenames and request.getfixturevalue("engine") == "compiled":
        _run(0, 10, "compiled")


@pytest.mark.parametrize("engine", ENGINES)
def test_a_root_delay_beyond_the_horizon_is_told_at_once(engine):
    res, peak = _peak(lambda: _run(10**8, 200, engine))
    s = res.summary()
    s = s.to_dict() if hasattr(s, "to_dict") else s
    assert not s["synchronized"]
    assert "shorter than the longest path delay" in s["message"]
    assert np.all(np.isnan(res.errors_final))  # κ_ir > T for every agent: no error yet
    assert peak < 5 * 2**20, peak  # a ring of 10⁸ slots would be ≥ 3 GB


@pytest.mark.parametrize("engine", ENGINES)
def test_a_long_root_delay_adds_no_ring_beyond_the_trajectory(engine):
    """T ≥ κ_1r: the run holds x_r(0..T) (O(T)), and κ_1r adds nothing on top of it."""
    # the numpy engine steps in Python, ~50x slower under tracemalloc: 2·10⁴ steps (8 min at 2·10⁵)
    R, T, limit = (200_000, 200_040, 2**20) if engine == "compiled" else (20_000, 20_040, 2**19)
    _, base = _peak(lambda: _run(0, T, engine))
    res, peak = _peak(lambda: _run(R, T, engine))
    assert peak - base < limit, (base, peak)  # a ring of R slots for 5 nodes: ≥ 40·R bytes on y alone
    assert np.all(np.isfinite(res.errors_final))


@pytest.mark.parametrize("history", ["zero", "initial"])
@pytest.mark.parametrize("engine", ENGINES)
def test_the_root_reads_the_delayed_exosystem_output(engine, history):
    """Against the independent per-agent loop (plain histories, no rings), κ_1r > every other delay."""
    R, T = 37, 90
    rng = np.random.default_rng(3)
    tree = _tree(R)
    x0 = {lab: rng.standard_normal(3) for lab in tree.labels}
    res = _run(R, T, engine, initial=x0, history=history, record="all")
    edges = {
        tree.labels[i]: (
            tree.labels[tree.parent[i]],
            float(tree.weight[i]),
            int(tree.delay[i]),
            int(tree.protocol_delay[i]),
        )
        for i in range(1, tree.n_agents)
    }
    x, _ = reference_simulation(edges, 1, R, EX1_A, EX1_B, EX1_C, EX1_K, EX1_H, XR0, x0, T, history=history)
    for i, lab in enumerate(tree.labels):
        want = np.array(x[lab])
        assert np.allclose(res.states[:, i, :], want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
