"""Runs that decide their own horizon: the look-ahead of an undecided verdict and ``steps = "auto"``.

Both continue a run from its state (:class:`~.engines.EngineState`), bit for bit one longer run, so
the verdict they report is the one of that longer run. They call :func:`~.run.simulate`, which is
passed in (this module sits below :mod:`.run`, which dispatches to it).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..analysis.horizon import auto_cap, information_horizon
from ..errors import DelaysyncError
from ..network import Tree
from . import engines
from .engines import EngineOutput
from .links import Links
from .result import SimulationResult

__all__ = ["LOOK_AHEAD_FACTOR", "continue_undecided", "simulate_auto"]

#: A look-ahead continues a run by at most this many times its horizon T (so it at most doubles the work).
LOOK_AHEAD_FACTOR = 1


def continue_undecided(simulate, v, T: int, out: EngineOutput, system: tuple, args: dict):
    """Decide a ``not_settled`` verdict at T by continuing the run to max(s, H) + window (≤ 2T).

    The continuation gives bit for bit the errors of one longer run; its verdict on [0, T_L] is
    the one no longer run overturns, and the bound's holding on [T, T_L] is checked, not assumed.
    ``simulate`` is :func:`~.run.simulate` (passed in: this module sits below it).
    """

    def longer(target: int):
        return simulate(*system, target, **args, engine=out.engine, resume_from=out.state, look_ahead=False)

    return decide_by_longer_run(v, T, longer)


def decide_by_longer_run(v, T: int, longer):
    """:func:`continue_undecided`'s rule, the longer run given as ``longer(target)`` (a cluster reruns it afresh)."""
    target = int(v.steps_needed)
    if target - T > LOOK_AHEAD_FACTOR * max(T, 1):
        return v
    try:
        ext = longer(target)
    except DelaysyncError:  # e.g. the longer run does not fit in memory now: the verdict stays undecided
        return v
    lv = ext.verdict
    if lv.status == "synchronized":
        return dataclasses.replace(
            lv,
            message=(
                f"{lv.message} (checked by continuing the run to k = {target}: the bound held "
                f"{lv.window} steps after max(s, H) = {target - lv.window})"
            ),
        )
    broke = np.flatnonzero(~(ext.max_error[T + 1 :] <= v.bound))
    at = f" but not at k = {T + 1 + int(broke[0])}" if broke.size else ""
    steps = max(target + 1, lv.steps_needed or 0)
    return dataclasses.replace(
        v,
        steps_needed=steps,
        message=f"not synchronized yet: the bound holds at T = {T}{at} (checked by continuing the run); "
        f"run at least {steps} steps",
    )


def _auto_cap_of(res: SimulationResult) -> int:
    """:func:`auto_cap` from a result: its horizon, ρ_network and the larger of its peak and the estimate."""
    h, p = res.horizon_info, res.prediction
    peak = res.transient_peak if np.isfinite(res.transient_peak) else 0.0
    if p is not None and np.isfinite(p.transient_bound):
        peak = max(peak, p.transient_bound)
    return auto_cap(h.horizon, h.max_path_delay, h.depth, res.rho_network, res.bound, peak)


def _switch_to_compiled(engine: str, res: SimulationResult, n_agents: int, steps: int) -> bool:
    """engine="auto", a numpy segment, and the next horizon past the compiled engine's crossover."""
    big = n_agents * (steps + 1) >= engines.AUTO_MIN_AGENT_STEPS
    return engine == "auto" and res.engine == "numpy" and big and engines.compiled_available()


def simulate_auto(
    simulate, tree, protocol, exosystem, args, record, record_errors, progress, engine, keep_state, resume_from
):
    """``simulate(steps="auto")``: continue from the state until the verdict is decided or the cap is reached.

    ``simulate`` is :func:`~.run.simulate`; ``args`` its keyword arguments common to every segment.
    """
    lk = None if args["links"] is None else Links.from_table(args["links"])
    if lk is not None and not lk.ideal:
        raise DelaysyncError(
            "simulation.steps = 'auto' needs ideal links: on non-ideal links the result is an error floor, "
            "which no horizon decides; give an integer number of steps"
        )
    if resume_from is not None:
        raise DelaysyncError("resume_from: give an integer simulation.steps to continue a run, not 'auto'")
    if not isinstance(tree, Tree):
        raise DelaysyncError(f"tree must be a delaysync Tree; got {type(tree).__name__}")
    T = information_horizon(tree).first_auto_steps
    res = simulate(
        tree, protocol, exosystem, T, **args, progress=progress, engine=engine, keep_state=True, look_ahead=False
    )
    cap, segments = _auto_cap_of(res), 1
    while not res.verdict.decided and res.steps < cap:
        want = res.verdict.steps_needed or 0
        stride = max(res.settling_window, math.ceil(res.steps / 2))
        nxt = min(cap, want if want > res.steps else res.steps + stride, res.steps + stride)
        nxt = max(nxt, res.steps + 1)
        # past the crossover engine="auto" runs compiled, as a plain run of nxt steps would: restart there
        # (a continuation keeps its engine, and the numpy engine steps in Python: minutes at 10⁶ steps)
        restart = _switch_to_compiled(engine, res, tree.n_agents, nxt)
        res = simulate(
            tree,
            protocol,
            exosystem,
            nxt,
            **args,
            progress=progress,
            engine="compiled" if restart else res.engine,
            keep_state=True,
            resume_from=None if restart else res.engine_state,
            look_ahead=False,
        )
        segments += 1
        cap = max(cap, _auto_cap_of(res))
    if record is not None or record_errors:  # continuations record nothing: one more run, recording
        res = simulate(
            tree,
            protocol,
            exosystem,
            res.steps,
            **args,
            record=record,
            record_errors=record_errors,
            engine=res.engine,
            keep_state=keep_state,
            look_ahead=False,
        )
    elif not keep_state:
        res = dataclasses.replace(res, engine_state=None)
    if not res.verdict.decided:
        message = f"{res.message} (steps = 'auto' stopped at its cap {cap})"
        res = dataclasses.replace(res, verdict=dataclasses.replace(res.verdict, message=message))
    res.extra["steps_auto"] = {"cap": int(cap), "segments": segments, "decided": res.verdict.decided}
    return res
