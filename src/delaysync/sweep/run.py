"""Running a sweep: design once, stream the batches' rows into the table, resume, re-run one trial."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from .._progress import as_callback
from ..io.files import check_output_path
from .executors import run_batches
from .row import TrialRow
from .schema import Sweep, SweepError
from .table import read_meta, read_table, write_meta, write_table
from .trials import Context, iter_guided_batches, prepare_worker, run_trial, trial_params, trial_scenario_text

__all__ = ["design_once", "rerun_trial", "run_sweep"]


def design_once(sweep: Sweep):
    """The sweep's protocol, designed once from the models (and, heterogeneous, the exosystem) alone.

    Parameters
    ----------
    sweep : Sweep

    Returns
    -------
    HomogeneousProtocol or HeterogeneousProtocol
        The same protocol serves every trial, whatever its tree, N and delays.
    """
    return sweep.scenario.design()


def _workers(jobs: int, scheduler: str | None) -> int:
    """How many batches run at once: joblib's count for ``jobs`` (−1 all cores, −2 all but one, …)."""
    if scheduler:
        return 8  # unknown cluster size: batches stay at the sweep's size until the tail
    cores = os.cpu_count() or 1
    return max(1, jobs if jobs > 0 else cores + 1 + jobs)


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
    _check_resumed_rows(sweep, out, rows)
    beyond = [t for t in rows if t >= sweep.trials]
    if beyond:
        raise SweepError(
            f"--trials: {str(out)!r} already holds trial {max(beyond)} (of {len(rows)} finished); "
            f"resuming with {sweep.trials} trials would drop {len(beyond)} of them: "
            f"give --trials {max(beyond) + 1} or more"
        )
    return rows


def _check_resumed_rows(sweep: Sweep, out: Path, rows: dict[int, TrialRow]) -> None:
    """Refuse a table holding a row that is not this sweep's trial: a trial < 0 or a seed it does not draw.

    A resumed row is kept as the trial's result without being re-run, so a row edited by hand or
    pasted from another table (the fingerprint covers the sweep, not each row) would stand for a
    trial that never ran. The trial's seeds are re-derived from the sweep (``trial_params``) and
    compared; trials beyond ``sweep.trials`` are reported by the caller.
    """
    for t in sorted(rows):
        if t < 0:
            raise SweepError(f"--resume: {str(out)!r} holds a row of trial {t}: trials are 0, 1, 2, ...")
        if t >= sweep.trials:
            continue
        want, row = trial_params(sweep, t), rows[t]
        for key in ("seed", "state_seed"):
            if getattr(row, key) != getattr(want, key):
                raise SweepError(
                    f"--resume: {str(out)!r} row of trial {t} has {key} {getattr(row, key)}, but this sweep's "
                    f"trial {t} draws {key} {getattr(want, key)} (an edited row, or one from another table)"
                )


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    *,
    resume: bool = False,
    jobs: int = -1,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | bool | None = None,
    protocol=None,
) -> list[TrialRow]:
    """Run (or resume) a sweep, streaming rows to the table ``out``.

    The protocol is designed once (unless given); every trial then draws its tree, delays,
    weights and initial states from its own seed and simulates that protocol. The table is
    rewritten atomically after every batch, so a killed sweep loses no finished trial.

    Parameters
    ----------
    sweep : Sweep
        From :func:`delaysync.load_sweep`.
    out : str or pathlib.Path
        The results table (``.csv``); its fingerprint goes to ``OUT.meta.json``.
    resume : bool
        Continue an existing table of the same sweep (only the missing trials run). Without it an
        existing table is an error: nothing is overwritten.
    jobs : int
        Local worker processes (joblib, extra ``parallel``); -1: all cores, 1: sequential.
    scheduler : str, optional
        Address of a Dask distributed scheduler (extra ``dask``), e.g. ``tcp://host:8786``;
        overrides ``jobs``.
    progress : callable or True, optional
        ``progress(done, total)`` after every batch; ``True`` draws a ``tqdm.auto`` bar.
    protocol : designed protocol, optional
        Use this protocol instead of designing it from the sweep's models.

    Returns
    -------
    list of TrialRow
        Every row of the table (resumed and new), ordered by trial.

    Raises
    ------
    SweepError
        For an invalid ``out`` or ``jobs``, an existing table without ``resume``, or a table that
        belongs to another sweep.
    """
    _check_jobs(jobs)
    progress = as_callback(progress, "trials")
    out = Path(out)
    check_output_path(out, (".csv",), "--out", SweepError)
    meta = {"sweep": sweep.name, "fingerprint": sweep.fingerprint(), "seed": sweep.seed}
    rows: dict[int, TrialRow] = {}
    lines: dict[int, str] = {}  # formatted CSV lines: each row is formatted once, not at every rewrite
    if out.exists():
        if not resume:
            raise SweepError(f"--out: {str(out)!r} exists; add --resume to continue it or choose another file")
        rows = _resumed_rows(sweep, out, meta)
    else:
        write_meta(out, meta)
        write_table(out, rows, lines)
    protocol = design_once(sweep) if protocol is None else protocol
    finished = set(rows)
    todo = (t for t in range(sweep.trials) if t not in finished)
    done = len(finished)
    if progress:
        progress(done, sweep.trials)
    batches = iter_guided_batches(todo, sweep.trials - done, sweep.batch, _workers(jobs, scheduler))
    for res in run_batches(Context(sweep, protocol), batches, jobs, scheduler):
        rows.update((r.trial, r) for r in res)
        write_table(out, rows, lines)
        done += len(res)
        if progress:
            progress(done, sweep.trials)
    return [rows[t] for t in sorted(rows)]


def rerun_trial(sweep: Sweep, t: int, protocol=None) -> tuple[TrialRow, str]:
    """Re-run one trial alone (``delaysync sweep --rerun T``).

    Parameters
    ----------
    sweep : Sweep
    t : int
        The trial, 0 ≤ t < ``sweep.trials``.
    protocol : designed protocol, optional
        Default: :func:`design_once`.

    Returns
    -------
    row : TrialRow
        The same numbers as the trial's row in the table.
    scenario : str
        The trial as an ordinary scenario file (TOML) with its final horizon: ``delaysync run``
        on it reproduces the trial.

    Raises
    ------
    SweepError
        If ``t`` is not a trial of the sweep.
    """
    if isinstance(t, bool) or not isinstance(t, int) or t < 0:
        raise SweepError(f"--rerun: trial must be an integer ≥ 0; got {t!r}")
    if t >= sweep.trials:
        raise SweepError(f"--rerun: trial {t} does not exist (the sweep has trials 0 .. {sweep.trials - 1})")
    protocol = design_once(sweep) if protocol is None else protocol
    ctx = Context(sweep, protocol)
    prepare_worker(ctx)  # the engine the sweep's workers use, so the row is the table's, number for number
    row = run_trial(ctx, t)
    return row, trial_scenario_text(sweep, t, row.horizon)
