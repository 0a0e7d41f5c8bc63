"""The ``delaysync`` command line: run, design, check, examples, show, sweep.

Exit codes: 0 success; 1 ran but did not synchronize; 2 bad input (a
:class:`~delaysync.errors.DelaysyncError`: one line on stderr naming the field); 3 an internal
error (any other exception is a bug: one line asking to report it, the traceback with
``--debug``); 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import traceback

import numpy as np

from ._version import __version__
from .errors import DelaysyncError
from .io.files import atomic_write_text, check_output_path
from .io.jsonout import dumps_json

EXIT_OK, EXIT_NOT_SYNC, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3
#: Largest --steps/--seed/--rerun the command line takes (int64 arithmetic must not overflow).
MAX_CLI_INT = 2**62


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line, exit code 2
        sys.stderr.write(f"delaysync: error: {message}\n")
        raise SystemExit(EXIT_BAD_INPUT)


def _debug_option(p: argparse.ArgumentParser, default) -> None:
    p.add_argument(
        "--debug", action="store_true", default=default, help="on an internal error (exit 3) print the traceback"
    )


def build_parser() -> argparse.ArgumentParser:
    """The parser of the ``delaysync`` command with all its subcommands.

    The documentation's CLI reference is rendered from it (sphinx-argparse), so it cannot drift
    from what ``delaysync`` accepts.

    Returns
    -------
    argparse.ArgumentParser
        Its errors print one line and exit with code 2.
    """
    p = _Parser(prog="delaysync", description="Scale-free delayed regulated synchronization of discrete-time MAS.")
    p.add_argument("--version", action="version", version=f"delaysync {__version__}")
    _debug_option(p, False)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _scenario_commands(sub)
    _sweep_command(sub)
    for sp in sub.choices.values():  # --debug after the command too (its default must not undo one before it)
        _debug_option(sp, argparse.SUPPRESS)
    return p


_parser = build_parser  # the name of delaysync 0.1


def _scenario_commands(sub) -> None:
    r = sub.add_parser("run", help="simulate a scenario (file or built-in name)")
    r.add_argument("scenario", help="a scenario TOML file, or a built-in name (see 'delaysync examples')")
    r.add_argument(
        "--steps",
        type=_steps_arg,
        metavar="N|auto",
        help="horizon T (default: the scenario's steps); 'auto': continue the run until the verdict is decided, "
        "up to a cap derived from the certificate",
    )
    r.add_argument("--seed", type=int, help="seed of the random initial states (default: the scenario's seed)")
    r.add_argument("--plot", metavar="FILE", help="write the figure (PNG, PDF, SVG)")
    _dpi_option(r)
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.add_argument(
        "--out", metavar="FILE", help="write results (.npz, .mat for MATLAB, .nc netCDF), whole or not at all"
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="spread this one run over a Dask cluster: its address, or local:W for a LocalCluster of W workers "
        "(bitwise the one-process results)",
    )
    r.add_argument(
        "--engine",
        choices=["auto", "numpy", "compiled", "subtree"],
        default="auto",
        help="simulation engine: numpy, compiled (numba), subtree (compiled kernels in preorder pieces: "
        "a few dozen bytes per agent), or auto (compiled for large runs, subtree when nothing else fits)",
    )
    d = sub.add_parser("design", help="print the designed protocol")
    d.add_argument("scenario", help="a scenario TOML file, or a built-in name")
    d.add_argument("--json", action="store_true", help="print gains, target, pre-compensators and generic form as JSON")
    c = sub.add_parser("check", help="validate and print the certificate")
    c.add_argument("scenario", help="a scenario TOML file, or a built-in name")
    c.add_argument("--json", action="store_true", help="print the certificate as one JSON object")
    c.add_argument(
        "--all-networks",
        action="store_true",
        help="also certify the design for every tree: rho(M(c)) < 1 for every coefficient c in (0, 1)",
    )
    t = sub.add_parser(
        "tune", help="design a string-stable protocol: least hop gain under the all-networks certificate"
    )
    t.add_argument("scenario", help="a scenario TOML file, or a built-in name (identical agents)")
    t.add_argument(
        "--max-rho", type=float, default=0.95, metavar="R", help="rho(M(c)) <= R over the weights' range (default 0.95)"
    )
    t.add_argument("--json", action="store_true", help="print the Pareto front and the chosen design as JSON")
    t.add_argument("--plot", metavar="FILE", help="draw the front with the scenario's and the classic design")
    t.add_argument("--write-scenario", metavar="FILE.toml", help="write the scenario with the tuned protocol")
    sub.add_parser("examples", help="list the built-in scenarios")
    s = sub.add_parser("show", help="print a built-in scenario's TOML")
    s.add_argument("name", help="a built-in scenario or sweep name")


def _dpi_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dpi", type=int, help="resolution of a raster --plot (default 200)")


def _sweep_command(sub) -> None:
    w = sub.add_parser("sweep", help="run many random trials of one designed protocol (file or built-in name)")
    w.add_argument("sweep", help="a sweep TOML file, or a built-in name (sweep-homogeneous, sweep-heterogeneous)")
    w.add_argument("--trials", type=int, help="override the number of trials")
    w.add_argument("--out", metavar="FILE.csv", help="results table (default: NAME.csv)")
    w.add_argument("--resume", action="store_true", help="continue the table given by --out")
    w.add_argument("--rerun", type=int, metavar="TRIAL", help="re-run one trial alone")
    w.add_argument("--write-scenario", metavar="FILE.toml", help="with --rerun: write the trial as a scenario")
    w.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask distributed cluster")
    w.add_argument("--jobs", type=int, default=-1, help="joblib workers (default -1: all cores)")
    w.add_argument("--plot", metavar="FILE.png", help="write the sweep's figure")
    _dpi_option(w)
    w.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    w.add_argument("--quiet", action="store_true", help="no progress line")


def _progress_bar(enabled: bool, desc: str = "steps"):
    """A tqdm bar on stderr (extra ``progress``) when enabled; none without tqdm."""
    if not enabled:
        return None
    from ._progress import TqdmProgress

    try:
        return TqdmProgress(desc)
    except ImportError:
        return None


def _progress_enabled(quiet: bool) -> bool:
    return (not quiet) and sys.stderr.isatty() and not os.environ.get("CI")


def _steps_arg(text: str):
    """``--steps``: an integer or ``auto`` (argparse reports anything else, exit 2)."""
    if text.strip() == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or 'auto'; got {text!r}") from None


def _cli_int(value, option: str, low: int = 0) -> int | None:
    """An integer option within [low, MAX_CLI_INT] (None stays None), else bad input naming it."""
    if value is not None and not low <= value <= MAX_CLI_INT:
        raise DelaysyncError(
            f"{option} must be {'≥ ' + str(low) if value < low else f'at most {MAX_CLI_INT}'}; got {value}"
        )
    return value


def _check_plot_path(path: str) -> None:
    check_output_path(path, (".png", ".pdf", ".svg", ".jpg", ".jpeg"), "--plot")


def _as_dict(obj) -> dict:
    """A typed result's dict (``to_dict()``), or the dict itself."""
    return obj.to_dict() if hasattr(obj, "to_dict") else dict(obj)


