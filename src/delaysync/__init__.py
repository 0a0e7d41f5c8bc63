"""delaysync — scale-free protocols for delayed regulated synchronization of discrete-time MAS.

Design (from agent models alone), simulation over any directed spanning tree with arbitrary
per-link delays, verification and plots for the protocols of Nojavanzadeh, Liu, Saberi and
Stoorvogel.

Layers, each importing only those before it: ``_validate`` → ``linalg`` → ``models`` →
``network`` → ``closedloop`` → ``design`` → ``analysis`` → ``simulation`` → ``io`` /
``scenarios`` → ``sweep`` → ``plotting`` → ``cli``.
"""

import sys
import types
import warnings

from ._version import __version__
from .analysis import Certificate, Verdict, certify
from .closedloop import local_loop, make_groups
from .design import (
    DesignedProtocol,
    GenericController,
    GenericProtocol,
    HeterogeneousProtocol,
    HomogeneousProtocol,
    design,
    design_heterogeneous,
)
from .errors import DelaysyncError, DesignError, MemoryEstimateError, ModelError, NetworkError, ScenarioError
from .models import Agent, Exosystem
from .network import Tree, generate, kary_tree, path_tree, random_tree, star_tree
from .simulation import SimulationResult, simulate

__all__ = [
    "__version__",
    "Agent",
    "Exosystem",
    "Tree",
    "HomogeneousProtocol",
    "HeterogeneousProtocol",
    "DesignedProtocol",
    "GenericController",
    "GenericProtocol",
    "design",
    "design_heterogeneous",
    "simulate",
    "SimulationResult",
    "random_tree",
    "path_tree",
    "star_tree",
    "kary_tree",
    "generate",
    "local_loop",
    "make_groups",
    "certify",
    "Certificate",
    "Verdict",
    "load_scenario",
    "Scenario",
    "load_sweep",
    "run_sweep",
    "TrialRow",
    "SweepSummary",
    "Amplification",
    "hop_amplification",
    "StringStability",
    "string_stability",
    "tune",
    "TuneResult",
    "plot_result",
    "plot_sweep",
    "DelaysyncError",
    "ModelError",
    "NetworkError",
    "DesignError",
    "ScenarioError",
    "MemoryEstimateError",
]

# names whose modules pull in TOML parsing or matplotlib: imported on first use
_LAZY = {
    "load_scenario": "io",
    "Scenario": "io",
    "load_sweep": "sweep",
    "run_sweep": "sweep",
    "TrialRow": "sweep",
    "SweepSummary": "sweep",
    "Amplification": "analysis.amplification",
    "hop_amplification": "analysis.amplification",
    "StringStability": "analysis.string_stability",
    "string_stability": "analysis.string_stability",
    "tune": "tuning",
    "TuneResult": "tuning",
    "plot_result": "plotting",
    "plot_sweep": "plotting",
}


def __getattr__(name):
    if name == "Protocol":
        warnings.warn(
            "delaysync.Protocol is deprecated and removed in 0.4; use delaysync.HomogeneousProtocol",
            DeprecationWarning,
            stacklevel=2,
        )
        return HomogeneousProtocol
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class _Package(types.ModuleType):
    """The package module: importing a deprecated shim must not rebind a public function.

    ``import delaysync.design_heterogeneous`` (the 0.2 module name) makes the import system set
    the package attribute ``design_heterogeneous`` to the shim module, replacing the function of
    that name; the shim is still found in ``sys.modules`` for ``from … import``.
    """

    def __setattr__(self, name, value):
        if name in _FUNCTIONS_NOT_MODULES and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


_FUNCTIONS_NOT_MODULES = frozenset({"design", "design_heterogeneous"})
sys.modules[__name__].__class__ = _Package
