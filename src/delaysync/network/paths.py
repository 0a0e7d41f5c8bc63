"""Sums along root paths, and labels as JSON values: the tree computations other layers share.

κ_ir (path delays), depths and the information horizons H_i are all sums of one per-link value
over each agent's path to the root. They are computed here once, by pointer doubling, so that a
tree of 10⁸ agents needs O(log depth) vector operations and no Python loop over agents.
"""

from __future__ import annotations

import numpy as np

__all__ = ["path_sums", "jsonable_label"]


def path_sums(parent: np.ndarray, value: np.ndarray) -> np.ndarray:
    """Σ ``value`` over each agent's root path (the agent itself and the root included).

    Parameters
    ----------
    parent : array_like of int, shape (N,)
        Internal parent indices, parent-first order (entry 0 is the root; its entry is ignored).
    value : array_like of int, shape (N,)
        The per-link value of the link into each agent (entry 0: the exosystem → root link).

    Returns
    -------
    ndarray of int64, shape (N,)
        For agent i with root path r = i_0, i_1, …, i_d = i: Σ_m value[i_m].

    Notes
    -----
    After round r, ``total[i]`` covers the 2^r nearest ancestors-or-self of i below the root and
    ``hop[i]`` is the next one not yet added (−1: none left); the root's value is added once at
    the end. O(N log depth) work.

    Examples
    --------
    >>> from delaysync.network.paths import path_sums
    >>> path_sums([-1, 0, 1, 1], [5, 1, 2, 3]).tolist()
    [5, 6, 8, 9]
    """
    total = np.array(value, dtype=np.int64, copy=True)
    if total.size == 0:
        return total
    root_value = total[0]
    hop = np.array(parent, dtype=np.int64, copy=True)
    total[0] = 0
    hop[hop == 0] = -1
    hop[0] = -1
    while True:
        live = hop >= 0
        if not live.any():
            break
        src = np.where(live, hop, 0)
        total = total + np.where(live, total[src], 0)
        hop = np.where(live, hop[src], -1)
    return total + root_value


def jsonable_label(x):
    """A node label as a JSON value: numpy integers become ``int``, other non-scalars ``str``."""
    if isinstance(x, np.integer):
        return int(x)
    return x if isinstance(x, (int, float, str)) else str(x)
