"""Issue 16: tests that kill the mutants mutmut left alive in closedloop.py and analysis/verdict.py.

Every expectation is written out by hand from the definitions (paper eq. (9), SPEC §5 and §7):
c_i = a/(2 + a) with 1/2 for the root, D̄ = I − (2I + D_in)⁻¹ L̄, the closed-loop blocks of the
generic form, the bound tolerance·(1 + max‖ref‖) and the settling rules, never by calling the
code under test a second way.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

import delaysync.network.tree as tree_module
from delaysync import Tree, design, design_heterogeneous
from delaysync.analysis.horizon import HorizonInfo
from delaysync.analysis.verdict import error_bound, is_synchronized, settling_step, verdict, verdict_from_errors
from delaysync.closedloop import (
    closed_loop_matrix,
    coefficients,
    coupling_coefficients,
    dbar,
    local_loop,
    make_groups,
)
from delaysync.errors import ModelError
from delaysync.examples import EX1_H, EX1_K, example1_agent, example2_exosystem, example2_models


# ------------------------------------------------------------------ c_i and D̄ (eq. (9))
def test_coupling_coefficients_by_hand():
    c = coupling_coefficients([7.0, 1.0, 2.0, 0.5, 6.0])
    assert c.tolist() == pytest.approx([0.5, 1 / 3, 1 / 2, 0.2, 0.75], rel=1e-15)  # root: 1/2 whatever its weight
    assert coupling_coefficients([]).size == 0


def test_dbar_of_a_small_tree_by_hand():
    # root 1, children 2 (weight 2) and 3 (weight 1), grandchild 4 under 3 (weight 0.5)
    tree = Tree.from_edges([(1, 2, 2.0, 0, 0), (1, 3, 1.0, 0, 0), (3, 4, 0.5, 0, 0)], root=1)
    idx = {lab: tree.index(lab) for lab in (1, 2, 3, 4)}
    # L̄ row i = a_ij (e_i − e_j), (2I + D_in)⁻¹ scales it by 1/(2 + a_ij): D̄ = I − that. The root has no
    # agent in-neighbour (D_in = 0) and L̄ pins it to the exosystem with weight 1: d̄_rr = 1 − 1/2
    want = np.eye(4)
    for child, parent, a in ((2, 1, 2.0), (3, 1, 1.0), (4, 3, 0.5)):
        i, j = idx[child], idx[parent]
        want[i, i] = 1 - a / (2 + a)
        want[i, j] = a / (2 + a)
    want[idx[1], idx[1]] = 1 - 1 / (2 + 0)
    assert np.allclose(dbar(tree), want, rtol=0, atol=1e-15)
    c = coefficients(tree)
    assert not c.flags.writeable
    assert c[idx[4]] == pytest.approx(0.2) and c[idx[2]] == pytest.approx(0.5) and c[idx[1]] == 0.5


# ------------------------------------------------------------------ the generic closed loop
def _generic(rng, n=3, nc=2, m=1, p=1, nxi=2, pm=2):
    agent = SimpleNamespace(
        A=rng.standard_normal((n, n)), B=rng.standard_normal((n, m)), C=rng.standard_normal((p, n)),
        Cm=rng.standard_normal((pm, n)), n=n, p=p,
    )  # fmt: skip
    ctrl = SimpleNamespace(
        Ac=rng.standard_normal((nc, nc)), B1=rng.standard_normal((nc, p)), B2=rng.standard_normal((nc, nxi)),
        Bz=rng.standard_normal((nc, pm)), Fc=rng.standard_normal((m, nc)), Hc=rng.standard_normal((nxi, nc)),
    )  # fmt: skip
    return agent, ctrl


def _step_by_hand(agent, ctrl, c, x, xc, y_par, xi_par):
    """One step of x⁺ = A x + B F_c x_c, x_c⁺ = A_c x_c + B_1 ζ̄ + B_2 ζ̂ + B_z C^m x (ζ̄, ζ̂ of eq. (8), (10))."""
    zbar = c * (agent.C @ x - y_par)
    zhat = c * (ctrl.Hc @ xc - xi_par)
    return (
        agent.A @ x + agent.B @ (ctrl.Fc @ xc),
        ctrl.Ac @ xc + ctrl.B1 @ zbar + ctrl.B2 @ zhat + ctrl.Bz @ (agent.Cm @ x),
    )


@pytest.mark.parametrize("c", [0.0, 0.3, 0.5])
def test_local_loop_is_one_step_of_the_generic_protocol(c):
    rng = np.random.default_rng(11)
    agent, ctrl = _generic(rng)
    M, N, O = local_loop(agent, ctrl, c)
    x, xc = rng.standard_normal(3), rng.standard_normal(2)
    y_par, xi_par = rng.standard_normal(1), rng.standard_normal(2)
    x1, xc1 = _step_by_hand(agent, ctrl, c, x, xc, y_par, xi_par)
    W = np.concatenate([x, xc])
    # W⁺ = M_c W − c N (y, ξ)_parent, and (y, ξ) = O W
    assert np.allclose(M @ W - c * N @ np.concatenate([y_par, xi_par]), np.concatenate([x1, xc1]), atol=1e-12)
    assert np.allclose(O @ W, np.concatenate([agent.C @ x, ctrl.Hc @ xc]), atol=1e-12)
    assert M.shape == (5, 5) and N.shape == (5, 3) and O.shape == (3, 5)


def test_closed_loop_matrix_is_the_stacked_step():
    """Delay-free, y_r = 0: one step of the whole network by hand equals the closed-loop matrix times the state."""
    rng = np.random.default_rng(5)
    agents = [_generic(rng), _generic(rng, n=2, nc=3)]
    tree = Tree.from_edges([(1, 2, 2.0, 0, 0), (1, 3, 0.5, 0, 0), (2, 4, 1.0, 0, 0)], root=1)
    model = {tree.index(1): 0, tree.index(2): 1, tree.index(3): 0, tree.index(4): 1}
    groups = [
        (*agents[k], np.array(sorted(i for i, g in model.items() if g == k))) for k in (0, 1)
    ]  # (agent, controller, indices) triples
    c = [0.5] + [w / (2 + w) for w in tree.weight[1:]]
    x = {i: rng.standard_normal(agents[model[i]][0].n) for i in range(4)}
    xc = {i: rng.standard_normal(agents[model[i]][1].Ac.shape[0]) for i in range(4)}
    want = []
    for i in range(4):
        agent, ctrl = agents[model[i]]
        j = int(tree.parent[i])
        if j < 0:  # the root's parent is the exosystem: y_r = 0, ξ = 0
            y_par, xi_par = np.zeros(agent.p), np.zeros(ctrl.Hc.shape[0])
        else:
            pa, pc = agents[model[j]]
            y_par, xi_par = pa.C @ x[j], pc.Hc @ xc[j]
        want += list(np.concatenate(_step_by_hand(agent, ctrl, c[i], x[i], xc[i], y_par, xi_par)))
    W = np.concatenate([np.concatenate([x[i], xc[i]]) for i in range(4)])
    assert np.allclose(closed_loop_matrix(tree, groups) @ W, want, atol=1e-12)


# ------------------------------------------------------------------ bound and settling (SPEC §5)
def test_error_bound_by_hand():
    ref = np.array([[3.0, 4.0], [1.0, 0.0], [0.0, -12.0]])  # norms 5, 1, 12
    assert error_bound(1e-3, ref) == pytest.approx(1e-3 * 13, rel=1e-15)
    assert error_bound(2.0, np.zeros((0, 2))) == 2.0  # no reference: 1 + 0


def test_is_synchronized_edges():
    assert is_synchronized(np.array([1e-7, 2e-7]), 2e-7)  # ≤, not <
    assert not is_synchronized(np.array([1e-7, 2.1e-7]), 2e-7)
    assert not is_synchronized(np.array([]), 1.0)
    assert not is_synchronized(np.array([1e-9, np.nan]), 1.0)  # an agent without an error yet
    assert not is_synchronized(np.array([1e-9]), np.inf)


def test_settling_step_edges():
    e = np.array([5.0, 1e-9, 3.0, 1e-9, 1e-9])
    assert settling_step(e, 1e-6, 0) == 3
    assert settling_step(e, 1e-6, 4) == 4  # not before every agent has an error
    assert settling_step(e, 1e-6, 5) is None  # first_complete > T
    assert settling_step(np.full(4, 1e-9), 1e-6, 2) == 2  # all within: from first_complete
    assert settling_step(np.full(4, 1e-9), 1e-6, 0) == 0
    assert settling_step(np.array([1e-9, 1e-9, 1.0]), 1e-6, 0) is None  # the last step breaks it
    assert settling_step(np.array([2.0, 1e-6]), 1e-6, 0) == 1  # the bound itself holds


# ------------------------------------------------------------------ the verdict's boundaries (SPEC §7)
def _hi(H, first=0, depth=1):
    return HorizonInfo(H, 2, "protocol", 1, first, depth, np.array([0, H]))


def test_synchronized_exactly_at_horizon_plus_window():
    e = np.where(np.arange(61.0) < 20, 1.0, 1e-9)  # settles at 20; T = 60
    v = verdict_from_errors(e, 1e-6, _hi(40), 20)  # T = H + w exactly
    assert (v.synchronized, v.settling_step, v.window, v.information_horizon) == (True, 20, 20, 40)
    v = verdict_from_errors(e, 1e-6, _hi(41), 20)  # one step short
    assert (v.synchronized, v.status, v.steps_needed) == (False, "horizon_short", 61)
    e2 = np.where(np.arange(61.0) < 41, 1.0, 1e-9)  # settles at 41 > H = 30: needs s + w = 61
    v = verdict_from_errors(e2, 1e-6, _hi(30), 20)
    assert (v.synchronized, v.status, v.steps_needed) == (False, "not_settled", 61)
    v = verdict_from_errors(e2[:-1], 1e-6, _hi(30), 19)  # T = 59 ≥ H + w = 49: settled at 41, needs 60
    assert (v.status, v.steps_needed) == ("not_settled", 60)


def test_errors_before_the_longest_path_delay_do_not_count():
    e = np.concatenate([np.full(10, np.nan), np.full(5, 1e3), np.full(46, 1e-9)])
    v = verdict_from_errors(e, 1e-6, _hi(12, first=10), 20)
    assert v.synchronized and v.settling_step == 15 and v.transient_peak == 1e3
    nan_tail = e.copy()
    nan_tail[30] = np.nan  # an agent lost its error after κ_ir: overflow, not synchronized
    assert verdict_from_errors(nan_tail, 1e-6, _hi(12, first=10), 20).status == "overflow"
    assert verdict_from_errors(e, np.inf, _hi(12, first=10), 20).status == "overflow"


def test_no_error_yet_needs_path_delay_plus_window():
    v = verdict_from_errors(np.full(8, np.nan), 1e-6, _hi(5, first=9), 7)
    # at least the longest path delay 9 plus the window 7; the hint adds the decay still to come
    assert v.status == "no_error_yet" and not v.synchronized and v.steps_needed >= 16
    assert "shorter than the longest path delay 9" in v.message and f"run at least {v.steps_needed} steps" in v.message


def test_plain_verdict_without_a_horizon():
    ref = np.array([[3.0, 4.0]] * 6)  # bound = 1e-6 · 6
    e = np.array([1.0, 1.0, 5e-6, 5e-6, 5e-6, 5e-6])
    v = verdict(np.array([5e-6, 4e-6]), e, ref, 1e-6, np.array([0, 1]))
    assert v.synchronized and v.settling_step == 2 and v.bound == pytest.approx(6e-6) and v.status == "synchronized"
    v = verdict(np.array([7e-6, 4e-6]), e, ref, 1e-6, np.array([0, 1]))
    assert not v.synchronized and v.settling_step is None and v.status == "above_bound"
    v = verdict(np.array([np.nan, np.nan]), e, ref, 1e-6, np.array([0, 9]))
    assert v.status == "no_error_yet" and not v.synchronized


# ------------------------------------------------------------------ the plain rule (no horizon: 0.1's verdict)
def test_plain_verdict_by_hand():
    """verdict() without a horizon, field by field (mutmut of stop 23 left 15 mutants of it alive)."""
    ref = np.zeros((6, 1))  # T = 5, bound = tolerance · (1 + 0)
    tol = 1e-3
    m = np.array([np.nan, 2.0, 0.5, 1e-4, 1e-5, 1e-6])
    v = verdict(np.array([1e-6, 5e-7]), m, ref, tol, np.array([1, 1]))
    assert (v.status, v.synchronized, v.settling_step) == ("synchronized", True, 3)
    assert (v.tolerance, v.bound, v.transient_peak) == (1e-3, 1e-3, 2.0)
    assert v.roundoff_floor > 0 and v.message == "synchronized: max_i ||e_i(T)|| <= 0.001 from step 3 on"
    # every agent has an error exactly at T: decided by the bound, not "no error yet"
    assert verdict(np.array([1e-6]), m, ref, tol, np.array([5])).status == "synchronized"
    late = verdict(np.array([np.nan]), m, ref, tol, np.array([6]))
    assert (late.status, late.synchronized) == ("no_error_yet", False)
    assert late.message == "the horizon T = 5 is shorter than the longest path delay 6: some agents have no error yet"
    # a finite bound with a non-finite error: overflow (either condition alone suffices)
    over = verdict(np.array([np.inf, 1e-6]), m, ref, tol, np.array([1, 1]))
    assert over.status == "overflow" and over.message.startswith("not synchronized: the run overflowed")
    big = verdict(np.array([0.25, 1e-6]), m, ref, tol, np.array([1, 1]))
    assert (big.status, big.settling_step) == ("above_bound", None)
    assert big.message == "not synchronized: max_i ||e_i(T)|| = 0.25 > 0.001"


def test_boundaries_of_no_error_yet_and_roundoff_by_hand():
    """The edges mutmut found unguarded in verdict_from_errors: κ_ir = T, and the round-off rule's two comparisons."""
    # the longest path delay equals T: every agent has an error at T, so the run is judged (here: horizon_short,
    # T < H + w), never "no error yet"; one step more and it is no_error_yet
    e = np.full(11, 1e-9)
    assert verdict_from_errors(e, 1e-6, _hi(5, first=10), 20).status == "horizon_short"
    late = verdict_from_errors(e, 1e-6, _hi(5, first=11), 20)
    assert (late.status, late.synchronized) == ("no_error_yet", False)
    # round-off: a floor above the bound and a final error at most the floor (equality included) is "roundoff"
    # (floor ≥ bound would be the same rule: with floor = bound a final error ≤ floor meets the bound and settles)
    e = np.full(61, 5e-6)
    v = verdict_from_errors(e, 1e-6, _hi(10), 20, floor=5e-6)  # final == floor > bound
    assert (v.status, v.synchronized, v.roundoff_floor) == ("roundoff", False, 5e-6)
    assert verdict_from_errors(e, 1e-6, _hi(10), 20, floor=4e-6).status == "above_bound"  # final > floor


