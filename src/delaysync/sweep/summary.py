"""What a sweep found: the typed :class:`SweepSummary` (``sweep --json``) and the observed growth per hop."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .._display import fmt, html_table, one_line
from ..analysis.amplification import Amplification
from .row import TrialRow
from .schema import Sweep

__all__ = ["SweepSummary", "observed_growth", "summarize"]


def observed_growth(rows: Sequence[TrialRow]) -> float | None:
    """The growth of the transient peak per hop that a sweep's trials showed.

    The peak scales with the initial states, so it is divided by the trial's ``initial_scale``
    before the upper envelope per depth is fitted by least squares.

    Parameters
    ----------
    rows : sequence of TrialRow

    Returns
    -------
    float or None
        exp(slope) of log(max over trials of peak / initial_scale, at each depth) against depth;
        None with fewer than two depths.
    """
    env: dict[int, float] = {}
    for r in rows:
        pk = r.transient_peak
        if pk is not None and np.isfinite(pk) and pk > 0 and r.initial_scale:
            env[r.depth] = max(env.get(r.depth, 0.0), pk / r.initial_scale)
    if len(env) < 2:
        return None
    d = np.array(sorted(env), float)
    y = np.log([env[int(k)] for k in d])
    return float(np.exp(np.polyfit(d, y, 1)[0]))


@dataclass
class SweepSummary:
    """The summary of a sweep's rows; :meth:`to_dict` gives the JSON of ``delaysync sweep --json``.

    ``worst_*`` name the trial with the largest final error relative to its bound (a trial whose
    final error is not finite is the worst, with ``worst_error`` None). Made by
    :func:`~delaysync.sweep.summarize`.

    Attributes
    ----------
    sweep : str
        The sweep's name.
    trials, trials_planned : int
        Rows summarized, and trials in the sweep file.
    synchronized : int
        Trials whose final error met the bound.
    pass_rate : float or None
        synchronized / trials.
    failed, roundoff_limited : list of int
        Trials that did not synchronize; trials whose error stopped at the round-off floor.
    worst_error, worst_trial, worst_error_over_bound : float, int, float or None
        The worst trial (largest final error relative to its bound) and its numbers.
    max_agents, max_depth, max_path_delay : int or None
        Largest N, depth and κ_ir drawn.
    max_transient_peak : float or None
        Largest max_k,i ‖e_i(k)‖.
    extended : int
        Trials whose horizon was extended.
    trial_seconds : float
        Time spent in the trials.
    observed_growth_per_hop : float or None
        :func:`~delaysync.sweep.observed_growth`.
    hop_amplification : Amplification or None
        The predicted per-hop amplification (:func:`delaysync.hop_amplification`).
    run : dict
        Filled in by the command line: ``out``, ``trials_run_now``, ``wall_seconds``,
        ``trials_per_second``, ``plot``.
    """

    sweep: str
    trials: int
    trials_planned: int
    synchronized: int
    pass_rate: float | None
    failed: list[int]
    roundoff_limited: list[int]
    worst_error: float | None
    worst_trial: int | None
    worst_error_over_bound: float | None
    max_agents: int | None
    max_depth: int | None
    max_path_delay: int | None
    max_transient_peak: float | None
    extended: int
    trial_seconds: float
    observed_growth_per_hop: float | None
    hop_amplification: Amplification | None = None
    run: dict = field(default_factory=dict)  # out, trials_run_now, wall_seconds, trials_per_second, plot

    def __repr__(self) -> str:
        return one_line(
            "SweepSummary",
            f"{self.sweep}: {self.synchronized}/{self.trials} synchronized",
            f"{len(self.failed)} failed",
            f"worst error {fmt(self.worst_error)} (trial {self.worst_trial})",
            f"largest N {fmt(self.max_agents)}, depth {fmt(self.max_depth)}",
        )

    def _repr_html_(self) -> str:
        rows = [
            ("trials", f"{self.trials} of {self.trials_planned}"),
            ("synchronized", self.synchronized),
            ("pass rate", self.pass_rate),
            ("failed", len(self.failed)),
            ("round-off limited", len(self.roundoff_limited)),
            ("worst final error", self.worst_error),
            ("worst trial", self.worst_trial),
            ("worst error / bound", self.worst_error_over_bound),
            ("largest N", self.max_agents),
            ("largest depth", self.max_depth),
            ("largest path delay", self.max_path_delay),
            ("observed growth per hop", self.observed_growth_per_hop),
        ]
        return html_table(f"sweep {self.sweep}", rows)

    def to_dict(self) -> dict:
        """The summary as ``delaysync sweep --json`` prints it.

        Returns
        -------
        dict
            The fields, ``hop_amplification`` as :meth:`Amplification.to_dict`, then the ``run`` fields.
        """
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("hop_amplification", "run")}
        if self.hop_amplification is not None:
            d["hop_amplification"] = self.hop_amplification.to_dict()
        d.update(self.run)
        return d


def _finite(v) -> bool:
    return v is not None and bool(np.isfinite(v))


def _worst(rows: Sequence[TrialRow]) -> TrialRow | None:
    bad = next((r for r in rows if not _finite(r.final_error)), None)
    if bad is not None:
        return bad
    return max(rows, key=lambda r: r.final_error / r.bound, default=None)


def summarize(sweep: Sweep, rows: Sequence[TrialRow], amplification: Amplification | None = None) -> SweepSummary:
    """The summary of a sweep's rows (``to_dict()`` is what ``delaysync sweep --json`` prints).

    Parameters
    ----------
    sweep : Sweep
    rows : sequence of TrialRow
        As returned by :func:`delaysync.run_sweep`.
    amplification : Amplification, optional
        The predicted per-hop amplification, reported next to the observed growth.

    Returns
    -------
    SweepSummary
    """
    failed = [r.trial for r in rows if not r.synchronized]
    worst = _worst(rows)
    finite_worst = worst is not None and _finite(worst.final_error)
    return SweepSummary(
        sweep=sweep.name,
        trials=len(rows),
        trials_planned=sweep.trials,
        synchronized=len(rows) - len(failed),
        pass_rate=(len(rows) - len(failed)) / len(rows) if rows else None,
        failed=failed,
        roundoff_limited=[r.trial for r in rows if r.roundoff_limited],
        worst_error=worst.final_error if finite_worst else None,
        worst_trial=None if worst is None else worst.trial,
        worst_error_over_bound=worst.final_error / worst.bound if finite_worst else None,
        max_agents=max((r.N for r in rows), default=None),
        max_depth=max((r.depth for r in rows), default=None),
        max_path_delay=max((r.max_path_delay for r in rows), default=None),
        max_transient_peak=max((r.transient_peak for r in rows), default=None),
        extended=sum(1 for r in rows if r.extensions),
        trial_seconds=sum(r.seconds for r in rows),
        observed_growth_per_hop=observed_growth(rows),
        hop_amplification=amplification,
    )
