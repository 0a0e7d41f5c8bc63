"""Random and regular tree generators (labels 1..N), networkx-style: ``seed=`` as in numpy.

``delay``, ``protocol_delay`` and ``weight`` are constants or ``[min, max]`` ranges drawn per
link; ``protocol_delay=None`` copies each link's ``delay``.
"""

from __future__ import annotations

import numpy as np

from .._docstrings import shared_sections
from .._validate import as_int
from ..errors import NetworkError
from .convert import EXOSYSTEM, MAX_AGENTS, check_delay, check_weight
from .tree import COMPACT_MIN_AGENTS, Tree

_SLICE = 1 << 22  #: agents per slice of a large tree's parent draws

__all__ = ["random_tree", "random_counter_tree", "path_tree", "star_tree", "kary_tree", "generate", "GENERATORS"]


def _draw_delays(spec, size: int, rng: np.random.Generator, what: str) -> np.ndarray:
    """A constant delay, or integers drawn uniformly from [min, max] per link."""
    if isinstance(spec, (list, tuple, np.ndarray)):
        if len(spec) != 2:
            raise NetworkError(f"network.{what} must be an integer or [min, max]")
        lo = check_delay(spec[0], f"network.{what}[0]")
        hi = check_delay(spec[1], f"network.{what}[1]")
        if hi < lo:
            raise NetworkError(f"network.{what}: max {hi} < min {lo}")
        return rng.integers(lo, hi + 1, size=size, dtype=np.int64)
    return np.full(size, check_delay(spec, f"network.{what}"), dtype=np.int64)


def _draw_weights(spec, size: int, rng: np.random.Generator) -> np.ndarray:
    if isinstance(spec, (list, tuple, np.ndarray)):
        if len(spec) != 2:
            raise NetworkError("network.weight must be a number or [min, max]")
        lo = check_weight(spec[0], "network.weight[0]")
        hi = check_weight(spec[1], "network.weight[1]")
        if hi < lo:
            raise NetworkError(f"network.weight: max {hi} < min {lo}")
        return rng.uniform(lo, hi, size=size)
    return np.full(size, check_weight(spec, "network.weight"))


def _rng(seed) -> np.random.Generator:
    """numpy's generator for ``seed`` (None, an integer ≥ 0, a SeedSequence, a Generator); else an error."""
    if seed is None or isinstance(seed, (np.random.Generator, np.random.SeedSequence)):
        return np.random.default_rng(seed)
    return np.random.default_rng(as_int(seed, "seed", low=0, error=NetworkError))


def _finish(parent: np.ndarray, delay, protocol_delay, root_delay, weight, seed) -> Tree:
    """Draw κ, then κ̂ (unless copied), then the weights, in that order from one stream."""
    N = parent.size
    rng = _rng(seed)
    if N >= COMPACT_MIN_AGENTS:
        return _finish_compact(parent, delay, protocol_delay, root_delay, weight, rng)
    kappa = np.zeros(N, np.int64)
    kappa[1:] = _draw_delays(delay, N - 1, rng, "delay")
    if protocol_delay is None:
        kappa_hat = kappa.copy()
    else:
        kappa_hat = np.zeros(N, np.int64)
        kappa_hat[1:] = _draw_delays(protocol_delay, N - 1, rng, "protocol_delay")
    w = np.ones(N)
    w[1:] = _draw_weights(weight, N - 1, rng)
    return Tree.from_parents(parent, w, kappa, kappa_hat, root_delay=root_delay)


def _finish_compact(parent, delay, protocol_delay, root_delay, weight, rng) -> Tree:
    """:func:`_finish` for a large tree: the same draws, each stored compact before the next is made.

    Every draw is one call of the same size as in :func:`_finish` (numpy's bounded integers buffer
    32-bit halves inside a call, so splitting a call would change the stream); each int64 draw is
    narrowed to the tree's compact type at once, so at most one N-sized int64 array exists.
    """
    N = parent.size
    root_kappa = check_delay(root_delay, "network.root_delay")
    kappa = _compact(_draw_delays(delay, N - 1, rng, "delay"), root_kappa)
    if protocol_delay is None:
        kappa_hat = kappa.copy()
        kappa_hat[0] = 0
    else:
        kappa_hat = _compact(_draw_delays(protocol_delay, N - 1, rng, "protocol_delay"), 0)
    if isinstance(weight, (list, tuple, np.ndarray)) or check_weight(weight, "network.weight") != 1.0:
        w = np.ones(N)
        w[1:] = _draw_weights(weight, N - 1, rng)
    else:
        w = None  # unit weights: implicit (one broadcast value)
    return Tree.from_parents(parent, w, kappa, kappa_hat, root_delay=root_delay)


