"""The sweep file (TOML): the system to design once, and the ranges of the random trials.

Schema (unknown keys are errors naming the key)::

    name = "sweep-homogeneous"      # a plain name: no '/', '\\', '..' (it names NAME.csv in the working folder)
    description = "..."
    base = "paper-ex1-case3"        # built-in scenario name or path: models, exosystem, protocol,
                                    # simulation.history/tolerance are taken from it
    # instead of (or overriding) the base: [agent] | [[models]], [exosystem], [protocol] tables,
    # exactly as in a scenario file ([[models]] labels are ignored: models are dealt)
    trials = 10000                  # at most MAX_TRIALS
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
    settle_base = 60                # horizon rule (see delaysync.sweep.trials.horizon); finite, ≥ 0
    settle_per_depth = 25
    max_extensions = 4
"""

from __future__ import annotations

import hashlib
import json
import math
import unicodedata
from dataclasses import dataclass, field, replace

from .._validate import as_bool, as_float, as_int
from ..errors import ScenarioError
from ..io.scenario import Scenario, build_scenario, read_scenario_text
from ..io.schema import NetworkSpec, ScenarioSpec, SimulationSpec, SystemSpec, check_history, check_tolerance
from ..io.toml import builtin_files, check_keys, parse_toml, read_toml_source

__all__ = [
    "MAX_TRIALS",
    "Ranges",
    "Sweep",
    "SweepError",
    "builtin_sweep_names",
    "check_sweep_name",
    "load_sweep",
    "parse_sweep",
    "read_sweep_text",
]


class SweepError(ScenarioError):
    """A sweep file or sweep option is malformed (exit code 2 in the CLI)."""


TOP_KEYS = {
    "name",
    "description",
    "base",
    "agent",
    "models",
    "exosystem",
    "protocol",
    "trials",
    "seed",
    "batch",
    "ranges",
    "simulation",
}
RANGE_KEYS = {
    "agents",
    "log_uniform",
    "branching",
    "delay",
    "protocol_delay",
    "root_delay",
    "weight",
    "initial_scale",
    "loss",
    "jitter",
}
GENERATOR_NAMES = ("random", "path", "star", "kary")
SIM_KEYS = {"tolerance", "history", "settle_base", "settle_per_depth", "max_extensions"}
DEALING = ("cycle", "random")
#: Most trials one sweep may plan: the table is rewritten after every batch, so far more is no sweep to run.
MAX_TRIALS = 10**7
#: Largest integer in a range (agents, branching, delays): the generators' delay bound, far below int64.
MAX_RANGE_INT = 2**40
MAX_SETTLE = 1e12  #: bound of settle_base and settle_per_depth (a horizon beyond any run, still an int64)


@dataclass
class Ranges:
    """The ranges of one generator's trials (an integer/number, or [min, max])."""

    agents: tuple[int, int] = (3, 100)
    log_uniform: bool = False
    branching: tuple[int, int] = (2, 2)
    delay: object = 1
    protocol_delay: object = None
    root_delay: tuple[int, int] = (0, 0)
    weight: object = 1.0
    initial_scale: tuple[float, float] = (1.0, 1.0)
    #: non-ideal links per trial: loss rate uniform in [min, max], jitter [0, J] with J an integer in [min, max]
    loss: tuple[float, float] = (0.0, 0.0)
    jitter: tuple[int, int] = (0, 0)

    def fingerprint_dict(self) -> dict:
        """The ranges as hashed by :meth:`Sweep.fingerprint`; ideal links leave it as it was before links."""
        d = dict(vars(self))
        if self.loss == (0.0, 0.0) and self.jitter == (0, 0):
            d.pop("loss"), d.pop("jitter")
        return d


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
    system: SystemSpec
    text: str = ""
    scenario: Scenario | None = field(default=None, repr=False)  # the 1-agent template scenario

    @property
    def heterogeneous(self) -> bool:
        return self.system.heterogeneous

    @property
    def n_models(self) -> int:
        return len(self.system.models) if self.heterogeneous else 1

    @property
    def template(self) -> dict:
        """The system tables as TOML writes them (models without labels)."""
        return self.system.to_dict()

    def fingerprint(self) -> str:
        """Hash of everything that determines trial t's numbers (not the number of trials)."""
        d = {
            "seed": self.seed,
            "generators": self.generators,
            "dealing": self.dealing,
            "tol": self.tolerance,
            "history": self.history,
            "rule": [self.settle_base, self.settle_per_depth, self.max_extensions],
            "horizon_from": "information_horizon",  # 0.2 started from max κ_ir: its tables do not resume
            "ranges": {g: r.fingerprint_dict() for g, r in self.ranges.items()},
            "template": self.template,
        }
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def weight_range(self) -> tuple[float, float]:
        """The smallest and largest link weight any trial can draw."""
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
    """The text of a sweep file or a built-in sweep, and the name it defaults to.

    Parameters
    ----------
    source : str or pathlib.Path

    Returns
    -------
    text, default_name : str
    """
    return read_toml_source(source, "sweeps", "sweep", SweepError, ", ".join(builtin_sweep_names()) or "none")


