"""Delayed-regulation errors and the synchronization verdict of a run.

e_i(k) = x_i(k) − x_r(k − κ_ir) (homogeneous, state; paper eq. (12)) or
y_i(k) − y_r(k − κ_ir) (heterogeneous, output; eq. (40)), defined for
k ≥ κ_ir. The bound is tolerance · (1 + max_k ‖reference(k)‖), the numerical stand-in for the
paper's limit e_i(k) → 0. A finite run is judged **synchronized** only when no longer run can
overturn it (:func:`verdict_from_errors`): every agent has an error, the bound holds from the
settling step to T, and it has held for a settling window after the information horizon — the
last step at which a signal reaches an agent for the first time
(:mod:`delaysync.analysis.horizon`) — and the certificate holds: when ρ_network ≥ 1 (a failed
certificate condition) the verdict is ``unstable`` whatever the errors look like at T, since
no finite run can show that an unstable error dynamics converges. One :class:`Verdict` type
carries every outcome; :attr:`Verdict.decided` says whether a longer run could change it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .horizon import ROUNDOFF_FACTOR, HorizonInfo, roundoff_floor, settling_window, steps_hint

__all__ = [
    "Verdict",
    "verdict",
    "verdict_from_errors",
    "error_bound",
    "is_synchronized",
    "settling_step",
    "STATUSES",
    "DECIDED",
]

#: Every value of :attr:`Verdict.status`.
STATUSES = (
    "synchronized",
    "roundoff",
    "horizon_short",
    "not_settled",
    "above_bound",
    "no_error_yet",
    "overflow",
    "unstable",
)
#: The statuses no longer run can change (the others name the horizon that would decide: ``steps_needed``).
DECIDED = ("synchronized", "roundoff", "overflow", "unstable")


def error_bound(tolerance: float, reference: np.ndarray) -> float:
    """tolerance · (1 + max_k ‖reference(k)‖) for a reference of shape (T+1, dim)."""
    ref_max = float(np.max(np.linalg.norm(reference, axis=1))) if reference.size else 0.0
    return float(tolerance) * (1.0 + ref_max)


def is_synchronized(errors_final: np.ndarray, bound: float) -> bool:
    """Every agent has an error at T (κ_ir ≤ T) and max_i ‖e_i(T)‖ ≤ bound (the bound alone, no horizon)."""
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
        Only True when a longer run cannot overturn it (status "synchronized").
    settling_step : int or None
        First step from which max_i ‖e_i(k)‖ ≤ bound holds to the end (never before max κ_ir);
        None unless synchronized.
    bound : float
        tolerance · (1 + max_k ‖reference(k)‖).
    tolerance : float
    transient_peak : float
        max_k max_i ‖e_i(k)‖ (NaN when no agent has an error yet).
    message : str
        The sentence printed by ``delaysync run``: why, and what horizon would do.
    status : str
        One of :data:`STATUSES`: "synchronized"; "roundoff" (the bound lies below the float64
        floor ≈ 100·ε·peak: synchronized to round-off, exit code 1); "horizon_short" (T ends
        before the information horizon plus the settling window); "not_settled" (the bound has
        not held for the window yet); "above_bound"; "no_error_yet" (T < max κ_ir); "overflow";
        "unstable" (a certificate condition fails, ρ_network ≥ 1: never synchronized, exit 1).
    steps_needed : int or None
        Undecided verdicts: a horizon at which the run decides (the "run at least R steps" of
        the message). Synchronized: max(s, H) + window, the shortest horizon that gives this
        verdict. None for the other decided verdicts.
    window : int
        The settling window (steps the bound must hold after the information horizon).
    information_horizon : int or None
        H = max_i H_i (None when judged without the tree, by the bound alone).
    roundoff_floor : float
        ≈ 100·ε·max(peak, 1), the smallest error float64 resolves after this transient.

    Examples
    --------
    >>> import delaysync as ds
    >>> v = ds.load_scenario("paper-ex1-case1").simulate().verdict
    >>> v.status, v.synchronized, v.settling_step, v.exit_code
    ('synchronized', True, 48, 0)
    """

    synchronized: bool
    settling_step: int | None
    bound: float
    tolerance: float
    transient_peak: float
    message: str
    status: str = ""
    steps_needed: int | None = None
    window: int = 0
    information_horizon: int | None = None
    roundoff_floor: float = float("nan")
    rho: float | None = None

    @property
    def exit_code(self) -> int:
        """0 synchronized, 1 not (also for "synchronized to round-off" and "unstable")."""
        return 0 if self.synchronized else 1

    @property
    def decided(self) -> bool:
        """True when no longer run can change the verdict (status in :data:`DECIDED`)."""
        return self.status in DECIDED

    def to_dict(self) -> dict:
        return {
            "synchronized": self.synchronized,
            "settling_step": self.settling_step,
            "tolerance": self.tolerance,
            "error_bound": self.bound,
            "transient_peak": self.transient_peak,
            "message": self.message,
            "status": self.status,
            "steps_needed": self.steps_needed,
            "settling_window": self.window,
            "information_horizon": self.information_horizon,
            "roundoff_floor": self.roundoff_floor,
            "decided": self.decided,
            "rho_network": self.rho,
        }


