"""Tests that kill the mutants mutmut left alive in analysis/horizon.py.

Every expectation comes from the definitions, worked out by hand or by a plain brute-force loop
written here (never by calling the module a second way):

* H_root = κ_1r, H_i = H_p + max(κ_i, κ̂_i); κ_ir = κ_1r + Σ κ; depth = links on the root path.
* the window w = max(minimum, depth + 1, smallest w with peak·ρ^w ≤ bound) when ρ ∈ (0, 1),
  the bound is finite and positive and the peak finite; else max(minimum, depth + 1).
* decay_steps: the smallest k ≥ 0 with level · max(1, C(k, d)) · ρ^k ≤ bound (for k ≤ d the
  chain's factor is counted as 1).
* steps_hint: R = max(max(H, κ) + w, s + w, T + 1) with s = max(κ, H + decay_steps(peak)), and,
  when T ≥ H and final > bound, s = max(T + j, min(s, T + 4j)), j ≥ 1 the smallest with
  final · ((τ + j)/τ)^d · ρ^j ≤ bound, τ = max(T − H, 1); without a usable ρ, max(H, κ) + w.
"""

import math

import numpy as np
import pytest

import delaysync.network.tree as tree_module
from delaysync import Tree
from delaysync.analysis.horizon import (
    HorizonInfo,
    Prediction,
    auto_cap,
    decay_steps,
    information_horizon,
    information_horizons,
    predict,
    roundoff_floor,
    settling_window,
    steps_hint,
)

EPS = 2.0**-52


# ------------------------------------------------------------------ brute-force references
def _decay_by_loop(level, bound, rho, d):
    k = 0
    while level * max(1, math.comb(k, d)) * rho**k > bound:
        k += 1
    return k


def _window_by_loop(rho, peak, bound, depth, minimum=10):
    w = max(minimum, depth + 1)
    if rho is None or not 0 < rho < 1 or not (math.isfinite(peak) and math.isfinite(bound)) or bound <= 0:
        return w
    v = 0
    while peak * rho**v > bound:
        v += 1
    return max(w, v)


def _hint_by_loop(T, H, first, d, rho, bound, peak, final=None):
    w = _window_by_loop(rho, peak, bound, d)
    if rho is None or not 0 < rho < 1 or not math.isfinite(peak) or bound <= 0:
        return max(H, first) + w
    s = max(first, H + _decay_by_loop(peak, bound, rho, d))
    if final is not None and T >= H and final > bound:
        tau = max(T - H, 1)
        j = 1
        while final * ((tau + j) / tau) ** d * rho**j > bound:
            j += 1
        s = max(T + j, min(s, T + 4 * j))
    return max(max(H, first) + w, s + w, T + 1)


# ------------------------------------------------------------------ the horizon on a compact tree
def _compact_tree(monkeypatch):
    """A 6-agent tree stored the way trees of ≥ 2²² agents are (int32 parents, small delays)."""
    monkeypatch.setattr(tree_module, "COMPACT_MIN_AGENTS", 4)
    tree = Tree.from_parents(
        [-1, 0, 0, 1, 3, 2], delay=[0, 2, 5, 1, 3, 0], protocol_delay=[0, 4, 1, 1, 6, 2], root_delay=3
    )
    assert tree.parent.dtype == np.int32  # the compact code path
    return tree


def test_compact_tree_horizon_by_hand(monkeypatch):
    tree = _compact_tree(monkeypatch)
    # H_0 = κ_1r = 3; H_1 = 3 + max(2, 4) = 7; H_2 = 3 + max(5, 1) = 8; H_3 = 7 + max(1, 1) = 8;
    # H_4 = 8 + max(3, 6) = 14; H_5 = 8 + max(0, 2) = 10
    assert np.asarray(information_horizons(tree)).tolist() == [3, 7, 8, 8, 14, 10]
    hi = information_horizon(tree)
    # κ_ir: 3, 3+2, 3+5, 5+1, 6+3, 8+0 → max 9 (agent index 4); depth: 0, 1, 1, 2, 3, 2 → 3
    assert (hi.horizon, hi.max_path_delay, hi.depth) == (14, 9, 3)
    assert (hi.agent, hi.channel, hi.sender) == (5, "protocol", 4)  # labels 1..N: index 4 is label 5
    assert np.asarray(hi.per_agent).tolist() == [3, 7, 8, 8, 14, 10]


def test_per_agent_and_the_channel_on_a_tie():
    # κ = κ̂ = 3 on the deepest link: the output channel delivers (the protocol one only when κ̂ > κ)
    tree = Tree.from_edges([(1, 2, 1.0, 1, 0), (2, 3, 1.0, 3, 3)], root=1, root_delay=2)
    hi = information_horizon(tree)
    assert (hi.horizon, hi.agent, hi.channel, hi.sender) == (2 + 1 + 3, 3, "output", 2)
    assert np.asarray(hi.per_agent).tolist() == [2, 3, 6]


