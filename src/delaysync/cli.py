"""The ``delaysync`` command line (SPEC §5).

Exit codes: 0 success; 1 ran but did not synchronize; 2 bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ._files import atomic_write, check_output_path
from ._version import __version__
from .errors import DelaysyncError

EXIT_OK, EXIT_NOT_SYNC, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line, exit code 2
        sys.stderr.write(f"delaysync: error: {message}\n")
        raise SystemExit(EXIT_BAD_INPUT)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="delaysync", description="Scale-free delayed regulated synchronization of discrete-time MAS.")
    p.add_argument("--version", action="version", version=f"delaysync {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="simulate a scenario (file or built-in name)")
    r.add_argument("scenario")
    r.add_argument("--steps", type=int)
    r.add_argument("--seed", type=int)
    r.add_argument("--plot", metavar="FILE", help="write the figure (PNG, PDF, SVG)")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.add_argument("--out", metavar="FILE", help="write results (.npz), whole or not at all")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--engine", choices=["auto", "numpy", "compiled"], default="auto")
    d = sub.add_parser("design", help="print the designed protocol")
    d.add_argument("scenario")
    d.add_argument("--json", action="store_true")
    c = sub.add_parser("check", help="validate and print the certificate")
    c.add_argument("scenario")
    c.add_argument("--json", action="store_true")
    sub.add_parser("examples", help="list the built-in scenarios")
    s = sub.add_parser("show", help="print a built-in scenario's TOML")
    s.add_argument("name")
    w = sub.add_parser("sweep", help="run many random trials of one designed protocol (file or built-in name)")
    w.add_argument("sweep")
    w.add_argument("--trials", type=int, help="override the number of trials")
    w.add_argument("--out", metavar="FILE.csv", help="results table (default: NAME.csv)")
    w.add_argument("--resume", action="store_true", help="continue the table given by --out")
    w.add_argument("--rerun", type=int, metavar="TRIAL", help="re-run one trial alone")
    w.add_argument("--write-scenario", metavar="FILE.toml", help="with --rerun: write the trial as a scenario")
    w.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask distributed cluster")
    w.add_argument("--jobs", type=int, default=-1, help="joblib workers (default -1: all cores)")
    w.add_argument("--plot", metavar="FILE.png", help="write the sweep's figure")
    w.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    w.add_argument("--quiet", action="store_true", help="no progress line")
    return p


def _progress_bar(enabled: bool):
    if not enabled:
        return None
    state = {"t0": time.perf_counter(), "last": -1}

    def cb(k, T):
        pct = int(100 * k / max(T, 1))
        if pct == state["last"]:
            return
        state["last"] = pct
        bar = "#" * (pct // 4) + "-" * (25 - pct // 4)
        sys.stderr.write(f"\r[{bar}] {pct:3d}% step {k}/{T} {time.perf_counter() - state['t0']:.1f}s")
        if k >= T:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return cb


def _progress_enabled(quiet: bool) -> bool:
    return (not quiet) and sys.stderr.isatty() and not os.environ.get("CI")


def write_npz_atomic(path: str | Path, **arrays) -> None:
    """Write an .npz through a temporary file and an atomic rename: whole or not at all."""
    path = check_output_path(path, (".npz",), "--out")
    atomic_write(path, lambda tmp: np.savez_compressed(tmp, **arrays))


def _finite(obj):
    """JSON-safe copy: NaN and ±inf become null (JSON has no such numbers)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _check_plot_path(path: str) -> None:
    check_output_path(path, (".png", ".pdf", ".svg", ".jpg", ".jpeg"), "--plot")