def cmd_run(args) -> int:
    from .io.npz import check_run_output, write_run_file
    from .io.scenario import load_scenario
    from .simulation import default_record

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
        from .simulation import distributed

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
    _string_stability(sc, protocol, res.steps)
    summary = _as_dict(res.summary())
    if args.out:
        write_run_file(args.out, res, sc, protocol, summary)
    if args.plot:
        from .plotting import plot_result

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


def _print_matrices(obj, names, indent: str = "") -> None:
    for k in names:
        print(f"{indent}{k} =\n", np.asarray(getattr(obj, k)))


def _print_heterogeneous_design(protocol) -> None:
    t = protocol.target
    print(f"target model (uniform rank n_q = {t.n_q}):")
    print("  A =\n", t.A, "\n  B =\n", t.B, "\n  C =\n", t.C)
    for a, pre, ctrl in zip(protocol.models, protocol.precompensators, protocol.controllers_):
        print(
            f"model {a.name}: pre-compensator of order {pre.A_h.shape[0]}, controller order {ctrl.nc}, "
            f"infinite-zero orders {list(pre.orders)}, invariant zeros {np.round(pre.zeros, 6).tolist()}"
        )
        _print_matrices(pre, ("A_h", "B_h", "C_h", "D_h", "E_h"), "  ")
        _print_matrices(ctrl, ("Ac", "B1", "B2", "Bz", "Fc", "Hc"), "  ")


