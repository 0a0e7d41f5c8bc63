"""Issue 19: a random recursive tree whose subtrees are built alone (``generator = "random-counter"``),
and one run over a cluster whose driver never builds the tree.

The law of the tree is checked against :func:`random_tree` (the uniform-parent definition) on
the exact distribution of small shapes; every subtree built alone against the whole tree; the
cluster run bitwise against the one-process run of the built tree.
"""

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

import delaysync as ds
from delaysync import Agent, Exosystem, design, simulate
from delaysync.errors import DelaysyncError, NetworkError
from delaysync.network.counter import CounterTree
from delaysync.network.paths import subtree_sizes
from delaysync.simulation import distributed, distributed_counter

from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K, assert_unchanged_when_a_worker_dies

KEYS = ("errors_final", "max_error", "errors", "states", "outputs", "path_delays")


def _shape(parent) -> str:
    """Canonical form of an unordered rooted tree (AHU): equal strings iff isomorphic."""
    kids = [[] for _ in parent]
    for i, p in enumerate(parent):
        if p >= 0:
            kids[p].append(i)

    def code(v):
        return "(" + "".join(sorted(code(c) for c in kids[v])) + ")"

    return code(0)


def test_law_of_small_trees_is_the_random_recursive_tree():
    """n = 5: the 24 recursive trees fall on 9 shapes; both generators give the same frequencies."""
    n, draws = 5, 6000
    exact = Counter()  # every parent choice (1·2·3·4 of them) is equally likely: the RRT law, by enumeration
    for p2 in range(1):
        for p3 in range(2):
            for p4 in range(3):
                for p5 in range(4):
                    exact[_shape([-1, p2, p3, p4, p5])] += 1 / 24
    counter = Counter(_shape(ds.random_counter_tree(n, seed=s).parent.tolist()) for s in range(draws))
    assert set(counter) <= set(exact)
    for shape, p in exact.items():
        se = np.sqrt(p * (1 - p) / draws)
        assert abs(counter[shape] / draws - p) < 5 * se, shape


def test_mean_depth_matches_the_rrt_formula():
    """E[depth of agent i] = H_{i−1} (harmonic number) in a random recursive tree; 4 standard errors."""
    n, trees = 2000, 200
    want = np.mean(np.concatenate([[0.0], np.cumsum(1.0 / np.arange(1, n))]))
    means = np.array([ds.random_counter_tree(n, seed=s).depths.mean() for s in range(trees)])
    assert abs(means.mean() - want) < 4 * means.std(ddof=1) / np.sqrt(trees)


def test_root_degree_matches_the_rrt_formula():
    """E[children of the root] = H_{n−1} in a random recursive tree (agent i is its child w.p. 1/(i−1))."""
    n, trees = 2000, 400
    want = np.sum(1.0 / np.arange(1, n))
    deg = np.array([len(CounterTree.make(n, seed=s).children(0, n)) for s in range(trees)])
    assert abs(deg.mean() - want) < 4 * deg.std(ddof=1) / np.sqrt(trees)


@pytest.mark.parametrize("weight", [1.0, 2.5, [0.5, 3.0]])
def test_subtrees_built_alone_equal_the_whole_tree(weight):
    rec = CounterTree.make(3000, delay=[1, 10], protocol_delay=[0, 4], root_delay=3, weight=weight, seed=11)
    tree = rec.build()
    size = subtree_sizes(np.asarray(tree.parent), np.int64)
    assert tree.root_delay == 3 and int(tree.delay[0]) == 3
    rng = np.random.default_rng(0)
    for v in [0, *rng.integers(1, 3000, 40).tolist()]:
        s = int(size[v])
        # the recipe's children are the tree's, with their subtree sizes
        kids = rec.children(v, s)
        assert [c for c, _ in kids] == np.flatnonzero(np.asarray(tree.parent) == v).tolist()
        assert all(int(size[c]) == k for c, k in kids)
        sub = rec.subtree(v, s, int(tree.parent[v]))
        assert np.array_equal(sub.parent, tree.parent[v : v + s])
        if v:
            assert np.array_equal(sub.delay, tree.delay[v : v + s])
            assert np.array_equal(sub.protocol_delay, tree.protocol_delay[v : v + s])
        w = np.asarray(tree.weight)[v : v + s]
        got = np.full(s, float(weight)) if sub.weight is None else sub.weight
        lo = 1 if v == 0 else 0  # the root's entry: the exosystem link (1.0 in the tree, not a drawn weight)
        assert np.array_equal(got[lo:], w[lo:])
        assert np.array_equal(sub.depth + int(tree.depths[v]), tree.depths[v : v + s])


