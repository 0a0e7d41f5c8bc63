"""Scenario files (TOML): load, validate strictly, resolve into models, tree and options.

A scenario names the agent model(s), the exosystem, the network and the protocol options.
Unknown keys are errors (a typo must never be ignored). The built-in scenarios are TOML files
shipped in ``delaysync/builtin/scenarios/`` and run by name (``delaysync show NAME`` prints one
with every key, the file format's best reference).
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validate import as_int, as_vector
from ..errors import ScenarioError
from ..models import Agent, Exosystem
from ..network import Tree, generate
from ..network.counter import CounterTree
from ..network.generators import MAX_AGENTS
from ..simulation.links import Links
from .matfile import resolve_mat_tables
from .schema import NetworkSpec, ScenarioSpec
from .toml import builtin_files, parse_toml, read_toml_source
from .toml import builtin_text as _folder_text

__all__ = [
    "Scenario",
    "builtin_names",
    "builtin_text",
    "build_scenario",
    "load_scenario",
    "parse_scenario",
    "read_scenario_text",
]

#: Largest delay or horizon the cheap memory pre-check trusts (beyond it the parsers report the value).
_PRECHECK_MAX = 2**40


def builtin_names() -> list[str]:
    """Names of the built-in scenarios (``delaysync examples``).

    Returns
    -------
    list of str
        ``paper-ex1-case1`` … ``paper-ex2-case3``, sorted.
    """
    return builtin_files("scenarios")


def builtin_text(name: str) -> str:
    """The TOML text of a built-in scenario (``delaysync show NAME``).

    Parameters
    ----------
    name : str
        One of :func:`builtin_names`.

    Returns
    -------
    str

    Raises
    ------
    ScenarioError
        If there is no built-in scenario of that name.
    """
    if name not in builtin_names():
        raise ScenarioError(f"scenario: no built-in scenario {name!r}; see 'delaysync examples'")
    return _folder_text("scenarios", name)


def read_scenario_text(source: str | Path) -> tuple[str, str]:
    """The TOML text of a scenario file or a built-in scenario, and the name it defaults to.

    Parameters
    ----------
    source : str or pathlib.Path
        A path to a TOML file, or a built-in name.

    Returns
    -------
    text, default_name : str
        The file's text and its stem (or the built-in name).

    Raises
    ------
    ScenarioError
        If the file cannot be read or the name is unknown.
    """
    return read_toml_source(source, "scenarios", "scenario", ScenarioError, "see 'delaysync examples'")


@dataclass
class Scenario:
    """A resolved scenario: models, exosystem, network and options, ready to design and simulate.

    Made by :func:`load_scenario` (or :func:`parse_scenario`); every field was validated there.

    Attributes
    ----------
    name : str
        The scenario's name (file stem or built-in name, unless the file sets ``name``).
    text : str
        The TOML text it was read from (kept in ``--out`` files, so a run can be reproduced).
    exosystem : Exosystem
        x_r(k+1) = A x_r(k) (eq. (5)) or the heterogeneous exosystem (A_r, C_r).
    tree : Tree
        The network with its delays κ, κ̂ and κ_1r.
    agent : Agent or None
        The identical agents' model (eq. (1)); None for heterogeneous agents.
    models : list of Agent
        The distinct introspective models (eq. (37)) of a heterogeneous scenario.
    model_index : ndarray of int or None
        Model of each agent, in the tree's internal order (heterogeneous only; on a
        ``"random-counter"`` tree made by :meth:`models_arg` when first needed: agent i has model i mod M).
    protocol_options : dict
        The ``[protocol]`` table: ``kind`` and the design options of :func:`delaysync.design`
        or :func:`delaysync.design_heterogeneous`.
    steps : int or "auto"
        Horizon T of a run.
    seed : int or None
        Seed of the random initial states.
    history : str
        What the delayed channels hold before k = 0: ``"zero"`` or ``"initial"`` (the initial
        values held constant).
    tolerance : float
        Relative tolerance of the synchronization verdict.
    initial : dict or None
        Explicit initial states by label (the others are drawn).
    initial_scale : float
        Scale of the drawn initial states.
    description : str
        Free text from the file.
    spec : ScenarioSpec or None
        The typed tables as read.
    links : Links or None
        Non-ideal links of the ``[links]`` table (None: ideal links).

    Examples
    --------
    >>> import delaysync as ds
    >>> sc = ds.load_scenario("paper-ex1-case1")
    >>> sc.kind, sc.tree.n_agents, sc.tree.path_delays.tolist()
    ('partial-state', 3, [2, 5, 4])
    >>> sc.simulate().synchronized
    True
    """

    name: str
    text: str
    exosystem: Exosystem
    tree: Tree = field(repr=False)  # not in the repr: reading it builds a "random-counter" tree
    agent: Agent | None = None
    models: list[Agent] = field(default_factory=list)
    model_index: np.ndarray | None = None
    protocol_options: dict = field(default_factory=dict)
    steps: int | str = 200
    seed: int | None = 0
    history: str = "zero"
    tolerance: float = 1e-6
    initial: dict | None = None
    initial_scale: float = 1.0
    description: str = ""
    spec: ScenarioSpec | None = field(default=None, repr=False)
    links: Links | None = None  #: non-ideal links of the ``[links]`` table (None: ideal)
    #: ``generator = "random-counter"``: the tree's recipe; ``tree`` is then built on first read, and a
    #: run over a cluster (``scheduler=``) never builds it (:mod:`delaysync.simulation.distributed_counter`)
    recipe: CounterTree | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.tree is None and self.recipe is not None:
            del self.tree  # built on first read: see __getattr__

    def __getattr__(self, name):
        # only reached when ``tree`` was left to the recipe and has not been read yet
        if name == "tree" and self.__dict__.get("recipe") is not None:
            self._check_memory()
            tree = self.__dict__["tree"] = self.recipe.build()
            return tree
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _check_memory(self) -> None:
        """The load-time memory check of a generated network, done when a lazy tree is built."""
        if self.spec is not None:
            steps = self.spec.simulation.steps
            _precheck_memory(self.spec.network, 0 if steps == "auto" else steps, self.agent, self.models)

    @property
    def tree_built(self) -> bool:
        """False while a ``"random-counter"`` tree is only its recipe (a cluster run never builds it)."""
        return "tree" in self.__dict__

    @property
    def heterogeneous(self) -> bool:
        """True for non-identical agents (``[[models]]``, Protocol 3)."""
        return self.agent is None

    @property
    def kind(self) -> str:
        """The ``[protocol] kind`` asked for (``"auto"`` unless the file sets it)."""
        return self.protocol_options.get("kind", "auto")

    def design(self):
        """Design the protocol from the agent model(s) (and, heterogeneous, the exosystem) only.

        The tree and its delays are not used: the protocols are scale-free.

        Returns
        -------
        HomogeneousProtocol or HeterogeneousProtocol

        Raises
        ------
        DesignError, ModelError, ScenarioError
            If the design is refused (the message names the model and the requirement).
        """
        return design_protocol(self.agent, self.models, self.exosystem, self.protocol_options)

    def models_arg(self):
        """The ``models`` argument of :func:`delaysync.simulate` and :func:`delaysync.certify`.

        Returns
        -------
        None or tuple
            None for identical agents, ``(models, model_index)`` for heterogeneous ones.
        """
        if not self.heterogeneous:
            return None
        if self.model_index is None and self.recipe is not None:
            # label-less models on a counter tree (labels 1..N): what assign_models deals, i mod M
            self.model_index = self.recipe.dealt_models(len(self.models))
        return (self.models, self.model_index)

    def agents_arg(self):
        """Deprecated name of :meth:`models_arg` (until 0.3; removed in 0.4)."""
        warnings.warn(
            "Scenario.agents_arg() is deprecated and removed in 0.4; use Scenario.models_arg()",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.models_arg()

    def simulate(
        self,
        protocol=None,
        *,
        steps: int | str | None = None,
        seed=None,
        record="auto",
        record_errors=False,
        progress=None,
        memory_limit=None,
        engine="auto",
        scheduler=None,
    ):
        """Design the protocol (unless given) and simulate the scenario.

        Parameters
        ----------
        protocol : HomogeneousProtocol or HeterogeneousProtocol, optional
            A designed protocol; default :meth:`design`.
        steps : int or "auto", optional
            Horizon T; default the scenario's ``steps`` (``"auto"``: until the verdict is decided,
            see :func:`delaysync.simulate`).
        seed : int, optional
            Seed of the initial states; default the scenario's ``seed``.
        record, record_errors, progress, memory_limit, engine, scheduler
            As for :func:`delaysync.simulate`.

        Returns
        -------
        SimulationResult
            With ``scenario_name`` and ``scenario_text`` set.

        Raises
        ------
        DelaysyncError
            If the design is refused or the run does not fit in memory.
        """
        from ..simulation import simulate

        protocol = self.design() if protocol is None else protocol
        lazy = scheduler is not None and self.recipe is not None
        res = simulate(
            self.recipe if lazy else self.tree,
            protocol,
            self.exosystem,
            self.steps if steps is None else steps,
            models=list(self.models) if (lazy and self.heterogeneous) else self.models_arg(),
            initial=self.initial,
            seed=self.seed if seed is None else seed,
            history=self.history,
            tolerance=self.tolerance,
            record=record,
            record_errors=record_errors,
            initial_scale=self.initial_scale,
            progress=progress,
            memory_limit=memory_limit,
            engine=engine,
            links=self.links,
            **({} if scheduler is None else {"scheduler": scheduler}),
        )
        return dataclasses.replace(res, scenario_name=self.name, scenario_text=self.text)


def design_protocol(agent: Agent | None, models: list[Agent], exosystem: Exosystem, options: dict):
    """Protocol 1/2 for one ``agent``, Protocol 3 for heterogeneous ``models``, from the ``[protocol]`` options.

    Parameters
    ----------
    agent : Agent or None
        The identical agents' model, or None for heterogeneous agents.
    models : list of Agent
        The distinct models (heterogeneous).
    exosystem : Exosystem
    options : dict
        The ``[protocol]`` table.

    Returns
    -------
    HomogeneousProtocol or HeterogeneousProtocol

    Raises
    ------
    ScenarioError
        If ``kind`` or an option does not fit the agents.
    """
    from ..design import design, design_heterogeneous

    opts = dict(options)
    kind = opts.pop("kind", "auto")
    if kind == "generic":
        return _generic(agent, opts)
    if agent is None:
        if kind not in ("auto", "heterogeneous"):
            raise ScenarioError(f"protocol.kind: {kind!r} needs a single [agent]; [[models]] need 'heterogeneous'")
        return design_heterogeneous(models, exosystem, **opts)
    if kind == "heterogeneous":
        raise ScenarioError("protocol.kind: 'heterogeneous' needs [[models]] tables (introspective agents)")
    for key in ("n_q", "target"):
        if key in opts:
            raise ScenarioError(f"protocol.{key} applies to heterogeneous scenarios only")
    return design(agent, kind, **opts)


def _generic(agent: Agent | None, opts: dict):
    """``kind = "generic"``: the given matrices, checked against the agent (identical agents only)."""
    from ..design import generic_protocol

    if agent is None:
        raise ScenarioError("protocol.kind: 'generic' needs a single [agent] (identical agents)")
    return generic_protocol(
        agent, Ac=opts["Ac"], B1=opts["B1"], B2=opts.get("B2"), Bz=opts.get("Bz"), Fc=opts["Fc"], Hc=opts["Hc"]
    )


def load_scenario(source: str | Path) -> Scenario:
    """Load a scenario from a TOML file path or a built-in name.

    Parameters
    ----------
    source : str or pathlib.Path
        A TOML file, or a built-in name (``delaysync examples`` lists them).

    Returns
    -------
    Scenario
        The resolved scenario, ready to design and simulate.

    Raises
    ------
    ScenarioError, ModelError, NetworkError
        For a missing file, invalid TOML, an unknown key or a bad value; the one-line message
        names the field.

    Examples
    --------
    >>> import delaysync as ds
    >>> sc = ds.load_scenario("paper-ex2-case1")
    >>> sc.heterogeneous, [m.name for m in sc.models]
    (True, ['type-a', 'type-b', 'type-c'])
    """
    text, default_name = read_scenario_text(source)
    p = Path(str(source))
    return parse_scenario(text, default_name, base=p.parent if (p.suffix == ".toml" or p.is_file()) else None)


def parse_scenario(text: str, default_name: str = "scenario", base: str | Path | None = None) -> Scenario:
    """Parse and validate scenario TOML text.

    Parameters
    ----------
    text : str
        The TOML text.
    default_name : str
        The scenario's name unless the text sets ``name``.
    base : str or Path, optional
        The folder that ``mat = "FILE.mat"`` paths are relative to (default: the working directory).

    Returns
    -------
    Scenario
        The resolved scenario of ``text``.

    Raises
    ------
    ScenarioError, ModelError, NetworkError
        As :func:`load_scenario`.
    """
    spec = ScenarioSpec.from_dict(resolve_mat_tables(parse_toml(text, "scenario"), base), default_name)
    return build_scenario(spec, text)


def build_scenario(spec: ScenarioSpec, text: str = "") -> Scenario:
    """Resolve a typed scenario: build the models, the exosystem and the tree, assign models to agents.

    Parameters
    ----------
    spec : ScenarioSpec
        The validated tables.
    text : str
        The TOML text, kept in the result.

    Returns
    -------
    Scenario
    """
    system = spec.system
    agent = system.agent.agent("agent") if system.agent is not None else None
    models = [m.agent(f"models[{i}]") for i, m in enumerate(system.models)]
    exo = system.exosystem.build(agent)
    # a generated network is sized first: refuse before allocating
    # steps = "auto" continues from the state, whose memory does not grow with T: sized as a short run
    steps = spec.simulation.steps
    sim = spec.simulation
    dealt = agent is not None or all(m.labels is None for m in system.models)  # model i mod M: no tree needed
    recipe = counter_recipe(spec.network) if dealt else None
    if recipe is None:
        _precheck_memory(spec.network, 0 if steps == "auto" else steps, agent, models)
        tree = build_network(spec.network)
        model_index = None if agent is not None else assign_models(tree, [m.labels for m in system.models])
        model_of = None if model_index is None else model_index.__getitem__
    else:  # a counter-based tree: built when first read, if ever; label-less models are dealt in turn
        tree, model_index = None, None
        model_of = (lambda i: i % len(models)) if agent is None else None
    where = recipe if tree is None else tree
    initial = None if sim.initial is None else _resolve_initial(where, sim.initial, agent, models, model_of)
    return Scenario(
        name=spec.name,
        text=text,
        exosystem=exo,
        tree=tree,
        agent=agent,
        models=models,
        model_index=model_index,
        protocol_options=system.protocol.design_options(),
        steps=sim.steps,
        seed=sim.seed,
        history=sim.history,
        tolerance=sim.tolerance,
        initial=initial,
        initial_scale=sim.initial_scale,
        description=spec.description,
        spec=spec,
        links=spec.links,
        recipe=recipe,
    )


def counter_recipe(net: NetworkSpec) -> CounterTree | None:
    """The :class:`CounterTree` of a ``generator = "random-counter"`` table (None for any other network)."""
    if not net.generated or net.table.get("generator") != "random-counter":
        return None
    agents, kw = _generator_args(net.table)
    return CounterTree.make(agents, **kw)


def _resolve_initial(tree, initial, agent, models, model_of) -> dict:
    out = {}
    for key, vec in initial.items():
        i = tree.find(key)
        if i is None:
            raise ScenarioError(f"simulation.initial: node {key!r} is not in the network")
        n = agent.n if agent is not None else models[model_of(i)].n
        if not isinstance(vec, list) or any(isinstance(v, (list, dict)) for v in vec):
            raise ScenarioError(f"simulation.initial[{key!r}] must be a list of {n} finite numbers")
        out[tree.labels[i]] = as_vector(vec, f"simulation.initial[{key!r}]", size=n, error=ScenarioError)
    return out


def _largest(v, default):
    """The largest delay a generator can draw from ``v`` (an integer or [min, max]), or None when malformed."""

    def ok(x):
        return isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= _PRECHECK_MAX

    v = default if v is None else v
    if isinstance(v, list):
        return max(v) if v and all(ok(x) for x in v) else None
    return v if ok(v) else None


def _precheck_memory(net: NetworkSpec, steps: int, agent, models) -> None:
    """For a generated network, compare the memory estimate with what is available, cheaply."""
    N = net.table.get("agents")
    if not net.generated or isinstance(N, bool) or not isinstance(N, int) or not 1 <= N <= MAX_AGENTS:
        return  # the generator reports a malformed size, naming network.agents
    kappa = _largest(net.table.get("delay"), 1)
    kappa_hat = None if kappa is None else _largest(net.table.get("protocol_delay"), kappa)
    if kappa_hat is None:
        return
    from ..simulation.memory import check_system_memory

    check_system_memory(N, steps, agent, models, kappa, kappa_hat)


def build_network(net: NetworkSpec) -> Tree:
    """The tree of a ``[network]`` table: generated (:func:`delaysync.generate`) or from explicit edges.

    Parameters
    ----------
    net : NetworkSpec

    Returns
    -------
    Tree
    """
    t = net.table
    if net.generated:
        agents, kw = _generator_args(t)
        if t["generator"] == "kary":
            kw["branching"] = as_int(t.get("branching", 2), "network.branching", low=1, error=ScenarioError)
        return generate(t["generator"], agents, **kw)
    return Tree.from_edges(t.get("edges", []), root=t.get("root"), root_delay=t.get("root_delay", 0))


def _generator_args(t: dict) -> tuple[int, dict]:
    """(agents, the generator's keywords) of a generated ``[network]`` table, defaults filled in."""
    agents = as_int(t["agents"], "network.agents", low=1, error=ScenarioError)
    seed = t.get("seed")
    if seed is not None:
        as_int(seed, "network.seed", low=0, error=ScenarioError)
    keys = (("delay", 1), ("protocol_delay", None), ("root_delay", 0), ("weight", 1.0))
    return agents, {**{k: t.get(k, d) for k, d in keys}, "seed": seed}


def _label_key(lab) -> tuple:
    """Label order for dealing models: integers (by value) before strings."""
    return (0, lab, "") if isinstance(lab, int) else (1, 0, str(lab))


def assign_models(tree: Tree, model_labels: list) -> np.ndarray:
    """Which model (index into ``[[models]]``) each agent has, in the tree's internal order.

    Models with ``labels`` take those nodes; the models without labels are dealt in turn to the
    remaining agents, in label order (integers before strings).

    Parameters
    ----------
    tree : Tree
    model_labels : list
        Per ``[[models]]`` table, its ``labels`` list or None.

    Returns
    -------
    ndarray of int
        Model index of each agent, internal order.

    Raises
    ------
    ScenarioError
        If a label is not a node, is claimed twice, or an agent is left without a model.
    """
    which = np.full(tree.n_agents, -1, dtype=np.int64)
    without = [i for i, labs in enumerate(model_labels) if labs is None]
    for mi, labs in enumerate(model_labels):
        for lab in labs or ():
            i = tree.find(lab)
            if i is None:
                raise ScenarioError(f"models[{mi}].labels: node {lab!r} is not in the network")
            if which[i] >= 0:
                raise ScenarioError(f"models[{mi}].labels: node {lab!r} already has model {int(which[i])}")
            which[i] = mi
    free = np.flatnonzero(which < 0)
    if free.size:
        if not without:
            raise ScenarioError(
                f"models: node {tree.labels[int(free[0])]!r} has no model (list it in some [[models]].labels)"
            )
        order = free  # generated trees: the internal order is already the label order 1..N
        if not isinstance(tree.labels, range):
            labs = [tree.labels[i] for i in free]
            order = free[sorted(range(free.size), key=lambda k: _label_key(labs[k]))]
        which[order] = np.asarray(without, dtype=np.int64)[np.arange(order.size) % len(without)]
    return which