def cmd_run(args) -> int:
    from .scenarios import load_scenario
    from .simulation import default_record

    if args.steps is not None and args.steps < 0:
        raise DelaysyncError(f"--steps must be ≥ 0; got {args.steps}")
    if args.seed is not None and args.seed < 0:
        raise DelaysyncError(f"--seed must be ≥ 0; got {args.seed}")
    if args.plot:
        _check_plot_path(args.plot)
    if args.out:
        check_output_path(args.out, (".npz",), "--out")
    sc = load_scenario(args.scenario)
    protocol = sc.design()
    record = default_record(sc.tree) if (args.plot or args.out) else None
    res = sc.simulate(protocol, steps=args.steps, seed=args.seed, record=record, record_errors=bool(args.out),
                      progress=_progress_bar(_progress_enabled(args.quiet)), engine=args.engine)
    summary = res.summary()
    if args.out:
        labels = np.array([str(lab) for lab in res.labels])
        err = res.errors
        write_npz_atomic(
            args.out, labels=labels, errors=err, path_delays=np.asarray(res.path_delays),
            max_error=res.max_error, errors_final=res.errors_final, reference=res.reference,
            recorded_labels=np.array([str(lab) for lab in res.recorded_labels]),
            states=res.states if res.states is not None else np.zeros((res.steps + 1, 0, 0)),
            outputs=res.outputs if res.outputs is not None else np.zeros((res.steps + 1, 0, 0)),
            scenario=np.array(sc.text), seed=np.array(-1 if res.seed is None else res.seed),
            # the resolved run: the network actually simulated (internal order, parent = index, -1 =
            # exosystem) and the effective options, whatever the file or the command line said
            parent=np.asarray(sc.tree.parent), weight=np.asarray(sc.tree.weight), delay=np.asarray(sc.tree.delay),
            protocol_delay=np.asarray(sc.tree.protocol_delay),
            resolved=np.array(json.dumps({"steps": res.steps, "seed": res.seed, "history": sc.history,
                                          "tolerance": sc.tolerance, "initial_scale": sc.initial_scale,
                                          "engine": res.engine, "root_delay": sc.tree.root_delay,
                                          "protocol": protocol.to_dict()}, default=str)),
            version=np.array(__version__), summary=np.array(json.dumps(_finite(summary), allow_nan=False)),
        )
    if args.plot:
        from .plotting import plot_result, save_figure

        save_figure(plot_result(res, sc.tree), args.plot)
    if args.json:
        print(json.dumps(_finite(summary), allow_nan=False))
    else:
        s = summary
        print(f"{sc.name}: {res.n_agents} agents, {res.steps} steps, protocol {res.protocol_kind} "
              f"({res.engine} engine, {res.simulate_seconds:.3f} s)")
        print(f"  max_i ||e_i(T)|| = {s['max_error_final']}, transient peak {s['transient_peak']}, "
              f"settling step {res.settling_step}")
        print(f"  {res.message}")
        if args.plot:
            print(f"  figure written to {args.plot}")
        if args.out:
            print(f"  results written to {args.out}")
    return EXIT_OK if res.synchronized else EXIT_NOT_SYNC


def cmd_design(args) -> int:
    from .scenarios import load_scenario

    sc = load_scenario(args.scenario)
    protocol = sc.design()
    d = {"scenario": sc.name, **protocol.to_dict()}
    if args.json:
        print(json.dumps(_finite(d), allow_nan=False))
        return EXIT_OK
    np.set_printoptions(precision=5, suppress=True, linewidth=110)
    print(f"{sc.name}: protocol {protocol.kind} (gains: {protocol.method})")
    print("K =\n", np.asarray(protocol.K))
    if protocol.H is not None:
        print("H =\n", np.asarray(protocol.H))
    if protocol.heterogeneous:
        t = protocol.target
        print(f"target model (uniform rank n_q = {t.n_q}):")
        print("  A =\n", t.A, "\n  B =\n", t.B, "\n  C =\n", t.C)
        for a, pre, ctrl in zip(protocol.models, protocol.precompensators, protocol.controllers_):
            print(f"model {a.name}: pre-compensator of order {pre.A_h.shape[0]}, controller order {ctrl.nc}, "
                  f"infinite-zero orders {list(pre.orders)}, invariant zeros {np.round(pre.zeros, 6).tolist()}")
            for k in ("A_h", "B_h", "C_h", "D_h", "E_h"):
                print(f"  {k} =\n", np.asarray(getattr(pre, k)))
            for k in ("Ac", "B1", "B2", "Bz", "Fc", "Hc"):
                print(f"  {k} =\n", getattr(ctrl, k))
    else:
        ctrl = protocol.controller
        for k in ("Ac", "B1", "B2", "Bz", "Fc", "Hc"):
            print(f"{k} =\n", getattr(ctrl, k))
    return EXIT_OK