def test_delays_are_uniform_over_the_range():
    tree = ds.random_counter_tree(200_000, delay=[1, 10], seed=2)
    counts = np.bincount(np.asarray(tree.delay[1:], np.int64), minlength=11)[1:]
    assert counts.min() > 0.97 * 200_000 / 10 and counts.max() < 1.03 * 200_000 / 10


def test_bad_arguments_name_the_field():
    with pytest.raises(NetworkError, match=r"network\.delay"):
        ds.random_counter_tree(10, delay=[5, 1])
    with pytest.raises(NetworkError, match=r"network\.agents"):
        ds.random_counter_tree(0)
    with pytest.raises(NetworkError, match="seed"):
        ds.random_counter_tree(10, seed=-1)


def test_split_is_the_built_trees_split():
    """The driver's cut from the recipe alone gives every agent the task the built tree's cut gives it."""
    rec = CounterTree.make(50_000, delay=[1, 10], seed=4)
    task, nchunk = distributed._split(rec.build(), 2)
    top, _, chunks, n2 = distributed_counter.split(rec, 2)
    assert n2 == nchunk
    got = np.zeros(rec.n, np.int64)
    for c, ch in enumerate(chunks):
        for v, s, _ in ch:
            got[v : v + s] = c + 1
    assert np.array_equal(np.flatnonzero(got == 0), top)
    assert np.array_equal(got, task)
    tree = rec.build()
    assert all(int(tree.parent[v]) == p for ch in chunks for v, _, p in ch)
    assert np.array_equal(distributed_counter.split(rec, 2)[1], np.asarray(tree.parent)[top])


def test_scenario_tree_is_built_on_first_read(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text(_SCENARIO.format(agents=2000))
    sc = ds.load_scenario(f)
    assert sc.recipe is not None and not sc.tree_built
    tree = sc.tree
    assert sc.tree_built and tree.n_agents == 2000 and sc.tree is tree
    assert np.array_equal(
        tree.parent, CounterTree.make(2000, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=1).build().parent
    )


BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
_MILLION = (BENCH / "million.toml").read_text()
#: benchmarks/million.toml on a random-counter tree of {agents} agents, 150 steps, one explicit initial state
_SCENARIO = (
    _MILLION.replace("{", "{{")
    .replace("}", "}}")
    .replace('generator = "random"', 'generator = "random-counter"')
    .replace("agents = 1000000", "agents = {agents}")
    .replace("steps = 200", 'steps = 150\ninitial = {{ "7" = [1.0, -2.0, 0.5] }}')
)


@pytest.fixture(scope="module")
def cluster(dask_cluster):
    return dask_cluster[1]  # the client


@pytest.mark.slow
@pytest.mark.parametrize("weight", [1.0, [0.5, 3.0]])
def test_cluster_run_never_builds_the_tree_and_is_bitwise(cluster, weight, monkeypatch):
    N = 6000
    protocol = design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H)
    exo = Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])
    rec = CounterTree.make(N, delay=[1, 10], protocol_delay=[0, 12], root_delay=2, weight=weight, seed=9)
    kw = dict(record=[1, 17, N], record_errors=True, seed=3, initial={17: [1.0, -2.0, 0.5]}, initial_scale=2.0)
    a = simulate(rec.build(), protocol, exo, 150, engine="compiled", **kw)

    def no_build(self):  # the driver must not build the tree (workers are other processes)
        raise AssertionError("the driver built the tree")

    monkeypatch.setattr(CounterTree, "build", no_build)
    b = simulate(rec, protocol, exo, 150, scheduler=cluster, **kw)
    monkeypatch.undo()
    for k in KEYS:
        assert np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True), k
    da, db = a.to_dict(), b.to_dict()
    assert da.keys() == db.keys()
    skip = {"simulate_seconds", "setup_seconds", "engine"}
    assert {k: v for k, v in da.items() if k not in skip} == {k: v for k, v in db.items() if k not in skip}
    assert b.tree is None and b.horizon_info.horizon == a.horizon_info.horizon
    assert b.rho_network == a.rho_network and a.horizon_info.agent == b.horizon_info.agent


