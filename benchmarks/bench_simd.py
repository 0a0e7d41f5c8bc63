"""Issue 11 items 3 and 4: lane (SIMD) kernels and pipelined deep chains against today's scalar kernel.

Each case runs both kernels in this process, alternately, ``--repeat`` times (``DELAYSYNC_KERNEL``
switched between runs; kernels loaded before timing) and prints medians of ``simulate_seconds``
and of the process CPU time of the run, the ratio scalar/new, and, per agent-step, the flops of
the generated kernel and the bytes it moves, against the compute bound of this machine (two
cores in use, two 4-wide FMA units each at the nominal clock). Writes a roofline-style figure
(achieved GFlop/s against N for both kernels, with the scalar and packed peaks) to ``--plot``.

    python benchmarks/bench_simd.py [--repeat 3] [--max-n 1000000] [--no-deep] [--deep-steps 200000]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import example1, flops_and_bytes, tree_for  # noqa: E402
from host import host_line  # noqa: E402

from delaysync import simulate  # noqa: E402
from delaysync.closedloop import make_groups  # noqa: E402
from delaysync.io import load_scenario  # noqa: E402
from delaysync.simulation.engines.compiled import engine as ec  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
GOAL_NS, GOAL_HETERO, GOAL_DEEP = 2.5, 2.0, 1.7


def clock_hz() -> float:
    """Nominal clock from /proc/cpuinfo (2.6 GHz if unknown)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("cpu MHz"):
                    return float(line.split(":")[1]) * 1e6
    except OSError:
        pass
    return 2.6e9


def time_both(run, repeat: int) -> dict:
    """Median wall (simulate_seconds) and process-CPU seconds of ``run()`` under each kernel, alternating."""
    out = {"scalar": ([], []), "auto": ([], [])}
    for kernel in out:  # warm: kernels loaded, pages touched once
        os.environ["DELAYSYNC_KERNEL"] = kernel
        run()
    for _ in range(repeat):
        for kernel, (walls, cpus) in out.items():
            os.environ["DELAYSYNC_KERNEL"] = kernel
            c = time.process_time()
            res = run()
            cpus.append(time.process_time() - c - float(res.extra.get("setup_seconds", 0.0)))
            walls.append(res.simulate_seconds)
    os.environ.pop("DELAYSYNC_KERNEL", None)
    return {k: (statistics.median(w), statistics.median(c)) for k, (w, c) in out.items()}


def report(name: str, agent_steps: int, t: dict, goal: str = "") -> float:
    (ws, cs), (wn, cn) = t["scalar"], t["auto"]
    ns = 1e9 / agent_steps
    print(
        f"{name:>28}: scalar {ws * ns:6.2f} ns/agent-step (cpu {cs * ns:6.2f})"
        f"   new {wn * ns:6.2f} (cpu {cn * ns:6.2f})"
        f"   ratio {ws / wn:4.2f} (cpu {cs / cn:4.2f}) {goal}",
        flush=True,
    )
    return ws / wn


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--max-n", type=int, default=1_000_000)
    ap.add_argument("--no-deep", action="store_true")
    ap.add_argument(
        "--deep-steps", type=int, default=None, help="shorten the deep path's horizon (default: its 200 000)"
    )
    ap.add_argument("--plot", default=os.path.join(HERE, "bench_simd.png"))
    ap.add_argument(
        "--threads", type=int, default=None, help="numba threads (1: per-core cost, robust to a busy machine)"
    )
    args = ap.parse_args(argv)
    print(host_line())  # timings compare only on one host
    if not ec.numba_available():
        print("numba is not available: nothing to compare")
        return None
    if args.threads:
        ec.numba.set_num_threads(args.threads)
    agent, protocol, exo = example1()
    T = 200
    ec.prepare(make_groups(tree_for(2), protocol), False, 3)
    threads = ec.n_threads()
    fb = flops_and_bytes(protocol, tree_for(min(args.max_n, 100_000)))
    hz = clock_hz()
    cores = min(threads, os.cpu_count() or 1)
    peak_packed = cores * 2 * 4 * 2 * hz  # cores x 2 FMA units x 4 doubles x 2 flops
    peak_scalar = peak_packed / 4
    print(f"numba threads = {threads}; Example 1, Protocol 2, random recursive trees, delays 1-10, T = {T}")
    print(
        f"per agent-step: {fb['flops']} flops; bytes: ring write + parent read ~{16 * 4 * fb['parents']:.0f} B"
        f" ({fb['parents']:.0%} agents with children, q = 4), reference read 24 B (in cache), state once per run"
    )
    print(
        f"compute bound at {hz / 1e9:.2f} GHz, {cores} core(s): packed (AVX2 FMA) {peak_packed / 1e9:.0f} GFlop/s ="
        f" {fb['flops'] / peak_packed * 1e9:.2f} ns per agent-step; scalar FMA {peak_scalar / 1e9:.0f} GFlop/s ="
        f" {fb['flops'] / peak_scalar * 1e9:.2f} ns"
    )
    sizes = [n for n in (1_000, 10_000, 100_000, 1_000_000) if n <= args.max_n]
    roof = {"scalar": [], "auto": []}
    ratios = {}
    for N in sizes:
        tree = tree_for(N)
        t = time_both(
            lambda tree=tree: simulate(tree, protocol, exo, T, record=None, engine="compiled"),
            args.repeat if N < 1_000_000 else max(1, args.repeat),
        )
        ratios[N] = report(f"N = {N:,}", N * (T + 1), t, f"goal <= {GOAL_NS} ns (new)" if N == 1_000_000 else "")
        for k in roof:
            roof[k].append(fb["flops"] * N * (T + 1) / t[k][0] / 1e9)
    print(
        "achieved GFlop/s (wall): "
        + ", ".join(f"N={n:,}: scalar {a:.1f} / new {b:.1f}" for n, a, b in zip(sizes, roof["scalar"], roof["auto"]))
    )
    if args.max_n >= 1_000_000:
        sc = load_scenario(os.path.join(HERE, "million_hetero.toml"))
        proto = sc.design()
        t = time_both(lambda: sc.simulate(proto, record=None, engine="compiled"), args.repeat)
        report("million_hetero.toml", sc.tree.n_agents * (sc.steps + 1), t, f"goal ratio >= {GOAL_HETERO}")
    if not args.no_deep:
        sc = load_scenario(os.path.join(HERE, "deep_path.toml"))
        proto = sc.design()
        steps = sc.steps if args.deep_steps is None else args.deep_steps
        t = time_both(lambda: sc.simulate(proto, steps=steps, record=None, engine="compiled"), max(1, args.repeat - 1))
        report(f"deep_path.toml (T = {steps:,})", sc.tree.n_agents * (steps + 1), t, f"goal ratio >= {GOAL_DEEP}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        ax.semilogx(sizes, roof["scalar"], "o-", label="scalar kernel (today)")
        ax.semilogx(sizes, roof["auto"], "s-", label=f"lane kernel ({threads} threads)")
        ax.axhline(peak_packed / 1e9, ls="--", c="k", lw=1, label=f"packed FMA peak ({cores} cores)")
        ax.axhline(peak_scalar / 1e9, ls=":", c="k", lw=1, label=f"scalar FMA peak ({cores} cores)")
        ax.set_xlabel("agents N (T = 200)")
        ax.set_ylabel(f"achieved GFlop/s ({fb['flops']} flops per agent-step)")
        ax.set_ylim(0, peak_packed / 1e9 * 1.1)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="center right", fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"plot written to {args.plot}")
    except ImportError:  # pragma: no cover
        pass
    return ratios


if __name__ == "__main__":
    main()
