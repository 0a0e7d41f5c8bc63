"""Property-based fuzzing of the command line: hostile scenario and sweep files.

Each example mutates one leaf (or table) of a built-in scenario or sweep with a hostile value and
runs ``run``/``check``/``design`` (scenarios) or ``sweep`` (sweeps) in-process. The contract
(SPEC §5, §7): exit code in {0, 1, 2}; exit 2 -> exactly one line on stderr, ``delaysync: error:``,
naming the mutated field (or its table), never a traceback; exit 0/1 with --json -> one valid JSON
object on stdout.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import signal
import tomllib

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from delaysync.cli import main

#: Examples per test in the suite (bounded: ~1 minute in all); DELAYSYNC_FUZZ_EXAMPLES=5000 for a campaign.
EXAMPLES = int(os.environ.get("DELAYSYNC_FUZZ_EXAMPLES", "0")) or None

SCENARIOS = ["paper-ex1-case1", "paper-ex1-case2", "paper-ex2-case1", "paper-ex2-case2"]
HOSTILE = [
    0,
    -1,
    1,
    2,
    2**63,
    -(2**63) - 1,
    10**30,
    1e308,
    1e300,
    -1e300,
    float("nan"),
    float("inf"),
    float("-inf"),
    0.5,
    -0.5,
    1e-300,
    True,
    False,
    "",
    "1",
    "x",
    "../../etc",
    "\x7f",
    [],
    [[]],
    [1, 2],
    [[1e308, 1]],
    [["1"]],
    {"a": 1},
    [0, -1],
    [5, 2],
    10**7,
]


def _builtin(name: str) -> dict:
    from importlib import resources

    for folder in ("scenarios", "sweeps"):
        p = resources.files("delaysync") / "builtin" / folder / f"{name}.toml"
        if p.is_file():
            return tomllib.loads(p.read_text())
    raise LookupError(name)


def _leaves(obj, path=()):
    """Every (path, value) in a TOML document, tables and arrays included."""
    yield path, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, path + (i,))


def _set(doc, path, value):
    cur = doc
    for p in path[:-1]:
        cur = cur[p]
    cur[path[-1]] = value


class _Slow(BaseException):
    """Raised by the alarm; a BaseException, so the CLI's internal-error handler does not take it."""


def _alarm(signum, frame):
    raise _Slow


#: A hang guard, not a speed check: generous, because a sweep (or a compiled run) with an empty kernel cache
#: on a loaded 2-core machine spends minutes compiling (the alarm fired inside llvmlite at 60 s).
HANG_SECONDS = 300


def _run(argv, seconds: int = HANG_SECONDS) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(seconds)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code
    except _Slow:
        raise AssertionError(f"{argv} ran over {seconds} s") from None
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return code, out.getvalue(), err.getvalue()


def _vocabulary(doc) -> set[str]:
    """Words an error message may name a field by: every key of the document, model names, node words."""
    words = {"agent", "node", "label", "edge", "tree", "model", "--steps", "--trials", "scenario", "toml"}
    for path, value in _leaves(doc):
        words |= {p.lower() for p in path if isinstance(p, str)}
        if path and path[-1] == "name" and isinstance(value, str):
            words.add(value.lower())
    return words


#: A campaign's log: one exit code per line (DELAYSYNC_FUZZ_LOG=FILE), to count them afterwards.
FUZZ_LOG = os.environ.get("DELAYSYNC_FUZZ_LOG")


def _log(what) -> None:
    if FUZZ_LOG:
        with open(FUZZ_LOG, "a") as fh:
            fh.write(f"{what}\n")


def _check(code, out, err, doc, json_expected=True):
    _log(code)
    assert code in (0, 1, 2), (code, err[-2000:])
    assert "Traceback" not in err, err[-2000:]
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert lines[0].startswith("delaysync: error:"), err
        msg = lines[0].lower()
        assert any(re.search(rf"(?<![\w-]){re.escape(n)}(?![\w-])", msg) for n in _vocabulary(doc)), err
    elif json_expected:
        json.loads(out)


