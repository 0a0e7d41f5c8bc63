"""Issue 19: the subtree engine (preorder pieces with inflow rows) and compact trees.

The subtree engine must give bit for bit the compiled engine's results for any cut of the tree
into pieces (tiny pieces here, so that many agents read a parent from an earlier piece), and agree
with the time-major numpy engine (a different code path) to rounding. A compact tree (int32 parents,
uint8 delays, a broadcast unit weight) must equal the same tree stored the 0.2 way, array for array,
and run to the same bits.
"""

import numpy as np
import pytest

from delaysync import Agent, Exosystem, design, random_tree, simulate
from delaysync.analysis.cascade import rho_network
from delaysync.analysis.horizon import information_horizon
from delaysync.closedloop import make_groups
from delaysync.errors import ModelError
from delaysync.network import generators, path_tree, star_tree
from delaysync.network import tree as tree_mod
from delaysync.simulation.engines import subtree

from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K

KEYS = ("errors_final", "max_error", "errors", "states", "outputs")

pytest.importorskip("numba")


@pytest.fixture
def ex1():
    protocol = design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H)
    return protocol, Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])


def _both(monkeypatch, tree, protocol, exo, steps, piece, **kw):
    """The compiled run and the subtree run (pieces of ``piece`` agents) of the same problem."""
    rec = kw.pop("record", [tree.labels[0], tree.labels[-1]])
    a = simulate(tree, protocol, exo, steps, engine="compiled", record=rec, record_errors=True, **kw)
    monkeypatch.setattr(subtree, "PIECE_AGENTS", piece)
    b = simulate(tree, protocol, exo, steps, engine="subtree", record=rec, record_errors=True, **kw)
    assert b.engine == "subtree"
    return a, b


def _same_bits(a, b):
    for k in KEYS:
        x, y = getattr(a, k), getattr(b, k)
        assert np.array_equal(x, y, equal_nan=True), k
    assert (a.settling_step, a.synchronized, a.message) == (b.settling_step, b.synchronized, b.message)


@pytest.mark.parametrize(
    "make, piece, history",
    [
        (lambda: random_tree(1500, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=3), 97, "zero"),
        (lambda: path_tree(300, delay=[0, 4], protocol_delay=[2, 5], root_delay=1, seed=2), 31, "initial"),
        (lambda: star_tree(400, delay=[1, 3], root_delay=0, seed=4), 50, "zero"),
        (lambda: random_tree(800, delay=[0, 6], weight=[0.5, 2.0], seed=5), 800, "initial"),
    ],
)
def test_subtree_bitwise_compiled(monkeypatch, ex1, make, piece, history):
    protocol, exo = ex1
    a, b = _both(monkeypatch, make(), protocol, exo, 120, piece, history=history)
    _same_bits(a, b)


@pytest.mark.parametrize("ahead", [False, True])
def test_subtree_pieces_planned_ahead_or_in_turn(monkeypatch, ex1, ahead):
    """Planning the next piece on a thread while the kernels run (or not) gives the compiled run's bits."""
    protocol, exo = ex1
    monkeypatch.setattr(subtree, "PLAN_AHEAD", ahead)
    tree = random_tree(2000, delay=[1, 8], protocol_delay=[0, 6], root_delay=2, seed=8)
    a, b = _both(monkeypatch, tree, protocol, exo, 90, 211, history="initial")
    _same_bits(a, b)


def test_subtree_heterogeneous_bitwise_and_numpy(monkeypatch):
    from pathlib import Path

    from delaysync.io import parse_scenario

    text = (Path(__file__).resolve().parents[1] / "benchmarks" / "million_hetero.toml").read_text()
    sc = parse_scenario(text.replace("agents = 1000000", "agents = 600"))
    proto = sc.design()
    a, b = _both(monkeypatch, sc.tree, proto, sc.exosystem, 80, 53, models=sc.models_arg(), record=[1, 600])
    _same_bits(a, b)
    c = simulate(sc.tree, proto, sc.exosystem, 80, models=sc.models_arg(), engine="numpy")
    peak = np.nanmax(c.max_error)
    assert np.nanmax(np.abs(c.errors_final - b.errors_final)) <= 1e-12 * max(peak, 1.0)


def test_subtree_inflow_rows_stay_few(monkeypatch, ex1):
    """A path cut into pieces hands one row from piece to piece (not one per ancestor)."""
    protocol, exo = ex1
    tree = path_tree(200, delay=2, root_delay=1)
    groups = make_groups(tree, protocol)
    from delaysync.simulation import initial_states
    from delaysync.simulation.engines import EngineInput

    xr = exo.trajectory(0, 31)
    inp = EngineInput(tree, groups, initial_states(tree, groups, None, 0, 1.0), xr, xr @ exo.C.T, 30, False)
    out = subtree.run(inp, piece=17, threads=1)
    assert out.extra["max_inflow_rows"] == 1 and out.extra["pieces"] == 12


def test_preorder_is_depth_first():
    """Independent check: a recursive depth-first walk with children in index order."""
    t = random_tree(300, seed=9)
    order, pos, last = subtree.preorder(t.parent)
    kids = {i: [] for i in range(t.n_agents)}
    for i in range(1, t.n_agents):
        kids[int(t.parent[i])].append(i)
    walk = []

    def visit(u):
        walk.append(u)
        for c in kids[u]:
            visit(c)

    visit(0)
    assert order.tolist() == walk
    assert np.array_equal(pos[order], np.arange(t.n_agents))
    for u in range(t.n_agents):
        assert last[u] == (pos[kids[u][-1]] if kids[u] else -1)