def cmd_design(args) -> int:
    from .io.scenario import load_scenario

    sc = load_scenario(args.scenario)
    protocol = sc.design()
    if args.json:
        print(dumps_json({"scenario": sc.name, **protocol.to_dict()}))
        return EXIT_OK
    np.set_printoptions(precision=5, suppress=True, linewidth=110)
    print(f"{sc.name}: protocol {protocol.kind} (gains: {protocol.method})")
    if protocol.K is not None:  # a generic protocol (kind = "generic") has no K, H
        print("K =\n", np.asarray(protocol.K))
    if protocol.H is not None:
        print("H =\n", np.asarray(protocol.H))
    if protocol.heterogeneous:
        _print_heterogeneous_design(protocol)
    else:
        _print_matrices(protocol.controller, ("Ac", "B1", "B2", "Bz", "Fc", "Hc"))
    return EXIT_OK


def _print_certificate(sc, protocol, cert: dict) -> None:
    net = cert["network"]
    print(
        f"{sc.name}: assumptions hold; network is a directed spanning tree of {net['agents']} agents "
        f"(depth {net['depth']}, max path delay {net['max_path_delay']})"
    )
    print(f"  protocol: {protocol.kind}")
    a, b, c = ("Ar", "Br", "Cr") if protocol.heterogeneous else ("A", "B", "C")
    if protocol.heterogeneous:
        print(
            f"  target model (Ar, Br, Cr): uniform rank n_q = {protocol.target.n_q}, "
            f"{protocol.target.A.shape[0]} states"
        )
    if cert["rho_A_minus_BK"] is not None:  # None: a generic protocol (no K, H), certified by rho_network
        print(f"  rho({a} - {b}K)           = {cert['rho_A_minus_BK']:.6g}  (< 1 required)")
    if "rho_A_minus_HC" in cert:
        print(f"  rho({a} - H{c})           = {cert['rho_A_minus_HC']:.6g}  (< 1 required)")
    print(
        f"  max_i |dbar_ii| rho({a}) = {cert['max_dbar_ii_times_rho_A']:.6g}  (< 1 required; rho({a}) = "
        f"{cert['rho_A']:.6g})"
    )
    for m in cert.get("models", []):
        print(
            f"  model {m['model']}: compensated agent matches the target (max |G - G_target| = "
            f"{m['tf_deviation']:.2e}), hidden modes spectral radius {m['hidden_spectral_radius']:.6g}"
        )
    print(
        f"  rho_network = {cert['rho_network']:.6g}  (< 1 required: exact spectral radius of the delayed closed "
        f"loop on this network, the union of its {cert['distinct_local_loops']} distinct local loop(s))"
    )
    print("  certificate: " + ("all conditions of the theorem are met" if cert["conditions_met"] else "FAILED"))


def _print_all_networks(a: dict) -> None:
    """The all-networks certificate in words, with the c -> 0 limit explained."""
    how = "in closed form: each loop separates, rho(M(c)) = max(rho(F), (1 - c) rho(G))"
    how = how if a["closed_form"] else "on the grid, refined near the maxima"
    print(
        f"  every tree: rho(M(c)) over c in [{a['c_min']:.0e}, 1 - {1 - a['c_max']:.0e}] ({a['points']} points, "
        f"checked {how})"
    )
    print(
        f"    max over (0, 1)   = {a['rho_max']:.6g} at c = {a['c_at_max']:.3g};  "
        f"max over (0, 1/2] = {a['rho_max_half']:.6g} at c = {a['c_at_max_half']:.3g};  rho(M(1/2)) = "
        f"{a['rho_at_half']:.6g};  rho(M(1)) = {a['rho_limit_c1']:.6g}"
    )
    print(
        f"    c -> 0: rho(M(c)) -> rho(M(0)) = {a['rho_limit_c0']:.6g} (the loop with the network cut keeps A's "
        f"unit-circle modes), about 1 - {a['slope_c0']:.3g}·c: the supremum 1 is never attained, so tiny "
        "weights converge slowly but never destabilise"
    )
    verdict = "rho(M(c)) < 1 on the whole range: the design is certified for every tree, any N, any delays"
    if not a["all_below_one"]:
        verdict = f"FAILED: rho(M(c)) >= 1 from c = {a['first_violation']:.4g} (weight {_weight(a['first_violation'])})"
    print(f"    {verdict}")


