"""Delayed-regulation errors, the synchronization verdict and the design certificate.

e_i(k) = x_i(k) − x_r(k − κ_ir) (homogeneous, state) or y_i(k) − y_r(k − κ_ir)
(heterogeneous, output), defined for k ≥ κ_ir (SPEC §2). The run is synchronized when
max_i ‖e_i(T)‖ ≤ tolerance · (1 + max_k ‖reference(k)‖) (SPEC §5).
"""

from __future__ import annotations

import numpy as np

from .closedloop import closed_loop_matrix, coefficients, make_groups
from .models import spectral_radius


def error_bound(tolerance: float, reference: np.ndarray) -> float:
    """tolerance · (1 + max_k ‖reference(k)‖) for a reference of shape (T+1, dim)."""
    ref_max = float(np.max(np.linalg.norm(reference, axis=1))) if reference.size else 0.0
    return float(tolerance) * (1.0 + ref_max)


def is_synchronized(errors_final: np.ndarray, bound: float) -> bool:
    """Every agent has an error at T (κ_ir ≤ T) and max_i ‖e_i(T)‖ ≤ bound."""
    if errors_final.size == 0 or not np.all(np.isfinite(errors_final)) or not np.isfinite(bound):
        return False
    return bool(np.max(errors_final) <= bound)


def settling_step(max_error: np.ndarray, bound: float, first_complete: int) -> int | None:
    """First k ≥ first_complete from which max_i ‖e_i(k)‖ ≤ bound holds to the end (None if never).

    ``first_complete`` is max_i κ_ir: before it some agent has no error yet, so the bound
    cannot hold "for every agent".
    """
    T = max_error.size - 1
    if first_complete > T:
        return None
    ok = np.asarray(max_error <= bound)
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    k = int(bad[-1]) + 1 if bad.size else 0
    return max(k, int(first_complete))


def network_certificate(tree, groups, protocol_rho_A: float, dense_limit: int = 200) -> dict:
    """The graph-dependent part of the certificate: max_i |d̄_ii|·ρ(A) and, for N ≤ dense_limit,
    the spectral radius of the full delay-free closed loop."""
    dii = 1.0 - coefficients(tree)
    out = {"max_dbar_ii": float(np.max(np.abs(dii))), "max_dbar_ii_times_rho_A": float(np.max(np.abs(dii))
                                                                                        * protocol_rho_A)}
    if tree.n_agents <= dense_limit:
        out["rho_closed_loop_delay_free"] = spectral_radius(closed_loop_matrix(tree, groups))
    else:
        out["rho_closed_loop_delay_free"] = None
    return out


def certify(tree, protocol, agents=None, dense_limit: int = 200) -> dict:
    """The certificate of ``delaysync check`` (SPEC §5) for a designed protocol on a network.

    Graph-free part (from the design): ρ(A − BK), ρ(A − HC) (on the target model for
    Protocol 3) and, per heterogeneous model, the transfer-function match and hidden modes.
    Network part: max_i |d̄_ii|·ρ(A) and, for N ≤ ``dense_limit``, ρ of the delay-free closed loop.
    ``conditions_met`` is True when every quantity meets the theorem's condition.
    """
    cert = protocol.certificate()
    groups = [(g.agent, g.controller, g.index) for g in make_groups(tree, protocol, agents)]
    cert.update(network_certificate(tree, groups, cert["rho_A"], dense_limit))
    ok = cert["rho_A_minus_BK"] < 1 and cert.get("rho_A_minus_HC", 0.0) < 1 and cert["max_dbar_ii_times_rho_A"] < 1
    if cert.get("rho_closed_loop_delay_free") is not None:
        ok = ok and cert["rho_closed_loop_delay_free"] < 1
    for m in cert.get("models", []):
        ok = ok and m["tf_deviation"] < 1e-6 and m["hidden_spectral_radius"] < 1
    cert["conditions_met"] = bool(ok)
    cert["network"] = tree.summary()
    return cert
