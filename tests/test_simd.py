"""Lane (SIMD) kernels and the pipelined deep-chain schedule against the scalar kernel (bit for bit),
the numpy engine (to 1e-12) and an independent check of the batch schedule; the numpy fallback."""

import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from delaysync import Agent, DelaysyncError, Exosystem, Tree, design, random_tree
from delaysync.closedloop import make_groups
from delaysync.network import kary_tree, path_tree, star_tree
from delaysync.simulation import initial_states
from delaysync.simulation.engines import EngineInput, numpy_engine

from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K, need_numba

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("errors_final", "max_error", "errors", "states", "outputs")


@pytest.fixture(scope="module")
def ec():
    need_numba()
    from delaysync.simulation.engines.compiled import engine as compiled

    return compiled


@pytest.fixture
def ex1():
    protocol = design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H)
    return protocol, Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])


def hetero_case(n_agents: int, seed: int):
    """The four Example 2 models of benchmarks/million_hetero.toml on a smaller random tree."""
    from delaysync.io import parse_scenario

    text = (ROOT / "benchmarks" / "million_hetero.toml").read_text()
    text = text.replace("agents = 1000000", f"agents = {n_agents}").replace("seed = 1", f"seed = {seed}")
    return parse_scenario(text)


def inputs(tree, protocol, exo, T, agents=None, seed=0):
    groups = make_groups(tree, protocol, agents)
    X0 = initial_states(tree, groups, None, seed, 1.0)
    xr = exo.trajectory(0, T + 1)
    return groups, X0, xr, xr @ exo.C.T


def engine_input(tree, groups, X0, xr, yr, T, hetero, history, rec, record_errors):
    return EngineInput(tree, groups, X0, xr, yr, T, hetero, history, np.asarray(rec, np.int64), record_errors)


def run(ec, monkeypatch, kernel, *args, **kw):
    monkeypatch.setenv("DELAYSYNC_KERNEL", kernel)
    return ec.run(engine_input(*args), **kw)


def assert_bitwise(a, b):
    for key in KEYS:
        x, y = getattr(a, key), getattr(b, key)
        assert (x is None) == (y is None), key
        if x is not None:
            assert np.array_equal(x, y, equal_nan=True), key


def assert_close_to_numpy(args, out):
    ref = numpy_engine.run(engine_input(*args))
    scale = max(1.0, float(np.nanmax(np.abs(ref.max_error), initial=0.0)))
    for key in ("errors_final", "max_error", "errors"):
        x, y = getattr(ref, key), getattr(out, key)
        assert np.array_equal(np.isnan(x), np.isnan(y)), key
        m = ~np.isnan(x)
        assert np.all(np.abs(x[m] - y[m]) <= 1e-12 * np.maximum(scale, np.abs(x[m]))), key


# ------------------------------------------------------------------ lanes against the scalar kernel
TREES = {
    "random": lambda s: random_tree(
        1237 + 17 * s, delay=[0, 9], protocol_delay=[0, 6], root_delay=s % 4, weight=[0.3, 3.0], seed=s
    ),
    "star": lambda s: star_tree(203, delay=[0, 4], protocol_delay=[0, 4], root_delay=11, seed=s),  # κ_1r > links
    "kary": lambda s: kary_tree(1093, 3, delay=[1, 5], protocol_delay=[0, 3], seed=s),  # 3 siblings, 8 lanes
    "spine": lambda s: Tree.from_edges(
        [(i, i + 1, 1.0, (i * 7) % 4, (i * 3) % 4) for i in range(1, 120)]
        + [(i, 1000 + i, 1.0, (i * 5) % 4, (i * 2) % 4) for i in range(1, 120)],
        root_delay=2,
    ),
}