def _weight(c: float) -> str:
    return "inf" if c >= 1 else f"{2 * c / (1 - c):.4g}"  # c = a/(2 + a)


def cmd_check(args) -> int:
    from .analysis import certify
    from .io.scenario import load_scenario

    sc = load_scenario(args.scenario)
    protocol = sc.design()
    cert = _as_dict(certify(sc.tree, protocol, sc.agents_arg()))
    ok = cert["conditions_met"]
    cert.update(_string_stability(sc, protocol, _check_steps(sc)))
    if args.all_networks:
        from .analysis.cascade import all_networks_certificate

        cert["all_networks"] = all_networks_certificate(protocol).to_dict()
        ok = ok and cert["all_networks"]["all_below_one"]
    if args.json:
        print(dumps_json({"scenario": sc.name, "protocol": protocol.kind, **cert}))
    else:
        _print_certificate(sc, protocol, cert)
        if args.all_networks:
            _print_all_networks(cert["all_networks"])
    return EXIT_OK if ok else EXIT_NOT_SYNC


def _check_steps(sc) -> int:
    """The horizon ``check`` evaluates the reference over: the scenario's, or the first segment of "auto"."""
    if sc.steps == "auto":
        from .analysis.horizon import information_horizon

        return information_horizon(sc.tree).first_auto_steps
    return sc.steps


def _string_stability(sc, protocol, steps: int, floor: float | None = None) -> dict:
    """``string_stability`` (and, with ``[links]``, ``predicted_error_floor``); the up-front warning on stderr.

    ``steps`` is the horizon the reference is evaluated over (a run's own, or :func:`_check_steps`);
    ``floor`` is a run's own prediction (``run``); ``check`` computes it over the horizon.
    """
    from .analysis.floor import network_floor
    from .analysis.string_stability import depth_warning, network_c_range, string_stability_cached

    pairs = list(protocol.controllers())
    stab = string_stability_cached(pairs, *network_c_range(sc.tree))
    out: dict = {"string_stability": stab.to_dict()}
    with np.errstate(all="ignore"):  # a reference that overflows has no amplitude: no floor, no warning
        xr = sc.exosystem.trajectory(0, steps + 1)
        yr = xr @ np.asarray(sc.exosystem.C, dtype=float).T
        amplitude = float(np.max(np.linalg.norm(yr, axis=1)))
        if sc.links is not None:
            if floor is None and np.isfinite(amplitude):
                floor = network_floor(
                    pairs, sc.tree, sc.links, xr, yr, steps, protocol.heterogeneous, sc.exosystem
                ).deepest
            out["predicted_error_floor"] = floor if floor is not None and np.isfinite(floor) else None
    if not np.isfinite(amplitude):
        return out
    line = depth_warning(stab, sc.tree.depth, floor, amplitude)
    if line:
        sys.stderr.write(f"delaysync: {line}\n")
    return out


def _tuned_text(sc, result) -> str:
    """The scenario's TOML with ``[protocol]`` replaced by the tuned design (``kind = "generic"``)."""
    from .io.toml import dump_toml, parse_toml

    d = parse_toml(sc.text, "scenario")
    d["protocol"] = {"kind": "generic", **result.protocol.controller.to_dict()}
    d["name"] = f"{sc.name}-tuned"
    d["description"] = (
        f"{sc.name} with its protocol replaced by 'delaysync tune --max-rho {result.max_rho:g}' "
        "(observer-based, output channel only)"
    )
    ch = result.chosen
    header = (
        f"{sc.name} with the protocol of 'delaysync tune --max-rho {result.max_rho:g}': observer-based on the\n"
        f"output channel alone (x-hat+ = A x-hat + B u + H (zeta-bar - C x-hat), u = -K x-hat, xi = 0),\n"
        f"rho = {ch.rho:.6g} over c in [{result.c_range[0]:.4g}, {result.c_range[1]:.4g}], hop gain {ch.hop_gain:.9g}\n"
        f"K = {ch.K.tolist()}\nH = {ch.H.tolist()}"
    )
    return dump_toml({k: d[k] for k in d if k != "protocol"} | {"protocol": d["protocol"]}, header)


