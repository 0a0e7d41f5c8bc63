"""``delaysync run``: one simulation, its summary and the estimated-vs-observed lines."""

from __future__ import annotations

from ..io.jsonout import dumps_json
from .check import _as_dict, _string_stability
from .parser import EXIT_NOT_SYNC, EXIT_OK, _check_plot_path, _cli_int, _progress_bar, _progress_enabled


def cmd_run(args) -> int:
    from ..io.npz import check_run_output, write_run_file
    from ..io.scenario import load_scenario
    from ..simulation import default_record

    if args.steps != "auto":
        _cli_int(args.steps, "--steps")
    _cli_int(args.seed, "--seed")
    if args.plot is not None:  # '' included: an empty name is an error, not "no figure"
        _check_plot_path(args.plot)
    _cli_int(args.dpi, "--dpi", 1)
    if args.out is not None:
        check_run_output(args.out)
    conn = None
    if getattr(args, "scheduler", None) is not None:  # a bad value or an unreachable cluster: before any work
        from ..simulation import distributed

        conn = distributed.connect(args.scheduler, "--scheduler")
    try:
        sc = load_scenario(args.scenario)
        protocol = sc.design()
        record = default_record(sc.tree) if (args.plot or args.out) else None
        res = sc.simulate(
            protocol,
            steps=args.steps,
            seed=args.seed,
            record=record,
            record_errors=bool(args.out),
            progress=_progress_bar(_progress_enabled(args.quiet)),
            engine=args.engine,
            scheduler=conn,
        )
    finally:
        if conn is not None:
            conn.close()
    # the line (stderr) when the depth makes the design fragile: before the results, but only once the
    # run is accepted, so that a refused run (exit 2) still says one line
    _string_stability(sc, protocol, res.steps, res=res)
    summary = _as_dict(res.summary())
    if args.out:
        write_run_file(args.out, res, sc, protocol, summary)
    if args.plot:
        from ..plotting import plot_result

        plot_result(res, sc.tree, dpi=args.dpi, path=args.plot)
    if args.json:
        print(dumps_json(summary))
    else:
        auto = res.extra.get("steps_auto")
        how = "" if auto is None else f" (steps = auto, cap {auto['cap']})"
        print(
            f"{sc.name}: {res.n_agents} agents, {res.steps} steps{how}, protocol {res.protocol_kind} "
            f"({res.engine} engine, {res.simulate_seconds:.3f} s)"
        )
        print(
            f"  max_i ||e_i(T)|| = {summary['max_error_final']}, transient peak {summary['transient_peak']}, "
            f"settling step {res.settling_step}"
        )
        _print_prediction(res)
        print(f"  {res.message}")
        if args.plot:
            print(f"  figure written to {args.plot}")
        if args.out:
            print(f"  results written to {args.out}")
    return EXIT_OK if res.synchronized else EXIT_NOT_SYNC


def _print_prediction(res) -> None:
    """Estimated (from rho_network, the per-hop gain and the information horizon) vs observed.

    The settling step and transient peak printed are estimates, labelled so: neither is a theorem
    (the documentation's verdict page gives their measured error).
    """
    h, p = res.horizon_info, res.prediction
    if h is not None:
        print(
            f"  information horizon H = {h.horizon} ({h.describe()}); settling window {res.settling_window} steps; "
            f"rho_network = {res.rho_network:.6g}"
        )
    if p is not None:
        print(
            f"  estimated (not a bound): settling step ~ {p.settling_step}, transient peak ~ {p.transient_bound:.3g} "
            f"(initial error x hop gain^depth {p.depth}); observed: settling step {res.settling_step}, "
            f"transient peak {res.transient_peak:.3g}"
        )