@pytest.mark.parametrize("shape", sorted(TREES))
@pytest.mark.parametrize("history", ["zero", "initial"])
def test_lanes_bitwise_equal_to_scalar_homogeneous(ec, ex1, monkeypatch, shape, history):
    protocol, exo = ex1
    tree = TREES[shape](3)
    T = 131
    groups, X0, xr, yr = inputs(tree, protocol, exo, T)
    rec = np.unique(np.r_[0, tree.n_agents - 1, np.arange(1, tree.n_agents, 97)])
    args = (tree, groups, X0, xr, yr, T, False, history, rec, True)
    a = run(ec, monkeypatch, "scalar", *args, threads=2)
    b = run(ec, monkeypatch, "auto", *args, threads=2, layout="lanes")
    assert a.extra["schedule"] in ("subtrees", "levels") and b.extra["schedule"] == "lanes"
    assert_bitwise(a, b)
    assert_close_to_numpy(args, b)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lanes_bitwise_equal_to_scalar_heterogeneous(ec, monkeypatch, seed):
    sc = hetero_case(777 + 101 * seed, seed)
    protocol = sc.design()
    T = 90
    groups, X0, xr, yr = inputs(sc.tree, protocol, sc.exosystem, T, sc.models_arg(), seed)
    assert len(groups) == 4
    rec = np.array([0, 5, sc.tree.n_agents - 1])
    args = (sc.tree, groups, X0, xr, yr, T, True, "initial" if seed % 2 else "zero", rec, True)
    a = run(ec, monkeypatch, "scalar", *args)
    b = run(ec, monkeypatch, "simd", *args)
    assert b.extra["schedule"] == "lanes"
    assert_bitwise(a, b)
    assert_close_to_numpy(args, b)


#: agents whose ring slot (y, ξ) is not Example 1's four components: q = 3 (no packed slot), q = 4 with
#: y two wide (the packed read takes y from one slot, ξ from another), q = 5 (one packed, one single)
OTHER_SLOTS = {
    "q3": (np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])),
    "q4-p2": (np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([[0.0], [1.0]]), np.eye(2)),
    "q5": (
        np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]]),
        np.array([[0.0], [0.0], [1.0]]),
        np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    ),
}


@pytest.mark.parametrize("slot", sorted(OTHER_SLOTS))
def test_lanes_bitwise_for_other_slot_widths(ec, monkeypatch, slot):
    A, B, C = OTHER_SLOTS[slot]
    agent = Agent(A, B, C)
    protocol = design(agent, "partial-state")
    q = agent.p + protocol.controller.n_shared
    assert q == {"q3": 3, "q4-p2": 4, "q5": 5}[slot]
    exo = Exosystem.for_agent(agent, np.ones(agent.n))
    tree = random_tree(613, delay=[0, 7], protocol_delay=[0, 5], root_delay=3, weight=[0.5, 2.0], seed=q)
    groups, X0, xr, yr = inputs(tree, protocol, exo, 70, seed=q)
    args = (tree, groups, X0, xr, yr, 70, False, "initial", np.array([0, 3, 612]), True)
    a = run(ec, monkeypatch, "scalar", *args)
    b = run(ec, monkeypatch, "simd", *args, threads=2)
    assert b.extra["schedule"] == "lanes"
    assert_bitwise(a, b)
    assert_close_to_numpy(args, b)


def test_lanes_portable_maximum(ec, ex1, monkeypatch):
    """Off x86 the running maxima are a compare and select instead of ``vmaxpd``: the same numbers."""
    from delaysync.simulation.engines.compiled import lanes as compiled_lanes
    from delaysync.simulation.engines.compiled import vec4

    protocol, exo = ex1
    tree = random_tree(301, delay=[0, 6], protocol_delay=[0, 4], root_delay=2, seed=5)
    groups, X0, xr, yr = inputs(tree, protocol, exo, 50)
    args = (tree, groups, X0, xr, yr, 50, False, "zero", np.array([1, 300]), True)
    a = run(ec, monkeypatch, "scalar", *args)
    monkeypatch.setattr(vec4, "MAXPD", False)
    monkeypatch.setattr(compiled_lanes, "_KERNELS", {})
    assert "(select)" in compiled_lanes.lanes_source(groups, False, exo.n)
    b = run(ec, monkeypatch, "simd", *args, threads=2)
    assert b.extra["schedule"] == "lanes"
    assert_bitwise(a, b)


def test_lanes_single_thread_and_tiny_trees(ec, ex1, monkeypatch):
    protocol, exo = ex1
    for N in (1, 2, 7, 9):
        tree = random_tree(N, delay=[0, 3], root_delay=1, seed=N)
        groups, X0, xr, yr = inputs(tree, protocol, exo, 40)
        args = (tree, groups, X0, xr, yr, 40, False, "zero", np.arange(N), True)
        a = run(ec, monkeypatch, "scalar", *args, threads=1)
        b = run(ec, monkeypatch, "simd", *args, threads=1)
        assert b.extra["schedule"] == "lanes"
        assert_bitwise(a, b)