def _classic_marks(sc, protocol, result) -> dict:
    """(ρ, hop gain) of the scenario's own design and of the classic low-gain design (Q = 0.1 I)."""
    from .analysis.cascade import local_loops
    from .analysis.string_stability import string_stability
    from .design.gains import dare_gain
    from .tuning import observer_protocol

    cs = np.unique(np.linspace(result.c_range[0], result.c_range[1], 9))
    out = {}
    H = protocol.H if getattr(protocol, "H", None) is not None else result.chosen.H
    classic = observer_protocol(sc.agent, dare_gain(sc.agent.A, sc.agent.B, 0.1 * np.eye(sc.agent.n)), H)
    for name, p in ((f"{sc.name} ({protocol.kind})", protocol), ("classic (low-gain K, Q = 0.1 I)", classic)):
        a, k = p.controllers()[0]
        rho = float(np.max(local_loops(a, k).radius(cs)))
        out[name] = (rho, string_stability(p, *result.gain_range, n_c=3).hop_gain)
    return out


def cmd_tune(args) -> int:
    from .analysis.cascade import all_networks_certificate
    from .analysis.string_stability import network_c_range
    from .io.scenario import load_scenario
    from .tuning import tune

    R = args.max_rho
    if not (0.0 < R < 1.0) or not np.isfinite(R):
        raise DelaysyncError(f"--max-rho must lie in (0, 1); got {R!r}")
    if args.plot is not None:
        _check_plot_path(args.plot)
    target = None
    if args.write_scenario is not None:
        target = check_output_path(args.write_scenario, (".toml",), "--write-scenario")
    sc = load_scenario(args.scenario)
    if sc.heterogeneous:
        raise DelaysyncError("tune: heterogeneous agents (Protocol 3) are not tuned (the family needs one agent model)")
    protocol = sc.design()
    c = np.asarray(sc.tree.coefficients, dtype=float)
    H0 = getattr(protocol, "H", None)
    result = tune(
        sc.agent, max_rho=R, c_range=(float(c.min()), float(c.max())), gain_range=network_c_range(sc.tree), H0=H0
    )
    if target is not None:
        atomic_write_text(target, _tuned_text(sc, result), what="--write-scenario")
    if args.plot:
        from .plotting import plot_tune

        plot_tune(result, args.plot, _classic_marks(sc, protocol, result), title=f"{sc.name}: rho against hop gain")
    ch = result.chosen
    if args.json:
        d = {"scenario": sc.name, **result.to_dict()}
        d["chosen"]["all_networks"] = all_networks_certificate(result.protocol).all_below_one
        print(dumps_json(d))
    else:
        print(f"{sc.name}: tuned {result.family}")
        print(f"  front (rho over c in [{result.c_range[0]:.4g}, {result.c_range[1]:.4g}], hop gain):")
        for p in result.front:
            print(
                f"    R = {p.max_rho:<5g} rho = {p.rho:.6g}  hop gain = {p.hop_gain:.9g}"
                f"{'  string-stable' if p.string_stable else ''}{'' if p.all_networks else '  (fails all-networks)'}"
            )
        print(
            f"  chosen: rho = {ch.rho:.6g}, hop gain = {ch.hop_gain:.9g} "
            f"({'string-stable' if ch.string_stable else 'not string-stable'}), all-networks certificate passes"
        )
        print(f"  K = {ch.K.tolist()}\n  H = {ch.H.tolist()}")
        if args.write_scenario:
            print(f"  scenario written to {args.write_scenario}")
        if args.plot:
            print(f"  figure written to {args.plot}")
    return EXIT_OK


def cmd_examples(args) -> int:
    from .io.scenario import builtin_names, builtin_text
    from .io.toml import parse_toml
    from .sweep.schema import builtin_sweep_names, read_sweep_text

    print("scenarios (delaysync run NAME):")
    for name in builtin_names():
        print(f"  {name:24s} {parse_toml(builtin_text(name), name).get('description', '')}")
    print("sweeps (delaysync sweep NAME):")
    for name in builtin_sweep_names():
        print(f"  {name:24s} {parse_toml(read_sweep_text(name)[0], name).get('description', '')}")
    return EXIT_OK


