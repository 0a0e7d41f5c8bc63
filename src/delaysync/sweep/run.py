"""Running a sweep: design once, stream the batches' rows into the table, resume, re-run one trial."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..io.files import check_output_path
from .executors import run_batches
from .row import TrialRow
from .schema import Sweep, SweepError
from .table import read_meta, read_table, write_meta, write_table
from .trials import Context, iter_batches, run_trial, trial_scenario_text

__all__ = ["design_once", "rerun_trial", "run_sweep"]


def design_once(sweep: Sweep):
    """The protocol, designed from the models (and, heterogeneous, the exosystem) alone."""
    return sweep.scenario.design()


def _check_jobs(jobs) -> None:
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs == 0:
        raise SweepError(f"--jobs must be a non-zero integer (-1: all cores); got {jobs!r}")


def _resumed_rows(sweep: Sweep, out: Path, meta: dict) -> dict[int, TrialRow]:
    """The finished rows of an existing table of this sweep; refuses to drop any of them.

    A table holding trials beyond ``sweep.trials`` (``--resume --trials N`` with N too small)
    is refused rather than cut: a finished trial is never deleted.
    """
    old = read_meta(out)
    if old.get("fingerprint") != meta["fingerprint"]:
        raise SweepError(
            f"--resume: {str(out)!r} was written by a different sweep "
            f"({old.get('sweep')!r}, fingerprint {old.get('fingerprint')})"
        )
    rows = read_table(out)
    beyond = [t for t in rows if t >= sweep.trials]
    if beyond:
        raise SweepError(
            f"--trials: {str(out)!r} already holds trial {max(beyond)} (of {len(rows)} finished); "
            f"resuming with {sweep.trials} trials would drop {len(beyond)} of them: "
            f"give --trials {max(beyond) + 1} or more"
        )
    return rows


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    *,
    resume: bool = False,
    jobs: int = -1,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    protocol=None,
) -> list[TrialRow]:
    """Run (or resume) a sweep, streaming rows to the table ``out``; returns all rows, by trial.

    Without ``resume`` an existing table is an error (nothing is overwritten). The trials still
    to do are generated lazily, batch by batch.
    """
    _check_jobs(jobs)
    out = Path(out)
    check_output_path(out, (".csv",), "--out", SweepError)
    meta = {"sweep": sweep.name, "fingerprint": sweep.fingerprint(), "seed": sweep.seed}
    rows: dict[int, TrialRow] = {}
    if out.exists():
        if not resume:
            raise SweepError(f"--out: {str(out)!r} exists; add --resume to continue it or choose another file")
        rows = _resumed_rows(sweep, out, meta)
    else:
        write_meta(out, meta)
        write_table(out, rows)
    protocol = design_once(sweep) if protocol is None else protocol
    finished = set(rows)
    todo = (t for t in range(sweep.trials) if t not in finished)
    done = len(finished)
    if progress:
        progress(done, sweep.trials)
    for res in run_batches(Context(sweep, protocol), iter_batches(todo, sweep.batch), jobs, scheduler):
        rows.update((r.trial, r) for r in res)
        write_table(out, rows)
        done += len(res)
        if progress:
            progress(done, sweep.trials)
    return [rows[t] for t in sorted(rows)]


def rerun_trial(sweep: Sweep, t: int, protocol=None) -> tuple[TrialRow, str]:
    """Re-run trial t alone: (row, the trial as an ordinary scenario file with its final horizon)."""
    if isinstance(t, bool) or not isinstance(t, int) or t < 0:
        raise SweepError(f"--rerun: trial must be an integer ≥ 0; got {t!r}")
    if t >= sweep.trials:
        raise SweepError(f"--rerun: trial {t} does not exist (the sweep has trials 0 .. {sweep.trials - 1})")
    protocol = design_once(sweep) if protocol is None else protocol
    row = run_trial(Context(sweep, protocol), t)
    return row, trial_scenario_text(sweep, t, row.horizon)
