import json
import subprocess
import sys

import numpy as np
import pytest

from delaysync.cli import main


def run_cli(*args, capsys=None):
    code = main(list(args))
    out = capsys.readouterr() if capsys else None
    return code, out


def test_run_json_and_out(tmp_path, capsys):
    out = tmp_path / "r.npz"
    code, o = run_cli("run", "paper-ex1-case3", "--json", "--out", str(out), capsys=capsys)
    assert code == 0
    d = json.loads(o.out)  # exactly one JSON object
    for key in (
        "scenario",
        "agents",
        "steps",
        "protocol",
        "max_error_final",
        "errors_final",
        "synchronized",
        "settling_step",
        "tolerance",
        "simulate_seconds",
    ):
        assert key in d
    assert d["agents"] == 10 and d["synchronized"] is True and d["max_error_final"] < 1e-12
    z = np.load(out)
    assert z["errors"].shape == (201, 10)
    labels = list(z["labels"])
    pd = dict(zip(labels, z["path_delays"]))
    for j, lab in enumerate(labels):
        assert np.all(np.isnan(z["errors"][: pd[lab], j])) and not np.any(np.isnan(z["errors"][pd[lab] :, j]))
    assert z["states"].shape == (201, 10, 3)
    assert "paper-ex1-case3" in str(z["scenario"])


def test_run_plot_steps_seed(tmp_path, capsys):
    png = tmp_path / "f.png"
    code, o = run_cli(
        "run", "paper-ex1-case1", "--plot", str(png), "--steps", "120", "--seed", "5", "--json", capsys=capsys
    )
    assert code == 0 and png.stat().st_size > 10_000
    d = json.loads(o.out)
    assert d["steps"] == 120 and d["seed"] == 5


def test_not_synchronized_exits_1(capsys):
    code, o = run_cli("run", "paper-ex1-case3", "--steps", "20", capsys=capsys)
    assert code == 1


def test_design_check_examples_show(capsys):
    code, o = run_cli("design", "paper-ex1-case2", "--json", capsys=capsys)
    d = json.loads(o.out)
    assert code == 0 and set(d["generic"]) == {"Ac", "B1", "B2", "Bz", "Fc", "Hc"}
    assert np.allclose(d["K"], [[0.0695, 1.7625, 1.2051]])
    code, o = run_cli("check", "paper-ex1-case3", "--json", capsys=capsys)
    d = json.loads(o.out)
    assert code == 0 and d["conditions_met"] and d["rho_A_minus_BK"] < 1 and d["rho_network"] < 1
    code, o = run_cli("check", "paper-ex1-case3", capsys=capsys)
    assert "rho(A - BK)" in o.out and "certificate" in o.out
    code, o = run_cli("examples", capsys=capsys)
    assert all(f"paper-ex1-case{i}" in o.out for i in (1, 2, 3))
    code, o = run_cli("show", "paper-ex1-case1", capsys=capsys)
    assert o.out.startswith('name = "paper-ex1-case1"')


BASE = """
name = "t"
[exosystem]
x0 = [0.3, 0.1, 0.1]
[agent]
A = [[0.5, 1.0, 1.0], [0.0, 0.8660254037844386, -0.5], [0.0, 0.5, 0.8660254037844386]]
B = [[1.0], [1.0], [0.0]]
C = [[1.0, 0.0, 1.0]]
[network]
root = 1
root_delay = 2
edges = [ { parent = 1, child = 2, delay = 2, protocol_delay = 3 }, { parent = 1, child = 3, delay = 1 } ]
[simulation]
steps = 150
"""


def _variant(old, new):
    assert old in BASE
    return BASE.replace(old, new)


