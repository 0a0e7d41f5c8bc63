"""The communication network: directed spanning trees with per-link delays.

``tree`` holds the storage and derived arrays (:class:`Tree`), ``convert`` the parsing of edge
lists and networkx graphs, ``generators`` the random and regular trees. Imports only
``delaysync._validate`` and ``delaysync.errors``; ``weights`` holds c_i and D̄ of eq. (9).
"""

from .convert import EXOSYSTEM, MAX_DELAY, to_networkx
from .counter import CounterTree
from .generators import GENERATORS, generate, kary_tree, path_tree, random_counter_tree, random_tree, star_tree
from .tree import Tree

__all__ = [
    "Tree",
    "generate",
    "random_tree",
    "random_counter_tree",
    "CounterTree",
    "path_tree",
    "star_tree",
    "kary_tree",
    "GENERATORS",
    "EXOSYSTEM",
    "MAX_DELAY",
    "from_edges",
    "from_networkx",
    "to_networkx",
]

from_edges = Tree.from_edges
from_networkx = Tree.from_networkx
