"""Issue 10, items 3 and 6: every number goes through one checker that names its field.

On delaysync 0.1 integers beyond int64 gave tracebacks or exit 1 (IndexError, OverflowError),
`B = [["1"]]` ran, a weight that is no number gave a numpy TypeError as its message, and labels
1 and "1" made two agents share one JSON key.
"""

from __future__ import annotations

import json
import tomllib
from importlib import resources

import pytest
import tomli_w

from delaysync.cli import main

BIG = [2**64, 10**30, -(2**63) - 1]


def _builtin(kind: str, name: str) -> dict:
    return tomllib.loads((resources.files("delaysync") / "builtin" / kind / f"{name}.toml").read_text())


def _set(doc, path, value):
    cur = doc
    for p in path[:-1]:
        cur = cur[p]
    cur[path[-1]] = value


def _generated(doc: dict) -> dict:
    doc["network"] = {"generator": "kary", "agents": 7, "branching": 2, "delay": 1, "root_delay": 1}
    return doc


def _one_line(err: str, field: str) -> None:
    assert err.count("\n") == 1 and err.startswith("delaysync: error: ") and "Traceback" not in err, err
    assert field in err, err


SCENARIO_FIELDS = [
    ("paper-ex1-case1", ("agent", "A", 0, 0), "agent.A", "run"),
    ("paper-ex1-case1", ("agent", "B", 0, 0), "agent.B", "check"),
    ("paper-ex1-case1", ("exosystem", "x0", 0), "exosystem.x0", "run"),
    ("paper-ex1-case1", ("network", "edges", 0, "delay"), "network.edges[0].delay", "run"),
    ("paper-ex1-case1", ("network", "edges", 0, "weight"), "network.edges[0].weight", "run"),
    ("paper-ex1-case1", ("network", "root_delay"), "network.root_delay", "run"),
    ("paper-ex1-case1", ("simulation", "tolerance"), "simulation.tolerance", "run"),
    ("paper-ex1-case1", ("simulation", "steps"), "simulation.steps", "run"),
    ("paper-ex1-case1", ("protocol", "K", 0, 0), "protocol.K", "design"),
    ("gen", ("network", "agents"), "network.agents", "run"),
    ("gen", ("network", "branching"), "network.branching", "run"),
    ("paper-ex1-case3", ("simulation", "initial_scale"), "simulation.initial_scale", "run"),
    ("paper-ex2-case1", ("protocol", "n_q"), "protocol.n_q", "design"),
]


def _scenario(name: str) -> dict:
    return _generated(_builtin("scenarios", "paper-ex1-case1")) if name == "gen" else _builtin("scenarios", name)


#: float fields: a huge integer is a valid (if odd) float there, so only non-numbers and negatives are hostile
FLOAT_FIELDS = ("simulation.tolerance", "network.edges[0].weight", "simulation.initial_scale")
VALUES = {"2^64": 2**64, "1e30": 10**30, "-2^63-1": -(2**63) - 1, "str1": "1", "strx": "x", "list": [1.0]}
HOSTILE = [
    pytest.param(*f, v, id=f"{f[2]}-{vid}")
    for f in SCENARIO_FIELDS
    for vid, v in VALUES.items()
    if not (f[2] in FLOAT_FIELDS and vid in ("2^64", "1e30"))
]


def _run_doc(tmp_path, capsys, doc, cmd):
    f = tmp_path / "s.toml"
    f.write_text(tomli_w.dumps(doc))
    args = [cmd, str(f), "--json"] + (["--engine", "numpy", "--quiet"] if cmd == "run" else [])
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(("name", "path", "field", "cmd", "value"), HOSTILE)
def test_a_hostile_number_is_one_line_naming_its_field(tmp_path, capsys, name, path, field, cmd, value):
    doc = _scenario(name)
    _set(doc, path, value)
    code, out, err = _run_doc(tmp_path, capsys, doc, cmd)
    assert code == 2, (code, out[:200], err)
    _one_line(err, field)


