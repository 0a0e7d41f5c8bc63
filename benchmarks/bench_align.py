"""Issue 18 item 1: aligned channels (``[links] align = true``) on the paper's design.

Prints (a) the transient peak with and without align on paths of depth 40 and random trees of
10⁴ agents, κ and κ̂ drawn independently in [1, 10] (Example 1 agent, the paper's K and H), and
(b) the compiled engine's speed of align on otherwise ideal links against plain ideal links, in
one process (align runs the ideal kernels on the tree with κ = κ̂ := max(κ, κ̂)).

    python benchmarks/bench_align.py [--repeat 4] [--agents 20000] [--steps 2000]
"""

from __future__ import annotations

import argparse
import statistics

import delaysync as ds
from delaysync import examples


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=4)
    ap.add_argument("--agents", type=int, default=20_000)
    ap.add_argument("--steps", type=int, default=2000)
    a = ap.parse_args()
    p = ds.design(examples.example1_agent(), K=examples.matrix(examples.EX1_K), H=examples.matrix(examples.EX1_H))
    exo = examples.example1_exosystem()
    print("case                         seed  peak (nominal)  peak (aligned)  aligned verdict")
    for seed in range(1, 4):
        for name, tree, T in (
            ("path, depth 40", ds.path_tree(41, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=seed), 1500),
            ("random tree, 10^4", ds.random_tree(10_000, delay=[1, 10], protocol_delay=[1, 10], root_delay=2,
                                                 seed=seed), 2000),
        ):  # fmt: skip
            plain = ds.simulate(tree, p, exo, T, seed=seed)
            al = ds.simulate(tree, p, exo, T, seed=seed, links={"align": True})
            print(f"{name:28s} {seed:4d}  {plain.transient_peak:14.4g}  {al.transient_peak:14.4g}  {al.verdict.status}")
    tree = ds.random_tree(a.agents, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=1)
    for links in (None, {"align": True}):  # kernels loaded before timing
        ds.simulate(tree, p, exo, 50, links=links, engine="compiled")
    secs: dict = {"ideal": [], "align": []}
    for _ in range(a.repeat):
        for name, links in (("ideal", None), ("align", {"align": True})):
            secs[name].append(ds.simulate(tree, p, exo, a.steps, links=links, engine="compiled").simulate_seconds)
    med = {k: statistics.median(v) for k, v in secs.items()}
    print(f"compiled, N = {a.agents}, T = {a.steps}: ideal {med['ideal']:.3f} s, align {med['align']:.3f} s "
          f"(median of {a.repeat}); ratio align / ideal = {med['align'] / med['ideal']:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