def load_sweep(source, trials: int | None = None) -> Sweep:
    """Load a sweep from a TOML path or a built-in name (``sweep-homogeneous``, ``sweep-heterogeneous``).

    Parameters
    ----------
    source : str or pathlib.Path
        A sweep file, or a built-in name (``delaysync show sweep-homogeneous`` prints one with
        every key).
    trials : int, optional
        Overrides the file's number of trials (the CLI's ``--trials``).

    Returns
    -------
    Sweep
        The validated sweep (its base scenario, ranges and simulation rule).

    Raises
    ------
    SweepError
        For a missing file, invalid TOML, an unknown key or a bad value (the message names it).

    Examples
    --------
    >>> import delaysync as ds
    >>> sweep = ds.load_sweep("sweep-homogeneous", trials=5)
    >>> sweep.trials, sweep.generators
    (5, ('random', 'kary', 'star', 'path'))
    """
    text, default = read_sweep_text(source)
    return parse_sweep(text, default, trials=trials)


def check_sweep_name(name, where: str = "sweep.name") -> str:
    """A sweep name is a name, not a path: the table NAME.csv must stay in the working folder.

    Refused: a non-string, the empty name, ``.`` and ``..``, and any name holding ``/``, ``\\`` or NUL;
    a name starting with ``-`` (``NAME.csv`` would read as an option to the next command given it);
    and any control, format or unassigned character (Unicode categories C*, Zl, Zp: tabs, escapes,
    zero-width characters, the bidi overrides such as U+202E that make ``exe.csv`` print as ``vsc.exe``).
    """
    if not isinstance(name, str):
        raise SweepError(f"{where} must be a string")
    if name in ("", ".", "..") or any(ch in name for ch in ("/", "\\", "\0")):
        raise SweepError(
            f"{where} must be a plain name (no '/', '\\\\', NUL, '.' or '..'): it names the "
            f"files NAME.csv in the working folder; got {name!r}"
        )
    if name.startswith("-"):
        raise SweepError(
            f"{where} must not start with '-' (NAME.csv would read as a command-line option); got {name!r}"
        )
    bad = [ch for ch in name if unicodedata.category(ch)[0] == "C" or unicodedata.category(ch) in ("Zl", "Zp")]
    if bad:
        raise SweepError(
            f"{where} must not hold control, format or bidi characters; got {name!r} "
            f"(U+{ord(bad[0]):04X} {unicodedata.name(bad[0], 'unnamed')})"
        )
    return name


def _int_range(v, where: str, minimum: int) -> tuple[int, int]:
    vals = v if isinstance(v, list) else [v, v]
    if len(vals) != 2:
        raise SweepError(f"{where} must be an integer or [min, max] of integers; got {v!r}")
    lo, hi = (as_int(x, where, low=minimum, high=MAX_RANGE_INT, error=SweepError) for x in vals)
    if hi < lo:
        raise SweepError(f"{where}: max {hi} < min {lo}")
    return lo, hi


