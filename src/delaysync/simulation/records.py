"""Whose trajectories a run keeps: ``record="auto"``, ``"all"``, labels, and the readable subset.

``simulate(record=...)`` and the CLI's ``--plot``/``--out`` choose here; nothing here grows with N × T
(the auto rule caps the recorded values at :data:`AUTO_RECORD_FLOATS`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..network import Tree
from .labels import find_label

__all__ = [
    "DEFAULT_RECORD_LIMIT",
    "AUTO_RECORD_AGENTS",
    "AUTO_RECORD_FLOATS",
    "default_record",
    "readable_subset",
    "record_indices",
]

DEFAULT_RECORD_LIMIT = 50  #: "all" trajectories are recorded by default only up to this many agents
AUTO_RECORD_AGENTS = 12  #: ``record="auto"`` on a larger network: this many agents (:func:`readable_subset`)
AUTO_RECORD_FLOATS = 4_000_000  #: ``record="auto"`` keeps at most this many recorded state values (32 MB)


def record_indices(tree: Tree, record, steps: int, n: int, resume: bool) -> np.ndarray:
    """Internal indices of the agents whose trajectories are recorded (``record`` of :func:`~.run.simulate`)."""
    if isinstance(record, str) and record == "auto":
        return _auto_record(tree, steps, n, resume)
    if record == "all":
        return np.arange(tree.n_agents)
    if record is None:
        return np.zeros(0, np.int64)
    return np.array([find_label(tree, lab, "record") for lab in record], dtype=np.int64)


def default_record(tree: Tree, limit: int = DEFAULT_RECORD_LIMIT) -> Sequence | str:
    """ "all" for small networks, else the root and a handful of the deepest agents."""
    if tree.n_agents <= limit:
        return "all"
    deepest = np.argsort(tree.path_delays)[-(limit - 1) :]
    return [tree.labels[0]] + [tree.labels[i] for i in deepest if i != 0]


def readable_subset(path_delays: np.ndarray, count: int = AUTO_RECORD_AGENTS) -> np.ndarray:
    """Internal indices of a few agents worth drawing: the root, the deepest, and some in between.

    Half of ``count`` are the agents with the largest path delay κ_ir (the last to synchronize),
    the rest spread evenly over the others ranked by κ_ir, the root (index 0) first.

    Parameters
    ----------
    path_delays : ndarray (N,)
        κ_ir of every agent, internal order.
    count : int
        How many to pick (all of them when N ≤ count).

    Returns
    -------
    ndarray of int
        Sorted internal indices.
    """
    N = len(path_delays)
    if N <= count:
        return np.arange(N)
    order = np.argsort(path_delays, kind="stable")
    deep = order[-(count // 2) :]
    rest = order[: -(count // 2)]
    spread = rest[np.linspace(0, rest.size - 1, count - deep.size).round().astype(int)]
    return np.unique(np.concatenate([[0], spread, deep]))[:count]


def _auto_record(tree: Tree, steps: int, n: int, resume: bool) -> np.ndarray:
    """``record="auto"``: every agent up to :data:`DEFAULT_RECORD_LIMIT`, else :func:`readable_subset`,
    as many as :data:`AUTO_RECORD_FLOATS` allows over T + 1 steps (none when continuing a run)."""
    if resume:
        return np.zeros(0, np.int64)
    fit = AUTO_RECORD_FLOATS // max(1, (steps + 1) * max(n, 1))
    idx = np.arange(tree.n_agents) if tree.n_agents <= DEFAULT_RECORD_LIMIT else readable_subset(tree.path_delays)
    return idx[: min(idx.size, fit)].astype(np.int64)
