"""Simulation engines behind one registry.

An engine is a module with ``NAME``, ``run(EngineInput, **options) -> EngineOutput`` and
``estimate_memory(MemorySpec) -> int``. ``numpy`` (time-major, :mod:`.numpy_engine`) always
runs; ``compiled`` (agent-major numba kernels, :mod:`.compiled.engine`) needs numba, and so does ``subtree``
(the compiled lane kernels over the tree in preorder pieces, :mod:`.subtree`: O(N) memory of a few
dozen bytes per agent, bit for bit the compiled engine's results). Estimating the
compiled engine's memory does not import numba (:mod:`.compiled.memory`), so a numpy run never
loads it.

How ``engine="auto"`` chooses (reproducible: the same call gives the same engine, hence the same
numbers to the last bit, whatever the process ran before):

* ``compiled`` when numba is available and the run has at least :data:`AUTO_MIN_AGENT_STEPS`
  agent-steps N·(T + 1), or when the numpy engine's buffers would not fit in the memory the run
  may use (then compiled rather than a refusal); ``numpy`` otherwise (and whenever numba is
  missing or disabled);
* ``subtree`` instead of ``compiled`` from :data:`AUTO_SUBTREE_MIN_AGENTS` agents, when it can take
  the run (ideal links, no ``keep_state``/``resume_from``, distinct recorded agents): the same
  bits, less memory (a few dozen bytes per agent), and faster as a whole — its pieces are planned
  while the kernels run, where the compiled engine schedules the whole tree first (10⁷ agents,
  random tree, the ``simulate`` call 11.9 s against 16.3 s; a path of 4·10⁶ agents 35 s against 92 s);
  also when the others do not fit;
* a continued run (``resume_from``) takes the engine of the run it continues.

The choice depends on the problem (N, T, the memory estimate) and the installation (numba
present), never on whether compiled kernels happen to be loaded in the process: until 0.2 a
loaded kernel lowered the crossover to zero, so a small run gave different last bits after a
sweep or a large run in the same process than in a fresh one. The engines agree to rounding,
not bit for bit (the numpy engine's matrix products sum in another order than the kernels'
explicit ``fma`` chains); callers that want the compiled numbers for every size ask for
``engine="compiled"`` (a sweep does, whenever numba is available: :mod:`delaysync.sweep.trials`).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from types import ModuleType

from ...errors import DelaysyncError
from . import numpy_engine, subtree_memory
from .base import EngineInput, EngineOutput, EngineState, MemorySpec, Schedule
from .compiled import memory as compiled_memory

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
    "AUTO_SUBTREE_MIN_AGENTS",
    "compiled_loaded",
]

#: the choices of ``simulate(engine=...)``
ENGINES = ("auto", "numpy", "compiled", "subtree")
#: below this many agent-steps N·(T + 1) ``engine="auto"`` keeps the numpy engine. Measured by
#: benchmarks/bench_crossover.py (2-core VM, Example 1, T = 50..1000): with its kernels loaded the
#: compiled engine is faster at every size (1.6x at N·T = 150, 6-20x from 10^4 up), but a fresh
#: process first spends ~0.2 s loading the cached kernels and helpers, which one run amortises
#: only from N·(T + 1) ≈ 2.5-3·10^6 (numpy ≈ 80-90 ns per agent-step there, compiled ≈ 5-10).
#: The one crossover, whether or not kernels are loaded already (see the module notes).
AUTO_MIN_AGENT_STEPS = 3_000_000
#: engine="auto" runs the subtree engine from this many agents (2²², where trees are stored compact):
#: at 3·10⁶ the two engines took the same time, at 5·10⁶ the subtree engine 4.6 s against 6.6 s
AUTO_SUBTREE_MIN_AGENTS = 1 << 22

_MODULES = {
    "numpy": f"{__name__}.numpy_engine",
    "compiled": f"{__name__}.compiled.engine",
    "subtree": f"{__name__}.subtree",
}
#: the same engines on non-ideal links (jitter, loss): separate modules, the ideal paths stay untouched
_LINK_MODULES = {"numpy": f"{__name__}.numpy_links", "compiled": f"{__name__}.compiled.links"}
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
    """Whether this process has loaded compiled kernels already (diagnostics: ``engine="auto"`` ignores it)."""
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
