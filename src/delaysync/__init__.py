"""delaysync — scale-free protocols for delayed regulated synchronization of discrete-time MAS.

Design (from agent models alone), simulation over any directed spanning tree with arbitrary
per-link delays, verification and plots for the protocols of Nojavanzadeh, Liu, Saberi and
Stoorvogel.
"""

from ._version import __version__
from .design import GenericController, Protocol, design
from .errors import DelaysyncError, DesignError, MemoryEstimateError, ModelError, NetworkError, ScenarioError
from .models import Agent, Exosystem
from .network import Tree, generate, kary_tree, path_tree, random_tree, star_tree
from .simulation import SimulationResult, simulate

__all__ = [
    "__version__", "Agent", "Exosystem", "Tree", "Protocol", "GenericController", "design", "simulate",
    "SimulationResult", "random_tree", "path_tree", "star_tree", "kary_tree", "generate", "DelaysyncError",
    "ModelError", "NetworkError", "DesignError", "ScenarioError", "MemoryEstimateError",
]
