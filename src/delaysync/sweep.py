"""Parameter sweeps: many random trials of one designed protocol (``delaysync sweep``).

A sweep file (TOML) names the agent model(s) and the exosystem — directly, or through a
scenario to start from (``base``) — and ranges for the random trials. The protocol is designed
**once**, before any trial, from the models alone (the design never sees a tree, N or a
delay); every trial then draws a tree, delays, weights and initial states and simulates that
same protocol.

Sweep file schema (unknown keys are errors naming the key)::

    name = "sweep-homogeneous"
    description = "..."
    base = "paper-ex1-case3"        # built-in scenario name or path: models, exosystem, protocol,
                                    # simulation.history/tolerance are taken from it
    # instead of (or overriding) the base: [agent] | [[models]], [exosystem], [protocol] tables,
    # exactly as in a scenario file ([[models]] labels are ignored: models are dealt, see below)
    trials = 10000
    seed = 20240501                 # root of numpy.random.SeedSequence(seed).spawn(trials)
    batch = 25                      # trials per work unit and per atomic write of the table

    [ranges]
    generator = ["random", "kary", "star", "path"]   # one string or a list, drawn uniformly
    agents = [3, 10000]             # N: an integer or [min, max]
    log_uniform = true              # N drawn log-uniformly in [min, max] (default false)
    branching = [2, 5]              # kary only: an integer or [min, max] per trial
    delay = [1, 100]                # κ per link: an integer or [min, max] drawn per link
    protocol_delay = [1, 100]       # κ̂ per link (default: equal to κ on every link)
    root_delay = [0, 1000]          # κ_1r: an integer or [min, max] per trial
    weight = [0.5, 2.0]             # a_ij per link: a number or [min, max] (uniform per link)
    initial_scale = [0.1, 10.0]     # agent states ~ N(0, s²): s a number or [min, max] (log-uniform)
    models = "cycle"                # heterogeneous: "cycle" (dealt in turn, by label) or "random"
    [ranges.path]                   # per-generator overrides of any key above except generator/models
    agents = [3, 20]

    [simulation]
    tolerance = 1e-6                # as in a scenario (default: the base's)
    history = "zero"
    settle_base = 60                # horizon rule, see below
    settle_per_depth = 25
    max_extensions = 4

Per-trial numbers
    Trial ``t`` uses ``numpy.random.SeedSequence(seed).spawn(trials)[t]`` (child ``t`` does not
    depend on the number of trials) to draw its generator, N, branching, κ_1r and initial scale,
    and two 63-bit seeds: ``seed`` (given to the tree generator, which draws κ, κ̂ and a_ij per
    link) and ``state_seed`` (the simulation's seed for the initial agent states). So trial t can
    be re-run alone (``--rerun t``) and written as an ordinary scenario file that
    ``delaysync run`` reproduces number for number.

Horizon rule
    T = max path delay κ_ir + max(settle_base + settle_per_depth · depth, 10). Before max κ_ir some agent
    has no error yet, so the horizon always covers every path delay; the margin covers the
    settling of the error cascade, which takes longer the deeper the tree (the transient grows
    per hop, see :func:`hop_amplification`). If a trial is not synchronized at T, the margin is
    doubled and the trial re-run, up to ``max_extensions`` times; the final horizon and the
    number of extensions are in the row. No extension is tried when the final error is at the
    double-precision round-off floor of the transient (final error ≤ 100·ε·peak, column
    ``roundoff_limited``): a longer horizon cannot help there.

Results table
    One row per trial (:data:`COLUMNS`), CSV (and Parquet beside it when pyarrow is present).
    After every completed batch the whole table is rewritten through a temporary file and
    ``os.replace``, so after a kill (even SIGKILL) it holds exactly the rows of the batches that
    completed; ``--resume`` reads it, checks the sweep's fingerprint (``FILE.meta.json``) and
    runs the missing trials only.

Engines
    joblib (default: all cores) or, with ``scheduler=ADDRESS``, a Dask distributed cluster
    (optional extra ``delaysync[dask]``). Both run the same batches of the same pure function,
    so they give identical rows (apart from the ``seconds`` column).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import time
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._files import atomic_write, check_output_path
from .errors import ScenarioError
from .network import generate
from .scenarios import builtin_files, check_keys, parse_scenario, read_scenario_text, read_toml_source


class SweepError(ScenarioError):
    """A sweep file or sweep option is malformed (exit code 2 in the CLI)."""


TOP_KEYS = {"name", "description", "base", "agent", "models", "exosystem", "protocol", "trials", "seed", "batch",
            "ranges", "simulation"}
RANGE_KEYS = {"agents", "log_uniform", "branching", "delay", "protocol_delay", "root_delay", "weight",
              "initial_scale"}
GENERATOR_NAMES = ("random", "path", "star", "kary")
SIM_KEYS = {"tolerance", "history", "settle_base", "settle_per_depth", "max_extensions"}
DEALING = ("cycle", "random")

#: Columns of the results table, in order.
COLUMNS = ("trial", "seed", "state_seed", "generator", "N", "depth", "branching", "root_delay", "max_path_delay",
           "max_delay", "max_protocol_delay", "min_weight", "max_weight", "initial_scale", "horizon", "extensions",
           "final_error", "bound", "transient_peak", "settling_step", "synchronized", "roundoff_limited", "seconds")
_INT_COLS = {"trial", "seed", "state_seed", "N", "depth", "branching", "root_delay", "max_path_delay", "max_delay",
             "max_protocol_delay", "horizon", "extensions", "settling_step"}
_FLOAT_COLS = {"min_weight", "max_weight", "initial_scale", "final_error", "bound", "transient_peak", "seconds"}
_BOOL_COLS = {"synchronized", "roundoff_limited"}
EPS = float(np.finfo(float).eps)
MIN_MARGIN = 10  #: the settle margin is at least this many steps (so that doubling it extends the horizon)


# ------------------------------------------------------------------ TOML output
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, np.ndarray):
        return _toml_value(v.tolist())
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_key(k) -> str:
    k = str(k)
    return k if k.replace("_", "").replace("-", "").isalnum() and k.isascii() else json.dumps(k)


def dump_toml(d: dict, comments: dict | None = None) -> str:
    """A small TOML writer for scenario-shaped dicts (tables, arrays of tables, inline values)."""
    out = []
    comments = comments or {}
    for k, v in d.items():
        if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v)):
            out.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, dict):
            out.append(f"\n[{_toml_key(k)}]")
            if k in comments:
                out.extend("# " + line for line in comments[k].splitlines())
            for kk, vv in v.items():
                out.append(f"{_toml_key(kk)} = {_toml_value(vv)}")
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                out.append(f"\n[[{_toml_key(k)}]]")
                for kk, vv in item.items():
                    out.append(f"{_toml_key(kk)} = {_toml_value(vv)}")
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------ the sweep file
@dataclass
class Ranges:
    agents: tuple[int, int] = (3, 100)
    log_uniform: bool = False
    branching: tuple[int, int] = (2, 2)
    delay: object = 1
    protocol_delay: object = None
    root_delay: tuple[int, int] = (0, 0)
    weight: object = 1.0
    initial_scale: tuple[float, float] = (1.0, 1.0)


@dataclass
class Sweep:
    """A resolved sweep file."""

    name: str
    description: str
    trials: int
    seed: int
    batch: int
    generators: tuple[str, ...]
    ranges: dict  # generator → Ranges
    dealing: str
    tolerance: float
    history: str
    settle_base: float
    settle_per_depth: float
    max_extensions: int
    template: dict  # scenario dict without network/simulation (models without labels)
    text: str = ""
    scenario: object = field(default=None, repr=False)  # the template parsed as a Scenario

    @property
    def heterogeneous(self) -> bool:
        return "models" in self.template

    @property
    def n_models(self) -> int:
        return len(self.template["models"]) if self.heterogeneous else 1

    def fingerprint(self) -> str:
        """Hash of everything that determines trial t's numbers (not the number of trials)."""
        d = {"seed": self.seed, "generators": self.generators, "dealing": self.dealing, "tol": self.tolerance,
             "history": self.history, "rule": [self.settle_base, self.settle_per_depth, self.max_extensions],
             "ranges": {g: vars(r) for g, r in self.ranges.items()}, "template": self.template}
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def weight_range(self) -> tuple[float, float]:
        lo, hi = math.inf, -math.inf
        for g in self.generators:
            w = self.ranges[g].weight
            a, b = (w, w) if not isinstance(w, list) else w
            lo, hi = min(lo, a), max(hi, b)
        return float(lo), float(hi)