@pytest.mark.slow
def test_scenario_on_cluster_keeps_the_tree_unbuilt(cluster, tmp_path):
    f = tmp_path / "c.toml"
    f.write_text(_SCENARIO.format(agents=4000))
    sc = ds.load_scenario(f)
    b = sc.simulate(record=None, scheduler=cluster)
    assert not sc.tree_built
    a = ds.load_scenario(f).simulate(record=None, engine="compiled")
    assert np.array_equal(a.errors_final, b.errors_final, equal_nan=True)
    assert a.message == b.message


@pytest.mark.slow
def test_bad_record_label_names_record(cluster):
    protocol = design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H)
    exo = Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])
    rec = CounterTree.make(100, delay=[1, 3], seed=1)
    with pytest.raises(DelaysyncError, match="record"):
        simulate(rec, protocol, exo, 20, scheduler=cluster, record=[101])


def test_numba_sweep_and_numpy_levels_draw_the_same_tree(monkeypatch):
    """The two builders (a sequential numba sweep, numpy level by level) share only the hash: same arrays."""
    pytest.importorskip("numba")
    rec = CounterTree.make(30_000, delay=[1, 10], protocol_delay=[0, 3], weight=[0.5, 2.0], seed=3)
    a = [rec.subtree(0, rec.n), rec.subtree(17, 50, 3)]
    monkeypatch.setenv("DELAYSYNC_DISABLE_NUMBA", "1")
    b = [rec.subtree(0, rec.n), rec.subtree(17, 50, 3)]
    for x, y in zip(a, b):
        for k in ("parent", "delay", "protocol_delay", "weight", "depth"):
            assert np.array_equal(getattr(x, k), getattr(y, k)), k


@pytest.mark.slow
@pytest.mark.skipif(
    __import__("os").environ.get("DELAYSYNC_PROCESS_TESTS", "") != "1",
    reason="kills a Dask worker (as test_distributed's): run with DELAYSYNC_PROCESS_TESTS=1",
)
def test_worker_killed_mid_counter_run_same_result(cluster):
    """Kill a worker while the chunk tasks build and run their subtrees: Dask reruns them, same result."""
    protocol = design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H)
    exo = Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])
    rec = CounterTree.make(300_000, delay=[1, 10], root_delay=2, seed=9)
    ref = simulate(rec.build(), protocol, exo, 200, engine="compiled")
    assert_unchanged_when_a_worker_dies(
        cluster, "chunk", ref, lambda: simulate(rec, protocol, exo, 200, scheduler=cluster)
    )


@pytest.mark.slow
def test_heterogeneous_models_dealt_in_turn_on_the_cluster(cluster, monkeypatch):
    """Example 2's four models dealt in turn (agent i has model i mod 4): bitwise, the tree never built."""
    sc = ds.load_scenario(BENCH / "million_hetero.toml")
    protocol = sc.design()
    N, M = 9001, len(sc.models)
    rec = CounterTree.make(N, delay=[1, 10], protocol_delay=[0, 5], root_delay=2, weight=[0.5, 2.0], seed=5)
    kw = dict(seed=3, record=[1, 2, 7, N], record_errors=True, initial={7: [0.5] * sc.models[6 % M].n})
    one = simulate(rec.build(), protocol, sc.exosystem, 150, models=(sc.models, np.arange(N) % M), engine="compiled",
                   **kw)  # fmt: skip
    monkeypatch.setattr(CounterTree, "build", lambda self: pytest.fail("the driver built the tree"))
    two = simulate(rec, protocol, sc.exosystem, 150, models=list(sc.models), scheduler=cluster, **kw)
    monkeypatch.undo()
    for k in (*KEYS, "model_index"):
        assert np.array_equal(getattr(one, k), getattr(two, k), equal_nan=True), k
    skip = {"simulate_seconds", "setup_seconds", "engine"}
    d1, d2 = one.to_dict(), two.to_dict()
    assert {k: v for k, v in d1.items() if k not in skip} == {k: v for k, v in d2.items() if k not in skip}


