"""Issue 4 benchmark: how build and simulation time grow with N, as ratios, in one run.

delaysync (compiled agent-major engine and numpy time-major engine) against a naive per-agent
Python loop (N ≤ 1 000) and the python-control route (the whole closed loop as one StateSpace
with shift-register delays, ``forced_response``; N = 10, 30, 100, 300; ``pip install
delaysync[bench]``). Example 1 agent, Protocol 2, random recursive trees, delays 1–10, T = 200.
Writes a log-log plot (default benchmarks/bench_scale.png) and prints the per-agent-step flop
count and bytes moved, and the achieved ns per agent-step against the memory-bandwidth bound.

Issue 11: for N ≥ 1 000 the compiled engine runs both kernel families in this process,
alternately (``DELAYSYNC_KERNEL`` = "scalar", the one- and two-agent kernels, and "auto", the
lane kernels), and prints ns per agent-step, achieved GFlop/s and their ratio against the compute
bound of this machine (the cores in use × 2 FMA units × 4 doubles × 2 flops at the nominal clock,
and a quarter of that for scalar FMA); the roofline-style figure (achieved GFlop/s against N,
both kernels, both peaks) goes to ``--roofline`` (default benchmarks/bench_scale_roofline.png).

    python benchmarks/bench_scale.py [--max-n 1000000] [--plot FILE] [--roofline FILE] [--json FILE] [--no-control]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
from bench_simd import clock_hz, time_both  # noqa: E402
from common import (  # noqa: E402
    T_DEFAULT,
    control_route,
    example1,
    flops_and_bytes,
    initial_states,
    memory_bandwidth,
    naive_equations_loop,
    tree_for,
)

from delaysync import simulate  # noqa: E402
from delaysync.closedloop import make_groups  # noqa: E402
from delaysync.simulation.engines.compiled import engine as ec  # noqa: E402

GOAL_NAIVE, GOAL_CONTROL, GOAL_NS, GOAL_LANES_NS = 1000, 10_000, 8.0, 2.5
HERE = os.path.dirname(os.path.abspath(__file__))


def kernel_roofline(sizes, protocol, exo, T, repeat, plot) -> dict:
    """Scalar and lane kernels in this process: ns per agent-step, GFlop/s against the compute bound."""
    threads = ec.n_threads()
    fb = flops_and_bytes(protocol, tree_for(min(sizes[-1], 100_000)))
    hz, cores = clock_hz(), min(threads, os.cpu_count() or 1)
    peak_packed = cores * 2 * 4 * 2 * hz  # cores × 2 FMA units × 4 doubles × 2 flops
    peak_scalar = peak_packed / 4
    print(
        f"\nKernels ({threads} numba threads): {fb['flops']} flops per agent-step; bytes: ring write + parent"
        f" read ~{16 * 4 * fb['parents']:.0f} B ({fb['parents']:.0%} agents with children, q = 4), reference 24 B"
        f" (in cache). Compute bound at {hz / 1e9:.2f} GHz, {cores} core(s): packed FMA {peak_packed / 1e9:.0f}"
        f" GFlop/s = {fb['flops'] / peak_packed * 1e9:.2f} ns per agent-step, scalar FMA {peak_scalar / 1e9:.0f}"
        f" GFlop/s = {fb['flops'] / peak_scalar * 1e9:.2f} ns"
    )
    roof, out = {"scalar": [], "auto": []}, {}
    for N in sizes:
        tree = tree_for(N)
        t = time_both(lambda tree=tree: simulate(tree, protocol, exo, T, record=None, engine="compiled"), repeat)
        ns = {k: t[k][0] / (N * (T + 1)) * 1e9 for k in t}
        for k in roof:
            roof[k].append(fb["flops"] / ns[k])
        out[N] = ns
        goal = f"   goal <= {GOAL_LANES_NS} ns" if N == 1_000_000 else ""
        share = roof["auto"][-1] * 1e9 / peak_packed
        print(
            f"  N = {N:>9,}: scalar {ns['scalar']:6.2f} ns ({roof['scalar'][-1]:5.1f} GFlop/s)   lanes"
            f" {ns['auto']:6.2f} ns ({roof['auto'][-1]:5.1f} GFlop/s, {share:.0%} of packed peak)"
            f"   ratio {ns['scalar'] / ns['auto']:.2f}{goal}",
            flush=True,
        )
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        ax.semilogx(sizes, roof["scalar"], "o-", label="scalar kernel (DELAYSYNC_KERNEL=scalar)")
        ax.semilogx(sizes, roof["auto"], "s-", label=f"lane kernel ({threads} threads)")
        ax.axhline(peak_packed / 1e9, ls="--", c="k", lw=1, label=f"packed FMA peak ({cores} cores)")
        ax.axhline(peak_scalar / 1e9, ls=":", c="k", lw=1, label=f"scalar FMA peak ({cores} cores)")
        ax.set_xlabel(f"agents N (T = {T})")
        ax.set_ylabel(f"achieved GFlop/s ({fb['flops']} flops per agent-step)")
        ax.set_ylim(0, peak_packed / 1e9 * 1.1)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="center right", fontsize=8)
        fig.tight_layout()
        fig.savefig(plot, dpi=120)
        print(f"roofline written to {plot}")
    except ImportError:  # pragma: no cover
        pass
    return {"ns": out, "peak_packed_gflops": peak_packed / 1e9, "peak_scalar_gflops": peak_scalar / 1e9}


def _time_delaysync(N, T, protocol, exo, engine, repeat):
    t = time.perf_counter()
    tree = tree_for(N)
    build = time.perf_counter() - t
    sims = [simulate(tree, protocol, exo, T, record=None, engine=engine) for _ in range(repeat)]
    res = min(sims, key=lambda r: r.simulate_seconds)
    return tree, build, res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=T_DEFAULT)
    ap.add_argument("--max-n", type=int, default=1_000_000)
    ap.add_argument("--plot", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "bench_scale.png"))
    ap.add_argument("--roofline", default=os.path.join(HERE, "bench_scale_roofline.png"))
    ap.add_argument("--json")
    ap.add_argument("--no-control", action="store_true", help="skip the python-control route")
    args = ap.parse_args(argv)
    T = args.steps
    agent, protocol, exo = example1()
    sizes = [n for n in (10, 30, 100, 300, 1000, 10_000, 100_000, 1_000_000) if n <= args.max_n]
    engines = (["compiled"] if ec.numba_available() else []) + ["numpy"]
    data = {e: {} for e in engines + ["naive", "python-control"]}
    if "compiled" in engines:
        ec.prepare(make_groups(tree_for(2), protocol), False, 3)  # load the kernels before timing
    print(f"T = {T}, numba threads = {ec.n_threads() if ec.numba_available() else 0}")
    print(f"{'method':>15} {'N':>8} {'build s':>9} {'simulate s':>11} {'ns/agent-step':>14}")

    def show(method, N, build, sim):
        data[method][N] = (build, sim)
        print(f"{method:>15} {N:>8} {build:>9.4f} {sim:>11.4f} {sim / (N * (T + 1)) * 1e9:>14.1f}", flush=True)

    results = {}
    for N in sizes:
        X0 = None
        for engine in engines:
            if engine == "numpy" and N > 100_000:
                continue
            tree, build, res = _time_delaysync(N, T, protocol, exo, engine, 7 if N <= 100_000 else 3)
            results[(engine, N)] = res
            show(engine, N, build, res.simulate_seconds)
        if N <= 1000:
            X0 = initial_states(tree, protocol)
            ef, b, s = naive_equations_loop(tree, protocol, exo, T, X0)
            assert np.allclose(ef, res.errors_final, rtol=1e-9, atol=1e-12 * max(1, res.transient_peak), equal_nan=True)
            show("naive", N, b, s)
        if N <= 300 and not args.no_control:
            try:
                ef, b, s = control_route(tree, protocol, exo, T, X0)
            except ImportError:
                print("python-control is not installed: skipping that route (pip install 'delaysync[bench]')")
                args.no_control = True
            else:
                assert np.allclose(
                    ef, res.errors_final, rtol=1e-9, atol=1e-9 * max(1, res.transient_peak), equal_nan=True
                )
                show("python-control", N, b, s)

    main_engine = engines[0]
    summary = {}
    print("\nRatios (simulate time; build + simulate in brackets):")
    if 1000 in data["naive"]:
        nb, ns_ = data["naive"][1000]
        db, ds = data[main_engine][1000]
        summary["vs_naive_N1000"] = ns_ / ds
        print(
            f"  {main_engine} vs naive loop, N = 1000: {ns_ / ds:,.0f}x  [{(nb + ns_) / (db + ds):,.0f}x]"
            f"   goal >= {GOAL_NAIVE:,}x"
        )
    for N in sorted(data["python-control"]):
        cb, cs = data["python-control"][N]
        db, ds = data[main_engine][N]
        summary[f"vs_control_N{N}"] = cs / ds
        print(
            f"  {main_engine} vs python-control, N = {N}: {cs / ds:,.0f}x  [{(cb + cs) / (db + ds):,.0f}x]"
            + (f"   goal >= {GOAL_CONTROL:,}x" if N == 300 else "")
        )

    fb = flops_and_bytes(protocol, tree_for(sizes[-1]))
    bw = memory_bandwidth()
    print(
        f"\nPer agent-step: {fb['flops']} flops (non-zero products and sums of the generated kernel);"
        f" bytes moved: time-major sweep ~{fb['bytes_time_major']} B (bound {fb['bytes_time_major'] / bw * 1e9:.1f}"
        f" ns at {bw / 1e9:.1f} GB/s copy bandwidth), compiled agent-major ~{fb['bytes_compiled']:.0f} B"
        f" (rings of the {fb['parents']:.0%} agents with children + state per block; bound"
        f" {fb['bytes_compiled'] / bw * 1e9:.1f} ns)"
    )
    nmax = sizes[-1]
    if (main_engine, nmax) in results:
        r = results[(main_engine, nmax)]
        ns = r.simulate_seconds / (nmax * (T + 1)) * 1e9
        summary["ns_per_agent_step_max_n"] = ns
        print(
            f"Achieved at N = {nmax:,}: {ns:.2f} ns per agent-step ({r.simulate_seconds:.2f} s,"
            f" {fb['flops'] / ns:.1f} GFlop/s); time-major bound {fb['bytes_time_major'] / bw * 1e9:.1f} ns;"
            f" goal <= {GOAL_NS} ns"
        )

    big = [n for n in sizes if n >= 1000]
    if "compiled" in engines and big:
        summary["kernels"] = kernel_roofline(big, protocol, exo, T, 3, args.roofline)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
        for method, pts in data.items():
            if not pts:
                continue
            Ns = sorted(pts)
            ax[0].loglog(Ns, [pts[n][0] for n in Ns], "o-", label=method)
            ax[1].loglog(Ns, [pts[n][1] for n in Ns], "o-", label=method)
        ax[0].set_title("build (tree / matrices / state space)")
        ax[1].set_title(f"simulate (T = {T})")
        for a in ax:
            a.set_xlabel("agents N")
            a.grid(True, which="both", alpha=0.3)
        ax[0].set_ylabel("seconds")
        ax[1].legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"plot written to {args.plot}")
    except ImportError:  # pragma: no cover
        pass
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                {
                    "data": {m: {str(n): v for n, v in d.items()} for m, d in data.items()},
                    "summary": summary,
                    "flops_bytes": fb,
                    "bandwidth": bw,
                },
                fh,
                indent=1,
            )
    return data, summary


if __name__ == "__main__":
    main()