@settings(max_examples=EXAMPLES or 150, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_mutated_scenarios(tmp_path_factory, data):
    name = data.draw(st.sampled_from(SCENARIOS))
    doc = _builtin(name)
    paths = [p for p, _ in _leaves(doc) if p and p[0] not in ("name", "description")]
    path = data.draw(st.sampled_from(paths))
    value = data.draw(st.sampled_from(HOSTILE))
    if path[:2] == ("simulation", "steps") and isinstance(value, int) and 10**5 < value < 2**63:
        value = 10**5  # a legitimate long run, not a hostile one: keep the example fast
    original = tomllib.loads(tomli_w.dumps(doc))
    _set(doc, path, value)
    f = tmp_path_factory.mktemp("fz") / "s.toml"
    try:
        f.write_text(tomli_w.dumps(doc))
    except (TypeError, ValueError):  # the value has no TOML form (nan in a table key, …)
        return
    cmd = data.draw(st.sampled_from(["run", "check", "design"]))
    code, out, err = _run([cmd, str(f), "--json"] + (["--engine", "numpy", "--quiet"] if cmd == "run" else []))
    _check(code, out, err, original)


SWEEPS = ["sweep-homogeneous", "sweep-heterogeneous"]


@settings(max_examples=EXAMPLES or 40, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_mutated_sweeps(tmp_path_factory, data):
    name = data.draw(st.sampled_from(SWEEPS))
    doc = _builtin(name)
    doc["trials"] = 2
    # small trials keep each example fast; a mutation may make them large again
    doc["ranges"]["agents"] = [3, 40]
    doc["ranges"].get("path", {}).pop("agents", None)
    paths = [p for p, _ in _leaves(doc) if p and p[0] not in ("description",)]
    path = data.draw(st.sampled_from(paths))
    value = data.draw(st.sampled_from(HOSTILE))
    if path[-1] == "trials" and isinstance(value, int) and 50 < value < 2**63:
        value = 50
    if path[:1] in (("ranges",), ("simulation",)) and type(value) is int and 10**4 < value < 2**63:
        value = 10**3  # delays, sizes or horizons of 10⁷ are legitimate long sweeps, not hostile ones
    original = tomllib.loads(tomli_w.dumps(doc))
    _set(doc, path, value)
    folder = tmp_path_factory.mktemp("fzs")
    f = folder / "w.toml"
    try:
        f.write_text(tomli_w.dumps(doc))
    except (TypeError, ValueError):
        return
    code, out, err = _run(["sweep", str(f), "--json", "--jobs", "1", "--quiet", "--out", str(folder / "t.csv")])
    _check(code, out, err, original)


# ---------------------------------------------------------------- issue 17: the new classes
#: Hostile [links] values: windows far beyond the horizon, loss at the edge, huge seeds, patterns.
LINKS_HOSTILE = [
    {"jitter": [0, 65536]},
    {"jitter": [0, 2**20], "loss": 0.999},
    {"jitter": 2**20},
    {"jitter": [2**20, 2**20 + 1]},
    {"jitter": [0, 3], "loss": 0.999999, "seed": 2**63 - 1},
    {"jitter_pattern": [0, 2**20, 1]},
    {"jitter_pattern": [0] * 1000 + [7]},
    {"loss": 1.0},
    {"loss": -0.0, "seed": 0},
    {"jitter": [3, 1]},
    {"jitter": [0, 1], "seed": -1},
    {"jitter": [0, 1], "extra": 1},
]


@settings(max_examples=EXAMPLES or 10, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_links_extremes(tmp_path_factory, data):
    doc = _builtin(data.draw(st.sampled_from(["paper-ex1-case1", "paper-ex2-case1"])))
    doc["links"] = dict(data.draw(st.sampled_from(LINKS_HOSTILE)))
    doc["simulation"]["steps"] = data.draw(st.sampled_from([0, 1, 30, 300]))
    original = tomllib.loads(tomli_w.dumps(doc))
    f = tmp_path_factory.mktemp("fzl") / "s.toml"
    f.write_text(tomli_w.dumps(doc))
    cmd = data.draw(st.sampled_from(["run", "check"]))
    code, out, err = _run([cmd, str(f), "--json"] + (["--engine", "numpy", "--quiet"] if cmd == "run" else []))
    _check(code, out, err, original)


#: Extreme entries for a generic controller's matrices (|entry| ≤ 1e100 is allowed).
GENERIC_HOSTILE = [1e100, -1e100, 1e-300, 1e99, 0.0, 1e50, -1e-320]


def _generic_doc(data) -> dict:
    doc = _builtin("paper-ex1-case1")
    rng_vals = [data.draw(st.sampled_from(GENERIC_HOSTILE)) for _ in range(4)]
    n = 3
    Ac = [[0.5 if i == j else 0.0 for j in range(n)] for i in range(n)]
    eye = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    zero = [[0.0] * n for _ in range(n)]
    gen = {
        "kind": "generic",
        "Ac": Ac,
        "B1": [[1.0]] * n,
        "B2": zero,
        "Bz": [r[:] for r in zero],
        "Fc": [[0.1, 0.0, 0.0]],
    }
    gen["Hc"] = eye
    for v in rng_vals:
        key = data.draw(st.sampled_from(["Ac", "B1", "B2", "Fc", "Hc"]))
        i = data.draw(st.integers(0, len(gen[key]) - 1))
        j = data.draw(st.integers(0, len(gen[key][i]) - 1))
        gen[key][i][j] = v
    doc["protocol"] = gen
    return doc


@pytest.mark.slow  # ~2 s an example (check --all-networks on non-separable loops); campaigns run it
@settings(max_examples=EXAMPLES or 10, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_generic_extremes(tmp_path_factory, data, capfd):
    doc = _generic_doc(data)
    original = tomllib.loads(tomli_w.dumps(doc))
    f = tmp_path_factory.mktemp("fzg") / "s.toml"
    f.write_text(tomli_w.dumps(doc))
    cmd = data.draw(st.sampled_from(["run", "check", "design"]))
    extra = ["--engine", "numpy", "--quiet", "--steps", "60"] if cmd == "run" else []
    if cmd == "check" and data.draw(st.booleans()):
        extra = ["--all-networks"]
    code, out, err = _run([cmd, str(f), "--json"] + extra)
    _check(code, out, err, original)
    assert "Warning" not in err and "warn" not in capfd.readouterr().err.lower(), err


def _api_objects():
    import numpy as np

    import delaysync as ds

    sc = ds.load_scenario("paper-ex1-case1")
    P = sc.design()
    r = ds.simulate(sc.tree, P, sc.exosystem, 20, engine="numpy", keep_state=True)
    return sc, P, r, np


_WRONG = [None, 0, -1, 1.5, "x", [], [1, 2, 3], {"a": 1}, object(), float("nan"), True]


@settings(max_examples=EXAMPLES or 40, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_api_types(data):
    """Every public entry point given a wrong object raises DelaysyncError or TypeError, never deeper errors."""
    import dataclasses

    import delaysync as ds
    from delaysync.errors import DelaysyncError
    from delaysync.plotting import plot_result

    sc, P, r, np = _api_objects()
    bad = data.draw(
        st.one_of(
            st.sampled_from(_WRONG),
            st.integers(),
            st.floats(allow_nan=True, allow_infinity=True),
            st.text(max_size=3),
            st.lists(st.one_of(st.floats(), st.integers(), st.text(max_size=1)), max_size=4),
            st.lists(st.lists(st.floats(), max_size=3), max_size=3),
            st.complex_numbers(),
        )
    )
    which = data.draw(st.sampled_from(range(12)))
    calls = [
        lambda: ds.simulate(bad, P, sc.exosystem, 10),
        lambda: ds.simulate(sc.tree, bad, sc.exosystem, 10),
        lambda: ds.simulate(sc.tree, P, bad, 10),
        lambda: ds.simulate(sc.tree, P, sc.exosystem, bad),
        lambda: ds.simulate(sc.tree, P, sc.exosystem, 10, initial=bad),
        lambda: ds.certify(bad, P),
        lambda: ds.certify(sc.tree, bad),
        lambda: plot_result(bad, sc.tree),
        lambda: ds.random_tree(5, seed=bad),
        lambda: ds.Agent(bad, [[1.0]], [[1.0]]),
        lambda: ds.simulate(sc.tree, P, sc.exosystem, 40, resume_from=bad),
        lambda: ds.simulate(
            sc.tree,
            P,
            sc.exosystem,
            40,
            resume_from=dataclasses.replace(
                r.engine_state,
                **{data.draw(st.sampled_from(["W", "parents", "history", "max_error", "step", "engine"])): bad},
            ),
        ),  # fmt: skip
    ]
    try:
        calls[which]()
        _log("api-ok")
    except (DelaysyncError, TypeError):
        _log("api-refused")
