"""Issue 19: peak memory and time against N, one process (subtree engine) and a LocalCluster.

Each point is a fresh process running ``delaysync.simulate`` on a random recursive tree of N
Example-1 agents (delays 1–10, T = 200, the scenario of ``benchmarks/million.toml``), with
``engine="subtree"`` or ``scheduler="local:W"``. It prints the estimate (``engine="subtree"``:
``estimate_memory``), the measured peak RSS of the process (the driver, for a cluster; and the
largest worker), its ratio to the estimate, the build seconds, ``simulate_seconds`` (the engine),
the wall time of the ``simulate`` call ("run s": the engine plus drawing the initial states,
scheduling and judging) and of the whole process (imports and the result's hash included).
``--compare`` also runs the compiled engine where it fits, and checks the results are bitwise equal.

    python benchmarks/bench_memory.py [--n 1e6,1e7] [--path 1e7] [--counter 2e7] [--workers 2] [--compare] [--pairs 8]

``--pairs K``: each size K times, one process and the cluster alternating (which goes first
alternates too), then the cluster's whole-process wall over one process's, pair by pair, with
their median and range: on a shared machine a single pair can be off by 30 %.

``--counter``: ``generator = "random-counter"`` trees; one process builds the tree, the cluster
run gets only the recipe (its driver's peak is then the per-agent results alone).

The machine is shared: timings vary with its load; run one size at a time under ``nice``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

from host import host_line

HERE = os.path.dirname(os.path.abspath(__file__))
SRC = os.path.join(os.path.dirname(HERE), "src")

CHILD = r"""
import json, resource, sys, time, hashlib
import numpy as np
kind, N, gen, engine, sched = sys.argv[1], int(float(sys.argv[2])), sys.argv[3], sys.argv[4], sys.argv[5]
def main():
    import delaysync as ds
    from delaysync.simulation.engines import MemorySpec, estimate_memory
    from delaysync.examples import example1_agent
    agent = example1_agent()
    t = time.perf_counter()
    links = dict(delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=1)
    if gen == "counter":  # a cluster run gets the recipe: the driver never builds the tree
        from delaysync.network.counter import CounterTree
        rec = CounterTree.make(N, **links)
        tree = rec if sched != "-" else rec.build()
    else:
        tree = (ds.random_tree if gen == "random" else ds.path_tree)(N, **links)
    build = time.perf_counter() - t
    proto = ds.design(agent, "partial-state", K=[[0.0695, 1.7625, 1.2051]], H=[[1.4327], [0.4143], [0.6993]])
    exo = ds.Exosystem(agent.A, agent.C, [0.3, 0.1, 0.1])
    est = estimate_memory("subtree" if engine == "auto" else engine, MemorySpec(N, 200, 3, 6, 1, 3, 10, 10))
    t = time.perf_counter()
    kw = {"scheduler": sched} if sched != "-" else {"engine": engine}
    r = ds.simulate(tree, proto, exo, 200, **kw)
    wall = time.perf_counter() - t
    # the peaks before hashing; the hash reads the arrays in place (tobytes() copies would add 2 x 8 B per agent)
    self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    h = hashlib.sha1()
    for a in (r.errors_final, r.max_error):
        h.update(memoryview(np.ascontiguousarray(a)).cast("B"))
    print(json.dumps({"build": build, "sim": r.simulate_seconds, "run_wall": wall, "rss_gb": self_kb / 2**20,
                      "worker_rss_gb": kids_kb / 2**20, "est_gb": est / 2**30, "hash": h.hexdigest()[:12],
                      "verdict": r.verdict.status}))
if __name__ == "__main__":
    main()
"""


def point(N: float, gen: str, engine: str, sched: str) -> dict:
    env = dict(os.environ, PYTHONPATH=SRC, MPLBACKEND="Agg")
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", CHILD, "x", str(N), gen, engine, sched], env=env, capture_output=True,
                       text=True)  # fmt: skip
    if p.returncode != 0:
        return {"error": p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"exit {p.returncode}"}
    d = json.loads(p.stdout.strip().splitlines()[-1])
    d["wall"] = time.perf_counter() - t
    return d


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", default="1e5,1e6,1e7", help="sizes of the random trees")
    ap.add_argument("--path", default="", help="sizes of paths (one process only)")
    ap.add_argument("--counter", default="", help='sizes of "random-counter" trees (the cluster never builds them)')
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--compare", action="store_true", help="also the compiled engine (bitwise check)")
    ap.add_argument("--pairs", type=int, default=1, help="runs of each size, alternating (ratios per pair)")
    a = ap.parse_args(argv)
    print(host_line())  # timings compare only on one host
    cases = [(float(n), g) for arg, g in ((a.n, "random"), (a.path, "path"), (a.counter, "counter"))
             for n in arg.split(",") if n]  # fmt: skip
    print(f"{'N':>10} {'tree':<7} {'how':<12} {'est GB':>7} {'peak GB':>8} {'peak/est':>8} {'worker GB':>9} "
          f"{'build s':>8} {'sim s':>8} {'run s':>8} {'wall s':>8}  result")  # fmt: skip
    for N, gen in cases:
        hows = [("subtree", "-")] + ([("compiled", "-")] if a.compare else [])
        if gen in ("random", "counter") and a.workers:
            hows.append(("subtree", f"local:{a.workers}"))
        hashes, walls = set(), {}
        for k in range(max(1, a.pairs)):
            for engine, sched in hows if k % 2 == 0 else hows[::-1]:
                d = point(N, gen, engine, sched)
                how = engine if sched == "-" else sched
                if "error" in d:
                    print(f"{N:>10.0e} {gen:<7} {how:<12} {d['error']}")
                    continue
                hashes.add(d["hash"])
                walls.setdefault(how, []).append(d["wall"])
                print(f"{N:>10.0e} {gen:<7} {how:<12} {d['est_gb']:7.2f} {d['rss_gb']:8.2f} "
                      f"{d['rss_gb'] / d['est_gb']:8.2f} {d['worker_rss_gb']:9.2f} {d['build']:8.1f} {d['sim']:8.1f} "
                      f"{d['run_wall']:8.1f} {d['wall']:8.1f}  {d['hash']} {d['verdict']}", flush=True)  # fmt: skip
        print(f"{'':>10} {'':<7} results {'bitwise equal' if len(hashes) == 1 else 'DIFFER'} across {len(hashes)}")
        cl = walls.get(f"local:{a.workers}", [])
        if a.pairs > 1 and cl and len(cl) == len(walls.get("subtree", [])):
            r = sorted(c / o for c, o in zip(cl, walls["subtree"]))
            print(
                f"{'':>10} {'':<7} local:{a.workers} / one process, whole process, {len(r)} pairs: median "
                f"{statistics.median(r):.2f}x ({r[0]:.2f}-{r[-1]:.2f}x): " + ", ".join(f"{x:.2f}" for x in r)
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
