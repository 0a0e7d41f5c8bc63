"""Parameter sweeps: many random trials of one designed protocol (``delaysync sweep``).

A sweep file (TOML, :mod:`~delaysync.sweep.schema`) names the agent model(s) and the exosystem
— directly, or through a scenario to start from (``base``) — and ranges for the random trials.
The protocol is designed **once**, before any trial, from the models alone (the design never
sees a tree, N or a delay); every trial then draws a tree, delays, weights and initial states
and simulates that same protocol.

``schema`` (the sweep file) · ``trials`` (per-trial numbers, scenario, run; the horizon rule) ·
``row`` (the typed :class:`TrialRow`) · ``table`` (CSV/Parquet, resume) · ``executors``
(sequential, joblib, Dask) · ``run`` (run, resume, re-run) · ``summary`` (:class:`SweepSummary`).
May import ``io``, ``analysis``, ``simulation`` and the layers below; never ``plotting`` or ``cli``.
"""

from .row import COLUMNS, TrialRow
from .run import design_once, rerun_trial, run_sweep
from .schema import MAX_TRIALS, Ranges, Sweep, SweepError, builtin_sweep_names, load_sweep, parse_sweep, read_sweep_text
from .summary import SweepSummary, observed_growth, summarize
from .table import read_table, write_table
from .trials import Context, TrialParams, horizon, run_trial, trial_params, trial_scenario_text, trial_seed_sequence

__all__ = [
    "COLUMNS",
    "MAX_TRIALS",
    "Context",
    "Ranges",
    "Sweep",
    "SweepError",
    "SweepSummary",
    "TrialParams",
    "TrialRow",
    "builtin_sweep_names",
    "design_once",
    "horizon",
    "load_sweep",
    "observed_growth",
    "parse_sweep",
    "read_sweep_text",
    "read_table",
    "rerun_trial",
    "run_sweep",
    "run_trial",
    "summarize",
    "trial_params",
    "trial_scenario_text",
    "trial_seed_sequence",
    "write_table",
]

_MOVED = {"hop_amplification": "delaysync.analysis.amplification", "plot_sweep": "delaysync.plotting"}


def __getattr__(name: str):
    """Names that moved out of the sweep module in 0.2 still resolve, with a DeprecationWarning."""
    if name in _MOVED:
        import importlib
        import warnings

        warnings.warn(
            f"delaysync.sweep.{name} moved to {_MOVED[name]}.{name} (the old name is removed in 0.4)",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
