"""The result of a run: errors, verdict, recordings and the JSON summary of ``delaysync run --json``."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .._version import __version__
from ..analysis import HorizonInfo, Prediction, Verdict, roundoff_floor
from ..errors import DelaysyncError
from .engines.base import EngineState

__all__ = ["SimulationResult"]


def _label_position(labels, label) -> int:
    try:
        return labels.index(label)
    except ValueError:
        raise DelaysyncError(f"node {label!r} is not in the network") from None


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
    verdict : Verdict
        The whole verdict (status, settling window, steps needed, round-off floor); built from
        the plain fields when not given.
    horizon_info : HorizonInfo or None
        The information horizon of the network: which channel of which agent delivers last.
    rho_network : float or None
        The exact spectral radius of the delayed closed loop's error dynamics on this network.
    prediction : Prediction or None
        What the certificate estimates for this run (settling step, transient peak: estimates, not
        bounds, ``prediction.kind == "estimate"``); computed on first access from
        ``prediction_source`` (the per-hop gain costs a frequency sweep).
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
    #: non-ideal links (``simulate(links=...)``): max over k ≥ ⌈3T/4⌉ of max_i ‖e_i(k)‖, and per agent
    #: min over the jitter window's lags ℓ of ‖e_i(T)‖ against ref(T − ℓ) (:mod:`delaysync.simulation.links`)
    error_floor: float | None = None
    best_lag_errors: np.ndarray | None = None
    verdict: Verdict | None = None
    horizon_info: HorizonInfo | None = None
    rho_network: float | None = None
    prediction_source: Callable[[], Prediction | None] | None = field(default=None, repr=False, compare=False)
    #: the engine's state at T (``simulate(keep_state=True)``): ``simulate(resume_from=...)`` continues from it
    engine_state: EngineState | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        if self.verdict is None:  # a result built by hand (0.1 style): its verdict from its fields
            status = "synchronized" if self.synchronized else ""
            self.verdict = Verdict(
                self.synchronized,
                self.settling_step,
                self.bound,
                self.tolerance,
                self.transient_peak,
                self.message,
                status,
                roundoff_floor=roundoff_floor(self.transient_peak),
            )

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
        return float(np.nanmax(self.errors_final)) if np.any(~np.isnan(self.errors_final)) else float("nan")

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
        """The JSON summary of ``delaysync run --json``.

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
            ``prediction_kind`` = "estimate".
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