BAD = [
    (_variant("steps = 150", "steps = 150\nstepz = 3"), r"simulation: unknown key\(s\) 'stepz'"),
    (_variant("[network]", "[network]\nfoo = 1"), r"network: unknown key\(s\) 'foo'"),
    (_variant("child = 3, delay = 1", "child = 2, delay = 1"), r"link 1 → 2 is listed twice"),
    (
        _variant(
            "{ parent = 1, child = 3, delay = 1 }",
            "{ parent = 1, child = 3, delay = 1 }, { parent = 2, child = 3, delay = 1 }",
        ),
        r"node 3 has two parents \(1 and 2\)",
    ),
    (_variant("child = 3, delay = 1", "child = 1, delay = 1"), r"self-loop at node 1"),
    (
        _variant("{ parent = 1, child = 3, delay = 1 }", "{ parent = 3, child = 1, delay = 1 }"),
        r"root: node 1 has a parent",
    ),
    (_variant("{ parent = 1, child = 3, delay = 1 }", "{ parent = 4, child = 3, delay = 1 }"), r"unreachable"),
    (
        _variant(
            "{ parent = 1, child = 3, delay = 1 }",
            "{ parent = 2, child = 3, delay = 1 }, { parent = 3, child = 2, delay = 1 }",
        ),
        r"two parents|cycle",
    ),
    (_variant("child = 3, delay = 1", "child = 3, delay = -1"), r"delay .*link 1 → 3.* must be ≥ 0"),
    (_variant("child = 3, delay = 1", "child = 3, delay = 1.5"), r"delay .*link 1 → 3.* must be an integer"),
    (_variant("child = 3, delay = 1", "child = 3, delay = 1, weight = 0"), r"weight .*link 1 → 3.* positive"),
    (_variant("root_delay = 2", "root_delay = -2"), r"network.root_delay must be ≥ 0"),
    (_variant("B = [[1.0], [1.0], [0.0]]", "B = [[1.0], [1.0]]"), r"agent\.B has 2 rows, expected 3"),
    (_variant("C = [[1.0, 0.0, 1.0]]", "C = [[1.0, 0.0]]"), r"agent\.C has 2 columns, expected 3"),
    (_variant("A = [[0.5, 1.0, 1.0]", "A = [[1.5, 1.0, 1.0]"), r"agent\.A has eigenvalues outside"),
    (_variant("B = [[1.0], [1.0], [0.0]]", "B = [[0.0], [0.0], [0.0]]"), r"\(agent\.A, agent\.B\) is not stabil"),
    (_variant("C = [[1.0, 0.0, 1.0]]", "C = [[0.0, 0.0, 0.0]]"), r"\(agent\.A, agent\.C\) is not detectable"),
    (_variant("x0 = [0.3, 0.1, 0.1]", "x0 = [0.3, 0.1]"), r"exosystem\.x0 has 2 entries"),
    (
        _variant("x0 = [0.3, 0.1, 0.1]", "x0 = [0.3, 0.1, 0.1]\nA = [[1.0, 0, 0], [0, 1, 0], [0, 0, 1]]"),
        r"exosystem\.A differs from agent\.A",
    ),
    (BASE + "[protocol]\nK = [[0.0, 0.0, 0.0]]\n", r"protocol\.K is not Schur stable: spectral radius"),
    (BASE + '[protocol]\nkind = "magic"\n', r"protocol\.kind must be one of"),
    (
        _variant("steps = 150", 'steps = 150\ninitial = { "9" = [1.0, 2.0, 3.0] }'),
        r"simulation\.initial: node '9' is not in the network",
    ),
    (_variant("steps = 150", 'steps = 150\ninitial = { "1" = [1.0, 2.0] }'), r"simulation\.initial\['1'\]"),
    (_variant("steps = 150", "steps = -5"), r"simulation\.steps must be ≥ 0"),
    (_variant("steps = 150", 'steps = 150\nhistory = "past"'), r"simulation\.history"),
    ("name = 'x'\n[agent\n", r"invalid TOML"),
    ('protocol = "abc"\n' + BASE, r"protocol must be a table"),
    (_variant("steps = 150", 'steps = 150\ninitial = { "1" = ["a", 1, 2] }'), r"simulation\.initial\['1'\]"),
    (_variant("steps = 150", 'steps = 150\ninitial = { "1" = [[1, 2], [3]] }'), r"simulation\.initial\['1'\]"),
    (_variant("child = 3, delay = 1", "child = 3, delay = 99999999999999999"), r"delay .*too large"),
    (_variant("parent = 1, child = 3", "parent = [1], child = 3"), r"edges\[1\]\.parent: node label must be"),
    (BASE + '[protocol]\nkind = ["a"]\n', r"protocol\.kind must be one of"),
    (
        BASE + '[protocol]\nmethod = "place"\npoles_K = "x"\npoles_H = [0.1, 0.2, 0.3]\n',
        r"protocol\.poles_K must be a list of numbers",
    ),
    (_variant("B = [[1.0], [1.0], [0.0]]", "B = [[true], [1.0], [0.0]]"), r"agent\.B must hold numbers, not booleans"),
    (_variant("steps = 150", "steps = 150\ntolerance = inf"), r"simulation\.tolerance"),
    (_variant("steps = 150", "steps = 150\ninitial_scale = inf"), r"simulation\.initial_scale"),
    (BASE.replace("[agent]", "[agnet]"), r"unknown key\(s\) 'agnet'"),
]


