"""The one typed schema of the tables a scenario file holds, shared by scenarios and sweeps.

Each table of a scenario file is a frozen dataclass with ``from_table`` (strict:
unknown keys and wrong types are errors naming the field) and ``to_dict`` (the table as TOML
writes it). Matrices are kept as written (lists of rows) so that a table read and written again
is the same table; they become arrays where the models are built (:meth:`ModelSpec.agent`).

A sweep file holds the same ``[agent]``/``[[models]]``, ``[exosystem]`` and ``[protocol]``
tables (:class:`SystemSpec`); each of its trials is a :class:`ScenarioSpec` with a generated
``[network]`` and a ``[simulation]`` of its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .._validate import as_float, as_int, as_matrix
from ..errors import ScenarioError
from ..models import Agent, Exosystem
from ..simulation.links import LINK_KEYS, Links
from .matfile import MAT_KEY
from .toml import check_keys

__all__ = [
    "ExosystemSpec",
    "ModelSpec",
    "NetworkSpec",
    "ProtocolSpec",
    "ScenarioSpec",
    "SimulationSpec",
    "SystemSpec",
    "check_history",
    "check_tolerance",
    "KEY_DOCS",
    "TABLES",
]

TOP_KEYS = {"name", "description", "exosystem", "agent", "models", "network", "protocol", "simulation", "links"}
EXO_KEYS = {"A", "C", "x0"}
AGENT_KEYS = {"A", "B", "C"}
MODEL_KEYS = {"A", "B", "C", "Cm", "labels", "name"}
NET_KEYS = {
    "root",
    "root_delay",
    "edges",
    "generator",
    "agents",
    "branching",
    "delay",
    "protocol_delay",
    "weight",
    "seed",
}
PROTO_KEYS = {"kind", "K", "H", "method", "poles_K", "poles_H", "Q", "R", "Q_H", "R_H", "n_q", "target"}
GENERIC_KEYS = {"kind", "Ac", "B1", "B2", "Bz", "Fc", "Hc"}  #: kind = "generic": the matrices as given
SIM_KEYS = {"steps", "seed", "history", "tolerance", "initial", "initial_scale"}
KINDS = ("auto", "full-state", "partial-state", "heterogeneous", "generic")
HISTORIES = ("zero", "initial")

#: Every table of a scenario file: (TOML header, the keys it takes, what it is). The scenario-file
#: reference of the documentation is generated from this and :data:`KEY_DOCS`.
TABLES = (
    (
        "(top level)",
        TOP_KEYS - {"exosystem", "agent", "models", "network", "protocol", "simulation", "links"},
        "The scenario's name and description.",
    ),
    ("[exosystem]", EXO_KEYS | {MAT_KEY}, "The reference generator x_r(k+1) = A x_r, y_r = C x_r."),
    ("[agent]", AGENT_KEYS | {MAT_KEY}, "Identical agents: one model (C = I means full-state coupling)."),
    ("[[models]]", MODEL_KEYS | {MAT_KEY}, "Heterogeneous agents: one table per model, with the labels using it."),
    ("[network]", NET_KEYS, "The directed spanning tree: given by its edges, or generated."),
    ("[protocol]", PROTO_KEYS | GENERIC_KEYS, 'How the protocol is designed (or given, kind = "generic").'),
    ("[simulation]", SIM_KEYS, "The run: horizon, initial states, tolerance of the verdict."),
    ("[links]", LINK_KEYS, "Non-ideal links: random extra delay (jitter) and packet loss."),
)

_MAT = "a MATLAB .mat file (path relative to the scenario file) holding the matrices as variables"
#: One line per key, per table (the header of :data:`TABLES`).
KEY_DOCS = {
    "(top level)": {"name": "the scenario's name (default: the file's stem)", "description": "one line of text"},
    "[exosystem]": {
        "A": "A_r (r×r); identical agents: default the agents' A",
        "C": "C_r (p×r); identical agents: default the agents' C",
        "x0": "x_r(0), r numbers",
        "mat": _MAT + "; A, C, x0 then name variables (default the variables A, C, x0)",
    },
    "[agent]": {
        "A": "n×n state matrix, all eigenvalues in the closed unit disc",
        "B": "n×m input matrix",
        "C": "p×n output matrix",
        "mat": _MAT + "; A, B, C then name variables (default the variables A, B, C)",
    },
    "[[models]]": {
        "A": "n_i×n_i state matrix",
        "B": "n_i×m_i input matrix",
        "C": "p×n_i output matrix (p common to every model)",
        "Cm": "q_i×n_i local measurement z_i = C^m x_i (default identity)",
        "labels": "the agents using this model (with a generator: omitted, models are dealt in turn)",
        "name": "the model's name in messages and figures",
        "mat": _MAT + "; A, B, C, Cm then name variables (default the variables of those names)",
    },
    "[network]": {
        "root": "label of the root, the agent that hears the exosystem",
        "root_delay": "κ_1r, the delay of the exosystem → root channel (integer ≥ 0)",
        "edges": "list of { parent, child, weight = 1.0, delay = 0, protocol_delay = delay } tables",
        "generator": '"random" (random recursive tree), "random-counter" (the same law, preorder labels, '
        'any subtree drawn alone: a run over a cluster never builds it), "path", "star" or "kary"',
        "agents": "number of agents of a generated tree (labels 1..agents)",
        "branching": 'children per node, generator = "kary" only',
        "delay": "κ of every generated link: an integer, or [min, max] drawn uniformly per link",
        "protocol_delay": "κ̂ of every generated link: an integer or [min, max] (default: delay)",
        "weight": "a_ij of every generated link: a number or [min, max]",
        "seed": "seed of the generated tree and its delays",
    },
    "[protocol]": {
        "kind": '"auto" (default), "full-state", "partial-state", "heterogeneous" or "generic"',
        "K": "the gain K, given instead of designed (checked: A − BK Schur)",
        "H": "the observer gain H, given instead of designed (checked: A − HC Schur)",
        "method": '"dare" (default: Riccati, Q = I, R = I) or "place" (pole placement)',
        "poles_K": 'closed-loop poles of A − BK for method = "place"',
        "poles_H": 'closed-loop poles of A − HC for method = "place"',
        "Q": "state weight of the Riccati design of K",
        "R": "input weight of the Riccati design of K",
        "Q_H": "state weight of the dual Riccati design of H",
        "R_H": "output weight of the dual Riccati design of H",
        "n_q": "heterogeneous: the target's uniform rank (default: the largest infinite-zero order)",
        "target": "heterogeneous: the target model { A, B, C } instead of the designed one",
        "Ac": 'kind = "generic": A_c of the protocol x_c(k+1) = A_c x_c + B_1 ζ̄ + B_2 ζ̂ + B_z z',
        "B1": 'kind = "generic": B_1, the input matrix of ζ̄',
        "B2": 'kind = "generic": B_2, the input matrix of ζ̂',
        "Bz": 'kind = "generic": B_z, the input matrix of the local measurement z',
        "Fc": 'kind = "generic": u = F_c x_c',
        "Hc": 'kind = "generic": ξ = H_c x_c, the shared variable',
    },
    "[simulation]": {
        "steps": "horizon T (k = 0..T)",
        "seed": "seed of the random initial agent states",
        "history": '"zero" (default: nothing received counts as 0) or "initial" (the sender\'s initial value)',
        "tolerance": "the verdict's tolerance: synchronized when max_i ‖e_i‖ ≤ tolerance·(1 + max_k ‖ref(k)‖)",
        "initial": 'explicit agent states by label, { "1" = [x...], ... }; the others are drawn',
        "initial_scale": "standard deviation of the drawn initial states (default 1)",
    },
    "[links]": {
        "jitter": "[lo, hi]: extra integer delay per sample, drawn uniformly",
        "jitter_pattern": "a deterministic list of extra delays, repeated",
        "loss": "probability in [0, 1) that a sample is lost (the newest arrived sample is held)",
        "seed": "seed of the jitter and loss draws",
        "align": "true: pair y and ξ by send step (the newest step both arrived); the link acts as max(κ, κ̂)",
        "packets": '"independent" (default: one draw per channel) or "joint" (y and ξ in one packet, one draw)',
    },
}


def check_tolerance(v, where: str, error: type = ScenarioError) -> float:
    """The tolerance: a finite positive number."""
    return as_float(v, where, positive=True, error=error)


def check_history(v, where: str, error: type = ScenarioError) -> str:
    """The pre-history of the delayed signals: ``"zero"`` or ``"initial"``."""
    if not isinstance(v, str) or v not in HISTORIES:
        raise error(f"{where} must be 'zero' or 'initial'; got {v!r}")
    return v


def _string(v, where: str, error: type) -> str:
    if not isinstance(v, str):
        raise error(f"{where} must be a string")
    return v


@dataclass(frozen=True)
class ModelSpec:
    """One agent model: the ``[agent]`` table or one ``[[models]]`` table (matrices as written)."""

    A: object
    B: object
    C: object
    Cm: object = None
    name: str | None = None
    labels: tuple | None = None

    @classmethod
    def from_table(cls, t, where: str, keys=MODEL_KEYS, error: type = ScenarioError) -> ModelSpec:
        check_keys(t, keys, where, error)
        for k in ("A", "B", "C"):
            if k not in t:
                raise error(f"{where}.{k} is missing")
        name = _string(t["name"], f"{where}.name", error) if "name" in t else None
        labels = t.get("labels")
        if labels is not None:
            if not isinstance(labels, list) or not all(
                isinstance(x, (int, str)) and not isinstance(x, bool) for x in labels
            ):
                raise error(f"{where}.labels must be a list of node labels (integers or strings)")
            labels = tuple(labels)
        return cls(t["A"], t["B"], t["C"], t.get("Cm"), name, labels)

    def agent(self, default_name: str) -> Agent:
        """The :class:`~delaysync.models.Agent` of this table (validated by the model)."""
        return Agent(self.A, self.B, self.C, self.Cm, name=self.name or default_name)

    def to_dict(self) -> dict:
        d = {
            "name": self.name,
            "A": self.A,
            "B": self.B,
            "C": self.C,
            "Cm": self.Cm,
            "labels": None if self.labels is None else list(self.labels),
        }
        return {k: v for k, v in d.items() if v is not None}


@dataclass(frozen=True)
class ExosystemSpec:
    """The ``[exosystem]`` table; with identical agents A and C default to the agent's."""

    x0: object
    A: object = None
    C: object = None

    @classmethod
    def from_table(cls, t, error: type = ScenarioError) -> ExosystemSpec:
        check_keys(t, EXO_KEYS, "exosystem", error)
        if "x0" not in t:
            raise error("exosystem.x0 is missing")
        return cls(t["x0"], t.get("A"), t.get("C"))

    def build(self, agent: Agent | None, error: type = ScenarioError) -> Exosystem:
        """The exosystem: checked against ``agent`` (identical agents) or complete (heterogeneous)."""
        if agent is not None:
            exo = Exosystem(agent.A if self.A is None else self.A, agent.C if self.C is None else self.C, self.x0)
            exo.check_matches(agent)
            return exo
        for k in ("A", "C"):
            if getattr(self, k) is None:
                raise error(f"exosystem.{k} is missing")
        return Exosystem(self.A, self.C, self.x0)

    def to_dict(self) -> dict:
        return {k: v for k, v in (("A", self.A), ("C", self.C), ("x0", self.x0)) if v is not None}


