"""Regression tests for the sweep holes of issue 10 (items 2, 4, 5, 11): each failed on delaysync 0.1."""

from __future__ import annotations

import csv
import json
import tomllib
from itertools import islice

import pytest

from delaysync.cli import main
from delaysync.sweep import MAX_TRIALS, SweepError, parse_sweep
from delaysync.sweep.trials import iter_batches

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
{extra}
"""


def _tiny(tmp_path, name="tiny", trials=4, extra="", file="s.toml"):
    f = tmp_path / file
    f.write_text(TINY.format(name=name, trials=trials, extra=extra), encoding="utf-8")
    return f


def _one_line_error(err: str, *needles: str) -> None:
    assert err.count("\n") == 1 and err.startswith("delaysync: error: ") and "Traceback" not in err, err
    for n in needles:
        assert n in err, err


# ------------------------------------------------------------------ item 2: a name is a name
@pytest.mark.parametrize("name", ["../../escaped", "sub/escaped", "/tmp/escaped-abs", "..", "a\\\\b"])
def test_a_sweep_name_cannot_place_files_outside_the_working_folder(tmp_path, monkeypatch, capsys, name):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    f = _tiny(work, name=name)
    assert main(["sweep", str(f), "--jobs", "1", "--json"]) == 2
    _one_line_error(capsys.readouterr().err, "sweep.name")
    assert sorted(p.name for p in work.iterdir()) == ["s.toml"]
    assert not list(tmp_path.rglob("escaped*"))


def test_a_plain_name_writes_name_csv_in_the_working_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    f = _tiny(tmp_path, name="plain-name", trials=2)
    assert main(["sweep", str(f), "--jobs", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["out"] == "plain-name.csv"
    assert (tmp_path / "plain-name.csv").is_file()


# ------------------------------------------------------------------ item 4: non-finite numbers, huge sweeps
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
@pytest.mark.parametrize("key", ["settle_base", "settle_per_depth"])
def test_non_finite_horizon_rule_is_one_line_bad_input(tmp_path, capsys, key, value):
    f = _tiny(tmp_path, extra=f"[simulation]\n{key} = {value}\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "t.csv"), "--json"]) == 2
    _one_line_error(capsys.readouterr().err, f"simulation.{key}")
    assert not (tmp_path / "t.csv").exists()


def test_overflowing_trials_give_valid_json_with_null(tmp_path, capsys):
    f = _tiny(tmp_path, trials=2, extra="initial_scale = 1e300\n")
    rc = main(["sweep", str(f), "--out", str(tmp_path / "t.csv"), "--json", "--jobs", "1"])
    out = capsys.readouterr().out
    s = json.loads(out)  # strict JSON: no NaN/Infinity tokens either
    assert "Infinity" not in out and "NaN" not in out
    assert rc == 1 and s["synchronized"] == 0 and s["failed"] == [0, 1]
    assert s["worst_error"] is None and s["max_transient_peak"] is None
    with open(tmp_path / "t.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 and all(r["synchronized"] == "false" for r in rows)
    # --rerun of such a trial: valid JSON too
    assert main(["sweep", str(f), "--rerun", "0", "--json"]) == 1
    row = json.loads(capsys.readouterr().out)
    assert row["final_error"] is None and row["synchronized"] is False


def test_huge_trials_are_refused_at_once(tmp_path, capsys):
    f = _tiny(tmp_path)
    assert main(["sweep", str(f), "--trials", str(10**30), "--out", str(tmp_path / "t.csv")]) == 2
    _one_line_error(capsys.readouterr().err, "--trials", str(MAX_TRIALS))
    assert not (tmp_path / "t.csv").exists()
    with pytest.raises(SweepError, match=rf"^sweep\.trials = {MAX_TRIALS + 1} is too large \(at most {MAX_TRIALS}\)$"):
        parse_sweep(TINY.format(name="x", trials=MAX_TRIALS + 1, extra=""))


def test_the_to_do_list_is_generated_lazily():
    ids = (t for t in range(10**30) if t % 2)
    assert list(islice(iter_batches(ids, 3), 2)) == [[1, 3, 5], [7, 9, 11]]


@pytest.mark.parametrize(
    "key,value",
    [
        ("agents", "[3, 9223372036854775808]"),
        ("branching", f"[2, {10**30}]"),
        ("root_delay", f"[0, {2**63}]"),
        ("delay", f"{10**20}"),
    ],
)
def test_range_integers_beyond_int64_are_bad_input(tmp_path, capsys, key, value):
    ranges = {"generator": '"kary"', "agents": "[2, 4]", "delay": "[1, 3]", key: value}
    text = 'base = "paper-ex1-case3"\ntrials = 2\n[ranges]\n' + "".join(f"{k} = {v}\n" for k, v in ranges.items())
    (tmp_path / "k.toml").write_text(text)
    assert main(["sweep", str(tmp_path / "k.toml"), "--out", str(tmp_path / "t.csv")]) == 2
    _one_line_error(capsys.readouterr().err, f"ranges.{key}", "too large")


def test_a_sweep_too_large_for_memory_is_refused_up_front(tmp_path, capsys):
    f = _tiny(tmp_path).read_text().replace("agents = [2, 4]", "agents = [1000000000, 1000000000]")
    (tmp_path / "m.toml").write_text(f)
    assert main(["sweep", str(tmp_path / "m.toml"), "--out", str(tmp_path / "t.csv")]) == 2
    _one_line_error(capsys.readouterr().err, "needs about")
    assert not (tmp_path / "t.csv").exists()


# ------------------------------------------------------------------ item 5: --resume never drops a finished row
def test_resume_with_fewer_trials_keeps_every_finished_row(tmp_path, capsys):
    f = _tiny(tmp_path, trials=6)
    out = tmp_path / "t.csv"
    assert main(["sweep", str(f), "--out", str(out), "--jobs", "1", "--quiet"]) == 0
    # a table as an unordered kill leaves it: trial 1 missing, trials 2..5 finished
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:2] + lines[3:]))
    before = out.read_text()
    capsys.readouterr()
    assert main(["sweep", str(f), "--out", str(out), "--resume", "--trials", "3", "--jobs", "1"]) == 2
    _one_line_error(capsys.readouterr().err, "--trials", "trial 5", "--trials 6")
    assert out.read_text() == before  # all 5 finished rows, untouched
    # resuming with at least as many trials is fine, and adds the missing ones
    assert main(["sweep", str(f), "--out", str(out), "--resume", "--trials", "8", "--jobs", "1", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["trials"] == 8 and s["trials_run_now"] == 3
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["trial"]) for r in rows] == list(range(8))
    new_lines = out.read_text().splitlines(keepends=True)
    assert new_lines[:2] + new_lines[3:7] == lines[:2] + lines[3:]  # the finished rows as they were


# ------------------------------------------------------------------ item 11: what we write is valid TOML
@pytest.mark.parametrize("name", ["del\x7fete", "tab\there", 'quote"d', "ünï-cödé", "bell\x07"])
def test_trial_scenarios_of_any_name_are_valid_toml(tmp_path, capsys, name):
    """A name the sweep accepts writes a trial scenario that is valid TOML and reruns to the same number;
    control characters are refused up front (naming sweep.name)."""
    f = tmp_path / "n.toml"
    f.write_text(
        TINY.format(
            name=name.replace("\\", "\\\\")
            .replace('"', '\\"')
            .replace("\x7f", "\\u007f")
            .replace("\t", "\\t")
            .replace("\x07", "\\u0007"),
            trials=2,
            extra="",
        ),
        encoding="utf-8",
    )
    scen = tmp_path / "trial.toml"
    code = main(["sweep", str(f), "--rerun", "1", "--write-scenario", str(scen), "--json"])
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in name):
        assert code == 2 and "sweep.name" in capsys.readouterr().err
        return
    assert code == 0
    row = json.loads(capsys.readouterr().out)
    d = tomllib.loads(scen.read_text(encoding="utf-8"))
    assert d["name"] == f"{name}-trial-1" and repr(name) in d["description"]
    # the sweep runs every trial compiled: the same engine reruns it bit for bit
    assert main(["run", str(scen), "--json", "--engine", "compiled"]) == 0
    assert json.loads(capsys.readouterr().out)["max_error_final"] == row["final_error"]
