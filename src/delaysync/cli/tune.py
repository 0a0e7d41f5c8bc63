"""``delaysync tune``: the Pareto front of string-stable designs, the tuned scenario's TOML."""

from __future__ import annotations

import numpy as np

from ..errors import DelaysyncError
from ..io.files import atomic_write_text, check_output_path
from ..io.jsonout import dumps_json
from .parser import EXIT_OK, _check_plot_path


def _tuned_text(sc, result) -> str:
    """The scenario's TOML with ``[protocol]`` replaced by the tuned design (``kind = "generic"``)."""
    from ..io.toml import dump_toml, parse_toml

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
    from ..analysis.cascade import local_loops
    from ..analysis.string_stability import string_stability
    from ..design.gains import dare_gain
    from ..tuning import observer_protocol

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
    from ..analysis.cascade import all_networks_certificate
    from ..analysis.string_stability import network_c_range
    from ..io.scenario import load_scenario
    from ..tuning import tune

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
        from ..plotting import plot_tune

        plot_tune(result, args.plot, _classic_marks(sc, protocol, result), title=f"{sc.name}: rho against hop gain")
    ch = result.chosen
    if args.json:
        d = {"scenario": sc.name, **result.to_dict()}
        d["chosen"]["all_networks"] = all_networks_certificate(result.protocol).all_below_one
        print(dumps_json(d))
    else:
        print(f"{sc.name}: tuned {result.family}")
        print(f"  front (rho over c in [{result.c_range[0]:.4g}, {result.c_range[1]:.4g}], hop gain, noise gain):")
        for p in result.front:
            print(
                f"    R = {p.max_rho:<5g} rho = {p.rho:.6g}  hop gain = {p.hop_gain:.9g}"
                f"  noise gain = {p.noise_gain:.4g}"
                f"{'  string-stable' if p.string_stable else ''}{'' if p.all_networks else '  (fails all-networks)'}"
            )
        print(
            f"  chosen: rho = {ch.rho:.6g}, hop gain = {ch.hop_gain:.9g}, noise gain = {ch.noise_gain:.4g} "
            f"({'string-stable' if ch.string_stable else 'not string-stable'}), all-networks certificate passes"
        )
        print(f"  K = {ch.K.tolist()}\n  H = {ch.H.tolist()}")
        if args.write_scenario:
            print(f"  scenario written to {args.write_scenario}")
        if args.plot:
            print(f"  figure written to {args.plot}")
    return EXIT_OK