@pytest.mark.parametrize("value", [2**64, 10**30], ids=["2^64", "1e30"])
@pytest.mark.parametrize("field", FLOAT_FIELDS)
def test_a_huge_integer_is_a_valid_float_field(tmp_path, capsys, field, value):
    """1.8e19 or 1e30 is a positive float: the run is made and judged, and says what it was given."""
    name, path, _, cmd = next(f for f in SCENARIO_FIELDS if f[2] == field)
    doc = _scenario(name)
    _set(doc, path, value)
    code, out, err = _run_doc(tmp_path, capsys, doc, cmd)
    res = json.loads(out)
    # nothing on stderr but, where the weights make the design fragile, the string-stability line
    stray = [ln for ln in err.splitlines() if not ln.startswith("delaysync: warning: the design is not string-stable")]
    assert code in (0, 1) and stray == [], err
    if field == "simulation.tolerance":  # a bound of ~1e30: every finite error is below it
        assert code == 0 and res["tolerance"] == float(value) and res["synchronized"] is True
    elif field == "simulation.initial_scale":
        # states of size 1e19..1e30: judged like any run, never claimed beyond what the numbers show —
        # either not synchronized, or synchronized only where the bound held for the whole window
        assert (code == 1 and res["synchronized"] is False) or (
            code == 0
            and res["verdict"] == "synchronized"
            and res["settling_step"] + res["settling_window"] <= 2 * res["steps"]
        )
    else:  # a weight of 1e19..1e30: c = a/(2 + a) rounds to 1, still a valid protocol that synchronizes
        assert code == 0 and res["synchronized"] is True


SWEEP_FIELDS = ["agents", "branching", "root_delay", "delay", "initial_scale"]


SWEEP_HOSTILE = [
    pytest.param(key, v, id=f"{key}-{vid}")
    for key in SWEEP_FIELDS
    for vid, v in (("2^64", 2**64), ("1e30", 10**30), ("str1", "1"))
    if not (key == "initial_scale" and vid != "str1")  # a float range: 1.8e19 is a valid scale
]


@pytest.mark.parametrize(("key", "value"), SWEEP_HOSTILE)
def test_sweep_ranges_refuse_hostile_numbers(tmp_path, capsys, key, value):
    doc = _builtin("sweeps", "sweep-homogeneous")
    doc["trials"] = 2
    doc["ranges"][key] = [doc["ranges"][key][0], value]
    f = tmp_path / "w.toml"
    f.write_text(tomli_w.dumps(doc))
    assert main(["sweep", str(f), "--json", "--jobs", "1", "--quiet", "--out", str(tmp_path / "t.csv")]) == 2
    _one_line(capsys.readouterr().err, f"ranges.{key}")


@pytest.mark.parametrize("value", [2**64, 10**30], ids=["2^64", "1e30"])
def test_a_huge_initial_scale_range_is_a_valid_float_range(value):
    """The sweep accepts it as the float it is (its runs overflow and are reported as null, tested elsewhere)."""
    from delaysync.sweep import parse_sweep

    doc = _builtin("sweeps", "sweep-homogeneous")
    doc["ranges"]["initial_scale"] = [doc["ranges"]["initial_scale"][0], value]
    sweep = parse_sweep(tomli_w.dumps(doc))
    assert {r.initial_scale[1] for r in sweep.ranges.values()} == {float(value)}  # every generator's range


@pytest.mark.parametrize("steps", [str(2**64), str(10**30)])
def test_cli_integers_beyond_int64_are_refused(capsys, steps):
    assert main(["run", "paper-ex1-case1", "--steps", steps, "--json"]) == 2
    _one_line(capsys.readouterr().err, "--steps")


@pytest.mark.parametrize("value", [[["1"]], [["1.0"]], [[" 2 "]]])
def test_string_numerals_are_not_matrix_entries(tmp_path, capsys, value):
    doc = _builtin("scenarios", "paper-ex1-case1")
    doc["agent"]["B"] = value + [[1.0], [0.0]]  # B is 3×1: one string row among numbers
    f = tmp_path / "s.toml"
    f.write_text(tomli_w.dumps(doc))
    assert main(["run", str(f), "--json", "--engine", "numpy", "--quiet"]) == 2
    _one_line(capsys.readouterr().err, "agent.B")


