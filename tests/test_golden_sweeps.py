"""The built-in sweeps' outputs are those of delaysync 0.1 (the goldens in tests/golden/, made before 0.2's redesign).

``sweep NAME --trials 20 --json`` and ``--rerun 7 --json --write-scenario`` for both built-in
sweeps, compared key by key by meaning (tests/golden_compare.py: counts, verdicts, trials, depths
and path delays exactly, bounds, peaks and gains to 1e-9 relative, errors only above the round-off
floor 100·ε·max(peak, 1) of the document's transient peak) apart from timings, the output path
and the version; the written trial scenario is compared as parsed TOML (0.2 writes it with
tomli-w, so the text layout differs, the values must not).

Regenerated deliberately for issue 9: the horizon rule starts from the information horizon
instead of max κ_ir, so trial horizons, final errors, extensions and the worst trial changed
(20 homogeneous trials: extended 4 → 1, worst error 6.4e-9 → 3.2e-11; heterogeneous: extended
3 → 9, worst error 1.0e-6 (0.77 of its bound) → 9.2e-13), and rows gained the columns
``information_horizon`` and ``verdict``; every other number was checked unchanged.

Regenerated deliberately for issue 11: a sweep loads the compiled kernels once per worker and
runs every trial on the compiled engine (before, trials below 2·10⁶ agent-steps ran on numpy), so
final errors that sit at the float64 floor (1e-11 .. 1e-16, a few ε times the transient peak)
changed in their leading digits: worst errors 3.2e-11 → 5.8e-11 (homogeneous) and 9.224e-13 →
9.219e-13 (heterogeneous), trial 7's final errors 8.0e-14 → 4.1e-14 and 1.9e-16 → 4.6e-16. Only
those four values were replaced; every verdict, horizon, extension and other number is unchanged.

Issue 16: those four values lie below their documents' round-off floors (e.g. 9.2e-13 against a
floor of 9.3e-13 for a peak of 41.7), so they are now compared as "below the floor" and the goldens
hold on the numpy engine as on the compiled one, and on any numpy/BLAS build; a fresh install
(numpy 2.4.6, numba 0.68.1) had failed at 1e-9 relative on ``worst_error`` 9.2193e-13 vs 9.2165e-13.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from delaysync.cli import main

from golden_compare import diff

GOLDEN = Path(__file__).parent / "golden"
IGNORED = {"out", "version", "seconds", "trial_seconds", "wall_seconds", "trials_per_second"}


def _diff(old, new) -> list[str]:
    return diff(old, new, ignored=IGNORED)


@pytest.fixture(autouse=True)
def scalar_kernels(monkeypatch):
    """The scalar kernels only: the lane kernels give the same bits (compiled.common's notes), and the
    heterogeneous sweep's trials hold four different model subsets, so with lanes it compiled ten kernel
    modules from an empty cache (≈ 400 s of CPU on the 2-core VM) instead of five."""
    monkeypatch.setenv("DELAYSYNC_KERNEL", "scalar")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sweep-homogeneous", "sweep-heterogeneous"])
def test_builtin_sweep_json_is_unchanged(tmp_path, capsys, name):
    rc = main(["sweep", name, "--trials", "20", "--jobs", "1", "--json", "--out", str(tmp_path / "t.csv")])
    new = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert _diff(json.loads((GOLDEN / f"{name}.json").read_text()), new) == []


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sweep-homogeneous", "sweep-heterogeneous"])
def test_builtin_sweep_rerun_and_trial_scenario_are_unchanged(tmp_path, capsys, name):
    scen = tmp_path / "t7.toml"
    rc = main(["sweep", name, "--trials", "20", "--rerun", "7", "--json", "--write-scenario", str(scen)])
    new = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert _diff(json.loads((GOLDEN / f"rerun-{name}.json").read_text()), new) == []
    old_toml = tomllib.loads((GOLDEN / f"rerun-{name}-t7.toml").read_text())
    assert _diff(old_toml, tomllib.loads(scen.read_text())) == []