def _float_range(v, where: str, positive: bool) -> tuple[float, float]:
    vals = v if isinstance(v, list) else [v, v]
    if len(vals) != 2:
        raise SweepError(f"{where} must be a number or [min, max]; got {v!r}")
    lo, hi = (as_float(x, where, positive=positive, nonnegative=not positive, error=SweepError) for x in vals)
    if hi < lo:
        raise SweepError(f"{where}: max {hi} < min {lo}")
    return lo, hi


def _parse_ranges(d: dict, where: str, into: Ranges) -> Ranges:
    r = replace(into)
    if "agents" in d:
        r.agents = _int_range(d["agents"], f"{where}.agents", 1)
    if "log_uniform" in d:
        r.log_uniform = as_bool(d["log_uniform"], f"{where}.log_uniform", error=SweepError)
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
    if "loss" in d:
        r.loss = _float_range(d["loss"], f"{where}.loss", False)
        if not r.loss[1] < 1.0:
            raise SweepError(f"{where}.loss must be in [0, 1) (a probability below 1); got {d['loss']!r}")
    if "jitter" in d:
        r.jitter = _int_range(d["jitter"], f"{where}.jitter", 0)
    return r


def _generators(rg: dict) -> list[str]:
    gens = rg.get("generator", "random")
    gens = [gens] if isinstance(gens, str) else gens
    if not isinstance(gens, list) or not gens or not all(isinstance(g, str) for g in gens):
        raise SweepError("ranges.generator must be a generator name or a list of them")
    for g in gens:
        if g not in GENERATOR_NAMES:
            raise SweepError(f"ranges.generator: unknown generator {g!r}; choose from {list(GENERATOR_NAMES)}")
    return gens


def _parse_all_ranges(rg) -> tuple[list[str], str, dict]:
    """(generators, dealing, generator → Ranges) of the ``[ranges]`` table."""
    check_keys(rg, RANGE_KEYS | {"generator", "models"} | set(GENERATOR_NAMES), "ranges", SweepError)
    gens = _generators(rg)
    dealing = rg.get("models", "cycle")
    if not isinstance(dealing, str) or dealing not in DEALING:
        raise SweepError(f"ranges.models must be 'cycle' or 'random'; got {dealing!r}")
    common = _parse_ranges({k: v for k, v in rg.items() if k in RANGE_KEYS}, "ranges", Ranges())
    for g in GENERATOR_NAMES:
        if g in rg:
            check_keys(rg[g], RANGE_KEYS, f"ranges.{g}", SweepError)
            if g not in gens:
                raise SweepError(f"ranges.{g}: generator {g!r} is not in ranges.generator")
    per = {g: _parse_ranges(rg.get(g, {}), f"ranges.{g}", common) for g in dict.fromkeys(gens)}
    return gens, dealing, per


def _system(d: dict) -> tuple[SystemSpec, dict]:
    """The system tables (base, then the file's own tables over it) and the base's ``[simulation]``."""
    tpl: dict = {}
    base_sim: dict = {}
    if "base" in d:
        if not isinstance(d["base"], str):
            raise SweepError("sweep.base must be a scenario name or path (a string)")
        bd = parse_toml(read_scenario_text(d["base"])[0], f"sweep.base: {d['base']!r}", SweepError)
        tpl = {k: bd[k] for k in ("exosystem", "agent", "models", "protocol") if k in bd}
        base_sim = bd.get("simulation", {}) if isinstance(bd.get("simulation", {}), dict) else {}
    if "agent" in d and "models" in d:
        raise SweepError("sweep: give either [agent] or [[models]], not both")
    for own, other in (("agent", "models"), ("models", "agent")):
        if own in d:
            tpl.pop(other, None)
            tpl[own] = d[own]
    tpl.update({k: d[k] for k in ("exosystem", "protocol") if k in d})
    if "agent" not in tpl and "models" not in tpl:
        raise SweepError("sweep: missing the agent model(s): give base = SCENARIO, or [agent] or [[models]]")
    if "exosystem" not in tpl:
        raise SweepError("sweep: missing [exosystem] (or base = SCENARIO)")
    if "models" in tpl and isinstance(tpl["models"], list):  # labels are ignored: a sweep deals its models
        tpl["models"] = [
            {k: v for k, v in m.items() if k != "labels"} if isinstance(m, dict) else m for m in tpl["models"]
        ]
    system = SystemSpec.from_dict(tpl, "sweep", SweepError)
    return system, base_sim


