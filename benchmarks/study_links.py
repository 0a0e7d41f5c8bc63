"""Issue 12 study: error floor against loss rate and jitter, the paper's Protocol 2 against a classic protocol.

Runs the built-in sweeps ``sweep-links`` (Protocol 2, compare-paper) and ``sweep-links-classic``
(the classic observer-based protocol of compare-classic) on the same trials (same seed: the same
trees, delays, loss rates, jitter bounds and link draws), writes their tables and the figure, and
prints Spearman rank correlations of the error floor with the loss rate and with the jitter bound,
and the median floors. Then the loss alone (jitter 0) on one fixed tree, a few link seeds each.
Run from the repository root (a few minutes on two cores with the defaults):

    python benchmarks/study_links.py [--trials 40] [--out-dir study-links] [--jobs 1]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

import delaysync as ds
from delaysync.plotting import plot_links
from delaysync.sweep import load_sweep, run_sweep


def _median(v: np.ndarray) -> float | None:
    return float(np.median(v)) if v.size else None


def _stats(rows) -> dict:
    loss = np.array([r.loss for r in rows])
    jit = np.array([r.jitter for r in rows])
    floor = np.array([r.error_floor for r in rows])
    ok = np.isfinite(floor)
    return {
        "trials": len(rows),
        "spearman_loss": float(spearmanr(loss[ok], floor[ok]).statistic),
        "spearman_jitter": float(spearmanr(jit[ok], floor[ok]).statistic),
        "median_floor": float(np.median(floor[ok])),
        "median_floor_loss_below_0.1": _median(floor[ok & (loss < 0.1)]),
        "median_floor_loss_above_0.2": _median(floor[ok & (loss > 0.2)]),
        "median_floor_by_jitter": {int(J): float(np.median(floor[ok & (jit == J)])) for J in np.unique(jit[ok])},
    }


def loss_only(n_agents: int = 300, steps: int = 600, seeds=(1, 2, 3, 4)) -> dict:
    """Error floors on one random tree with jitter 0 and loss 0, 0.1, 0.3 (a few link seeds each)."""
    tree = ds.random_tree(n_agents, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=5)
    out = {}
    for name in ("compare-paper", "compare-classic"):
        sc = ds.load_scenario(name)
        p = sc.design()
        out[name] = {
            str(loss): [
                ds.simulate(tree, p, sc.exosystem, steps, links={"loss": loss, "seed": s}).error_floor for s in seeds
            ]
            for loss in (0.0, 0.1, 0.3)
        }
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--out-dir", default="study-links")
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args(argv)
    out = Path(args.out_dir)
    out.mkdir(exist_ok=True)
    rows = {}
    for name, label in (("sweep-links", "paper Protocol 2"), ("sweep-links-classic", "classic observer-based")):
        sw = load_sweep(name, trials=args.trials)
        table = out / f"{name}.csv"
        rows[label] = run_sweep(sw, table, resume=table.exists(), jobs=args.jobs)
    plot_links(rows, out / "links.png", title=f"error floor on non-ideal links, {args.trials} random trees each")
    report = {label: _stats(r) for label, r in rows.items()}
    report["loss_only_fixed_tree"] = loss_only()
    print(json.dumps(report, indent=2))
    (out / "summary.json").write_text(json.dumps(report, indent=2))
    print(f"figure: {out / 'links.png'}")
    return report


if __name__ == "__main__":
    main()