@pytest.mark.parametrize("relabel", [False, True])
@pytest.mark.parametrize("threads", [1, 2])
def test_lane_schedule_is_valid(ec, threads, relabel):
    """Independent check: every agent once, parent in an earlier batch (or in the same one, at an
    earlier lane, over a delayed link), one model per batch, and a ring row never held by two agents
    whose lifetimes (own batch to last child's) overlap; made on the tree as labelled and on the
    tree relabelled in preorder (mapped back)."""
    from delaysync.simulation.engines.compiled import lanes_schedule as es

    tree = random_tree(5000, delay=[0, 3], protocol_delay=[1, 3], seed=7)
    rng = np.random.default_rng(0)
    gid = rng.integers(0, 3, tree.n_agents)
    sch = es.lane_schedule(tree, gid, threads=threads, relabel=relabel)
    batch_of = np.full(tree.n_agents, -1)
    assert np.array_equal(np.diff(sch["bat_ptr"]), sch["bat_n"]) and sch["bat_ptr"][-1] == tree.n_agents
    for b, m in enumerate(sch["bat_n"]):
        assert 1 <= m <= es.LANES
        real = sch["seq"][sch["bat_ptr"][b] : sch["bat_ptr"][b + 1]]
        assert np.all(batch_of[real] == -1)
        batch_of[real] = b
        assert np.all(gid[real] == sch["bat_g"][b])
    assert np.all(batch_of >= 0)
    par = tree.parent[1:]
    lane_of = np.empty(tree.n_agents, int)
    lane_of[sch["seq"]] = np.arange(tree.n_agents) - sch["bat_ptr"][batch_of[sch["seq"]]]
    same = batch_of[par] == batch_of[1:]
    assert np.all(batch_of[par] <= batch_of[1:])
    assert np.all(tree.delay[1:][same] >= 1) and np.all(lane_of[par][same] < lane_of[1:][same])
    assert 0 < same.mean() < 0.2  # a few chains fill batches that the ready agents leave short
    assert sch["fill"] > 6  # three models, 5000 agents: nearly full batches
    kids_last = np.full(tree.n_agents, -1)
    np.maximum.at(kids_last, par, batch_of[1:])
    chunk = np.zeros(len(sch["bat_n"]), int)
    for c, (lo, hi) in enumerate(zip(sch["cb_lo"], sch["cb_hi"])):
        chunk[lo:hi] = c + 1
    owners = {}
    for a in np.flatnonzero(kids_last >= 0):
        owners.setdefault(int(sch["row"][a]), []).append((batch_of[a], kids_last[a], chunk[batch_of[a]]))
    assert set(owners) == set(range(sch["n_rows"]))  # rows 0 .. n_rows - 1, each used
    for spans in owners.values():
        assert len({c for _, _, c in spans}) == 1  # one pool per chunk
        spans.sort()
        for (_, e0, _), (s1, _, _) in zip(spans, spans[1:]):
            assert s1 > e0  # reused only after the last reader's batch
    assert np.all(sch["row"][par] >= 0)  # every parent has a ring
    # leaves are batched apart (a batch of leaves writes no ring): a batch mixes leaves and parents
    # only where it was filled with children of its agents
    has_kids = np.bincount(par, minlength=tree.n_agents) > 0
    filled = set(batch_of[1:][same])
    mixed = [
        b
        for b in range(len(sch["bat_n"]))
        if len(set(has_kids[sch["seq"][sch["bat_ptr"][b] : sch["bat_ptr"][b + 1]]])) > 1
    ]
    assert set(mixed) <= filled
    assert 0.3 < np.mean([not has_kids[sch["seq"][sch["bat_ptr"][b]]] for b in range(len(sch["bat_n"]))]) < 0.7


def test_lane_schedule_relabelled_in_preorder_is_the_same_walk(ec):
    """On one thread (one phase, no split) the schedule made in preorder and mapped back is the one made
    on the labels as given, batch for batch and ring for ring, kept agents included; with threads only
    subtrees of equal size may be opened in another order, so it is checked for validity above."""
    from delaysync.simulation.engines.compiled import lanes_schedule as es

    tree = random_tree(3000, delay=[1, 4], seed=3)
    rng = np.random.default_rng(2)
    gid = rng.integers(0, 2, tree.n_agents)
    keep = rng.random(tree.n_agents) < 0.01
    plain = es.lane_schedule(tree, gid, threads=1, keep=keep, relabel=False)
    pre = es.lane_schedule(tree, gid, threads=1, keep=keep, relabel=True)
    for key, value in plain.items():
        assert np.array_equal(np.asarray(pre[key]), np.asarray(value)), key
    assert pre["n_rows"] > 0 and np.count_nonzero(pre["row"] >= 0) > np.count_nonzero(keep)