# ------------------------------------------------------------------ make_groups (the pairing rules)
def _pool():
    models = example2_models()
    return models, design_heterogeneous(models, example2_exosystem())


def test_make_groups_homogeneous_checks_the_model_and_index_dtype(monkeypatch):

    agent = example1_agent()
    protocol = design(agent, K=EX1_K, H=EX1_H)
    tree = Tree.from_edges([(1, 2), (1, 3), (3, 4)], root=1)
    (g,) = make_groups(tree, protocol, agent)  # the same model: accepted
    assert g.index.tolist() == [0, 1, 2, 3] and g.index.dtype == np.int64 and g.agent is not None
    other = type(agent)(agent.A * 0.5, agent.B, agent.C)
    with pytest.raises(
        ModelError, match="^agent: the agents' model differs from the one the protocol was designed for$"
    ):
        make_groups(tree, protocol, other)
    # a compact tree (int32 parents) gets int32 indices: 4 bytes per agent
    monkeypatch.setattr(tree_module, "COMPACT_MIN_AGENTS", 4)
    big = Tree.from_parents([-1, 0, 0, 1, 3])
    assert big.parent.dtype == np.int32
    (gb,) = make_groups(big, protocol)
    assert gb.index.dtype == np.int32 and gb.index.tolist() == [0, 1, 2, 3, 4]


