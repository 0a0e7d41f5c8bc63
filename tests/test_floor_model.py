"""The mean-square floor model of the tree's own hops (analysis/floor.py, issue 18) against independent math.

* the age distribution against a hand derivation and against the simulator's own draws;
* a constant extra delay (``jitter_pattern = [1]``) is a linear time-invariant loop, so the model's
  deterministic part must reproduce the observed floor at every depth (to the √2 between a vector
  sinusoid's peak and the sum of its two modes' norms);
* random jitter on a random tree: within the factor 10 the issue asks for.
"""

import numpy as np
import pytest

import delaysync as ds
from delaysync.analysis.floor import age_distribution, mean_filter, path_floor, reference_modes
from delaysync.examples import EX1_H, EX1_K, example1_agent
from delaysync.simulation.links import Links, link_draws

AGENT = example1_agent()
EXO = ds.Exosystem.for_agent(AGENT, x0=[0.3, 0.1, 0.1])


@pytest.fixture(scope="module")
def paper():
    return ds.design(AGENT, K=EX1_K, H=EX1_H)


def test_age_distribution_by_hand():
    lo, p = age_distribution(0, 1, 0.0)  # uniform δ ∈ {0, 1}: age 0 when δ = 0, else 1
    assert lo == 0 and p == pytest.approx([0.5, 0.5])
    lo, p = age_distribution(0, 0, 0.5)  # no jitter, loss ½: geometric
    assert p[:6] == pytest.approx([0.5 ** (a + 1) for a in range(6)], rel=1e-9)
    # P(δ ≤ b) = ¼, ½, 1: P(A ≥ 1) = ¾, P(A ≥ 2) = ¾ · ½, P(A ≥ 3) = 0
    lo, p = age_distribution(0, 2, 0.0, pattern=[2, 2, 0, 1])
    assert lo == 0 and p == pytest.approx([1 / 4, 3 / 8, 3 / 8])
    assert mean_filter(0, np.array([0.5, 0.5]), np.exp(1j * np.array([0.0, np.pi])))[1] == pytest.approx(0.0)


def test_age_distribution_against_the_simulators_draws():
    """Ages of the newest usable sample, counted from link_draws (the simulator's reference draws)."""
    links = Links.from_table({"jitter": [1, 3], "loss": 0.2, "seed": 5})
    S = 40_000
    arrive = np.full(S + 50, np.iinfo(np.int64).max)
    for s in range(S):
        d, lost = link_draws(links, 3, 0, s)
        if not lost:
            arrive[s] = s + d
    ages = []
    for k in range(200, S):  # the newest s with s + δ(s) ≤ k (κ = 0)
        s = k
        while arrive[s] > k:
            s -= 1
        ages.append(k - s)
    hist = np.bincount(ages) / len(ages)
    lo, p = age_distribution(1, 3, 0.2)
    want = np.zeros(max(hist.size, lo + p.size))
    want[lo : lo + p.size] = p
    assert np.abs(hist - want[: hist.size]).max() < 0.01


def test_reference_modes_rebuild_the_trajectory():
    A = np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    exo = ds.Exosystem(A, np.array([[1.0, 0.0]]), np.array([0.4, -0.2]))
    lam, xs, ys = reference_modes(exo.A, exo.C, exo.x0)
    k = np.arange(50)
    x = (lam[None, :] ** k[:, None]) @ xs
    assert np.allclose(x, exo.trajectory(0, 50), atol=1e-12)
    assert np.allclose((lam[None, :] ** k[:, None]) @ ys, exo.trajectory(0, 50) @ exo.C.T, atol=1e-12)
    grow = ds.Exosystem(1.01 * A, exo.C, exo.x0)
    assert reference_modes(grow.A, grow.C, grow.x0) is None


@pytest.mark.parametrize("packets", ["independent", "joint"])
def test_a_constant_extra_delay_is_predicted_at_every_depth(paper, packets):
    tree = ds.Tree.from_edges(
        [(1, 2, 1.0, 2, 5), (2, 3, 1.0, 4, 1), (3, 4, 1.0, 1, 3), (4, 5, 1.0, 3, 3)], root_delay=2
    )
    table = {"jitter_pattern": [1], "packets": packets}
    res = ds.simulate(tree, paper, EXO, 1500, seed=0, links=table)
    observed = np.asarray(res.extra["error_floor_by_depth"], dtype=float)
    predicted = np.asarray(path_floor(AGENT, paper.controllers()[0][1], tree, Links.from_table(table), EXO, 1500))
    assert observed.min() > 1e-3  # a real floor: the extra lag of every hop
    assert np.all(predicted >= observed * (1 - 1e-6)) and np.all(predicted <= np.sqrt(2) * observed * (1 + 1e-6))


def test_random_jitter_on_a_random_tree_within_a_factor_10(paper):
    tree = ds.generate("random", 150, delay=[1, 6], protocol_delay=[1, 8], root_delay=2, seed=11)
    links = {"jitter": [0, 2], "loss": 0.1, "seed": 3}
    res = ds.simulate(tree, paper, EXO, 1400, seed=0, links=links)
    ratio = res.extra["predicted_error_floor"] / res.error_floor
    assert 0.1 <= ratio <= 10, ratio
    # the worst-phase bound is far looser on this tree: the model follows the links' own phases
    from delaysync.analysis.floor import network_floor

    xr = EXO.trajectory(0, 1401)
    f = network_floor(paper.controllers(), tree, Links.from_table(links), xr, xr @ EXO.C.T, 1400, False, EXO)
    assert f.model == "paths" and f.bound_by_depth[-1] > 5 * f.deepest


def test_pattern_0_1_on_a_path_is_the_periodic_loop(paper):
    """jitter_pattern = [0, 1] on every link: a 2-periodic linear loop, whose floor grows ~2.3x per hop for
    the paper's design; the harmonic model follows it at every depth (sum of harmonics ≥ the peak)."""
    rng = np.random.default_rng(4)
    k = rng.integers(1, 11, 8)
    tree = ds.Tree.from_edges([(i + 1, i + 2, 1.0, int(k[i]), int(k[i])) for i in range(8)], root_delay=2)
    table = {"jitter_pattern": [0, 1]}
    steps = int(tree.path_delays.max()) + 1500
    res = ds.simulate(tree, paper, EXO, steps, seed=0, links=table)
    observed = np.asarray(res.extra["error_floor_by_depth"], dtype=float)
    predicted = np.asarray(path_floor(AGENT, paper.controllers()[0][1], tree, Links.from_table(table), EXO, steps))
    assert observed[-1] > 100 * observed[0]  # it really grows down the path
    ratio = predicted / observed
    assert np.all(ratio >= 1 - 1e-6) and np.all(ratio <= 2.0), ratio
