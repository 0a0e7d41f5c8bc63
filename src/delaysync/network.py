"""Directed spanning trees with per-link delays (the communication network).

=====================  ==========================  ===========================================
paper                  meaning                     code
=====================  ==========================  ===========================================
a_ij                   weight of link j → i        ``Tree.weight[i]`` (parent link of i)
κ_ij                   output-channel delay        ``Tree.delay[i]``
κ̂_ij                   protocol-channel delay      ``Tree.protocol_delay[i]``
κ_1r                   exosystem → root delay      ``Tree.root_delay`` (= ``delay[0]``)
κ_ir                   path delay to agent i       ``Tree.path_delays``
c_i = 1 − d̄_ii         per-agent coefficient       ``Tree.coefficients``
D̄                      I − (2I + D_in)⁻¹ L̄         ``Tree.dbar()`` (dense, small N only)
=====================  ==========================  ===========================================

Internally agents are ordered so that every parent precedes its children (index 0 is the
root); the exosystem is node "-1" (the root's parent). Labels are kept exactly as given.
"""

from __future__ import annotations

import numbers
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import NetworkError

MAX_DELAY = 2**40  #: larger delays are refused (int64 path sums stay exact; no horizon reaches them)
EXOSYSTEM = -1  #: parent index of the root: the exosystem (node 0 of the paper's extended graph)


