"""Simulation of the delayed closed loop: :func:`simulate`, its result and the engines behind it.

``run`` (the entry point, cut into small steps), ``judge`` (the verdict of a run and its
result), ``result`` (:class:`SimulationResult`),
``memory`` (estimates and refusals before allocation) and ``engines`` (the registry: ``numpy``,
``compiled``). Imports ``analysis``, ``closedloop``, ``network``, ``models`` — never ``design``.
"""

from ..closedloop import Group, make_groups
from .engines import ENGINES
from .memory import (
    TREE_BYTES_PER_AGENT,
    available_memory,
    check_scenario_memory,
    estimate_memory,
    estimate_scenario_memory,
)
from .result import SimulationResult
from .run import DEFAULT_RECORD_LIMIT, default_record, initial_states, simulate

__all__ = [
    "simulate",
    "SimulationResult",
    "default_record",
    "initial_states",
    "make_groups",
    "Group",
    "check_scenario_memory",
    "estimate_memory",
    "estimate_scenario_memory",
    "available_memory",
    "ENGINES",
    "DEFAULT_RECORD_LIMIT",
    "TREE_BYTES_PER_AGENT",
]