def _first_settled(ok: np.ndarray) -> int | None:
    """First k with ok[k:] all True (None when ok[-1] is False)."""
    if ok.size == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return int(bad[-1]) + 1 if bad.size else 0


def nan_max(x: np.ndarray) -> float:
    """max of ``x`` ignoring NaN (NaN when all are NaN or ``x`` is empty), as ``np.nanmax`` gives it.

    ``np.fmax.reduce`` skips NaN without the N-sized copy and masks that ``np.nanmax`` makes: a
    verdict over 10⁸ agents' final errors would otherwise allocate 0.8 GB to find one number.
    """
    x = np.asarray(x)
    if x.size == 0:
        return float("nan")
    with np.errstate(all="ignore"):
        return float(np.fmax.reduce(x, axis=None))


def _bound_ok(e: np.ndarray, bound: float) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.asarray(e <= bound)


#: The message of an ``overflow`` verdict (both rules).
_OVERFLOW_MESSAGE = (
    "not synchronized: the run overflowed double precision (non-finite reference or errors); "
    "scale down exosystem.x0 or the initial states"
)


def _no_error_message(T: int, first: int) -> str:
    return f"the horizon T = {T} is shorter than the longest path delay {first}: some agents have no error yet"


def _not_settled_message(s: int, w: int, H: int, steps: int) -> str:
    return (
        f"not synchronized yet: the bound has held only since k = {s} (it must hold {w} steps after the "
        f"information horizon {H}); run at least {steps} steps"
    )


def _horizon_short_message(horizon: HorizonInfo, T: int, w: int, steps: int) -> str:
    H = int(horizon.horizon)
    late = "delivers" if H > T else "delivered"
    return (
        f"not synchronized: {horizon.describe().replace(' delivers ', f' {late} ')}, "
        f"{'after' if H > T else 'within'} the horizon T = {T}, and the bound must then hold for {w} steps "
        f"to rule out a later jump; run at least {steps} steps"
    )


def _roundoff_message(floor: float, peak: float, bound: float, final: float) -> str:
    return (
        f"synchronized to round-off: floor ≈ {floor:.3g} ({ROUNDOFF_FACTOR:g}·ε·peak, peak {peak:.3g}) "
        f"is above the bound {bound:.3g}; max_i ||e_i(T)|| = {final:.3g}. float64 cannot reach the "
        "bound: a tolerance giving a bound above the floor can"
    )


def _unstable_message(rho: float | None, reason: str | None, final: float, bound: float) -> str:
    rho = float("nan") if rho is None else rho
    why = reason or f"rho_network = {rho:.6g} >= 1"
    if "rho_network" not in why:
        why += f" (rho_network = {rho:.6g})"
    return (
        f"unstable: {why}: a certificate condition fails, so no horizon can show that the delayed error "
        f"dynamics converge (max_i ||e_i(T)|| = {final:.3g}, bound {bound:.3g})"
    )


