"""A horizon extension continues from the state reached: bit for bit one long run, for every engine path.

``simulate(T1, keep_state=True)`` then ``simulate(T2, resume_from=state)`` must give exactly
(``np.array_equal``) the per-agent final errors, the per-step maximum error and the final state of
one run to T2, on the numpy engine, the compiled lane kernels, the scalar kernel's levels schedule
and the pipelined chain, with both history rules and horizons shorter than the longest delay.
"""

import numpy as np
import pytest

from delaysync import Agent, DelaysyncError, Exosystem, design, random_tree, simulate
from delaysync.closedloop import make_groups
from delaysync.network import kary_tree, path_tree

from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K, HAVE_NUMBA

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="needs numba")
#: engine, DELAYSYNC_KERNEL, the schedule the compiled engine must report ("" for numpy)
PATHS = [
    ("numpy", "auto", ""),
    pytest.param("compiled", "auto", "lanes", marks=needs_numba),
    pytest.param("compiled", "scalar", "levels", marks=needs_numba),
]


@pytest.fixture(scope="module")
def ex1():
    return design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H), Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])


def assert_identical(a, b):
    assert np.array_equal(a.errors_final, b.errors_final, equal_nan=True)
    assert np.array_equal(a.max_error, b.max_error, equal_nan=True)
    sa, sb = a.engine_state, b.engine_state
    assert sa.step == sb.step and np.array_equal(sa.W, sb.W) and np.array_equal(sa.parents, sb.parents)
    assert np.array_equal(sa.history, sb.history)
    assert a.synchronized == b.synchronized and a.settling_step == b.settling_step


def chained(tree, protocol, exo, horizons, engine, **kw):
    res = None
    for T in horizons:
        state = None if res is None else res.engine_state
        res = simulate(tree, protocol, exo, T, engine=engine, keep_state=True, resume_from=state, **kw)
    return res


@pytest.mark.parametrize("engine,kernel,schedule", PATHS)
@pytest.mark.parametrize("history", ["zero", "initial"])
def test_extension_equals_one_long_run(ex1, monkeypatch, engine, kernel, schedule, history):
    monkeypatch.setenv("DELAYSYNC_KERNEL", kernel)
    protocol, exo = ex1
    tree = random_tree(700, delay=[1, 30], protocol_delay=[0, 40], root_delay=55, weight=[0.5, 2], seed=4)
    long = simulate(tree, protocol, exo, 400, engine=engine, history=history, keep_state=True, seed=3)
    # 7 and 25 lie below the longest link delay (40): the state holds steps before k = 0 too
    ext = chained(tree, protocol, exo, [7, 25, 160, 400], engine, history=history, seed=3)
    assert long.engine == ext.engine == engine
    assert_identical(long, ext)
    assert np.isfinite(long.max_error[-1]) and np.all(np.isnan(long.max_error[:55]))


@pytest.mark.parametrize("engine,kernel,schedule", PATHS)
def test_extension_heterogeneous(monkeypatch, engine, kernel, schedule):
    from delaysync.io import load_scenario

    monkeypatch.setenv("DELAYSYNC_KERNEL", kernel)
    sc = load_scenario("paper-ex2-case3")
    protocol = sc.design()
    kw = dict(models=sc.models_arg(), engine=engine, seed=1)
    long = simulate(sc.tree, protocol, sc.exosystem, 300, keep_state=True, **kw)
    a = simulate(sc.tree, protocol, sc.exosystem, 120, keep_state=True, **kw)
    b = simulate(sc.tree, protocol, sc.exosystem, 300, keep_state=True, resume_from=a.engine_state, **kw)
    assert_identical(long, b)


@needs_numba
def test_extension_of_a_pipelined_chain(ex1):
    protocol, exo = ex1
    tree = path_tree(120, delay=[1, 6], protocol_delay=[0, 5], root_delay=2, seed=2)
    kw = dict(engine="compiled", keep_state=True, memory_limit=None)
    long = simulate(tree, protocol, exo, 2600, **kw)
    a = simulate(tree, protocol, exo, 1100, **kw)
    b = simulate(tree, protocol, exo, 2600, resume_from=a.engine_state, **kw)
    assert_identical(long, b)
    assert a.engine == b.engine == "compiled"


