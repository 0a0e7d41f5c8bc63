"""The result of a run: errors, verdict, recordings and the JSON summary of ``delaysync run --json``."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .._display import fmt, html_table, one_line, png_base64
from .._version import __version__
from ..analysis import HorizonInfo, Prediction, Verdict
from ..analysis.verdict import nan_max
from ..errors import DelaysyncError
from ..network import Tree
from .engines.base import EngineState

__all__ = ["SimulationResult"]


def _label_position(labels, label) -> int:
    try:
        return labels.index(label)
    except ValueError:
        raise DelaysyncError(f"node {label!r} is not in the network") from None


@dataclass(frozen=True, kw_only=True, eq=False)
class SimulationResult:
    """What a run produces: per-agent errors, the verdict, the recordings; frozen once made.

    Arrays over agents use the tree's internal order (``labels``). The verdict is held once
    (:attr:`verdict`); ``synchronized``, ``settling_step``, ``bound``, ``tolerance``,
    ``transient_peak`` and ``message`` read it. :meth:`to_dict` is the JSON of
    ``delaysync run --json``; :meth:`to_xarray` gives the errors as a labelled array.

    Attributes
    ----------
    labels : tuple
        The agents' labels in internal order.
    path_delays : ndarray (N,)
        κ_ir of every agent.
    steps : int
        The horizon T.
    error_kind : {"state", "output"}
        e_i(k) = x_i(k) − x_r(k − κ_ir) (identical agents) or y_i(k) − y_r(k − κ_ir).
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
    verdict : Verdict
        The whole verdict (status, settling step, bound, steps needed, round-off floor, message).
    horizon_info : HorizonInfo or None
        The information horizon of the network: which channel of which agent delivers last.
    rho_network : float or None
        The exact spectral radius of the delayed closed loop's error dynamics on this network.
    prediction : Prediction or None
        What the certificate estimates for this run (settling step, transient peak: estimates, not
        bounds, ``prediction.kind == "estimate"``); computed on first access from
        ``prediction_source`` (the per-hop gain costs a frequency sweep).
    tree : Tree or None
        The network it ran on (for :func:`delaysync.plot_result`'s tree panel).
    model_index, model_names
        The model of every agent (internal order) and the models' names.

    Examples
    --------
    >>> import delaysync as ds
    >>> res = ds.load_scenario("paper-ex1-case1").simulate()
    >>> res.synchronized, res.verdict.status, res.n_agents
    (True, 'synchronized', 3)
    >>> len(repr(res)) <= 300
    True
    >>> sorted(res.to_dict())[:3]
    ['agents', 'engine', 'error_bound']
    """

    labels: tuple
    path_delays: np.ndarray
    steps: int
    error_kind: str
    errors_final: np.ndarray
    max_error: np.ndarray
    reference: np.ndarray
    reference_output: np.ndarray
    verdict: Verdict
    simulate_seconds: float
    seed: int | None
    protocol_kind: str
    errors: np.ndarray | None = None
    recorded_labels: tuple = ()
    states: np.ndarray | None = None
    outputs: np.ndarray | None = None
    scenario_name: str | None = None
    scenario_text: str | None = None
    engine: str = "numpy"
    version: str = __version__
    extra: dict = field(default_factory=dict)
    #: non-ideal links (``simulate(links=...)``): max over k ≥ ⌈3T/4⌉ of max_i ‖e_i(k)‖, and per agent
    #: min over the jitter window's lags ℓ of ‖e_i(T)‖ against ref(T − ℓ) (:mod:`delaysync.simulation.links`)
    error_floor: float | None = None
    best_lag_errors: np.ndarray | None = None
    horizon_info: HorizonInfo | None = None
    rho_network: float | None = None
    prediction_source: Callable[[], Prediction | None] | None = field(default=None, repr=False)
    #: the engine's state at T (``simulate(keep_state=True)``): ``simulate(resume_from=...)`` continues from it
    engine_state: EngineState | None = field(default=None, repr=False)
    tree: Tree | None = field(default=None, repr=False)
    #: the model (group) of every agent, internal order, and the models' names
    model_index: np.ndarray | None = field(default=None, repr=False)
    model_names: tuple = ()
    #: (min, max) of the children's c_i, set by a run whose tree was never built (the CLI's string-stability line)
    network_c_range: tuple | None = field(default=None, repr=False)

    # ------------------------------------------------------------------ the verdict, held once
    @property
    def synchronized(self) -> bool:
        """Only True when a longer run cannot overturn it (:attr:`Verdict.synchronized`)."""
        return self.verdict.synchronized

    @property
    def settling_step(self) -> int | None:
        """First k from which max_i ‖e_i(k)‖ ≤ bound to the end (None unless synchronized)."""
        return self.verdict.settling_step

    @property
    def bound(self) -> float:
        """tolerance · (1 + max_k ‖reference(k)‖)."""
        return self.verdict.bound

    @property
    def tolerance(self) -> float:
        return self.verdict.tolerance

    @property
    def transient_peak(self) -> float:
        """max_k max_i ‖e_i(k)‖."""
        return self.verdict.transient_peak

    @property
    def message(self) -> str:
        """The verdict in one sentence (what ``delaysync run`` prints)."""
        return self.verdict.message

    def __repr__(self) -> str:
        name = f"{self.scenario_name}: " if self.scenario_name else ""
        when = f" at k={self.settling_step}" if self.settling_step is not None else ""
        return one_line(
            "SimulationResult",
            f"{name}{self.n_agents} agents",
            f"{self.steps} steps",
            self.protocol_kind,
            f"{self.verdict.status or ('synchronized' if self.synchronized else 'not synchronized')}{when}",
            f"max ‖e_i(T)‖ {fmt(self.max_error_final)}",
        )

    def _repr_html_(self) -> str:
        rows = [
            ("agents", self.n_agents),
            ("steps", self.steps),
            ("protocol", self.protocol_kind),
            ("verdict", self.verdict.status),
            ("settling step", self.settling_step),
            ("max ‖e_i(T)‖", self.max_error_final),
            ("bound", self.bound),
            ("transient peak", self.transient_peak),
            ("max path delay", int(np.max(self.path_delays)) if len(self.path_delays) else None),
            ("information horizon", self.information_horizon),
            ("recorded agents", len(self.recorded_labels)),
            ("engine", self.engine),
        ]
        return html_table(f"{self.scenario_name or 'simulation'}: {self.message}", rows, png_base64(self._draw_max))

    def _draw_max(self, ax) -> None:
        """The inline figure of :meth:`_repr_html_`: max_i ‖e_i(k)‖ on a log scale with the bound."""
        e = np.where(np.isfinite(self.max_error) & (self.max_error > 0), self.max_error, np.nan)
        ax.semilogy(np.arange(e.size), e, "k", lw=1)
        ax.axhline(self.bound, color="tab:red", ls=":", lw=1)
        ax.set_xlabel("$k$", fontsize=8)
        ax.set_ylabel(r"$\max_i\,\|e_i(k)\|$", fontsize=8)
        ax.tick_params(labelsize=7)

    @functools.cached_property
    def prediction(self) -> Prediction | None:
        return None if self.prediction_source is None else self.prediction_source()

    @property
    def information_horizon(self) -> int | None:
        """H = max_i H_i: the last step at which an agent receives a signal for the first time."""
        return None if self.horizon_info is None else self.horizon_info.horizon

    @property
    def roundoff_floor(self) -> float:
        """≈ 100·ε·max(peak, 1): the smallest error float64 resolves after this run's transient."""
        return self.verdict.roundoff_floor

    @property
    def settling_window(self) -> int:
        return self.verdict.window

    @property
    def n_agents(self) -> int:
        return len(self.labels)

    @property
    def max_error_final(self) -> float:
        return nan_max(self.errors_final)

    def error_of(self, label) -> np.ndarray:
        """‖e_i(k)‖ of one agent over the run.

        Parameters
        ----------
        label : hashable
            The agent's label.

        Returns
        -------
        ndarray, shape (T + 1,)
            NaN where k < κ_ir.

        Raises
        ------
        DelaysyncError
            If the run did not record the errors (``simulate(..., record_errors=True)``).
        """
        if self.errors is None:
            raise DelaysyncError("errors were not recorded: simulate(..., record_errors=True)")
        i = _label_position(self.labels, label)
        return self.errors[:, i]

    def summary(self, errors_limit: int = 10_000) -> dict:
        """:meth:`to_dict` (the name of delaysync 0.2)."""
        return self.to_dict(errors_limit)

    def to_dict(self, errors_limit: int = 10_000) -> dict:
        """The JSON object of ``delaysync run --json``: plain numbers, strings, lists and dicts.

        Parameters
        ----------
        errors_limit : int
            ``errors_final`` (per agent) is included only for networks of at most this many agents.

        Returns
        -------
        dict
            Scenario, N, T, protocol, final and peak errors, the verdict and the horizon's numbers,
            ``steps_needed`` (the verdict's: a horizon that decides an undecided run; for a
            synchronized one the shortest horizon giving that verdict) and the certificate's
            estimates ``predicted_settling_step``, ``predicted_transient_peak`` with
            ``prediction_kind`` = "estimate"; non-finite numbers are None.

        Examples
        --------
        >>> import json
        >>> import delaysync as ds
        >>> d = ds.load_scenario("paper-ex1-case1").simulate().to_dict()
        >>> d["verdict"], d["agents"], len(json.dumps(d)) > 0
        ('synchronized', 3, True)
        """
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
        out.update(self._horizon_summary())
        return out

    def to_xarray(self):
        """The run as an ``xarray.Dataset`` (extra ``xarray``): errors over (step, agent) with the
        labels, path delays κ_ir, depths and models as coordinates; ``ds.to_netcdf(path)`` writes it.

        Returns
        -------
        xarray.Dataset
            See :func:`delaysync.simulation.labelled.result_to_xarray`.

        Examples
        --------
        >>> import delaysync as ds
        >>> res = ds.load_scenario("paper-ex1-case1").simulate(record_errors=True)
        >>> data = res.to_xarray()
        >>> data["errors"].dims, data["path_delay"].values.tolist()
        (('step', 'agent'), [2, 5, 4])
        """
        from .labelled import result_to_xarray

        return result_to_xarray(self)

    def _horizon_summary(self) -> dict:
        """The information horizon, round-off floor, verdict and the certificate's prediction."""
        p = self.prediction
        return {
            "information_horizon": self.information_horizon,
            "settling_window": self.settling_window,
            "roundoff_floor": _num(self.roundoff_floor),
            "verdict": self.verdict.status,
            "rho_network": None if self.rho_network is None else _num(self.rho_network),
            "predicted_settling_step": None if p is None else p.settling_step,
            "predicted_transient_peak": None if p is None else _num(p.transient_bound),
            "prediction_kind": None if p is None else p.kind,
            "steps_needed": self.verdict.steps_needed,
        }


def _num(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None