def test_scenario_models_with_labels_build_the_tree(tmp_path):
    """[[models]] with labels need the tree to deal the rest: the scenario builds it at load, as before."""
    text = (BENCH / "million_hetero.toml").read_text()
    text = text.replace('generator = "random"', 'generator = "random-counter"').replace(
        "agents = 1000000", "agents = 50"
    )
    lazy = tmp_path / "lazy.toml"
    lazy.write_text(text)
    sc = ds.load_scenario(lazy)
    assert sc.recipe is not None and not sc.tree_built
    mi = sc.models_arg()[1]  # made without the tree: i mod M
    from delaysync.io.scenario import assign_models

    assert np.array_equal(mi, assign_models(sc.tree, [None] * len(sc.models)))  # the loader's own dealing
    first = text.index("[[models]]") + len("[[models]]")
    labelled = tmp_path / "labelled.toml"
    labelled.write_text(text[:first] + "\nlabels = [3]" + text[first:])
    sc2 = ds.load_scenario(labelled)
    assert sc2.recipe is None and sc2.tree_built and sc2.model_index[2] == 0


def _reduced(rec, W, M):
    """The driver's merge of every task's reductions, computed without Dask (the tasks' own functions)."""
    dc = distributed_counter
    top, par, chunks, _ = dc.split(rec, W)
    keep = np.array(sorted({p for ch in chunks for _, _, p in ch}), np.int64)
    fa, above = dc.top_forest_args(rec, top, par, keep, np.zeros(0, np.int64))
    pd = np.zeros(rec.n, np.int64)
    pd[top] = fa["pd"]
    if M > 1:
        fa["gid"] = dc._gid(fa["ids"], M)
    depth = np.array([above[int(v)][1] for v in top])
    reds = [dc._reduce(fa, depth, np.array([above[int(v)][2] for v in top]))]
    for ch in chunks:
        if ch:
            f, d, H = dc.chunk_forest_args(rec, ch, {p: above[p] for _, _, p in ch}, np.zeros(0, np.int64))
            pd[np.asarray(f["ids"], np.int64)] = f["pd"]
            if M > 1:
                f["gid"] = dc._gid(f["ids"], M)
            reds.append(dc._reduce(f, d, H))
    best = max(reds, key=lambda r: (r["H"], -r["H_agent"]))
    cu = {}
    for r in reds:
        for g, pair in r["c_unique"].items():
            cu.setdefault(g, []).append(pair)
    return best, reds, pd, {g: dc._merge_first(p) for g, p in cu.items()}


@pytest.mark.parametrize("n", [1, 2, 3, 50, 3000])
@pytest.mark.parametrize("W", [1, 3, 16])
@pytest.mark.parametrize("M", [1, 3])
def test_reductions_equal_the_built_trees_horizon_and_certificate(n, W, M):
    """What the tasks reduce (no Dask): the horizon (agent, channel, sender), depth, κ_ir and each model's
    distinct c_i with its first agent — against information_horizon and np.unique on the built tree."""
    from delaysync.analysis.horizon import information_horizon

    rec = CounterTree.make(n, delay=[1, 4], protocol_delay=[0, 6], root_delay=2, weight=[0.5, 3.0], seed=n + W)
    tree = rec.build()
    h = information_horizon(tree)
    best, reds, pd, cu = _reduced(rec, W, M)
    i = best["H_agent"]
    kap, kaph = best["H_kappa"]
    got = (
        best["H"],
        i + 1,
        "protocol" if i and kaph > kap else "output",
        "exosystem" if i == 0 else best["H_parent"] + 1,
    )
    assert got == (h.horizon, h.agent, h.channel, h.sender)
    assert max(r["depth"] for r in reds) == h.depth and max(r["max_pd"] for r in reds) == h.max_path_delay
    assert np.array_equal(pd, tree.path_delays)
    c = np.asarray(tree.coefficients)
    for g in range(min(M, n)):
        idx = np.arange(g, n, M)
        u, first = np.unique(c[idx], return_index=True)
        assert np.array_equal(cu[g][0], u) and np.array_equal(cu[g][1], idx[first])


