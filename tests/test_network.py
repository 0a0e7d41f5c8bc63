import networkx as nx
import numpy as np
import pytest

from delaysync import NetworkError, Tree, kary_tree, path_tree, random_tree, star_tree


def test_edge_list_ordering_coefficients_and_path_delays():
    t = Tree.from_edges([("b", "c", 2.0, 3, 1), ("a", "b", 1.0, 2, 2), ("a", "d", 0.5, 1)], root_delay=4)
    assert t.labels[0] == "a" and t.root == "a"
    idx = {lab: i for i, lab in enumerate(t.labels)}
    assert all(t.parent[i] < i for i in range(1, 4))  # parents precede children
    pd = dict(zip(t.labels, t.path_delays))
    assert pd == {"a": 4, "b": 6, "c": 9, "d": 5}
    c = dict(zip(t.labels, t.coefficients))
    assert c["a"] == 0.5 and c["c"] == pytest.approx(2 / 4) and c["d"] == pytest.approx(0.5 / 2.5)
    assert t.protocol_delay[idx["d"]] == 1  # missing protocol delay = the link's delay
    D = t.dbar()
    assert np.allclose(D.sum(axis=1)[1:], 1.0) and D[idx["a"], idx["a"]] == 0.5  # rows: d̄_ii + d̄_ij = 1 except root
    assert D[idx["c"], idx["b"]] == pytest.approx(2 / 4) and D[idx["c"], idx["c"]] == pytest.approx(2 / 4)
    assert np.all(np.count_nonzero(D, axis=1) <= 2)


def test_networkx_round_trip_keeps_labels_and_attributes():
    G = nx.DiGraph()
    G.add_edge("x", (1, 2), weight=2.0, delay=3, protocol_delay=5)
    G.add_edge((1, 2), 7, delay=1)
    t = Tree.from_networkx(G, root_delay=2)
    assert set(t.labels) == {"x", (1, 2), 7}
    assert dict(zip(t.labels, t.path_delays)) == {"x": 2, (1, 2): 5, 7: 6}
    H = t.to_networkx()
    assert H.edges["x", (1, 2)]["protocol_delay"] == 5 and H.edges[(1, 2), 7]["protocol_delay"] == 1
    t2 = Tree.from_networkx(G, delay="protocol_delay")  # attribute names are parameters
    assert dict(zip(t2.labels, t2.path_delays))[(1, 2)] == 5


@pytest.mark.parametrize(
    "edges, root, pattern",
    [
        ([(1, 2), (3, 2)], None, r"node 2 has two parents \(1 and 3\)"),
        ([(1, 2), (2, 3), (3, 1)], None, r"cycle through node"),
        ([(1, 2), (3, 4)], None, r"two or more roots \[1, 3\]"),
        ([(1, 2), (3, 4)], 1, r"node\(s\) \[3\] have no parent and are unreachable"),
        ([(1, 2), (2, 3), (3, 2)], 1, r"node 3 has two parents|node 2 has two parents"),
        ([(1, 1)], None, r"self-loop at node 1"),
        ([(1, 2, 1.0, -1)], None, r"delay .*link 1 → 2.* must be ≥ 0"),
        ([(1, 2, 1.0, 1.5)], None, r"delay .*link 1 → 2.* must be an integer"),
        ([(1, 2, 0.0, 1)], None, r"weight .*link 1 → 2.* must be positive"),
        ([(1, 2, -2.0, 1)], None, r"weight .*link 1 → 2.* must be positive"),
        ([{"parent": 1, "child": 2, "delay": 1, "protocol_delay": -3}], None, r"protocol_delay .*must be ≥ 0"),
        ([{"parent": 1, "child": 2, "lag": 1}], None, r"unknown key"),
    ],
)
def test_invalid_networks_name_the_nodes(edges, root, pattern):
    with pytest.raises(NetworkError, match=pattern):
        Tree.from_edges(edges, root=root)


def test_cycle_detached_from_root_is_unreachable():
    with pytest.raises(NetworkError, match=r"unreachable from root 1"):
        Tree.from_edges([(1, 2), (3, 4), (4, 3)], root=1)
    with pytest.raises(NetworkError, match="root_delay"):
        Tree.from_edges([(1, 2)], root_delay=-1)


def test_generators():
    t = random_tree(1000, delay=[1, 10], protocol_delay=[0, 5], weight=[0.5, 2], root_delay=3, seed=1)
    assert len(t) == 1000 and np.all(t.parent[1:] < np.arange(1, 1000))
    assert t.delay[1:].min() >= 1 and t.delay[1:].max() <= 10 and t.protocol_delay[1:].max() <= 5
    assert t.root_delay == 3 and 0.5 <= t.weight[1:].min() and t.weight[1:].max() <= 2
    t2 = random_tree(1000, delay=[1, 10], protocol_delay=[0, 5], weight=[0.5, 2], root_delay=3, seed=1)
    assert np.array_equal(t.parent, t2.parent) and np.array_equal(t.delay, t2.delay)  # seeded
    p = path_tree(50, delay=2, root_delay=1)
    assert p.depth == 49 and p.path_delays[-1] == 1 + 2 * 49
    s = star_tree(10)
    assert s.depth == 1
    k = kary_tree(13, 3)
    parent_label = {k.labels[i]: k.labels[k.parent[i]] for i in range(1, len(k))}
    assert k.depth == 2 and [parent_label[lab] for lab in (2, 3, 4, 5, 13)] == [1, 1, 1, 2, 4]  # (i − 2) // 3 + 1
    # path delays against a plain walk up the tree
    for i in np.random.default_rng(0).integers(0, 1000, 50):
        j, s_ = int(i), 0
        while j >= 0:
            s_ += int(t.delay[j])
            j = int(t.parent[j])
        assert t.path_delays[i] == s_
    with pytest.raises(NetworkError, match="network.agents"):
        random_tree(0)
    with pytest.raises(NetworkError, match=r"network.delay: max 1 < min 3"):
        random_tree(5, delay=[3, 1])


def test_path_sums_sweep_equals_pointer_doubling_on_int64_trees():
    """Above 2¹⁴ agents an int64 tree's path sums come from the numba sweep: the doubling's sums, exactly."""
    from delaysync.network import paths

    pytest.importorskip("numba")
    tree = random_tree(40_000, delay=[0, 9], seed=4)
    parent, value = np.asarray(tree.parent), np.asarray(tree.delay)
    assert parent.dtype == np.int64
    want = paths._doubling(parent, np.concatenate([[3], value[1:].astype(np.int64)]))
    got = paths.path_sums(parent, value, 3)
    assert got.dtype == np.int64 and np.array_equal(got, want)
    depth = paths.path_sums(parent, None, 0)
    assert np.array_equal(depth, paths._doubling(parent, np.r_[0, np.ones(parent.size - 1, np.int64)]))
    # the same tree with agents 1..N−1 numbered backwards: not parent-first, so the doubling (which needs no
    # order) must answer, with the same sums per agent
    N = parent.size
    new = np.r_[0, N - np.arange(1, N)]  # new index of old agent i
    rev_parent, rev_value = np.empty_like(parent), np.empty_like(value)
    rev_parent[new], rev_value[new] = np.where(parent >= 0, new[np.maximum(parent, 0)], -1), value
    assert np.array_equal(paths.path_sums(rev_parent, rev_value, 3)[new], want)