def builtin_sweep_names() -> list[str]:
    """Names of the built-in sweep files."""
    return builtin_files("sweeps")


def read_sweep_text(source) -> tuple[str, str]:
    return read_toml_source(source, "sweeps", "sweep", SweepError, ", ".join(builtin_sweep_names()) or "none")


def load_sweep(source, trials: int | None = None) -> Sweep:
    """Load a sweep from a TOML path or a built-in name (``sweep-homogeneous``, ``sweep-heterogeneous``)."""
    text, default = read_sweep_text(source)
    return parse_sweep(text, default, trials=trials)


def _check_keys(d, allowed, where):
    check_keys(d, allowed, where, SweepError)


def _int_range(v, where, minimum) -> tuple[int, int]:
    vals = v if isinstance(v, list) else [v, v]
    if len(vals) != 2 or any(isinstance(x, bool) or not isinstance(x, int) for x in vals):
        raise SweepError(f"{where} must be an integer or [min, max] of integers; got {v!r}")
    lo, hi = vals
    if lo < minimum:
        raise SweepError(f"{where} must be ≥ {minimum}; got {lo!r}")
    if hi < lo:
        raise SweepError(f"{where}: max {hi} < min {lo}")
    return int(lo), int(hi)


def _float_range(v, where, positive: bool) -> tuple[float, float]:
    vals = v if isinstance(v, list) else [v, v]
    if len(vals) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in vals):
        raise SweepError(f"{where} must be a number or [min, max]; got {v!r}")
    lo, hi = float(vals[0]), float(vals[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or (lo <= 0 if positive else lo < 0):
        raise SweepError(f"{where} must be {'positive' if positive else '≥ 0'} and finite; got {v!r}")
    if hi < lo:
        raise SweepError(f"{where}: max {hi} < min {lo}")
    return lo, hi


def _parse_ranges(d: dict, where: str, into: Ranges) -> Ranges:
    r = Ranges(**vars(into))
    if "agents" in d:
        r.agents = _int_range(d["agents"], f"{where}.agents", 1)
    if "log_uniform" in d:
        if not isinstance(d["log_uniform"], bool):
            raise SweepError(f"{where}.log_uniform must be true or false")
        r.log_uniform = d["log_uniform"]
    if "branching" in d:
        r.branching = _int_range(d["branching"], f"{where}.branching", 1)
    for k in ("delay", "protocol_delay"):
        if k in d:
            lo, hi = _int_range(d[k], f"{where}.{k}", 0)
            setattr(r, k, lo if lo == hi and not isinstance(d[k], list) else [lo, hi])
    if "root_delay" in d:
        r.root_delay = _int_range(d["root_delay"], f"{where}.root_delay", 0)
    if "weight" in d:
        lo, hi = _float_range(d["weight"], f"{where}.weight", True)
        r.weight = lo if not isinstance(d["weight"], list) else [lo, hi]
    if "initial_scale" in d:
        r.initial_scale = _float_range(d["initial_scale"], f"{where}.initial_scale", False)
    return r


def parse_sweep(text: str, default_name: str = "sweep", trials: int | None = None) -> Sweep:
    """Parse and validate sweep TOML text (strict: unknown keys are errors)."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"sweep: invalid TOML ({exc})") from None
    _check_keys(d, TOP_KEYS, "sweep")
    name = d.get("name", default_name)
    if not isinstance(name, str):
        raise SweepError("sweep.name must be a string")
    # --- template scenario: base, then overriding tables
    tpl: dict = {}
    base_sim: dict = {}
    if "base" in d:
        if not isinstance(d["base"], str):
            raise SweepError("sweep.base must be a scenario name or path (a string)")
        btext, _ = read_scenario_text(d["base"])
        try:
            bd = tomllib.loads(btext)
        except tomllib.TOMLDecodeError as exc:
            raise SweepError(f"sweep.base: {d['base']!r} is not valid TOML ({exc})") from None
        for k in ("exosystem", "agent", "models", "protocol"):
            if k in bd:
                tpl[k] = bd[k]
        base_sim = bd.get("simulation", {})
    if "agent" in d and "models" in d:
        raise SweepError("sweep: give either [agent] or [[models]], not both")
    if "agent" in d:
        tpl.pop("models", None)
        tpl["agent"] = d["agent"]
    if "models" in d:
        tpl.pop("agent", None)
        tpl["models"] = d["models"]
    for k in ("exosystem", "protocol"):
        if k in d:
            tpl[k] = d[k]
    if "agent" not in tpl and "models" not in tpl:
        raise SweepError("sweep: missing the agent model(s): give base = SCENARIO, or [agent] or [[models]]")
    if "exosystem" not in tpl:
        raise SweepError("sweep: missing [exosystem] (or base = SCENARIO)")
    if "models" in tpl:
        if not isinstance(tpl["models"], list) or not tpl["models"]:
            raise SweepError("sweep.models must be one or more [[models]] tables")
        ms = []
        for m in tpl["models"]:
            if not isinstance(m, dict):
                raise SweepError("sweep.models must be [[models]] tables")
            ms.append({k: v for k, v in m.items() if k != "labels"})
        tpl["models"] = ms
    # --- trials, seed, batch
    n = d.get("trials", 100) if trials is None else trials
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise SweepError(f"sweep.trials must be a positive integer; got {n!r}")
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepError(f"sweep.seed must be an integer ≥ 0; got {seed!r}")
    batch = d.get("batch", 25)
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise SweepError(f"sweep.batch must be a positive integer; got {batch!r}")
    # --- ranges
    rg = d.get("ranges", {})
    _check_keys(rg, RANGE_KEYS | {"generator", "models"} | set(GENERATOR_NAMES), "ranges")
    gens = rg.get("generator", "random")
    gens = [gens] if isinstance(gens, str) else gens
    if not isinstance(gens, list) or not gens or not all(isinstance(g, str) for g in gens):
        raise SweepError("ranges.generator must be a generator name or a list of them")
    for g in gens:
        if g not in GENERATOR_NAMES:
            raise SweepError(f"ranges.generator: unknown generator {g!r}; choose from {list(GENERATOR_NAMES)}")
    dealing = rg.get("models", "cycle")
    if dealing not in DEALING:
        raise SweepError(f"ranges.models must be 'cycle' or 'random'; got {dealing!r}")
    common = _parse_ranges({k: v for k, v in rg.items() if k in RANGE_KEYS}, "ranges", Ranges())
    per = {}
    for g in GENERATOR_NAMES:
        if g in rg:
            _check_keys(rg[g], RANGE_KEYS, f"ranges.{g}")
            if g not in gens:
                raise SweepError(f"ranges.{g}: generator {g!r} is not in ranges.generator")
    for g in dict.fromkeys(gens):
        per[g] = _parse_ranges(rg.get(g, {}), f"ranges.{g}", common)
        if per[g].log_uniform and per[g].agents[0] < 1:
            raise SweepError(f"ranges.{g}.agents: log-uniform N needs min ≥ 1")
    # --- simulation
    sim = d.get("simulation", {})
    _check_keys(sim, SIM_KEYS, "simulation")
    tol = sim.get("tolerance", base_sim.get("tolerance", 1e-6))
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not tol > 0:
        raise SweepError(f"simulation.tolerance must be a positive number; got {tol!r}")
    history = sim.get("history", base_sim.get("history", "zero"))
    if history not in ("zero", "initial"):
        raise SweepError(f"simulation.history must be 'zero' or 'initial'; got {history!r}")
    rule = {}
    for k, dflt in (("settle_base", 60), ("settle_per_depth", 25)):
        v = sim.get(k, dflt)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
            raise SweepError(f"simulation.{k} must be a number ≥ 0; got {v!r}")
        rule[k] = float(v)
    ext = sim.get("max_extensions", 4)
    if isinstance(ext, bool) or not isinstance(ext, int) or ext < 0:
        raise SweepError(f"simulation.max_extensions must be an integer ≥ 0; got {ext!r}")
    sw = Sweep(name=name, description=str(d.get("description", "")), trials=n, seed=seed, batch=batch,
               generators=tuple(gens), ranges=per, dealing=dealing, tolerance=float(tol), history=history,
               settle_base=rule["settle_base"], settle_per_depth=rule["settle_per_depth"], max_extensions=ext,
               template=tpl, text=text)
    # validate the models/exosystem/protocol through the scenario parser (one agent, no delays)
    sw.scenario = parse_scenario(dump_toml(_trial_dict(sw, None)), name)
    return sw


# ------------------------------------------------------------------ trials
@dataclass(frozen=True)
class TrialParams:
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


def trial_seed_sequence(sweep: Sweep, t: int) -> np.random.SeedSequence:
    """Child t of ``SeedSequence(sweep.seed).spawn(...)`` (independent of the number spawned)."""
    if not 0 <= t:
        raise SweepError(f"--rerun: trial {t} must be ≥ 0")
    # exactly SeedSequence(seed).spawn(n)[t] for any n > t, without building the t children before it
    return np.random.SeedSequence(sweep.seed, spawn_key=(t,))


def trial_params(sweep: Sweep, t: int) -> TrialParams:
    """The numbers of trial t, drawn from its own SeedSequence child."""
    rng = np.random.default_rng(trial_seed_sequence(sweep, t))
    g = sweep.generators[int(rng.integers(len(sweep.generators)))]
    r = sweep.ranges[g]
    lo, hi = r.agents
    u = rng.random()
    if r.log_uniform and hi > lo:
        N = int(math.floor(math.exp(math.log(lo) + u * (math.log(hi + 1) - math.log(lo)))))
        N = min(max(N, lo), hi)
    else:
        N = lo + min(int(u * (hi - lo + 1)), hi - lo)
    b = int(rng.integers(r.branching[0], r.branching[1] + 1))
    rd = int(rng.integers(r.root_delay[0], r.root_delay[1] + 1))
    s_lo, s_hi = r.initial_scale
    v = rng.random()
    scale = s_lo * (s_hi / s_lo) ** v if s_lo > 0 and s_hi > s_lo else s_lo + v * (s_hi - s_lo)
    seed = int(rng.integers(0, 2**63 - 1))
    state_seed = int(rng.integers(0, 2**63 - 1))
    mseed = int(rng.integers(0, 2**63 - 1))
    return TrialParams(t, g, N, b if g == "kary" else None, rd, float(scale), seed, state_seed,
                       mseed if sweep.heterogeneous and sweep.dealing == "random" else None, r.delay,
                       r.protocol_delay, r.weight)


def model_index(sweep: Sweep, p: TrialParams) -> np.ndarray | None:
    """Which model each agent (labels 1..N, internal order) has; None for identical agents."""
    if not sweep.heterogeneous:
        return None
    if p.models_seed is None:
        return np.arange(p.agents, dtype=np.int64) % sweep.n_models
    return np.random.default_rng(p.models_seed).integers(sweep.n_models, size=p.agents).astype(np.int64)


def _trial_dict(sweep: Sweep, p: TrialParams | None, steps: int = 0) -> dict:
    """The ordinary scenario (as a dict) of trial p; with p None a 1-agent template."""
    d: dict = {"name": f"{sweep.name}-trial-{p.trial}" if p else f"{sweep.name}-template"}
    if p:
        d["description"] = (f"trial {p.trial} of sweep {sweep.name!r} (seed {sweep.seed}), "
                            "written by delaysync sweep --rerun")
    d["exosystem"] = sweep.template["exosystem"]
    idx = model_index(sweep, p) if p else None
    if sweep.heterogeneous:
        ms = [dict(m) for m in sweep.template["models"]]
        if idx is not None and p.models_seed is not None:
            for k, m in enumerate(ms):
                m["labels"] = [int(i) + 1 for i in np.flatnonzero(idx == k)]
        d["models"] = ms
    else:
        d["agent"] = sweep.template["agent"]
    if p is None:
        d["network"] = {"generator": "path", "agents": 1}
    else:
        net = {"generator": p.generator, "agents": p.agents, "delay": p.delay}
        if p.protocol_delay is not None:
            net["protocol_delay"] = p.protocol_delay
        net["root_delay"] = p.root_delay
        net["weight"] = p.weight
        net["seed"] = p.seed
        if p.branching is not None:
            net["branching"] = p.branching
        d["network"] = net
    if "protocol" in sweep.template:
        d["protocol"] = sweep.template["protocol"]
    d["simulation"] = {"steps": int(steps), "seed": p.state_seed if p else 0, "history": sweep.history,
                       "tolerance": sweep.tolerance, "initial_scale": p.initial_scale if p else 1.0}
    return d


def trial_scenario_text(sweep: Sweep, t: int, steps: int) -> str:
    """Trial t as an ordinary scenario file (TOML text) with horizon ``steps``."""
    p = trial_params(sweep, t)
    return dump_toml(_trial_dict(sweep, p, steps), comments={
        "network": f"generated exactly as trial {t} of the sweep: same generator, ranges and seed",
        "simulation": "steps = the trial's final horizon; seed = the trial's state_seed"})


def horizon(sweep: Sweep, max_path_delay: int, depth: int, extension: int = 0) -> int:
    """The horizon rule: max κ_ir + max(settle_base + settle_per_depth·depth, 10)·2^extension."""
    margin = max(sweep.settle_base + sweep.settle_per_depth * depth, MIN_MARGIN) * (2 ** extension)
    return int(max_path_delay + math.ceil(margin))


@dataclass
class Context:
    """What a worker needs: the sweep and the protocol designed once beforehand."""

    sweep: Sweep
    protocol: object


def run_trial(ctx: Context, t: int) -> dict:
    """Simulate trial t (with horizon extensions) and return its row."""
    from .simulation import simulate

    sw = ctx.sweep
    p = trial_params(sw, t)
    kw = dict(delay=p.delay, protocol_delay=p.protocol_delay, root_delay=p.root_delay, weight=p.weight, seed=p.seed)
    if p.branching is not None:
        kw["branching"] = p.branching
    t0 = time.perf_counter()
    tree = generate(p.generator, p.agents, **kw)
    idx = model_index(sw, p)
    agents = None if idx is None else (sw.scenario.models, idx)
    pdmax = int(tree.path_delays.max())
    depth = int(tree.depth)
    ext = 0
    while True:
        T = horizon(sw, pdmax, depth, ext)
        res = simulate(tree, ctx.protocol, sw.scenario.exosystem, T, agents=agents, seed=p.state_seed,
                       history=sw.history, tolerance=sw.tolerance, initial_scale=p.initial_scale)
        fe = res.max_error_final
        peak = res.transient_peak
        roundoff = bool((not res.synchronized) and np.isfinite(fe) and np.isfinite(peak)
                        and fe <= 100 * EPS * max(peak, 1.0))
        if res.synchronized or roundoff or ext >= sw.max_extensions or not np.isfinite(fe):
            break
        ext += 1
    w = tree.weight[1:] if tree.n_agents > 1 else np.array([np.nan])
    return {
        "trial": t, "seed": p.seed, "state_seed": p.state_seed, "generator": p.generator, "N": tree.n_agents,
        "depth": depth, "branching": p.branching, "root_delay": p.root_delay, "max_path_delay": pdmax,
        "max_delay": tree.max_delay,
        "max_protocol_delay": tree.max_protocol_delay,
        "min_weight": float(np.min(w)), "max_weight": float(np.max(w)), "initial_scale": p.initial_scale,
        "horizon": T, "extensions": ext, "final_error": float(fe), "bound": float(res.bound),
        "transient_peak": float(peak), "settling_step": res.settling_step, "synchronized": bool(res.synchronized),
        "roundoff_limited": roundoff, "seconds": time.perf_counter() - t0,
    }


def _run_batch(ctx: Context, ids: list[int]) -> list[dict]:
    return [run_trial(ctx, t) for t in ids]


# ------------------------------------------------------------------ results table
def _fmt(col, v) -> str:
    if v is None:
        return ""
    if col in _BOOL_COLS:
        return "true" if v else "false"
    if col in _FLOAT_COLS:
        return repr(float(v))
    return str(v)


def _parse(col, s: str):
    if s == "":
        return None
    if col in _BOOL_COLS:
        return s == "true"
    if col in _INT_COLS:
        return int(s)
    if col in _FLOAT_COLS:
        return float(s)
    return s


def format_row(row: dict) -> dict:
    return {c: _fmt(c, row.get(c)) for c in COLUMNS}


def parse_row(row: dict) -> dict:
    return {c: _parse(c, row[c]) for c in COLUMNS}


def _atomic_write(path: Path, write: Callable[[str], None], suffix: str) -> None:
    atomic_write(path, write, suffix)


def write_table(path: Path, rows: dict[int, dict]) -> None:
    """Rewrite the whole table (rows as formatted strings) atomically; Parquet too when pyarrow exists."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for t in sorted(rows):
        w.writerow(rows[t])
    text = buf.getvalue()

    def _w(tmp):
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)

    _atomic_write(path, _w, ".csv")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return
    typed = [parse_row(rows[t]) for t in sorted(rows)]
    table = pa.table({c: [r[c] for r in typed] for c in COLUMNS})
    _atomic_write(path.with_suffix(".parquet"), lambda tmp: pq.write_table(table, tmp), ".parquet")


def read_table(path: Path) -> dict[int, dict]:
    """Rows of an existing table, keyed by trial id (formatted strings, as written)."""
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            rd = csv.DictReader(fh)
            if tuple(rd.fieldnames or ()) != COLUMNS:
                raise SweepError(f"--resume: {str(path)!r} is not a delaysync sweep table (its header differs)")
            rows = {}
            for line, r in enumerate(rd, start=2):
                try:
                    t = int(r["trial"])
                    parse_row(r)
                except (TypeError, ValueError):
                    raise SweepError(f"--resume: {str(path)!r} line {line} is malformed") from None
                if t in rows:
                    raise SweepError(f"--resume: {str(path)!r} holds trial {t} twice")
                rows[t] = {c: r[c] for c in COLUMNS}
            return rows
    except FileNotFoundError:
        return {}


def _meta_path(path: Path) -> Path:
    return path.with_name(path.name + ".meta.json")


# ------------------------------------------------------------------ running
def design_once(sweep: Sweep):
    """The protocol, designed from the models (and, heterogeneous, the exosystem) alone."""
    return sweep.scenario.design()


def _batches(ids: list[int], size: int) -> list[list[int]]:
    return [ids[i:i + size] for i in range(0, len(ids), size)]


def _iter_joblib(ctx, batches, jobs):
    try:
        from joblib import Parallel, delayed
    except ImportError:  # joblib is optional (extra "parallel"): same batches, one after another
        Parallel = None
    if jobs == 1 or Parallel is None:
        for b in batches:
            yield _run_batch(ctx, b)
        return
    yield from Parallel(n_jobs=jobs, return_as="generator_unordered")(delayed(_run_batch)(ctx, b) for b in batches)


def _iter_dask(ctx, batches, scheduler):
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SweepError("--scheduler needs Dask: pip install 'delaysync[dask]'") from None
    try:
        client = Client(scheduler, timeout=30)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f"--scheduler: cannot connect to {scheduler!r} ({exc})") from None
    try:
        cfut = client.scatter(ctx, broadcast=True)
        futs = [client.submit(_run_batch, cfut, b, pure=False) for b in batches]
        for fut in as_completed(futs):
            yield fut.result()
    finally:
        client.close()


