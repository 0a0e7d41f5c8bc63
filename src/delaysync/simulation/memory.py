"""Memory estimates and refusals made before anything large is allocated."""

from __future__ import annotations

import os

from ..errors import MemoryEstimateError
from . import engines
from .engines import MemorySpec

__all__ = [
    "available_memory",
    "estimate_memory",
    "estimate_scenario_memory",
    "check_scenario_memory",
    "memory_error",
    "TREE_BYTES_PER_AGENT",
]

#: bytes per agent to build a generated tree (parent, weights, delays, labels, path delays, temporaries)
TREE_BYTES_PER_AGENT = 200


def available_memory() -> int:
    """Bytes of memory available to a new allocation (MemAvailable, else a large number)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 1 << 60


def estimate_memory(
    N: int,
    steps: int,
    n_state: int,
    n_ctrl: int,
    p: int,
    n_shared: int,
    max_delay: int,
    max_protocol_delay: int,
    record_errors: bool = False,
    n_recorded: int = 0,
    engine: str = "numpy",
) -> int:
    """Peak bytes of a run of the given engine (buffers, states, temporaries, network arrays, recordings).

    ``engine="numpy"``: the time-major engine (ring buffers of max delay + 1 steps for all agents).
    ``engine="compiled"``: the agent-major engine at its smallest block (rings of max delay + 1
    steps for the agents with children); it grows its block only into memory that is free.
    """
    spec = MemorySpec(N, steps, n_state, n_ctrl, p, n_shared, max_delay, max_protocol_delay, record_errors, n_recorded)
    return engines.estimate_memory(engine, spec)


def memory_error(need: int, limit: int, what: str = "the run") -> MemoryEstimateError:
    return MemoryEstimateError(
        f"simulation: {what} needs about {need / 2**30:.3g} GiB but only {limit / 2**30:.3g} GiB is available"
    )


def estimate_scenario_memory(
    N: int,
    steps: int,
    n_state: int,
    p: int,
    max_delay: int,
    max_protocol_delay: int,
    n_ctrl: int | None = None,
    n_shared: int | None = None,
    engine: str = "auto",
) -> int:
    """Peak bytes of building a generated tree of N agents and simulating it, before anything is built.

    For a scenario loader: the controller sizes default to Protocol 2's (n_c = 2n, ξ of size n),
    a lower bound for Protocol 3. With ``engine="auto"`` the smaller of the two engines counts
    (the one ``simulate`` can fall back to).
    """
    n_ctrl = 2 * n_state if n_ctrl is None else n_ctrl
    n_shared = n_state if n_shared is None else n_shared
    args = (N, steps, n_state, n_ctrl, p, n_shared, max_delay, max_protocol_delay)
    if engine == "auto":
        run = estimate_memory(*args, engine="numpy")
        if engines.compiled_available():
            run = min(run, estimate_memory(*args, engine="compiled"), estimate_memory(*args, engine="subtree"))
    else:
        run = estimate_memory(*args, engine=engine)
    return int(tree_bytes(N) + run)


def tree_bytes(N: int) -> int:
    """Bytes of building a generated tree of N agents beyond what the engine's estimate counts.

    A compact tree (N ≥ 2^22, :mod:`delaysync.network.tree`) keeps 6 bytes per agent, counted
    by the subtree engine's estimate, and draws its delays one int64 array at a time (freed
    before the run): 8 per agent. Smaller trees: :data:`TREE_BYTES_PER_AGENT`.
    """
    from ..network.tree import COMPACT_MIN_AGENTS

    return int((8 if N >= COMPACT_MIN_AGENTS else TREE_BYTES_PER_AGENT) * N)


def check_scenario_memory(
    N: int,
    steps: int,
    n_state: int,
    p: int,
    max_delay: int,
    max_protocol_delay: int,
    memory_limit: int | None = None,
    **kw,
) -> int:
    """Raise :class:`MemoryEstimateError` (with the estimate) if a generated scenario cannot fit; else its bytes.

    Cheap (no allocation): call it before generating the tree, e.g. for ``agents = 10**9``.
    """
    need = estimate_scenario_memory(N, steps, n_state, p, max_delay, max_protocol_delay, **kw)
    limit = available_memory() if memory_limit is None else memory_limit
    if need > limit:
        raise memory_error(need, limit, f"a network of {N} agents over {steps} steps")
    return need