def cmd_check(args) -> int:
    from .scenarios import load_scenario

    sc = load_scenario(args.scenario)
    protocol = sc.design()
    from .analysis import certify

    cert = certify(sc.tree, protocol, sc.agents_arg())
    if args.json:
        d = _finite({"scenario": sc.name, "protocol": protocol.kind, **cert})
        print(json.dumps(d, allow_nan=False, default=str))
        return EXIT_OK if cert["conditions_met"] else EXIT_NOT_SYNC
    net = cert["network"]
    print(f"{sc.name}: assumptions hold; network is a directed spanning tree of {net['agents']} agents "
          f"(depth {net['depth']}, max path delay {net['max_path_delay']})")
    print(f"  protocol: {protocol.kind}")
    a, b, c = ("Ar", "Br", "Cr") if protocol.heterogeneous else ("A", "B", "C")
    if protocol.heterogeneous:
        print(f"  target model (Ar, Br, Cr): uniform rank n_q = {protocol.target.n_q}, "
              f"{protocol.target.A.shape[0]} states")
    print(f"  rho({a} - {b}K)           = {cert['rho_A_minus_BK']:.6g}  (< 1 required)")
    if "rho_A_minus_HC" in cert:
        print(f"  rho({a} - H{c})           = {cert['rho_A_minus_HC']:.6g}  (< 1 required)")
    print(f"  max_i |dbar_ii| rho({a}) = {cert['max_dbar_ii_times_rho_A']:.6g}  (< 1 required; rho({a}) = "
          f"{cert['rho_A']:.6g})")
    for m in cert.get("models", []):
        print(f"  model {m['model']}: compensated agent matches the target (max |G - G_target| = "
              f"{m['tf_deviation']:.2e}), hidden modes spectral radius {m['hidden_spectral_radius']:.6g}")
    rho = cert.get("rho_closed_loop_delay_free")
    if rho is not None:
        print(f"  rho(delay-free closed loop) = {rho:.6g}")
    else:
        print("  rho(delay-free closed loop): skipped (N > 200)")
    print("  certificate: " + ("all conditions of the theorem are met" if cert["conditions_met"] else "FAILED"))
    return EXIT_OK if cert["conditions_met"] else EXIT_NOT_SYNC


def cmd_examples(args) -> int:
    import tomllib

    from .scenarios import builtin_names, builtin_text
    from .sweep import builtin_sweep_names, read_sweep_text

    print("scenarios (delaysync run NAME):")
    for name in builtin_names():
        print(f"  {name:24s} {tomllib.loads(builtin_text(name)).get('description', '')}")
    print("sweeps (delaysync sweep NAME):")
    for name in builtin_sweep_names():
        print(f"  {name:24s} {tomllib.loads(read_sweep_text(name)[0]).get('description', '')}")
    return EXIT_OK


def cmd_show(args) -> int:
    from .scenarios import builtin_names, builtin_text
    from .sweep import builtin_sweep_names, read_sweep_text

    if args.name not in builtin_names() and args.name in builtin_sweep_names():
        sys.stdout.write(read_sweep_text(args.name)[0])
    else:
        sys.stdout.write(builtin_text(args.name))
    return EXIT_OK


