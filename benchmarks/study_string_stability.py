"""Issue 18 study: transient peak and error floor against depth — the paper's design, classic, tuned.

Prints the table of issue 18 (rows: transient peak with κ̂ drawn independently of κ, with κ̂ = κ,
with aligned channels emulated by κ̂ := κ := max(κ, κ̂) on ideal links; error floor with κ̂ = κ
and ``jitter_pattern = [0, 1]`` for the paper's, the classic and the tuned design; columns depth
5/10/20/40 of a path with κ drawn in [1, 10]), then the 10⁴-agent random tree (κ̂ = κ, random
jitter [0, 1], loss 0.1) and the predicted against the observed floor on random cases. Run from
the repository root:

    python benchmarks/study_string_stability.py [--tuned tuned.toml] [--cases 20] [--json FILE]

Without ``--tuned`` the tuned design is made here by :func:`delaysync.tune` (one level,
R = 0.95; ``delaysync tune paper-ex1-case1 --max-rho 0.95 --write-scenario tuned.toml`` writes
the same kind of file with the whole front).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import delaysync as ds
from delaysync.examples import EX1_H, EX1_K, example1_agent

AGENT = example1_agent()
EXO = ds.Exosystem.for_agent(AGENT, x0=[0.3, 0.1, 0.1])
DEPTHS = (5, 10, 20, 40)


def designs(tuned_file: str | None) -> dict:
    """The three protocols: the paper's, the built-in classic one, the tuned one."""
    paper = ds.design(AGENT, K=EX1_K, H=EX1_H)
    classic = ds.load_scenario("compare-classic").design()
    if tuned_file:
        tuned = ds.load_scenario(tuned_file).design()
    else:
        tuned = ds.tune(AGENT, max_rho=0.95, c_range=(1 / 3, 1 / 2), gain_range=(1 / 3, 1 / 3), levels=(), H0=EX1_H)
        tuned = tuned.protocol
    return {"paper": paper, "classic": classic, "tuned": tuned}


def path(depth: int, rule: str, seed: int = 1) -> ds.Tree:
    """A path of ``depth`` links below the root, κ in [1, 10]; κ̂ by ``rule`` (indep, equal, aligned)."""
    rng = np.random.default_rng(seed)
    k = rng.integers(1, 11, depth)
    kh = rng.integers(1, 11, depth)
    if rule == "equal":
        kh = k
    elif rule == "aligned":  # the link behaves as κ = κ̂ = max(κ, κ̂)
        k = kh = np.maximum(k, kh)
    return ds.Tree.from_edges([(i + 1, i + 2, 1.0, int(k[i]), int(kh[i])) for i in range(depth)], root_delay=2)


def peak(tree, protocol, steps: int) -> float:
    return float(ds.simulate(tree, protocol, EXO, steps, seed=0).transient_peak)


def floor(tree, protocol, steps: int, links) -> tuple[float, float]:
    """(observed floor, predicted floor) at the deepest agent."""
    r = ds.simulate(tree, protocol, EXO, steps, seed=0, links=links)
    return float(r.error_floor), float(r.extra["predicted_error_floor"])


def depth_table(ps: dict, steps: int) -> dict:
    rows = {}
    pat = {"jitter_pattern": [0, 1]}
    rows["transient peak, paper, κ̂ indep"] = [peak(path(d, "indep"), ps["paper"], steps) for d in DEPTHS]
    rows["transient peak, paper, κ̂ = κ"] = [peak(path(d, "equal"), ps["paper"], steps) for d in DEPTHS]
    rows["transient peak, paper, aligned (κ = κ̂ := max)"] = [
        peak(path(d, "aligned"), ps["paper"], steps) for d in DEPTHS
    ]
    for name in ("paper", "classic", "tuned"):
        obs = [floor(path(d, "equal"), ps[name], steps, pat) for d in DEPTHS]
        rows[f"floor, {name}, κ̂ = κ, jitter_pattern [0, 1]"] = [o for o, _ in obs]
        rows[f"  predicted_error_floor, {name}"] = [p for _, p in obs]
    rows["transient peak, tuned, κ̂ indep"] = [peak(path(d, "indep"), ps["tuned"], steps) for d in DEPTHS]
    return rows


def big_tree(ps: dict, n: int = 10_000, steps: int = 1500) -> dict:
    """The 10⁴-agent random tree with κ̂ = κ, random jitter [0, 1] and loss 0.1, joint and independent packets."""
    tree = ds.random_tree(n, delay=[1, 10], root_delay=2, seed=3)  # protocol_delay copies delay: κ̂ = κ
    out = {"agents": n, "depth": int(tree.depth), "steps": steps}
    for packets in ("joint", "independent"):
        links = {"jitter": [0, 1], "loss": 0.1, "seed": 1, "packets": packets}
        for name, p in ps.items():
            o, pr = floor(tree, p, steps, links)
            out[f"{name}, {packets} packets"] = {"floor": o, "predicted": pr}
    return out