def test_make_groups_heterogeneous_pairs_and_messages():

    models, proto = _pool()
    tree = Tree.from_edges([(1, 2)], root=1)
    # a mapping with two entries is a mapping, not a (models, model_index) pair
    groups = make_groups(tree, proto, {1: models[1], 2: models[3]})
    assert {g.agent.name: g.index.tolist() for g in groups} == {"type-b": [0], "type-d": [1]}
    # labels as written in a file: "1", "2" for integer labels
    groups = make_groups(tree, proto, {"1": models[0], "2": models[0]})
    assert [(g.agent.name, g.index.tolist()) for g in groups] == [("type-a", [0, 1])]
    # (models, model_index)
    groups = make_groups(tree, proto, (models[:2], [1, 0]))
    assert {g.agent.name: g.index.tolist() for g in groups} == {"type-a": [1], "type-b": [0]}
    with pytest.raises(
        ModelError, match=r"^models: heterogeneous agents need a mapping label → Agent or \(models, model_index\)$"
    ):
        make_groups(tree, proto)
    with pytest.raises(ModelError, match=r"^models: model_index has 3 entries for 2 agents$"):
        make_groups(tree, proto, (models, [0, 1, 2]))
    with pytest.raises(ModelError, match=r"^models: node 2 has no model$"):
        make_groups(tree, proto, {1: models[0]})
    with pytest.raises(ModelError, match=r"^models: node 2 is mapped to str, not an Agent$"):
        make_groups(tree, proto, {1: models[0], 2: "type-a"})


