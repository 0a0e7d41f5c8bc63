"""The simulator: one entry point for every protocol in the generic form.

The exosystem is node 0 (the root's parent): its output is y_r and its shared variable is 0,
so the root and every other agent go through one code path (paper eqs. (zetabar2), (add_1)).
Delayed signals come from ring buffers of length max(κ)+1 and max(κ̂)+1, so memory is
O(N · max delay), never O(N · T) unless trajectories are asked for. :func:`simulate` checks the
options, pairs agents with their controllers, picks an engine from the registry within the
memory available, runs it and judges the run (:func:`delaysync.analysis.verdict`) against the
network's information horizon and ρ_network, so that no longer run can overturn the verdict:
``unstable`` whenever a certificate condition fails (ρ_network ≥ 1), and, when the bound holds at
T but not yet for a whole settling window, a look-ahead continuation decides it (at most T more
steps). ``steps="auto"`` continues the run from its state until the verdict is decided, up to a
cap derived from the certificate (:func:`delaysync.analysis.horizon.auto_cap`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from .._docstrings import shared_sections
from .._progress import as_callback
from .._validate import as_float, as_int, as_vector, models_keyword, require_protocol, require_type
from ..closedloop import Group, make_groups
from ..errors import DelaysyncError, ModelError
from ..models import Exosystem
from ..network import Tree
from ..network.counter import CounterTree
from . import engines, memory
from . import recipe as recipe_runs
from .auto import LOOK_AHEAD_FACTOR, continue_undecided, decide_by_longer_run, simulate_auto
from .engines import EngineInput, EngineOutput, compiled_memory
from .engines.base import check_state
from .judge import finite as _finite
from .judge import judge as _judge
from .judge import make_result as _make_result
from .judge import predicted_floor as _predicted_floor
from .judge import with_links as _with_links
from .labels import find_label as _find_label
from .labels import group_row as _group_row
from .links import Links, aligned_tree, effective_jitter
from .records import DEFAULT_RECORD_LIMIT, default_record, readable_subset, record_indices
from .result import SimulationResult

__all__ = [
    "simulate",
    "initial_states",
    "default_record",
    "readable_subset",
    "DEFAULT_RECORD_LIMIT",
    "LOOK_AHEAD_FACTOR",
]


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


def initial_states(tree: Tree, groups: list[Group], initial=None, seed=0, scale: float = 1.0) -> list[np.ndarray]:
    """Agent states per group: standard normal with ``seed`` (× scale), overridden by label."""
    rng = np.random.default_rng(seed)
    states = [rng.standard_normal((g.index.size, g.agent.n)) for g in groups]
    if scale != 1.0:  # in place (the same products): no second N × n array
        with np.errstate(over="ignore"):  # a huge scale overflows to inf: the run's verdict says "overflow"
            for x in states:
                np.multiply(x, scale, out=x)
    for lab, vec in (initial or {}).items():
        gi, row = _group_row(groups, _find_label(tree, lab))
        states[gi][row] = as_vector(vec, f"simulation.initial[{str(lab)!r}]", size=groups[gi].agent.n)
    return states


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


#: engine="auto" with jittered links: the numpy engine scans the window every step for every link,
#: (T + 1)·min(hi, T) vectorised steps (≈ 20 µs each); beyond this many the compiled engine is faster.
AUTO_MIN_JITTER_STEPS = 50_000


def _choose_engine(
    engine: str, spec, limit: int, state=None, jitter_steps: int = 0, subtree_ok: bool = False
) -> tuple[str, dict]:
    """The engine to run within ``limit`` bytes, and the estimates; numba is looked for only if needed.

    A continued run (``state``) takes the engine of the run it continues (engines differ in the last bit).
    ``subtree_ok``: the subtree engine can take the run (ideal links, no continuation), so ``auto``
    prefers it to the compiled engine for large trees.
    """
    if engine not in engines.ENGINES:
        raise DelaysyncError(f"simulation.engine must be one of {', '.join(engines.ENGINES)}; got {engine!r}")
    if state is not None:
        if engine not in ("auto", state.engine):
            raise DelaysyncError(f"resume_from: the run was made by the {state.engine} engine, not {engine!r}")
        engine = state.engine
    if engine in ("compiled", "subtree"):
        engines.get_engine("compiled").require_numba()
    need = {e: engines.estimate_memory(e, spec) for e in ("numpy", "compiled", "subtree")}
    if engine == "auto":
        # compiled when numba is there and the run is long enough to amortise loading the kernels; the
        # size alone decides, not whether kernels are loaded already, so a call gives the same numbers in
        # any process (the rule: delaysync.simulation.engines)
        big = spec.N * (spec.steps + 1) >= engines.AUTO_MIN_AGENT_STEPS or jitter_steps >= AUTO_MIN_JITTER_STEPS
        engine = "compiled" if (big or need["numpy"] > limit) and engines.compiled_available() else "numpy"
        if engine == "compiled" and need["compiled"] > limit and need["numpy"] <= limit:
            engine = "numpy"
        if need[engine] > limit and need["subtree"] <= limit and engines.compiled_available() and state is None:
            engine = "subtree"  # the compiled kernels in preorder pieces: a few dozen bytes per agent
        large = spec.N >= engines.AUTO_SUBTREE_MIN_AGENTS
        if engine == "compiled" and subtree_ok and large and need["subtree"] <= limit:
            engine = "subtree"  # the same bits; pieces planned while the kernels run, less memory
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
    t_load = time.perf_counter()
    if name == "subtree":  # the lane kernels, whatever DELAYSYNC_KERNEL says (loading them is start-up)
        engines.get_engine("subtree").prepare(inp.groups, inp.hetero, inp.reference.shape[1])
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
    load = time.perf_counter() - t_load  # loading the kernels is start-up (numba's caches), not simulation
    with np.errstate(all="ignore"):  # overflow shows up as a non-finite error and a clear verdict
        out = _engine_module(name, inp.links).run(inp, **options)
    out.setup_seconds += load
    return out


def _engine_of(state) -> str | None:
    return state.engine if isinstance(state, engines.EngineState) else None


def _kernel_groups(groups: list[Group], X0, protocol, pool) -> tuple[list[Group], list | None]:
    """The groups (and initial states) the compiled engine gets: with a model pool ``pool = (models,
    model_index)``, one group per model of the pool, empty ones included, so every run over one pool (a
    sweep's trials, whatever models a trial's dealing leaves out) loads one kernel module instead of
    compiling one per subset.

    The kernel's code per group does not depend on the other groups, and an empty group runs no agent,
    so the numbers are the same to the last bit. The verdict and the certificate keep ``groups``.
    """
    if not (protocol.heterogeneous and isinstance(pool, tuple) and len(pool) == 2):
        return groups, X0
    models, which = pool
    if len(groups) == len(models):
        return groups, X0
    which = np.asarray(which, dtype=np.int64)
    present = iter(range(len(groups)))  # make_groups keeps the pool's order
    out, x0 = [], []
    for k, a in enumerate(models):
        idx = np.flatnonzero(which == k)
        out.append(Group(a, protocol.controller_for(a), idx))
        if X0 is not None:
            x0.append(X0[next(present)] if idx.size else np.zeros((0, a.n)))
    return out, (x0 if X0 is not None else None)


def _check_outputs(groups: list[Group], exosystem: Exosystem, hetero: bool) -> None:
    p = groups[0].agent.p
    if not hetero:
        exosystem.check_matches(groups[0].agent)
    for g in groups:
        if g.agent.p != (exosystem.p if hetero else p):
            raise ModelError(f"{g.agent.name}.C has {g.agent.p} outputs; the exosystem has {exosystem.p}")


#: the parameters of :func:`simulate` (numpydoc), kept out of its body so the function reads as its dispatch
_SIMULATE_DOCS = {
    "SIMULATE_PARAMETERS": """Parameters
