"""Tests that kill the mutants mutmut left alive in simulation/links.py.

Expectations are from the module's documented semantics, written out here: the ``[links]``
table's ranges and defaults, splitmix64 by its published constants, the error floor as the max
over k ≥ ⌈3T/4⌉, and the best-lag window [κ_ir + (d_i + 1)·lo, κ_ir + (d_i + 1)·hi] searched by a
plain loop over lags.
"""

import math

import numpy as np
import pytest

from delaysync import Tree
from delaysync.errors import DelaysyncError
from delaysync.simulation.links import (
    Links,
    aligned_tree,
    best_lag_errors,
    draws_array,
    effective_jitter,
    error_floor,
    error_floor_by_depth,
    link_draws,
    link_keys,
)

M64 = (1 << 64) - 1
G = 0x9E3779B97F4A7C15


def _mix(z):
    z &= M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return z ^ (z >> 31)


def _u(seed, link, channel, s):
    """The loss draw (h >> 32) / 2³² of the documented formula."""
    key = _mix(_mix(seed ^ G) ^ (2 * link + channel))
    return (_mix(key + (s + 1) * G) >> 32) / 2.0**32


class Custom(DelaysyncError):
    pass


# ------------------------------------------------------------------ the [links] table
def test_table_defaults_and_ranges():
    assert Links.from_table({}) == Links((0, 0), None, 0.0, 0, "independent", False)  # seed 0 by default
    assert Links.from_table({"jitter": 2}).jitter == (2, 2)  # a scalar is [j, j]
    assert Links.from_table({"jitter": 0}).jitter == (0, 0)
    assert Links.from_table({"jitter": 2**20}).jitter == (2**20, 2**20)  # MAX_JITTER = 2²⁰ is allowed
    assert Links.from_table({"jitter": [0, 2**20]}).hi == 2**20
    assert Links.from_table({"jitter_pattern": [0, 2**20]}).pattern == (0, 2**20)
    assert Links.from_table({"seed": 1000}).seed == 1000 and Links.from_table({"seed": 2**63 - 1}).seed == 2**63 - 1
    for table, field in [
        ({"jitter": 2**20 + 1}, "links.jitter"),
        ({"jitter": [0, 2**20 + 1]}, "links.jitter"),
        ({"jitter": -1}, "links.jitter"),
        ({"jitter_pattern": [1, 2**20 + 1]}, "links.jitter_pattern[1]"),
        ({"seed": 2**63}, "links.seed"),
    ]:
        with pytest.raises(Custom) as e:  # the caller's error class, naming the field
            Links.from_table(table, error=Custom)
        assert str(e.value).startswith(field), str(e.value)
    with pytest.raises(DelaysyncError) as e:  # the table's own bound, not as_int's 64-bit one
        Links.from_table({"seed": 2**63})
    assert str(e.value) == f"links.seed = {2**63} is too large (at most {2**63 - 1})"


def test_table_messages():
    with pytest.raises(DelaysyncError) as e:
        Links.from_table([1, 2])
    assert str(e.value) == "links must be a table { jitter = [lo, hi], loss = ..., seed = ... }"
    with pytest.raises(DelaysyncError) as e:
        Links.from_table({"los": 0.1})
    assert str(e.value) == "links.los: unknown key (allowed: align, jitter, jitter_pattern, loss, packets, seed)"


def test_to_dict_by_hand():
    assert Links((1, 3), None, 0.25, 7).to_dict() == {"jitter": [1, 3], "loss": 0.25, "seed": 7}
    assert Links((0, 2), (0, 2, 1), 0.0, 3).to_dict() == {"jitter_pattern": [0, 2, 1], "loss": 0.0, "seed": 3}


def test_aligned_tree_by_hand():
    # root link κ_1r = 4 (κ̂ = 0 there); links 2 and 3 with (κ, κ̂) = (1, 6) and (5, 2)
    tree = Tree.from_edges([(1, 2, 1.0, 1, 6), (2, 3, 1.0, 5, 2)], root=1, root_delay=4)
    a = aligned_tree(tree)
    assert np.asarray(a.delay).tolist() == [4, 6, 5]  # the root keeps κ_1r, the others max(κ, κ̂)
    assert np.asarray(a.protocol_delay).tolist() == [0, 6, 5]
    assert np.asarray(a.path_delays).tolist() == [4, 10, 15]


