"""The closed loop of agents, protocols and links: groups, c_i, D̄ and the one local-loop assembly.

For agent i with parent j (the exosystem for the root) the protocol receives (paper eqs. (8)
and (10), with the tree's D̄ = I − (2I + D_in)⁻¹ L̄ of eq. (9))::

    ζ̄_i(k) = c_i (y_i(k) − y_j(k − κ_ij)),     ζ̂_i(k) = c_i (ξ_i(k) − ξ_j(k − κ̂_ij)),

where c_i = 1 − d̄_ii is 1/2 for the root (its parent is the exosystem, weight 1) and
a_ij/(2 + a_ij) for a child. With W_i = (x_i, x_c,i) the agent and its protocol in the generic
form (A_c, B_1, B_2, B_z, F_c, H_c) close into::

    W_i(k+1) = M W_i(k) + N (ζ̄_i(k), ζ̂_i(k)),     (y_i, ξ_i) = O W_i,

    M = [[A, B F_c], [B_z C^m, A_c]],   N = [[0, 0], [B_1, B_2]],   O = diag(C, H_c).

:func:`local_loop` is the only place these blocks are built; the engines, the delay-free
closed-loop matrix, the certificate and the per-hop amplification all use it.

This module knows agents and controllers only through their matrices (duck typing), so it
imports no design layer; c_i and D̄ are the network's (:mod:`delaysync.network.weights`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ._validate import models_keyword
from .errors import ModelError
from .models import Agent
from .network.weights import coefficients, coupling_coefficients, dbar

__all__ = ["Group", "make_groups", "coupling_coefficients", "coefficients", "dbar", "local_loop", "closed_loop_matrix"]


@dataclass
class Group:
    """Agents sharing one model and one controller.

    Attributes
    ----------
    agent : Agent
        The model.
    controller : GenericController
        Its protocol in the generic form (13).
    index : ndarray of int
        Internal (tree) indices of the agents, sorted.
    """

    agent: Agent
    controller: object
    index: np.ndarray


def local_loop(agent: Agent, controller, c: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M_c, N, O) of one agent closed with its protocol, on W = (x, x_c).

    Parameters
    ----------
    agent : Agent
        (A, B, C, C^m).
    controller : GenericController
        The protocol in generic form (A_c, B_1, B_2, B_z, F_c, H_c).
    c : float
        The agent's coefficient c_i; 0 gives the open blocks (M, N, O) the engines use, which
        apply c_i per agent themselves.

    Returns
    -------
    M_c, N, O : ndarray
        M_c = M + c N O with M = [[A, B F_c], [B_z C^m, A_c]], N = [[0, 0], [B_1, B_2]] and
        O = diag(C, H_c): then W⁺ = M_c W − c N (y, ξ)_parent(delayed) and (y, ξ) = O W.

    Notes
    -----
    With the parent's signals set to the synchronized motion, M_c is the agent's diagonal block
    of the error dynamics, eqs. (25) and (34) of the paper: for Protocols 1 and 2 its spectrum is
    that of A − BK, A − HC (Protocol 2) and d̄_ii A = (1 − c) A.

    Examples
    --------
    The paper's Example 1 with its gains, a child with unit weight (c = 1/3): ρ(A) = 1, so the
    local loop's spectral radius is d̄_ii ρ(A) = 2/3.

    >>> import numpy as np
    >>> import delaysync as ds
    >>> from delaysync.examples import EX1_H, EX1_K, example1_agent
    >>> agent = example1_agent()
    >>> protocol = ds.design(agent, K=EX1_K, H=EX1_H)
    >>> M_c, N, O = ds.local_loop(agent, protocol.controller, c=1 / 3)
    >>> M_c.shape, N.shape, O.shape
    ((9, 9), (9, 4), (4, 9))
    >>> round(max(abs(np.linalg.eigvals(M_c))), 4)
    0.6667
    """
    n, nc, p = agent.n, controller.Ac.shape[0], agent.p
    nxi = controller.Hc.shape[0]
    M = np.block([[agent.A, agent.B @ controller.Fc], [controller.Bz @ agent.Cm, controller.Ac]])
    N = np.vstack([np.zeros((n, p + nxi)), np.hstack([controller.B1, controller.B2])])
    O = np.block([[agent.C, np.zeros((p, nc))], [np.zeros((nxi, n)), controller.Hc]])
    if c:
        M = M + c * (N @ O)
    return M, N, O