def verdict_from_errors(
    max_error,
    bound: float,
    horizon: HorizonInfo,
    window: int,
    *,
    floor: float | None = None,
    tolerance: float = float("nan"),
    rho: float | None = None,
    stable: bool | None = None,
    peak_estimate: float | None = None,
    reason: str | None = None,
) -> Verdict:
    """The verdict of a run from its per-step maximal error (a pure function).

    Parameters
    ----------
    max_error : array_like (T+1,)
        max_i ‖e_i(k)‖ over the agents that have an error at k (NaN when none).
    bound : float
        tolerance · (1 + max_k ‖reference(k)‖).
    horizon : HorizonInfo
        From :func:`delaysync.analysis.horizon.information_horizon`.
    window : int
        From :func:`delaysync.analysis.horizon.settling_window`.
    floor : float, optional
        Round-off floor; default :func:`~delaysync.analysis.horizon.roundoff_floor` of the peak.
    tolerance : float, optional
        Recorded in the verdict only.
    rho : float, optional
        ρ_network: for the "run at least R steps" hint and the ``unstable`` verdict.
    stable : bool, optional
        Whether every certificate condition holds; default ``rho < 1`` (True without ``rho``).
        False gives ``unstable``, whatever the errors.
    peak_estimate : float, optional
        The certificate's estimate of the transient peak (initial error · hop_gain^depth), used
        by the hint while the run has not yet seen its whole transient.
    reason : str, optional
        Which condition failed, for the ``unstable`` message.

    Returns
    -------
    Verdict
        ``unstable`` when a certificate condition fails; otherwise synchronized when
        T ≥ max κ_ir, the bound holds from the settling step s to T and T ≥ max(s, H) + window.
        An undecided verdict's ``steps_needed`` is :func:`~delaysync.analysis.horizon.steps_hint`.
    """
    e = np.asarray(max_error, dtype=float)
    T, H, first, w = e.size - 1, int(horizon.horizon), int(horizon.max_path_delay), int(window)
    need = max(H, first) + w
    peak = nan_max(e)
    floor = roundoff_floor(peak) if floor is None else float(floor)
    r = None if rho is None else float(rho)
    if stable is None:
        stable = r is None or r < 1.0  # NaN (a non-finite loop) is not stable either

    def out(sync, status, settle, steps, msg):
        return Verdict(sync, settle, float(bound), float(tolerance), peak, msg, status, steps, w, H, floor, r)

    final = float(e[-1]) if e.size else float("nan")
    if not stable:
        return out(False, "unstable", None, None, _unstable_message(r, reason, final, bound))
    big = peak if peak_estimate is None or not np.isfinite(peak_estimate) else max(peak, float(peak_estimate))
    big = big if np.isfinite(big) else float(peak_estimate or 0.0)

    def hint(at_T: float | None = None) -> int:
        return steps_hint(T, H, first, horizon.depth, r, bound, big, at_T)

    if first > T:
        steps = max(need, hint())
        return out(False, "no_error_yet", None, steps, f"{_no_error_message(T, first)}; run at least {steps} steps")
    tail = e[first:]
    if not np.isfinite(bound) or not np.all(np.isfinite(tail)):
        return out(False, "overflow", None, None, _OVERFLOW_MESSAGE)
    s = _first_settled(_bound_ok(tail, bound))
    s = None if s is None else s + first
    final = float(tail[-1])
    if T < H + w:
        steps = max(need, (H if s is None else max(s, H)) + w, hint(final if T >= H else None))
        return out(False, "horizon_short", None, steps, _horizon_short_message(horizon, T, w, steps))
    if s is None:
        if floor > bound and final <= floor:
            return out(False, "roundoff", None, None, _roundoff_message(floor, peak, bound, final))
        msg = f"not synchronized: max_i ||e_i(T)|| = {final:.3g} > {bound:.3g}"
        steps = hint(final)
        return out(False, "above_bound", None, steps, msg + (f"; run at least {steps} steps" if r is not None else ""))
    start = max(s, H)
    if T < start + w:
        return out(False, "not_settled", None, start + w, _not_settled_message(s, w, H, start + w))
    return out(True, "synchronized", s, start + w, f"synchronized: max_i ||e_i(T)|| <= {bound:.3g} from step {s} on")


def _plain_verdict(errors_final, max_error, bound, tolerance, first_complete) -> Verdict:
    """The bound alone at T (no information horizon): the rule of delaysync 0.1."""
    steps = max_error.size - 1
    sync = is_synchronized(errors_final, bound)
    settle = settling_step(max_error, bound, first_complete) if sync else None
    peak = nan_max(max_error)
    if first_complete > steps:
        status, msg = "no_error_yet", _no_error_message(steps, first_complete)
    elif not np.isfinite(bound) or not np.all(np.isfinite(errors_final)):
        status, msg = "overflow", _OVERFLOW_MESSAGE
    elif sync:
        status, msg = "synchronized", f"synchronized: max_i ||e_i(T)|| <= {bound:.3g} from step {settle} on"
    else:
        status = "above_bound"
        msg = f"not synchronized: max_i ||e_i(T)|| = {nan_max(errors_final):.3g} > {bound:.3g}"
    return Verdict(sync, settle, bound, float(tolerance), peak, msg, status, roundoff_floor=roundoff_floor(peak))


def verdict(
    errors_final: np.ndarray,
    max_error: np.ndarray,
    reference: np.ndarray,
    tolerance: float,
    path_delays: np.ndarray,
    *,
    horizon: HorizonInfo | None = None,
    rho: float | None = None,
    stable: bool | None = None,
    peak_estimate: float | None = None,
    reason: str | None = None,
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
    horizon : HorizonInfo, optional
        The network's information horizon: with it the verdict is the one no longer run can
        overturn (:func:`verdict_from_errors`, what :func:`delaysync.simulate` uses); without
        it the bound alone at T is judged (the 0.1 rule, kept for callers without a tree).
    rho : float, optional
        ρ_network, for the settling window (:func:`~delaysync.analysis.horizon.settling_window`),
        the hint and the ``unstable`` verdict (ρ_network ≥ 1).
    stable, peak_estimate, reason : optional
        As for :func:`verdict_from_errors`.
    """
    with np.errstate(all="ignore"):
        bound = error_bound(tolerance, reference)
    first_complete = int(np.max(path_delays))
    if horizon is None:
        return _plain_verdict(errors_final, max_error, bound, tolerance, first_complete)
    peak = nan_max(max_error)
    window = settling_window(rho, peak, bound, horizon.depth) if math.isfinite(bound) else settling_window(None, 0, 0)
    return verdict_from_errors(
        max_error,
        bound,
        horizon,
        window,
        tolerance=tolerance,
        rho=rho,
        stable=stable,
        peak_estimate=peak_estimate,
        reason=reason,
    )