def _compact(draws: np.ndarray, first: int) -> np.ndarray:
    """[first, *draws] in the smallest unsigned type that holds them (the draws are checked ≥ 0)."""
    hi = max(int(draws.max(initial=0)), first)
    dt = next((t for t in (np.uint8, np.uint16, np.uint32) if hi <= np.iinfo(t).max), np.int64)
    out = np.empty(draws.size + 1, dt)
    out[0] = first
    out[1:] = draws
    return out


def _check_n(n) -> int:
    return as_int(n, "network.agents", low=1, high=MAX_AGENTS, error=NetworkError)


#: What the generators' docstrings say alike: a ``{SECTIONS}`` line stands for the Parameters (n and
#: the links), Returns and Raises sections; ``kary_tree`` (one more parameter) uses the two parts.
_SHARED_DOC = shared_sections(
    {
        "SECTIONS": """Parameters
----------
n : int
    Number of agents N ≥ 1.
{LINK_PARAMETERS}

{RETURNS_RAISES}""",
        "LINK_PARAMETERS": """delay : int or [min, max]
    Output-channel delay κ_ij of every link: a constant, or integers drawn uniformly per link.
protocol_delay : int or [min, max], optional
    Protocol-channel delay κ̂_ij, the same way; None copies each link's κ.
root_delay : int
    κ_1r, the delay of the exosystem → root channel.
weight : float or [min, max]
    Link weight a_ij > 0: a constant, or drawn uniformly per link.
seed : None, int or numpy.random.Generator
    Seed of the draws, as for :func:`numpy.random.default_rng`.""",
        "RETURNS_RAISES": """Returns
-------
Tree
    Labels 1..n, agent 1 the root.

Raises
------
NetworkError
    If n < 1, a delay is not an integer ≥ 0, a weight is not positive, or a range is
    not ``[min, max]`` with min ≤ max.""",
    }
)


@_SHARED_DOC
def random_tree(n: int, *, delay=0, protocol_delay=None, root_delay: int = 0, weight=1.0, seed=None) -> Tree:
    """Random recursive tree: agent i (i ≥ 2) picks its parent uniformly among agents 1..i−1.

    Its depth grows logarithmically with n (about e·ln n for large n).

    {SECTIONS}

    Examples
    --------
    >>> import delaysync as ds
    >>> tree = ds.random_tree(1000, delay=[1, 10], seed=1)
    >>> tree.n_agents, tree.depth, tree.max_delay
    (1000, 14, 10)
    """
    n = _check_n(n)
    rng = _rng(seed)
    if n < COMPACT_MIN_AGENTS:
        parent = np.empty(n, np.int64)
        parent[0] = EXOSYSTEM
        if n > 1:
            parent[1:] = np.floor(rng.random(n - 1) * np.arange(1, n)).astype(np.int64)
    else:  # the same uniform draws, slice by slice (each is one double of the stream), into int32
        parent = np.empty(n, np.int32 if n < 2**31 else np.int64)
        parent[0] = EXOSYSTEM
        for lo in range(1, n, _SLICE):
            hi = min(n, lo + _SLICE)
            parent[lo:hi] = np.floor(rng.random(hi - lo) * np.arange(lo, hi))
    return _finish(parent, delay, protocol_delay, root_delay, weight, rng)


@_SHARED_DOC
def path_tree(n: int, *, delay=0, protocol_delay=None, root_delay: int = 0, weight=1.0, seed=None) -> Tree:
    """The path 1 → 2 → … → n (depth n − 1, the deepest tree of n agents).

    {SECTIONS}

    Examples
    --------
    >>> import delaysync as ds
    >>> ds.path_tree(4, delay=2, protocol_delay=1, root_delay=3).path_delays  # κ_ir
    array([3, 5, 7, 9])
    """
    n = _check_n(n)
    parent = np.arange(-1, n - 1, dtype=np.int32 if COMPACT_MIN_AGENTS <= n < 2**31 else np.int64)
    return _finish(parent, delay, protocol_delay, root_delay, weight, seed)


