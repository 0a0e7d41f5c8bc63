"""The trials of a sweep: their numbers (one SeedSequence child each), their scenario, and their run.

Per-trial numbers
    Trial ``t`` uses ``numpy.random.SeedSequence(seed).spawn(trials)[t]`` (child ``t`` does not
    depend on the number of trials) to draw its generator, N, branching, κ_1r and initial scale,
    and two 63-bit seeds: ``seed`` (given to the tree generator, which draws κ, κ̂ and a_ij per
    link) and ``state_seed`` (the simulation's seed for the initial agent states). So trial t can
    be re-run alone (``--rerun t``) and written as an ordinary scenario file that
    ``delaysync run`` reproduces number for number.

Horizon rule
    T = H + max(settle_base + settle_per_depth · depth, 10), with H the information horizon
    (:func:`delaysync.analysis.horizon.information_horizon`: the last step at which a signal
    reaches an agent for the first time, through either channel along its whole path; H ≥ max
    κ_ir). Before H a later first arrival can still overturn any verdict, so the horizon always
    covers it; the margin covers the settling of the error cascade, which takes longer the deeper
    the tree (the transient grows per hop, see
    :func:`delaysync.analysis.amplification.hop_amplification`), and must hold the settling window
    of the verdict. If a trial is not synchronized at T, the margin is doubled — and T raised to
    the verdict's ``steps_needed`` when that is larger — and the trial re-run, up to
    ``max_extensions`` times. No extension is tried when the verdict is "synchronized to
    round-off" (the bound lies below the float64 floor ≈ 100·ε·peak, column ``roundoff_limited``).
    Up to delaysync 0.2 the rule started from max κ_ir instead of H, which cut trials short
    whenever κ̂ > κ on a path.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from itertools import islice

import numpy as np

from ..analysis.horizon import information_horizon
from ..io.schema import NetworkSpec, ScenarioSpec, SimulationSpec
from ..io.toml import dump_toml
from ..network import generate
from ..simulation.links import Links
from .row import TrialRow
from .schema import Sweep, SweepError

__all__ = [
    "Context",
    "TrialParams",
    "horizon",
    "iter_batches",
    "iter_guided_batches",
    "model_index",
    "prepare_worker",
    "run_trial",
    "trial_params",
    "run_batch",
    "trial_scenario_text",
    "trial_seed_sequence",
    "trial_spec",
]

EPS = float(np.finfo(float).eps)
MIN_MARGIN = 10  #: the settle margin is at least this many steps (so that doubling it extends the horizon)


@dataclass(frozen=True)
class TrialParams:
    """The numbers drawn for one trial (the per-link delays and weights are drawn by the generator)."""

    trial: int
    generator: str
    agents: int
    branching: int | None
    root_delay: int
    initial_scale: float
    seed: int
    state_seed: int
    models_seed: int | None
    delay: object
    protocol_delay: object
    weight: object
    loss: float = 0.0  #: the trial's link loss rate (0: ideal links)
    jitter: int = 0  #: the trial's links jitter [0, jitter]

    @property
    def links(self) -> dict | None:
        """The trial's ``[links]`` table (seeded by the trial's seed), or None for ideal links."""
        if self.loss == 0.0 and self.jitter == 0:
            return None
        return {"jitter": [0, self.jitter], "loss": self.loss, "seed": self.seed}


def trial_seed_sequence(sweep: Sweep, t: int) -> np.random.SeedSequence:
    """Child t of ``SeedSequence(sweep.seed).spawn(...)`` (independent of the number spawned)."""
    if not 0 <= t:
        raise SweepError(f"--rerun: trial {t} must be ≥ 0")
    # exactly SeedSequence(seed).spawn(n)[t] for any n > t, without building the t children before it
    return np.random.SeedSequence(sweep.seed, spawn_key=(t,))


def _draw_agents(rng: np.random.Generator, lo: int, hi: int, log_uniform: bool) -> int:
    u = rng.random()
    if log_uniform and hi > lo:
        N = int(math.floor(math.exp(math.log(lo) + u * (math.log(hi + 1) - math.log(lo)))))
        return min(max(N, lo), hi)
    return lo + min(int(u * (hi - lo + 1)), hi - lo)


def trial_params(sweep: Sweep, t: int) -> TrialParams:
    """The numbers of trial t, drawn from its own SeedSequence child (the draw order is part of the contract)."""
    rng = np.random.default_rng(trial_seed_sequence(sweep, t))
    g = sweep.generators[int(rng.integers(len(sweep.generators)))]
    r = sweep.ranges[g]
    N = _draw_agents(rng, *r.agents, r.log_uniform)
    b = int(rng.integers(r.branching[0], r.branching[1] + 1))
    rd = int(rng.integers(r.root_delay[0], r.root_delay[1] + 1))
    s_lo, s_hi = r.initial_scale
    v = rng.random()
    scale = s_lo * (s_hi / s_lo) ** v if s_lo > 0 and s_hi > s_lo else s_lo + v * (s_hi - s_lo)
    seed = int(rng.integers(0, 2**63 - 1))
    state_seed = int(rng.integers(0, 2**63 - 1))
    mseed = int(rng.integers(0, 2**63 - 1))
    loss, jitter = _draw_links(rng, r)  # drawn last: the draws before keep their values
    return TrialParams(
        t,
        g,
        N,
        b if g == "kary" else None,
        rd,
        float(scale),
        seed,
        state_seed,
        mseed if sweep.heterogeneous and sweep.dealing == "random" else None,
        r.delay,
        r.protocol_delay,
        r.weight,
        loss,
        jitter,
    )


def _draw_links(rng: np.random.Generator, r) -> tuple[float, int]:
    """(loss, jitter) of a trial; nothing is drawn for ideal links (older sweeps' streams are unchanged)."""
    if r.loss == (0.0, 0.0) and r.jitter == (0, 0):
        return 0.0, 0
    lo, hi = r.loss
    return float(lo + rng.random() * (hi - lo)), int(rng.integers(r.jitter[0], r.jitter[1] + 1))


def model_index(sweep: Sweep, p: TrialParams) -> np.ndarray | None:
    """Which model each agent (labels 1..N, internal order) has; None for identical agents."""
    if not sweep.heterogeneous:
        return None
    if p.models_seed is None:
        return np.arange(p.agents, dtype=np.int64) % sweep.n_models
    return np.random.default_rng(p.models_seed).integers(sweep.n_models, size=p.agents).astype(np.int64)


def _network(p: TrialParams) -> NetworkSpec:
    net = {"generator": p.generator, "agents": p.agents, "delay": p.delay}
    if p.protocol_delay is not None:
        net["protocol_delay"] = p.protocol_delay
    net.update(root_delay=p.root_delay, weight=p.weight, seed=p.seed)
    if p.branching is not None:
        net["branching"] = p.branching
    return NetworkSpec(net)


def trial_spec(sweep: Sweep, p: TrialParams, steps: int) -> ScenarioSpec:
    """Trial p as an ordinary scenario (typed), with horizon ``steps``."""
    system = sweep.system
    idx = model_index(sweep, p)
    if idx is not None and p.models_seed is not None:  # dealt at random: the scenario lists each model's agents
        models = tuple(
            replace(m, labels=tuple(int(i) + 1 for i in np.flatnonzero(idx == k))) for k, m in enumerate(system.models)
        )
        system = replace(system, models=models)
    sim = SimulationSpec(
        steps=int(steps),
        seed=p.state_seed,
        history=sweep.history,
        tolerance=sweep.tolerance,
        initial_scale=p.initial_scale,
    )
    desc = f"trial {p.trial} of sweep {sweep.name!r} (seed {sweep.seed}), written by delaysync sweep --rerun"
    links = None if p.links is None else Links.from_table(p.links)
    return ScenarioSpec(f"{sweep.name}-trial-{p.trial}", system, _network(p), sim, desc, links)


def trial_scenario_text(sweep: Sweep, t: int, steps: int) -> str:
    """Trial t as an ordinary scenario file (TOML text) with horizon ``steps``."""
    spec = trial_spec(sweep, trial_params(sweep, t), steps)
    header = (
        f"[network]: generated exactly as trial {t} of the sweep: same generator, ranges and seed\n"
        "[simulation]: steps = the trial's final horizon; seed = the trial's state_seed"
    )
    return dump_toml(spec.to_dict(), header=header)


def horizon(sweep: Sweep, information_horizon: int, depth: int, extension: int = 0) -> int:
    """The horizon rule: H + max(settle_base + settle_per_depth·depth, 10)·2^extension (H: information horizon)."""
    margin = max(sweep.settle_base + sweep.settle_per_depth * depth, MIN_MARGIN) * (2**extension)
    return int(information_horizon + math.ceil(margin))


@dataclass
class Context:
    """What a worker needs: the sweep and the protocol designed once beforehand."""

    sweep: Sweep
    protocol: object


#: sweeps (by fingerprint) whose compiled kernels this process has loaded
_PREPARED: set[str] = set()


def prepare_worker(ctx: Context) -> bool:
    """Load the compiled kernels of the sweep's models once per process (True if they are loaded).

    Kernels depend on the models alone, not on a trial's tree, so one load serves every trial;
    :func:`run_trial` then asks for the compiled engine for every trial, whatever its size.
    """
    from ..closedloop import make_groups
    from ..network import path_tree
    from ..simulation import engines

    key = ctx.sweep.fingerprint()
    if key in _PREPARED:
        return True
    if not engines.compiled_available():
        return False
    sw = ctx.sweep
    n = max(2, sw.n_models if sw.heterogeneous else 1)
    models = (sw.scenario.models, np.arange(n, dtype=np.int64) % sw.n_models) if sw.heterogeneous else None
    groups = make_groups(path_tree(n), ctx.protocol, models)
    hetero = bool(ctx.protocol.heterogeneous)
    engines.get_engine("compiled").prepare(groups, hetero)
    _PREPARED.add(key)
    return True


def _tree(p: TrialParams):
    kw = dict(delay=p.delay, protocol_delay=p.protocol_delay, root_delay=p.root_delay, weight=p.weight, seed=p.seed)
    if p.branching is not None:
        kw["branching"] = p.branching
    return generate(p.generator, p.agents, **kw)


def run_trial(ctx: Context, t: int) -> TrialRow:
    """Simulate trial t (with horizon extensions) and return its row."""
    from ..simulation import engines, simulate

    sw = ctx.sweep
    p = trial_params(sw, t)
    # every trial on one engine, whatever its size or the process's past: compiled when numba is available
    # (kernels loaded once per worker make small trials cheap too), numpy otherwise
    engine = "compiled" if engines.compiled_available() else "numpy"
    t0 = time.perf_counter()
    tree = _tree(p)
    idx = model_index(sw, p)
    models = None if idx is None else (sw.scenario.models, idx)
    pdmax, depth = int(tree.path_delays.max()), int(tree.depth)
    H = information_horizon(tree).horizon
    ext, needed, state = 0, 0, None
    while True:
        T = max(horizon(sw, H, depth, ext), needed)
        # an extension continues from the state reached (bit for bit one run to T), never from k = 0
        resume = state if state is not None and state.step < T else None
        res = simulate(
            tree,
            ctx.protocol,
            sw.scenario.exosystem,
            T,
            models=models,
            seed=p.state_seed,
            history=sw.history,
            tolerance=sw.tolerance,
            initial_scale=p.initial_scale,
            links=p.links,
            record=None,  # a sweep keeps numbers, not trajectories
            keep_state=p.links is None,
            resume_from=resume,
            look_ahead=False,  # the sweep's own extension rule decides (its rows stay those of 0.2)
            engine=engine,
        )
        state = res.engine_state
        fe, peak = res.max_error_final, res.transient_peak
        roundoff = res.verdict.status == "roundoff"
        unstable = res.verdict.status == "unstable"  # a failed certificate: no horizon changes it
        # on non-ideal links the floor is the result: a longer horizon would not remove it
        if res.synchronized or roundoff or unstable or ext >= sw.max_extensions or not np.isfinite(fe) or p.links:
            break
        ext, needed = ext + 1, res.verdict.steps_needed or 0
    w = tree.weight[1:] if tree.n_agents > 1 else np.array([np.nan])
    return TrialRow(
        trial=t,
        seed=p.seed,
        state_seed=p.state_seed,
        generator=p.generator,
        N=tree.n_agents,
        depth=depth,
        branching=p.branching,
        root_delay=p.root_delay,
        max_path_delay=pdmax,
        information_horizon=H,
        max_delay=int(tree.max_delay),
        max_protocol_delay=int(tree.max_protocol_delay),
        min_weight=float(np.min(w)),
        max_weight=float(np.max(w)),
        initial_scale=p.initial_scale,
        horizon=T,
        extensions=ext,
        final_error=float(fe),
        bound=float(res.bound),
        transient_peak=float(peak),
        settling_step=res.settling_step,
        synchronized=bool(res.synchronized),
        verdict=res.verdict.status,
        roundoff_limited=roundoff,
        seconds=time.perf_counter() - t0,
        **({} if p.links is None else {"loss": p.loss, "jitter": p.jitter, "error_floor": res.error_floor}),
    )


def run_batch(ctx: Context, ids: list[int]) -> list[TrialRow]:
    """The rows of the trials ``ids`` (one work unit); the sweep's kernels are loaded first, once per process."""
    prepare_worker(ctx)
    return [run_trial(ctx, t) for t in ids]


def iter_guided_batches(ids: Iterable[int], n: int, size: int, workers: int) -> Iterator[list[int]]:
    """Batches of at most ``size`` of the ``n`` trial ids ``ids``, shrinking towards the end (lazily drawn).

    Trials differ in cost by orders of magnitude (N from 3 to 10⁴), so equal batches leave a core
    idle while the other finishes the last one. Each batch takes at most 1/(4·workers) of what
    is left (guided self-scheduling): full batches while much is left, single trials at the very end.
    """
    it = iter(ids)
    left = int(n)
    while True:
        k = max(1, min(int(size), left // (4 * max(1, workers))))
        batch = list(islice(it, k))
        if not batch:
            return
        left -= len(batch)
        yield batch


def iter_batches(ids: Iterable[int], size: int) -> Iterator[list[int]]:
    """Lists of at most ``size`` trial ids, drawn lazily from ``ids`` (never the whole to-do list at once)."""
    batch: list[int] = []
    for t in ids:
        batch.append(t)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch
