"""Issue 11 item 1: where the compiled engine overtakes the numpy engine (sets AUTO_MIN_AGENT_STEPS).

For Example 1 on random recursive trees (delays 1–10), over a grid of N and T, the median
``simulate`` time of both engines in this process (kernels loaded before timing), and, in a
fresh process, the one-off cost of importing numba and loading the cached kernels. Two
crossovers are printed: *amortised* (kernels already loaded: sweeps, long sessions) and *single
run* (a fresh process pays the load once, the CLI case).

    python benchmarks/bench_crossover.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import example1, tree_for  # noqa: E402

from delaysync import simulate  # noqa: E402
from delaysync.closedloop import make_groups  # noqa: E402
from delaysync.simulation import engines  # noqa: E402
from delaysync.simulation.engines.compiled import engine as ec  # noqa: E402

# numba itself is imported with the engine module by every simulate call, whichever engine runs:
# the extra start-up of the compiled engine is loading its cached kernels and helpers
LOAD_SNIPPET = """
import time, sys
sys.path.insert(0, {here!r})
from common import example1, tree_for
from delaysync import simulate
from delaysync.simulation.engines.compiled import engine as ec
from delaysync.closedloop import make_groups
agent, protocol, exo = example1()
t = time.perf_counter()
ec.prepare(make_groups(tree_for(2), protocol), False, 3)
simulate(tree_for(2), protocol, exo, 2, record=None, engine="compiled")
print(time.perf_counter() - t)
"""


def load_seconds(repeat: int = 3) -> float:
    """Median seconds a fresh process spends loading the (cached) kernels and the engine's helpers."""
    here = os.path.dirname(os.path.abspath(__file__))
    out = []
    for _ in range(repeat):
        r = subprocess.run(
            [sys.executable, "-c", LOAD_SNIPPET.format(here=here)], capture_output=True, text=True, check=True
        )
        out.append(float(r.stdout.strip().splitlines()[-1]))
    return statistics.median(out)


def timed(tree, protocol, exo, T, engine, repeat):
    sims = []
    for _ in range(repeat):
        t = time.perf_counter()
        simulate(tree, protocol, exo, T, record=None, engine=engine)
        sims.append(time.perf_counter() - t)  # wall, setup included: what a caller waits
    return statistics.median(sims)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    if not ec.numba_available():
        print("numba is not available: nothing to compare")
        return None
    agent, protocol, exo = example1()
    ec.prepare(make_groups(tree_for(2), protocol), False, 3)
    load = load_seconds()
    print(f"fresh-process start-up of the compiled engine (load cached kernels and helpers): {load:.3f} s")
    print(f"{'N':>7} {'T':>6} {'N·T':>10} {'numpy s':>9} {'compiled s':>11} {'ratio':>6}")
    rows = []
    for T in (50, 200, 1000):
        for N in (3, 10, 30, 100, 300, 1000, 3000, 10_000, 30_000):
            if N * T > 3e7:
                continue
            tree = tree_for(N)
            a = timed(tree, protocol, exo, T, "numpy", args.repeat)
            b = timed(tree, protocol, exo, T, "compiled", args.repeat)
            rows.append((N * (T + 1), a, b))
            print(f"{N:>7} {T:>6} {N * (T + 1):>10} {a:>9.4f} {b:>11.4f} {a / b:>6.2f}", flush=True)
    rows.sort()

    def crossover(extra):
        """Smallest N·T from which the compiled engine (plus ``extra`` seconds) is never slower."""
        ok = [nt for i, (nt, a, b) in enumerate(rows) if all(bb + extra <= aa for _, aa, bb in rows[i:])]
        return ok[0] if ok else None

    amort, single = crossover(0.0), crossover(load)
    print(f"\ncrossover, kernels loaded (amortised): N·(T+1) >= {amort}")
    print(f"crossover, one run in a fresh process (start-up {load:.2f} s counted once): N·(T+1) >= {single}")
    print(f"simulation.engines.AUTO_MIN_AGENT_STEPS = {engines.AUTO_MIN_AGENT_STEPS}")
    return {"load_seconds": load, "amortised": amort, "single_run": single, "rows": rows}


if __name__ == "__main__":
    main()