def test_path_delays_beyond_int32():
    """Delays near 2³¹: κ_ir no longer fits int32; the tasks' sums must not wrap."""
    big = 2**31
    rec = CounterTree.make(400, delay=[big, big + 5], root_delay=2, seed=1)
    _, reds, pd, _ = _reduced(rec, 2, 1)
    tree = rec.build()
    assert np.array_equal(pd, tree.path_delays) and max(r["max_pd"] for r in reds) == int(tree.path_delays.max())


def test_models_dealt_in_turn_run_in_one_process_too():
    """``models=[...]`` on a CounterTree without a scheduler: the tree is built, agent i gets model i mod M."""
    sc = ds.load_scenario(BENCH / "million_hetero.toml")
    protocol = sc.design()
    rec = CounterTree.make(300, delay=[1, 3], seed=2)
    a = simulate(rec, protocol, sc.exosystem, 40, models=list(sc.models), engine="numpy")
    b = simulate(rec.build(), protocol, sc.exosystem, 40, models=(sc.models, np.arange(300) % len(sc.models)),
                 engine="numpy")  # fmt: skip
    assert np.array_equal(a.errors_final, b.errors_final, equal_nan=True)
    assert np.array_equal(a.model_index, np.arange(300) % len(sc.models))


@pytest.mark.slow
def test_compact_build_equals_the_numpy_levels(monkeypatch):
    """N ≥ 2²² (compact arrays: int32 parents, uint8 κ, κ̂ copied): the numba build against the numpy one."""
    pytest.importorskip("numba")
    rec = CounterTree.make(2**22 + 5, delay=[1, 10], root_delay=2, seed=8)
    a = rec.build()
    monkeypatch.setenv("DELAYSYNC_DISABLE_NUMBA", "1")
    b = rec.build()
    assert a.parent.dtype == np.int32 and a.delay.dtype == np.uint8
    for k in ("parent", "delay", "protocol_delay"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k


@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 5, 40])
def test_small_trees_on_the_cluster(cluster, n):
    """A tree smaller than the cluster's chunks (empty chunks, the root alone): the same as one process."""
    protocol = design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H)
    exo = Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])
    rec = CounterTree.make(n, delay=[1, 3], root_delay=1, seed=3)
    a = simulate(rec.build(), protocol, exo, 30, engine="compiled", record=None)
    b = simulate(rec, protocol, exo, 30, scheduler=cluster, record=None)  # undecided at 30 for n = 1: a longer run
    assert np.array_equal(a.errors_final, b.errors_final, equal_nan=True) and a.message == b.message
    assert a.verdict == b.verdict
    if n == 1:  # the case that needs the look-ahead: decided by it on both sides
        assert "checked by continuing the run" in b.message


def test_one_process_run_too_large_is_refused_before_building(monkeypatch):
    """simulate(recipe) in one process checks the run's memory before it builds the tree."""
    from delaysync.errors import MemoryEstimateError

    protocol = design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H)
    exo = Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])
    monkeypatch.setattr(CounterTree, "build", lambda self: pytest.fail("built before the memory check"))
    with pytest.raises(MemoryEstimateError, match="needs about"):
        simulate(CounterTree.make(10**10, delay=[1, 10]), protocol, exo, 200)


# ---------------------------------------------------------------- mutation-test additions (recipe, dtypes, edges)


