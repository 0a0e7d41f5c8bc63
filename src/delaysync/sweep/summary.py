"""What a sweep found: the typed :class:`SweepSummary` (``sweep --json``) and the observed growth per hop."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..analysis.amplification import Amplification
from .row import TrialRow
from .schema import Sweep

__all__ = ["SweepSummary", "observed_growth", "summarize"]


def observed_growth(rows: Sequence[TrialRow]) -> float | None:
    """exp(slope) of log(max over trials of peak / initial_scale, at each depth) against depth, or None.

    The peak scales with the initial states, so it is divided by the trial's ``initial_scale``
    before the upper envelope per depth is fitted by least squares.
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
    """The summary of a sweep's rows; ``to_dict()`` gives the JSON of ``delaysync sweep --json``.

    ``worst_*`` name the trial with the largest final error relative to its bound (a trial whose
    final error is not finite is the worst, with ``worst_error`` None). The run fields (``out``
    and after) are filled in by the command line.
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

    def to_dict(self) -> dict:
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
    """The sweep summary of ``rows`` (typed; ``to_dict()`` is what ``--json`` prints)."""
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
