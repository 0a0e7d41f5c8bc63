"""Issue 9 through the command line: a verdict no longer run can overturn, and round-off honesty.

The three cases of the issue (one link with κ̂ = 300; a path whose κ̂ = 100 add up beyond T;
the same path with Protocol 3 on the Example 2 agents) are written as scenario files and run at
a short and a long horizon. The short run must exit 1 and name the agent, the channel and the
step at which it delivers; the long one must exit 0. That the short run's error really jumps
later is checked on the long run itself, independently of the verdict code.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from delaysync import path_tree, simulate
from delaysync.cli import main
from delaysync.io.scenario import builtin_text, load_scenario


def _scenario(tmp_path, base: str, name: str, network: str) -> str:
    text = builtin_text(base)
    a, b = text.index("[network]"), text.index("[protocol]")
    text = text[:a] + "[network]\n" + network + "\n\n" + text[b:]
    text = text.replace(f'name = "{base}"', f'name = "{name}"', 1)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return str(path)


LINK = "root = 1\nroot_delay = 0\nedges = [ { parent = 1, child = 2, delay = 1, protocol_delay = 300 } ]"
PATH = (
    "root = 1\nroot_delay = 1\nedges = [ { parent = 1, child = 2, delay = 1, protocol_delay = 100 }, "
    "{ parent = 2, child = 3, delay = 1, protocol_delay = 100 } ]"
)
CASES = {
    # name: (base scenario, network, short T, long T, agent, k at which its protocol channel delivers)
    "link-kh300": ("paper-ex1-case1", LINK, 200, 1000, 2, 300),
    "path-kh100": ("paper-ex1-case1", PATH, 199, 800, 3, 201),
    "path-kh100-protocol3": ("paper-ex2-case1", PATH, 199, 800, 3, 201),
}


def _run(capsys, *argv):
    code = main(list(argv))
    return code, capsys.readouterr()


@pytest.mark.parametrize("name", list(CASES))
def test_issue_case_short_horizon_is_not_synchronized_long_is(tmp_path, capsys, name):
    base, net, short, long, agent, k = CASES[name]
    path = _scenario(tmp_path, base, name, net)
    code, out = _run(capsys, "run", path, "--steps", str(short))
    assert code == 1, out.out
    assert f"the protocol channel of agent {agent}" in out.out and f"k = {k}" in out.out
    need = int(re.search(r"run at least (\d+) steps", out.out).group(1))
    assert need > k
    code, out = _run(capsys, "run", path, "--steps", str(short), "--json")
    d = json.loads(out.out)
    assert code == 1 and d["synchronized"] is False and d["verdict"] == "horizon_short"
    assert d["information_horizon"] == k and d["settling_step"] is None
    code, out = _run(capsys, "run", path, "--steps", str(long), "--json")
    d = json.loads(out.out)
    assert code == 0 and d["synchronized"] is True and d["verdict"] == "synchronized", d["message"]
    assert d["settling_step"] > k and d["information_horizon"] == k
    assert d["predicted_settling_step"] is not None and d["rho_network"] < 1
    # the short run's apparent synchrony was overturned: the error jumps after the short horizon
    sc = load_scenario(path)
    res = sc.simulate(sc.design(), steps=long, engine="numpy")
    quiet = np.nanmax(res.max_error[short - 20 : short + 1])
    assert np.nanmax(res.max_error[k : k + 80]) > 1e3 * max(quiet, res.bound)


def test_human_output_prints_predicted_and_observed(capsys):
    code, out = _run(capsys, "run", "paper-ex1-case3")
    assert code == 0
    line = next(ln for ln in out.out.splitlines() if "estimated (not a bound):" in ln)  # issue 17: estimates
    assert "settling step ~" in line and "observed: settling step 75" in line and "transient peak ~" in line
    assert "<=" not in line  # the transient number is no bound: it is never printed as one
    assert "information horizon H = 14" in out.out


def test_check_all_networks(capsys):
    code, out = _run(capsys, "check", "paper-ex1-case3", "--all-networks", "--json")
    d = json.loads(out.out)
    a = d["all_networks"]
    assert code == 0 and a["all_below_one"] and a["closed_form"]
    assert a["c_max"] > 0.99 and a["rho_max_half"] <= a["rho_max"] < 1
    # independent: (1 − c)·ρ(A) and ρ(A − BK), ρ(A − HC) bound the loop (the paper's proof of Theorem 2)
    assert a["rho_at_half"] == pytest.approx(max(0.5, d["rho_A_minus_BK"], d["rho_A_minus_HC"]), rel=1e-9)
    assert d["rho_network"] == pytest.approx(2 / 3, rel=1e-12)  # unit weights: c = 1/3, ρ(A) = 1
    code, out = _run(capsys, "check", "paper-ex1-case3", "--all-networks")
    assert code == 0 and "c -> 0" in out.out and "never destabilise" in out.out and "max over (0, 1/2]" in out.out
    code, out = _run(capsys, "check", "paper-ex1-case3", "--json")
    assert "all_networks" not in json.loads(out.out)


def test_roundoff_single_run_verdict(tmp_path, capsys):
    """A path of 40 agents with κ = 1, κ̂ = 20: the transient reaches ~1e13, float64 cannot reach 1e-6."""
    pr = load_scenario("paper-ex1-case1")
    tree = path_tree(40, delay=1, protocol_delay=20)
    res = simulate(tree, pr.design(), pr.exosystem, 3000, engine="numpy")
    assert res.transient_peak > 1e10
    v = res.verdict
    assert v.status == "roundoff" and not res.synchronized and v.exit_code == 1
    assert v.message.startswith("synchronized to round-off: floor ≈")
    eps = np.finfo(float).eps
    assert res.roundoff_floor == pytest.approx(100 * eps * res.transient_peak, rel=1e-12)
    assert res.bound < res.roundoff_floor and res.max_error_final <= res.roundoff_floor
    edges = ", ".join(f"{{ parent = {i}, child = {i + 1}, delay = 1, protocol_delay = 20 }}" for i in range(1, 40))
    path = _scenario(tmp_path, "paper-ex1-case1", "deep-path", f"root = 1\nroot_delay = 2\nedges = [ {edges} ]")
    code, out = _run(capsys, "run", path, "--steps", "3000", "--json")
    d = json.loads(out.out)
    assert code == 1 and d["verdict"] == "roundoff" and d["synchronized"] is False
    assert d["roundoff_floor"] > d["error_bound"] and d["message"].startswith("synchronized to round-off")