def run_sweep(sweep: Sweep, out: str | Path, *, resume: bool = False, jobs: int = -1, scheduler: str | None = None,
              progress: Callable[[int, int], None] | None = None, protocol=None) -> list[dict]:
    """Run (or resume) a sweep, streaming rows to the table ``out``; returns all rows (typed, by trial).

    Without ``resume`` an existing non-empty table is an error (nothing is overwritten).
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs == 0:
        raise SweepError(f"--jobs must be a non-zero integer (-1: all cores); got {jobs!r}")
    out = Path(out)
    check_output_path(out, (".csv",), "--out", SweepError)
    meta = {"sweep": sweep.name, "fingerprint": sweep.fingerprint(), "seed": sweep.seed}
    rows: dict[int, dict] = {}
    if out.exists():
        if not resume:
            raise SweepError(f"--out: {str(out)!r} exists; add --resume to continue it or choose another file")
        try:
            old = json.loads(_meta_path(out).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise SweepError(f"--resume: {str(_meta_path(out))!r} is missing or unreadable") from None
        if old.get("fingerprint") != meta["fingerprint"]:
            raise SweepError(f"--resume: {str(out)!r} was written by a different sweep "
                             f"({old.get('sweep')!r}, fingerprint {old.get('fingerprint')})")
        rows = {t: r for t, r in read_table(out).items() if t < sweep.trials}
    else:
        _atomic_write(_meta_path(out), lambda tmp: Path(tmp).write_text(json.dumps(meta), encoding="utf-8"), ".json")
        write_table(out, rows)
    protocol = design_once(sweep) if protocol is None else protocol
    ctx = Context(sweep, protocol)
    todo = [t for t in range(sweep.trials) if t not in rows]
    batches = _batches(todo, sweep.batch)
    it = _iter_dask(ctx, batches, scheduler) if scheduler else _iter_joblib(ctx, batches, jobs)
    done = sweep.trials - len(todo)
    if progress:
        progress(done, sweep.trials)
    for res in it:
        for r in res:
            rows[r["trial"]] = format_row(r)
        write_table(out, rows)
        done += len(res)
        if progress:
            progress(done, sweep.trials)
    return [parse_row(rows[t]) for t in sorted(rows)]


# ------------------------------------------------------------------ per-hop amplification
def _hop_system(agent, ctrl, c: float):
    """(M, N, Ĉ) of one agent and its controller driven by its parent's (y, ξ) signals."""
    M, Nin, Cout = ctrl.agent_loop(agent)
    return M + c * Nin @ Cout, -c * Nin, Cout


