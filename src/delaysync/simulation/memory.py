"""Memory estimates and refusals made before anything large is allocated."""

from __future__ import annotations

import os

from ..errors import MemoryEstimateError
from . import engines
from .engines import MemorySpec

__all__ = [
    "address_space_available",
    "available_memory",
    "cgroup_available",
    "estimate_memory",
    "estimate_scenario_memory",
    "check_scenario_memory",
    "check_system_memory",
    "memory_error",
    "TREE_BYTES_PER_AGENT",
]

#: bytes per agent to build a generated tree (parent, weights, delays, labels, path delays, temporaries)
TREE_BYTES_PER_AGENT = 200


#: Where the cgroup file systems are mounted, and this process's cgroup membership (tests move them).
CGROUP_ROOT = "/sys/fs/cgroup"
PROC_CGROUP = "/proc/self/cgroup"
#: cgroup v1 writes "no limit" as a huge number (2^63 rounded down to a page); anything above this is none.
_V1_UNLIMITED = 2**62


def _meminfo_available() -> int:
    """MemAvailable of the machine, else free physical pages, else a large number."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 1 << 60


def _read_int(path: str) -> int | None:
    """The integer in a one-line kernel file; None when missing, unreadable or "max" (no limit)."""
    try:
        with open(path) as fh:
            text = fh.read(64).strip()
    except OSError:
        return None
    try:
        return int(text)
    except ValueError:  # "max": no limit at this level
        return None


def _levels(root: str, rel: str) -> list[str]:
    """``root/rel`` and every folder above it up to ``root``: a limit anywhere up the tree applies."""
    parts = [x for x in rel.strip("/").split("/") if x]
    return [os.path.join(root, *parts[:i]) for i in range(len(parts), -1, -1)]


def cgroup_available() -> int | None:
    """Bytes left under this process's cgroup memory limits (v2 ``memory.max``, v1 ``memory.limit_in_bytes``).

    The tightest of ``limit - usage`` over the process's cgroup and every cgroup above it, for both
    hierarchies; None when no limit is set (or the files are not there: not Linux, no cgroup fs).
    A container's limit is invisible in ``/proc/meminfo``, which shows the whole machine.
    """
    try:
        with open(PROC_CGROUP) as fh:
            lines = fh.read(1 << 16).splitlines()
    except OSError:
        lines = []
    v2, v1 = "/", "/"
    for line in lines:
        hid, _, rest = line.partition(":")
        ctrls, _, path = rest.partition(":")
        if hid == "0" and ctrls == "":
            v2 = path or "/"
        elif "memory" in ctrls.split(","):
            v1 = path or "/"
    best = None
    probes = [(d, "memory.max", "memory.current") for d in _levels(CGROUP_ROOT, v2)]
    probes += [(d, "memory.limit_in_bytes", "memory.usage_in_bytes") for d in _levels(f"{CGROUP_ROOT}/memory", v1)]
    for folder, lim_name, use_name in probes:
        lim = _read_int(os.path.join(folder, lim_name))
        if lim is None or lim >= _V1_UNLIMITED:
            continue
        left = max(0, lim - (_read_int(os.path.join(folder, use_name)) or 0))
        best = left if best is None else min(best, left)
    return best


def address_space_available() -> int | None:
    """Bytes of address space left under ``RLIMIT_AS`` (``ulimit -v``): the soft limit minus VmSize; None if unlimited.

    An allocation past it fails with MemoryError however much memory the machine has free.
    """
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError, AttributeError):
        return None
    if soft == resource.RLIM_INFINITY or soft < 0:
        return None
    used = 0
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    used = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    return max(0, soft - used)


def available_memory() -> int:
    """Bytes a new allocation can get: the least of the machine's MemAvailable, the cgroup limits and RLIMIT_AS.

    Returns
    -------
    int
        ``min(MemAvailable, cgroup limit - usage (v2 and v1, every level), RLIMIT_AS - VmSize)``;
        the memory refusals (exit 2) compare their estimates with it, so a run that would hit
        any of these limits is refused before it allocates, not stopped by MemoryError.
    """
    avail = _meminfo_available()
    for extra in (cgroup_available(), address_space_available()):
        if extra is not None:
            avail = min(avail, extra)
    return avail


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


def check_scenario_memory(*size: int, memory_limit: int | None = None, **kw) -> int:
    """Raise :class:`MemoryEstimateError` (with the estimate) if a generated scenario cannot fit; else its bytes.

    ``size`` and ``kw`` are the arguments of :func:`estimate_scenario_memory` (N, steps, n_state,
    p, max_delay, max_protocol_delay, …); ``memory_limit`` defaults to :func:`available_memory`.
    Cheap (no allocation): call it before generating the tree, e.g. for ``agents = 10**9``.
    """
    need = estimate_scenario_memory(*size, **kw)
    limit = available_memory() if memory_limit is None else memory_limit
    if need > limit:
        raise memory_error(need, limit, f"a network of {size[0]} agents over {size[1]} steps")
    return need


def check_system_memory(N: int, steps: int, agent, models, max_delay: int, max_protocol_delay: int) -> int:
    """The one memory pre-check of a scenario or sweep with a generated network, before anything is built.

    Parameters
    ----------
    N, steps : int
        Agents of the largest network and its horizon.
    agent : Agent or None
        The homogeneous agent; None for a heterogeneous system, then ``models`` counts (the largest n).
    models : list of Agent
    max_delay, max_protocol_delay : int
        The largest delays the generator can draw.

    Returns
    -------
    int
        The estimate in bytes.

    Raises
    ------
    MemoryEstimateError
        If it exceeds :func:`available_memory` (exit 2 in the CLI).
    """
    n = agent.n if agent is not None else max(m.n for m in models)
    p = agent.p if agent is not None else models[0].p
    return check_scenario_memory(N, steps, n, p, max_delay, max_protocol_delay)
