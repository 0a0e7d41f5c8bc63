"""Issue 10, item 10: the joblib workers of a SIGKILLed sweep exit with it.

delaysync 0.1 left them running their batch and then waiting ~5 minutes (loky's idle timeout),
holding the terminal's pipes. Processes are found through /proc (Linux), without psutil.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("joblib")
pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")

SWEEP = """
name = "killed"
base = "paper-ex1-case3"
trials = 400
seed = 5
batch = 1
[ranges]
generator = "path"
agents = [20, 40]
delay = [1, 3]
"""


def _stat(pid: int) -> list[str] | None:
    """Fields of /proc/<pid>/stat after the command name (state, ppid, …), None when gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rsplit(")", 1)[1].split()


def _alive(pid: int) -> bool:
    f = _stat(pid)
    return f is not None and f[0] not in ("Z", "X")  # a zombie has exited (reaping is init's business)


def _workers(parent: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit() and _alive(int(d)) and int(_stat(int(d))[1]) == parent:
            try:
                cmd = Path(f"/proc/{d}/cmdline").read_bytes()
            except OSError:
                continue
            if b"LokyProcess" in cmd:
                out.append(int(d))
    return out


def _wait(cond, seconds: float) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.2)
    return cond()


def test_workers_exit_when_the_sweep_is_killed(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SWEEP)
    cmd = [sys.executable, "-m", "delaysync", "sweep", str(f), "--jobs", "2", "--out", str(tmp_path / "t.csv")]
    proc = subprocess.Popen(cmd + ["--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    workers: list[int] = []
    try:
        assert _wait(lambda: len(_workers(proc.pid)) >= 2 or proc.poll() is not None, 120)
        workers = _workers(proc.pid)
        assert proc.poll() is None and len(workers) >= 2, "the sweep ended before its workers were seen"
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert _wait(lambda: not any(_alive(w) for w in workers), 15), [w for w in workers if _alive(w)]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for w in workers:  # the children of the sweep this test started: never leave them behind
            if _alive(w):
                os.kill(w, signal.SIGKILL)


def test_watch_parent_does_nothing_in_the_parent_itself():
    from delaysync.sweep import executors

    executors.watch_parent(os.getpid())
    assert executors._watched != os.getpid()
