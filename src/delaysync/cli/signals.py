"""Termination (SIGTERM/SIGHUP/SIGINT unwinding like Ctrl-C) and the one-line internal error (exit 3)."""

from __future__ import annotations

import sys
import traceback

from .parser import EXIT_INTERNAL


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _internal_error(exc: BaseException, debug: bool) -> int:
    """Exit 3: a bug, not bad input. One line asking for a report; the traceback with --debug."""
    if debug:
        traceback.print_exception(exc, file=sys.stderr)
    sys.stderr.write(
        f"delaysync: internal error ({type(exc).__name__}: {_one_line(exc)}), please report it "
        f"to the delaysync maintainers with the command and its input files; "
        f"rerun with --debug for the traceback\n"
    )
    return EXIT_INTERNAL


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP) as an exception: the run unwinds like on Ctrl-C (workers stopped, temporary
    files removed) instead of dying at once and leaving loky's semaphores behind ("leaked semlock")."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum, frame):
    _mark_stopping()
    raise Terminated(signum)


def _raise_interrupt(signum, frame):
    _mark_stopping()
    raise KeyboardInterrupt


def _mark_stopping() -> None:
    mod = sys.modules.get("delaysync.sweep.executors")  # a sweep's workers: their threads go quiet
    if mod is not None:
        mod.stopping()


def _install_termination() -> dict:
    """Handlers turning SIGTERM/SIGHUP into :class:`Terminated` and SIGINT into KeyboardInterrupt, each
    marking a sweep as stopping first (main thread only); the old handlers, to restore."""
    import signal
    import threading

    old = {}
    if threading.current_thread() is threading.main_thread():
        for name in ("SIGTERM", "SIGHUP"):
            sig = getattr(signal, name, None)
            if sig is not None and signal.getsignal(sig) in (signal.SIG_DFL, None):
                old[sig] = signal.signal(sig, _raise_terminated)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            old[signal.SIGINT] = signal.signal(signal.SIGINT, _raise_interrupt)
    return old


def _restore_termination(old: dict) -> None:
    import signal

    for sig, handler in old.items():
        signal.signal(sig, handler)
