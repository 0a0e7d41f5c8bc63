"""Issue 19: the run as the user sees it, this tree against a stored baseline, in one sitting.

Each case is ``python -m delaysync run SCENARIO --json`` in a fresh process (import, scenario,
design, kernel loads, schedule, simulation, verdict), alternating between this tree and the
baseline ``--repeat`` times, so that both see the same machine. It prints the medians of the JSON's
``simulate_seconds``, of the whole process's wall time and of its CPU time (user + system, less
sensitive than wall time to other work on a shared machine), and the ratios baseline / this tree.
The results must agree: ``max_error_final`` (to 10 significant digits: fma rounds the last bits
differently from 0.1), ``settling_step`` and (where both print it; 0.1 has none) ``verdict``.

The baseline is a copy of an older ``src`` tree, e.g. ``git archive a45f2ac src | tar -x -C
/tmp/ds-base`` (or ``pip install --target /tmp/ds-base/src .`` of a release); it runs with
``PYTHONPATH`` pointing at it. Each side keeps its own kernel folder, warmed by one untimed run.

    python benchmarks/bench_end_to_end.py --baseline /tmp/ds-base/src [--repeat 5] [--cases million,hetero2e5]
        [--kernel-dirs NEW_DIR,BASE_DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from host import host_line

HERE = os.path.dirname(os.path.abspath(__file__))
SRC = os.path.join(os.path.dirname(HERE), "src")


def _scaled(name: str, agents: int | None, steps: int | None, out_dir: str) -> str:
    """A copy of ``benchmarks/NAME.toml`` with another number of agents or steps (``builtin:NAME``: a
    built-in scenario's file, as it is)."""
    if name.startswith("builtin:"):
        return os.path.join(SRC, "delaysync", "builtin", "scenarios", f"{name[8:]}.toml")
    path = os.path.join(HERE, f"{name}.toml")
    if agents is None and steps is None:
        return path
    with open(path) as fh:
        lines = fh.read().splitlines()
    out = []
    for ln in lines:
        key = ln.split("=")[0].strip()
        if key == "agents" and agents is not None:
            ln = f"agents = {agents}"
        elif key == "steps" and steps is not None:
            ln = f"steps = {steps}"
        out.append(ln)
    dst = os.path.join(out_dir, f"{name}-{agents}-{steps}.toml")
    with open(dst, "w") as fh:
        fh.write("\n".join(out) + "\n")
    return dst


#: name → (benchmark scenario, agents, steps)
CASES = {
    "million": ("million", None, None),
    "hetero2e5": ("million_hetero", 200_000, None),
    "hetero1e6": ("million_hetero", None, None),
    "deep": ("deep_path", None, None),
    # a paper example (heterogeneous, 10 agents): the whole process is fixed costs (imports, kernel loads)
    "paper": ("builtin:paper-ex2-case3", None, None),
}


def run_once(src: str, scenario: str, kernel_dir: str) -> dict:
    """One fresh ``delaysync run --json``: simulate_seconds, wall, CPU seconds and the result keys."""
    env = dict(os.environ, PYTHONPATH=src, DELAYSYNC_KERNEL_DIR=kernel_dir, MPLBACKEND="Agg")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "delaysync", "run", scenario, "--json"], env=env,
                          capture_output=True, text=True)  # fmt: skip
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{src}: exit {proc.returncode}: {proc.stderr.strip()[-400:]}")
    d = json.loads(proc.stdout)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"sim": d["simulate_seconds"], "wall": wall, "cpu": cpu, "rss_mb": after.ru_maxrss / 1024,
            "key": (_meaning(d["max_error_final"]), d["settling_step"]), "verdict": d.get("verdict")}  # fmt: skip


#: below this a final error is round-off (the scenarios' tolerance is 1e-6): its digits carry no meaning
ROUNDOFF = 1e-10


def _meaning(x):
    """An error to 10 significant digits (the compiled kernels' fma rounds the last bits unlike 0.1's);
    "round-off" below :data:`ROUNDOFF` (deep_path ends at 4.8e-13: fma and 0.1 differ in its 4th digit)."""
    if x is None:
        return None
    return "round-off" if abs(x) < ROUNDOFF else float(f"{x:.10g}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", required=True, help="the baseline's src folder (PYTHONPATH)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--cases", default="million,hetero2e5,hetero1e6,deep")
    ap.add_argument("--kernel-dirs", default=None, help="NEW,BASE kernel folders to reuse (default: fresh ones)")
    a = ap.parse_args(argv)
    print(host_line())  # timings compare only on one host
    sides = {"new": SRC, "base": os.path.abspath(a.baseline)}
    if a.kernel_dirs:
        kdirs = dict(zip(sides, a.kernel_dirs.split(",")))
    else:
        kdirs = {s: tempfile.mkdtemp(prefix=f"ds-e2e-kern-{s}-") for s in sides}
    tmp = tempfile.mkdtemp(prefix="ds-e2e-")
    print(f"{'case':<10} {'side':<5} {'simulate_s':>10} {'wall_s':>8} {'cpu_s':>8}   (medians of {a.repeat})")
    for case in a.cases.split(","):
        scen = _scaled(*CASES[case], tmp)
        for s in sides:  # warm each side's kernel cache (compilation is not what is measured)
            run_once(sides[s], scen, kdirs[s])
        res = {s: [] for s in sides}
        for _ in range(a.repeat):
            for s in sides:
                res[s].append(run_once(sides[s], scen, kdirs[s]))
        med = {s: {k: statistics.median(r[k] for r in res[s]) for k in ("sim", "wall", "cpu")} for s in sides}
        for s in sides:
            m = med[s]
            print(f"{case:<10} {s:<5} {m['sim']:10.3f} {m['wall']:8.2f} {m['cpu']:8.2f}")
        r = {k: med["base"][k] / med["new"][k] for k in ("sim", "wall", "cpu")}
        # 0.1 has no "verdict" key: the verdicts are compared where both sides print one
        same = {r_["key"] for r_ in res["new"]} == {r_["key"] for r_ in res["base"]}
        verdicts = {r_["verdict"] for s in sides for r_ in res[s]} - {None}
        same = same and len(verdicts) <= 1
        print(f"{case:<10} ratio base/new: simulate {r['sim']:.2f}x  wall {r['wall']:.2f}x  cpu {r['cpu']:.2f}x"
              f"  results {'identical' if same else 'DIFFER'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
