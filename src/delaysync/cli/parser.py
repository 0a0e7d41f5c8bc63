"""The ``delaysync`` parser (argparse), the exit codes, and the option helpers the commands share."""

from __future__ import annotations

import argparse
import os
import sys

from .._version import __version__
from ..errors import DelaysyncError
from ..io.files import check_output_path

EXIT_OK, EXIT_NOT_SYNC, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3
#: Largest --steps/--seed/--rerun the command line takes (int64 arithmetic must not overflow).
MAX_CLI_INT = 2**62


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line, exit code 2
        sys.stderr.write(f"delaysync: error: {message}\n")
        raise SystemExit(EXIT_BAD_INPUT)


def _debug_option(p: argparse.ArgumentParser, default) -> None:
    p.add_argument(
        "--debug", action="store_true", default=default, help="on an internal error (exit 3) print the traceback"
    )


def build_parser() -> argparse.ArgumentParser:
    """The parser of the ``delaysync`` command with all its subcommands.

    The documentation's CLI reference is rendered from it (sphinx-argparse), so it cannot drift
    from what ``delaysync`` accepts.

    Returns
    -------
    argparse.ArgumentParser
        Its errors print one line and exit with code 2.
    """
    p = _Parser(prog="delaysync", description="Scale-free delayed regulated synchronization of discrete-time MAS.")
    p.add_argument("--version", action="version", version=f"delaysync {__version__}")
    _debug_option(p, False)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _scenario_commands(sub)
    _sweep_command(sub)
    for sp in sub.choices.values():  # --debug after the command too (its default must not undo one before it)
        _debug_option(sp, argparse.SUPPRESS)
    return p


_parser = build_parser  # the name of delaysync 0.1


def _scenario_commands(sub) -> None:
    r = sub.add_parser("run", help="simulate a scenario (file or built-in name)")
    r.add_argument("scenario", help="a scenario TOML file, or a built-in name (see 'delaysync examples')")
    r.add_argument(
        "--steps",
        type=_steps_arg,
        metavar="N|auto",
        help="horizon T (default: the scenario's steps); 'auto': continue the run until the verdict is decided, "
        "up to a cap derived from the certificate",
    )
    r.add_argument("--seed", type=int, help="seed of the random initial states (default: the scenario's seed)")
    r.add_argument("--plot", metavar="FILE", help="write the figure (PNG, PDF, SVG)")
    _dpi_option(r)
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.add_argument(
        "--out", metavar="FILE", help="write results (.npz, .mat for MATLAB, .nc netCDF), whole or not at all"
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="spread this one run over a Dask cluster: its address, or local:W for a LocalCluster of W workers "
        "(bitwise the one-process results)",
    )
    r.add_argument(
        "--engine",
        choices=["auto", "numpy", "compiled", "subtree"],
        default="auto",
        help="simulation engine: numpy, compiled (numba), subtree (compiled kernels in preorder pieces: "
        "a few dozen bytes per agent), or auto (compiled for large runs, subtree when nothing else fits)",
    )
    d = sub.add_parser("design", help="print the designed protocol")
    d.add_argument("scenario", help="a scenario TOML file, or a built-in name")
    d.add_argument("--json", action="store_true", help="print gains, target, pre-compensators and generic form as JSON")
    c = sub.add_parser("check", help="validate and print the certificate")
    c.add_argument("scenario", help="a scenario TOML file, or a built-in name")
    c.add_argument("--json", action="store_true", help="print the certificate as one JSON object")
    c.add_argument(
        "--all-networks",
        action="store_true",
        help="also certify the design for every tree: rho(M(c)) < 1 for every coefficient c in (0, 1)",
    )
    t = sub.add_parser(
        "tune", help="design a string-stable protocol: least hop gain under the all-networks certificate"
    )
    t.add_argument("scenario", help="a scenario TOML file, or a built-in name (identical agents)")
    t.add_argument(
        "--max-rho", type=float, default=0.95, metavar="R", help="rho(M(c)) <= R over the weights' range (default 0.95)"
    )
    t.add_argument("--json", action="store_true", help="print the Pareto front and the chosen design as JSON")
    t.add_argument("--plot", metavar="FILE", help="draw the front with the scenario's and the classic design")
    t.add_argument("--write-scenario", metavar="FILE.toml", help="write the scenario with the tuned protocol")
    sub.add_parser("examples", help="list the built-in scenarios")
    s = sub.add_parser("show", help="print a built-in scenario's TOML")
    s.add_argument("name", help="a built-in scenario or sweep name")


def _dpi_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dpi", type=int, help="resolution of a raster --plot (default 200)")


def _sweep_command(sub) -> None:
    w = sub.add_parser("sweep", help="run many random trials of one designed protocol (file or built-in name)")
    w.add_argument("sweep", help="a sweep TOML file, or a built-in name (sweep-homogeneous, sweep-heterogeneous)")
    w.add_argument("--trials", type=int, help="override the number of trials")
    w.add_argument("--out", metavar="FILE.csv", help="results table (default: NAME.csv)")
    w.add_argument("--resume", action="store_true", help="continue the table given by --out")
    w.add_argument("--rerun", type=int, metavar="TRIAL", help="re-run one trial alone")
    w.add_argument("--write-scenario", metavar="FILE.toml", help="with --rerun: write the trial as a scenario")
    w.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask distributed cluster")
    w.add_argument("--jobs", type=int, default=-1, help="joblib workers (default -1: all cores)")
    w.add_argument("--plot", metavar="FILE.png", help="write the sweep's figure")
    _dpi_option(w)
    w.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    w.add_argument("--quiet", action="store_true", help="no progress line")


def _progress_bar(enabled: bool, desc: str = "steps"):
    """A tqdm bar on stderr (extra ``progress``) when enabled; none without tqdm."""
    if not enabled:
        return None
    from .._progress import TqdmProgress

    try:
        return TqdmProgress(desc)
    except ImportError:
        return None


def _progress_enabled(quiet: bool) -> bool:
    return (not quiet) and sys.stderr.isatty() and not os.environ.get("CI")


def _steps_arg(text: str):
    """``--steps``: an integer or ``auto`` (argparse reports anything else, exit 2)."""
    if text.strip() == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or 'auto'; got {text!r}") from None


def _cli_int(value, option: str, low: int = 0) -> int | None:
    """An integer option within [low, MAX_CLI_INT] (None stays None), else bad input naming it."""
    if value is not None and not low <= value <= MAX_CLI_INT:
        raise DelaysyncError(
            f"{option} must be {'≥ ' + str(low) if value < low else f'at most {MAX_CLI_INT}'}; got {value}"
        )
    return value


def _check_plot_path(path: str) -> None:
    check_output_path(path, (".png", ".pdf", ".svg", ".jpg", ".jpeg"), "--plot")
