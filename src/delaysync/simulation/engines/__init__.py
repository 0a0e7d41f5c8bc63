"""Simulation engines behind one registry.

An engine is a module with ``NAME``, ``run(EngineInput, **options) -> EngineOutput`` and
``estimate_memory(MemorySpec) -> int``. ``numpy`` (time-major, :mod:`.numpy_engine`) always
runs; ``compiled`` (agent-major numba kernels, :mod:`.compiled`) needs numba, and so does ``subtree``
(the compiled lane kernels over the tree in preorder pieces, :mod:`.subtree`: O(N) memory of a few
dozen bytes per agent, bit for bit the compiled engine's results). Estimating the
compiled engine's memory does not import numba (:mod:`.compiled_memory`), so a numpy run never
loads it.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from types import ModuleType

from ...errors import DelaysyncError
from . import compiled_memory, numpy_engine, subtree_memory
from .base import EngineInput, EngineOutput, EngineState, MemorySpec, Schedule

__all__ = [
    "ENGINES",
    "EngineInput",
    "EngineOutput",
    "EngineState",
    "MemorySpec",
    "Schedule",
    "get_engine",
    "get_links_engine",
    "estimate_memory",
    "compiled_available",
    "AUTO_MIN_AGENT_STEPS",
    "AUTO_MIN_AGENT_STEPS_LOADED",
    "compiled_loaded",
]

#: the choices of ``simulate(engine=...)``
ENGINES = ("auto", "numpy", "compiled", "subtree")
#: below this many agent-steps N·(T + 1) ``engine="auto"`` keeps the numpy engine. Measured by
#: benchmarks/bench_crossover.py (2-core VM, Example 1, T = 50..1000): with its kernels loaded the
#: compiled engine is faster at every size (1.6x at N·T = 150, 6-20x from 10^4 up), but a fresh
#: process first spends ~0.2 s loading the cached kernels and helpers, which one run amortises
#: only from N·(T + 1) ≈ 2.5-3·10^6 (numpy ≈ 80-90 ns per agent-step there, compiled ≈ 5-10).
AUTO_MIN_AGENT_STEPS = 3_000_000
#: the same crossover once compiled kernels are loaded in the process (a sweep's trials): none
AUTO_MIN_AGENT_STEPS_LOADED = 0

_MODULES = {"numpy": f"{__name__}.numpy_engine", "compiled": f"{__name__}.compiled", "subtree": f"{__name__}.subtree"}
#: the same engines on non-ideal links (jitter, loss): separate modules, the ideal paths stay untouched
_LINK_MODULES = {"numpy": f"{__name__}.numpy_links", "compiled": f"{__name__}.compiled_links"}
_ESTIMATORS = {
    "numpy": numpy_engine.estimate_memory,
    "compiled": compiled_memory.estimate_memory,
    "subtree": subtree_memory.estimate_memory,
}


def get_engine(name: str) -> ModuleType:
    """The engine module registered as ``name`` (imports it: for ``compiled``, numba)."""
    if name not in _MODULES:
        raise DelaysyncError(f"simulation.engine must be one of {', '.join(ENGINES)}; got {name!r}")
    return importlib.import_module(_MODULES[name])


def get_links_engine(name: str) -> ModuleType:
    """The engine ``name`` for non-ideal links (:mod:`delaysync.simulation.links`); same interface."""
    if name not in _LINK_MODULES:
        raise DelaysyncError(f"simulation.engine must be one of {', '.join(ENGINES)}; got {name!r}")
    return importlib.import_module(_LINK_MODULES[name])


def estimate_memory(name: str, spec: MemorySpec) -> int:
    """Peak bytes of a run of engine ``name`` (no engine module beyond its estimator is imported)."""
    return int(_ESTIMATORS[name](spec))


def compiled_loaded() -> bool:
    """Whether this process has loaded compiled kernels already (so the next run pays no start-up)."""
    mod = sys.modules.get(_MODULES["compiled"])
    return mod is not None and mod.kernels_loaded()


def compiled_available() -> bool:
    """Whether the compiled engine can run: numba importable (asks the engine once it is loaded)."""
    mod = sys.modules.get(_MODULES["compiled"])
    if mod is not None:
        return mod.numba_available()
    if importlib.util.find_spec("numba") is None:
        return False
    return get_engine("compiled").numba_available()
