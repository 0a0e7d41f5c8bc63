"""``delaysync design`` and ``delaysync check``: the protocol and the certificate in words, and the
string-stability line (stderr) that ``run`` prints too."""

from __future__ import annotations

import sys

import numpy as np

from ..io.jsonout import dumps_json
from .parser import EXIT_NOT_SYNC, EXIT_OK


def _as_dict(obj) -> dict:
    """A typed result's dict (``to_dict()``), or the dict itself."""
    return obj.to_dict() if hasattr(obj, "to_dict") else dict(obj)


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
    from ..io.scenario import load_scenario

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
    from ..analysis import certify
    from ..io.scenario import load_scenario

    sc = load_scenario(args.scenario)
    protocol = sc.design()
    cert = _as_dict(certify(sc.tree, protocol, sc.models_arg()))
    ok = cert["conditions_met"]
    cert.update(_string_stability(sc, protocol, _check_steps(sc)))
    if args.all_networks:
        from ..analysis.cascade import all_networks_certificate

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
        from ..analysis.horizon import information_horizon

        return information_horizon(sc.tree).first_auto_steps
    return sc.steps


def _string_stability(sc, protocol, steps: int, floor: float | None = None, res=None) -> dict:
    """``string_stability`` (and, with ``[links]``, ``predicted_error_floor``); the up-front warning on stderr.

    ``steps`` is the horizon the reference is evaluated over (a run's own, or :func:`_check_steps`);
    ``floor`` is a run's own prediction (``run``); ``check`` computes it over the horizon. ``res``
    (``run``): a run whose counter-based tree was never built gives the depth it found.
    """
    from ..analysis.floor import network_floor
    from ..analysis.string_stability import depth_warning, network_c_range
    from ..io.memo import string_stability_memo

    pairs = list(protocol.controllers())
    lazy = res is not None and res.network_c_range is not None and not sc.tree_built and sc.links is None
    c_range = res.network_c_range if lazy else network_c_range(sc.tree)
    stab = string_stability_memo(pairs, *c_range)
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
    line = depth_warning(stab, res.horizon_info.depth if lazy else sc.tree.depth, floor, amplitude)
    if line:
        sys.stderr.write(f"delaysync: {line}\n")
    return out