@_SHARED_DOC
def star_tree(n: int, *, delay=0, protocol_delay=None, root_delay: int = 0, weight=1.0, seed=None) -> Tree:
    """The star: agent 1 is the parent of every other agent (depth 1).

    {SECTIONS}

    Examples
    --------
    >>> import delaysync as ds
    >>> ds.star_tree(4, delay=2).path_delays  # κ_ir: the root hears the exosystem without delay
    array([0, 2, 2, 2])
    """
    n = _check_n(n)
    parent = np.zeros(n, np.int32 if COMPACT_MIN_AGENTS <= n < 2**31 else np.int64)
    parent[0] = EXOSYSTEM
    return _finish(parent, delay, protocol_delay, root_delay, weight, seed)


@_SHARED_DOC
def kary_tree(
    n: int, branching: int = 2, *, delay=0, protocol_delay=None, root_delay: int = 0, weight=1.0, seed=None
) -> Tree:
    """Complete k-ary tree in breadth-first order: the parent of i is (i − 1) // k (0-based).

    Parameters
    ----------
    n : int
        Number of agents N ≥ 1.
    branching : int
        k ≥ 1, the number of children of every inner agent (k = 1 is the path).
    {LINK_PARAMETERS}

    {RETURNS_RAISES}

    Examples
    --------
    >>> import delaysync as ds
    >>> ds.kary_tree(7, branching=2).depths
    array([0, 1, 1, 2, 2, 2, 2])
    """
    n = _check_n(n)
    branching = as_int(branching, "network.branching", low=1, error=NetworkError)
    parent = (np.arange(n, dtype=np.int32 if COMPACT_MIN_AGENTS <= n < 2**31 else np.int64) - 1) // branching
    parent[0] = EXOSYSTEM
    return _finish(parent, delay, protocol_delay, root_delay, weight, seed)


@_SHARED_DOC
def random_counter_tree(n: int, *, delay=0, protocol_delay=None, root_delay: int = 0, weight=1.0, seed=None) -> Tree:
    """Random recursive tree drawn top-down from counter-based draws, labels 1..n in preorder.

    As an unlabelled tree, the law of :func:`random_tree` (its depth grows like e·ln n); the labels
    are preorder (label v + 1 is v's first child), and any subtree can be built alone from the
    seed (:class:`~delaysync.network.counter.CounterTree`): the generator for one run over a Dask
    cluster, where no process ever holds the whole tree. The same seed gives a different tree than
    :func:`random_tree` (other draws, other labels).

    {SECTIONS}

    Examples
    --------
    >>> import delaysync as ds
    >>> tree = ds.random_counter_tree(1000, delay=[1, 10], seed=1)
    >>> tree.n_agents, bool(tree.parent[1] == 0)  # preorder: agent 2 is a child of the root
    (1000, True)
    """
    from .counter import CounterTree

    kw = dict(delay=delay, protocol_delay=protocol_delay, root_delay=root_delay, weight=weight, seed=seed)
    return CounterTree.make(n, **kw).build()


GENERATORS = {
    "random": random_tree,
    "random-counter": random_counter_tree,
    "path": path_tree,
    "star": star_tree,
    "kary": kary_tree,
}


def generate(generator: str, agents: int, **kw) -> Tree:
    """A generated tree by the generator's name, as the ``[network]`` table of a scenario writes it.

    Parameters
    ----------
    generator : {"random", "path", "star", "kary"}
        Which of :func:`random_tree`, :func:`path_tree`, :func:`star_tree`, :func:`kary_tree`.
    agents : int
        Number of agents N.
    **kw
        The generator's keyword arguments (``branching`` is dropped for all but ``kary``).

    Returns
    -------
    Tree
        What the named generator returns for ``agents`` and ``kw``.

    Raises
    ------
    NetworkError
        For an unknown generator name, or whatever the generator refuses.

    Examples
    --------
    >>> import delaysync as ds
    >>> tree = ds.generate("kary", 7, branching=2)  # as [network] generator = "kary" writes it
    >>> tree.n_agents, tree.depth
    (7, 2)
    """
    try:
        fn = GENERATORS[generator]
    except (KeyError, TypeError):
        raise NetworkError(
            f"network.generator: unknown generator {generator!r}; choose from {sorted(GENERATORS)}"
        ) from None
    if generator != "kary":
        kw.pop("branching", None)
    return fn(agents, **kw)