def test_make_defaults_and_fresh_seeds():
    """make's defaults are random_tree's (κ = 0, κ_1r = 0, a = 1, κ̂ copies κ); a fresh seed spans 0..2⁶³−1."""
    rec = CounterTree.make(5, seed=0)
    assert (rec.delay, rec.protocol_delay, rec.root_delay, rec.weight) == ((0, 0), None, 0, (1.0, 1.0))
    # 50 fresh seeds uniform on 0..2⁶³−1: all below 2⁴⁰ has probability 2⁻¹¹⁵⁰
    assert max(CounterTree.make(3).seed for _ in range(50)) >= 2**40
    assert CounterTree.make(3, delay=[4, 4], weight=[2.0, 2.0], seed=1).delay == (4, 4)  # equal ends are allowed
    assert CounterTree.make(3, weight=[2.0, 2.0], seed=1).constant_weight == 2.0


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(delay=[1, 2, 3]), r"network\.delay must be an integer or \[min, max\]"),
        (dict(delay=[-1, 3]), r"network\.delay\[0\]"),
        (dict(delay=[1, -3]), r"network\.delay\[1\]"),
        (dict(delay=-1), r"network\.delay"),
        (dict(protocol_delay=[5, 1]), r"network\.protocol_delay: max 1 < min 5"),
        (dict(root_delay=-1), r"network\.root_delay"),
        (dict(weight=[1.0, 2.0, 3.0]), r"network\.weight must be a number or \[min, max\]"),
        (dict(weight=[-1.0, 2.0]), r"network\.weight\[0\]"),
        (dict(weight=[1.0, -2.0]), r"network\.weight\[1\]"),
        (dict(weight=[3.0, 2.0]), r"network\.weight: max 2\.0 < min 3\.0"),
        (dict(weight=-1.0), r"network\.weight"),
    ],
)
def test_bad_ranges_name_their_field(kw, field):
    with pytest.raises(NetworkError, match=field):
        CounterTree.make(10, seed=1, **kw)


def test_too_many_agents_is_refused():
    from delaysync.network.convert import MAX_AGENTS

    with pytest.raises(NetworkError, match=r"network\.agents"):
        CounterTree.make(MAX_AGENTS + 1, seed=1)
    with pytest.raises(NetworkError, match="seed"):
        CounterTree.make(3, seed=-5)


def test_find_maps_labels_to_indices():
    rec = CounterTree.make(7, seed=1)
    assert [rec.find(k) for k in (1, 7, np.int64(3), "3")] == [0, 6, 2, 2]
    assert [rec.find(k) for k in (0, 8, -1, "03", "x", "", True, 2.0, None)] == [None] * 9


def test_links_are_in_their_ranges_and_the_root_gets_the_exosystem_link():
    """κ, κ̂ and a each uniform over their own ranges (κ̂ drawn, not copied); agent 1 gets (κ_1r, 0, 1.0)."""
    n = 20_000
    rec = CounterTree.make(n, delay=[1, 10], protocol_delay=[0, 4], root_delay=3, weight=[0.5, 3.0], seed=5)
    sub = rec.subtree(0, n)
    assert (int(sub.delay[0]), int(sub.protocol_delay[0]), float(sub.weight[0])) == (3, 0, 1.0)
    assert np.array_equal(np.unique(sub.delay[1:]), np.arange(1, 11))
    assert np.array_equal(np.unique(sub.protocol_delay[1:]), np.arange(0, 5))
    w = sub.weight[1:]
    assert w.min() >= 0.5 and w.max() < 3.0 and w.min() < 0.51 and w.max() > 2.99
    assert abs(w.mean() - 1.75) < 4 * 2.5 / np.sqrt(12 * w.size)  # uniform on [0.5, 3): mean 1.75
    k, kh, a = rec.links_of(np.array([0, 1]))
    assert (int(k[0]), int(kh[0]), float(a[0])) == (3, 0, 1.0) and 0.5 <= a[1] < 3.0
    tree = rec.build()
    assert np.array_equal(tree.protocol_delay, sub.protocol_delay)
    assert np.array_equal(np.asarray(tree.weight)[1:], w)


