"""The tree's weight matrix D̄ of eq. (9) and its diagonal: the coupling coefficients c_i.

In a directed spanning tree every agent has exactly one in-neighbour (the root's is the
exosystem, weight 1), so D̄ = I − (2I + D_in)⁻¹ L̄ has two non-zeros a row: the diagonal
d̄_ii = 2/(2 + a_ij) and d̄_ij = a_ij/(2 + a_ij) at the parent j. They are properties of the
graph alone, which is why they live in the network layer: the closed loop reads them from here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["coupling_coefficients", "coefficients", "dbar"]


def coupling_coefficients(weight: np.ndarray) -> np.ndarray:
    """c_i = 1 − d̄_ii from the parent-link weights a_ij (index 0 is the root: c = 1/2).

    Parameters
    ----------
    weight : array_like, shape (N,)
        a_ij of each agent's incoming link, internal order (entry 0, the root's, is ignored).

    Returns
    -------
    ndarray, shape (N,)
        c_i = a_ij/(2 + a_ij), and 1/2 for the root.

    Notes
    -----
    Row i of (2I + D_in)⁻¹ L̄ is a_ij/(2 + a_ij) (e_i − e_j) in a tree, where every agent has one
    in-neighbour (the root's is the exosystem with weight 1), so d̄_ii = 2/(2 + a_ij).

    Examples
    --------
    >>> from delaysync.network.weights import coupling_coefficients
    >>> coupling_coefficients([1.0, 2.0, 6.0]).tolist()
    [0.5, 0.5, 0.75]
    """
    c = np.asarray(weight, dtype=float) / (2.0 + np.asarray(weight, dtype=float))
    if c.size:
        c[0] = 0.5
    return c


def coefficients(tree) -> np.ndarray:
    """c_i = 1 − d̄_ii (D̄ of eq. (9)) for every agent of ``tree``, in its internal order.

    Parameters
    ----------
    tree : Tree

    Returns
    -------
    ndarray, shape (N,)
        Read-only.
    """
    c = coupling_coefficients(tree.weight)
    c.setflags(write=False)
    return c


def dbar(tree) -> np.ndarray:
    """The dense N×N matrix D̄ = I − (2I + D_in)⁻¹ L̄ of eq. (9) (for small N: certificates, tests).

    Parameters
    ----------
    tree : Tree

    Returns
    -------
    ndarray, shape (N, N)
        Diagonal 1 − c_i, entry (i, parent of i) c_i, zero elsewhere.
    """
    N = tree.n_agents
    c = coefficients(tree)
    D = np.zeros((N, N))
    D[np.arange(N), np.arange(N)] = 1.0 - c
    D[np.arange(1, N), tree.parent[1:]] = c[1:]
    return D
