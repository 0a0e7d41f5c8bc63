"""Directed spanning trees with per-link delays: storage and the arrays derived from it.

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

**Compact storage.** A tree of at least :data:`COMPACT_MIN_AGENTS` agents built by
:meth:`Tree.from_parents` (the generators) stores int32 parents, delays in the smallest unsigned
type that holds them (uint8 for delays ≤ 255) and, when every weight is the same, one weight
broadcast over all agents (no memory per agent): 6 bytes per agent instead of 32. Its derived
integer arrays (κ_ir, depths) are int32 when their largest possible value fits, computed by one
parent-first sweep instead of pointer doubling. Smaller trees keep int64/float64 arrays, so every
small run keeps its exact arrays; values are the same either way (integers, and a broadcast weight
reads as the array it replaces).
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .._display import html_table, one_line
from ..errors import NetworkError
from . import convert
from .convert import EXOSYSTEM, check_delay
from .paths import jsonable_label, path_sums
from .weights import coefficients, dbar

__all__ = ["Tree", "COMPACT_MIN_AGENTS", "is_constant", "path_sums"]

#: trees from :meth:`Tree.from_parents` with at least this many agents store compact arrays
COMPACT_MIN_AGENTS = 1 << 22


@dataclass(frozen=True, eq=False)
class Tree:
    """A directed spanning tree whose every link carries its own delays.

    Use the constructors :meth:`from_edges`, :meth:`from_networkx` or the generators
    (:func:`~delaysync.random_tree`, :func:`~delaysync.path_tree`, ...);
    they validate the input. Arrays are indexed in parent-before-child order.

    Parameters
    ----------
    labels, parent, weight, delay, protocol_delay
        The attributes below; the constructor does not validate them (use the class methods).

    Attributes
    ----------
    labels : tuple or range
        User labels, in internal (parent-first) order (generated trees: ``range(1, N + 1)``).
    parent : ndarray of int
        Internal index of each agent's parent; -1 for the root (its parent is the exosystem).
    weight, delay, protocol_delay : ndarray
        Weight a_ij, output delay κ_ij and protocol delay κ̂_ij of each agent's incoming link
        (for the root: weight 1, κ_1r, and an unused protocol delay of 0).

    See Also
    --------
    delaysync.random_tree, delaysync.path_tree, delaysync.star_tree, delaysync.kary_tree

    Examples
    --------
    The tree of the paper's Example 1, case I: 1 → 2 with κ = 3, κ̂ = 2, 1 → 3 with κ = κ̂ = 2,
    and the root hearing the exosystem with κ_1r = 2:

    >>> import delaysync as ds
    >>> edges = [(1, 2, 1.0, 3, 2), (1, 3, 1.0, 2)]  # (parent, child, a_ij, κ, κ̂)
    >>> tree = ds.Tree.from_edges(edges, root=1, root_delay=2)
    >>> tree.path_delays  # κ_ir
    array([2, 5, 4])
    >>> tree.coefficients  # c_i = 1 − d̄_ii of D̄, eq. (9)
    array([0.5       , 0.33333333, 0.33333333])
    >>> tree.edges()
    [(1, 2, 1.0, 3, 2), (1, 3, 1.0, 2, 2)]
    """

    labels: tuple
    parent: np.ndarray
    weight: np.ndarray
    delay: np.ndarray
    protocol_delay: np.ndarray

    def __post_init__(self):
        for name in ("parent", "weight", "delay", "protocol_delay"):
            arr = getattr(self, name)
            if arr.flags.writeable:  # a broadcast weight is read-only already
                arr.setflags(write=False)

    def _facts(self) -> list[tuple[str, object]]:
        s = self.summary()
        return [
            ("agents", s["agents"]),
            ("root", s["root"]),
            ("κ_1r (root delay)", s["root_delay"]),
            ("depth", s["depth"]),
            ("max path delay κ_ir", s["max_path_delay"]),
            ("max κ", s["max_delay"]),
            ("max κ̂", s["max_protocol_delay"]),
        ]

    def __repr__(self) -> str:
        s = self.summary()
        return one_line(
            "Tree",
            f"{s['agents']} agents",
            f"root {s['root']!r}",
            f"depth {s['depth']}",
            f"max path delay {s['max_path_delay']}",
            f"max κ {s['max_delay']}, max κ̂ {s['max_protocol_delay']}",
        )

    def _repr_html_(self) -> str:
        return html_table(f"Tree of {self.n_agents} agents", self._facts())

    # ------------------------------------------------------------------ basics
    @property
    def n_agents(self) -> int:
        """N, the number of agents."""
        return len(self.parent)

    def __len__(self) -> int:
        return self.n_agents

    @property
    def root(self) -> Hashable:
        """Label of the root, the agent that hears the exosystem."""
        return self.labels[0]

    @property
    def root_delay(self) -> int:
        """κ_1r, the delay of the exosystem → root channel."""
        return int(self.delay[0])

    # ------------------------------------------------------------ label lookup
    @cached_property
    def _positions(self) -> dict:
        return {lab: i for i, lab in enumerate(self.labels)}

    @cached_property
    def _positions_by_text(self) -> dict:
        return {str(lab): i for i, lab in enumerate(self.labels)}

    def _lookup(self, label, as_text: bool) -> int | None:
        """The one label lookup: exact label, then (``as_text``) the label as written in a file."""
        if isinstance(self.labels, range):  # generated trees: labels 1..N without a dict
            if isinstance(label, (int, np.integer)) and not isinstance(label, bool) and label in self.labels:
                return int(label) - self.labels.start
            if as_text and isinstance(label, str) and label.strip().lstrip("+-").isdigit():
                return self._lookup(int(label), False)
            return None
        try:
            i = self._positions.get(label)
        except TypeError:  # unhashable
            i = None
        if i is None and as_text:
            i = self._positions_by_text.get(str(label))
        return i

    def index(self, label) -> int:
        """Internal (parent-first) index of an agent, by its exact label.

        Parameters
        ----------
        label : hashable
            The agent's label as given to the constructor (generated trees: 1..N).

        Returns
        -------
        int
            Position of the agent in the tree's arrays (0 is the root).

        Raises
        ------
        NetworkError
            If ``label`` is not a node of the tree.

        See Also
        --------
        find : the same lookup that also accepts labels written as text, and never raises.
        """
        i = self._lookup(label, as_text=False)
        if i is None:
            raise NetworkError(f"node {label!r} is not in the network")
        return i

    def find(self, key) -> int | None:
        """Internal index of a label, also when it is written as text (``"3"`` for 3, as in a TOML key).

        Unlike :meth:`index` it never raises: callers name the field in their own error.

        Parameters
        ----------
        key : hashable
            A label, or its text (``str(label)``).

        Returns
        -------
        int or None
            The internal index, or None when no agent has that label.

        Examples
        --------
        >>> import delaysync as ds
        >>> tree = ds.path_tree(3)
        >>> tree.index(3), tree.find("3"), tree.find("x")
        (2, 2, None)
        """
        return self._lookup(key, as_text=True)

    # ------------------------------------------------------------ derived arrays
    @cached_property
    def coefficients(self) -> np.ndarray:
        """c_i = 1 − d̄_ii: 1/2 for the root, a/(2 + a) for a child with parent weight a (D̄ of eq. (9))."""
        return coefficients(self)

    def dbar(self) -> np.ndarray:
        """The dense N×N matrix D̄ = I − (2I + D_in)⁻¹ L̄ of eq. (9) (for small N: certificates, tests).

        Returns
        -------
        ndarray, shape (N, N)
            Row i holds d̄_ij in internal order; the diagonal is 1 − c_i.
        """
        return dbar(self)

    @cached_property
    def path_delays(self) -> np.ndarray:
        """κ_ir: κ_1r plus the output delays along the path from the root to agent i."""
        kir = path_sums(self.parent, self.delay, root_value=int(self.delay[0]))
        kir.setflags(write=False)
        return kir

    @cached_property
    def depths(self) -> np.ndarray:
        """Number of links from the root (root: 0)."""
        d = path_sums(self.parent, None, root_value=0)
        d.setflags(write=False)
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
        """Number of links on the longest root path (0 for a single agent)."""
        return int(self.depths.max()) if self.n_agents else 0

    def edges(self) -> list[tuple]:
        """(parent label, child label, weight, delay, protocol_delay) for every link."""
        return [
            (
                self.labels[self.parent[i]],
                self.labels[i],
                float(self.weight[i]),
                int(self.delay[i]),
                int(self.protocol_delay[i]),
            )
            for i in range(1, self.n_agents)
        ]

    def to_networkx(self, *, weight: str = "weight", delay: str = "delay", protocol_delay: str = "protocol_delay"):
        """The tree as a networkx DiGraph (labels kept, edges parent → child).

        Parameters
        ----------
        weight, delay, protocol_delay : str
            Edge attribute names under which a_ij, κ_ij and κ̂_ij are stored.

        Returns
        -------
        networkx.DiGraph
            With ``G.graph["root"]`` and ``G.graph["root_delay"]`` (κ_1r) set, so that
            :meth:`from_networkx` gives the tree back.
        """
        return convert.to_networkx(self, weight, delay, protocol_delay)

    def summary(self) -> dict:
        """The ``network`` entry of ``check --json``: N, root, κ_1r, depth, largest κ_ir, κ and κ̂.

        Returns
        -------
        dict
            Keys ``agents``, ``root``, ``root_delay``, ``depth``, ``max_path_delay``,
            ``max_delay``, ``max_protocol_delay``.
        """
        return {
            "agents": self.n_agents,
            "root": jsonable_label(self.root),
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

        Returns
        -------
        Tree
            The tree of the links, each agent under the label the links give it.

        Raises
        ------
        NetworkError
            For a cycle, a second root, an unreachable node, a node with two parents, a
            non-positive weight or a delay that is not an integer ≥ 0 (the message names it).
        """
        return cls(*convert.tree_arrays(convert.parse_edges(edges), root, root_delay, nodes))

    @classmethod
    def from_networkx(
        cls,
        G,
        root=None,
        *,
        weight: str = "weight",
        delay: str = "delay",
        protocol_delay: str = "protocol_delay",
        root_delay: int | None = None,
    ) -> Tree:
        """Build a tree from a networkx DiGraph whose edges point parent → child.

        Parameters
        ----------
        G : networkx.DiGraph
            The network; node labels are kept. It must be a directed spanning tree (use
            :func:`networkx.minimum_spanning_arborescence` to extract one from a denser graph).
        root : label, optional
            The root; default ``G.graph["root"]``, else the one node without a parent.
        weight, delay, protocol_delay : str
            Names of the edge attributes that hold a_ij (default 1.0), κ_ij (default 0) and
            κ̂_ij (default: the link's κ).
        root_delay : int, optional
            κ_1r; default ``G.graph["root_delay"]``, else 0.

        Returns
        -------
        Tree
            The tree of ``G``, its node labels kept.

        Raises
        ------
        NetworkError
            If ``G`` is not a directed spanning tree or an attribute is invalid.

        Examples
        --------
        >>> import networkx as nx
        >>> import delaysync as ds
        >>> G = nx.DiGraph()
        >>> G.add_edge("a", "b", delay=2)
        >>> G.add_edge("a", "c", delay=1, protocol_delay=3)
        >>> tree = ds.Tree.from_networkx(G, root_delay=1)
        >>> tree.labels, tree.path_delays
        (('a', 'b', 'c'), array([1, 3, 2]))
        """
        parsed = convert.networkx_edges(G, weight, delay, protocol_delay)
        root = G.graph.get("root") if root is None else root
        root_delay = G.graph.get("root_delay", 0) if root_delay is None else root_delay
        return cls(*convert.tree_arrays(parsed, root, root_delay, list(G.nodes)))

    @classmethod
    def from_parents(
        cls, parent, weight=None, delay=None, protocol_delay=None, root_delay: int = 0, labels: Sequence | None = None
    ) -> Tree:
        """Fast constructor from a parent array with parent[i] < i (parent[0] = -1); the generators use it.

        Parameters
        ----------
        parent : array_like of int, shape (N,)
            Internal index of each agent's parent, parents first: parent[0] = -1 (the exosystem)
            and 0 ≤ parent[i] < i.
        weight, delay, protocol_delay : array_like, shape (N,), optional
            a_ij, κ_ij and κ̂_ij of each agent's incoming link (entry 0 is ignored); defaults 1.0,
            0 and ``delay``.
        root_delay : int
            κ_1r.
        labels : sequence, optional
            Labels in the same order; default 1..N.

        Returns
        -------
        Tree

        Raises
        ------
        NetworkError
            If the parent array is not parent-first or a weight or delay is out of range.
        """
        N = np.shape(parent)[0] if np.ndim(parent) else 0
        if N == 0:
            raise NetworkError("network: a tree needs at least one agent")
        compact = N >= COMPACT_MIN_AGENTS
        parent = np.asarray(parent, dtype=np.int32 if compact and N < 2**31 else np.int64)
        _check_parents(parent)
        root_kappa = check_delay(root_delay, "network.root_delay")
        if compact:
            w = _compact_weight(weight, N)
            kappa = _compact_delay(delay, N, root_kappa, "delay")
            kappa_hat = kappa if protocol_delay is None else _compact_delay(protocol_delay, N, 0, "protocol_delay")
            if protocol_delay is None:
                kappa_hat = kappa.copy()
                kappa_hat[0] = 0
        else:
            w = np.ones(N) if weight is None else np.asarray(weight, dtype=float).copy()
            kappa = np.zeros(N, np.int64) if delay is None else np.asarray(delay, dtype=np.int64).copy()
            kappa_hat = kappa.copy() if protocol_delay is None else np.asarray(protocol_delay, dtype=np.int64).copy()
            if np.any(~np.isfinite(w)) or np.any(w <= 0):
                raise NetworkError("network: weights must be positive")
            if np.any(kappa < 0) or np.any(kappa_hat < 0):
                raise NetworkError("network: delays must be integers ≥ 0")
            w[0] = 1.0
            kappa[0] = root_kappa
            kappa_hat[0] = 0
        labs = range(1, N + 1) if labels is None else tuple(labels)
        return cls(labs, parent, w, kappa, kappa_hat)


