"""`delaysync run/design/check --json` on the built-in scenarios: unchanged since the checked-in outputs.

tests/golden/ holds the outputs of v0.1.0 (before the 0.2 restructuring). Numbers must agree to
1e-9 relative; wall times and the version are not compared.

Extended deliberately for issue 18: the check goldens gained the key ``string_stability``
(``hop_gain``, ``hop_gain_aligned``, ``growth_per_hop``, ``string_stable``); nothing else changed.
"""

import json
import math
from pathlib import Path

import pytest

from delaysync.cli import main

GOLDEN = Path(__file__).parent / "golden"
SCENARIOS = [f"paper-ex{e}-case{c}" for e in (1, 2) for c in (1, 2, 3)]
IGNORED = {"simulate_seconds", "setup_seconds", "version"}
#: keys that ``run --json`` gained after the goldens (issue 17: the verdict's hint and the labelled estimates)
ADDED = {"steps_needed", "predicted_transient_peak", "prediction_kind"}


@pytest.fixture(autouse=True)
def fresh_process(monkeypatch):
    """`delaysync run` starts a fresh process: no compiled kernels loaded yet, whatever earlier tests ran
    (once they are loaded, ``engine="auto"`` takes the compiled engine for runs of any size)."""
    from delaysync.simulation import engines

    monkeypatch.setattr(engines, "compiled_loaded", lambda: False)


def assert_close(want, got, where="") -> None:
    if isinstance(want, dict):
        new = ADDED if where.startswith("run ") and "." not in where else set()
        ok = isinstance(got, dict) and set(want) - IGNORED == set(got) - IGNORED - new
        assert ok, (where, set(want) ^ set(got))
        for k in want:
            if k not in IGNORED:
                assert_close(want[k], got[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(want) == len(got), where
        for i, (w, g) in enumerate(zip(want, got)):
            assert_close(w, g, f"{where}[{i}]")
    elif isinstance(want, float) and not isinstance(want, bool):
        ok = isinstance(got, (int, float)) and math.isclose(want, got, rel_tol=1e-9, abs_tol=1e-12)
        assert ok, (where, want, got)
    else:
        assert want == got, (where, want, got)


@pytest.mark.parametrize("command", ["run", "design", "check"])
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_builtin_outputs_unchanged(command, scenario, capsys):
    code = main([command, scenario, "--json"])
    got = json.loads(capsys.readouterr().out)
    want = json.loads((GOLDEN / f"{command}-{scenario}.json").read_text())
    assert code == 0
    assert_close(want, got, f"{command} {scenario}")
