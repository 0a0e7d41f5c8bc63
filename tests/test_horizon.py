"""The information horizon, the settling-window verdict and predictions (issue 9, SPEC §7)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from delaysync import Agent, Exosystem, Tree, design, path_tree, random_tree, simulate
from delaysync.analysis.cascade import hop_gain, rho_network
from delaysync.analysis.horizon import (
    WINDOW_MIN,
    HorizonInfo,
    information_horizon,
    information_horizons,
    predict,
    roundoff_floor,
    settling_window,
)
from delaysync.analysis.verdict import verdict_from_errors
from delaysync.closedloop import make_groups
from delaysync.io.scenario import builtin_names, load_scenario

from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K

AGENT = Agent(EX1_A, EX1_B, EX1_C)
PROTOCOL = design(AGENT, K=EX1_K, H=EX1_H)
EXO = Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])
TOL = 1e-6


def _horizon_by_recursion(tree) -> dict:
    """H per label from the definition, by a plain recursion over labels (no arrays, no doubling)."""
    par = {c: (p, d, pd) for p, c, _w, d, pd in tree.edges()}
    memo = {}

    def H(lab):
        if lab not in memo:
            if lab == tree.root:
                memo[lab] = tree.root_delay
            else:
                p, d, pd = par[lab]
                memo[lab] = H(p) + max(d, pd)
        return memo[lab]

    return {lab: H(lab) for lab in tree.labels}


def _bound(ref, T):
    return TOL * (1.0 + float(np.max(np.linalg.norm(ref[: T + 1], axis=1))))


def _verdict(tree, res, T=None):
    """The verdict of the run truncated at T (a causal run's prefix is the shorter run)."""
    T = res.steps if T is None else T
    e = res.max_error[: T + 1]
    bound = _bound(res.reference, T)
    hi = information_horizon(tree)
    rho = rho_network(tree, make_groups(tree, PROTOCOL)).rho_network
    peak = float(np.nanmax(e)) if np.any(~np.isnan(e)) else np.nan
    return verdict_from_errors(e, bound, hi, settling_window(rho, peak, bound, hi.depth))


# ------------------------------------------------------------------ the horizon itself
@pytest.mark.parametrize("seed", range(6))
def test_horizon_matches_the_recursive_definition(seed):
    rng = np.random.default_rng(seed)
    tree = random_tree(
        int(rng.integers(1, 60)), delay=[0, 9], protocol_delay=[0, 40], root_delay=int(rng.integers(8)), seed=seed
    )
    want = _horizon_by_recursion(tree)
    got = information_horizons(tree)
    assert [want[lab] for lab in tree.labels] == got.tolist()
    hi = information_horizon(tree)
    assert hi.horizon == max(want.values())
    assert want[hi.agent] == hi.horizon
    assert hi.max_path_delay == int(tree.path_delays.max())
    assert hi.depth == tree.depth


def test_horizon_names_the_channel_and_sender():
    tree = Tree.from_edges(
        [dict(parent=1, child=2, delay=1, protocol_delay=100), dict(parent=2, child=3, delay=1, protocol_delay=100)],
        root=1,
        root_delay=1,
    )
    hi = information_horizon(tree)
    assert (hi.horizon, hi.agent, hi.channel, hi.sender) == (201, 3, "protocol", 2)
    assert "protocol channel of agent 3" in hi.describe() and "k = 201" in hi.describe()
    out = Tree.from_edges([dict(parent="a", child="b", delay=7, protocol_delay=2)], root="a", root_delay=3)
    assert (information_horizon(out).channel, information_horizon(out).horizon) == ("output", 10)
    solo = Tree.from_parents([-1], root_delay=4)
    h = information_horizon(solo)
    assert (h.horizon, h.channel, h.sender) == (4, "output", "exosystem")
    assert h.to_dict()["information_horizon"] == 4


def test_horizon_of_a_deep_path_and_a_million_agents():
    tree = path_tree(5000, delay=2, protocol_delay=3, root_delay=1)
    assert information_horizon(tree).horizon == 1 + 3 * 4999
    big = random_tree(10**6, delay=[0, 5], protocol_delay=[0, 9], seed=3)
    H = information_horizons(big)
    # parent-first sequential recurrence (independent of the pointer doubling)
    step = np.maximum(big.delay, big.protocol_delay)
    ref = np.empty(big.n_agents, np.int64)
    ref[0] = big.root_delay
    par = big.parent
    for i in range(1, big.n_agents):  # the one Python loop of the file, on purpose
        ref[i] = ref[par[i]] + step[i]
    assert np.array_equal(H, ref)


# ------------------------------------------------------------------ the issue's cases
CASES = {
    # (tree, short T, long T)
    "link kh=300": (Tree.from_edges([dict(parent=1, child=2, delay=1, protocol_delay=300)], root=1), 200, 1000),
    "path kh=100": (
        Tree.from_edges(
            [
                dict(parent=1, child=2, delay=1, protocol_delay=100),
                dict(parent=2, child=3, delay=1, protocol_delay=100),
            ],
            root=1,
            root_delay=1,
        ),
        199,
        600,
    ),
    "output channel late": (
        Tree.from_edges(
            [dict(parent=1, child=2, delay=150, protocol_delay=2), dict(parent=1, child=3, delay=1, protocol_delay=1)],
            root=1,
        ),
        170,
        600,
    ),
    "star, one slow link": (
        Tree.from_edges(
            [dict(parent=1, child=c, delay=1, protocol_delay=1 if c < 5 else 250) for c in range(2, 6)],
            root=1,
            root_delay=2,
        ),
        240,
        800,
    ),
}


@pytest.mark.parametrize("history", ["zero", "initial"])
@pytest.mark.parametrize("name", list(CASES))
def test_issue_cases_short_is_not_synchronized_long_is(name, history):
    tree, short, long = CASES[name]
    res = simulate(tree, PROTOCOL, EXO, long, history=history, engine="numpy")
    H = information_horizon(tree).horizon
    e = res.max_error
    bound = _bound(res.reference, long)
    # the derivation, checked on the run: quiet just before H, a jump right after it
    assert np.nanmax(e[H - 10 : H]) < 1e-3 * np.nanmax(e[H : H + 60])
    assert np.nanmax(e[H : H + 60]) > 1e3 * bound
    v_short = _verdict(tree, res, short)
    assert not v_short.synchronized and v_short.exit_code == 1
    assert v_short.status == "horizon_short"
    assert f"k = {H}" in v_short.message and "run at least" in v_short.message
    v_long = _verdict(tree, res, long)
    assert v_long.synchronized and v_long.exit_code == 0
    assert v_long.settling_step > H
    assert v_short.steps_needed <= v_long.settling_step + v_long.window


def test_issue_case_with_protocol_3():
    sc = load_scenario("paper-ex2-case1")
    pr = sc.design()
    labels = list(sc.tree.labels)
    tree = Tree.from_edges(
        [
            dict(parent=labels[0], child=labels[1], delay=1, protocol_delay=250),
            dict(parent=labels[0], child=labels[2], delay=2, protocol_delay=2),
        ],
        root=labels[0],
        root_delay=2,
    )
    res = simulate(tree, pr, sc.exosystem, 700, models=sc.models_arg(), engine="numpy")
    hi = information_horizon(tree)
    assert hi.horizon == 252
    rho = rho_network(tree, make_groups(tree, pr, sc.models_arg())).rho_network
    for T, want in ((240, False), (700, True)):
        e = res.max_error[: T + 1]
        b = _bound(res.reference, T)
        v = verdict_from_errors(e, b, hi, settling_window(rho, np.nanmax(e), b, hi.depth))
        assert v.synchronized is want, v.message
    assert np.nanmax(res.max_error[252:300]) > 1e-3


@pytest.mark.parametrize("name", builtin_names())
def test_builtin_scenarios_verdict_from_its_definition(name):
    """Each built-in scenario synchronizes, and its verdict's numbers follow from the run's errors by
    the definitions (a plain scan and a recursion here, not the library's verdict code)."""
    sc = load_scenario(name)
    res = sc.simulate(sc.design(), engine="numpy")
    e, T = res.max_error, res.steps
    bound = sc.tolerance * (1 + max(np.linalg.norm(r) for r in res.reference))
    assert res.bound == pytest.approx(bound, rel=1e-12)
    first = max(_path_delay_by_recursion(sc.tree).values())
    k = T + 1
    while k > first and e[k - 1] <= bound:  # the settling step: first k from which the bound holds to T
        k -= 1
    H = max(_horizon_by_recursion(sc.tree).values())
    w = res.verdict.window
    assert w >= max(10, sc.tree.depth + 1)
    assert res.synchronized and res.verdict.status == "synchronized"
    assert res.settling_step == k and T >= max(k, H) + w
    assert res.verdict.information_horizon == H


def _path_delay_by_recursion(tree) -> dict:
    """κ_ir per label: κ_1r plus the output delays of the links on the path (plain recursion)."""
    par = {c: (p, d) for p, c, _w, d, _pd in tree.edges()}

    def kap(lab):
        return tree.root_delay if lab == tree.root else kap(par[lab][0]) + par[lab][1]

    return {lab: kap(lab) for lab in tree.labels}


# ------------------------------------------------------------------ the property: T says so, 4T agrees
@st.composite
def trees(draw):
    n = draw(st.integers(1, 6))
    parent = [-1] + [draw(st.integers(0, i - 1)) for i in range(1, n)]
    kap = [0] + [draw(st.integers(0, 8)) for _ in range(1, n)]
    slow = st.integers(20, 90)
    kaph = [0] + [draw(st.one_of(st.integers(0, 8), slow)) for _ in range(1, n)]
    w = [1.0] + [draw(st.sampled_from([0.3, 0.6, 1.0, 1.7, 2.0])) for _ in range(1, n)]
    return Tree.from_parents(parent, weight=w, delay=kap, protocol_delay=kaph, root_delay=draw(st.integers(0, 4)))


# 200 examples here (~40 s); the 1 000-example campaign of issue 17 is benchmarks/verdict_campaign.py
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tree=trees(), T=st.integers(10, 200), seed=st.integers(0, 2**16), history=st.sampled_from(["zero", "initial"]))
def test_a_synchronized_verdict_survives_a_four_times_longer_run(tree, T, seed, history):
    res = simulate(tree, PROTOCOL, EXO, 4 * T, seed=seed, history=history, engine="numpy")
    direct = simulate(tree, PROTOCOL, EXO, T, seed=seed, history=history, engine="numpy")  # simulate's own verdict
    prefix = _verdict(tree, res, T)
    if prefix.status == "not_settled" and prefix.steps_needed <= 2 * T:
        # simulate looks ahead to max(s, H) + w (at most 2T): the verdict of that longer prefix decides
        ahead = _verdict(tree, res, prefix.steps_needed)
        want = ("synchronized", ahead.settling_step) if ahead.synchronized else ("not_settled", None)
    else:
        want = (prefix.status, prefix.settling_step)
    assert (direct.verdict.status, direct.settling_step) == want
    if direct.synchronized:
        assert res.synchronized and res.settling_step == direct.settling_step
    for t in (T, (3 * T) // 2, 2 * T):  # three horizons from one run: a causal run's prefix is the shorter run
        short = _verdict(tree, res, t)
        event(short.status)
        if short.synchronized:
            long = _verdict(tree, res, 4 * t) if 4 * t <= 4 * T else _verdict(tree, res, 4 * T)
            assert long.synchronized, (t, short.message, long.message)
            assert long.settling_step == short.settling_step


def test_prefix_of_a_long_run_is_the_short_run():
    tree = random_tree(5, delay=[0, 4], protocol_delay=[0, 30], seed=2)
    long = simulate(tree, PROTOCOL, EXO, 300, seed=4, engine="numpy")
    short = simulate(tree, PROTOCOL, EXO, 120, seed=4, engine="numpy")
    assert np.array_equal(long.max_error[:121], short.max_error, equal_nan=True)
    assert _bound(long.reference, 120) == short.bound


# ------------------------------------------------------------------ the pure verdict function
def _hi(H, first=0, depth=1):
    return HorizonInfo(H, 2, "protocol", 1, first, depth, np.array([0, H]))


def test_verdict_rules_on_synthetic_errors():
    k = np.arange(201.0)
    e = np.where(k < 50, 1.0, 1e-9)
    v = verdict_from_errors(e, 1e-6, _hi(30), 20)
    assert (v.synchronized, v.settling_step, v.status) == (True, 50, "synchronized")
    v = verdict_from_errors(e, 1e-6, _hi(190), 20)  # T = 200 < H + w
    assert (v.synchronized, v.status, v.steps_needed) == (False, "horizon_short", 210)
    v = verdict_from_errors(np.where(k < 190, 1.0, 1e-9), 1e-6, _hi(30), 20)  # held 10 steps only
    assert (v.synchronized, v.status, v.steps_needed) == (False, "not_settled", 210)
    v = verdict_from_errors(e, 1e-6, _hi(30, first=250), 20)
    assert (v.status, v.steps_needed) == ("no_error_yet", 270)
    e2 = e.copy()
    e2[120] = np.inf
    assert verdict_from_errors(e2, 1e-6, _hi(30), 20).status == "overflow"
    assert verdict_from_errors(np.full(201, 1e-3), 1e-6, _hi(30), 20).status == "above_bound"
    assert v.to_dict()["settling_window"] == 20


def test_roundoff_verdict_and_its_exit_code():
    # the floor is 100·ε·max(peak, 1), ε = 2⁻⁵² (numbers written out, not the module's constants)
    assert roundoff_floor(1e12) == pytest.approx(100 * 2.0**-52 * 1e12, rel=1e-15)  # ≈ 2.22e-2
    assert roundoff_floor(0.25) == pytest.approx(100 * 2.0**-52, rel=1e-15, abs=0)  # a peak below 1 counts as 1
    assert roundoff_floor(float("inf")) == float("inf") and roundoff_floor(float("nan")) == float("inf")
    peak = 1e12
    # errors that settle at 1.5e-2: above the bound 1e-2, below the floor 2.2e-2 (but far above 1·ε·peak)
    e = np.concatenate([np.geomspace(peak, 1.5e-2, 100), np.full(101, 1.5e-2)])
    v = verdict_from_errors(e, 1e-2, _hi(10), 20)
    assert v.status == "roundoff" and not v.synchronized and v.exit_code == 1
    assert "synchronized to round-off: floor ≈ 0.0222 " in v.message
    assert v.to_dict()["roundoff_floor"] == pytest.approx(2.220446049250313e-2, rel=1e-12)
    # errors above the floor too are plainly above the bound
    e_hi = np.concatenate([np.geomspace(peak, 3e-2, 100), np.full(101, 3e-2)])
    assert verdict_from_errors(e_hi, 1e-2, _hi(10), 20).status == "above_bound"
    # a bound above the floor is reachable: the same errors then synchronize
    assert verdict_from_errors(e, 2e-2 * 1.5, _hi(10), 20).synchronized


def test_settling_window_rule():
    assert settling_window(None, 5.0, 1e-6) == WINDOW_MIN
    assert settling_window(0.5, 1.0, 1.0, depth=30) == 31
    w = settling_window(0.9, 1e3, 1e-6)
    assert 0.9**w * 1e3 <= 1e-6 < 0.9 ** (w - 1) * 1e3


def test_roundoff_floor_matches_a_deep_run():
    # a long path run ends at its round-off floor: the floor estimate must not be below it
    tree = path_tree(13, delay=1, protocol_delay=4)
    res = simulate(tree, PROTOCOL, EXO, 900, engine="numpy")
    assert res.max_error[-1] <= roundoff_floor(res.transient_peak)
    assert res.max_error[-1] >= 1e-3 * roundoff_floor(res.transient_peak)


# ------------------------------------------------------------------ predictions
@pytest.mark.parametrize("case", ["paper-ex1-case1", "paper-ex1-case2", "paper-ex1-case3", "path", "slow link"])
def test_predicted_settling_step_within_a_factor_of_observed(case):
    if case.startswith("paper"):
        sc = load_scenario(case)
        tree, pr, T = sc.tree, sc.design(), 400
    elif case == "path":
        tree, pr, T = path_tree(8, delay=1, protocol_delay=3), PROTOCOL, 600
    else:
        tree, pr, T = CASES["link kh=300"][0], PROTOCOL, 1000
    res = simulate(tree, pr, EXO, T, engine="numpy")
    hi = information_horizon(tree)
    cert = rho_network(tree, make_groups(tree, pr))
    e0 = float(np.nanmax(res.max_error[: hi.max_path_delay + 1]))
    g = hop_gain(AGENT, pr.controller, cert.worst_coefficient)
    p = predict(cert.rho_network, hi.depth, hi.horizon, res.bound, e0, g, hi.max_path_delay)
    v = verdict_from_errors(
        res.max_error, res.bound, hi, settling_window(cert.rho_network, res.transient_peak, res.bound, hi.depth)
    )
    assert v.synchronized
    assert v.settling_step / 3 <= p.settling_step <= 3 * v.settling_step
    assert p.transient_bound >= res.transient_peak  # on these trees; an estimate, no bound (issue 17)
    assert p.to_dict()["decay_rate"] == cert.rho_network