def test_make_groups_deprecated_agents_keyword():

    models, proto = _pool()
    tree = Tree.from_edges([(1, 2)], root=1)
    with pytest.warns(DeprecationWarning, match=r"^make_groups\(agents=\.\.\.\) is deprecated"):
        groups = make_groups(tree, proto, agents={1: models[2], 2: models[2]})
    assert [(g.agent.name, g.index.tolist()) for g in groups] == [("type-c", [0, 1])]


# ------------------------------------------------------------------ verdict_from_errors: steps_needed by hand
def _k_by_loop(level, bound, rho, d):
    """Smallest k ≥ 0 with level · max(1, C(k, d)) · ρ^k ≤ bound (a Jordan chain of order d)."""
    k = 0
    while level * max(1, math.comb(k, d)) * rho**k > bound:
        k += 1
    return k


def _w_by_loop(rho, peak, bound, d):
    """The hint's window: max(10, d + 1, smallest w with peak · ρ^w ≤ bound)."""
    w = 0
    while peak * rho**w > bound:
        w += 1
    return max(10, d + 1, w)


def test_steps_needed_of_no_error_yet_by_hand():
    e = np.full(8, np.nan)  # T = 7 < κ_ir = 9
    v = verdict_from_errors(e, 1e-6, _hi(5, first=9), 7)
    assert (v.status, v.steps_needed) == ("no_error_yet", 9 + 10)  # no ρ: max(H, κ) + max(10, d + 1)
    assert v.message == (
        "the horizon T = 7 is shorter than the longest path delay 9: some agents have no error yet; "
        "run at least 19 steps"
    )
    # with ρ and no error seen: the peak counts as 0 (no decay); window max(10, 2) → max(9, 5 + 0) + 10
    v = verdict_from_errors(e, 1e-6, _hi(5, first=9), 7, rho=0.5)
    assert v.steps_needed == 19
    # the certificate's peak estimate 1e3 stands in for the unseen transient: s = max(9, 5 + k), w from 1e3
    k, w = _k_by_loop(1e3, 1e-6, 0.5, 1), _w_by_loop(0.5, 1e3, 1e-6, 1)
    # 1e3 · 35 · 0.5^35 = 1.02e-6 > 1e-6 ≥ 1e3 · 36 · 0.5^36 = 5.2e-7; 1e3 · 0.5^30 = 9.3e-7 ≤ 1e-6 < 1e3 · 0.5^29
    assert (k, w) == (36, 30)
    v = verdict_from_errors(e, 1e-6, _hi(5, first=9), 7, rho=0.5, peak_estimate=1e3)
    assert v.steps_needed == max(9, 5 + k) + w
    # the window passed in counts too: need = max(H, κ) + 40 beats the hint
    assert verdict_from_errors(e, 1e-6, _hi(5, first=9), 40, rho=0.5).steps_needed == 49