def cmd_sweep(args) -> int:
    from .sweep import hop_amplification, load_sweep, plot_sweep, rerun_trial, run_sweep, summarize

    if args.trials is not None and args.trials < 1:
        raise DelaysyncError(f"--trials must be ≥ 1; got {args.trials}")
    if args.plot:
        _check_plot_path(args.plot)
    if args.write_scenario is not None and args.rerun is None:
        raise DelaysyncError("--write-scenario needs --rerun TRIAL")
    sw = load_sweep(args.sweep, trials=args.trials)
    protocol = sw.scenario.design()
    if args.rerun is not None:
        target = check_output_path(args.write_scenario, (".toml",), "--write-scenario") if args.write_scenario \
            else None
        row, text = rerun_trial(sw, args.rerun, protocol)
        if target is not None:
            atomic_write(target, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
        if args.json:
            print(json.dumps(_finite(row), allow_nan=False))
        else:
            print(f"{sw.name} trial {row['trial']}: {row['generator']} tree, N = {row['N']}, depth {row['depth']}, "
                  f"max path delay {row['max_path_delay']}, horizon {row['horizon']}")
            print(f"  final error {row['final_error']:.3g} (bound {row['bound']:.3g}), transient peak "
                  f"{row['transient_peak']:.3g}, settling step {row['settling_step']}, "
                  f"{'synchronized' if row['synchronized'] else 'NOT synchronized'}")
            if args.write_scenario:
                print(f"  scenario written to {args.write_scenario}")
        return EXIT_OK if row["synchronized"] else EXIT_NOT_SYNC
    out = args.out or f"{sw.name}.csv"
    from .sweep import read_table

    before = len(read_table(Path(out))) if args.resume else 0
    show = _progress_enabled(args.quiet)
    t0 = time.perf_counter()

    def prog(done, total):
        if show:
            el = time.perf_counter() - t0
            sys.stderr.write(f"\r{done}/{total} trials, {el:.0f} s")
            sys.stderr.flush()

    rows = run_sweep(sw, out, resume=args.resume, jobs=args.jobs, scheduler=args.scheduler, progress=prog,
                     protocol=protocol)
    wall = time.perf_counter() - t0
    if show:
        sys.stderr.write("\n")
    amp = hop_amplification(protocol, np.linspace(*sw.weight_range(), 6))
    summary = summarize(sw, rows, amp)
    ran = len(rows) - before
    summary.update(out=out, trials_run_now=ran, wall_seconds=wall, trials_per_second=ran / wall if wall > 0 else None)
    if args.plot:
        plot_sweep(rows, args.plot, amp, title=f"{sw.name}: {summary['synchronized']}/{summary['trials']} synchronized")
        summary["plot"] = args.plot
    if args.json:
        print(json.dumps(summary, allow_nan=False, default=str))
    else:
        print(f"{sw.name}: {summary['trials']} trials, {summary['synchronized']} synchronized "
              f"(pass rate {100 * (summary['pass_rate'] or 0):.2f} %), {wall:.1f} s wall")
        print(f"  worst final error {summary['worst_error']} (trial {summary['worst_trial']}, "
              f"{summary['worst_error_over_bound']} of its bound)")
        if summary["failed"]:
            print(f"  failed trials: {summary['failed'][:20]}{' ...' if len(summary['failed']) > 20 else ''}")
        print(f"  largest N {summary['max_agents']}, depth {summary['max_depth']}, path delay "
              f"{summary['max_path_delay']}; {summary['extended']} trial(s) needed a longer horizon")
        g = summary["observed_growth_per_hop"]
        print(f"  transient peak grows with depth: observed x{g:.3g} per hop; per-hop amplification of the "
              f"designed protocol: H-inf norm {amp['hinf']:.4g}, growth rate {amp['growth_rate']:.4g} "
              f"(c in [{amp['c_range'][0]:.3g}, {amp['c_range'][1]:.3g}])" if g else
              f"  per-hop amplification: H-inf norm {amp['hinf']:.4g}, growth rate {amp['growth_rate']:.4g}")
        print(f"  results in {out}" + (f", figure in {args.plot}" if args.plot else ""))
    return EXIT_OK if not summary["failed"] else EXIT_NOT_SYNC


COMMANDS = {"run": cmd_run, "design": cmd_design, "check": cmd_check, "examples": cmd_examples, "show": cmd_show,
            "sweep": cmd_sweep}


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except DelaysyncError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        sys.stderr.write(f"delaysync: error: {msg}\n")
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # e.g. `delaysync design X | head`: the reader has gone, nothing to report
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return EXIT_OK
    except (TypeError, OSError) as exc:
        sys.stderr.write(f"delaysync: error: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}\n")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        sys.stderr.write("delaysync: interrupted\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