@dataclass(frozen=True)
class ProtocolSpec:
    """The ``[protocol]`` table: the kind and the design options, as written."""

    options: dict = field(default_factory=dict)

    @classmethod
    def from_table(cls, t, error: type = ScenarioError) -> ProtocolSpec:
        kind = t.get("kind", "auto") if isinstance(t, dict) else None
        if kind == "generic":
            check_keys(t, GENERIC_KEYS, "protocol", error)
            for k in ("Ac", "B1", "Fc", "Hc"):
                if k not in t:
                    raise error(f"protocol.{k} is missing (kind = 'generic' takes Ac, B1, B2, Bz, Fc, Hc)")
            return cls(dict(t))
        check_keys(t, PROTO_KEYS, "protocol", error)
        if not isinstance(kind, str) or kind not in KINDS:
            raise error(f"protocol.kind must be one of {sorted(KINDS)}; got {kind!r}")
        if "method" in t and t["method"] not in ("dare", "place"):
            raise error(f"protocol.method must be 'dare' or 'place'; got {t['method']!r}")
        if "target" in t:
            check_keys(t["target"], {"A", "B", "C"}, "protocol.target", error)
            for k in ("A", "B", "C"):
                if k not in t["target"]:
                    raise error(f"protocol.target.{k} is missing")
                as_matrix(t["target"][k], f"protocol.target.{k}", error=error)
        if "n_q" in t:
            as_int(t["n_q"], "protocol.n_q", low=1, error=error)
        return cls(dict(t))

    @property
    def kind(self) -> str:
        return self.options.get("kind", "auto")

    def design_options(self) -> dict:
        """The options as the design functions take them (``target`` as arrays)."""
        opts = dict(self.options)
        if "target" in opts:
            opts["target"] = {k: as_matrix(v, f"protocol.target.{k}") for k, v in opts["target"].items()}
        return opts

    def to_dict(self) -> dict:
        return dict(self.options)


