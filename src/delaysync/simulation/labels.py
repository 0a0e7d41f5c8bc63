"""Labels to internal positions: the agent of a label, and an agent's (model group, row).

Shared by the one-process run (:mod:`.run`) and the distributed one (:mod:`.distributed`), so that
neither imports the other.
"""

from __future__ import annotations

import numpy as np

from ..closedloop import Group
from ..errors import ModelError
from ..network import Tree

__all__ = ["find_label", "group_row"]


def find_label(tree: Tree, lab, what: str = "simulation.initial") -> int:
    i = tree.find(lab)
    if i is None:
        raise ModelError(f"{what}: node {lab!r} is not in the network")
    return i


def group_row(groups: list[Group], i: int) -> tuple[int, int]:
    """(group, row) of internal agent i; each ``g.index`` is sorted, so no per-agent map is built."""
    for gi, g in enumerate(groups):
        row = int(np.searchsorted(g.index, i))
        if row < g.index.size and g.index[row] == i:
            return gi, row
    raise ModelError(f"agent {i} belongs to no model group")  # unreachable: groups cover every agent
