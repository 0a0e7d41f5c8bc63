"""A run judged and made a result: the verdict against the certificate (ρ_network and the design's
conditions), the information horizon and the settling window; the :class:`SimulationResult`; on
``[links]``, the error floors added to it. Used by :mod:`delaysync.simulation.run` for both of its
paths (one machine, a cluster).
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..analysis import verdict
from ..analysis.cascade import CascadeCertificate, hop_gain, rho_network
from ..analysis.certificate import failed_conditions
from ..analysis.floor import network_floor
from ..analysis.horizon import HorizonInfo, Prediction, information_horizon, predict
from ..closedloop import Group
from ..network import Tree
from .engines import EngineInput, EngineOutput
from .links import Links, error_floor, error_floor_by_depth
from .result import SimulationResult


@dataclass(frozen=True)
class Judged:
    verdict: object
    horizon: HorizonInfo
    cascade: CascadeCertificate
    prediction: Callable[[], Prediction | None]  #: computed when asked for (a sweep never asks)


def _prediction(groups, cascade, horizon: HorizonInfo, max_error: np.ndarray, bound: float) -> Prediction | None:
    """The certificate's prediction of the settling step and transient (None when ρ ∉ (0, 1) or no error yet)."""
    rho = cascade.rho_network
    early = max_error[: horizon.max_path_delay + 1]
    if not (0.0 < rho < 1.0 and np.isfinite(bound) and bound > 0 and np.any(np.isfinite(early))):
        return None
    e0 = float(np.nanmax(early))
    if not (np.isfinite(e0) and e0 > 0):
        return None
    g = groups[cascade.worst_model]
    gain = hop_gain(g.agent, g.controller, cascade.worst_coefficient)
    return predict(rho, horizon.depth, horizon.horizon, bound, e0, gain, horizon.max_path_delay)


def _design_checks(protocol):
    """The design certificate of ``protocol`` (computed once per protocol object: a sweep reuses one)."""
    cached = getattr(protocol, "_delaysync_design_certificate", None)
    if cached is not None:
        return cached
    cert = protocol.design_certificate() if hasattr(protocol, "design_certificate") else None
    try:
        object.__setattr__(protocol, "_delaysync_design_certificate", cert)
    except (AttributeError, TypeError):  # pragma: no cover - a protocol with __slots__
        pass
    return cert


def _stability(
    coefficients: Callable[[], np.ndarray], protocol, cascade: CascadeCertificate
) -> tuple[bool, str | None]:
    """Whether every certificate condition holds on this network, and which fail (``delaysync check``'s).

    ``coefficients()``: the c_i of the network (all of them, or only their distinct values), asked
    for only when the design has conditions on D̄ (a tree's c_i are N doubles).
    """
    failed = [] if cascade.rho_network < 1.0 else [f"rho_network = {cascade.rho_network:.6g} >= 1"]
    design = _design_checks(protocol)
    if design is not None:
        dbar = float(np.max(np.abs(1.0 - np.asarray(coefficients(), dtype=float))))
        failed = failed_conditions(design, dbar * design.rho_A, cascade.rho_network)
    if not failed:
        return True, None
    worst = f"agent {cascade.worst_agent}'s local loop, c = {cascade.worst_coefficient:.4g}"
    return False, "; ".join(failed) + (f"; {worst}" if cascade.rho_network >= 1.0 else "")


def judge(tree: Tree, groups: list[Group], out: EngineOutput, reference: np.ndarray, tolerance: float, protocol=None):
    """The verdict against the certificate, the information horizon and the settling window from ρ_network."""
    hinfo = information_horizon(tree)
    cascade = rho_network(tree, groups)
    return judge_reduced(
        hinfo,
        cascade,
        lambda: _distinct_coefficients(tree),
        tree.path_delays,
        groups,
        out,
        reference,
        tolerance,
        protocol,
    )


def _distinct_coefficients(tree: Tree) -> np.ndarray:
    """The c_i of ``tree``, or only their two values when every link has one weight (no N doubles)."""
    from ..network.tree import is_constant
    from ..network.weights import coupling_coefficients

    w = np.asarray(tree.weight)
    if is_constant(w) or w.size <= 2:
        return coupling_coefficients(np.asarray(w[:2], dtype=float))
    return np.asarray(tree.coefficients)


