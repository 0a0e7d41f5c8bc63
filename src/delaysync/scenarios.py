"""Scenario files (TOML, SPEC §5): load, validate strictly, resolve, and run.

A scenario names the agent model(s), the exosystem, the network and the protocol options.
Unknown keys are errors (a typo must never be ignored). Built-in scenarios are TOML files in
``delaysync/scenarios/`` and run by name.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import DelaysyncError, ScenarioError
from .models import Agent, Exosystem, as_matrix, as_vector
from .network import Tree, generate

TOP_KEYS = {"name", "description", "exosystem", "agent", "models", "network", "protocol", "simulation"}
EXO_KEYS = {"A", "C", "x0"}
AGENT_KEYS = {"A", "B", "C"}
MODEL_KEYS = {"A", "B", "C", "Cm", "labels", "name"}
NET_KEYS = {"root", "root_delay", "edges", "generator", "agents", "branching", "delay", "protocol_delay",
            "weight", "seed"}
PROTO_KEYS = {"kind", "K", "H", "method", "poles_K", "poles_H", "Q", "R", "Q_H", "R_H", "n_q", "target"}
SIM_KEYS = {"steps", "seed", "history", "tolerance", "initial", "initial_scale"}
KINDS = {"auto", "full-state", "partial-state", "heterogeneous"}


def builtin_files(folder: str) -> list[str]:
    """Names of the TOML files shipped in ``delaysync/<folder>/`` (without the suffix)."""
    files = resources.files("delaysync").joinpath(folder)
    try:
        return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))
    except (FileNotFoundError, NotADirectoryError):
        return []


def builtin_names() -> list[str]:
    """Names of the built-in scenarios."""
    return builtin_files("scenarios")


def builtin_text(name: str) -> str:
    """The TOML text of a built-in scenario."""
    if name not in builtin_names():
        raise ScenarioError(f"scenario: no built-in scenario {name!r}; see 'delaysync examples'")
    return resources.files("delaysync").joinpath("scenarios", name + ".toml").read_text(encoding="utf-8")


def read_toml_source(source, folder: str, what: str, error: type, hint: str) -> tuple[str, str]:
    """(text, default name) of a TOML path or of a built-in file of ``folder``; errors say ``what``."""
    p = Path(str(source))
    if p.suffix == ".toml" or p.exists():
        try:
            return p.read_text(encoding="utf-8"), p.stem
        except FileNotFoundError:
            raise error(f"{what}: file {str(source)!r} not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise error(f"{what}: cannot read {str(source)!r} ({exc})") from None
    if str(source) in builtin_files(folder):
        return resources.files("delaysync").joinpath(folder, f"{source}.toml").read_text(encoding="utf-8"), \
            str(source)
    raise error(f"{what}: {str(source)!r} is neither a file nor a built-in {what} ({hint})")


def read_scenario_text(source: str | Path) -> tuple[str, str]:
    """(text, default name) for a path or a built-in name."""
    return read_toml_source(source, "scenarios", "scenario", ScenarioError, "see 'delaysync examples'")


def check_keys(d, allowed, where: str, error: type = ScenarioError) -> None:
    """A table whose keys are all allowed: unknown keys are errors (a typo must not be ignored)."""
    if not isinstance(d, dict):
        raise error(f"{where} must be a table")
    unknown = sorted(set(d) - set(allowed))
    if unknown:
        raise error(f"{where}: unknown key(s) {', '.join(repr(k) for k in unknown)} "
                    f"(allowed: {', '.join(sorted(allowed))})")


def _int(v, where: str, minimum: int | None = 0) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ScenarioError(f"{where} must be an integer; got {v!r}")
    if minimum is not None and v < minimum:
        raise ScenarioError(f"{where} must be ≥ {minimum}; got {v!r}")
    return v


@dataclass
class Scenario:
    """A resolved scenario: models, exosystem, network and options."""

    name: str
    text: str
    exosystem: Exosystem
    tree: Tree
    agent: Agent | None = None
    models: list[Agent] = field(default_factory=list)
    model_index: np.ndarray | None = None
    protocol_options: dict = field(default_factory=dict)
    steps: int = 200
    seed: int | None = 0
    history: str = "zero"
    tolerance: float = 1e-6
    initial: dict | None = None
    initial_scale: float = 1.0
    description: str = ""

    @property
    def heterogeneous(self) -> bool:
        return self.agent is None

    @property
    def kind(self) -> str:
        return self.protocol_options.get("kind", "auto")

    def design(self):
        """Design the protocol from the agent model(s) (and, heterogeneous, the exosystem) only."""
        opts = dict(self.protocol_options)
        kind = opts.pop("kind", "auto")
        if self.heterogeneous:
            from .design_heterogeneous import design_heterogeneous

            if kind not in ("auto", "heterogeneous"):
                raise ScenarioError(f"protocol.kind: {kind!r} needs a single [agent]; [[models]] need 'heterogeneous'")
            return design_heterogeneous(self.models, self.exosystem, **opts)
        from .design import design

        if kind == "heterogeneous":
            raise ScenarioError("protocol.kind: 'heterogeneous' needs [[models]] tables (introspective agents)")
        for key in ("n_q", "target"):
            if key in opts:
                raise ScenarioError(f"protocol.{key} applies to heterogeneous scenarios only")
        return design(self.agent, kind, **opts)

    def agents_arg(self):
        return None if not self.heterogeneous else (self.models, self.model_index)

    def simulate(self, protocol=None, *, steps: int | None = None, seed=None, record=None, record_errors=False,
                 progress=None, memory_limit=None, engine="auto"):
        """Design (unless given) and simulate; returns a :class:`~delaysync.simulation.SimulationResult`."""
        from .simulation import simulate

        protocol = self.design() if protocol is None else protocol
        res = simulate(self.tree, protocol, self.exosystem, self.steps if steps is None else steps,
                       agents=self.agents_arg(), initial=self.initial, seed=self.seed if seed is None else seed,
                       history=self.history, tolerance=self.tolerance, record=record, record_errors=record_errors,
                       initial_scale=self.initial_scale, progress=progress, memory_limit=memory_limit, engine=engine)
        res.scenario_name = self.name
        res.scenario_text = self.text
        return res


def load_scenario(source: str | Path) -> Scenario:
    """Load a scenario from a TOML file path or a built-in name."""
    text, default_name = read_scenario_text(source)
    return parse_scenario(text, default_name)


def parse_scenario(text: str, default_name: str = "scenario") -> Scenario:
    """Parse and validate scenario TOML text."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario: invalid TOML ({exc})") from None
    check_keys(d, TOP_KEYS, "scenario")
    name = d.get("name", default_name)
    if not isinstance(name, str):
        raise ScenarioError("name must be a string")
    if "agent" in d and "models" in d:
        raise ScenarioError("scenario: give either [agent] (identical agents) or [[models]] (heterogeneous), not both")
    if "agent" not in d and "models" not in d:
        raise ScenarioError("scenario: missing [agent] (identical agents) or [[models]] (heterogeneous agents)")
    for sec in ("exosystem", "network"):
        if sec not in d:
            raise ScenarioError(f"scenario: missing [{sec}] table")

    # --- models
    agent = None
    models: list[Agent] = []
    model_labels: list = []
    if "agent" in d:
        check_keys(d["agent"], AGENT_KEYS, "agent")
        for k in ("A", "B", "C"):
            if k not in d["agent"]:
                raise ScenarioError(f"agent.{k} is missing")
        agent = Agent(d["agent"]["A"], d["agent"]["B"], d["agent"]["C"], name="agent")
    else:
        if not isinstance(d["models"], list) or not d["models"]:
            raise ScenarioError("models must be one or more [[models]] tables")
        for i, m in enumerate(d["models"]):
            where = f"models[{i}]"
            check_keys(m, MODEL_KEYS, where)
            for k in ("A", "B", "C"):
                if k not in m:
                    raise ScenarioError(f"{where}.{k} is missing")
            nm = m.get("name", where)
            if not isinstance(nm, str):
                raise ScenarioError(f"{where}.name must be a string")
            models.append(Agent(m["A"], m["B"], m["C"], m.get("Cm"), name=nm))
            labs = m.get("labels")
            if labs is not None and (not isinstance(labs, list)
                                     or not all(isinstance(x, (int, str)) and not isinstance(x, bool) for x in labs)):
                raise ScenarioError(f"{where}.labels must be a list of node labels (integers or strings)")
            model_labels.append(labs)

    # --- exosystem
    ex = d["exosystem"]
    check_keys(ex, EXO_KEYS, "exosystem")
    if "x0" not in ex:
        raise ScenarioError("exosystem.x0 is missing")
    if agent is not None:
        exo = Exosystem(ex.get("A", agent.A), ex.get("C", agent.C), ex["x0"])
        exo.check_matches(agent)
    else:
        for k in ("A", "C"):
            if k not in ex:
                raise ScenarioError(f"exosystem.{k} is missing")
        exo = Exosystem(ex["A"], ex["C"], ex["x0"])

    # --- network (a generated one is sized first: refuse before allocating, SPEC §6)
    _precheck_memory(d, agent, models)
    tree = _parse_network(d["network"])

    # --- heterogeneous assignment
    model_index = None
    if agent is None:
        model_index = _assign_models(tree, model_labels, d["network"])

    # --- protocol
    check_keys(d.get("protocol", {}), PROTO_KEYS, "protocol")
    proto = dict(d.get("protocol", {}))
    kind = proto.get("kind", "auto")
    if not isinstance(kind, str) or kind not in KINDS:
        raise ScenarioError(f"protocol.kind must be one of {sorted(KINDS)}; got {kind!r}")
    if "method" in proto and proto["method"] not in ("dare", "place"):
        raise ScenarioError(f"protocol.method must be 'dare' or 'place'; got {proto['method']!r}")
    if "target" in proto:
        t = proto["target"]
        check_keys(t, {"A", "B", "C"}, "protocol.target")
        for k in ("A", "B", "C"):
            if k not in t:
                raise ScenarioError(f"protocol.target.{k} is missing")
        proto["target"] = {k: as_matrix(t[k], f"protocol.target.{k}") for k in ("A", "B", "C")}
    if "n_q" in proto:
        _int(proto["n_q"], "protocol.n_q", 1)

    # --- simulation
    sim = d.get("simulation", {})
    check_keys(sim, SIM_KEYS, "simulation")
    steps = _int(sim.get("steps", 200), "simulation.steps")
    seed = sim.get("seed", 0)
    if seed is not None:
        _int(seed, "simulation.seed")
    history = sim.get("history", "zero")
    if history not in ("zero", "initial"):
        raise ScenarioError(f"simulation.history must be 'zero' or 'initial'; got {history!r}")
    tol = sim.get("tolerance", 1e-6)
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not 0 < tol < float("inf"):
        raise ScenarioError(f"simulation.tolerance must be a positive number; got {tol!r}")
    scale = sim.get("initial_scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0 <= scale < float("inf"):
        raise ScenarioError(f"simulation.initial_scale must be a finite number ≥ 0; got {scale!r}")
    initial = sim.get("initial")
    if initial is not None:
        if not isinstance(initial, dict):
            raise ScenarioError('simulation.initial must be a table { "label" = [x...] }')
        initial = _resolve_initial(tree, initial, agent, models, model_index)
    desc = d.get("description", "")
    if not isinstance(desc, str):
        raise ScenarioError("description must be a string")
    return Scenario(name=name, text=text, exosystem=exo, tree=tree, agent=agent, models=models,
                    model_index=model_index, protocol_options=proto, steps=steps, seed=seed, history=history,
                    tolerance=float(tol), initial=initial, initial_scale=float(scale), description=str(desc))


def _resolve_initial(tree, initial, agent, models, model_index) -> dict:
    out = {}
    for key, vec in initial.items():
        i = tree.find(key)
        if i is None:
            raise ScenarioError(f"simulation.initial: node {key!r} is not in the network")
        n = agent.n if agent is not None else models[model_index[i]].n
        if not isinstance(vec, list) or any(isinstance(v, (list, dict)) for v in vec):
            raise ScenarioError(f"simulation.initial[{key!r}] must be a list of {n} finite numbers")
        out[tree.labels[i]] = as_vector(vec, f"simulation.initial[{key!r}]", size=n)
    return out


def _precheck_memory(d: dict, agent, models) -> None:
    """For a generated network, compare the memory estimate with what is available, cheaply."""
    net, sim = d["network"], d.get("simulation", {})
    if not isinstance(net, dict) or "generator" not in net or not isinstance(sim, dict):
        return
    N, steps = net.get("agents"), sim.get("steps", 200)
    if isinstance(N, bool) or not isinstance(N, int) or N < 1 or isinstance(steps, bool) or not isinstance(steps, int):
        return  # the generator and the [simulation] parser report these

    def ok(v):
        return isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 2**40

    def top(v, default):
        v = default if v is None else v
        if isinstance(v, list):
            return max(v) if v and all(ok(x) for x in v) else None
        return v if ok(v) else None

    kap = top(net.get("delay"), 1)
    kaph = top(net.get("protocol_delay"), kap)
    if kap is None or kaph is None or steps < 0:
        return
    from .simulation import check_scenario_memory

    n = agent.n if agent is not None else max(m.n for m in models)
    p = agent.p if agent is not None else models[0].p
    check_scenario_memory(N, steps, n, p, kap, kaph)


def _parse_network(net: dict) -> Tree:
    check_keys(net, NET_KEYS, "network")
    if "generator" in net:
        if "edges" in net or "root" in net:
            raise ScenarioError("network: give either 'generator' or 'root'/'edges', not both")
        gen = net["generator"]
        if not isinstance(gen, str):
            raise ScenarioError("network.generator must be a string")
        if "agents" not in net:
            raise ScenarioError("network.agents is missing (number of agents for the generator)")
        agents = _int(net["agents"], "network.agents", 1)
        seed = net.get("seed")
        if seed is not None:
            _int(seed, "network.seed")
        kw = dict(delay=net.get("delay", 1), protocol_delay=net.get("protocol_delay"),
                  root_delay=net.get("root_delay", 0), weight=net.get("weight", 1.0), seed=seed)
        if gen == "kary":
            kw["branching"] = _int(net.get("branching", 2), "network.branching", 1)
        elif "branching" in net:
            raise ScenarioError("network.branching applies to generator = 'kary' only")
        return generate(gen, agents, **kw)
    for k in ("delay", "protocol_delay", "weight", "agents", "branching", "seed"):
        if k in net:
            raise ScenarioError(f"network.{k} applies to a generated network (generator = ...) only")
    if "edges" not in net and "root" not in net:
        raise ScenarioError("network: give 'root' and 'edges', or a 'generator'")
    edges = net.get("edges", [])
    if not isinstance(edges, list):
        raise ScenarioError("network.edges must be a list of { parent, child, ... } tables")
    for i, e in enumerate(edges):
        if not isinstance(e, dict):
            raise ScenarioError(f"network.edges[{i}] must be a table {{ parent = ..., child = ... }}")
    return Tree.from_edges(edges, root=net.get("root"), root_delay=net.get("root_delay", 0))


def _assign_models(tree: Tree, model_labels: list, net: dict) -> np.ndarray:
    N = tree.n_agents
    which = np.full(N, -1, dtype=np.int64)
    with_labels = [i for i, labs in enumerate(model_labels) if labs is not None]
    without = [i for i, labs in enumerate(model_labels) if labs is None]
    for mi in with_labels:
        for lab in model_labels[mi]:
            i = tree.find(lab)
            if i is None:
                raise ScenarioError(f"models[{mi}].labels: node {lab!r} is not in the network")
            if which[i] >= 0:
                raise ScenarioError(f"models[{mi}].labels: node {lab!r} already has model {int(which[i])}")
            which[i] = mi
    free = np.flatnonzero(which < 0)
    if free.size:
        if not without:
            raise ScenarioError(f"models: node {tree.labels[int(free[0])]!r} has no model "
                                "(list it in some [[models]].labels)")
        # deal the label-less models to the remaining agents in turn, in label order 1..N
        order = free  # generated trees: internal order is already label order 1..N
        if not isinstance(tree.labels, range):
            # explicit edges: deal in the order of the labels (ints before strings), not the tree's order
            labs = [tree.labels[i] for i in free]
            keys = [(0, lab, "") if isinstance(lab, int) else (1, 0, str(lab)) for lab in labs]
            order = free[sorted(range(free.size), key=keys.__getitem__)]
        which[order] = np.asarray(without, dtype=np.int64)[np.arange(order.size) % len(without)]
    return which


def scenario_error_context(exc: Exception) -> str:
    """One line for the CLI."""
    if isinstance(exc, DelaysyncError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"
