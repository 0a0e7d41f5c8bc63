"""Runs on a :class:`~delaysync.network.counter.CounterTree`: which models it takes without the tree,
and the tree built (after the memory check) when a run needs it.

:func:`delaysync.simulate` accepts a recipe where it accepts a tree. On a cluster a recipe whose
models need no tree (:func:`model_pairs`) runs without ever being built
(:mod:`.distributed_counter`); every other run builds it (:func:`built`).
"""

from __future__ import annotations

from ..errors import ModelError
from ..models import Agent
from ..network.counter import CounterTree
from . import memory

__all__ = ["model_pairs", "dealt", "built"]


def model_pairs(protocol, models):
    """(agent, controller) per model of a run over a :class:`CounterTree` that never builds it, or None.

    Identical agents: the protocol's one pair. Heterogeneous ones given as a list of Agents: agent i
    has model i mod M (label-less ``[[models]]`` dealt in turn). Any per-agent form (a mapping by
    label, ``(models, model_index)``) needs the tree: None.
    """
    if not protocol.heterogeneous:
        agent, ctrl = protocol.controllers()[0]
        if agent is not None and isinstance(models, Agent) and not models.same_model(agent):
            raise ModelError("agent: the agents' model differs from the one the protocol was designed for")
        return [(agent, ctrl)]
    if dealt(models):
        return [(m, protocol.controller_for(m)) for m in models]
    return None


def dealt(models) -> bool:
    """A plain list of Agents: on a :class:`CounterTree`, models dealt in turn (agent i has model i mod M)."""
    return isinstance(models, (list, tuple)) and bool(models) and all(isinstance(m, Agent) for m in models)


def built(rec: CounterTree, protocol, models, steps):
    """(the tree of ``rec``, built; ``models`` with a dealt list made per agent, (models, i mod M)).

    The run's memory is checked first, as the loader checks a generated network's: refuse before building.
    """
    T = 0 if isinstance(steps, str) else int(steps)  # "auto": sized as a short run, as the loader does
    agent = None if protocol.heterogeneous else protocol.controllers()[0][0]
    counted = list(models) if dealt(models) else [m for m, _ in protocol.controllers()]
    memory.check_system_memory(rec.n, T, agent, counted, rec.max_delay, rec.max_protocol_delay)
    tree = rec.build()
    if protocol.heterogeneous and dealt(models):
        models = (list(models), rec.dealt_models(len(models)))
    return tree, models