def test_steps_needed_of_horizon_short_by_hand():
    # settled at s = 50 > H = 41, T = 60 < H + w = 61: needs max(s, H) + w = 70 (not H + w = 61)
    e = np.where(np.arange(61.0) < 50, 1.0, 1e-9)
    v = verdict_from_errors(e, 1e-6, _hi(41), 20)
    assert (v.status, v.steps_needed) == ("horizon_short", 70)
    assert v.message.endswith("run at least 70 steps")
    # T = 60 ≥ H = 50, errors 1e-3 throughout (never settled), ρ = 0.5, depth 0, bound 1e-6:
    # the hint reads the decay from the run: j = 10 (1e-3 · 0.5^10 ≤ 1e-6), τ = 10; the peak-based s is
    # 50 + 10 = 60; s = max(60 + 10, min(60, 60 + 40)) = 70; window max(10, ⌈log2 1e3⌉ = 10) → 80
    e = np.full(61, 1e-3)
    v = verdict_from_errors(e, 1e-6, _hi(50, depth=0), 20, rho=0.5)
    assert (v.status, v.steps_needed) == ("horizon_short", 80)
    # T < H: the final error is not the decay after H, the hint does not read it: s = 70 + 10, need = 90
    v = verdict_from_errors(e, 1e-6, _hi(70, depth=0), 20, rho=0.5)
    assert (v.status, v.steps_needed) == ("horizon_short", 90)