def test_describe_and_to_dict_by_hand():
    hi = HorizonInfo(14, 5, "protocol", 4, 9, 3, np.array([0, 14]))
    assert hi.describe() == "the protocol channel of agent 5 (from agent 4) delivers at k = 14"
    exo = HorizonInfo(3, 1, "output", "exosystem", 3, 0, np.array([3]))
    assert exo.describe() == "the output channel of agent 1 (from the exosystem) delivers at k = 3"
    assert hi.to_dict() == {
        "information_horizon": 14,
        "agent": 5,
        "channel": "protocol",
        "sender": 4,
        "max_path_delay": 9,
        "depth": 3,
    }
    assert exo.to_dict()["sender"] == "exosystem"
    p = Prediction(settling_step=40, transient_bound=2.5, decay_rate=0.5, depth=3, horizon=14)
    assert p.to_dict() == {
        "settling_step": 40,
        "transient_bound": 2.5,
        "transient_estimate": 2.5,
        "decay_rate": 0.5,
        "depth": 3,
        "information_horizon": 14,
        "kind": "estimate",
    }


# ------------------------------------------------------------------ the settling window and the floor
def test_settling_window_edges_by_hand():
    # no usable rate or bound: max(minimum, depth + 1), and no error raised on the way
    for rho in (0.0, 1.0, 1.5, None, float("nan")):
        assert settling_window(rho, 1e3, 1e-6) == 10
    assert settling_window(0.5, float("inf"), 1e-6) == 10
    assert settling_window(0.5, 1e3, 0.0) == 10 and settling_window(0.5, 1e3, -1.0) == 10
    assert settling_window(0.5, 1e3, float("inf")) == 10
    # the default depth is 0: a minimum of 0 leaves depth + 1 = 1
    assert settling_window(None, 1.0, 1.0, minimum=0) == 1
    # a peak only twice the bound on a slow rate: 0.999^693 = 0.49988 ≤ 1/2 < 0.999^692 = 0.50038
    assert 2.0 * 0.999**693 <= 1.0 < 2.0 * 0.999**692
    assert settling_window(0.999, 2.0, 1.0) == 693
    for rho, peak, bound, depth in [(0.9, 1e3, 1e-6, 0), (0.7, 1.5, 1.0, 0), (0.95, 3.0, 1.0, 4), (0.3, 1e9, 1e-3, 40)]:
        assert settling_window(rho, peak, bound, depth) == _window_by_loop(rho, peak, bound, depth)


def test_roundoff_floor_exactly():
    # abs=0: pytest.approx's default abs = 1e-12 would accept 200·ε for 100·ε
    assert roundoff_floor(0.25) == pytest.approx(100 * EPS, rel=1e-15, abs=0)
    assert roundoff_floor(1.5) == pytest.approx(150 * EPS, rel=1e-15, abs=0)
    assert roundoff_floor(3.0, factor=10.0) == pytest.approx(30 * EPS, rel=1e-15, abs=0)


# ------------------------------------------------------------------ decay_steps against a loop
def test_decay_steps_by_hand():
    # 1e-3 · 0.5^10 = 9.8e-7 ≤ 1e-6 < 1e-3 · 0.5^9: a level below 1 counts as it is
    assert decay_steps(1e-3, 1e-6, 0.5, 0) == 10
    assert decay_steps(1e-7, 1e-6, 0.5, 0) == 0 and decay_steps(1e-6, 1e-6, 0.5, 3) == 0
    # d = 1: k · 0.5^k ≤ 1e-2 first at k = 10 (10/1024 = 9.8e-3; 9/512 = 1.8e-2)
    assert decay_steps(1.0, 1e-2, 0.5, 1) == 10


@pytest.mark.parametrize("d", [0, 1, 2, 3, 5, 8, 30])
def test_decay_steps_against_a_loop(d):
    for level, bound, rho in [(1.0, 1e-6, 0.5), (7.3, 1e-4, 0.9), (1e3, 1e-8, 0.97), (0.5, 0.31, 0.6), (2.0, 1.0, 0.2)]:
        assert decay_steps(level, bound, rho, d) == _decay_by_loop(level, bound, rho, d), (level, bound, rho, d)


# ------------------------------------------------------------------ steps_hint against the rule
def test_steps_hint_without_a_usable_rate():
    # max(H, κ) + w, w = max(10, depth + 1): whatever T, peak and final
    for rho in (None, 0.0, 1.0, 1.3):
        assert steps_hint(5, 30, 20, 1, rho, 1e-6, 1e3) == 40
        assert steps_hint(5, 30, 20, 14, rho, 1e-6, 1e3, final=1.0) == 45
    assert steps_hint(5, 30, 20, 1, 0.5, 0.0, 1e3) == 40  # a zero bound
    assert steps_hint(5, 30, 20, 1, 0.5, 1e-6, float("inf")) == 40