def _rule(sim: dict, base_sim: dict) -> dict:
    """The ``[simulation]`` options of a sweep: tolerance, history and the horizon rule."""
    check_keys(sim, SIM_KEYS, "simulation", SweepError)
    out = {
        "tolerance": check_tolerance(
            sim.get("tolerance", base_sim.get("tolerance", 1e-6)), "simulation.tolerance", SweepError
        ),
        "history": check_history(sim.get("history", base_sim.get("history", "zero")), "simulation.history", SweepError),
    }
    for k, dflt in (("settle_base", 60), ("settle_per_depth", 25)):
        out[k] = as_float(sim.get(k, dflt), f"simulation.{k}", nonnegative=True, error=SweepError)
        if out[k] > MAX_SETTLE:  # the horizon H + base + per_depth·depth must stay an int64 step count
            raise SweepError(f"simulation.{k} = {out[k]!r} is too large (at most {MAX_SETTLE:g} steps)")
    out["max_extensions"] = as_int(
        sim.get("max_extensions", 4), "simulation.max_extensions", low=0, high=64, error=SweepError
    )
    return out


def parse_sweep(text: str, default_name: str = "sweep", trials: int | None = None) -> Sweep:
    """Parse and validate sweep TOML text (strict: unknown keys are errors).

    Parameters
    ----------
    text : str
    default_name : str
        The sweep's name unless the text sets ``name``.
    trials : int, optional
        Overrides the file's number of trials (``--trials``).

    Returns
    -------
    Sweep
        The validated sweep of ``text``.

    Raises
    ------
    SweepError
        As :func:`load_sweep`.
    """
    d = parse_toml(text, "sweep", SweepError)
    check_keys(d, TOP_KEYS, "sweep", SweepError)
    name = check_sweep_name(d.get("name", default_name))
    desc = d.get("description", "")
    if not isinstance(desc, str):
        raise SweepError("sweep.description must be a string")
    system, base_sim = _system(d)
    where = "sweep.trials" if trials is None else "--trials"
    n = as_int(d.get("trials", 100) if trials is None else trials, where, low=1, high=MAX_TRIALS, error=SweepError)
    seed = as_int(d.get("seed", 0), "sweep.seed", low=0, error=SweepError)
    batch = as_int(d.get("batch", 25), "sweep.batch", low=1, high=MAX_TRIALS, error=SweepError)
    gens, dealing, per = _parse_all_ranges(d.get("ranges", {}))
    for g, r in per.items():
        if r.log_uniform and r.agents[0] < 1:
            raise SweepError(f"ranges.{g}.agents: log-uniform N needs min ≥ 1")
    sw = Sweep(
        name=name,
        description=desc,
        trials=n,
        seed=seed,
        batch=batch,
        generators=tuple(gens),
        ranges=per,
        dealing=dealing,
        system=system,
        text=text,
        **_rule(d.get("simulation", {}), base_sim),
    )
    sw.scenario = build_scenario(template_spec(sw))  # the models, exosystem and protocol options, validated
    _precheck_memory(sw)
    return sw


def template_spec(sweep: Sweep) -> ScenarioSpec:
    """The sweep's system on a one-agent network: what the protocol is designed from."""
    sim = SimulationSpec(steps=0, seed=0, history=sweep.history, tolerance=sweep.tolerance)
    return ScenarioSpec(f"{sweep.name}-template", sweep.system, NetworkSpec({"generator": "path", "agents": 1}), sim)


def _precheck_memory(sweep: Sweep) -> None:
    """Refuse up front a sweep whose largest trees cannot fit in memory (like ``run`` does)."""
    from ..simulation.memory import check_system_memory

    sc = sweep.scenario
    for r in sweep.ranges.values():
        kappa = max(r.delay) if isinstance(r.delay, list) else r.delay
        pd = r.protocol_delay if r.protocol_delay is not None else kappa
        kappa_hat = max(pd) if isinstance(pd, list) else pd
        check_system_memory(r.agents[1], r.root_delay[0] + 10, sc.agent, sc.models, kappa, kappa_hat)
