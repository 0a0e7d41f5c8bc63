"""The simulator: one entry point for every protocol in the generic form.

The exosystem is node 0 (the root's parent): its output is y_r and its shared variable is 0,
so the root and every other agent go through one code path (paper eqs. (zetabar2), (add_1)).
Delayed signals come from ring buffers of length max(κ)+1 and max(κ̂)+1, so memory is
O(N · max delay), never O(N · T) unless trajectories are asked for. :func:`simulate` checks the
options, pairs agents with their controllers, picks an engine from the registry within the
memory available, runs it and judges the run (:func:`delaysync.analysis.verdict`) against the
network's information horizon and ρ_network, so that no longer run can overturn the verdict.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .._validate import as_float, as_int, as_vector
from ..analysis import verdict
from ..analysis.cascade import CascadeCertificate, hop_gain, rho_network
from ..analysis.horizon import HorizonInfo, Prediction, information_horizon, predict
from ..closedloop import Group, make_groups
from ..errors import DelaysyncError, ModelError
from ..models import Exosystem
from ..network import Tree
from . import engines, memory
from .engines import EngineInput, EngineOutput, compiled_memory
from .links import Links, error_floor
from .result import SimulationResult

__all__ = ["simulate", "initial_states", "default_record", "DEFAULT_RECORD_LIMIT"]

DEFAULT_RECORD_LIMIT = 50  #: "all" trajectories are recorded by default only up to this many agents


@dataclass(frozen=True)
class _Options:
    steps: int
    seed: int | None
    history: str
    tolerance: float


def _check_options(steps, seed, history, tolerance) -> _Options:
    steps = as_int(steps, "simulation.steps", low=0)
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise DelaysyncError(f"simulation.seed must be an integer ≥ 0 or None; got {seed!r}")
        seed = as_int(seed, "simulation.seed", low=0)
    if history not in ("zero", "initial"):
        raise DelaysyncError(f"simulation.history must be 'zero' or 'initial'; got {history!r}")
    return _Options(steps, seed, history, as_float(tolerance, "simulation.tolerance", positive=True))


def _find_label(tree: Tree, lab, what: str = "simulation.initial") -> int:
    i = tree.find(lab)
    if i is None:
        raise ModelError(f"{what}: node {lab!r} is not in the network")
    return i


def _group_row(groups: list[Group], i: int) -> tuple[int, int]:
    """(group, row) of internal agent i; each ``g.index`` is sorted, so no per-agent map is built."""
    for gi, g in enumerate(groups):
        row = int(np.searchsorted(g.index, i))
        if row < g.index.size and g.index[row] == i:
            return gi, row
    raise ModelError(f"agent {i} belongs to no model group")  # unreachable: groups cover every agent


def initial_states(tree: Tree, groups: list[Group], initial=None, seed=0, scale: float = 1.0) -> list[np.ndarray]:
    """Agent states per group: standard normal with ``seed`` (× scale), overridden by label."""
    rng = np.random.default_rng(seed)
    with np.errstate(over="ignore"):  # a huge scale overflows to inf: the run's verdict says "overflow"
        states = [scale * rng.standard_normal((g.index.size, g.agent.n)) for g in groups]
    for lab, vec in (initial or {}).items():
        gi, row = _group_row(groups, _find_label(tree, lab))
        states[gi][row] = as_vector(vec, f"simulation.initial[{str(lab)!r}]", size=groups[gi].agent.n)
    return states


def _record_indices(tree: Tree, record) -> np.ndarray:
    if record == "all":
        return np.arange(tree.n_agents)
    if record is None:
        return np.zeros(0, np.int64)
    return np.array([_find_label(tree, lab, "record") for lab in record], dtype=np.int64)


def _memory_spec(
    tree: Tree, groups: list[Group], steps: int, record_errors: bool, n_rec: int, jitter: int = 0, root_ring=False
):
    """The run's sizes; non-ideal links keep ``jitter`` (their hi) more samples in every ring.

    The ideal engines look the root's input y_r(k − κ_1r) up in the exosystem's trajectory, so
    κ_1r sizes no ring (``root_ring=False``); the engines for non-ideal links still ring it.
    """
    first = 0 if root_ring else 1
    return engines.MemorySpec(
        tree.n_agents,
        steps,
        max(g.agent.n for g in groups),
        max(g.controller.nc for g in groups),
        groups[0].agent.p,
        groups[0].controller.n_shared,
        int(tree.delay[first:].max(initial=0)) + jitter,
        int(tree.protocol_delay[first:].max(initial=0)) + jitter,
        record_errors,
        n_rec,
    )


def _choose_engine(engine: str, spec, limit: int, state=None) -> tuple[str, dict]:
    """The engine to run within ``limit`` bytes, and the estimates; numba is looked for only if needed.

    A continued run (``state``) takes the engine of the run it continues (engines differ in the last bit).
    """
    if engine not in engines.ENGINES:
        raise DelaysyncError(f"simulation.engine must be one of {', '.join(engines.ENGINES)}; got {engine!r}")
    if state is not None:
        if engine not in ("auto", state.engine):
            raise DelaysyncError(f"resume_from: the run was made by the {state.engine} engine, not {engine!r}")
        engine = state.engine
    if engine == "compiled":
        engines.get_engine("compiled").require_numba()
    need = {e: engines.estimate_memory(e, spec) for e in ("numpy", "compiled")}
    if engine == "auto":
        # compiled when numba is there and the run is long enough to amortise loading the kernels; the
        # size alone decides, not whether kernels are loaded already, so a call gives the same numbers in
        # any process (the rule: delaysync.simulation.engines)
        big = spec.N * (spec.steps + 1) >= engines.AUTO_MIN_AGENT_STEPS
        engine = "compiled" if (big or need["numpy"] > limit) and engines.compiled_available() else "numpy"
        if engine == "compiled" and need["compiled"] > limit and need["numpy"] <= limit:
            engine = "numpy"
    if need[engine] > limit:
        raise memory.memory_error(need[engine], limit)
    return engine, need


def _engine_module(name: str, links: Links | None):
    """The engine module: the ideal one, or its variant for non-ideal links."""
    return engines.get_engine(name) if links is None or links.ideal else engines.get_links_engine(name)


def _compiled_options(groups, hetero: bool, nsig: int, spec, need: int, limit: int, links=None) -> dict:
    """Build the kernels (start-up, not timed) and the ring budget left by ``limit``."""
    ec = _engine_module("compiled", links)
    ec.prepare(groups, hetero, nsig, *([] if links is None or links.ideal else [links]))
    D = max(spec.max_delay, spec.max_protocol_delay)
    rings = compiled_memory.ring_bytes(compiled_memory.history_rows_bound(spec.N), spec.p + spec.n_shared, 1 + D)
    return {"history_budget": int(min(compiled_memory.DEFAULT_HISTORY_BUDGET, max(0, (limit - (need - rings)) // 2)))}


def _run_engine(name: str, requested: str, inp: EngineInput, spec, need: dict, limit: int) -> EngineOutput:
    options = {}
    if name == "compiled":
        try:
            nsig = inp.reference.shape[1]
            options = _compiled_options(inp.groups, inp.hetero, nsig, spec, need["compiled"], limit, inp.links)
        except DelaysyncError:
            raise
        except Exception as exc:  # pragma: no cover - a broken numba install
            if requested == "compiled":
                raise DelaysyncError(f"engine 'compiled' could not build its kernels: {exc}") from exc
            name = "numpy"  # the compiled path is optional: numpy gives the same numbers
    with np.errstate(all="ignore"):  # overflow shows up as a non-finite error and a clear verdict
        return _engine_module(name, inp.links).run(inp, **options)


def _check_outputs(groups: list[Group], exosystem: Exosystem, hetero: bool) -> None:
    p = groups[0].agent.p
    if not hetero:
        exosystem.check_matches(groups[0].agent)
    for g in groups:
        if g.agent.p != (exosystem.p if hetero else p):
            raise ModelError(f"{g.agent.name}.C has {g.agent.p} outputs; the exosystem has {exosystem.p}")


@dataclass(frozen=True)
class _Judged:
    verdict: object
    horizon: HorizonInfo
    cascade: CascadeCertificate
    prediction: Callable[[], Prediction | None]  #: computed when asked for (a sweep never asks)


def _prediction(groups, cascade, horizon: HorizonInfo, max_error: np.ndarray, bound: float) -> Prediction | None:
    """The certificate's prediction of the settling step and transient (None when ρ ∉ (0, 1) or no error yet)."""
    rho = cascade.rho_network
    early = max_error[: horizon.max_path_delay + 1]
    if not (0.0 < rho < 1.0 and np.isfinite(bound) and bound > 0 and np.any(np.isfinite(early))):
        return None
    e0 = float(np.nanmax(early))
    if not (np.isfinite(e0) and e0 > 0):
        return None
    g = groups[cascade.worst_model]
    gain = hop_gain(g.agent, g.controller, cascade.worst_coefficient)
    return predict(rho, horizon.depth, horizon.horizon, bound, e0, gain, horizon.max_path_delay)