@pytest.mark.parametrize("text, pattern", BAD)
def test_bad_input_exit_2_one_line_naming_the_field(tmp_path, capsys, text, pattern):
    import re

    f = tmp_path / "s.toml"
    f.write_text(text)
    code, o = run_cli("run", str(f), "--json", capsys=capsys)
    assert code == 2
    err = o.err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err and err.startswith("delaysync: error: ")
    assert re.search(pattern, err), err
    assert o.out == ""


def test_bad_cli_arguments_and_files(tmp_path, capsys):
    code, o = run_cli("run", str(tmp_path / "nope.toml"), capsys=capsys)
    assert code == 2 and "not found" in o.err
    code, o = run_cli("run", "no-such-scenario", capsys=capsys)
    assert code == 2 and "neither a file nor a built-in" in o.err
    code, o = run_cli("show", "nope", capsys=capsys)
    assert code == 2 and "no built-in scenario 'nope'" in o.err
    code, o = run_cli("run", "paper-ex1-case1", "--out", str(tmp_path / "x.csv"), capsys=capsys)
    assert code == 2 and "--out" in o.err
    code, o = run_cli("run", "paper-ex1-case1", "--plot", str(tmp_path / "missing" / "f.png"), capsys=capsys)
    assert code == 2 and "--plot" in o.err
    with pytest.raises(SystemExit) as exc:
        main(["run", "paper-ex1-case1", "--steps", "abc"])
    assert exc.value.code == 2


def test_out_is_written_whole_or_not_at_all(tmp_path, capsys, monkeypatch):
    out = tmp_path / "r.npz"
    out.write_bytes(b"old")
    import delaysync.io.npz as npz

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(npz.np, "savez_compressed", boom)
    code, o = run_cli("run", "paper-ex1-case1", "--out", str(out), capsys=capsys)
    assert code == 2 and out.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.npz"]  # no temporary left behind


def test_console_script_runs_as_module():
    r = subprocess.run(
        [sys.executable, "-m", "delaysync", "run", "paper-ex1-case2", "--json"], capture_output=True, text=True
    )
    assert r.returncode == 0 and json.loads(r.stdout)["synchronized"]


def test_a_run_too_large_for_memory_is_refused_up_front(tmp_path, capsys, monkeypatch):
    from delaysync.io import scenario as scenario_module

    def no_tree(*args, **kwargs):  # the refusal must come from the size alone, before any tree exists
        raise AssertionError("a 10⁹-agent tree was built before the memory check")

    monkeypatch.setattr(scenario_module, "generate", no_tree)
    f = tmp_path / "huge.toml"
    f.write_text(
        _variant(
            """root = 1
root_delay = 2
edges = [ { parent = 1, child = 2, delay = 2, protocol_delay = 3 }, { parent = 1, child = 3, delay = 1 } ]""",
            'generator = "path"\nagents = 1000000000\ndelay = [1, 10]',
        )
    )
    code, o = run_cli("run", str(f), capsys=capsys)
    assert code == 2 and "needs about" in o.err and "GiB" in o.err, o.err
    assert o.err.count("\n") == 1 and "Traceback" not in o.err