def test_steps_needed_of_above_bound_by_hand():
    e = np.full(201, 1e-3)  # T = 200 ≥ H + w: decided on the bound, never met
    v = verdict_from_errors(e, 1e-6, _hi(30, depth=0), 20, rho=0.5)
    # j = 10 from the run (τ = 170); s = max(210, min(30 + 10, 240)) = 210; w = 10 → 220
    assert (v.status, v.steps_needed) == ("above_bound", 220)
    assert v.message == "not synchronized: max_i ||e_i(T)|| = 0.001 > 1e-06; run at least 220 steps"
    # a peak estimate above the seen peak enters the window (not the run-based j): w = ⌈log2 1e12⌉ = 40
    v = verdict_from_errors(e, 1e-6, _hi(30, depth=0), 20, rho=0.5, peak_estimate=1e6)
    assert v.steps_needed == max(30 + 40, 200 + 10 + 40, 201)
    # a non-finite estimate is ignored
    assert verdict_from_errors(e, 1e-6, _hi(30, depth=0), 20, rho=0.5, peak_estimate=np.inf).steps_needed == 220
    # without ρ: no hint in the message (steps_needed is the rule of 0.2, max(H, κ) + 10)
    v = verdict_from_errors(e, 1e-6, _hi(30, depth=0), 20)
    assert v.message == "not synchronized: max_i ||e_i(T)|| = 0.001 > 1e-06" and v.steps_needed == 40
    assert (v.rho, v.window, v.information_horizon, v.tolerance) == (None, 20, 30, pytest.approx(np.nan, nan_ok=True))