def test_lanes_bitwise_with_the_preorder_schedule(ec, ex1, monkeypatch):
    """The lane kernels on the relabelled schedule (forced on a small tree) give the scalar kernel's numbers."""
    from delaysync.simulation.engines.compiled import lanes_schedule as es

    protocol, exo = ex1
    tree = random_tree(4000, delay=[1, 6], protocol_delay=[0, 5], root_delay=2, seed=9)
    groups, X0, xr, yr = inputs(tree, protocol, exo, 60)
    args = (tree, groups, X0, xr, yr, 60, False, "initial", np.array([0, 17, 3999]), True)
    a = run(ec, monkeypatch, "scalar", *args, threads=2)
    monkeypatch.setattr(es, "_RELABEL_MIN", 0)
    b = run(ec, monkeypatch, "simd", *args, threads=2)
    assert b.extra["schedule"] == "lanes"
    assert_bitwise(a, b)


@pytest.mark.parametrize("threads", [2, 3])
def test_lane_schedule_made_on_threads_is_the_serial_one(ec, monkeypatch, threads):
    """The chunks' batches made on threads (row numbers shifted afterwards) are the ones made in turn."""
    from delaysync.simulation.engines.compiled import lanes_schedule as es

    tree = random_tree(20000, delay=[1, 3], seed=11)
    gid = np.random.default_rng(1).integers(0, 2, tree.n_agents)
    monkeypatch.setattr(es, "_PARALLEL_MIN", 1 << 40)
    serial = es.lane_schedule(tree, gid, threads=threads, relabel=False)
    monkeypatch.setattr(es, "_PARALLEL_MIN", 0)
    made = es.lane_schedule(tree, gid, threads=threads, relabel=False)
    assert len(serial["cb_lo"]) == threads  # one chunk per thread: the threads really split the work
    for key, value in serial.items():
        assert np.array_equal(np.asarray(made[key]), np.asarray(value)), key


