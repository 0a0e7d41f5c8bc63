"""Issue 17, "what breaks": the last crash classes, each seen failing on delaysync 0.2.

Each test names the reproducer it holds; all are bad input (exit 2, one line naming the file,
field or argument) or a clean recovery, never exit 3 or a traceback.
"""

from __future__ import annotations

import os
import subprocess
import sys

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


# -- the memory check honours RLIMIT_AS and cgroup limits ----------------------------------------------

BIG = """
name = "big"
[agent]
A = [[0.5, 1.0, 1.0], [0.0, 0.8660254037844386, -0.5], [0.0, 0.5, 0.8660254037844386]]
B = [[1.0], [1.0], [0.0]]
C = [[1.0, 0.0, 1.0]]
[exosystem]
A = [[0.5, 1.0, 1.0], [0.0, 0.8660254037844386, -0.5], [0.0, 0.5, 0.8660254037844386]]
C = [[1.0, 0.0, 1.0]]
x0 = [0.3, 0.1, 0.1]
[network]
generator = "random"
agents = 4000000
delay = [1, 40]
[protocol]
kind = "partial-state"
K = [[0.0695, 1.7625, 1.2051]]
H = [[1.4327], [0.4143], [0.6993]]
[simulation]
steps = 100
"""


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_AS and /proc are Linux's")
def test_a_run_over_rlimit_as_is_refused_up_front(tmp_path):
    """Under `ulimit -v 3000000` this 4-million-agent run exited 3 (MemoryError) after 25 s."""
    import resource

    f = tmp_path / "big.toml"
    f.write_text(BIG)
    limit = 3 * 2**30

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    p = subprocess.run(
        [sys.executable, "-m", "delaysync", "run", str(f), "--engine", "numpy", "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=cap,
    )
    assert p.returncode == 2, p.stderr
    assert "GiB" in p.stderr and "available" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def _fake_cgroup(tmp_path, monkeypatch, proc_lines: str, files: dict):
    from delaysync.simulation import memory

    root = tmp_path / "cgroup"
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    proc = tmp_path / "proc_cgroup"
    proc.write_text(proc_lines)
    monkeypatch.setattr(memory, "CGROUP_ROOT", str(root))
    monkeypatch.setattr(memory, "PROC_CGROUP", str(proc))
    return memory


def test_cgroup_v2_limit_counts(tmp_path, monkeypatch):
    m = _fake_cgroup(
        tmp_path,
        monkeypatch,
        "0::/job/step\n",
        {
            "job/memory.max": f"{6 * 2**30}\n",
            "job/memory.current": f"{1 * 2**30}\n",
            "job/step/memory.max": "max\n",
            "job/step/memory.current": f"{2**20}\n",
        },
    )
    assert m.cgroup_available() == 5 * 2**30  # the tightest level: the parent's 6 GiB minus its 1 GiB
    assert m.available_memory() <= 5 * 2**30


def test_cgroup_v1_limit_counts(tmp_path, monkeypatch):
    m = _fake_cgroup(
        tmp_path,
        monkeypatch,
        "4:memory:/box\n0::/\n",
        {
            "memory/box/memory.limit_in_bytes": f"{2 * 2**30}\n",
            "memory/box/memory.usage_in_bytes": f"{2**29}\n",
            "memory/memory.limit_in_bytes": "9223372036854771712\n",  # v1's "unlimited"
            "memory/memory.usage_in_bytes": f"{2**33}\n",
        },
    )
    assert m.cgroup_available() == 2 * 2**30 - 2**29


def test_no_cgroup_files_means_no_cgroup_limit(tmp_path, monkeypatch):
    m = _fake_cgroup(tmp_path, monkeypatch, "0::/\n", {})
    assert m.cgroup_available() is None


def test_a_cgroup_limit_refuses_a_scenario_with_exit_2(tmp_path, monkeypatch, capsys):
    _fake_cgroup(tmp_path, monkeypatch, "0::/\n", {"memory.max": f"{2**30}\n", "memory.current": f"{2**29}\n"})
    f = tmp_path / "big.toml"
    f.write_text(BIG)
    code, o = _cli(capsys, "check", f)
    assert code == 2 and "0.5 GiB is available" in o.err


# -- sweeps: names and resumed rows ------------------------------------------------------------------------

TINY = """
name = "{name}"
base = "paper-ex1-case3"
trials = {trials}
seed = 5
batch = 2
[ranges]
generator = "path"
agents = [2, 4]
delay = [1, 3]
"""


def _tiny(tmp_path, name="tiny", trials=4):
    import tomli_w

    f = tmp_path / "s.toml"
    f.write_text(TINY.format(name="X", trials=trials).replace('"X"', tomli_w.dumps({"n": name})[4:].strip()))
    return f


@pytest.mark.parametrize("name", ["-rf", "--out", "a\u202ecod.exe", "tab\there", "bell\x07", "zw\u200bsp", "x\x7f"])
def test_a_sweep_name_with_a_leading_dash_control_or_bidi_character_is_refused(tmp_path, monkeypatch, capsys, name):
    monkeypatch.chdir(tmp_path)
    f = _tiny(tmp_path, name=name)
    code, o = _cli(capsys, "sweep", f, "--jobs", "1", "--json")
    assert code == 2 and "sweep.name" in o.err and len(o.err.strip().splitlines()) == 1, o.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def _edit_table(path, edit):
    import csv

    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    fields = list(rows[0])
    edit(rows)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda rows: rows[0].update(trial="-3"), "trial -3"),
        (lambda rows: rows[1].update(seed=str(int(rows[1]["seed"]) + 1)), "seed"),
        (lambda rows: rows[1].update(state_seed="12345"), "seed"),
    ],
)
def test_resume_refuses_rows_that_are_not_this_sweeps_trials(tmp_path, capsys, edit, needle):
    f = _tiny(tmp_path, trials=3)
    out = tmp_path / "t.csv"
    assert _cli(capsys, "sweep", f, "--out", out, "--jobs", "1", "--trials", "2")[0] == 0
    _edit_table(out, edit)
    code, o = _cli(capsys, "sweep", f, "--out", out, "--resume", "--jobs", "1")
    assert code == 2 and needle in o.err and str(out) in o.err and len(o.err.strip().splitlines()) == 1, o.err


# -- output folders: checked the way the write will happen ---------------------------------------------


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc")
@pytest.mark.parametrize("plot", [False, True])
def test_an_output_in_a_folder_that_refuses_new_files_is_refused_before_simulating(monkeypatch, capsys, plot):
    """/proc passes os.access(W_OK) but refuses new files: 0.2 simulated first, then failed."""
    from delaysync.io.scenario import Scenario

    def boom(*a, **k):
        raise AssertionError("simulated before checking the output folder")

    monkeypatch.setattr(Scenario, "simulate", boom)
    args = ["--plot", "/proc/x.png"] if plot else ["--out", "/proc/x.npz"]
    code, o = _cli(capsys, "run", "paper-ex1-case1", *args)
    assert code == 2 and "/proc" in o.err and ("--plot" if plot else "--out") in o.err, o.err


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc")
def test_a_sweep_table_in_a_folder_that_refuses_new_files_is_refused_up_front(monkeypatch, capsys):
    from delaysync.io.scenario import Scenario

    def boom(*a, **k):
        raise AssertionError("designed before checking the output folder")

    monkeypatch.setattr(Scenario, "design", boom)
    code, o = _cli(capsys, "sweep", "sweep-homogeneous", "--out", "/proc/x.csv", "--jobs", "1")
    assert code == 2 and "--out" in o.err and "/proc" in o.err, o.err
