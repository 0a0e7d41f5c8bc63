"""Issue 17, "what breaks": the last crash classes, each seen failing on delaysync 0.2.

Each test names the reproducer it holds; all are bad input (exit 2, one line naming the file,
field or argument) or a clean recovery, never exit 3 or a traceback.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from delaysync.cli import main

def _builtin(name: str = "paper-ex1-case1") -> str:
    from delaysync.io.scenario import builtin_text

    return builtin_text(name)


def _cli(capsys, *args):
    code = main([str(a) for a in args])
    return code, capsys.readouterr()


# -- scenario and sweep files: regular files only, size-capped ---------------------------------------


@pytest.mark.parametrize("command", ["run", "check", "sweep"])
def test_a_device_file_is_refused_without_reading_it(capsys, command):
    """`delaysync run /dev/zero` read without a cap (MemoryError, exit 3, or all RAM)."""
    code, o = _cli(capsys, command, "/dev/zero")
    assert code == 2
    assert "/dev/zero" in o.err and "regular file" in o.err and len(o.err.strip().splitlines()) == 1


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_refused_instead_of_hanging(tmp_path):
    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    p = subprocess.run(
        [sys.executable, "-m", "delaysync", "run", str(fifo)], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 2, p.stderr
    assert str(fifo) in p.stderr and "regular file" in p.stderr


def test_an_oversized_scenario_file_is_refused(tmp_path, capsys):
    from delaysync.io.toml import MAX_TOML_BYTES

    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:  # sparse: costs no disk
        fh.truncate(MAX_TOML_BYTES + 1)
    code, o = _cli(capsys, "run", big)
    assert code == 2 and str(big) in o.err and "MiB" in o.err
    ok = tmp_path / "ok.toml"
    ok.write_text(_builtin())
    code, o = _cli(capsys, "check", ok)
    assert code == 0, o.err