@dataclass(frozen=True)
class NetworkSpec:
    """The ``[network]`` table: explicit ``root``/``edges`` or a ``generator`` (built by the loader)."""

    table: dict

    @classmethod
    def from_table(cls, t, error: type = ScenarioError) -> NetworkSpec:
        check_keys(t, NET_KEYS, "network", error)
        if "generator" in t:
            if "edges" in t or "root" in t:
                raise error("network: give either 'generator' or 'root'/'edges', not both")
            if not isinstance(t["generator"], str):
                raise error("network.generator must be a string")
            if "agents" not in t:
                raise error("network.agents is missing (number of agents for the generator)")
            if "branching" in t and t["generator"] != "kary":
                raise error("network.branching applies to generator = 'kary' only")
            return cls(dict(t))
        for k in ("delay", "protocol_delay", "weight", "agents", "branching", "seed"):
            if k in t:
                raise error(f"network.{k} applies to a generated network (generator = ...) only")
        if "edges" not in t and "root" not in t:
            raise error("network: give 'root' and 'edges', or a 'generator'")
        edges = t.get("edges", [])
        if not isinstance(edges, list):
            raise error("network.edges must be a list of { parent, child, ... } tables")
        for i, e in enumerate(edges):
            if not isinstance(e, dict):
                raise error(f"network.edges[{i}] must be a table {{ parent = ..., child = ... }}")
        return cls(dict(t))

    @property
    def generated(self) -> bool:
        return "generator" in self.table

    def to_dict(self) -> dict:
        return dict(self.table)


