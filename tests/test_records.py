"""Whose trajectories ``record="auto"`` keeps: the ranks of the stable sort, found by counting."""

import numpy as np
import pytest

from delaysync.simulation import records
from delaysync.simulation.records import MAX_COUNTED_VALUE, at_ranks, readable_subset


@pytest.mark.parametrize("block", [None, 37, 256])
@pytest.mark.parametrize("dtype", [np.int32, np.int64, np.uint16])
def test_at_ranks_is_the_stable_argsort_at_those_ranks(dtype, block, monkeypatch):
    if block is not None:  # the scan in blocks: occurrences counted across block edges
        monkeypatch.setattr(records, "SCAN_BLOCK", block)
    rng = np.random.default_rng(7)
    for _ in range(200):
        n = int(rng.integers(1, 2000))
        values = rng.integers(0, int(rng.integers(1, 60)), n).astype(dtype)  # many ties
        ranks = rng.integers(0, n, int(rng.integers(1, 15)))
        want = np.argsort(values, kind="stable")[ranks]  # the definition, by numpy's own sort
        assert np.array_equal(at_ranks(values, ranks), want)


def test_at_ranks_refuses_ranks_outside_the_array():
    with pytest.raises(IndexError, match="ranks must lie in 0 .. 2"):
        at_ranks(np.array([1, 0, 2], np.int32), [3])
    with pytest.raises(IndexError):
        at_ranks(np.array([1, 0, 2], np.int32), [-1])
    assert at_ranks(np.array([1, 0, 2], np.int32), []).tolist() == []


def test_at_ranks_falls_back_to_sorting_other_values():
    values = np.array([3.5, -1.0, 3.5, 0.25])
    assert at_ranks(values, [0, 1, 2, 3]).tolist() == [1, 3, 0, 2]
    big = np.array([MAX_COUNTED_VALUE + 5, 1, MAX_COUNTED_VALUE + 5, 0])  # no bincount of 2²⁴ entries
    assert at_ranks(big, [0, 1, 2, 3]).tolist() == [3, 1, 0, 2]


def test_readable_subset_by_hand():
    # κ_ir of 20 agents: ranks 0..19 of the stable order are the indices below
    pd = np.array([2, 5, 5, 9, 3, 9, 9, 4, 7, 8, 3, 6, 6, 2, 9, 4, 5, 8, 7, 6])
    # stable ascending order: 0 13 | 4 10 | 7 15 | 1 2 16 | 11 12 19 | 8 18 | 9 17 | 3 5 6 14
    # count 6: the 3 deepest are ranks 17-19 (5, 6, 14); 3 spread over ranks 0..16 at 0, 8, 16 (0, 16, 3);
    # the root (0) once
    assert readable_subset(pd, 6).tolist() == [0, 3, 5, 6, 14, 16]
    assert readable_subset(pd[:4], 6).tolist() == [0, 1, 2, 3]  # N ≤ count: everybody
