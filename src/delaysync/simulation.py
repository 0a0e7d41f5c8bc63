"""The simulator: one engine for every protocol in the generic form (SPEC §3).

The exosystem is node 0 (the root's parent): its output is y_r and its shared variable is 0,
so the root and every other agent go through one code path. Delayed signals come from ring
buffers of length max(κ)+1 and max(κ̂)+1, so memory is O(N · max delay), never O(N · T)
unless trajectories are asked for. The time loop is vectorised over agents: agents that share a
model form a contiguous group and each group is advanced with a few matrix products per step.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from . import analysis
from ._version import __version__
from .closedloop import Group, make_groups
from .errors import DelaysyncError, MemoryEstimateError, ModelError
from .models import Exosystem, as_vector
from .network import Tree

DEFAULT_RECORD_LIMIT = 50  #: "all" trajectories are recorded by default only up to this many agents


@dataclass
class SimulationResult:
    """What a run produces. Arrays over agents use the tree's internal order (``labels``).

    Attributes
    ----------
    errors_final : ndarray (N,)
        ‖e_i(T)‖, NaN for agents with κ_ir > T.
    max_error : ndarray (T+1,)
        max_i ‖e_i(k)‖ over agents with k ≥ κ_ir (NaN when none).
    reference : ndarray (T+1, dim)
        The signal being tracked, undelayed: x_r(k) (state errors) or y_r(k) (output errors).
    errors : ndarray (T+1, N) or None
        ‖e_i(k)‖ for every agent and step (NaN where k < κ_ir), only when asked for.
    recorded_labels, states, outputs
        Recorded trajectories (states padded with NaN to the largest n) for the labels asked for.
    """

    labels: tuple
    path_delays: np.ndarray
    steps: int
    error_kind: str
    errors_final: np.ndarray
    max_error: np.ndarray
    reference: np.ndarray
    reference_output: np.ndarray
    tolerance: float
    bound: float
    synchronized: bool
    settling_step: int | None
    transient_peak: float
    simulate_seconds: float
    seed: int | None
    protocol_kind: str
    message: str = ""
    errors: np.ndarray | None = None
    recorded_labels: tuple = ()
    states: np.ndarray | None = None
    outputs: np.ndarray | None = None
    scenario_name: str | None = None
    scenario_text: str | None = None
    engine: str = "numpy"
    version: str = __version__
    extra: dict = field(default_factory=dict)

    @property
    def n_agents(self) -> int:
        return len(self.labels)

    @property
    def max_error_final(self) -> float:
        return float(np.nanmax(self.errors_final)) if np.any(~np.isnan(self.errors_final)) else float("nan")

    def error_of(self, label) -> np.ndarray:
        """‖e_i(k)‖ for one recorded label (requires ``errors`` to be recorded)."""
        if self.errors is None:
            raise DelaysyncError("errors were not recorded: simulate(..., record_errors=True)")
        return self.errors[:, self.labels.index(label)]

    def summary(self, errors_limit: int = 10_000) -> dict:
        """The JSON summary of ``delaysync run --json`` (SPEC §5)."""
        out = {
            "scenario": self.scenario_name,
            "agents": self.n_agents,
            "steps": self.steps,
            "protocol": self.protocol_kind,
            "max_error_final": _num(self.max_error_final),
            "synchronized": bool(self.synchronized),
            "settling_step": self.settling_step,
            "tolerance": self.tolerance,
            "error_bound": self.bound,
            "transient_peak": _num(self.transient_peak),
            "max_path_delay": int(np.max(self.path_delays)),
            "simulate_seconds": self.simulate_seconds,
            "seed": self.seed,
            "engine": self.engine,
            "version": self.version,
            "error_kind": self.error_kind,
            "message": self.message,
        }
        if self.n_agents <= errors_limit:
            out["errors_final"] = {str(lab): _num(v) for lab, v in zip(self.labels, self.errors_final)}
        out.update(self.extra)
        return out


def _num(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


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


ENGINES = ("auto", "numpy", "compiled")
#: bytes per agent to build a generated tree (parent, weights, delays, labels, path delays, temporaries)
TREE_BYTES_PER_AGENT = 200


def estimate_memory(N: int, steps: int, n_state: int, n_ctrl: int, p: int, n_shared: int, max_delay: int,
                    max_protocol_delay: int, record_errors: bool = False, n_recorded: int = 0,
                    engine: str = "numpy") -> int:
    """Peak bytes of a run of the given engine (buffers, states, temporaries, network arrays, recordings).

    ``engine="numpy"``: the time-major engine (ring buffers of max delay + 1 steps for all agents).
    ``engine="compiled"``: the agent-major engine at its smallest block (rings of max delay + 1
    steps for the agents with children); it grows its block only into memory that is free.
    """
    f = 8
    network = 12 * N  # parent, weight, delays, path delays, coefficients, indices
    if engine == "compiled":
        from . import engine_compiled as ec

        D = max(int(max_delay), int(max_protocol_delay))
        q = p + n_shared
        return int(ec.fixed_bytes(N, steps, n_state + n_ctrl, q, n_state, p, record_errors, n_recorded)
                   + ec.ring_bytes(ec.history_rows_bound(N), q, D + 1) + f * network)
    buffers = (max_delay + 1) * (N + 1) * p + (max_protocol_delay + 1) * (N + 1) * n_shared
    per_agent = 3 * (n_state + n_ctrl + p + n_shared) + 6 * (p + n_shared) + 4 * max(n_state, p) + 4
    rec = (steps + 1) * (N if record_errors else 0) + (steps + 1) * n_recorded * (n_state + p)
    ref = (steps + 1) * (n_state + p) * 2
    return int(f * (buffers + N * per_agent + network + rec + ref))


def _memory_error(need: int, limit: int, what: str = "the run") -> MemoryEstimateError:
    return MemoryEstimateError(
        f"simulation: {what} needs about {need / 2**30:.3g} GiB but only {limit / 2**30:.3g} GiB is available"
    )


def estimate_scenario_memory(N: int, steps: int, n_state: int, p: int, max_delay: int, max_protocol_delay: int,
                             n_ctrl: int | None = None, n_shared: int | None = None, engine: str = "auto") -> int:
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
        from . import engine_compiled as ec

        if ec.numba_available():
            run = min(run, estimate_memory(*args, engine="compiled"))
    else:
        run = estimate_memory(*args, engine=engine)
    return int(TREE_BYTES_PER_AGENT * N + run)


def check_scenario_memory(N: int, steps: int, n_state: int, p: int, max_delay: int, max_protocol_delay: int,
                          memory_limit: int | None = None, **kw) -> int:
    """Raise :class:`MemoryEstimateError` (with the estimate) if a generated scenario cannot fit; else its bytes.

    Cheap (no allocation): call it before generating the tree, e.g. for ``agents = 10**9``.
    """
    need = estimate_scenario_memory(N, steps, n_state, p, max_delay, max_protocol_delay, **kw)
    limit = available_memory() if memory_limit is None else memory_limit
    if need > limit:
        raise _memory_error(need, limit, f"a network of {N} agents over {steps} steps")
    return need


def _initial_states(tree: Tree, groups: list[Group], initial, seed, scale: float) -> list[np.ndarray]:
    """Agent states per group: standard normal with ``seed`` (× scale), overridden by label."""
    rng = np.random.default_rng(seed)
    states = [scale * rng.standard_normal((g.index.size, g.agent.n)) for g in groups]
    for lab, vec in (initial or {}).items():
        gi, row = _group_row(groups, _find_label(tree, lab))
        states[gi][row] = as_vector(vec, f"simulation.initial[{str(lab)!r}]", size=groups[gi].agent.n)
    return states


def _group_row(groups: list[Group], i: int) -> tuple[int, int]:
    """(group, row) of internal agent i; each ``g.index`` is sorted, so no per-agent map is built."""
    for gi, g in enumerate(groups):
        row = int(np.searchsorted(g.index, i))
        if row < g.index.size and g.index[row] == i:
            return gi, row
    raise ModelError(f"agent {i} belongs to no model group")  # unreachable: groups cover every agent


def _find_label(tree: Tree, lab, what: str = "simulation.initial") -> int:
    i = tree.find(lab)
    if i is None:
        raise ModelError(f"{what}: node {lab!r} is not in the network")
    return i


def simulate(tree: Tree, protocol, exosystem: Exosystem, steps: int, *, agents=None, initial=None, seed=0,
             history: str = "zero", tolerance: float = 1e-6, record=None, record_errors: bool = False,
             initial_scale: float = 1.0, progress: Callable[[int, int], None] | None = None,
             memory_limit: int | None = None, engine: str = "auto") -> SimulationResult:
    """Simulate the delayed closed loop for ``steps`` steps.

    Parameters
    ----------
    tree : Tree
        The network (any directed spanning tree, any delays).
    protocol : Protocol or HeterogeneousProtocol
        Designed beforehand from the agent models alone.
    exosystem : Exosystem
        The reference generator (homogeneous: the agents' own A and C).
    steps : int
        Horizon T; k = 0 .. T.
    agents : optional
        Heterogeneous: mapping label → Agent, or (models, model_index per internal agent).
    initial : mapping label → state, optional
        Explicit agent states; the others are drawn N(0, initial_scale²) with ``seed``.
    history : {"zero", "initial"}
        What a not-yet-arrived value counts as: zero, or the sender's initial value.
    record : None, "all" or sequence of labels
        Whose state/output trajectories to keep (None: nobody; memory stays O(N)).
    record_errors : bool
        Keep ‖e_i(k)‖ for all agents and steps ((T+1)·N floats).
    progress : callable(k, T), optional
        Called now and then during the run (the CLI draws a progress bar with it).
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise DelaysyncError(f"simulation.steps must be an integer ≥ 0; got {steps!r}")
    steps = int(steps)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise DelaysyncError(f"simulation.seed must be an integer ≥ 0 or None; got {seed!r}")
    if history not in ("zero", "initial"):
        raise DelaysyncError(f"simulation.history must be 'zero' or 'initial'; got {history!r}")
    if not (isinstance(tolerance, (int, float)) and tolerance > 0 and np.isfinite(tolerance)):
        raise DelaysyncError(f"simulation.tolerance must be a positive number; got {tolerance!r}")
    groups = make_groups(tree, protocol, agents)
    hetero = protocol.heterogeneous
    if not hetero:
        exosystem.check_matches(groups[0].agent)
    N = tree.n_agents
    if record == "all":
        rec_idx = np.arange(N)
    elif record is None:
        rec_idx = np.zeros(0, np.int64)
    else:
        rec_idx = np.array([_find_label(tree, lab, "record") for lab in record], dtype=np.int64)

    n_max = max(g.agent.n for g in groups)
    nc_max = max(g.controller.nc for g in groups)
    p = groups[0].agent.p
    nxi = groups[0].controller.n_shared
    for g in groups:
        if g.agent.p != (exosystem.p if hetero else p):
            raise ModelError(f"{g.agent.name}.C has {g.agent.p} outputs; the exosystem has {exosystem.p}")
    if engine not in ENGINES:
        raise DelaysyncError(f"simulation.engine must be one of {', '.join(ENGINES)}; got {engine!r}")
    from . import engine_compiled as ec

    requested = engine
    if engine == "compiled":
        ec.require_numba()
    mem_args = (N, steps, n_max, nc_max, p, nxi, int(tree.delay.max()), int(tree.protocol_delay.max()),
                record_errors, rec_idx.size)
    need = {e: estimate_memory(*mem_args, engine=e) for e in ("numpy", "compiled")}
    limit = available_memory() if memory_limit is None else memory_limit
    if engine == "auto":
        # compiled when numba is there and the run is long enough to amortise loading the kernels
        big = N * (steps + 1) >= ec.AUTO_MIN_AGENT_STEPS
        engine = "compiled" if ec.numba_available() and (big or need["numpy"] > limit) else "numpy"
        if engine == "compiled" and need["compiled"] > limit and need["numpy"] <= limit:
            engine = "numpy"
    if need[engine] > limit:
        raise _memory_error(need[engine], limit)

    X0 = _initial_states(tree, groups, initial, seed, initial_scale)
    # reference: x_r(k) and y_r(k) for k = 0..T, computed once (O(T), not O(N·T))
    with np.errstate(all="ignore"):
        xr = exosystem.trajectory(0, steps + 1)
        yr = xr @ exosystem.C.T
    ref = yr if hetero else xr

    from .engine_numpy import run_time_major

    kw = {}
    if engine == "compiled":
        try:
            ec.prepare(groups, hetero, ref.shape[1])  # generate/compile or load the kernels: start-up, not timed
            runner = ec.run_agent_major
            fixed = need["compiled"] - ec.ring_bytes(ec.history_rows_bound(N), p + nxi, 1 + max(
                int(tree.delay.max()), int(tree.protocol_delay.max())))
            kw["history_budget"] = int(min(ec.DEFAULT_HISTORY_BUDGET, max(0, (limit - fixed) // 2)))
        except DelaysyncError:
            raise
        except Exception as exc:  # pragma: no cover - a broken numba install
            if requested == "compiled":
                raise DelaysyncError(f"engine 'compiled' could not build its kernels: {exc}") from exc
            runner = run_time_major  # the compiled path is optional: numpy gives the same numbers
    else:
        runner = run_time_major
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):  # overflow shows up as a non-finite error and a clear verdict below
        out = runner(tree, groups, X0, xr, yr, steps, hetero, history, rec_idx, record_errors, progress, **kw)
    # allocating (and first-touching) the engine's buffers is start-up: reported apart
    setup = float(out.get("setup_seconds", 0.0))
    secs = time.perf_counter() - t0 - setup

    pd = tree.path_delays
    with np.errstate(all="ignore"):
        bound = analysis.error_bound(tolerance, ref)
    first_complete = int(pd.max())
    sync = analysis.is_synchronized(out["errors_final"], bound)
    settle = analysis.settling_step(out["max_error"], bound, first_complete) if sync else None
    if first_complete > steps:
        msg = (f"the horizon T = {steps} is shorter than the longest path delay {first_complete}: "
               "some agents have no error yet")
    elif not np.isfinite(bound) or not np.all(np.isfinite(out["errors_final"])):
        msg = ("not synchronized: the run overflowed double precision (non-finite reference or errors); "
               "scale down exosystem.x0 or the initial states")
    elif sync:
        msg = f"synchronized: max_i ||e_i(T)|| <= {bound:.3g} from step {settle} on"
    else:
        msg = f"not synchronized: max_i ||e_i(T)|| = {np.nanmax(out['errors_final']):.3g} > {bound:.3g}"
    with np.errstate(all="ignore"):
        peak = float(np.nanmax(out["max_error"])) if np.any(~np.isnan(out["max_error"])) else float("nan")
    return SimulationResult(
        labels=tree.labels, path_delays=pd, steps=steps, error_kind="output" if hetero else "state",
        errors_final=out["errors_final"], max_error=out["max_error"], reference=ref, reference_output=yr,
        tolerance=float(tolerance), bound=bound, synchronized=sync, settling_step=settle, transient_peak=peak,
        simulate_seconds=secs, seed=seed, protocol_kind=protocol.kind, message=msg, errors=out.get("errors"),
        recorded_labels=tuple(tree.labels[i] for i in rec_idx), states=out.get("states"),
        outputs=out.get("outputs"), engine=out.get("engine", "numpy"), extra={"setup_seconds": setup},
    )


def default_record(tree: Tree, limit: int = DEFAULT_RECORD_LIMIT) -> Sequence | str:
    """"all" for small networks, else the root and a handful of the deepest agents."""
    if tree.n_agents <= limit:
        return "all"
    deepest = np.argsort(tree.path_delays)[-(limit - 1):]
    return [tree.labels[0]] + [tree.labels[i] for i in deepest if i != 0]