def _judge(tree: Tree, groups: list[Group], out: EngineOutput, reference: np.ndarray, tolerance: float) -> _Judged:
    """The verdict against the information horizon and the settling window from ρ_network."""
    hinfo = information_horizon(tree)
    cascade = rho_network(tree, groups)
    v = verdict(
        out.errors_final, out.max_error, reference, tolerance, tree.path_delays, horizon=hinfo, rho=cascade.rho_network
    )
    return _Judged(v, hinfo, cascade, functools.partial(_prediction, groups, cascade, hinfo, out.max_error, v.bound))


def _make_result(tree, protocol, opt, inp: EngineInput, out: EngineOutput, j: _Judged, secs, rec_idx, yr):
    """The SimulationResult of a judged run."""
    v = j.verdict
    return SimulationResult(
        labels=tree.labels,
        path_delays=tree.path_delays,
        steps=opt.steps,
        error_kind="output" if inp.hetero else "state",
        errors_final=out.errors_final,
        max_error=out.max_error,
        reference=inp.reference,
        reference_output=yr,
        tolerance=v.tolerance,
        bound=v.bound,
        synchronized=v.synchronized,
        settling_step=v.settling_step,
        transient_peak=v.transient_peak,
        simulate_seconds=secs,
        seed=opt.seed,
        protocol_kind=protocol.kind,
        message=v.message,
        errors=out.errors,
        recorded_labels=tuple(tree.labels[i] for i in rec_idx),
        states=out.states,
        outputs=out.outputs,
        engine=out.engine,
        extra={"setup_seconds": out.setup_seconds},
        verdict=v,
        horizon_info=j.horizon,
        rho_network=j.cascade.rho_network,
        prediction_source=j.prediction,
    )


