"""A random recursive tree whose every subtree can be built alone: counter-based draws, preorder labels.

``generator = "random-counter"``. As an unlabelled rooted tree it has the law of
:func:`~.generators.random_tree` (where agent i picks its parent uniformly among 1..i−1), but it
is drawn top-down and labelled in preorder — so the labels carry structure (label v + 1 is always
v's first child) — and a worker of a cluster can build the subtree it runs from the seed without
the rest of the tree ever existing in one process (:mod:`delaysync.simulation.distributed_counter`).

The construction rests on the *splitting property* of random recursive trees: in an RRT of size
s, the subtree of the oldest child of the root has a size K uniform on 1..s−1, and conditioned on
K both that subtree and the rest (the root with its other children, size s − K) are again RRTs.
So the sizes of a node's children are drawn one after the other, K_1 from s, K_2 from s − K_1, …
until one agent (the node itself) is left; the children are labelled in preorder, child j at
``v + 1 + K_1 + … + K_{j−1}``, so the subtree of v is the label range v .. v + s_v − 1.

Every draw is a counter-based hash (splitmix64's finaliser) of (seed, stream, node, j): the j-th
child size of node v, κ_v, κ̂_v and a_v each depend on nothing but their own key, so any label
range that is a subtree is built with O(size) work from (v, s_v) alone. Labels are 1..N; the
internal index of label u is u − 1, as for every generated tree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import as_int
from ..errors import NetworkError
from .convert import EXOSYSTEM, MAX_AGENTS, check_delay, check_weight

__all__ = ["CounterTree", "Subtree"]

_U = np.uint64
_GOLD = 0x9E3779B97F4A7C15
_MIX1 = 0xBF58476D1CE4E5B9
_MIX2 = 0x94D049BB133111EB
#: the streams of the draws: one key per (stream, node); child sizes add the child's counter j
CHILD, DELAY, PROTOCOL_DELAY, WEIGHT = 1, 2, 3, 4


def _mix(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser, elementwise on uint64 (wrapping products are the point)."""
    z = (z ^ (z >> _U(30))) * _U(_MIX1)
    z = (z ^ (z >> _U(27))) * _U(_MIX2)
    return z ^ (z >> _U(31))


def _uniform(seed: int, stream: int, node: np.ndarray, j: np.ndarray | int = 0) -> np.ndarray:
    """U[0, 1) with 53 random bits for (seed, stream, node, j): the same number wherever it is drawn."""
    node = np.asarray(node, dtype=np.uint64)
    with np.errstate(over="ignore"):
        base = _U((int(seed) * _GOLD + stream) % 2**64)
        h = _mix(_mix(base ^ _mix((node + _U(1)) * _U(_GOLD))) + (np.asarray(j, dtype=np.uint64) + _U(1)) * _U(_GOLD))
    return (h >> _U(11)).astype(np.float64) * 2.0**-53


def _draw(seed: int, stream: int, nodes: np.ndarray, contiguous: bool) -> np.ndarray:
    """:func:`_uniform` with j = 0; for a range of nodes by one numba loop where numba is there (same numbers)."""
    kern = _shape_kernel() if contiguous and nodes.size else None
    if kern is None:
        return _uniform(seed, stream, nodes)
    out = np.empty(nodes.size)
    _SHAPE[1](_U((int(seed) * _GOLD + stream) % 2**64), int(nodes[0]), out)
    return out


def _below(u: np.ndarray, m: np.ndarray) -> np.ndarray:
    """⌊u·m⌋ clamped to m − 1: an integer uniform on 0..m−1 (m ≥ 1); the clamp covers u·m rounding up to m."""
    m = np.asarray(m, dtype=np.int64)
    return np.minimum((u * m).astype(np.int64), m - 1)


def _range(spec, what: str) -> tuple[int, int]:
    """(min, max) of a delay spec: an integer or [min, max]."""
    if isinstance(spec, (list, tuple, np.ndarray)):
        if len(spec) != 2:
            raise NetworkError(f"network.{what} must be an integer or [min, max]")
        lo, hi = check_delay(spec[0], f"network.{what}[0]"), check_delay(spec[1], f"network.{what}[1]")
        if hi < lo:
            raise NetworkError(f"network.{what}: max {hi} < min {lo}")
        return lo, hi
    d = check_delay(spec, f"network.{what}")
    return d, d