_CHECK_CHUNK = 1 << 22  #: agents per slice of the vectorised checks (bounded temporaries)


def _check_parents(parent: np.ndarray) -> None:
    """parent[0] = -1 and 0 ≤ parent[i] < i, checked slice by slice (no N-sized temporaries)."""
    N = parent.size
    ok = parent[0] == EXOSYSTEM
    for lo in range(1, N, _CHECK_CHUNK):
        hi = min(N, lo + _CHECK_CHUNK)
        seg = parent[lo:hi]
        ok = ok and not (np.any(seg < 0) or np.any(seg >= np.arange(lo, hi)))
    if not ok:
        raise NetworkError("network: parent array must satisfy parent[0] = -1 and 0 ≤ parent[i] < i")


def is_constant(a: np.ndarray) -> bool:
    """Whether ``a`` is one value broadcast over its length (stride 0: no memory per element)."""
    return a.ndim == 1 and a.size > 1 and a.strides[0] == 0


def _compact_weight(weight, N: int) -> np.ndarray:
    """The weights of a compact tree: 1.0 broadcast over all agents when every link weight is 1."""
    if weight is None:
        return np.broadcast_to(np.float64(1.0), (N,))
    w = np.asarray(weight, dtype=float)
    ones = True
    for lo in range(1, N, _CHECK_CHUNK):
        seg = w[lo : lo + _CHECK_CHUNK]
        if np.any(~np.isfinite(seg)) or np.any(seg <= 0):
            raise NetworkError("network: weights must be positive")
        ones = ones and bool(np.all(seg == 1.0))
    if ones:
        return np.broadcast_to(np.float64(1.0), (N,))
    w = w.copy()
    w[0] = 1.0
    return w


def _compact_delay(delay, N: int, first: int, what: str) -> np.ndarray:
    """Delays in the smallest unsigned type that holds them, entry 0 set to ``first`` (the root's)."""
    if delay is None:
        out = np.zeros(N, _delay_dtype(first))
        out[0] = first
        return out
    d = np.asarray(delay)
    lo_all, hi_all = 0, first
    for lo in range(1, N, _CHECK_CHUNK):
        seg = d[lo : lo + _CHECK_CHUNK]
        lo_all, hi_all = min(lo_all, int(seg.min())), max(hi_all, int(seg.max()))
    if lo_all < 0:
        raise NetworkError(f"network: {what}s must be integers ≥ 0")
    out = np.empty(N, _delay_dtype(hi_all))
    for lo in range(0, N, _CHECK_CHUNK):
        out[lo : lo + _CHECK_CHUNK] = d[lo : lo + _CHECK_CHUNK]
    out[0] = first
    return out


def _delay_dtype(hi: int):
    for dt in (np.uint8, np.uint16, np.uint32):
        if hi <= np.iinfo(dt).max:
            return dt
    return np.int64