def cmd_show(args) -> int:
    from .io.scenario import builtin_names, builtin_text
    from .sweep.schema import builtin_sweep_names, read_sweep_text

    if args.name not in builtin_names() and args.name in builtin_sweep_names():
        sys.stdout.write(read_sweep_text(args.name)[0])
    else:
        sys.stdout.write(builtin_text(args.name))
    return EXIT_OK


def _cmd_rerun(args, sw, protocol) -> int:
    from .sweep.run import rerun_trial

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
    from .analysis.amplification import hop_amplification
    from .sweep.run import run_sweep
    from .sweep.schema import load_sweep
    from .sweep.summary import summarize
    from .sweep.table import read_table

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
        from .plotting import plot_sweep

        title = f"{sw.name}: {summary.synchronized}/{summary.trials} synchronized"
        plot_sweep(rows, args.plot, amp, title=title, dpi=args.dpi)
        summary.run["plot"] = args.plot
    if args.json:
        print(dumps_json(summary))
    else:
        _print_sweep(sw, summary.to_dict(), amp, wall, out, args.plot)
    return EXIT_OK if not summary.failed else EXIT_NOT_SYNC


COMMANDS = {
    "run": cmd_run,
    "design": cmd_design,
    "check": cmd_check,
    "examples": cmd_examples,
    "show": cmd_show,
    "sweep": cmd_sweep,
    "tune": cmd_tune,
}


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _internal_error(exc: BaseException, debug: bool) -> int:
    """Exit 3: a bug, not bad input. One line asking for a report; the traceback with --debug."""
    if debug:
        traceback.print_exception(exc, file=sys.stderr)
    sys.stderr.write(
        f"delaysync: internal error ({type(exc).__name__}: {_one_line(exc)}), please report it "
        f"to the delaysync maintainers with the command and its input files; "
        f"rerun with --debug for the traceback\n"
    )
    return EXIT_INTERNAL


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP) as an exception: the run unwinds like on Ctrl-C (workers stopped, temporary
    files removed) instead of dying at once and leaving loky's semaphores behind ("leaked semlock")."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum, frame):
    _mark_stopping()
    raise Terminated(signum)


def _raise_interrupt(signum, frame):
    _mark_stopping()
    raise KeyboardInterrupt


def _mark_stopping() -> None:
    mod = sys.modules.get("delaysync.sweep.executors")  # a sweep's workers: their threads go quiet
    if mod is not None:
        mod.stopping()


def _install_termination() -> dict:
    """Handlers turning SIGTERM/SIGHUP into :class:`Terminated` and SIGINT into KeyboardInterrupt, each
    marking a sweep as stopping first (main thread only); the old handlers, to restore."""
    import signal
    import threading

    old = {}
    if threading.current_thread() is threading.main_thread():
        for name in ("SIGTERM", "SIGHUP"):
            sig = getattr(signal, name, None)
            if sig is not None and signal.getsignal(sig) in (signal.SIG_DFL, None):
                old[sig] = signal.signal(sig, _raise_terminated)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            old[signal.SIGINT] = signal.signal(signal.SIGINT, _raise_interrupt)
    return old


def _restore_termination(old: dict) -> None:
    import signal

    for sig, handler in old.items():
        signal.signal(sig, handler)


def main(argv=None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    args = build_parser().parse_args(argv)
    old = _install_termination()
    try:
        return _main(args)
    finally:
        _restore_termination(old)


def _main(args) -> int:
    try:
        # every verdict is read from the numbers (a non-finite error is an overflow verdict, a
        # non-finite certificate a failed one): numpy's floating-point warnings would only add
        # stray lines with file paths to stderr (issue 17: generic entries of 1e100)
        with np.errstate(all="ignore"):
            return COMMANDS[args.command](args)
    except DelaysyncError as exc:
        sys.stderr.write(f"delaysync: error: {_one_line(exc)}\n")
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # e.g. `delaysync design X | head`: the reader has gone, nothing to report
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return EXIT_OK
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Terminated) else 2
        sys.stderr.write(f"delaysync: {'interrupted' if signum == 2 else 'terminated'}\n")
        return 128 + signum  # 130 for Ctrl-C, 143 for SIGTERM: the shell's convention
    except Exception as exc:  # noqa: BLE001 — any other exception is a bug: exit 3, never a bad-input code
        return _internal_error(exc, args.debug)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