def _weight_range(spec) -> tuple[float, float]:
    if isinstance(spec, (list, tuple, np.ndarray)):
        if len(spec) != 2:
            raise NetworkError("network.weight must be a number or [min, max]")
        lo, hi = check_weight(spec[0], "network.weight[0]"), check_weight(spec[1], "network.weight[1]")
        if hi < lo:
            raise NetworkError(f"network.weight: max {hi} < min {lo}")
        return lo, hi
    w = check_weight(spec, "network.weight")
    return w, w


@dataclass(frozen=True)
class Subtree:
    """The arrays of the label range ``start .. start + size − 1`` (one subtree, preorder).

    ``parent`` holds internal indices (global), ``parent[0]`` the subtree root's parent (−1 for
    the whole tree's root); ``delay``/``protocol_delay``/``weight`` are each agent's incoming link
    (κ_1r, 0 and 1.0 for the root of the whole tree); ``depth`` the links from ``start`` down.
    """

    start: int
    parent: np.ndarray
    delay: np.ndarray
    protocol_delay: np.ndarray
    weight: np.ndarray | None  #: None: every link has the one weight of the tree
    depth: np.ndarray


@dataclass(frozen=True)
class CounterTree:
    """The recipe of a ``"random-counter"`` tree: N, the link ranges and the seed; nothing per agent.

    Parameters
    ----------
    n : int
        Number of agents N ≥ 1 (labels 1..N in preorder: a subtree is a label range).
    delay, protocol_delay : (min, max)
        Ranges of κ and κ̂ (drawn uniformly per link); ``protocol_delay`` None copies κ.
    root_delay : int
        κ_1r.
    weight : (min, max)
        Range of a_ij (one value: every link has it, stored once).
    seed : int
        Seed of every draw.

    Examples
    --------
    >>> from delaysync.network.counter import CounterTree
    >>> rec = CounterTree.make(1000, delay=[1, 10], seed=1)
    >>> tree = rec.build()
    >>> tree.n_agents, tree.max_delay <= 10
    (1000, True)
    >>> v, s = rec.children(0, 1000)[0]     # the root's first child and its subtree's size
    >>> sub = rec.subtree(v, s, parent_of_v=0)  # built alone: the same arrays as the whole tree's
    >>> bool((sub.parent == tree.parent[v : v + s]).all())
    True
    """

    n: int
    delay: tuple[int, int]
    protocol_delay: tuple[int, int] | None
    root_delay: int
    weight: tuple[float, float]
    seed: int

    @classmethod
    def make(cls, n, *, delay=0, protocol_delay=None, root_delay: int = 0, weight=1.0, seed=None) -> CounterTree:
        """Check the generator's arguments (as :func:`~.generators.random_tree` names them) into a recipe."""
        n = as_int(n, "network.agents", low=1, high=MAX_AGENTS, error=NetworkError)
        if seed is None:  # fresh entropy, as numpy's default_rng(None); the recipe then holds the seed drawn
            seed = int(np.random.default_rng().integers(2**63))
        seed = as_int(seed, "seed", low=0, error=NetworkError)
        pd = None if protocol_delay is None else _range(protocol_delay, "protocol_delay")
        rd = check_delay(root_delay, "network.root_delay")
        return cls(n, _range(delay, "delay"), pd, rd, _weight_range(weight), seed)

    # ------------------------------------------------------------------ labels (1..N, as a generated Tree's)
    @property
    def n_agents(self) -> int:
        return self.n

    @property
    def labels(self) -> range:
        return range(1, self.n + 1)

    def find(self, key) -> int | None:
        """As :meth:`Tree.find`: the internal index of a label or of its text (``"3"``), else None."""
        if isinstance(key, str) and key.isdigit() and str(int(key)) == key:
            key = int(key)
        ok = isinstance(key, (int, np.integer)) and not isinstance(key, bool) and 1 <= key <= self.n
        return int(key) - 1 if ok else None

    def dealt_models(self, M: int) -> np.ndarray:
        """The model of every agent (internal order) when M label-less models are dealt in turn: i mod M.

        What a scenario's loader deals on labels 1..N (:func:`delaysync.io.scenario.assign_models`),
        without the tree: a cluster run uses the rule, a one-process run this array.
        """
        return np.arange(self.n, dtype=np.int64) % M

    # ------------------------------------------------------------------ draws
    def _sizes(self, v: np.ndarray, s: np.ndarray, j: np.ndarray) -> np.ndarray:
        """The j-th child's subtree size of nodes ``v`` that have ``s`` ≥ 2 agents not yet given away."""
        return 1 + _below(_uniform(self.seed, CHILD, v, j), s - 1)

    def _delays(self, labels: np.ndarray, spec: tuple[int, int], stream: int, contiguous: bool = False):
        lo, hi = spec
        if lo == hi:
            return np.full(labels.size, lo, np.int64)
        return lo + _below(_draw(self.seed, stream, labels, contiguous), hi - lo + 1)

    @property
    def max_delay(self) -> int:
        """The largest κ any link (or the root channel) can have."""
        return max(self.delay[1], self.root_delay) if self.n > 1 else self.root_delay

    @property
    def max_protocol_delay(self) -> int:
        return (self.protocol_delay or self.delay)[1] if self.n > 1 else 0

    @property
    def constant_weight(self) -> float | None:
        lo, hi = self.weight
        return lo if lo == hi else None

    def children(self, v: int, s: int) -> list[tuple[int, int]]:
        """(child, subtree size) of node ``v`` (internal index) whose subtree has ``s`` agents, in label order."""
        out, c, r, j = [], v + 1, s, 0
        while r > 1:
            k = int(self._sizes(np.array([v]), np.array([r]), np.array([j]))[0])
            out.append((c, k))
            c, r, j = c + k, r - k, j + 1
        return out

    def subtree(self, v: int, s: int, parent_of_v: int = EXOSYSTEM) -> Subtree:
        """The arrays of the subtree of ``v`` (its ``s`` agents, labels v+1 .. v+s), built alone.

        ``parent_of_v`` is what ``parent[0]`` holds (the caller knows v's parent; −1 for the root).
        """
        par, depth = self._shape(v, s, parent_of_v, np.int64, True)
        kappa, kappa_hat, w = self._links_range(v, s)
        return Subtree(v, par, kappa, kappa_hat, w, depth)

    def _shape(self, v: int, s: int, parent_of_v: int, dtype, with_depth: bool):
        """(parent, depth) of the subtree of ``v``: one sequential numba sweep, else numpy level by level.

        Sweep: in label order every node's subtree size is known when it is reached (its parent came
        first), and its children's sizes are drawn one after the other. Levels: every node of a level
        draws its j-th child's size together (one vector draw per child rank): O(s) vector work over
        O(depth × most children) rounds. The draws are the same numbers either way.
        """
        par = np.empty(s, dtype)
        par[0] = parent_of_v
        depth = np.zeros(s if with_depth else 0, np.int32)
        kern = _shape_kernel()
        if kern is not None:
            size = np.empty(s, np.int32 if s < 2**31 else np.int64)
            kern(_U((self.seed * _GOLD + CHILD) % 2**64), v, s, par, size, depth)
            return par, depth
        depth = np.zeros(s, np.int32)
        size = np.empty(s, np.int64)
        size[0] = s
        front = np.array([0], np.int64) if s > 1 else np.zeros(0, np.int64)
        while front.size:
            nxt = []
            node, rem, pos = front, size[front], front + 1
            j = np.zeros(front.size, np.int64)
            while node.size:
                k = self._sizes(node + v, rem, j)
                par[pos] = node + v
                size[pos] = k
                depth[pos] = depth[node] + 1
                nxt.append(pos[k > 1])
                rem, pos, j = rem - k, pos + k, j + 1
                live = rem > 1
                node, rem, pos, j = node[live], rem[live], pos[live], j[live]
            front = np.concatenate(nxt) if nxt else np.zeros(0, np.int64)
        return par, (depth if with_depth else np.zeros(0, np.int32))

    def _links_range(self, v: int, s: int, compact: bool = False):
        """(κ, κ̂, a or None) of agents v..v+s−1, drawn slice by slice into their final arrays."""
        dt = np.int64
        if compact:
            hi = max(self.max_delay, self.max_protocol_delay)
            dt = next((t for t in (np.uint8, np.uint16, np.uint32) if hi <= np.iinfo(t).max), np.int64)
        kappa = np.empty(s, dt)
        kappa_hat = None if self.protocol_delay is None and compact else np.empty(s, dt)
        w = None if self.constant_weight is not None else np.empty(s)
        for lo in range(0, s, _SLICE):
            hi = min(s, lo + _SLICE)
            k, kh, ww = self.links_of(np.arange(v + lo, v + hi, dtype=np.int64), contiguous=True)
            kappa[lo:hi] = k
            if kappa_hat is not None:
                kappa_hat[lo:hi] = kh
            if w is not None:
                w[lo:hi] = ww
        return kappa, kappa_hat, w

    def links_of(self, nodes: np.ndarray, contiguous: bool = False):
        """(κ, κ̂, a) of the links into ``nodes`` (internal indices; the root's: κ_1r, 0, 1.0); a None when constant.

        ``contiguous``: ``nodes`` is a range v, v+1, … (the draws then run in one numba loop).
        """
        nodes = np.asarray(nodes, dtype=np.int64)
        kappa = self._delays(nodes, self.delay, DELAY, contiguous)
        kappa_hat = (
            kappa.copy()
            if self.protocol_delay is None
            else self._delays(nodes, self.protocol_delay, PROTOCOL_DELAY, contiguous)
        )
        w = None
        if self.constant_weight is None:
            lo, hi = self.weight
            w = lo + _draw(self.seed, WEIGHT, nodes, contiguous) * (hi - lo)
        root = nodes == 0  # the whole tree's root: the exosystem channel
        if root.any():
            kappa[root], kappa_hat[root] = self.root_delay, 0
            if w is not None:
                w[root] = 1.0
        return kappa, kappa_hat, w

    def build(self):
        """The whole tree (a :class:`~.tree.Tree`, compact for large N) — for a run in one process."""
        from .tree import COMPACT_MIN_AGENTS, Tree

        compact = COMPACT_MIN_AGENTS <= self.n < 2**31
        par, _ = self._shape(0, self.n, EXOSYSTEM, np.int32 if compact else np.int64, False)
        kappa, kappa_hat, w = self._links_range(0, self.n, compact)
        if w is None and self.constant_weight != 1.0:
            w = np.full(self.n, self.constant_weight)
        if self.protocol_delay is None:
            kappa_hat = None  # from_parents copies κ
        return Tree.from_parents(par, w, kappa, kappa_hat, root_delay=self.root_delay)