# ------------------------------------------------------------------ draws
def test_loss_is_a_strict_comparison():
    # P(lost) = loss exactly needs u < loss: with loss = u of one draw, that draw is kept
    u = _u(9, 3, 1, 17)
    assert 0.0 < u < 1.0 and u * 2**32 == int(u * 2**32)  # k / 2³² exactly
    at = Links((0, 0), None, u, 9)
    assert link_draws(at, 3, 1, 17) == (0, False)
    assert link_draws(Links((0, 0), None, math.nextafter(u, 1.0), 9), 3, 1, 17) == (0, True)
    keys = link_keys(9, np.array([3]))
    assert keys.shape == (1, 2)  # one key per channel
    _, lost = draws_array(at, keys[:, 1], np.array([17]))
    assert lost.tolist() == [False]
    _, lost = draws_array(Links((0, 0), None, math.nextafter(u, 1.0), 9), keys[:, 1], np.array([17]))
    assert lost.tolist() == [True]


def test_effective_jitter_at_zero_steps():
    assert effective_jitter(Links((0, 5)), 0) == 0 and effective_jitter(Links((0, 5)), -3) == 0
    assert effective_jitter(Links((0, 5)), 3) == 3 and effective_jitter(Links((0, 5)), 9) == 5


# ------------------------------------------------------------------ what a run reports
def test_error_floor_by_hand():
    assert error_floor(np.array([5.0, 1.0])) == 1.0  # T = 1: k ≥ ⌈3/4⌉ = 1
    assert error_floor(np.array([7.0])) == 7.0  # T = 0: the one step
    assert error_floor(np.array([9.0, 8.0, 1.0, 2.0, 0.5])) == 2.0  # T = 4: k ≥ 3
    assert error_floor(np.array([1.0, 2.0, np.inf])) == np.inf  # overflow stays visible (k ≥ 2)
    assert error_floor(np.array([9.0, 9.0, 9.0, np.nan, 0.25])) == 0.25  # T = 4, k ≥ 3: the NaN (no error) skipped
    assert math.isnan(error_floor(np.full(3, np.nan)))


def test_error_floor_by_depth_by_hand():
    assert error_floor_by_depth(np.array([0.5]), np.array([0])) == [0.5]  # a single agent
    assert error_floor_by_depth(np.array([]), np.array([], dtype=int)) == []
    got = error_floor_by_depth(np.array([0.1, np.nan, 0.3, np.inf, 0.2]), np.array([0, 1, 2, 3, 2]))
    assert got == [0.1, None, 0.3, None]  # depth 1: no error; depth 3: not finite


def _best_lag_by_loop(sig_T, ref, path_delays, depths, lo, hi):
    T = ref.shape[0] - 1
    out = []
    for i in range(sig_T.shape[0]):
        hops = depths[i] + 1
        lags = range(path_delays[i] + hops * lo, min(path_delays[i] + hops * hi, T) + 1)
        d = [np.linalg.norm(sig_T[i] - ref[T - lag]) for lag in lags if T - lag >= 0]
        out.append(min(d) if d else np.nan)
    return np.array(out)


def test_best_lag_errors_against_a_loop():
    rng = np.random.default_rng(3)
    T = 30
    ref = rng.standard_normal((T + 1, 2))
    # agents in an order where the window widths are not sorted; one window past T (NaN)
    path_delays = np.array([2, 0, 5, 9, 1, 28, 40])
    depths = np.array([0, 3, 1, 0, 2, 0, 1])
    sig = rng.standard_normal((7, 2))
    for lo, hi in [(0, 0), (0, 1), (1, 3), (0, 4), (2, 2)]:
        got = best_lag_errors(sig, ref, path_delays, depths, lo, hi)
        want = _best_lag_by_loop(sig, ref, path_delays, depths, lo, hi)
        assert np.allclose(got, want, rtol=0, atol=1e-15, equal_nan=True), (lo, hi)
    # a single agent, and no agents
    one = best_lag_errors(sig[:1], ref, path_delays[:1], depths[:1], 0, 2)
    assert np.allclose(one, _best_lag_by_loop(sig[:1], ref, path_delays[:1], depths[:1], 0, 2), atol=1e-15)
    assert best_lag_errors(np.zeros((0, 2)), ref, np.zeros(0, int), np.zeros(0, int), 0, 2).shape == (0,)