def test_steps_needed_of_settled_verdicts_and_the_fields():
    e = np.where(np.arange(101.0) < 50, 1.0, 1e-9)
    v = verdict_from_errors(e, 1e-6, _hi(30), 20, tolerance=1e-7, rho=0.5)
    assert (v.status, v.synchronized, v.settling_step, v.steps_needed) == ("synchronized", True, 50, 70)
    assert v.message == "synchronized: max_i ||e_i(T)|| <= 1e-06 from step 50 on"
    assert (v.tolerance, v.bound, v.rho, v.window, v.information_horizon) == (1e-7, 1e-6, 0.5, 20, 30)
    assert v.roundoff_floor == pytest.approx(100 * 2.0**-52, rel=1e-15, abs=0)  # peak 1 → 100 ε
    # settled at 90 > H: not settled until 90 + 20
    e = np.where(np.arange(101.0) < 90, 1.0, 1e-9)
    v = verdict_from_errors(e, 1e-6, _hi(30), 20, rho=0.5)
    assert (v.status, v.steps_needed) == ("not_settled", 110)
    assert v.message == (
        "not synchronized yet: the bound has held only since k = 90 (it must hold 20 steps after the "
        "information horizon 30); run at least 110 steps"
    )
    # stable defaults to ρ < 1; an explicit stable=True overrides ρ ≥ 1
    assert verdict_from_errors(np.full(101, 1e-9), 1e-6, _hi(30), 20, rho=0.999).status == "synchronized"
    assert verdict_from_errors(np.full(101, 1e-9), 1e-6, _hi(30), 20, rho=1.2, stable=True).status == "synchronized"


def test_decided_failures_are_not_synchronized_and_say_why():
    e = np.full(201, 1e-3)
    v = verdict_from_errors(e, 1e-6, _hi(30), 20, rho=0.5)
    assert v.status == "above_bound" and v.synchronized is False and v.exit_code == 1
    e2 = e.copy()
    e2[150] = np.inf
    v = verdict_from_errors(e2, 1e-6, _hi(30), 20)
    assert v.status == "overflow" and v.synchronized is False and v.steps_needed is None
    assert v.message == (
        "not synchronized: the run overflowed double precision (non-finite reference or errors); "
        "scale down exosystem.x0 or the initial states"
    )
    # unstable: the message reports the error at T (the last entry), NaN for an empty run
    v = verdict_from_errors(np.array([4.0, 0.5, 0.25]), 1e-6, _hi(0), 10, rho=1.2)
    assert v.message.endswith("(max_i ||e_i(T)|| = 0.25, bound 1e-06)")
    v = verdict_from_errors(np.array([]), 1e-6, _hi(0), 10, rho=1.2)
    assert v.status == "unstable" and v.message.endswith("(max_i ||e_i(T)|| = nan, bound 1e-06)")


def test_steps_needed_of_horizon_short_edges_by_hand():
    # κ_ir = 30 > H = 20, window 25, T = 35 < H + w = 45, never below the bound, no ρ:
    # max(H, κ) + w = 55 beats H + w = 45 and the hint max(H, κ) + 10 = 40
    v = verdict_from_errors(np.full(36, 1.0), 1e-6, _hi(20, first=30), 25)
    assert (v.status, v.steps_needed) == ("horizon_short", 55)
    assert "the bound must then hold for 25 steps" in v.message
    # T = H = 50: the run's own decay counts from T = H on (τ = max(T − H, 1) = 1). Peak 1e30, final 1e-3,
    # ρ = 0.5, depth 0, bound 1e-6: the peak-based s = 50 + ⌈log2 1e36⌉ = 50 + 120 = 170; from the run
    # j = 10 (1e-3 · 2^-10 ≤ 1e-6), s = max(60, min(170, 50 + 40)) = 90; window ⌈log2 1e36⌉ = 120 → 210
    e = np.concatenate([[1e30], np.full(50, 1e-3)])
    v = verdict_from_errors(e, 1e-6, _hi(50, depth=0), 20, rho=0.5)
    assert (v.status, v.steps_needed) == ("horizon_short", 90 + 120)