def test_labels_that_are_equal_as_text_are_refused(tmp_path, capsys):
    doc = _builtin("scenarios", "paper-ex1-case1")
    doc["network"]["edges"] = [{"parent": 1, "child": 2, "delay": 3}, {"parent": 1, "child": "1", "delay": 2}]
    f = tmp_path / "s.toml"
    f.write_text(tomli_w.dumps(doc))
    assert main(["run", str(f), "--json", "--engine", "numpy", "--quiet"]) == 2
    err = capsys.readouterr().err
    _one_line(err, "network")
    assert "1 and '1'" in err


def test_the_python_api_refuses_colliding_labels_too():
    from delaysync import Tree
    from delaysync.errors import NetworkError

    with pytest.raises(NetworkError, match="same as text"):
        Tree.from_edges([(1, 2), (2, "2")], root=1)
    Tree.from_edges([(1, 2), (2, "b")], root=1)  # mixed types are fine while distinct as text


@pytest.mark.parametrize("key", ["settle_base", "settle_per_depth"])
def test_a_horizon_rule_beyond_any_run_is_refused(tmp_path, capsys, key):
    """Found by tests/test_fuzz.py: settle_per_depth = 1e308 made the horizon inf (OverflowError, exit 3)."""
    doc = _builtin("sweeps", "sweep-homogeneous")
    doc["trials"] = 2
    doc["simulation"][key] = 1e308
    f = tmp_path / "w.toml"
    f.write_text(tomli_w.dumps(doc))
    assert main(["sweep", str(f), "--json", "--jobs", "1", "--quiet", "--out", str(tmp_path / "t.csv")]) == 2
    _one_line(capsys.readouterr().err, f"simulation.{key}")


def test_a_matrix_entry_whose_products_overflow_is_refused(tmp_path, capsys):
    """Found by tests/test_fuzz.py: protocol.target.A = 1e308 overflowed in a norm (RuntimeWarning, exit 3)."""
    doc = _builtin("scenarios", "paper-ex2-case1")
    doc["protocol"]["target"]["A"][0][1] = 1e308
    f = tmp_path / "s.toml"
    f.write_text(tomli_w.dumps(doc))
    assert main(["run", str(f), "--json", "--engine", "numpy", "--quiet"]) == 2
    _one_line(capsys.readouterr().err, "protocol.target.A")


def test_an_entry_near_the_underflow_limit_designs_without_a_warning(tmp_path, capsys):
    """Found by tests/test_fuzz.py: models[0].A = 1e-300 broke scipy's DARE balancing (cast warning, exit 3)."""
    doc = _builtin("scenarios", "paper-ex2-case1")
    doc["models"][0]["A"][1][3] = 1e-300
    f = tmp_path / "s.toml"
    f.write_text(tomli_w.dumps(doc))
    code = main(["run", str(f), "--json", "--engine", "numpy", "--quiet"])  # warnings are errors in the tests
    out, err = capsys.readouterr()
    assert code == 0 and json.loads(out)["synchronized"], err


def test_an_initial_scale_that_overflows_is_a_verdict_not_a_crash(tmp_path, capsys):
    """Found by tests/test_fuzz.py: ranges.initial_scale = 1e308 overflowed drawing the states (warning, exit 3)."""
    doc = _builtin("sweeps", "sweep-homogeneous")
    doc["trials"] = 2
    doc["ranges"]["agents"] = [3, 20]
    doc["ranges"]["initial_scale"] = 1e308
    f = tmp_path / "w.toml"
    f.write_text(tomli_w.dumps(doc))
    assert main(["sweep", str(f), "--json", "--jobs", "1", "--quiet", "--out", str(tmp_path / "t.csv")]) == 1
    s = json.loads(capsys.readouterr().out)
    assert s["synchronized"] == 0 and s["worst_error"] is None