----------
tree : Tree
    The network (any directed spanning tree, any delays).
protocol : HomogeneousProtocol or HeterogeneousProtocol
    Designed beforehand from the agent models alone.
exosystem : Exosystem
    The reference generator (homogeneous: the agents' own A and C, paper eq. (5)).
steps : int or "auto"
    Horizon T; k = 0 .. T. ``"auto"``: run until the verdict is decided (synchronized,
    round-off, unstable or overflow; :attr:`Verdict.decided`), continuing the run from its
    state (``keep_state``/``resume_from``, bit for bit one run) from the shortest horizon that
    could decide, max(H, max κ_ir) + max(10, depth + 1), towards the verdict's
    ``steps_needed``, but never past the cap :func:`~delaysync.analysis.horizon.auto_cap`:
    max(H, max κ_ir) + 4 · (k + w), with k the steps a Jordan chain of order depth needs to
    decay at the rate ρ_network from the transient peak (the larger of the one seen and the
    certificate's estimate initial error · hop_gain^depth) to the bound, and w the settling
    window at that peak; at most 10⁷ steps. ``result.steps`` is the horizon reached and
    ``result.extra["steps_auto"]`` holds the cap. Ideal links only. With recordings the run
    is made once more from k = 0 to that horizon, recording.
models : optional
    Heterogeneous: mapping label → Agent, or (models, model_index per internal agent).
    (``agents=``, its name until 0.3, still works with a DeprecationWarning; removed in 0.4.)
initial : mapping label → state, optional
    Explicit agent states; the others are drawn N(0, initial_scale²) with ``seed``.
history : {"zero", "initial"}
    What a not-yet-arrived value counts as: zero, or the sender's initial value.
record : "auto", None, "all" or sequence of labels
    Whose trajectories to keep. "auto": all up to 50 agents, else the root, the deepest and a
    few between (:func:`readable_subset`, ≤ 32 MB; none when resuming); None: nobody.
record_errors : bool
    Keep ‖e_i(k)‖ for all agents and steps ((T+1)·N floats).
progress : callable(k, T) or True, optional
    Called now and then; ``True``: a ``tqdm.auto`` bar (Jupyter or terminal; extra ``progress``).
memory_limit : int, optional
    Bytes the run may use (default: the memory available now).
engine : {"auto", "numpy", "compiled"}
    "auto": compiled when numba is available and N·(T + 1) ≥
    :data:`~delaysync.simulation.engines.AUTO_MIN_AGENT_STEPS` (or the numpy engine would not fit
    in ``memory_limit``), numpy otherwise; a continued run keeps its engine. The choice depends on
    the problem and the installation only, never on what the process ran before, so the same call
    gives the same numbers in any process (the engines agree to rounding, not bit for bit).
links : Links or dict, optional
    Non-ideal links (jitter, loss, ``packets``, ``align``; :mod:`delaysync.simulation.links`):
    adds ``error_floor``, ``error_floor_by_depth``, ``best_lag_error`` and ``path_delay_rule``.
    Zero jitter and loss run the ideal path, bitwise; ``align`` runs on the aligned tree
    (κ = κ̂ := max(κ, κ̂), path delays κ_1r + Σ max(κ, κ̂)), whose path delays the result has.
keep_state : bool
    Keep the engine's state at T in ``result.engine_state`` (O(N · max delay) memory), so that
    a longer horizon can continue from it instead of starting again from k = 0.
resume_from : EngineState, optional
    ``engine_state`` of an earlier run of the same network, protocol, exosystem, seed and
    history with a shorter horizon: this run continues it from its last step to ``steps``, with
    the same engine, and gives bit for bit what one run to ``steps`` gives (initial states are
    the state's; recordings are refused, they would cover only the continued steps).
look_ahead : bool
    When the bound holds at T, T is past the information horizon, but the bound has not yet
    held for the whole settling window (the verdict would be ``not_settled``), continue the
    run (from its state with ``keep_state``, else once more from k = 0, without recordings) to
    max(s, H) + window — at most T more steps — and give the verdict that decides: the
    reported horizon, errors and recordings stay those of T. False: judge [0, T] alone.

scheduler : str or dask Client, optional
    Spread this one run over a Dask cluster (:mod:`delaysync.simulation.distributed`): an
    address, ``"local:W"`` (a LocalCluster of W workers, started and closed here) or a Client.
    The tree is cut into subtrees, one task each; the results are bitwise those of one process
    (engine ``subtree``). Ideal links only; no ``keep_state``/``resume_from``.
"""
}


@shared_sections(_SIMULATE_DOCS)
def simulate(
    tree: Tree,
    protocol,
    exosystem: Exosystem,
    steps: int,
    *,
    models=None,
    initial=None,
    seed=0,
    history: str = "zero",
    tolerance: float = 1e-6,
    record="auto",
    record_errors: bool = False,
    initial_scale: float = 1.0,
    progress: Callable[[int, int], None] | bool | None = None,
    memory_limit: int | None = None,
    engine: str = "auto",
    links=None,
    keep_state: bool = False,
    resume_from=None,
    look_ahead: bool = True,
    scheduler=None,
    agents=None,
) -> SimulationResult:
    """Simulate the delayed closed loop for ``steps`` steps (or until its verdict is decided).

    {SIMULATE_PARAMETERS}

    Returns
    -------
    SimulationResult
        ``verdict.status`` is ``unstable`` whenever a certificate condition fails
        (ρ_network ≥ 1), whatever the errors at T.

    Examples
    --------
    >>> import delaysync as ds
    >>> sc = ds.load_scenario("paper-ex1-case1")  # its agent, tree and exosystem
    >>> ds.simulate(ds.path_tree(5, delay=2), ds.design(sc.agent), sc.exosystem, steps=400).verdict.status
    'synchronized'
    """
    models = models_keyword("simulate", models, agents)
    o = _RunOptions(
        models,
        initial,
        seed,
        history,
        tolerance,
        record,
        record_errors,
        initial_scale,
        progress,
        links,
        keep_state,
        resume_from,
    )
    if scheduler is not None:
        return _simulate_distributed(scheduler, tree, protocol, exosystem, steps, o, look_ahead)
    if isinstance(tree, CounterTree):  # one process: the whole tree, built here
        tree, models = recipe_runs.built(tree, protocol, o.models, steps)
        o = dataclasses.replace(o, models=models)
    _check_arguments(tree, protocol, exosystem, initial)
    # what every continuation of this run (look-ahead, "auto" segments) passes on unchanged
    args = {k: getattr(o, k) for k in ("models", "initial", "seed", "history", "tolerance", "initial_scale", "links")}
    args["memory_limit"] = memory_limit
    if isinstance(steps, str) and steps == "auto":
        auto = (record, record_errors, progress, engine, keep_state, resume_from)
        return simulate_auto(simulate, tree, protocol, exosystem, args, *auto)
    return _simulate_steps(tree, protocol, exosystem, steps, args, o, engine=engine, look_ahead=look_ahead)


@dataclass(frozen=True)
class _RunOptions:
    """The keyword arguments of :func:`simulate` that both of its paths (one machine, a cluster) take."""

    models: object
    initial: object
    seed: object
    history: str
    tolerance: float
    record: object
    record_errors: bool
    initial_scale: float
    progress: object
    links: object
    keep_state: bool
    resume_from: object


def _simulate_steps(tree, protocol, exosystem, steps, args: dict, o: _RunOptions, *, engine, look_ahead):
    """:func:`simulate` over an integer horizon on one machine; ``args``: what a continuation passes on."""
    memory_limit = args["memory_limit"]
    opt = _check_options(steps, o.seed, o.history, o.tolerance)
    progress = as_callback(o.progress, "steps")
    lk = None if o.links is None else Links.from_table(o.links)
    nominal = tree
    if lk is not None and lk.align:  # paired by send step: the links act as κ = κ̂ := max(κ, κ̂)
        tree = aligned_tree(tree)
    groups, hetero, rec_idx = _groups(tree, protocol, exosystem, o, opt.steps, o.resume_from is not None)
    ideal = lk is None or lk.ideal
    # a compiled run's state is laid out for its engine groups (the whole model pool: _kernel_groups)
    sgroups = _kernel_groups(groups, None, protocol, o.models)[0] if _engine_of(o.resume_from) == "compiled" else groups
    _check_resume(o.resume_from, opt.steps, ideal, o.record_errors or rec_idx.size > 0, o.keep_state, tree, sgroups)
    spec = _memory_spec(tree, groups, opt.steps, o.record_errors, rec_idx.size, 0 if ideal else lk.hi, not ideal)
    limit = memory.available_memory() if memory_limit is None else memory_limit
    jit = 0 if ideal else (opt.steps + 1) * effective_jitter(lk, opt.steps)
    subtree_ok = ideal and not o.keep_state and o.resume_from is None  # record_indices: each agent once
    name, need = _choose_engine(engine, spec, limit, o.resume_from, jit, subtree_ok)
    if name == "subtree" and not ideal:
        raise DelaysyncError("simulation.engine: 'subtree' runs ideal links only ([links] with jitter or loss)")
    X0 = initial_states(tree, groups, o.initial, opt.seed, o.initial_scale) if o.resume_from is None else None
    xr, yr = _reference(exosystem, opt.steps)
    egroups, eX0 = _kernel_groups(groups, X0, protocol, o.models) if name == "compiled" else (groups, X0)
    inp = EngineInput(
        tree,
        egroups,
        eX0,
        xr,
        yr,
        opt.steps,
        hetero,
        opt.history,
        rec_idx,
        o.record_errors,
        progress,
        lk,
        o.resume_from,
        bool(o.keep_state),
        None if lk is None else -(-3 * opt.steps // 4),
        nominal if lk is not None and lk.align else None,
    )
    t0 = time.perf_counter()
    out = _run_engine(name, engine, inp, spec, need, limit)
    secs = time.perf_counter() - t0 - out.setup_seconds  # allocating the engine's buffers is start-up
    j = _judge(tree, groups, out, inp.reference, opt.tolerance, protocol)
    if look_ahead and ideal and j.verdict.status == "not_settled":
        v = continue_undecided(simulate, j.verdict, opt.steps, out, (tree, protocol, exosystem), args)
        j = dataclasses.replace(j, verdict=v)
    res = _make_result(tree, protocol, opt, inp, out, j, secs, rec_idx, yr)
    if lk is None:
        return res
    res = _with_links(res, lk, out, tree)
    res.extra["predicted_error_floor"] = _finite(
        _predicted_floor(tree, groups, lk, xr, yr, opt.steps, hetero, exosystem)
    )
    return res


def _groups(tree, protocol, exosystem, o: _RunOptions, steps: int, resuming: bool):
    """The agents' groups (checked against the exosystem), whether errors are on outputs, the recorded agents."""
    groups = make_groups(tree, protocol, o.models)
    hetero = protocol.heterogeneous
    _check_outputs(groups, exosystem, hetero)
    rec_idx = record_indices(tree, o.record, steps, max(g.agent.n for g in groups), resuming)
    return groups, hetero, rec_idx


def _simulate_distributed(scheduler, tree, protocol, exosystem, steps, o: _RunOptions, look_ahead: bool = True):
    """:func:`simulate` with ``scheduler``: options checked and the cluster reached before any work.

    A ``not_settled`` verdict is decided as one process decides it (:func:`.auto.continue_undecided`):
    by a longer run on the same cluster — run afresh, since no engine state leaves the workers; its
    errors are bit for bit those of a continuation.
    """
    from . import distributed

    what = scheduler.what if isinstance(scheduler, distributed.LocalRun) else "scheduler"
    distributed.parse_scheduler(scheduler, what)  # local:0, '' and the like: before connecting
    opt = _check_options(steps, o.seed, o.history, o.tolerance)
    lk = None if o.links is None else Links.from_table(o.links)
    if not (lk is None or lk.ideal) or o.keep_state or o.resume_from is not None:
        raise DelaysyncError(f"{what}: a distributed run takes ideal links and no keep_state/resume_from")
    conn = distributed.connect(scheduler, what)  # an unreachable address: before any work
    try:
        res, tree, o = _distributed_once(conn, what, tree, protocol, exosystem, steps, opt, o)
        if look_ahead and res.verdict.status == "not_settled":

            def longer(target: int):
                quiet = dataclasses.replace(o, record=None, record_errors=False, progress=None)
                return _simulate_distributed(conn, tree, protocol, exosystem, target, quiet, look_ahead=False)

            res = dataclasses.replace(res, verdict=decide_by_longer_run(res.verdict, opt.steps, longer))
    finally:
        conn.close()
    out = res.extra.pop("_out")
    return res if lk is None else _with_links(res, lk, out, tree)


def _distributed_once(conn, what, tree, protocol, exosystem, steps, opt, o: _RunOptions):
    """One cluster run of ``steps``: (result, the tree or recipe it ran on, the options as used)."""
    from . import distributed

    if isinstance(tree, CounterTree):
        # an ideal [links] table adds floors by depth, which read the tree: then it is built
        pairs = recipe_runs.model_pairs(protocol, o.models) if o.links is None else None
        if pairs is not None:
            from . import distributed_counter

            engines.get_engine("compiled").require_numba()
            hetero = protocol.heterogeneous
            _check_outputs([Group(a, k, np.zeros(0, np.int64)) for a, k in pairs], exosystem, hetero)
            xr, yr = _reference(exosystem, opt.steps)
            res = distributed_counter.simulate(tree, pairs, protocol, opt, o, conn, what, xr, yr)
            res.extra["_out"] = None
            return res, tree, o
        # models given per agent: the driver builds the tree and cuts it
        tree, models = recipe_runs.built(tree, protocol, o.models, steps)
        o = dataclasses.replace(o, models=models)
    groups, hetero, rec_idx = _groups(tree, protocol, exosystem, o, opt.steps, False)
    spec = _memory_spec(tree, groups, opt.steps, o.record_errors, rec_idx.size)
    engines.get_engine("compiled").require_numba()
    xr, yr = _reference(exosystem, opt.steps)
    inp = EngineInput(tree, groups, None, xr, yr, opt.steps, hetero, opt.history, rec_idx, o.record_errors, o.progress)
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):
        out = distributed.run(inp, conn, seed=opt.seed, initial=o.initial, scale=o.initial_scale, spec=spec, what=what)
    secs = time.perf_counter() - t0 - out.setup_seconds
    j = _judge(tree, groups, out, inp.reference, opt.tolerance, protocol)  # the design conditions too, as one process
    res = _make_result(tree, protocol, opt, inp, out, j, secs, rec_idx, yr)
    res.extra["_out"] = out  # for the links' floors (with_links), taken out before the result is returned
    if o.links is not None:  # as one process: the floor predicted at the deepest agent
        lk = Links.from_table(o.links)
        floor = _predicted_floor(tree, groups, lk, xr, yr, opt.steps, hetero, exosystem)
        res.extra["predicted_error_floor"] = _finite(floor)
    return res, tree, o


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


def _check_arguments(tree, protocol, exosystem, initial) -> None:
    """The API boundary: the objects ``simulate`` is given, refused with a TypeError naming the argument."""
    require_type(tree, Tree, "simulate: tree", " (delaysync.Tree.from_parents, a generator, a scenario's tree)")
    require_protocol(protocol, "simulate: protocol")
    require_type(exosystem, Exosystem, "simulate: exosystem")
    if initial is not None and not isinstance(initial, Mapping):
        raise TypeError(f"simulate: initial must be a mapping label → state vector; got {type(initial).__name__}")


def _check_resume(state, steps: int, ideal: bool, records: bool, keep: bool, tree=None, groups=None) -> None:
    """Refuse what a continuation cannot do: another horizon order, links, recordings, a mutated state."""
    if (keep or state is not None) and not ideal:
        raise DelaysyncError("keep_state/resume_from: continuing a run is for ideal links only")
    if state is None:
        return
    if not isinstance(state, engines.EngineState):
        raise DelaysyncError(f"resume_from must be a result's engine_state; got {type(state).__name__}")
    if tree is not None:
        N = tree.n_agents
        kids = np.bincount(tree.parent[1:], minlength=N) if N > 1 else np.zeros(N, np.int64)
        g0 = groups[0]
        width = max(g.agent.n + g.controller.nc for g in groups)
        check_state(state, N, np.flatnonzero(kids), g0.agent.p + g0.controller.n_shared, width, engines.ENGINES)
    if not state.step < steps:
        raise DelaysyncError(f"resume_from: simulation.steps ({steps}) must exceed the state's step ({state.step})")
    if records:
        raise DelaysyncError("resume_from: recordings (record, record_errors) would cover only the continued steps")