def closed_loop_matrix(tree, groups) -> np.ndarray:
    """The full delay-free closed-loop matrix with the reference removed (dense; small N).

    Parameters
    ----------
    tree : Tree
    groups : list of Group, or of (agent, controller, indices) triples
        As from :func:`make_groups`.

    Returns
    -------
    ndarray
        State order: for each agent (internal order) its x_i then x_c,i. With all delays zero
        and y_r = 0 this is the matrix whose Schur stability the paper's proofs establish first
        (the delay-free case of conditions (21) and (31)); it is block lower-triangular
        parent-first, with the local loops
        of :func:`local_loop` on the diagonal.
    """
    N = tree.n_agents
    model: list = [None] * N
    for g in groups:
        agent, ctrl, idx = (g.agent, g.controller, g.index) if isinstance(g, Group) else g
        for i in np.asarray(idx):
            model[int(i)] = (agent, ctrl)
    sizes = [a.n + k.Ac.shape[0] for a, k in model]
    offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    M = np.zeros((offs[-1], offs[-1]))
    c = coefficients(tree)
    for i in range(N):
        agent, ctrl = model[i]
        Mi, Ni, _ = local_loop(agent, ctrl, float(c[i]))
        o, e = offs[i], offs[i + 1]
        M[o:e, o:e] = Mi
        j = int(tree.parent[i])
        if j >= 0:
            Oj = local_loop(*model[j])[2]
            M[o:e, offs[j] : offs[j + 1]] -= c[i] * Ni @ Oj
    return M


def _models_by_label(tree, agents: Mapping) -> tuple[list[Agent], np.ndarray]:
    """(distinct models, model index per internal agent) from a mapping label → Agent.

    A label may be given as written in a file (a string for an integer label).
    """
    models: list[Agent] = []
    which = np.empty(tree.n_agents, dtype=np.int64)
    seen: dict = {}
    for i, lab in enumerate(tree.labels):
        a = agents.get(lab, agents.get(str(lab)))
        if a is None:
            raise ModelError(f"models: node {lab!r} has no model")
        if not isinstance(a, Agent):
            raise ModelError(f"models: node {lab!r} is mapped to {type(a).__name__}, not an Agent")
        k = seen.get(a)
        if k is None:
            k = seen[a] = len(models)
            models.append(a)
        which[i] = k
    return models, which


def make_groups(tree, protocol, models=None, *, agents=None) -> list[Group]:
    """Pair every agent with its model and controller.

    Parameters
    ----------
    tree : Tree
    protocol : HomogeneousProtocol or HeterogeneousProtocol
    models : optional
        None or an Agent (identical agents: the protocol's model), a mapping label → Agent, or a
        pair (models, model_index) with model_index[i] the model of internal agent i.
        (``agents=``, its name until 0.3, still works with a DeprecationWarning; removed in 0.4.)

    Returns
    -------
    list of Group
        One group per distinct (model, controller) pair, with the sorted internal indices of its
        agents; identical agents give one group.

    Raises
    ------
    ModelError
        If a label has no model or a non-Agent, ``model_index`` has the wrong length, the agent
        model differs from the protocol's, or heterogeneous agents come without models.

    Examples
    --------
    >>> import delaysync as ds
    >>> from delaysync.examples import example1_agent
    >>> protocol = ds.design(example1_agent())
    >>> [g.index.tolist() for g in ds.make_groups(ds.path_tree(4), protocol)]
    [[0, 1, 2, 3]]
    """
    given = models_keyword("make_groups", models, agents)
    N = tree.n_agents
    if not protocol.heterogeneous:
        agent, ctrl = protocol.controllers()[0]
        if agent is not None and isinstance(given, Agent) and not given.same_model(agent):
            raise ModelError("agent: the agents' model differs from the one the protocol was designed for")
        # a compact (large) tree's one group: int32 indices (4 bytes per agent, not 8)
        big = getattr(tree.parent, "dtype", None) == np.int32
        return [Group(agent, ctrl, np.arange(N, dtype=np.int32 if big else np.int64))]
    if isinstance(given, tuple) and len(given) == 2:
        models, which = given
        which = np.asarray(which, dtype=np.int64)
    elif isinstance(given, Mapping):
        models, which = _models_by_label(tree, given)
    else:
        raise ModelError("models: heterogeneous agents need a mapping label → Agent or (models, model_index)")
    if which.shape != (N,):
        raise ModelError(f"models: model_index has {which.size} entries for {N} agents")
    groups = []
    for k, a in enumerate(models):
        idx = np.flatnonzero(which == k)
        if idx.size:
            groups.append(Group(a, protocol.controller_for(a), idx))
    return groups
