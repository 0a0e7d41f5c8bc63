"""The compiled agent-major engine against the numpy time-major engine and an independent loop."""

import numpy as np
import pytest

from delaysync import Agent, DelaysyncError, Exosystem, MemoryEstimateError, Tree, design, random_tree, simulate
from delaysync.closedloop import make_groups
from delaysync.network import kary_tree, path_tree, star_tree
from delaysync.simulation import initial_states
from delaysync.simulation.engines import EngineInput, numpy_engine

from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K, need_numba
from reference_loop import reference_simulation

RTOL = 1e-12


def close(a, b, rtol=RTOL, scale=1.0):
    """|a − b| ≤ rtol · max(1, |a|, scale) elementwise, with NaN exactly where the other has NaN.

    Engines sum in different orders, so their rounding differs by ~1e-16 of the largest value the
    run went through (the transient peak), which later errors inherit: ``scale`` is that peak.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    m = ~np.isnan(a)
    return bool(np.all(np.abs(a[m] - b[m]) <= rtol * np.maximum(max(1.0, scale), np.abs(a[m]))))


def both(tree, protocol, exo, steps, **kw):
    a = simulate(tree, protocol, exo, steps, engine="numpy", **kw)
    b = simulate(tree, protocol, exo, steps, engine="compiled", **kw)
    assert a.engine == "numpy" and b.engine == "compiled"
    return a, b


def assert_same(a, b):
    peak = a.transient_peak if np.isfinite(a.transient_peak) else 1.0
    assert close(a.transient_peak, b.transient_peak)
    assert close(a.errors_final, b.errors_final, scale=peak)
    assert close(a.max_error, b.max_error, scale=peak)
    for name in ("errors", "states", "outputs"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert close(x, y, scale=max(peak, np.nanmax(np.abs(x), initial=1.0))), name
    assert a.recorded_labels == b.recorded_labels
    assert a.synchronized == b.synchronized and a.settling_step == b.settling_step


@pytest.fixture(scope="module")
def numba():
    need_numba()
    import numba

    return numba


@pytest.fixture(scope="module")
def ec(numba):
    from delaysync.simulation.engines.compiled import engine as compiled

    return compiled


def engine_input(tree, groups, X0, exo, T, history="zero", rec=(), record_errors=False, progress=None):
    xr = exo.trajectory(0, T + 1)
    return EngineInput(
        tree, groups, X0, xr, xr @ exo.C.T, T, False, history, np.asarray(rec, np.int64), record_errors, progress
    )


@pytest.fixture
def exo1():
    return Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])


# ------------------------------------------------------------------- against the plain engine
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("history", ["zero", "initial"])
def test_compiled_matches_numpy_random_trees(numba, ex1_protocol, exo1, seed, history):
    rng = np.random.default_rng(seed)
    N = int(rng.integers(2, 400))
    tree = random_tree(
        N, delay=[0, 9], protocol_delay=[0, 6], root_delay=int(rng.integers(0, 4)), weight=[0.3, 3.0], seed=seed
    )
    a, b = both(
        tree,
        ex1_protocol,
        exo1,
        int(rng.integers(1, 250)),
        seed=seed,
        history=history,
        record=[tree.labels[i] for i in rng.choice(N, size=min(N, 5), replace=False)],
        record_errors=True,
    )
    assert_same(a, b)


@pytest.mark.parametrize("make", [star_tree, path_tree, lambda n, **k: kary_tree(n, 3, **k)])
def test_compiled_matches_numpy_shapes(numba, ex1_protocol, exo1, make):
    tree = make(600, delay=[1, 5], protocol_delay=[0, 3], root_delay=2, seed=4)
    assert_same(*both(tree, ex1_protocol, exo1, 120, record_errors=True))


def test_wide_levels_run_in_parallel_blocks(ec, ex1_protocol, exo1):
    tree = random_tree(5000, delay=[1, 10], root_delay=2, seed=9)
    assert ec.schedule(tree, threads=2).seg_par.any()  # wide levels are split over threads
    assert_same(*both(tree, ex1_protocol, exo1, 60))


def test_full_state_protocol(numba):
    A = np.array([[0.0, 1.0], [-1.0, 0.0]])
    ag = Agent(A, np.array([[0.0], [1.0]]), np.eye(2))
    proto = design(ag, "full-state")
    exo = Exosystem.for_agent(ag, [1.0, 0.0])
    tree = random_tree(150, delay=[0, 7], root_delay=1, seed=5)
    assert_same(*both(tree, proto, exo, 150, history="initial", record_errors=True))


# ------------------------------------------------------------- against an independent loop
@pytest.mark.parametrize("history", ["zero", "initial"])
def test_compiled_matches_reference_loop(numba, ex1_agent, ex1_protocol, history):
    rng = np.random.default_rng(11)
    tree = random_tree(25, delay=[0, 6], protocol_delay=[0, 4], root_delay=3, weight=[0.5, 2.0], seed=11)
    x0 = {lab: rng.standard_normal(3) for lab in tree.labels}
    xr0 = np.array([0.3, 0.1, 0.1])
    T = 80
    res = simulate(
        tree,
        ex1_protocol,
        Exosystem.for_agent(ex1_agent, xr0),
        T,
        initial=x0,
        history=history,
        engine="compiled",
        record="all",
    )
    edges = {
        tree.labels[i]: (
            tree.labels[tree.parent[i]],
            float(tree.weight[i]),
            int(tree.delay[i]),
            int(tree.protocol_delay[i]),
        )
        for i in range(1, tree.n_agents)
    }
    x, xr = reference_simulation(
        edges, tree.labels[0], tree.root_delay, EX1_A, EX1_B, EX1_C, EX1_K, EX1_H, xr0, x0, T, history=history
    )
    for i, lab in enumerate(tree.labels):
        traj = np.array(x[lab])
        assert close(traj, res.states[:, i, :])
        pdl = int(tree.path_delays[i])
        want = np.linalg.norm(traj[T] - xr[T - pdl]) if pdl <= T else np.nan
        assert close(want, res.errors_final[i])


# ---------------------------------------------------------------------------- heterogeneous
def test_heterogeneous_groups(numba):
    from delaysync.io import load_scenario

    sc = load_scenario("paper-ex2-case3")
    proto = sc.design()
    N = 300
    tree = random_tree(N, delay=[0, 6], protocol_delay=[0, 4], root_delay=1, seed=3)
    which = np.random.default_rng(3).integers(0, len(sc.models), N)
    a, b = both(
        tree,
        proto,
        sc.exosystem,
        150,
        models=(sc.models, which),
        record=[1, 2, 3, 50],
        record_errors=True,
        history="initial",
    )
    assert a.error_kind == "output"
    assert_same(a, b)


# --------------------------------------------------------------------- blocks and deep trees
def test_blocking_gives_the_same_numbers(ec, ex1_protocol, exo1):
    tree = random_tree(300, delay=[0, 8], protocol_delay=[2, 5], root_delay=1, seed=2)
    groups = make_groups(tree, ex1_protocol)
    T = 97
    inp = engine_input(tree, groups, initial_states(tree, groups), exo1, T, "initial", [0, 7, 299], True)
    runs = [
        ec.run(inp, history_budget=b, layout=lay)
        for b, lay in ((1, "levels"), (300 * 4 * 8 * 20, "levels"), (None, "levels"), (None, "subtrees"))
    ]
    assert runs[0].extra["block"] == 1 and 1 < runs[1].extra["block"] < T and runs[2].extra["block"] == T + 1
    assert runs[1].extra["block"] == ec.plan(tree, groups, T, 300 * 4 * 8 * 20)["block"]
    for r in runs[1:]:
        for key in ("errors_final", "max_error", "errors", "states", "outputs"):
            assert np.array_equal(getattr(runs[0], key), getattr(r, key), equal_nan=True), key


def test_deep_path_memory_bounded_by_delays(ec, ex1_protocol, exo1):
    N, T = 400, 4000
    tree = path_tree(N, delay=[1, 10], root_delay=2, seed=1)
    assert int(tree.path_delays.max()) > T / 2
    budget = 2 * 2**20
    groups = make_groups(tree, ex1_protocol)
    for threads in (1, 2):  # (one thread: the lane blocks' rings without a second ring per block)
        inp = engine_input(tree, groups, initial_states(tree, groups), exo1, T)
        out = ec.run(inp, history_budget=budget, threads=threads)
        assert out.extra["block"] < T and out.extra["ring_bytes"] <= budget  # blocked: no N × T buffer
    ref = simulate(tree, ex1_protocol, exo1, T, engine="numpy")
    assert close(ref.errors_final, out.errors_final, 1e-10) and close(ref.max_error, out.max_error, 1e-10)


def test_progress_is_called_between_blocks(ec, ex1_protocol, exo1):
    calls = []
    tree = random_tree(50, delay=[1, 3], seed=1)
    groups = make_groups(tree, ex1_protocol)
    T = 40
    inp = engine_input(tree, groups, initial_states(tree, groups), exo1, T, progress=lambda k, n: calls.append((k, n)))
    ec.run(inp, history_budget=50 * 4 * 8 * 8)
    assert len(calls) > 2 and calls[-1] == (T, T) and [k for k, _ in calls] == sorted(k for k, _ in calls)


# ------------------------------------------------------------------------- engine selection
def test_engine_selection(ex1_protocol, exo1, monkeypatch):
    from delaysync.simulation import engines
    from delaysync.simulation.engines.compiled import engine as ec  # importable without numba

    tree = random_tree(30, delay=[1, 3], seed=1)
    assert simulate(tree, ex1_protocol, exo1, 20).engine == "numpy"  # small runs stay on numpy
    with pytest.raises(DelaysyncError, match="engine must be one of"):
        simulate(tree, ex1_protocol, exo1, 20, engine="gpu")
    monkeypatch.setattr(ec, "numba", None)
    with pytest.raises(DelaysyncError, match="needs numba"):
        simulate(tree, ex1_protocol, exo1, 20, engine="compiled")
    monkeypatch.setattr(engines, "AUTO_MIN_AGENT_STEPS", 1)
    assert simulate(tree, ex1_protocol, exo1, 20).engine == "numpy"  # no numba: auto falls back


def test_auto_picks_compiled_for_large_runs(ec, ex1_protocol, exo1, monkeypatch):
    from delaysync.simulation import engines

    monkeypatch.setattr(engines, "AUTO_MIN_AGENT_STEPS", 1000)
    tree = random_tree(100, delay=[1, 3], seed=1)
    assert simulate(tree, ex1_protocol, exo1, 20).engine == "compiled"


def test_auto_does_not_depend_on_the_process_past(ec, ex1_protocol, exo1):
    """The same call gives the same numbers whether or not compiled kernels are loaded (0.2 switched
    a small run to the compiled engine once any kernel was loaded, changing its last bits)."""
    from delaysync.simulation import engines

    tree = random_tree(30, delay=[1, 3], seed=1)
    small = simulate(tree, ex1_protocol, exo1, 20)
    simulate(tree, ex1_protocol, exo1, 20, engine="compiled")  # loads this model's kernels
    assert engines.compiled_loaded()
    again = simulate(tree, ex1_protocol, exo1, 20)
    assert small.engine == again.engine == "numpy"
    assert np.array_equal(small.max_error, again.max_error, equal_nan=True)
    assert np.array_equal(small.errors_final, again.errors_final, equal_nan=True)


# ---------------------------------------------------------------------------------- memory
def _traced_peak(fn) -> int:
    """Peak bytes allocated while ``fn`` runs (numpy reports its buffers to tracemalloc)."""
    import tracemalloc

    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_memory_estimate_bounds_the_measured_peak_and_refuses_below_it(engine, ex1_protocol, exo1):
    from delaysync.simulation import estimate_memory

    if engine == "compiled":
        need_numba()
    tree = random_tree(4000, delay=[1, 20], protocol_delay=[1, 15], seed=0)
    T, rec = 150, [1, 2, 3]
    need = estimate_memory(
        tree.n_agents,
        T,
        3,
        6,
        1,
        3,
        int(tree.delay.max()),
        int(tree.protocol_delay.max()),
        record_errors=True,
        n_recorded=len(rec),
        engine=engine,
    )

    def run(limit):
        return simulate(tree, ex1_protocol, exo1, T, record=rec, record_errors=True, engine=engine, memory_limit=limit)

    run(need)  # warm-up: kernels compiled or loaded, caches filled
    peak = _traced_peak(lambda: run(need))
    assert peak <= need  # the estimate is an upper bound of what the run allocates ...
    assert need <= 4 * peak + 2**20  # ... and not a wild one
    with pytest.raises(MemoryEstimateError, match=r"needs about .* GiB but only"):
        run(need - 1)


def test_billion_agent_scenario_refused_before_building(monkeypatch):
    from delaysync import simulation
    from delaysync.simulation import memory

    monkeypatch.setattr(memory, "available_memory", lambda: 16 * 2**30)

    def refuse():
        with pytest.raises(MemoryEstimateError, match=r"10+ agents .* needs about .* GiB but only 16 GiB"):
            simulation.check_scenario_memory(10**9, 200, 3, 1, 10, 10)

    assert _traced_peak(refuse) < 2**20  # refused from the sizes alone: nothing of N's size was allocated
    assert simulation.check_scenario_memory(10**6, 200, 3, 1, 10, 10) < 2 * 2**30


def test_memory_estimates_do_not_grow_with_N_times_T():
    from delaysync.simulation import estimate_memory

    for engine in ("numpy", "compiled"):
        a = estimate_memory(10_000, 100, 3, 6, 1, 3, 10, 10, engine=engine)
        b = estimate_memory(10_000, 200_000, 3, 6, 1, 3, 10, 10, engine=engine)
        assert b - a < 200_000 * 200  # only the O(T) reference grows with T
    # the compiled engine keeps rings only for agents with children, never for the whole horizon
    assert estimate_memory(10**6, 200, 3, 6, 1, 3, 10, 10, engine="compiled") < 2**30


def test_single_agent_and_zero_steps(numba, ex1_protocol, exo1):
    one = Tree.from_parents([-1], root_delay=0)
    assert_same(*both(one, ex1_protocol, exo1, 30, record_errors=True))
    tree = random_tree(20, delay=[0, 3], seed=1)
    assert_same(*both(tree, ex1_protocol, exo1, 0, record="all"))


# ------------------------------------------------------ depth-first subtree schedule
@pytest.mark.parametrize("shape", ["random", "star", "kary", "path", "caterpillar"])
@pytest.mark.parametrize("threads", [1, 2])
def test_subtree_and_level_schedules_agree_with_numpy(ec, ex1_protocol, exo1, shape, threads):
    rng = np.random.default_rng(11)
    if shape == "random":
        tree = random_tree(3000, delay=[0, 6], protocol_delay=[0, 6], root_delay=1, weight=[0.5, 2], seed=3)
    elif shape == "star":
        tree = star_tree(400, delay=[0, 4], protocol_delay=[0, 4], seed=1)
    elif shape == "kary":
        tree = kary_tree(1500, 3, delay=[0, 5], protocol_delay=[1, 5], seed=2)
    elif shape == "path":
        tree = path_tree(300, delay=[0, 3], protocol_delay=[0, 3], seed=4)
    else:  # a spine with a leaf on every node: siblings and uncles interleave in preorder
        edges = [(i, i + 1, 1.0, int(rng.integers(0, 4)), int(rng.integers(0, 4))) for i in range(1, 200)]
        edges += [(i, 1000 + i, 1.0, int(rng.integers(0, 4)), int(rng.integers(0, 4))) for i in range(1, 200)]
        tree = Tree.from_edges(edges, root_delay=2)
    groups = make_groups(tree, ex1_protocol)
    X0 = [rng.standard_normal((tree.n_agents, 3))]
    inp = engine_input(tree, groups, X0, exo1, 80, "initial", record_errors=True)
    ref = numpy_engine.run(inp)
    for layout in ("subtrees", "levels"):
        out = ec.run(inp, threads=threads, layout=layout)
        assert out.extra["schedule"] == layout
        scale = max(1.0, float(np.nanmax(ref.max_error)))
        both_nan = np.isnan(out.errors) & np.isnan(ref.errors)
        assert np.array_equal(np.isnan(out.errors), np.isnan(ref.errors))
        assert np.max(np.abs(np.where(both_nan, 0, out.errors - ref.errors))) <= 1e-12 * scale


@pytest.mark.slow
def test_subtree_schedule_keeps_rings_small_and_balanced(ec):
    tree = random_tree(200_000, delay=[1, 10], seed=5)
    sc = ec.subtree_schedule(tree, 2)
    assert sc.mode == "subtrees"
    assert sorted(sc.order) == list(range(200_000)) and np.all(sc.pos[sc.order] == np.arange(200_000))
    assert np.all(sc.pos[tree.parent[1:]] < sc.pos[np.arange(1, 200_000)])  # parents run before children
    assert sc.nrows < 2_000  # rings per depth per chunk, not one per parent (~100 000 parents)
    assert sc.seg_par[1] and (sc.chunk_hi - sc.chunk_lo).max() < 2 * 200_000 / sc.chunk_lo.size  # similar sizes