_SLICE = 1 << 22  #: agents per slice of the link draws (bounded temporaries)
_SHAPE: list = []


def _shape_kernel():
    """The numba sweep of :meth:`CounterTree._shape` (compiled at its first call), or None without numba."""
    from .paths import _numba

    numba = _numba()
    if numba is None:
        return None
    if not _SHAPE:
        G, M1, M2 = _U(_GOLD), _U(_MIX1), _U(_MIX2)

        @numba.njit(cache=True, nogil=True, inline="always")
        def mix(z):
            z = (z ^ (z >> _U(30))) * M1
            z = (z ^ (z >> _U(27))) * M2
            return z ^ (z >> _U(31))

        @numba.njit(cache=True, nogil=True)
        def shape(base, v, s, par, size, depth):
            size[0] = s
            keep_depth = depth.size > 0
            for u in range(s):
                r = np.int64(size[u])
                if r < 2:
                    continue
                a = mix(base ^ mix((_U(u + v) + _U(1)) * G))
                c, j = u + 1, 0
                while r > 1:
                    h = mix(a + (_U(j) + _U(1)) * G)
                    m = r - 1
                    k = np.int64(float(h >> _U(11)) * 2.0**-53 * float(m))
                    k = min(k, m - 1) + 1
                    par[c] = u + v
                    size[c] = k
                    if keep_depth:
                        depth[c] = depth[u] + 1
                    c, r, j = c + k, r - k, j + 1

        @numba.njit(cache=True, nogil=True)
        def uniforms(base, v, out):
            one = (_U(0) + _U(1)) * G  # j = 0
            for i in range(out.size):
                h = mix(mix(base ^ mix((_U(v + i) + _U(1)) * G)) + one)
                out[i] = float(h >> _U(11)) * 2.0**-53

        _SHAPE.extend([shape, uniforms])
    return _SHAPE[0]