@pytest.fixture
def compact(monkeypatch):
    """Trees from 2 agents on are stored compact."""
    monkeypatch.setattr(tree_mod, "COMPACT_MIN_AGENTS", 2)
    monkeypatch.setattr(generators, "COMPACT_MIN_AGENTS", 2)


@pytest.mark.parametrize(
    "kw",
    [
        dict(delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=1),
        dict(delay=[0, 300], seed=3, weight=[0.5, 2.0]),
        dict(delay=4, seed=5, weight=2.0),
    ],
)
def test_compact_tree_equals_plain(monkeypatch, kw, ex1):
    plain = random_tree(3000, **kw)
    monkeypatch.setattr(tree_mod, "COMPACT_MIN_AGENTS", 2)
    monkeypatch.setattr(generators, "COMPACT_MIN_AGENTS", 2)
    small = random_tree(3000, **kw)
    assert small.parent.dtype == np.int32 and small.delay.dtype.itemsize <= 2
    assert (small.weight.strides == (0,)) == (kw.get("weight", 1.0) == 1.0)
    for f in ("parent", "delay", "protocol_delay", "weight", "path_delays", "depths", "coefficients"):
        assert np.array_equal(getattr(plain, f), getattr(small, f)), f
    assert small.edges() == plain.edges()
    # the hand sum along one path: κ_1r plus the delays of its links
    i = int(np.argmax(plain.depths))
    s, j = 0, i
    while j > 0:
        s, j = s + int(plain.delay[j]), int(plain.parent[j])
    assert small.path_delays[i] == s + plain.root_delay
    h1, h2 = information_horizon(plain), information_horizon(small)
    assert (h1.horizon, h1.agent, h1.max_path_delay, h1.depth) == (h2.horizon, h2.agent, h2.max_path_delay, h2.depth)
    protocol, exo = ex1
    g1, g2 = make_groups(plain, protocol), make_groups(small, protocol)
    r1, r2 = rho_network(plain, g1), rho_network(small, g2)
    assert (r1.rho_network, r1.distinct_local_loops, r1.worst_agent) == (
        r2.rho_network,
        r2.distinct_local_loops,
        r2.worst_agent,
    )
    a = simulate(plain, protocol, exo, 60, engine="compiled")
    b = simulate(small, protocol, exo, 60, engine="subtree")
    assert np.array_equal(a.errors_final, b.errors_final, equal_nan=True)
    assert np.array_equal(a.max_error, b.max_error, equal_nan=True)


def test_compact_star_and_path_generators(compact):
    s = star_tree(50, delay=[1, 3], seed=1)
    p = path_tree(50, delay=2, root_delay=3)
    assert s.parent.dtype == np.int32 and s.depths.max() == 1
    assert p.path_delays.tolist() == [3 + 2 * i for i in range(50)]


def test_subtree_estimate_is_linear_and_small():
    from delaysync.simulation.engines import MemorySpec, estimate_memory

    spec = MemorySpec(10**8, 200, 3, 6, 1, 3, 10, 10)
    need = estimate_memory("subtree", spec)
    assert need < 8 * 2**30  # the target: 10^8 agents within 8 GB
    assert need < estimate_memory("compiled", spec) / 8


def test_auto_prefers_the_subtree_engine_for_large_trees():
    """``auto`` takes the subtree engine from AUTO_SUBTREE_MIN_AGENTS agents when it can run the call,
    the compiled engine below that or when it cannot (non-ideal links, continuation)."""
    from delaysync.simulation import engines
    from delaysync.simulation import run as simrun

    big = engines.MemorySpec(engines.AUTO_SUBTREE_MIN_AGENTS, 200, 3, 6, 1, 3, 10, 10)
    below = engines.MemorySpec(engines.AUTO_SUBTREE_MIN_AGENTS - 1, 200, 3, 6, 1, 3, 10, 10)
    assert simrun._choose_engine("auto", big, 2**40, subtree_ok=True)[0] == "subtree"
    assert simrun._choose_engine("auto", big, 2**40, subtree_ok=False)[0] == "compiled"
    assert simrun._choose_engine("auto", below, 2**40, subtree_ok=True)[0] == "compiled"
    assert simrun._choose_engine("compiled", big, 2**40, subtree_ok=True)[0] == "compiled"  # asked for: kept


def test_auto_on_a_large_tree_runs_the_subtree_engine_to_the_compiled_bits(monkeypatch, ex1):
    """The call's wiring: the threshold lowered to 2 000 agents, an auto run of 2 000 is the subtree
    engine's and bitwise the compiled run; keep_state or a jittered link keeps it on the compiled engine."""
    from delaysync.simulation import engines

    protocol, exo = ex1
    tree = random_tree(2000, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=7)
    T = engines.AUTO_MIN_AGENT_STEPS // 2000  # long enough for the compiled engine under auto
    monkeypatch.setattr(engines, "AUTO_SUBTREE_MIN_AGENTS", 2000)
    a = simulate(tree, protocol, exo, T, engine="compiled", record=["5", "1999"], record_errors=True)
    b = simulate(tree, protocol, exo, T, record=["5", "1999"], record_errors=True)
    assert (a.engine, b.engine) == ("compiled", "subtree")
    _same_bits(a, b)
    assert simulate(tree, protocol, exo, T, keep_state=True).engine == "compiled"
    with pytest.raises(ModelError, match=r"^record: node '5' is listed 2 times"):  # every engine: one row each
        simulate(tree, protocol, exo, T, record=["7", "5", "5"])
    links = {"jitter": [0, 1], "loss": 0.0}
    assert simulate(tree, protocol, exo, T, links=links).engine == "compiled"
