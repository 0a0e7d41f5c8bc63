"""Issue 12 benchmark: non-ideal links (loss 0.1, jitter [0, 3]) against ideal links, same process.

Example 1 agent (Protocol 2, the paper's K and H), one random recursive tree of N agents,
delays 1–10, κ_1r = 2, T steps, the same initial states; compiled engine (numpy with --engine
numpy). Kernels are built (or loaded) before the clock starts in both runs; ideal and lossy
runs alternate and the best time of each is kept. Prints the times and the ratio lossy / ideal.
Run from the repository root:

    python benchmarks/bench_links.py [--agents 100000] [--steps 300] [--repeat 5] [--engine compiled]
"""

from __future__ import annotations

import argparse
import json

import delaysync as ds


def _best_pair(tree, protocol, exo, steps, engine, repeat, links):
    """The fastest of ``repeat`` ideal and lossy runs, alternated so that a load on the machine hits both alike."""
    best = [None, None]
    for _ in range(repeat):
        for i, lk in enumerate((None, links)):
            r = ds.simulate(tree, protocol, exo, steps, record=None, engine=engine, links=lk)
            best[i] = r if best[i] is None or r.simulate_seconds < best[i].simulate_seconds else best[i]
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=100_000)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--engine", default="compiled", choices=["compiled", "numpy"])
    ap.add_argument("--json", help="also write the numbers to this file")
    args = ap.parse_args(argv)
    sc = ds.load_scenario("paper-ex1-case1")
    protocol = sc.design()
    tree = ds.random_tree(args.agents, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=1)
    lossy = {"jitter": [0, 3], "loss": 0.1, "seed": 7}
    for links in (None, lossy):  # warm-up: kernels compiled or loaded, pages touched
        ds.simulate(tree, protocol, sc.exosystem, 5, record=None, engine=args.engine, links=links)
    ideal, bad = _best_pair(tree, protocol, sc.exosystem, args.steps, args.engine, args.repeat, lossy)
    ratio = bad.simulate_seconds / ideal.simulate_seconds
    out = {
        "agents": args.agents,
        "steps": args.steps,
        "engine": ideal.engine,
        "ideal_seconds": ideal.simulate_seconds,
        "lossy_seconds": bad.simulate_seconds,
        "ratio": ratio,
        "lossy_error_floor": bad.error_floor,
        "ideal_final_error": ideal.max_error_final,
    }
    print(
        f"N = {args.agents}, T = {args.steps}, {ideal.engine} engine: ideal {ideal.simulate_seconds:.3f} s, "
        f"loss 0.1 + jitter [0, 3] {bad.simulate_seconds:.3f} s, ratio {ratio:.2f} (goal <= 3)"
    )
    print(f"  ideal final error {ideal.max_error_final:.3g}; lossy error floor {bad.error_floor:.3g}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return out


if __name__ == "__main__":
    main()
