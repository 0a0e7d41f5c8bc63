"""Delayed-regulation errors and the synchronization verdict of a run.

e_i(k) = x_i(k) − x_r(k − κ_ir) (homogeneous, state; paper eq. (delayed-reg-sync)) or
y_i(k) − y_r(k − κ_ir) (heterogeneous, output; eq. (delayed-reg-sync-y)), defined for
k ≥ κ_ir. A finite run is judged synchronized when max_i ‖e_i(T)‖ ≤ tolerance ·
(1 + max_k ‖reference(k)‖), the numerical stand-in for the paper's limit e_i(k) → 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Verdict", "verdict", "error_bound", "is_synchronized", "settling_step"]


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


@dataclass(frozen=True)
class Verdict:
    """Whether a run synchronized, from when, against which bound, and why (one line).

    Attributes
    ----------
    synchronized : bool
    settling_step : int or None
        First step from which max_i ‖e_i(k)‖ ≤ bound holds to the end (never before max κ_ir).
    bound : float
        tolerance · (1 + max_k ‖reference(k)‖).
    tolerance : float
    transient_peak : float
        max_k max_i ‖e_i(k)‖ (NaN when no agent has an error yet).
    message : str
        The sentence printed by ``delaysync run``.
    """

    synchronized: bool
    settling_step: int | None
    bound: float
    tolerance: float
    transient_peak: float
    message: str

    def to_dict(self) -> dict:
        return {
            "synchronized": self.synchronized,
            "settling_step": self.settling_step,
            "tolerance": self.tolerance,
            "error_bound": self.bound,
            "transient_peak": self.transient_peak,
            "message": self.message,
        }


def _message(
    steps: int, first_complete: int, bound: float, errors_final: np.ndarray, sync: bool, settle: int | None
) -> str:
    if first_complete > steps:
        return (
            f"the horizon T = {steps} is shorter than the longest path delay {first_complete}: "
            "some agents have no error yet"
        )
    if not np.isfinite(bound) or not np.all(np.isfinite(errors_final)):
        return (
            "not synchronized: the run overflowed double precision (non-finite reference or errors); "
            "scale down exosystem.x0 or the initial states"
        )
    if sync:
        return f"synchronized: max_i ||e_i(T)|| <= {bound:.3g} from step {settle} on"
    return f"not synchronized: max_i ||e_i(T)|| = {np.nanmax(errors_final):.3g} > {bound:.3g}"


def verdict(
    errors_final: np.ndarray, max_error: np.ndarray, reference: np.ndarray, tolerance: float, path_delays: np.ndarray
) -> Verdict:
    """Judge a run from its per-agent final errors, per-step maximum error and undelayed reference.

    Parameters
    ----------
    errors_final : ndarray (N,)
        ‖e_i(T)‖ (NaN for agents with κ_ir > T).
    max_error : ndarray (T+1,)
        max_i ‖e_i(k)‖ over the agents that have an error at k.
    reference : ndarray (T+1, dim)
        x_r(k) or y_r(k), undelayed.
    tolerance : float
    path_delays : ndarray (N,)
        κ_ir.
    """
    steps = max_error.size - 1
    with np.errstate(all="ignore"):
        bound = error_bound(tolerance, reference)
    first_complete = int(np.max(path_delays))
    sync = is_synchronized(errors_final, bound)
    settle = settling_step(max_error, bound, first_complete) if sync else None
    with np.errstate(all="ignore"):
        peak = float(np.nanmax(max_error)) if np.any(~np.isnan(max_error)) else float("nan")
    msg = _message(steps, first_complete, bound, errors_final, sync, settle)
    return Verdict(sync, settle, bound, float(tolerance), peak, msg)