def simulate(
    tree: Tree,
    protocol,
    exosystem: Exosystem,
    steps: int,
    *,
    agents=None,
    initial=None,
    seed=0,
    history: str = "zero",
    tolerance: float = 1e-6,
    record=None,
    record_errors: bool = False,
    initial_scale: float = 1.0,
    progress: Callable[[int, int], None] | None = None,
    memory_limit: int | None = None,
    engine: str = "auto",
    links=None,
    keep_state: bool = False,
    resume_from=None,
) -> SimulationResult:
    """Simulate the delayed closed loop for ``steps`` steps.

    Parameters
    ----------
    tree : Tree
        The network (any directed spanning tree, any delays).
    protocol : HomogeneousProtocol or HeterogeneousProtocol
        Designed beforehand from the agent models alone.
    exosystem : Exosystem
        The reference generator (homogeneous: the agents' own A and C, paper eq. (5)).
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
    memory_limit : int, optional
        Bytes the run may use (default: the memory available now).
    engine : {"auto", "numpy", "compiled"}
        "auto": compiled when numba is available and N·(T + 1) ≥
        :data:`~delaysync.simulation.engines.AUTO_MIN_AGENT_STEPS` (or the numpy engine would not fit
        in ``memory_limit``), numpy otherwise; a continued run keeps its engine. The choice depends on
        the problem and the installation only, never on what the process ran before, so the same call
        gives the same numbers in any process (the engines agree to rounding, not bit for bit).
    links : Links or dict, optional
        Non-ideal links (jitter, loss; :mod:`delaysync.simulation.links`): adds ``error_floor`` and
        ``best_lag_error``. Zero jitter and loss run the ideal path, bitwise.
    keep_state : bool
        Keep the engine's state at T in ``result.engine_state`` (O(N · max delay) memory), so that
        a longer horizon can continue from it instead of starting again from k = 0.
    resume_from : EngineState, optional
        ``engine_state`` of an earlier run of the same network, protocol, exosystem, seed and
        history with a shorter horizon: this run continues it from its last step to ``steps``, with
        the same engine, and gives bit for bit what one run to ``steps`` gives (initial states are
        the state's; recordings are refused, they would cover only the continued steps).
    """
    opt = _check_options(steps, seed, history, tolerance)
    lk = None if links is None else Links.from_table(links)
    groups = make_groups(tree, protocol, agents)
    hetero = protocol.heterogeneous
    _check_outputs(groups, exosystem, hetero)
    rec_idx = _record_indices(tree, record)
    ideal = lk is None or lk.ideal
    _check_resume(resume_from, opt.steps, ideal, record_errors or rec_idx.size > 0, keep_state)
    spec = _memory_spec(tree, groups, opt.steps, record_errors, rec_idx.size, 0 if ideal else lk.hi, not ideal)
    limit = memory.available_memory() if memory_limit is None else memory_limit
    name, need = _choose_engine(engine, spec, limit, resume_from)
    X0 = initial_states(tree, groups, initial, opt.seed, initial_scale) if resume_from is None else None
    xr, yr = _reference(exosystem, opt.steps)
    inp = EngineInput(
        tree, groups, X0, xr, yr, opt.steps, hetero, opt.history, rec_idx, record_errors, progress, lk,
        resume_from, bool(keep_state),
    )  # fmt: skip
    t0 = time.perf_counter()
    out = _run_engine(name, engine, inp, spec, need, limit)
    secs = time.perf_counter() - t0 - out.setup_seconds  # allocating the engine's buffers is start-up
    j = _judge(tree, groups, out, inp.reference, opt.tolerance)
    res = _make_result(tree, protocol, opt, inp, out, j, secs, rec_idx, yr)
    res.engine_state = out.state
    return res if lk is None else _with_links(res, lk, out)