@needs_numba
def test_lanes_and_levels_states_agree(ex1, monkeypatch):
    """Both compiled paths keep the same state (the same bits, the same history layout), so either continues."""
    protocol, exo = ex1
    tree = kary_tree(400, 3, delay=[1, 9], protocol_delay=[1, 7], seed=5)
    a = simulate(tree, protocol, exo, 90, engine="compiled", keep_state=True)
    monkeypatch.setenv("DELAYSYNC_KERNEL", "scalar")
    b = simulate(tree, protocol, exo, 90, engine="compiled", keep_state=True)
    assert_identical(a, b)
    c = simulate(tree, protocol, exo, 200, engine="compiled", keep_state=True, resume_from=a.engine_state)
    monkeypatch.setenv("DELAYSYNC_KERNEL", "auto")
    d = simulate(tree, protocol, exo, 200, engine="compiled", keep_state=True)
    assert_identical(c, d)


@needs_numba
def test_lane_blocks_continue_and_are_continued(ex1, monkeypatch):
    """A deep chain (lane blocks: the whole horizon's rings are not needed) keeps the state of the
    scalar levels run, bit for bit: each continues the other, and a continuation is one long run."""
    protocol, exo = ex1
    tree = path_tree(300, delay=[1, 8], protocol_delay=[1, 6], root_delay=2, seed=7)
    kw = dict(engine="compiled", keep_state=True)
    long = simulate(tree, protocol, exo, 2600, **kw)
    a = simulate(tree, protocol, exo, 1100, **kw)
    assert_identical(long, simulate(tree, protocol, exo, 2600, resume_from=a.engine_state, **kw))
    monkeypatch.setenv("DELAYSYNC_KERNEL", "scalar")
    s = simulate(tree, protocol, exo, 1100, **kw)
    assert_identical(a, s)
    c = simulate(tree, protocol, exo, 2600, resume_from=a.engine_state, **kw)  # scalar continues lane blocks
    monkeypatch.setenv("DELAYSYNC_KERNEL", "auto")
    d = simulate(tree, protocol, exo, 2600, resume_from=s.engine_state, **kw)  # lane blocks continue scalar
    assert_identical(long, c)
    assert_identical(long, d)


def test_state_memory_is_per_parent_and_delay(ex1):
    protocol, exo = ex1
    tree = random_tree(300, delay=[1, 12], protocol_delay=[1, 5], seed=1)
    st = simulate(tree, protocol, exo, 500, engine="numpy", keep_state=True).engine_state
    kids = np.bincount(tree.parent[1:], minlength=tree.n_agents)
    assert st.history.shape == (np.count_nonzero(kids), 12, 4)  # O(N·D), not O(N·T)
    g = make_groups(tree, protocol)[0]
    assert st.W.shape == (300, g.agent.n + g.controller.nc) and st.step == 500


def test_resume_refusals(ex1):
    protocol, exo = ex1
    tree = random_tree(50, delay=[1, 3], seed=1)
    st = simulate(tree, protocol, exo, 40, engine="numpy", keep_state=True).engine_state
    with pytest.raises(DelaysyncError, match="must exceed"):
        simulate(tree, protocol, exo, 40, resume_from=st)
    with pytest.raises(DelaysyncError, match="recordings"):
        simulate(tree, protocol, exo, 80, resume_from=st, record=["1"])
    with pytest.raises(DelaysyncError, match="engine_state"):
        simulate(tree, protocol, exo, 80, resume_from={"step": 40})
    other = random_tree(60, delay=[1, 3], seed=2)
    with pytest.raises(DelaysyncError, match="does not continue"):
        simulate(other, protocol, exo, 80, resume_from=st)
    if HAVE_NUMBA:
        with pytest.raises(DelaysyncError, match="numpy engine"):
            simulate(tree, protocol, exo, 80, engine="compiled", resume_from=st)


@pytest.mark.parametrize("t", [389, 155, 530])
def test_sweep_extension_equals_one_run_at_the_final_horizon(t):
    """A built-in sweep trial that was extended gives exactly what one run to its final horizon gives."""
    from delaysync.sweep import load_sweep
    from delaysync.sweep.run import design_once
    from delaysync.sweep.trials import Context, _tree, run_trial, trial_params

    sw = load_sweep("sweep-homogeneous")
    ctx = Context(sw, design_once(sw))
    row = run_trial(ctx, t)
    assert row.extensions >= 1 and row.synchronized
    p = trial_params(sw, t)
    engine = "compiled" if HAVE_NUMBA else "numpy"  # the engine a sweep runs every trial on
    one = simulate(_tree(p), ctx.protocol, sw.scenario.exosystem, row.horizon, seed=p.state_seed,
                   history=sw.history, tolerance=sw.tolerance, initial_scale=p.initial_scale,
                   engine=engine)  # fmt: skip
    assert row.final_error == one.max_error_final and row.transient_peak == one.transient_peak
    assert row.settling_step == one.settling_step and row.verdict == one.verdict.status
