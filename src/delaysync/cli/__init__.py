"""The ``delaysync`` command line: run, design, check, examples, show, sweep.

Exit codes: 0 success; 1 ran but did not synchronize; 2 bad input (a
:class:`~delaysync.errors.DelaysyncError`: one line on stderr naming the field); 3 an internal
error (any other exception is a bug: one line asking to report it, the traceback with
``--debug``); 130 interrupted.

The package's modules, by concept: ``parser`` (argparse, exit codes, option helpers), ``run``,
``check`` (``check`` and ``design``), ``tune``, ``sweep`` (and ``--rerun``), ``catalogue``
(``examples``, ``show``) and ``signals`` (termination, internal errors).
"""

from __future__ import annotations

import os
import sys

import numpy as np

from ..errors import DelaysyncError
from .catalogue import cmd_examples, cmd_show
from .check import cmd_check, cmd_design
from .parser import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_NOT_SYNC, EXIT_OK, MAX_CLI_INT, build_parser
from .parser import _parser as _parser  # the name of delaysync 0.1
from .run import cmd_run
from .signals import Terminated, _install_termination, _internal_error, _one_line, _restore_termination
from .sweep import cmd_sweep
from .tune import _tuned_text as _tuned_text  # importable from here, as when cli was one module
from .tune import cmd_tune

__all__ = [
    "main",
    "build_parser",
    "COMMANDS",
    "cmd_run",
    "cmd_design",
    "cmd_check",
    "cmd_examples",
    "cmd_show",
    "cmd_sweep",
    "cmd_tune",
    "Terminated",
    "EXIT_OK",
    "EXIT_NOT_SYNC",
    "EXIT_BAD_INPUT",
    "EXIT_INTERNAL",
    "MAX_CLI_INT",
]


COMMANDS = {
    "run": cmd_run,
    "design": cmd_design,
    "check": cmd_check,
    "examples": cmd_examples,
    "show": cmd_show,
    "sweep": cmd_sweep,
    "tune": cmd_tune,
}


def main(argv=None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    args = build_parser().parse_args(argv)
    old = _install_termination()
    try:
        return _main(args)
    finally:
        _restore_termination(old)


def _main(args) -> int:
    try:
        # every verdict is read from the numbers (a non-finite error is an overflow verdict, a
        # non-finite certificate a failed one): numpy's floating-point warnings would only add
        # stray lines with file paths to stderr (issue 17: generic entries of 1e100)
        with np.errstate(all="ignore"):
            return COMMANDS[args.command](args)
    except DelaysyncError as exc:
        sys.stderr.write(f"delaysync: error: {_one_line(exc)}\n")
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # e.g. `delaysync design X | head`: the reader has gone, nothing to report
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return EXIT_OK
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Terminated) else 2
        sys.stderr.write(f"delaysync: {'interrupted' if signum == 2 else 'terminated'}\n")
        return 128 + signum  # 130 for Ctrl-C, 143 for SIGTERM: the shell's convention
    except Exception as exc:  # noqa: BLE001 — any other exception is a bug: exit 3, never a bad-input code
        return _internal_error(exc, args.debug)