def _outputs(C: np.ndarray, xr: np.ndarray) -> np.ndarray:
    """C x_r(k) for every k, each sum left to right (no blocked matrix product, whose rounding depends on sizes)."""
    yr = np.zeros((xr.shape[0], C.shape[0]))
    for j in range(C.shape[0]):
        for i in range(C.shape[1]):
            if C[j, i] != 0.0:
                yr[:, j] += C[j, i] * xr[:, i]
    return yr


#: the longest x_r, y_r computed per exosystem (a sweep's trials share one; trajectories are prefixes)
_REFERENCES: dict = {}


def _reference(exosystem: Exosystem, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """x_r(k), y_r(k) for k = 0..T, computed once (O(T), not O(N·T)) and reused by later runs.

    :meth:`Exosystem.trajectory` iterates x_r(k + 1) = A x_r(k) from x_r(0), so a shorter horizon's
    trajectory is a prefix of a longer one's, bit for bit; y_r = C x_r is summed elementwise in a
    fixed order, so each y_r(k) is the same bits whatever the length it was computed with.
    """
    key = (exosystem.A.tobytes(), exosystem.C.tobytes(), np.asarray(exosystem.x0, float).tobytes(), exosystem.A.shape)
    have = _REFERENCES.get(key)
    if have is None or have[0].shape[0] < steps + 1:
        with np.errstate(all="ignore"):
            xr = exosystem.trajectory(0, max(steps + 1, 2 * (0 if have is None else have[0].shape[0])))
            have = (xr, _outputs(exosystem.C, xr))
        if len(_REFERENCES) >= 8:
            _REFERENCES.clear()
        _REFERENCES[key] = have
    return have[0][: steps + 1].copy(), have[1][: steps + 1].copy()


def _check_resume(state, steps: int, ideal: bool, records: bool, keep: bool) -> None:
    """Refuse what a continuation cannot do: another horizon order, links, recordings."""
    if (keep or state is not None) and not ideal:
        raise DelaysyncError("keep_state/resume_from: continuing a run is for ideal links only")
    if state is None:
        return
    if not isinstance(state, engines.EngineState):
        raise DelaysyncError(f"resume_from must be a result's engine_state; got {type(state).__name__}")
    if not state.step < steps:
        raise DelaysyncError(f"resume_from: simulation.steps ({steps}) must exceed the state's step ({state.step})")
    if records:
        raise DelaysyncError("resume_from: recordings (record, record_errors) would cover only the continued steps")


def _with_links(res: SimulationResult, links: Links, out: EngineOutput) -> SimulationResult:
    """Add ``error_floor``, ``best_lag_error`` (the max over agents at T) and the links table to the result.

    On non-ideal links an unsynchronized run's message gives the floor rather than a plain "not synchronized".
    """
    best = out.extra.pop("best_lag_errors", None)
    best = res.errors_final if best is None else best  # ideal links: the window is the nominal lag alone
    floor = error_floor(res.max_error)
    worst = float(np.nanmax(best)) if np.any(np.isfinite(best)) else float("nan")
    res.error_floor, res.best_lag_errors = floor, np.asarray(best)
    res.extra.update(error_floor=_finite(floor), best_lag_error=_finite(worst), links=links.to_dict())
    if not links.ideal and not res.synchronized and np.isfinite(floor):
        res.message = (
            f"non-ideal links (jitter {list(links.jitter)}, loss {links.loss:g}): steady-state error floor "
            f"{floor:.3g} (max over the last quarter), best-lag error at T {worst:.3g}, bound {res.bound:.3g}"
        )
    return res


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def default_record(tree: Tree, limit: int = DEFAULT_RECORD_LIMIT) -> Sequence | str:
    """ "all" for small networks, else the root and a handful of the deepest agents."""
    if tree.n_agents <= limit:
        return "all"
    deepest = np.argsort(tree.path_delays)[-(limit - 1) :]
    return [tree.labels[0]] + [tree.labels[i] for i in deepest if i != 0]
