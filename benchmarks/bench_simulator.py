"""Issue 2 benchmark: the simulator against a naive per-agent Python loop.

Example 1 agent (Protocol 2, the paper's K and H), random recursive trees, delays 1–10,
κ_1r = 2, T = 200, N = 10, 1 000, 100 000. For N = 100 000 the naive loops run only the first
1 000 agents in parent-first order (a tree of their own) and their cost per agent-step is
extrapolated; the script says so. Run from the repository root:

    python benchmarks/bench_simulator.py [--sizes 10 1000 100000] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
from common import T_DEFAULT, example1, initial_states, naive_equations_loop, naive_loop, tree_for  # noqa: E402

from delaysync import simulate  # noqa: E402
from delaysync.simulation.engines.compiled import engine as ec  # noqa: E402

NAIVE_MAX_AGENTS = 1000


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 1000, 100_000])
    ap.add_argument("--steps", type=int, default=T_DEFAULT)
    ap.add_argument("--json", help="also write the numbers to this file")
    args = ap.parse_args(argv)
    T = args.steps
    agent, protocol, exo = example1()
    engines = ["numpy"] + (["compiled"] if ec.numba_available() else [])
    rows = []
    print(
        f"Example 1 agent, Protocol 2, random recursive tree, delays 1-10, T = {T}; "
        f"numba threads = {ec.n_threads() if ec.numba_available() else 0}"
    )
    print(
        f"{'N':>8} {'engine':>9} {'ns/agent-step':>14} {'naive (eq.) ns':>15} {'naive (gen.) ns':>16} "
        f"{'ratio eq.':>10} {'ratio gen.':>11}"
    )
    for N in args.sizes:
        tree = tree_for(N)
        X0 = initial_states(tree, protocol)
        m = min(N, NAIVE_MAX_AGENTS)
        e_eq, _, s_eq = naive_equations_loop(tree, protocol, exo, T, X0, n_agents=m)
        e_gen, _, s_gen = naive_loop(tree, protocol, exo, T, X0, n_agents=m)
        naive_eq = s_eq / (m * T) * 1e9
        naive_gen = s_gen / (m * (T + 1)) * 1e9
        for engine in engines:
            best = None
            for _ in range(7 if N * T <= 10**7 else 3):
                res = simulate(tree, protocol, exo, T, record=None, engine=engine)
                best = res.simulate_seconds if best is None else min(best, res.simulate_seconds)
            ns = best / (N * (T + 1)) * 1e9
            ok = np.allclose(
                res.errors_final[:m], e_eq, rtol=1e-9, atol=1e-9 * max(1.0, res.transient_peak), equal_nan=True
            )
            note = "" if m == N else f"  (naive: first {m} agents, extrapolated per agent-step)"
            print(
                f"{N:>8} {engine:>9} {ns:>14.1f} {naive_eq:>15.0f} {naive_gen:>16.0f} {naive_eq / ns:>10.0f} "
                f"{naive_gen / ns:>11.0f}{note}{'' if ok else '  MISMATCH'}"
            )
            rows.append(
                {
                    "N": N,
                    "engine": engine,
                    "ns_per_agent_step": ns,
                    "naive_equations_ns": naive_eq,
                    "naive_generic_ns": naive_gen,
                    "ratio_equations": naive_eq / ns,
                    "ratio_generic": naive_gen / ns,
                    "naive_agents": m,
                    "agree": bool(ok),
                }
            )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return rows


if __name__ == "__main__":
    main()