def test_steps_hint_by_hand():
    # T < H: s = max(5, 10 + 20) = 30 (0.5^20 ≤ 1e-6), w = 20 → 50
    assert steps_hint(3, 10, 5, 0, 0.5, 1e-6, 1.0) == 50
    # T far past the estimate: T + 1
    assert steps_hint(1000, 10, 5, 0, 0.5, 1e-6, 1.0) == 1001
    assert steps_hint(1000, 10, 5, 0, 0.5, 1e-6, 1.0, final=1e-7) == 1001  # final below the bound: no decay needed
    # T ≥ H, final = 1e-3 > 1e-6, d = 0: j = 10 (1e-3 · 0.5^10 ≤ 1e-6); s = max(1010, min(30, 1040)) → 1010 + 20
    assert steps_hint(1000, 10, 5, 0, 0.5, 1e-6, 1.0, final=1e-3) == 1030


@pytest.mark.parametrize("d", [0, 1, 3, 6])
def test_steps_hint_against_the_rule(d):
    cases = []
    for T, H in [(3, 40), (40, 40), (41, 40), (45, 40), (60, 40), (400, 40), (2000, 40)]:
        for first in (0, 35, 90):
            for rho, bound, peak in [(0.7, 1e-6, 5.0), (0.93, 1e-4, 80.0), (0.5, 1e-2, 1e3), (0.2, 1e-3, 50.0)]:
                for final in (None, bound, 1.05 * bound, 1.2 * bound, 3 * bound, 1e3 * bound, 10 * peak):
                    cases.append((T, H, first, d, rho, bound, peak, final))
    for c in cases:
        assert steps_hint(*c) == _hint_by_loop(*c), c


def test_steps_hint_when_the_run_based_estimate_is_capped():
    # the peak-based s (H + 1017) is far beyond T + 4j: s = T + 4j (T = 100, H = 40, d = 0;
    # 1.5e-5 · 0.5^j ≤ 1e-6 first at j = 4: 0.5^4 = 0.0625 ≤ 0.0667 < 0.125)
    got = steps_hint(100, 40, 0, 0, 0.5, 1e-6, 1e300, final=1.5e-5)
    w = _window_by_loop(0.5, 1e300, 1e-6, 0)
    assert got == 100 + 4 * 4 + w


# ------------------------------------------------------------------ auto_cap and predict
def test_auto_cap_keeps_the_depth_in_its_window():
    # peak = bound: k = 0; w = max(10, 30 + 1) = 31; cap = max(10, 5) + 4 · (0 + 31)
    assert auto_cap(10, 5, 30, 0.5, 1e-6, 1e-6) == 10 + 4 * 31


def test_predict_defaults_and_edges_by_hand():
    # default hop_gain 1: the peak is the initial error whatever the depth
    p = predict(0.5, 3, 7, 1e-6, 1.0)
    assert p.transient_bound == 1.0 and p.depth == 3 and p.horizon == 7 and p.decay_rate == 0.5
    # hop_gain 1.5 counts as 1.5 (≥ 1 is used as is): 1.5² = 2.25
    assert predict(0.5, 2, 0, 1e-6, 1.0, hop_gain=1.5).transient_bound == pytest.approx(2.25, rel=1e-14)
    # default max_path_delay 0: already below the bound at H = 0 → settles at step 0
    assert predict(0.5, 0, 0, 1.0, 0.5).settling_step == 0
    # a zero initial error: no peak, settled at max(κ_ir, H)
    z = predict(0.5, 3, 12, 1e-6, 0.0, hop_gain=4.0, max_path_delay=20)
    assert (z.transient_bound, z.settling_step) == (0.0, 20)
    # overflow: log peak = 400 · ln 10 = 921 ≥ 709 → inf, also for an initial error below 1
    assert predict(0.5, 400, 0, 1e-6, 1.0, hop_gain=10.0).transient_bound == math.inf
    assert predict(0.5, 400, 0, 1e-6, 0.5, hop_gain=10.0).transient_bound == math.inf
    # log peak = 709.5 is past the cut at 709 (exp(709.5) = 1.35e308 would still be a float)
    assert predict(0.5, 5, 0, 1e-6, 1.0, hop_gain=math.exp(709.5 / 5)).transient_bound == math.inf
    for rho in (0.0, 1.0, 1.5):
        with pytest.raises(ValueError, match=r"rho must lie in \(0, 1\) for a prediction"):
            predict(rho, 1, 0, 1e-6, 1.0)