def judge_reduced(hinfo, cascade, coefficients, path_delays, groups, out, reference, tolerance: float, protocol=None):
    """:func:`judge` from what it reduces the tree to: a run whose tree no process holds uses it alone.

    ``coefficients()`` may give the network's distinct c_i only; ``path_delays`` κ_ir of every agent.
    """
    stable, reason = (
        (cascade.rho_network < 1.0, None) if protocol is None else _stability(coefficients, protocol, cascade)
    )
    rho = cascade.rho_network
    kw = dict(horizon=hinfo, rho=rho, stable=stable, reason=reason)
    v = verdict(out.errors_final, out.max_error, reference, tolerance, path_delays, **kw)
    pred = functools.lru_cache(maxsize=1)(
        functools.partial(_prediction, groups, cascade, hinfo, out.max_error, v.bound)
    )
    if not v.decided and 0.0 < rho < 1.0:
        p = pred()  # the hint needs the certificate's estimate of a transient not yet seen
        if p is not None:
            v = verdict(
                out.errors_final,
                out.max_error,
                reference,
                tolerance,
                path_delays,
                peak_estimate=p.transient_bound,
                **kw,
            )
    return Judged(v, hinfo, cascade, pred)


def make_result(tree, protocol, opt, inp: EngineInput, out: EngineOutput, j: Judged, secs, rec_idx, yr):
    """The SimulationResult of a judged run."""
    v = j.verdict
    return SimulationResult(
        labels=tree.labels,
        path_delays=tree.path_delays,
        steps=opt.steps,
        error_kind="output" if inp.hetero else "state",
        errors_final=out.errors_final,
        max_error=out.max_error,
        reference=inp.reference,
        reference_output=yr,
        simulate_seconds=secs,
        seed=opt.seed,
        protocol_kind=protocol.kind,
        errors=out.errors,
        recorded_labels=tuple(tree.labels[i] for i in rec_idx),
        states=out.states,
        outputs=out.outputs,
        engine=out.engine,
        extra={"setup_seconds": out.setup_seconds},
        verdict=v,
        horizon_info=j.horizon,
        rho_network=j.cascade.rho_network,
        prediction_source=j.prediction,
        engine_state=out.state,
        tree=tree if isinstance(tree, Tree) else None,  # a counter-based run's tree was never built
        model_index=_model_index(tree.n_agents, inp.groups),
        model_names=tuple(g.agent.name for g in inp.groups),
    )


def _model_index(N: int, groups: list[Group]) -> np.ndarray:
    """The group (model) of every agent, internal order (what the tree panel colours by)."""
    out = np.zeros(N, np.int32 if len(groups) > 1 else np.int8)
    if len(groups) == 1:
        return out
    for gi, g in enumerate(groups):
        out[g.index] = gi
    return out


def predicted_floor(tree: Tree, groups: list[Group], links: Links, xr, yr, steps: int, hetero: bool, exo) -> float:
    """The predicted floor at the deepest agent (:func:`delaysync.analysis.floor.network_floor`)."""
    pairs = [(g.agent, g.controller) for g in groups]
    with np.errstate(all="ignore"):  # an overflowing reference gives a non-finite floor (reported as null)
        return network_floor(pairs, tree, links, xr, yr, steps, hetero, exo).deepest


def _tail_max(out: EngineOutput, steps: int) -> np.ndarray | None:
    """Per agent, max over k ≥ ⌈3T/4⌉ of ‖e_i(k)‖: from the engine, else from recorded errors (else None)."""
    tm = out.extra.pop("tail_max", None)
    if tm is None and out.errors is not None:
        tail = out.errors[-(-3 * steps // 4) :]
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: no error in the window
            tm = np.nanmax(tail, axis=0) if tail.size else None
    return tm


def with_links(res: SimulationResult, links: Links, out: EngineOutput, tree: Tree) -> SimulationResult:
    """Add ``error_floor``, ``error_floor_by_depth``, ``best_lag_error`` (the max over agents at T),
    ``path_delay_rule`` and the links table to the result.

    On non-ideal links an unsynchronized run's message gives the floor rather than a plain "not synchronized".
    """
    best = out.extra.pop("best_lag_errors", None)
    best = res.errors_final if best is None else best  # ideal links: the window is the nominal lag alone
    floor = error_floor(res.max_error)
    tm = _tail_max(out, res.steps)
    by_depth = None if tm is None else error_floor_by_depth(tm, tree.depths)
    worst = float(np.nanmax(best)) if np.any(np.isfinite(best)) else float("nan")
    extra = {
        **res.extra,
        "error_floor": finite(floor),
        "error_floor_by_depth": by_depth,
        "best_lag_error": finite(worst),
        "path_delay_rule": links.path_delay_rule,
        "links": links.to_dict(),
    }
    v = res.verdict
    if not links.ideal and not res.synchronized and np.isfinite(floor):
        v = dataclasses.replace(
            v,
            message=f"non-ideal links (jitter {list(links.jitter)}, loss {links.loss:g}): steady-state error floor "
            f"{floor:.3g} (max over the last quarter), best-lag error at T {worst:.3g}, bound {res.bound:.3g}",
        )
    return dataclasses.replace(res, error_floor=floor, best_lag_errors=np.asarray(best), extra=extra, verdict=v)


def finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None
