"""`delaysync run/design/check --json` on the built-in scenarios: unchanged in meaning since the checked-in outputs.

tests/golden/ holds the outputs of v0.1.0 (before the 0.2 restructuring). They are compared by
meaning (tests/golden_compare.py): verdicts, settling steps, path delays and every other integer
or string exactly, bounds, ρ and matrices to 1e-9 relative, errors only above the run's round-off
floor 100·ε·max(peak, 1) (below it their digits depend on the engine's operation order, not on
delaysync). Wall times and the version are not compared.

Extended deliberately: the check goldens gained the key ``string_stability`` (``hop_gain``,
``hop_gain_aligned``, ``growth_per_hop``, ``string_stable``); ``run --json`` adds the keys of
``ADDED`` (not in the goldens, not compared).
"""

import json
from pathlib import Path

import pytest

from delaysync.cli import main

from golden_compare import diff

GOLDEN = Path(__file__).parent / "golden"
SCENARIOS = [f"paper-ex{e}-case{c}" for e in (1, 2) for c in (1, 2, 3)]
IGNORED = {"simulate_seconds", "setup_seconds", "version"}
#: keys that ``run --json`` gained after the goldens (issue 17: the verdict's hint and the labelled estimates)
ADDED = {"steps_needed", "predicted_transient_peak", "prediction_kind"}


@pytest.mark.parametrize("command", ["run", "design", "check"])
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_builtin_outputs_unchanged(command, scenario, capsys):
    code = main([command, scenario, "--json"])
    got = json.loads(capsys.readouterr().out)
    want = json.loads((GOLDEN / f"{command}-{scenario}.json").read_text())
    assert code == 0
    ignored = IGNORED | ADDED if command == "run" else IGNORED
    assert diff(want, got, ignored=ignored) == [], f"{command} {scenario}"