def test_lane_kernel_is_packed(tmp_path):
    """The generated lane kernel compiles to packed FMA on an AVX2 machine (fresh caches: inspect_asm), its
    inner kernels once each."""
    if platform.machine() not in ("x86_64", "AMD64") or "avx2" not in Path("/proc/cpuinfo").read_text():
        pytest.skip("packed-FMA check is for x86-64 with AVX2")
    need_numba()
    code = """
import re, sys
sys.path.insert(0, {tests!r})
from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K
from delaysync import Agent, design, random_tree
from delaysync.closedloop import make_groups
from delaysync.simulation.engines.compiled import lanes as compiled_lanes
groups = make_groups(random_tree(3), design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H))
mod = compiled_lanes.get_kernel(groups, False, 3)
f = mod.sadv_0
asm = f.inspect_asm(f.signatures[0])
print(len(re.findall(r"vfn?madd\\d+pd\\s+%[yz]mm", asm)), len(re.findall(r"vfn?madd\\d+sd", asm)))
print(len(mod.sadv_0.signatures), len(mod.sdispatch.signatures))
""".format(tests=str(ROOT / "tests"))
    env = dict(os.environ, DELAYSYNC_KERNEL_DIR=str(tmp_path / "k"), NUMBA_CACHE_DIR=str(tmp_path / "c"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    (packed, scalar), sigs = (map(int, line.split()) for line in out.stdout.splitlines())
    assert packed >= 20 and packed > scalar
    # the inner kernels (no eager signature: compiled inside the drivers) once each — a caller
    # passing another integer type (a literal 0, prange's uint64) would compile them again
    assert list(sigs) == [1, 1]


# ------------------------------------------------------------------------------- deep chains
@pytest.mark.parametrize("history", ["zero", "initial"])
def test_pipelined_chain_bitwise_equal_to_serial(ec, ex1, monkeypatch, history):
    protocol, exo = ex1
    tree = path_tree(300, delay=[0, 5], protocol_delay=[0, 4], root_delay=1, seed=2)
    T = 700
    groups, X0, xr, yr = inputs(tree, protocol, exo, T)
    args = (tree, groups, X0, xr, yr, T, False, history, np.array([0, 149, 150, 299]), True)
    budget = tree.n_agents * 4 * 8 * 60  # rings of 60 slots: many time blocks
    a = run(ec, monkeypatch, "scalar", *args, threads=2, history_budget=budget)
    b = run(ec, monkeypatch, "auto", *args, threads=2, history_budget=budget, layout="levels")  # not lane blocks
    assert a.extra["schedule"] == "levels" and b.extra["schedule"] == "levels pipelined"
    assert b.extra["block"] < a.extra["block"] and b.extra["ring_bytes"] <= a.extra["ring_bytes"]
    assert_bitwise(a, b)


# ------------------------------------------------------------- deep chains in lock-step lanes
def sparse_zero_chain(n: int, seed: int) -> Tree:
    """A path whose links are delayed 1-6 steps, every 7th output link and every 11th protocol link by 0."""
    rng = np.random.default_rng(seed)
    kap, kah = rng.integers(1, 7, n), rng.integers(1, 6, n)
    kap[::7], kah[::11] = 0, 0
    return Tree.from_edges([(i, i + 1, 1.0, int(kap[i]), int(kah[i])) for i in range(1, n)], root_delay=2)


def broom(seed: int) -> Tree:
    """Two chains of 150 from one root, a leaf on every tenth agent: narrow levels, batches across chains
    (too few agents ready at a time for the whole-horizon lanes)."""
    rng = np.random.default_rng(seed)
    edges = []
    for c in range(2):
        prev = 1
        for i in range(150):
            a = 10_000 * (c + 1) + i
            edges.append((prev, a, 1.0, int(rng.integers(1, 8)), int(rng.integers(1, 5))))
            if i % 10 == 0:
                edges.append((a, a + 5_000, 1.0, int(rng.integers(0, 3)), int(rng.integers(0, 3))))
            prev = a
    return Tree.from_edges(edges, root_delay=1)


@pytest.mark.parametrize("history", ["zero", "initial"])
@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("shape", ["chain", "broom"])
def test_lane_blocks_bitwise_equal_to_scalar_levels(ec, ex1, monkeypatch, history, threads, shape):
    """A deep, narrow tree runs the lane kernels in time blocks, a parent and its child in one batch
    where their link is delayed (κ, κ̂ ≥ 1): the scalar levels run's numbers, bit for bit."""
    protocol, exo = ex1
    tree = sparse_zero_chain(300, 4) if shape == "chain" else broom(5)
    T = 700
    groups, X0, xr, yr = inputs(tree, protocol, exo, T)
    rec = [0, 149, 150, tree.n_agents - 1]
    args = (tree, groups, X0, xr, yr, T, False, history, np.array(rec), True)
    budget = tree.n_agents * 4 * 8 * 60  # rings of ~60 slots: time blocks of ~40 steps
    a = run(ec, monkeypatch, "scalar", *args, threads=2, history_budget=budget)
    b = run(ec, monkeypatch, "auto", *args, threads=threads, history_budget=budget)
    assert a.extra["schedule"] == "levels"
    assert b.extra["schedule"] == "lane blocks" + (" pipelined" if threads == 2 else "")
    assert ec.lane_blocks.MIN_LANE_BLOCK <= b.extra["block"] < T / 8 and b.extra["lane_fill"] > 4
    assert_bitwise(a, b)
    assert_close_to_numpy(args, b)


def test_lane_blocks_heterogeneous_chain(ec, monkeypatch):
    """Example 2's four models along a path in runs of 20 agents: batches end where the model changes."""
    sc = hetero_case(50, 0)
    protocol = sc.design()
    tree = path_tree(240, delay=[1, 6], protocol_delay=[1, 4], root_delay=2, seed=3)
    which = (np.arange(240) // 20) % 4
    T = 1500
    groups, X0, xr, yr = inputs(tree, protocol, sc.exosystem, T, (sc.models, which), 1)
    args = (tree, groups, X0, xr, yr, T, True, "initial", np.array([0, 19, 20, 239]), True)
    a = run(ec, monkeypatch, "scalar", *args, threads=2)
    b = run(ec, monkeypatch, "auto", *args, threads=2)
    assert b.extra["schedule"] == "lane blocks pipelined" and 6 < b.extra["lane_fill"] < 8
    assert_bitwise(a, b)
    assert_close_to_numpy(args, b)


def test_lane_blocks_after_lanes_that_do_not_fit(ec, ex1, monkeypatch):
    """A short horizon (lanes first) whose whole-horizon rings exceed the budget: lane blocks next."""
    protocol, exo = ex1
    tree = path_tree(400, delay=[1, 6], protocol_delay=[1, 4], root_delay=2, seed=9)
    T = 200  # ≤ LANE_BLOCK: the whole-horizon lanes are tried first
    groups, X0, xr, yr = inputs(tree, protocol, exo, T)
    args = (tree, groups, X0, xr, yr, T, False, "initial", np.array([0, 399]), True)
    budget = 4 * 8 * 8 * 150  # 8 rows of 150 slots: less than a batch's whole horizon (and the next's)
    a = run(ec, monkeypatch, "scalar", *args, threads=2, history_budget=budget)
    b = run(ec, monkeypatch, "auto", *args, threads=2, history_budget=tree.n_agents * 4 * 8 * 60)
    c = run(ec, monkeypatch, "auto", *args, threads=2)
    assert b.extra["schedule"].startswith("lane blocks") and c.extra["schedule"] == "lanes"
    assert_bitwise(a, b)
    assert_bitwise(a, c)


def test_chain_batches_by_hand(ec):
    cut = ec.lane_blocks.chain_batches
    seq, parent = np.arange(12), np.arange(-1, 11)
    ones = np.ones(12, np.int64)
    kap = ones.copy()
    kap[4] = 0  # agent 4 reads agent 3 of the same step: a new batch
    assert cut(seq, parent, np.zeros(12), kap, ones, 8).tolist() == [0, 4, 12]
    kah = ones.copy()
    kah[9] = 0
    assert cut(seq, parent, np.zeros(12), ones, kah, 8).tolist() == [0, 8, 9, 12]  # full, then 8 | 9..11
    gid = np.r_[np.zeros(5), np.ones(7)]
    assert cut(seq, parent, gid, ones, ones, 8).tolist() == [0, 5, 12]
    star = np.r_[-1, np.zeros(11)]  # siblings: a zero delay from their parent (batch 0) cuts nothing later
    assert cut(seq, star, np.zeros(12), np.zeros(12), np.zeros(12), 8).tolist() == [0, 1, 9, 12]


def test_lane_blocks_fall_back_to_scalar_when_lanes_stay_empty(ec, ex1, monkeypatch):
    """Every other link without delay: batches of ~2 agents, below MIN_FILL — the scalar chain runs."""
    protocol, exo = ex1
    edges = [(i, i + 1, 1.0, i % 2, 1) for i in range(1, 200)]
    tree = Tree.from_edges(edges, root_delay=1)
    T = 400
    groups, X0, xr, yr = inputs(tree, protocol, exo, T)
    args = (tree, groups, X0, xr, yr, T, False, "zero", np.array([0]), False)
    out = run(ec, monkeypatch, "auto", *args, threads=2, history_budget=200 * 4 * 8 * 60)
    assert out.extra["schedule"] == "levels pipelined"


def test_pipeline_split_balances_work(ec):
    from types import SimpleNamespace

    g = [SimpleNamespace(agent=SimpleNamespace(n=n), controller=SimpleNamespace(nc=nc)) for n, nc in ((1, 1), (3, 3))]
    gid = np.array([0] * 60 + [1] * 20)  # costs 2 and 6: halves of 120 + 120
    assert abs(ec.pipeline_split(gid, g) - 60) <= 1


def test_kernel_choice_rejects_unknown(ec, monkeypatch):
    monkeypatch.setenv("DELAYSYNC_KERNEL", "vector")
    with pytest.raises(DelaysyncError, match=r"^DELAYSYNC_KERNEL must be one of auto, simd, scalar; got 'vector'$"):
        ec.kernel_choice()


# ------------------------------------------------------------------------------ numpy fallback
def test_numpy_fallback_when_numba_is_disabled():
    code = """
import sys
sys.path.insert(0, {tests!r})
from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K
from delaysync import Agent, DelaysyncError, Exosystem, design, random_tree, simulate
p = design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H)
e = Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])
t = random_tree(3000, delay=[1, 3], seed=1)
print(simulate(t, p, e, 1200).engine, simulate(t, p, e, 20).engine)
try:
    simulate(t, p, e, 20, engine="compiled")
except DelaysyncError as exc:
    print("refused:", exc)
""".format(tests=str(ROOT / "tests"))
    env = dict(os.environ, DELAYSYNC_DISABLE_NUMBA="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    lines = out.stdout.splitlines()
    assert lines[0] == "numpy numpy"  # 3.6·10^6 agent-steps would run compiled with numba
    assert lines[1].startswith("refused:") and "numba" in lines[1]
    notes = [ln for ln in out.stderr.splitlines() if "numba" in ln]
    assert len(notes) == 1 and "numpy engine" in notes[0] and "DELAYSYNC_DISABLE_NUMBA" in notes[0]
