"""Sums along root paths, and labels as JSON values: the tree computations other layers share.

κ_ir (path delays), depths and the information horizons H_i are all sums of one per-link value
over each agent's path to the root. They are computed here once, by pointer doubling, so that a
tree of 10⁸ agents needs O(log depth) vector operations and no Python loop over agents.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["path_sums", "subtree_sizes", "jsonable_label"]


def _doubling(parent: np.ndarray, value: np.ndarray) -> np.ndarray:
    """Σ ``value`` over each agent's root path (the agent itself and the root included), by pointer doubling.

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
    >>> path_sums(np.array([-1, 0, 1, 1]), np.array([5, 1, 2, 3])).tolist()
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


def path_sums(parent: np.ndarray, value: np.ndarray | None, root_value: int | None = None) -> np.ndarray:
    """Σ ``value`` over every root path (the agent and the root included), ``value[0]`` replaced by
    ``root_value`` when given (``value`` None: 1 per link).

    Compact trees (int32 parents): one parent-first sweep (parent[i] < i) into int32 when the
    largest possible sum fits, so there are no N-sized int64 temporaries; numba runs the sweep
    where it can be imported. Other int64 trees of more than 2¹⁴ agents: the same sweep into
    int64 where numba is there (pointer doubling took 0.1 s per call at 10⁶, and a run makes
    several); else, and for small trees, :func:`_doubling` (pointer doubling, int64).
    """
    N = parent.size
    if root_value is None:
        root_value = int(value[0]) if N else 0
    if parent.dtype != np.int32:
        if N > _SWEEP_MIN and _numba() is not None and parent.dtype == np.int64 and _parents_first(parent):
            out = np.empty(N, np.int64)  # the same int64 sums as the doubling, by one O(N) sweep
            _sweep(parent, value, int(root_value), out)
            return out
        v = np.ones(N, np.int64) if value is None else np.asarray(value).astype(np.int64)
        v[0] = root_value
        return _doubling(parent, v)
    vmax = 1 if value is None else max(int(value[1:].max(initial=0)), 0)
    dt = np.int32 if abs(root_value) + vmax * (N - 1) < 2**31 else np.int64
    out = np.empty(N, dt)
    _sweep(parent, value, int(root_value), out)
    return out


#: below this many agents pointer doubling is as fast as the sweep (and needs no compiled kernel)
_SWEEP_MIN = 1 << 14


def _parents_first(parent: np.ndarray) -> bool:
    """parent[0] < 0 and 0 ≤ parent[i] < i: what the sweep needs (a tree's internal order has it)."""
    return bool(parent[0] < 0 and np.all(parent[1:] < np.arange(1, parent.size)) and np.all(parent[1:] >= 0))


def _sweep(parent, value, root_value: int, out) -> None:
    """out[0] = root_value, out[i] = out[parent[i]] + value[i] (1 when ``value`` is None)."""
    if _numba() is not None:
        _kernels()["sweep"](parent, np.ones(1, np.uint8) if value is None else value, value is None, root_value, out)
        return
    v = np.ones(parent.size, np.int64) if value is None else np.asarray(value).astype(np.int64)  # no numba
    v[0] = root_value
    out[:] = _doubling(parent.astype(np.int64), v)


def _numba():
    """numba, or None where it cannot be imported or ``DELAYSYNC_DISABLE_NUMBA`` is set (checked at use)."""
    if os.environ.get("DELAYSYNC_DISABLE_NUMBA", "").strip() not in ("", "0"):
        return None
    try:
        import numba
    except Exception:  # pragma: no cover - depends on the environment
        return None
    return numba


_KERNELS: dict = {}


def _kernels() -> dict:
    """The numba sweeps (compiled at their first call): ``sweep`` of :func:`_sweep`, ``sizes`` of
    :func:`subtree_sizes`."""
    if not _KERNELS:
        numba = _numba()

        @numba.njit(cache=True, nogil=True)
        def sweep(parent, value, ones, root_value, out):
            out[0] = root_value
            for i in range(1, parent.size):
                out[i] = out[parent[i]] + (1 if ones else value[i])

        @numba.njit(cache=True, nogil=True)
        def sizes(parent, size):
            for i in range(parent.size - 1, 0, -1):
                size[parent[i]] += size[i]

        _KERNELS.update(sweep=sweep, sizes=sizes)
    return _KERNELS


def subtree_sizes(parent: np.ndarray, dtype=np.int64) -> np.ndarray:
    """The number of agents in each agent's subtree, itself included, as ``dtype``.

    ``parent`` is parent-first (parent[i] < i), so one reverse sweep adds each agent's size to its
    parent's: numba where it can be imported, else a Python loop (small trees only).
    """
    size = np.ones(parent.size, dtype)
    if _numba() is not None:
        _kernels()["sizes"](parent, size)
    else:
        for i in range(parent.size - 1, 0, -1):
            size[parent[i]] += size[i]
    return size


def jsonable_label(x):
    """A node label as a JSON value: numpy integers become ``int``, other non-scalars ``str``."""
    if isinstance(x, np.integer):
        return int(x)
    return x if isinstance(x, (int, float, str)) else str(x)