@dataclass(frozen=True)
class SimulationSpec:
    """The ``[simulation]`` table (``initial`` as written: label → vector)."""

    steps: int | str = 200  #: an integer, or "auto" (run until the verdict is decided, up to a cap)
    seed: int | None = 0
    history: str = "zero"
    tolerance: float = 1e-6
    initial: dict | None = None
    initial_scale: float = 1.0

    @classmethod
    def from_table(cls, t, error: type = ScenarioError) -> SimulationSpec:
        check_keys(t, SIM_KEYS, "simulation", error)
        steps = t.get("steps", 200)
        if isinstance(steps, str):
            if steps != "auto":
                raise error(f'simulation.steps must be an integer ≥ 0 or "auto"; got {steps!r}')
        else:
            steps = as_int(steps, "simulation.steps", low=0, error=error)
        seed = t.get("seed", 0)
        if seed is not None:
            seed = as_int(seed, "simulation.seed", low=0, error=error)
        history = check_history(t.get("history", "zero"), "simulation.history", error)
        tol = check_tolerance(t.get("tolerance", 1e-6), "simulation.tolerance", error)
        scale = as_float(t.get("initial_scale", 1.0), "simulation.initial_scale", nonnegative=True, error=error)
        initial = t.get("initial")
        if initial is not None and not isinstance(initial, dict):
            raise error('simulation.initial must be a table { "label" = [x...] }')
        return cls(steps, seed, history, tol, initial, scale)

    def to_dict(self) -> dict:
        d = {
            "steps": self.steps,
            "seed": self.seed,
            "history": self.history,
            "tolerance": self.tolerance,
            "initial_scale": self.initial_scale,
            "initial": self.initial,
        }
        return {k: v for k, v in d.items() if v is not None}