def _check_delay(value, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise NetworkError(f"{what} must be an integer ≥ 0; got {value!r}")
    if not float(value).is_integer():
        raise NetworkError(f"{what} must be an integer ≥ 0; got {value!r}")
    if value < 0:
        raise NetworkError(f"{what} must be ≥ 0; got {value!r}")
    if value > MAX_DELAY:
        raise NetworkError(f"{what} = {value!r} is too large (at most {MAX_DELAY} steps)")
    return int(value)


def _check_weight(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not np.isfinite(value):
        raise NetworkError(f"{what} must be a positive number; got {value!r}")
    if value <= 0:
        raise NetworkError(f"{what} must be positive; got {value!r}")
    return float(value)


@dataclass(frozen=True, eq=False)
class Tree:
    """A directed spanning tree whose every link carries its own delays.

    Use the constructors :meth:`from_edges`, :meth:`from_networkx` or the generators
    (:func:`random_tree`, :func:`path_tree`, :func:`star_tree`, :func:`kary_tree`);
    they validate the input. Arrays are indexed in parent-before-child order.

    Attributes
    ----------
    labels : tuple or range
        User labels, in internal (parent-first) order (generated trees: ``range(1, N + 1)``).
    parent : ndarray of int
        Internal index of each agent's parent; -1 for the root (its parent is the exosystem).
    weight, delay, protocol_delay : ndarray
        Weight a_ij, output delay κ_ij and protocol delay κ̂_ij of each agent's incoming link
        (for the root: weight 1, κ_1r, and an unused protocol delay of 0).
    """

    labels: tuple
    parent: np.ndarray
    weight: np.ndarray
    delay: np.ndarray
    protocol_delay: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        for name in ("parent", "weight", "delay", "protocol_delay"):
            getattr(self, name).setflags(write=False)

    # ------------------------------------------------------------------ basics
    @property
    def n_agents(self) -> int:
        return len(self.parent)

    def __len__(self) -> int:
        return self.n_agents

    @property
    def root(self) -> Hashable:
        return self.labels[0]

    @property
    def root_delay(self) -> int:
        """κ_1r, the delay of the exosystem → root channel."""
        return int(self.delay[0])

    def index(self, label) -> int:
        """Internal index of a label."""
        if isinstance(self.labels, range):  # generated trees: labels 1..N without a dict
            if isinstance(label, (int, np.integer)) and not isinstance(label, bool) and label in self.labels:
                return self.labels.index(int(label))
            raise NetworkError(f"node {label!r} is not in the network")
        idx = self._cache.get("index")
        if idx is None:
            idx = {lab: i for i, lab in enumerate(self.labels)}
            self._cache["index"] = idx
        try:
            return idx[label]
        except KeyError:
            raise NetworkError(f"node {label!r} is not in the network") from None

    def find(self, key) -> int | None:
        """Internal index of a label, also when it is given as a string (as in scenario files); or None."""
        try:
            return self.index(key)
        except NetworkError:
            pass
        if isinstance(self.labels, range):
            try:
                return self.index(int(str(key)))
            except (ValueError, NetworkError):
                return None
        by_str = self._cache.get("by_str")
        if by_str is None:
            by_str = self._cache["by_str"] = {str(lab): i for i, lab in enumerate(self.labels)}
        return by_str.get(str(key))

    @property
    def coefficients(self) -> np.ndarray:
        """c_i = 1 − d̄_ii: 1/2 for the root, a/(2 + a) for a child with parent weight a (SPEC §2)."""
        c = self._cache.get("c")
        if c is None:
            c = self.weight / (2.0 + self.weight)
            c[0] = 0.5
            c.setflags(write=False)
            self._cache["c"] = c
        return c

    @property
    def path_delays(self) -> np.ndarray:
        """κ_ir: κ_1r plus the output delays along the path from the root to agent i."""
        pd = self._cache.get("path")
        if pd is None:
            pd = _accumulate(self.parent, self.delay.astype(np.int64))
            pd.setflags(write=False)
            self._cache["path"] = pd
        return pd

    @property
    def depths(self) -> np.ndarray:
        """Number of links from the root (root: 0)."""
        d = self._cache.get("depth")
        if d is None:
            ones = np.ones(self.n_agents, dtype=np.int64)
            ones[0] = 0
            d = _accumulate(self.parent, ones)
            d.setflags(write=False)
            self._cache["depth"] = d
        return d

    @property
    def max_delay(self) -> int:
        """Largest output delay κ over the links (0 for a single agent; κ_1r is not a link)."""
        return int(self.delay[1:].max()) if self.n_agents > 1 else 0

    @property
    def max_protocol_delay(self) -> int:
        """Largest protocol delay κ̂ over the links (0 for a single agent)."""
        return int(self.protocol_delay[1:].max()) if self.n_agents > 1 else 0

    @property
    def depth(self) -> int:
        return int(self.depths.max()) if self.n_agents else 0

    def dbar(self) -> np.ndarray:
        """The dense N×N matrix D̄ = I − (2I + D_in)⁻¹ L̄ (for small N: certificates, tests)."""
        N = self.n_agents
        D = np.zeros((N, N))
        c = self.coefficients
        D[np.arange(N), np.arange(N)] = 1.0 - c
        ch = np.arange(1, N)
        D[ch, self.parent[1:]] = c[1:]
        return D

    def edges(self) -> list[tuple]:
        """(parent label, child label, weight, delay, protocol_delay) for every link."""
        return [
            (self.labels[self.parent[i]], self.labels[i], float(self.weight[i]), int(self.delay[i]),
             int(self.protocol_delay[i]))
            for i in range(1, self.n_agents)
        ]

    def to_networkx(self):
        """A networkx DiGraph with edge attributes ``weight``, ``delay``, ``protocol_delay``."""
        import networkx as nx

        G = nx.DiGraph()
        G.add_nodes_from(self.labels)
        for p, c, w, d, pdl in self.edges():
            G.add_edge(p, c, weight=w, delay=d, protocol_delay=pdl)
        G.graph["root"] = self.root
        G.graph["root_delay"] = self.root_delay
        return G

    def summary(self) -> dict:
        return {
            "agents": self.n_agents,
            "root": _jsonable(self.root),
            "root_delay": self.root_delay,
            "depth": self.depth,
            "max_path_delay": int(self.path_delays.max()),
            "max_delay": self.max_delay,
            "max_protocol_delay": self.max_protocol_delay,
        }

    # ------------------------------------------------------------ constructors
    @classmethod
    def from_edges(cls, edges: Iterable, root=None, root_delay=0, nodes: Iterable | None = None) -> Tree:
        """Build a tree from links.

        Parameters
        ----------
        edges : iterable
            Each link as a mapping with keys ``parent``, ``child`` and optional ``weight``
            (default 1.0), ``delay`` (κ, default 0) and ``protocol_delay`` (κ̂, default = delay),
            or as a tuple ``(parent, child[, weight[, delay[, protocol_delay]]])``.
        root : label, optional
            The root (the agent that hears the exosystem); inferred when omitted.
        root_delay : int
            κ_1r.
        nodes : iterable, optional
            All agents; a listed node without a link is reported as unreachable.
        """
        parsed = []
        for k, e in enumerate(edges):
            parsed.append(_parse_edge(e, k))
        return _build(parsed, root, root_delay, nodes)

    @classmethod
    def from_networkx(cls, G, root=None, *, weight: str = "weight", delay: str = "delay",
                      protocol_delay: str = "protocol_delay", root_delay: int | None = None) -> Tree:
        """Build a tree from a networkx DiGraph whose edges point parent → child.

        Edge attributes named by ``weight``, ``delay`` and ``protocol_delay`` give a_ij, κ and κ̂
        (defaults 1.0, 0, and κ). ``root_delay`` defaults to ``G.graph["root_delay"]`` or 0.
        """
        if not G.is_directed():
            raise NetworkError("the graph must be a directed networkx.DiGraph (edges point parent → child)")
        if root_delay is None:
            root_delay = G.graph.get("root_delay", 0)
        if root is None:
            root = G.graph.get("root")
        parsed = []
        for u, v, data in G.edges(data=True):
            d = data.get(delay, 0)
            parsed.append((u, v, data.get(weight, 1.0), d, data.get(protocol_delay, d)))
        parsed = [_parse_edge(e, k) for k, e in enumerate(parsed)]
        return _build(parsed, root, root_delay, list(G.nodes))

    @classmethod
    def from_parents(cls, parent, weight=None, delay=None, protocol_delay=None, root_delay: int = 0,
                     labels: Sequence | None = None) -> Tree:
        """Fast constructor from a parent array with parent[i] < i (parent[0] = -1): generators use it."""
        parent = np.asarray(parent, dtype=np.int64)
        N = parent.size
        if N == 0:
            raise NetworkError("network: a tree needs at least one agent")
        if parent[0] != EXOSYSTEM or np.any(parent[1:] >= np.arange(1, N)) or np.any(parent[1:] < 0):
            raise NetworkError("network: parent array must satisfy parent[0] = -1 and 0 ≤ parent[i] < i")
        w = np.ones(N) if weight is None else np.asarray(weight, dtype=float).copy()
        d = np.zeros(N, np.int64) if delay is None else np.asarray(delay, dtype=np.int64).copy()
        pdl = d.copy() if protocol_delay is None else np.asarray(protocol_delay, dtype=np.int64).copy()
        if np.any(~np.isfinite(w)) or np.any(w <= 0):
            raise NetworkError("network: weights must be positive")
        if np.any(d < 0) or np.any(pdl < 0):
            raise NetworkError("network: delays must be integers ≥ 0")
        w[0] = 1.0
        d[0] = _check_delay(root_delay, "network.root_delay")
        pdl[0] = 0
        labs = range(1, N + 1) if labels is None else tuple(labels)
        return cls(labs, parent, w, d, pdl)


def _jsonable(x):
    if isinstance(x, np.integer):
        return int(x)
    return x if isinstance(x, (int, float, str)) else str(x)


def _accumulate(parent: np.ndarray, value: np.ndarray) -> np.ndarray:
    """Sum ``value`` along every root path (root included), by pointer doubling.

    O(N log depth) vector operations, no Python loop over agents: after round r, ``total[i]``
    holds the sum over the 2^r nearest ancestors-or-self of i below the root, and ``jump[i]``
    the next unvisited ancestor (0, the root, once the chain is exhausted).
    """
    if parent.size <= 1:
        return value.copy()
    total = value.copy()
    total[0] = 0  # the root's value is added once, at the end
    jump = parent.copy()
    jump[0] = 0
    while True:
        active = jump != 0
        if not active.any():
            break
        total = total + np.where(active, total[jump], 0)
        jump = np.where(active, jump[jump], 0)
    total += value[0]
    total[0] = value[0]
    return total


def _parse_edge(e, k: int) -> tuple:
    where = f"network.edges[{k}]"
    if isinstance(e, Mapping):
        unknown = set(e) - {"parent", "child", "weight", "delay", "protocol_delay"}
        if unknown:
            raise NetworkError(f"{where}: unknown key(s) {sorted(unknown)}")
        if "parent" not in e or "child" not in e:
            raise NetworkError(f"{where}: needs 'parent' and 'child'")
        p, c = e["parent"], e["child"]
        w = e.get("weight", 1.0)
        d = e.get("delay", None)
        pd = e.get("protocol_delay", None)
        if d is None and pd is None:
            d = pd = 0
        elif d is None:
            d = pd
        elif pd is None:
            pd = d
    else:
        t = tuple(e)
        if not 2 <= len(t) <= 5:
            raise NetworkError(f"{where}: expected (parent, child[, weight[, delay[, protocol_delay]]])")
        p, c = t[0], t[1]
        w = t[2] if len(t) > 2 else 1.0
        d = t[3] if len(t) > 3 else 0
        pd = t[4] if len(t) > 4 else d
    for role, lab in (("parent", p), ("child", c)):
        _check_label(lab, f"{where}.{role}")
    if p == c:
        raise NetworkError(f"{where}: self-loop at node {p!r}")
    w = _check_weight(w, f"{where}.weight (link {p!r} → {c!r})")
    d = _check_delay(d, f"{where}.delay (link {p!r} → {c!r})")
    pd = _check_delay(pd, f"{where}.protocol_delay (link {p!r} → {c!r})")
    return (p, c, w, d, pd)


def _check_label(lab, what: str) -> None:
    """Node labels may be any hashable value except containers from a file (lists, tables) and bools."""
    if isinstance(lab, (bool, float)) or isinstance(lab, (list, dict, set)):
        raise NetworkError(f"{what}: node label must be an integer or a string; got {lab!r}")
    try:
        hash(lab)
    except TypeError:
        raise NetworkError(f"{what}: node label must be hashable (an integer or a string); got {lab!r}") from None


def _build(parsed: list[tuple], root, root_delay, nodes) -> Tree:
    root_delay = _check_delay(root_delay, "network.root_delay")
    if root is not None:
        _check_label(root, "network.root")
    parent_of: dict = {}
    link: dict = {}
    children: dict = {}
    all_nodes: dict = {}
    for n in nodes or ():
        all_nodes.setdefault(n, None)
    for p, c, w, d, pd in parsed:
        all_nodes.setdefault(p, None)
        all_nodes.setdefault(c, None)
        if c in parent_of:
            if parent_of[c] == p:
                raise NetworkError(f"network: link {p!r} → {c!r} is listed twice")
            raise NetworkError(f"network: node {c!r} has two parents ({parent_of[c]!r} and {p!r})")
        parent_of[c] = p
        link[c] = (w, d, pd)
        children.setdefault(p, []).append(c)
    if not all_nodes:
        if root is None:
            raise NetworkError("network: no agents (give root and edges)")
        all_nodes[root] = None
    roots = [n for n in all_nodes if n not in parent_of]
    if root is not None:
        if root not in all_nodes:
            raise NetworkError(f"network.root: node {root!r} is not in any link")
        if root in parent_of:
            raise NetworkError(f"network.root: node {root!r} has a parent ({parent_of[root]!r}); the root has none")
        others = [n for n in roots if n != root]
        if others:
            raise NetworkError(
                f"network: node(s) {others[:5]!r} have no parent and are unreachable from root {root!r} "
                "(two roots?)"
            )
    else:
        if len(roots) > 1:
            raise NetworkError(f"network: two or more roots {roots[:5]!r}; a spanning tree has exactly one")
        if not roots:
            cyc = next(iter(all_nodes))
            raise NetworkError(f"network: cycle through node {cyc!r}; no node is without a parent (no root)")
        root = roots[0]
    # breadth-first order from the root: parents before children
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
    index = {lab: i for i, lab in enumerate(order)}
    N = len(order)
    parent = np.empty(N, np.int64)
    weight = np.empty(N)
    delay = np.empty(N, np.int64)
    pdelay = np.empty(N, np.int64)
    parent[0], weight[0], delay[0], pdelay[0] = EXOSYSTEM, 1.0, root_delay, 0
    for i in range(1, N):
        lab = order[i]
        parent[i] = index[parent_of[lab]]
        weight[i], delay[i], pdelay[i] = link[lab]
    t = Tree(tuple(order), parent, weight, delay, pdelay)
    t._cache["index"] = index
    return t


# ---------------------------------------------------------------- generators
def _draw_delays(spec, size: int, rng: np.random.Generator, what: str) -> np.ndarray:
    """A constant delay, or integers drawn uniformly from [min, max] per link."""
    if isinstance(spec, (list, tuple, np.ndarray)):
        if len(spec) != 2:
            raise NetworkError(f"network.{what} must be an integer or [min, max]")
        lo = _check_delay(spec[0], f"network.{what}[0]")
        hi = _check_delay(spec[1], f"network.{what}[1]")
        if hi < lo:
            raise NetworkError(f"network.{what}: max {hi} < min {lo}")
        return rng.integers(lo, hi + 1, size=size, dtype=np.int64)
    return np.full(size, _check_delay(spec, f"network.{what}"), dtype=np.int64)


def _draw_weights(spec, size: int, rng: np.random.Generator) -> np.ndarray:
    if isinstance(spec, (list, tuple, np.ndarray)):
        if len(spec) != 2:
            raise NetworkError("network.weight must be a number or [min, max]")
        lo = _check_weight(spec[0], "network.weight[0]")
        hi = _check_weight(spec[1], "network.weight[1]")
        if hi < lo:
            raise NetworkError(f"network.weight: max {hi} < min {lo}")
        return rng.uniform(lo, hi, size=size)
    return np.full(size, _check_weight(spec, "network.weight"))


def _finish(parent: np.ndarray, delay, protocol_delay, root_delay, weight, seed) -> Tree:
    N = parent.size
    rng = np.random.default_rng(seed)
    d = np.zeros(N, np.int64)
    d[1:] = _draw_delays(delay, N - 1, rng, "delay")
    if protocol_delay is None:
        pd = d.copy()
    else:
        pd = np.zeros(N, np.int64)
        pd[1:] = _draw_delays(protocol_delay, N - 1, rng, "protocol_delay")
    w = np.ones(N)
    w[1:] = _draw_weights(weight, N - 1, rng)
    return Tree.from_parents(parent, w, d, pd, root_delay=root_delay)


def _check_n(n) -> int:
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
        raise NetworkError(f"network.agents must be a positive integer; got {n!r}")
    return int(n)


def random_tree(n: int, *, delay=0, protocol_delay=None, root_delay: int = 0, weight=1.0, seed=None) -> Tree:
    """Random recursive tree: agent i (i ≥ 2) picks its parent uniformly among agents 1..i−1.

    ``delay``/``protocol_delay``/``weight`` are constants or ``[min, max]`` drawn per link
    (``protocol_delay=None`` copies ``delay``); labels are 1..n; ``seed`` as in numpy.
    """
    n = _check_n(n)
    rng = np.random.default_rng(seed)
    parent = np.empty(n, np.int64)
    parent[0] = EXOSYSTEM
    if n > 1:
        parent[1:] = np.floor(rng.random(n - 1) * np.arange(1, n)).astype(np.int64)
    return _finish(parent, delay, protocol_delay, root_delay, weight, rng)


def path_tree(n: int, *, delay=0, protocol_delay=None, root_delay: int = 0, weight=1.0, seed=None) -> Tree:
    """The path 1 → 2 → … → n."""
    n = _check_n(n)
    parent = np.arange(-1, n - 1, dtype=np.int64)
    return _finish(parent, delay, protocol_delay, root_delay, weight, seed)


def star_tree(n: int, *, delay=0, protocol_delay=None, root_delay: int = 0, weight=1.0, seed=None) -> Tree:
    """Agent 1 is the parent of every other agent."""
    n = _check_n(n)
    parent = np.zeros(n, np.int64)
    parent[0] = EXOSYSTEM
    return _finish(parent, delay, protocol_delay, root_delay, weight, seed)


def kary_tree(n: int, branching: int = 2, *, delay=0, protocol_delay=None, root_delay: int = 0, weight=1.0,
              seed=None) -> Tree:
    """Complete k-ary tree in breadth-first order: parent of i is (i − 1) // k (0-based)."""
    n = _check_n(n)
    if isinstance(branching, bool) or not isinstance(branching, numbers.Integral) or branching < 1:
        raise NetworkError(f"network.branching must be a positive integer; got {branching!r}")
    parent = (np.arange(n, dtype=np.int64) - 1) // int(branching)
    parent[0] = EXOSYSTEM
    return _finish(parent, delay, protocol_delay, root_delay, weight, seed)


GENERATORS = {"random": random_tree, "path": path_tree, "star": star_tree, "kary": kary_tree}


def generate(generator: str, agents: int, **kw) -> Tree:
    """Dispatch to a generator by name (``random``, ``path``, ``star``, ``kary``)."""
    try:
        fn = GENERATORS[generator]
    except KeyError:
        raise NetworkError(f"network.generator: unknown generator {generator!r}; choose from {sorted(GENERATORS)}") \
            from None
    if generator != "kary":
        kw.pop("branching", None)
    return fn(agents, **kw)
