"""Links in, arrays out: parsing edge lists and networkx graphs into a tree's parent-first arrays.

Pure conversion with validation (every error names the link and the field); the
:class:`~delaysync.network.tree.Tree` constructors wrap it. Labels are kept exactly as given.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from .._validate import as_float, as_int
from ..errors import NetworkError

__all__ = [
    "MAX_DELAY",
    "EXOSYSTEM",
    "check_delay",
    "check_weight",
    "parse_edges",
    "networkx_edges",
    "tree_arrays",
    "to_networkx",
]

MAX_DELAY = 2**40  #: larger delays are refused (int64 path sums stay exact; no horizon reaches them)

#: Largest generated network (a bound on the number, before any memory estimate).
MAX_AGENTS = 2**40
EXOSYSTEM = -1  #: parent index of the root: the exosystem (node 0 of the paper's extended graph)
EDGE_KEYS = ("parent", "child", "weight", "delay", "protocol_delay")


def check_delay(value, what: str) -> int:
    """A delay κ or κ̂: an integer in [0, MAX_DELAY] (an integral float such as 3.0 is accepted)."""
    return as_int(value, what, low=0, high=MAX_DELAY, integral_float=True, error=NetworkError)


def check_weight(value, what: str) -> float:
    """A link weight a_ij > 0."""
    return as_float(value, what, positive=True, error=NetworkError)


def _check_label(lab, what: str) -> None:
    """Node labels may be any hashable value except containers from a file (lists, tables) and bools."""
    if isinstance(lab, (bool, float)) or isinstance(lab, (list, dict, set)):
        raise NetworkError(f"{what}: node label must be an integer or a string; got {lab!r}")
    try:
        hash(lab)
    except TypeError:
        raise NetworkError(f"{what}: node label must be hashable (an integer or a string); got {lab!r}") from None


def _check_distinct_text(labels) -> None:
    """Labels must stay distinct as text: 1 and "1" are one key in JSON output and in a TOML file."""
    seen: dict = {}
    for lab in labels:
        other = seen.setdefault(str(lab), lab)
        if other is not lab and other != lab:
            raise NetworkError(
                f"network: node labels {other!r} and {lab!r} are the same as text (JSON keys, TOML tables); rename one"
            )


def _edge_fields(e, where: str) -> tuple:
    """(parent, child, weight, κ, κ̂) of one link as given, defaults filled in (κ̂ defaults to κ and back)."""
    if isinstance(e, Mapping):
        unknown = set(e) - set(EDGE_KEYS)
        if unknown:
            raise NetworkError(f"{where}: unknown key(s) {sorted(unknown)}")
        if "parent" not in e or "child" not in e:
            raise NetworkError(f"{where}: needs 'parent' and 'child'")
        kappa, kappa_hat = e.get("delay"), e.get("protocol_delay")
        if kappa is None and kappa_hat is None:
            kappa = kappa_hat = 0
        elif kappa is None:
            kappa = kappa_hat
        elif kappa_hat is None:
            kappa_hat = kappa
        return e["parent"], e["child"], e.get("weight", 1.0), kappa, kappa_hat
    t = tuple(e)
    if not 2 <= len(t) <= 5:
        raise NetworkError(f"{where}: expected (parent, child[, weight[, delay[, protocol_delay]]])")
    kappa = t[3] if len(t) > 3 else 0
    return t[0], t[1], t[2] if len(t) > 2 else 1.0, kappa, t[4] if len(t) > 4 else kappa


def _parse_edge(e, k: int) -> tuple:
    where = f"network.edges[{k}]"
    p, c, w, kappa, kappa_hat = _edge_fields(e, where)
    for role, lab in (("parent", p), ("child", c)):
        _check_label(lab, f"{where}.{role}")
    if p == c:
        raise NetworkError(f"{where}: self-loop at node {p!r}")
    link = f"(link {p!r} → {c!r})"
    return (
        p,
        c,
        check_weight(w, f"{where}.weight {link}"),
        check_delay(kappa, f"{where}.delay {link}"),
        check_delay(kappa_hat, f"{where}.protocol_delay {link}"),
    )


def parse_edges(edges: Iterable) -> list[tuple]:
    """Validated (parent, child, weight, κ, κ̂) tuples from mappings or tuples."""
    return [_parse_edge(e, k) for k, e in enumerate(edges)]


def networkx_edges(G, weight: str = "weight", delay: str = "delay", protocol_delay: str = "protocol_delay"):
    """Validated links of a networkx DiGraph (edges parent → child), attributes read by the given names."""
    if not G.is_directed():
        raise NetworkError("the graph must be a directed networkx.DiGraph (edges point parent → child)")
    raw = []
    for u, v, data in G.edges(data=True):
        kappa = data.get(delay, 0)
        raw.append((u, v, data.get(weight, 1.0), kappa, data.get(protocol_delay, kappa)))
    return parse_edges(raw)


def _find_root(all_nodes: dict, parent_of: dict, root):
    roots = [n for n in all_nodes if n not in parent_of]
    if root is not None:
        if root not in all_nodes:
            raise NetworkError(f"network.root: node {root!r} is not in any link")
        if root in parent_of:
            raise NetworkError(f"network.root: node {root!r} has a parent ({parent_of[root]!r}); the root has none")
        others = [n for n in roots if n != root]
        if others:
            raise NetworkError(
                f"network: node(s) {others[:5]!r} have no parent and are unreachable from root {root!r} (two roots?)"
            )
        return root
    if len(roots) > 1:
        raise NetworkError(f"network: two or more roots {roots[:5]!r}; a spanning tree has exactly one")
    if not roots:
        cyc = next(iter(all_nodes))
        raise NetworkError(f"network: cycle through node {cyc!r}; no node is without a parent (no root)")
    return roots[0]


def _breadth_first(root, children: dict, all_nodes: dict) -> list:
    """Labels from the root, parents before children; refuses cycles and unreachable nodes."""
    order = [root]
    seen = {root}
    head = 0
    while head < len(order):
        u = order[head]
        head += 1
        for v in children.get(u, ()):
            if v in seen:
                raise NetworkError(f"network: cycle through node {v!r}")
            seen.add(v)
            order.append(v)
    if len(order) != len(all_nodes):
        missing = [n for n in all_nodes if n not in seen]
        raise NetworkError(
            f"network: node(s) {missing[:5]!r} are unreachable from root {root!r} (a cycle or a separate component)"
        )
    return order


def tree_arrays(parsed: list[tuple], root=None, root_delay=0, nodes=None) -> tuple:
    """(labels, parent, weight, κ, κ̂) in breadth-first order from validated links.

    Index 0 is the root, whose parent is the exosystem (-1) with weight 1, delay κ_1r and an
    unused protocol delay 0.
    """
    root_delay = check_delay(root_delay, "network.root_delay")
    if root is not None:
        _check_label(root, "network.root")
    parent_of: dict = {}
    link: dict = {}
    children: dict = {}
    all_nodes: dict = dict.fromkeys(nodes or ())
    for p, c, w, kappa, kappa_hat in parsed:
        all_nodes.setdefault(p, None)
        all_nodes.setdefault(c, None)
        if c in parent_of:
            if parent_of[c] == p:
                raise NetworkError(f"network: link {p!r} → {c!r} is listed twice")
            raise NetworkError(f"network: node {c!r} has two parents ({parent_of[c]!r} and {p!r})")
        parent_of[c] = p
        link[c] = (w, kappa, kappa_hat)
        children.setdefault(p, []).append(c)
    if not all_nodes:
        if root is None:
            raise NetworkError("network: no agents (give root and edges)")
        all_nodes[root] = None
    _check_distinct_text(all_nodes)
    root = _find_root(all_nodes, parent_of, root)
    order = _breadth_first(root, children, all_nodes)
    index = {lab: i for i, lab in enumerate(order)}
    N = len(order)
    parent = np.empty(N, np.int64)
    weight = np.empty(N)
    delay = np.empty(N, np.int64)
    kappa_hat = np.empty(N, np.int64)
    parent[0], weight[0], delay[0], kappa_hat[0] = EXOSYSTEM, 1.0, root_delay, 0
    for i in range(1, N):
        lab = order[i]
        parent[i] = index[parent_of[lab]]
        weight[i], delay[i], kappa_hat[i] = link[lab]
    return tuple(order), parent, weight, delay, kappa_hat


def to_networkx(tree, weight: str = "weight", delay: str = "delay", protocol_delay: str = "protocol_delay"):
    """A networkx DiGraph of ``tree`` (labels kept), links carrying a_ij, κ and κ̂ under the given names.

    ``G.graph["root"]`` and ``G.graph["root_delay"]`` hold the root and κ_1r, so
    ``Tree.from_networkx(to_networkx(tree))`` gives the tree back.
    """
    import networkx as nx

    G = nx.DiGraph()
    G.add_nodes_from(tree.labels)
    for p, c, w, kappa, kappa_hat in tree.edges():
        G.add_edge(p, c, **{weight: w, delay: kappa, protocol_delay: kappa_hat})
    G.graph["root"] = tree.root
    G.graph["root_delay"] = tree.root_delay
    return G