@dataclass(frozen=True)
class SystemSpec:
    """What a protocol is designed from: the model(s), the exosystem and the ``[protocol]`` options."""

    exosystem: ExosystemSpec
    agent: ModelSpec | None = None
    models: tuple[ModelSpec, ...] = ()
    protocol: ProtocolSpec = field(default_factory=ProtocolSpec)

    @classmethod
    def from_dict(cls, d: dict, where: str, error: type = ScenarioError) -> SystemSpec:
        """The system tables of a scenario or sweep file ``d`` (``where`` names the file kind)."""
        if "agent" in d and "models" in d:
            raise error(f"{where}: give either [agent] (identical agents) or [[models]] (heterogeneous), not both")
        if "agent" not in d and "models" not in d:
            raise error(f"{where}: missing [agent] (identical agents) or [[models]] (heterogeneous agents)")
        if "exosystem" not in d:
            raise error(f"{where}: missing [exosystem] table")
        agent, models = None, ()
        if "agent" in d:
            agent = ModelSpec.from_table(d["agent"], "agent", AGENT_KEYS, error)
        else:
            if not isinstance(d["models"], list) or not d["models"]:
                raise error("models must be one or more [[models]] tables")
            models = tuple(
                ModelSpec.from_table(m, f"models[{i}]", MODEL_KEYS, error) for i, m in enumerate(d["models"])
            )
        exo = ExosystemSpec.from_table(d["exosystem"], error)
        return cls(exo, agent, models, ProtocolSpec.from_table(d.get("protocol", {}), error))

    @property
    def heterogeneous(self) -> bool:
        return self.agent is None

    def to_dict(self) -> dict:
        d: dict = {"exosystem": self.exosystem.to_dict()}
        if self.agent is not None:
            d["agent"] = self.agent.to_dict()
        else:
            d["models"] = [m.to_dict() for m in self.models]
        if self.protocol.options:
            d["protocol"] = self.protocol.to_dict()
        return d


@dataclass(frozen=True)
class ScenarioSpec:
    """A whole scenario file, typed: name, description, the system, ``[network]`` and ``[simulation]``."""

    name: str
    system: SystemSpec
    network: NetworkSpec
    simulation: SimulationSpec = field(default_factory=SimulationSpec)
    description: str = ""
    links: Links | None = None  #: the optional ``[links]`` table (non-ideal links)

    @classmethod
    def from_dict(cls, d: dict, default_name: str = "scenario", error: type = ScenarioError) -> ScenarioSpec:
        check_keys(d, TOP_KEYS, "scenario", error)
        name = _string(d.get("name", default_name), "name", error)
        system = SystemSpec.from_dict(d, "scenario", error)
        if "network" not in d:
            raise error("scenario: missing [network] table")
        network = NetworkSpec.from_table(d["network"], error)
        simulation = SimulationSpec.from_table(d.get("simulation", {}), error)
        desc = _string(d.get("description", ""), "description", error)
        links = Links.from_table(d["links"], "links", error) if "links" in d else None
        return cls(name, system, network, simulation, desc, links)

    def to_dict(self) -> dict:
        """The scenario as a TOML table, in the order of the built-in files."""
        d: dict = {"name": self.name}
        if self.description:
            d["description"] = self.description
        sys_d = self.system.to_dict()
        d["exosystem"] = sys_d["exosystem"]
        d.update({k: sys_d[k] for k in ("agent", "models") if k in sys_d})
        d["network"] = self.network.to_dict()
        if "protocol" in sys_d:
            d["protocol"] = sys_d["protocol"]
        d["simulation"] = self.simulation.to_dict()
        if self.links is not None:
            d["links"] = self.links.to_dict()
        return d