def random_cases(ps: dict, cases: int, seed: int = 18) -> list[dict]:
    """Predicted against observed floors on random trees, delays, jitter and loss (all three designs)."""
    rng = np.random.default_rng(seed)
    rows = []
    for t in range(cases):
        n = int(rng.integers(20, 400))
        gen = ("random", "path", "kary")[t % 3]
        size = int(rng.integers(4, 16)) if gen == "path" else n
        kw = {"branching": 3} if gen == "kary" else {}
        equal = bool(rng.random() < 0.5)
        tree = ds.generate(
            gen,
            size,
            delay=[1, int(rng.integers(2, 11))],
            **({} if equal else {"protocol_delay": [1, int(rng.integers(2, 11))]}),
            root_delay=2,
            seed=int(rng.integers(1 << 30)),
            **kw,
        )
        J = int(rng.integers(0, 3))
        loss = float(rng.choice([0.0, 0.0, 0.05, 0.1, 0.2]))
        if J == 0 and loss == 0.0:
            J = 1
        links = {"jitter": [0, J], "loss": loss, "seed": int(rng.integers(1000))}
        steps = int(tree.path_delays.max()) + 1200
        name = ("paper", "classic", "tuned")[t % 3] if t >= 3 else ("paper", "classic", "tuned")[t]
        o, p = floor(tree, ps[name], steps, links)
        rows.append(
            dict(case=t, design=name, tree=gen, agents=tree.n_agents, depth=int(tree.depth), equal=equal,
                 jitter=J, loss=loss, observed=o, predicted=p, ratio=p / o if o > 0 else float("inf"))
        )  # fmt: skip
    return rows


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tuned", help="a scenario with the tuned protocol (delaysync tune --write-scenario)")
    ap.add_argument("--cases", type=int, default=20)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--json", help="write every number to this file")
    ap.add_argument("--skip-big", action="store_true", help="skip the 10⁴-agent tree")
    a = ap.parse_args()
    t0 = time.perf_counter()
    ps = designs(a.tuned)
    for name, p in ps.items():
        s = ds.string_stability(p, 1 / 3, 1 / 3)
        print(f"{name:8s} hop gain {s.hop_gain:.9g}, aligned {s.hop_gain_aligned:.6g}, growth {s.growth_per_hop:.6g}")
    rows = depth_table(ps, a.steps)
    print("\n| case (path of depth d, κ in [1, 10]) | " + " | ".join(f"d = {d}" for d in DEPTHS) + " |")
    print("|---|" + "---|" * len(DEPTHS))
    for k, v in rows.items():
        print(f"| {k} | " + " | ".join(_fmt(x) for x in v) + " |")
    f = rows["floor, tuned, κ̂ = κ, jitter_pattern [0, 1]"]
    fp = rows["floor, paper, κ̂ = κ, jitter_pattern [0, 1]"]
    print(
        f"\ntuned: floor(40)/floor(10) = {f[3] / f[1]:.3g} (≤ 2 asked); "
        f"floor(20) / paper floor(20) = {f[2] / fp[2]:.3g} (≤ 1e-3 asked)"
    )
    out = {"depth_table": rows}
    if not a.skip_big:
        big = big_tree(ps)
        out["big_tree"] = big
        print(f"\n10⁴-agent random tree (depth {big['depth']}), κ̂ = κ, jitter [0, 1], loss 0.1:")
        for packets in ("joint", "independent"):
            for name in ps:
                b = big[f"{name}, {packets} packets"]
                print(f"  {packets:11s} {name:8s} floor {b['floor']:.3g}, predicted {b['predicted']:.3g}")
            ratio = big[f"tuned, {packets} packets"]["floor"] / big[f"paper, {packets} packets"]["floor"]
            print(f"  {packets} packets: tuned / paper = {ratio:.3g} (≤ 1e-3 asked)")
    cases = random_cases(ps, a.cases)
    out["random_cases"] = cases
    print("\n| case | design | tree | N | depth | κ̂ = κ | jitter | loss | observed floor | predicted | ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in cases:
        print(
            f"| {r['case']} | {r['design']} | {r['tree']} | {r['agents']} | {r['depth']} | {r['equal']} | "
            f"[0, {r['jitter']}] | {r['loss']:g} | {_fmt(r['observed'])} | {_fmt(r['predicted'])} | {r['ratio']:.2f} |"
        )
    within = sum(0.1 <= r["ratio"] <= 10 for r in cases)
    print(f"\nwithin a factor 10: {within} of {len(cases)}; {time.perf_counter() - t0:.0f} s")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