def test_h_is_refused_for_full_state_coupling(tmp_path, capsys):
    f = tmp_path / "fs.toml"
    f.write_text(
        _variant("C = [[1.0, 0.0, 1.0]]", "C = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]")
        + "[protocol]\nH = [[1.0], [0.0], [0.0]]\n"
    )
    code, o = run_cli("run", str(f), capsys=capsys)
    assert code == 2 and "full-state coupling (Protocol 1) has no observer" in o.err


def test_overflowing_run_is_not_synchronized_and_json_stays_valid(tmp_path, capsys):
    f = tmp_path / "big.toml"
    f.write_text(_variant("x0 = [0.3, 0.1, 0.1]", "x0 = [1e308, 1e308, 1e308]"))
    code, o = run_cli("run", str(f), "--json", capsys=capsys)
    d = json.loads(o.out)
    assert code == 1 and d["synchronized"] is False and "overflowed" in d["message"]
    assert o.err == ""


def test_negative_seed_is_bad_input(capsys):
    code, o = run_cli("run", "paper-ex1-case1", "--seed", "-1", capsys=capsys)
    assert code == 2 and "--seed" in o.err


def test_out_holds_the_resolved_run(tmp_path, capsys):
    out = tmp_path / "r.npz"
    code, o = run_cli("run", "paper-ex1-case2", "--steps", "50", "--seed", "3", "--out", str(out), capsys=capsys)
    z = np.load(out)
    r = json.loads(str(z["resolved"]))
    assert r["steps"] == 50 and r["seed"] == 3 and z["errors"].shape == (51, 5)
    assert list(z["delay"]) == [2, 2, 4, 1, 2] and list(z["protocol_delay"])[1:] == [2, 5, 2, 2]
    import stat

    assert stat.S_IMODE(out.stat().st_mode) & 0o044  # readable like a normally created file


@pytest.mark.parametrize("exc", [TypeError("unsupported operand"), RuntimeError("boom"), IndexError("index 3")])
def test_a_bug_is_exit_3_one_line_and_the_traceback_only_with_debug(monkeypatch, capsys, exc):
    from delaysync.io.scenario import Scenario

    def broken(self):
        raise exc

    monkeypatch.setattr(Scenario, "design", broken)
    code, o = run_cli("check", "paper-ex1-case1", "--json", capsys=capsys)
    assert code == 3 and o.out == ""
    err = o.err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("delaysync: internal error (") and type(exc).__name__ in err and "--debug" in err
    for argv in (["check", "paper-ex1-case1", "--debug"], ["--debug", "check", "paper-ex1-case1"]):
        code, o = run_cli(*argv, capsys=capsys)
        assert code == 3 and "Traceback (most recent call last)" in o.err and "in broken" in o.err


def test_bad_input_stays_exit_2_with_debug(capsys):
    code, o = run_cli("run", "no-such-scenario", "--debug", capsys=capsys)
    assert code == 2 and o.err.count("\n") == 1 and "Traceback" not in o.err


@pytest.mark.parametrize(
    "argv, option",
    [
        (["run", "paper-ex1-case1", "--steps", str(10**30)], "--steps"),
        (["run", "paper-ex1-case1", "--seed", str(2**64)], "--seed"),
        (["sweep", "sweep-homogeneous", "--trials", "3", "--rerun", str(10**30)], "--rerun"),
        (["sweep", "sweep-homogeneous", "--trials", str(10**30)], "--trials"),
    ],
)
def test_huge_integer_options_are_bad_input(capsys, argv, option):
    code, o = run_cli(*argv, capsys=capsys)
    assert code == 2 and o.err.count("\n") == 1 and option in o.err and "Traceback" not in o.err


def test_an_unwritable_output_is_bad_input_naming_the_option(tmp_path, capsys, monkeypatch):
    import delaysync.io.files as files

    def no_space(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.tempfile, "mkstemp", no_space)
    code, o = run_cli("run", "paper-ex1-case1", "--plot", str(tmp_path / "f.png"), capsys=capsys)
    assert code == 2 and "--plot" in o.err and "No space left on device" in o.err
    assert list(tmp_path.iterdir()) == []
