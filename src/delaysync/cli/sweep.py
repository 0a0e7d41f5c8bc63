"""``delaysync sweep``: many random trials (or ``--rerun`` of one) and the summary in words."""

from __future__ import annotations

import time

import numpy as np

from ..errors import DelaysyncError
from ..io.files import atomic_write_text, check_output_path
from ..io.jsonout import dumps_json
from .parser import EXIT_NOT_SYNC, EXIT_OK, _check_plot_path, _cli_int, _progress_bar, _progress_enabled


def _cmd_rerun(args, sw, protocol) -> int:
    from ..sweep.run import rerun_trial

    target = None
    if args.write_scenario is not None:
        target = check_output_path(args.write_scenario, (".toml",), "--write-scenario")
    row, text = rerun_trial(sw, _cli_int(args.rerun, "--rerun"), protocol)
    if target is not None:
        atomic_write_text(target, text, what="--write-scenario")
    if args.json:
        print(dumps_json(row))
    else:
        print(
            f"{sw.name} trial {row.trial}: {row.generator} tree, N = {row.N}, depth {row.depth}, "
            f"max path delay {row.max_path_delay}, horizon {row.horizon}"
        )
        print(
            f"  final error {row.final_error:.3g} (bound {row.bound:.3g}), transient peak "
            f"{row.transient_peak:.3g}, settling step {row.settling_step}, "
            f"{'synchronized' if row.synchronized else 'NOT synchronized'}"
        )
        if args.write_scenario:
            print(f"  scenario written to {args.write_scenario}")
    return EXIT_OK if row.synchronized else EXIT_NOT_SYNC


def _print_sweep(sw, s: dict, amp, wall: float, out: str, plot: str | None) -> None:
    print(
        f"{sw.name}: {s['trials']} trials, {s['synchronized']} synchronized "
        f"(pass rate {100 * (s['pass_rate'] or 0):.2f} %), {wall:.1f} s wall"
    )
    print(
        f"  worst final error {s['worst_error']} (trial {s['worst_trial']}, {s['worst_error_over_bound']} of its bound)"
    )
    if s["failed"]:
        print(f"  failed trials: {s['failed'][:20]}{' ...' if len(s['failed']) > 20 else ''}")
    print(
        f"  largest N {s['max_agents']}, depth {s['max_depth']}, path delay "
        f"{s['max_path_delay']}; {s['extended']} trial(s) needed a longer horizon"
    )
    g = s["observed_growth_per_hop"]
    print(
        f"  transient peak grows with depth: observed x{g:.3g} per hop; per-hop amplification of the "
        f"designed protocol: H-inf norm {amp.hinf:.4g}, growth rate {amp.growth_rate:.4g} "
        f"(c in [{amp.c_range[0]:.3g}, {amp.c_range[1]:.3g}])"
        if g
        else f"  per-hop amplification: H-inf norm {amp.hinf:.4g}, growth rate {amp.growth_rate:.4g}"
    )
    print(f"  results in {out}" + (f", figure in {plot}" if plot else ""))


def cmd_sweep(args) -> int:
    from ..analysis.amplification import hop_amplification
    from ..sweep.run import run_sweep
    from ..sweep.schema import load_sweep
    from ..sweep.summary import summarize
    from ..sweep.table import read_table

    if args.plot is not None:
        _check_plot_path(args.plot)
    _cli_int(args.dpi, "--dpi", 1)
    if args.out is not None:
        check_output_path(args.out, (".csv",), "--out")
    if args.write_scenario is not None and args.rerun is None:
        raise DelaysyncError("--write-scenario needs --rerun TRIAL")
    sw = load_sweep(args.sweep, trials=args.trials)
    protocol = sw.scenario.design()
    if args.rerun is not None:
        return _cmd_rerun(args, sw, protocol)
    # the name is a plain name (checked): NAME.csv stays in this folder
    out = args.out if args.out is not None else f"{sw.name}.csv"
    before = len(read_table(check_output_path(out, (".csv",), "--out"))) if args.resume else 0
    show, t0 = _progress_enabled(args.quiet), time.perf_counter()
    rows = run_sweep(
        sw,
        out,
        resume=args.resume,
        jobs=args.jobs,
        scheduler=args.scheduler,
        progress=_progress_bar(show, "trials"),
        protocol=protocol,
    )
    wall = time.perf_counter() - t0
    amp = hop_amplification(protocol, np.linspace(*sw.weight_range(), 6))
    summary = summarize(sw, rows, amp)
    ran = len(rows) - before
    summary.run.update(
        out=out, trials_run_now=ran, wall_seconds=wall, trials_per_second=ran / wall if wall > 0 else None
    )
    if args.plot:
        from ..plotting import plot_sweep

        title = f"{sw.name}: {summary.synchronized}/{summary.trials} synchronized"
        plot_sweep(rows, args.plot, amp, title=title, dpi=args.dpi)
        summary.run["plot"] = args.plot
    if args.json:
        print(dumps_json(summary))
    else:
        _print_sweep(sw, summary.to_dict(), amp, wall, out, args.plot)
    return EXIT_OK if not summary.failed else EXIT_NOT_SYNC
