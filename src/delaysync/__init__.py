"""delaysync — scale-free protocols for delayed regulated synchronization of discrete-time MAS.

Design a protocol from the agent models alone (no graph, no N, no delays), simulate it on any
directed spanning tree with per-link delays, check the theorem's certificate and plot the run.

Quick start::

    import delaysync as ds
    sc = ds.load_scenario("paper-ex1-case3")     # a built-in scenario, or a TOML file
    protocol = sc.design()                         # from the agent model alone
    result = sc.simulate(protocol, record="all")   # the delayed closed loop
    result.synchronized, result.settling_step
    fig = ds.plot_result(result)                   # a matplotlib Figure

Your own agents: ``ds.Agent(A, B, C)`` or ``ds.Agent.from_statespace(control.ss(...))``, a tree
from ``ds.Tree.from_edges`` / ``ds.random_tree``, then ``ds.design`` and ``ds.simulate``.
``dir(delaysync)`` lists the public names; the command line is ``delaysync --help``.
"""

import sys as _sys
import types as _types
import warnings as _warnings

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
from .network import Tree, generate, kary_tree, path_tree, random_counter_tree, random_tree, star_tree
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
    "random_counter_tree",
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
        _warnings.warn(
            "delaysync.Protocol is deprecated and removed in 0.4; use delaysync.HomogeneousProtocol",
            DeprecationWarning,
            stacklevel=2,
        )
        return HomogeneousProtocol
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    """The public names (those of ``__all__``, the lazily imported ones included)."""
    return sorted(__all__)


class _Package(_types.ModuleType):
    """The package module: importing a deprecated shim must not rebind a public function.

    ``import delaysync.design_heterogeneous`` (the 0.2 module name) makes the import system set
    the package attribute ``design_heterogeneous`` to the shim module, replacing the function of
    that name; the shim is still found in ``sys.modules`` for ``from … import``.
    """

    def __setattr__(self, name, value):
        if name in _FUNCTIONS_NOT_MODULES and isinstance(value, _types.ModuleType):
            return
        super().__setattr__(name, value)


_FUNCTIONS_NOT_MODULES = frozenset({"design", "design_heterogeneous"})
_sys.modules[__name__].__class__ = _Package
