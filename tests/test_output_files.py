"""Issue 10, item 9: output options are checked before any work, and kills leave nothing for good.

On delaysync 0.1 a directory or an unwritable folder given to --out/--plot was found only after
the whole simulation (then a PermissionError on a hidden .tmp-* name), '' meant "no output",
a read-only file was replaced, and the .tmp-* file of a killed write stayed forever.
"""

from __future__ import annotations

import os
import time

import pytest

from delaysync import cli

SCENARIO = "paper-ex1-case1"


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if the command gets as far as setting up the simulation."""

    def _boom(*args, **kwargs):
        raise AssertionError("the simulation started before the output option was checked")

    monkeypatch.setattr(cli.run, "_progress_bar", _boom)
    monkeypatch.setattr(cli.sweep, "_progress_bar", _boom)


def _one_line(err: str, *needles: str) -> None:
    assert err.count("\n") == 1 and err.startswith("delaysync: error: ") and "Traceback" not in err, err
    for n in needles:
        assert n in err, err


@pytest.mark.parametrize("option", ["--out", "--plot"])
def test_an_empty_file_name_is_an_error(option, capsys, no_simulation):
    assert cli.main(["run", SCENARIO, option, "", "--quiet"]) == 2
    _one_line(capsys.readouterr().err, option, "empty")


@pytest.mark.parametrize(("option", "name"), [("--out", "x.npz"), ("--plot", "x.png")])
def test_a_directory_is_refused_before_simulating(tmp_path, capsys, no_simulation, option, name):
    (tmp_path / name).mkdir()
    assert cli.main(["run", SCENARIO, option, str(tmp_path / name), "--quiet"]) == 2
    _one_line(capsys.readouterr().err, option, "is a directory")


@pytest.mark.parametrize(("option", "name"), [("--out", "x.npz"), ("--plot", "x.png")])
def test_an_unwritable_folder_is_refused_before_simulating(tmp_path, capsys, monkeypatch, no_simulation, option, name):
    folder = tmp_path / "locked"
    folder.mkdir()
    real = os.access
    # chmod alone cannot lock out root (the tests may run as root): the folder reports no write access
    monkeypatch.setattr(
        os, "access", lambda p, mode, **kw: False if os.fspath(p) == str(folder) else real(p, mode, **kw)
    )
    assert cli.main(["run", SCENARIO, option, str(folder / name), "--quiet"]) == 2
    _one_line(capsys.readouterr().err, option, "cannot write in directory", "locked")
    assert list(folder.iterdir()) == []


def test_a_read_only_file_is_not_replaced(tmp_path, capsys, no_simulation):
    f = tmp_path / "kept.npz"
    f.write_bytes(b"old results")
    f.chmod(0o444)
    assert cli.main(["run", SCENARIO, "--out", str(f), "--quiet"]) == 2
    _one_line(capsys.readouterr().err, "--out", "read-only")
    assert f.read_bytes() == b"old results"


@pytest.mark.parametrize("option", ["--out", "--plot"])
def test_sweep_output_options_are_checked_before_any_trial(tmp_path, capsys, option):
    (tmp_path / "t.csv").mkdir()
    target = {"--out": ["", str(tmp_path / "t.csv")], "--plot": ["", str(tmp_path)]}[option]
    for value in target:
        assert cli.main(["sweep", "sweep-homogeneous", option, value, "--jobs", "1", "--quiet"]) == 2
        _one_line(capsys.readouterr().err, option)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]


def test_stale_temporary_files_of_a_killed_write_are_removed(tmp_path, capsys):
    target = tmp_path / "results.npz"
    stale = tmp_path / ".tmp-results-ab12cd_e.npz"  # what a SIGKILL during a write leaves
    fresh = tmp_path / ".tmp-results-zz99yy88.npz"  # another process writing right now
    foreign = [tmp_path / ".tmp-other-ab12cd_e.npz", tmp_path / ".tmp-results-notours.npz", tmp_path / "results.tmp"]
    link = tmp_path / ".tmp-results-lnk12345.npz"
    for f in [stale, fresh, *foreign]:
        f.write_bytes(b"partial")
    link.symlink_to(foreign[0])
    old = time.time() - 7200
    for f in [stale, *foreign]:
        os.utime(f, (old, old))
    os.utime(link, (old, old), follow_symlinks=False)
    assert cli.main(["run", SCENARIO, "--out", str(target), "--quiet"]) == 0
    assert target.is_file()
    assert not stale.exists()
    assert fresh.exists() and all(f.exists() for f in foreign) and link.is_symlink()
    leftovers = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".tmp-"))
    assert leftovers == sorted([fresh.name, foreign[0].name, foreign[1].name, link.name])
