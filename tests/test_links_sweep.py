"""sweep-links: loss/jitter ranges in sweeps, rows with the error floor, the trial as a scenario with
[links], and the error floor growing with the loss rate."""

import json

import numpy as np
import pytest
from scipy.stats import spearmanr

import delaysync as ds
from delaysync.cli import main
from delaysync.io.scenario import load_scenario
from delaysync.sweep import load_sweep
from delaysync.sweep.schema import SweepError, parse_sweep, read_sweep_text
from delaysync.sweep.trials import trial_params


def test_error_floor_grows_with_the_loss_rate():
    """Fixed tree, jitter 0, loss 0 / 0.1 / 0.3, four link seeds each: the floors rank with the loss."""
    sw = load_sweep("sweep-links")
    protocol = sw.scenario.design()
    tree = ds.random_tree(60, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=3)
    loss, floor = [], []
    for rate in (0.0, 0.1, 0.3):
        for seed in range(4):
            r = ds.simulate(tree, protocol, sw.scenario.exosystem, 300, links={"loss": rate, "seed": seed})
            loss.append(rate)
            floor.append(r.error_floor)
    assert spearmanr(loss, floor).statistic > 0.8
    assert max(floor[:4]) < 1e-9 < min(floor[4:])  # no loss: synchronized; any loss: a floor


def test_link_ranges_are_drawn_after_the_others():
    sw = load_sweep("sweep-links")
    ideal = parse_sweep(read_sweep_text("sweep-links")[0].replace("loss = [0.0, 0.3]\njitter = [0, 5]\n", ""))
    for t in range(5):
        a, b = trial_params(sw, t), trial_params(ideal, t)
        assert (a.seed, a.state_seed, a.agents) == (b.seed, b.state_seed, b.agents)
        assert 0.0 <= a.loss <= 0.3 and 0 <= a.jitter <= 5 and b.links is None
    assert sw.fingerprint() != ideal.fingerprint()


@pytest.mark.parametrize(
    "line, field",
    [("loss = [0.0, 1.0]", "ranges.loss"), ("loss = [0.3, 0.1]", "ranges.loss"), ("jitter = [-1, 2]", "ranges.jitter")],
)
def test_bad_link_ranges_name_the_field(line, field):
    text = read_sweep_text("sweep-links")[0].replace("loss = [0.0, 0.3]", line if "loss" in line else "loss = 0.1")
    text = text.replace("jitter = [0, 5]", line if "jitter" in line else "jitter = 1")
    with pytest.raises(SweepError, match=field):
        parse_sweep(text)


def test_rerun_writes_the_links_and_run_reproduces_the_floor(tmp_path, capsys):
    scen = tmp_path / "t1.toml"
    main(["sweep", "sweep-links", "--rerun", "1", "--json", "--write-scenario", str(scen)])
    row = json.loads(capsys.readouterr().out)
    assert row["loss"] > 0 and "error_floor" in row
    sc = load_scenario(str(scen))
    assert sc.links is not None and sc.links.loss == row["loss"] and sc.links.hi == row["jitter"]
    main(["run", str(scen), "--json"])
    run = json.loads(capsys.readouterr().out)
    assert run["error_floor"] == pytest.approx(row["error_floor"], rel=1e-9)
    assert run["links"]["loss"] == row["loss"] and "best_lag_error" in run


def test_rows_of_ideal_sweeps_have_no_link_keys():
    from delaysync.sweep.row import TrialRow

    sw = load_sweep("sweep-homogeneous")
    assert trial_params(sw, 0).links is None
    row = TrialRow(**{f: None for f in TrialRow.__dataclass_fields__})
    assert "loss" not in row.to_dict() and np.all([k in row.to_csv() for k in ("loss", "error_floor")])