def test_constant_weight_other_than_one_reaches_the_tree():
    tree = CounterTree.make(50, weight=2.0, seed=1).build()
    assert np.array_equal(np.asarray(tree.weight)[1:], np.full(49, 2.0))


def test_subtree_dtypes_and_start():
    """Parents and κ are integer indices (int64), depths int32, whichever builder ran."""
    rec = CounterTree.make(500, delay=[1, 10], protocol_delay=[0, 3], seed=2)
    sub = rec.subtree(3, 40, 0)
    assert sub.start == 3
    assert sub.parent.dtype == np.int64 and sub.depth.dtype == np.int32
    assert sub.delay.dtype == np.int64 and sub.protocol_delay.dtype == np.int64


def test_numpy_levels_dtypes_and_tiny_subtrees(monkeypatch):
    """The numpy builder on subtrees of 1 and 2 agents (hand-computed) and its dtypes."""
    rec = CounterTree.make(500, delay=[1, 10], seed=2)
    monkeypatch.setenv("DELAYSYNC_DISABLE_NUMBA", "1")
    one = rec.subtree(9, 1, 4)
    assert one.parent.tolist() == [4] and one.depth.tolist() == [0]
    two = rec.subtree(9, 2, 4)  # a node with one agent below it: that agent is its only child, label v + 1
    assert two.parent.tolist() == [4, 9] and two.depth.tolist() == [0, 1]
    sub = rec.subtree(0, 500)
    assert sub.parent.dtype == np.int64 and sub.depth.dtype == np.int32
    par, depth = rec._shape(0, 500, -1, np.int64, False)
    assert par.dtype == np.int64 and depth.size == 0
    assert np.array_equal(par, sub.parent)


def test_link_slices_join_up(monkeypatch):
    """Links drawn slice by slice (a tiny slice) equal one draw over the whole range."""
    from delaysync.network import counter

    rec = CounterTree.make(300, delay=[1, 10], protocol_delay=[0, 6], weight=[0.5, 2.0], seed=6)
    want = rec.links_of(np.arange(40, 140))
    monkeypatch.setattr(counter, "_SLICE", 7)
    got = rec._links_range(40, 100)
    for x, y in zip(got, want):
        assert np.array_equal(x, y)


def test_shape_kernel_compiles_afresh_and_matches_numpy(monkeypatch):
    """The numba kernels built from nothing (an empty cache list) draw what the numpy builder draws."""
    pytest.importorskip("numba")
    from delaysync.network import counter

    rec = CounterTree.make(2000, delay=[1, 10], weight=[0.5, 2.0], seed=7)
    monkeypatch.setattr(counter, "_SHAPE", [])
    a = rec.subtree(0, rec.n)
    assert len(counter._SHAPE) == 2
    monkeypatch.setenv("DELAYSYNC_DISABLE_NUMBA", "1")
    b = rec.subtree(0, rec.n)
    for k in ("parent", "delay", "weight", "depth"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k


@pytest.mark.parametrize("hi, dt", [(255, np.uint8), (256, np.uint16), (65_536, np.uint32), (2**32, np.int64)])
def test_compact_build_picks_the_smallest_delay_type(hi, dt):
    """The compact link arrays (what a large build hands to the tree): κ in the smallest unsigned type that
    holds the largest possible κ, the same values as the int64 draws, κ̂ left out when it copies κ."""
    for pd_spec in ([0, 2], None):
        rec = CounterTree.make(3000, delay=[hi - 3, hi], protocol_delay=pd_spec, root_delay=1, seed=3)
        k, kh, w = rec._links_range(0, rec.n, compact=True)
        k64, kh64, _ = rec._links_range(0, rec.n)
        assert k.dtype == dt and np.array_equal(k.astype(np.int64), k64) and w is None
        if pd_spec is None:
            assert kh is None
        else:
            assert kh.dtype == dt and np.array_equal(kh.astype(np.int64), kh64)