def _freq_response(M, Nin, Cout, w):
    Z = np.exp(1j * w)[:, None, None] * np.eye(M.shape[0]) - M
    return Cout @ np.linalg.solve(Z, np.broadcast_to(Nin, (w.size,) + Nin.shape))


def hop_amplification(protocol, weights: Iterable[float] = (1.0,), n_freq: int = 1024, n_phase: int = 24) -> dict:
    """The per-hop amplification of the error cascade of a designed protocol.

    Derivation. For agent i with parent j, coefficient c = a/(2 + a), in the generic form
    (SPEC §3) and in deviation from the synchronized motion (e_i = x_i − x_r(k − κ_ir)
    homogeneous; for heterogeneous agents the same linear map acts on deviations of y and ξ),
    the closed loop of agent i and its controller is, with s_i = (e_i, x_c,i)::

        s_i(k+1) = M s_i(k) − c N [ y-dev_j(k − κ_i) ; ξ_j(k − κ̂_i) ],
        M = [[A, B F_c], [c B_1 C + B_z C^m, A_c + c B_2 H_c]],   N = [[0, 0], [B_1, B_2]],

    i.e. the parent's (x, x_c) enter through −c B_1 C_parent and −c B_2 H_c,parent. The child
    passes on w_i = (C e_i, H_c x_c,i), so one hop is the square transfer matrix
    G_c(z) D(z) with G_c(z) = −c Ĉ (zI − M)⁻¹ N, Ĉ = diag(C, H_c), and
    D(z) = diag(z^{−κ} I_p, z^{−κ̂} I_ξ).

    Reported numbers (max over the agent models of the protocol and over c for weights in the
    given range, ω on a grid of ``n_freq`` points of [0, π] refined by scipy's bounded scalar
    minimiser):

    * ``hinf`` — sup_ω σ_max(G_c(e^{jω})), the H∞ norm. On the unit circle D is unitary, so
      this is the ℓ2 gain of a hop *for every pair of delays* (the worst case over the phases
      |e^{−jωκ}| = |e^{−jωκ̂}| = 1 costs nothing), and the transient at depth d is bounded by
      a constant times hinf^d.
    * ``growth_rate`` — sup over ω and the relative phase φ = ω(κ̂ − κ) of the spectral radius
      ρ(G_c(e^{jω}) diag(I, e^{jφ} I)): the per-hop growth of a long chain whose links share
      their delays, the rate that the peak-versus-depth plot shows (hinf is its upper bound).
      With κ = κ̂ on every link (φ = 0) it is ``growth_rate_equal_delays``.
    """
    from scipy.optimize import minimize_scalar

    cs = sorted({float(w) / (2.0 + float(w)) for w in weights})
    best = {"hinf": 0.0, "hinf_c": None, "hinf_omega": None, "growth_rate": 0.0, "growth_rate_equal_delays": 0.0}
    w = np.linspace(0.0, np.pi, n_freq)
    wg = np.linspace(0.0, np.pi, max(64, n_freq // 4))
    for agent, ctrl in protocol.controllers():
        for c in cs:
            M, Nin, Cout = _hop_system(agent, ctrl, c)
            sv = np.linalg.svd(_freq_response(M, Nin, Cout, w), compute_uv=False)[:, 0]
            k = int(np.argmax(sv))
            lo, hi = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
            val, om = float(sv[k]), float(w[k])
            if hi > lo:
                def neg_gain(x, M=M, Nin=Nin, Cout=Cout):
                    return -np.linalg.svd(_freq_response(M, Nin, Cout, np.array([x]))[0], compute_uv=False)[0]

                r = minimize_scalar(neg_gain, bounds=(lo, hi), method="bounded")
                if -r.fun > val:
                    val, om = float(-r.fun), float(r.x)
            if val > best["hinf"]:
                best.update(hinf=val, hinf_c=c, hinf_omega=om)
            G = _freq_response(M, Nin, Cout, wg)
            p = agent.C.shape[0]
            for ph in np.linspace(0.0, 2 * np.pi, n_phase, endpoint=False):
                dvec = np.ones(G.shape[-1], complex)
                dvec[p:] = np.exp(1j * ph)
                rho = float(np.abs(np.linalg.eigvals(G * dvec)).max())
                best["growth_rate"] = max(best["growth_rate"], rho)
                if ph == 0.0:
                    best["growth_rate_equal_delays"] = max(best["growth_rate_equal_delays"], rho)
    best["c_range"] = [cs[0], cs[-1]]
    return best


def observed_growth(rows: list[dict]) -> float | None:
    """exp(slope) of log(max over trials of peak / initial_scale, at each depth) against depth, or None.

    The peak scales with the initial states, so it is divided by the trial's ``initial_scale``
    before the upper envelope per depth is fitted by least squares.
    """
    env: dict[int, float] = {}
    for r in rows:
        pk = r["transient_peak"]
        if pk is not None and np.isfinite(pk) and pk > 0 and r["initial_scale"]:
            pk = pk / r["initial_scale"]
            env[r["depth"]] = max(env.get(r["depth"], 0.0), pk)
    if len(env) < 2:
        return None
    d = np.array(sorted(env), float)
    y = np.log([env[int(k)] for k in d])
    slope = np.polyfit(d, y, 1)[0]
    return float(np.exp(slope))


# ------------------------------------------------------------------ summary and plots
def summarize(sweep: Sweep, rows: list[dict], amplification: dict | None = None) -> dict:
    """The sweep summary (what ``--json`` prints)."""
    failed = [r["trial"] for r in rows if not r["synchronized"]]
    finite = [r for r in rows if r["final_error"] is not None and np.isfinite(r["final_error"])]
    worst = max(finite, key=lambda r: r["final_error"] / r["bound"], default=None)
    if any(r["final_error"] is None or not np.isfinite(r["final_error"]) for r in rows):
        worst = next(r for r in rows if r["final_error"] is None or not np.isfinite(r["final_error"]))
    out = {
        "sweep": sweep.name,
        "trials": len(rows),
        "trials_planned": sweep.trials,
        "synchronized": len(rows) - len(failed),
        "pass_rate": (len(rows) - len(failed)) / len(rows) if rows else None,
        "failed": failed,
        "roundoff_limited": [r["trial"] for r in rows if r["roundoff_limited"]],
        "worst_error": None if worst is None or not np.isfinite(worst["final_error"]) else worst["final_error"],
        "worst_trial": None if worst is None else worst["trial"],
        "worst_error_over_bound": None if worst is None or not np.isfinite(worst["final_error"])
        else worst["final_error"] / worst["bound"],
        "max_agents": max((r["N"] for r in rows), default=None),
        "max_depth": max((r["depth"] for r in rows), default=None),
        "max_path_delay": max((r["max_path_delay"] for r in rows), default=None),
        "max_transient_peak": max((r["transient_peak"] for r in rows), default=None),
        "extended": sum(1 for r in rows if r["extensions"]),
        "trial_seconds": sum(r["seconds"] for r in rows),
        "observed_growth_per_hop": observed_growth(rows),
    }
    if amplification is not None:
        out["hop_amplification"] = amplification
    return out


def plot_sweep(rows: list[dict], path: str | Path, amplification: dict | None = None, title: str = "") -> None:
    """Three panels: settling step vs depth × max delay, final error vs N, transient peak vs depth (log)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    sync = np.array([r["synchronized"] for r in rows], bool)
    depth = np.array([r["depth"] for r in rows], float)
    dmax = np.array([max(r["max_delay"], r["max_protocol_delay"]) for r in rows], float)
    settle = np.array([np.nan if r["settling_step"] is None else r["settling_step"] for r in rows], float)
    fe = np.array([r["final_error"] for r in rows], float)
    N = np.array([r["N"] for r in rows], float)
    peak = np.array([r["transient_peak"] for r in rows], float)
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.8))
    for m, col, lab in ((sync, "tab:blue", "synchronized"), (~sync, "tab:red", "not synchronized")):
        if m.any():
            ax[0].scatter(depth[m] * dmax[m], settle[m], s=6, c=col, label=lab, alpha=0.6)
            ax[1].scatter(N[m], np.maximum(fe[m], 1e-300), s=6, c=col, label=lab, alpha=0.6)
            ax[2].scatter(depth[m], peak[m], s=6, c=col, label=lab, alpha=0.6)
    ax[0].set(xlabel="depth × max delay max(κ, κ̂)", ylabel="settling step", title="settling step")
    ax[1].set(xscale="log", yscale="log", xlabel="N (agents)", ylabel="max_i ‖e_i(T)‖", title="final error")
    bounds = [r["bound"] for r in rows]
    if bounds:
        ax[1].axhline(max(bounds), color="k", lw=0.8, ls="--", label="tolerance bound")
    ax[2].set(yscale="log", xlabel="tree depth", ylabel="max_k,i ‖e_i(k)‖", title="transient peak")
    if depth.size and np.isfinite(peak).any():
        d = np.arange(0, int(depth.max()) + 1)
        g = observed_growth(rows)
        scale = np.array([r["initial_scale"] or 1.0 for r in rows], float)
        dm = depth == depth.min()
        base = float(np.nanmax(peak[dm] / scale[dm]) * np.nanmax(scale))
        if g:
            ax[2].plot(d, base * g ** (d - depth.min()), "k--", lw=1, label=f"fit: ×{g:.3g} per hop")
        if amplification:
            gr = amplification.get("growth_rate")
            if gr and gr > 1:
                ax[2].plot(d, base * gr ** (d - depth.min()), "g:", lw=1.2,
                           label=f"predicted growth rate ×{gr:.3g} per hop")
            ax[2].set_ylim(bottom=max(np.nanmin(peak) / 10, 1e-300), top=np.nanmax(peak) * 100)
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    p = Path(path)
    _atomic_write(p, lambda tmp: fig.savefig(tmp, dpi=110, format=p.suffix.lstrip(".").lower() or "png"),
                  p.suffix or ".png")
    plt.close(fig)


def rerun_trial(sweep: Sweep, t: int, protocol=None) -> tuple[dict, str]:
    """Re-run trial t alone: (row, the trial as an ordinary scenario file with its final horizon)."""
    if isinstance(t, bool) or not isinstance(t, int) or t < 0:
        raise SweepError(f"--rerun: trial must be an integer ≥ 0; got {t!r}")
    if t >= sweep.trials:
        raise SweepError(f"--rerun: trial {t} does not exist (the sweep has trials 0 .. {sweep.trials - 1})")
    protocol = design_once(sweep) if protocol is None else protocol
    row = run_trial(Context(sweep, protocol), t)
    return row, trial_scenario_text(sweep, t, row["horizon"])


__all__ = ["COLUMNS", "Sweep", "SweepError", "builtin_sweep_names", "hop_amplification", "load_sweep",
           "parse_sweep", "plot_sweep", "rerun_trial", "run_sweep", "summarize", "trial_params",
           "trial_scenario_text"]
