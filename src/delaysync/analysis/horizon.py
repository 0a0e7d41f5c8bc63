"""The information horizon, the settling window, the round-off floor and predictions.

Why a verdict needs an information horizon
------------------------------------------
Agent i hears its parent p through two delayed channels (paper eqs. (8) and (10) on a tree),

    ζ̄_i(k) = c_i (y_i(k) − y_p(k − κ_i)),    ζ̂_i(k) = c_i (ξ_i(k) − ξ_p(k − κ̂_i)).

Before k = κ_i (κ̂_i) the channel delivers its history ("zero", or the sender's initial value);
from then on it delivers the parent's genuine past. Each switch is an *event*: it injects the
parent's early transient, so an error that was tiny can jump (a link with κ̂ = 300 replays the
parent's ξ(0) at k = 300). Let H_p be the last event seen by the parent: for k ≥ H_p its whole
chain of ancestors runs a fixed, switch-free delay-difference system. The child's inputs are
the parent's outputs delayed by κ_i and κ̂_i, so they are switch-free once k − κ_i ≥ H_p and
k − κ̂_i ≥ H_p, and the child's own channel switches (at κ_i, κ̂_i) come no later. Hence

    H_root = κ_1r,    H_i = H_p(i) + max(κ_i, κ̂_i),

(ξ_0 ≡ 0 has no event; the root's ζ̂ is undelayed). With ``history = "initial"`` the channel
switches from the constant y_p(0) to y_p(k − κ) at k = κ — the same event times. After
H = max_i H_i the error dynamics are autonomous and decay at the rate ρ_network
(:mod:`delaysync.analysis.cascade`); before it a later event can overturn any verdict.

The verdict (:func:`delaysync.analysis.verdict.verdict_from_errors`)
-------------------------------------------------------------------
A run over k = 0..T is synchronized when

* every agent has an error (T ≥ max κ_ir: e_i(k) of eq. (12) starts at k = κ_ir),
* the bound max_i ‖e_i(k)‖ ≤ tolerance·(1 + max ‖ref‖) holds from the settling step s to T, and
* it has held for a settling window after the information horizon: T ≥ max(s, H) + w.

The window w (:func:`settling_window`) is the number of steps the slowest mode needs to shrink
the largest error seen (the transient peak) below the bound, w = ⌈ln(peak/bound) / ln(1/ρ)⌉,
at least :data:`WINDOW_MIN` and at least depth + 1 (a Jordan chain along a path of d links
decays like k^d ρ^k, one more step per link before the polynomial factor turns). Rationale:
after H nothing new enters; anything still to come is a mode already excited, whose size is at
most the peak and which the window has given time to fall below the bound.

Round-off: errors cannot go below ≈ :data:`ROUNDOFF_FACTOR`·ε·max(peak, 1) in float64 (the same
rule the sweeps use). If that floor is above the bound the verdict says "synchronized to
round-off" — exit code 1, since a run is synchronized only when the bound holds; the
message says the floor and that a tolerance above it would be reachable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..network.paths import jsonable_label as _jsonable
from ..network.paths import path_sums

__all__ = [
    "HorizonInfo",
    "Prediction",
    "information_horizons",
    "information_horizon",
    "settling_window",
    "roundoff_floor",
    "predict",
    "decay_steps",
    "steps_hint",
    "auto_cap",
    "WINDOW_MIN",
    "ROUNDOFF_FACTOR",
    "AUTO_MAX_STEPS",
    "AUTO_CAP_FACTOR",
]

#: The settling window is at least this many steps.
WINDOW_MIN = 10
#: Round-off floor = ROUNDOFF_FACTOR · ε · max(transient peak, 1) (as in the sweeps' ``roundoff_limited``).
ROUNDOFF_FACTOR = 100.0
EPS = float(np.finfo(float).eps)
#: ``steps = "auto"`` never runs past this many steps, whatever the certificate's cap.
AUTO_MAX_STEPS = 10_000_000
#: The cap of ``steps = "auto"`` is H plus this many times the certificate's settling estimate.
AUTO_CAP_FACTOR = 4


def information_horizons(tree) -> np.ndarray:
    """H_i for every agent (internal order): κ_1r + Σ max(κ, κ̂) over the links of its path.

    A compact tree (int32 parents, :mod:`delaysync.network.tree`) sums in one parent-first sweep
    into int32 where it fits, without N-sized int64 temporaries; the values are the same.
    """
    if np.asarray(tree.parent).dtype == np.int32:
        return path_sums(tree.parent, np.maximum(tree.delay, tree.protocol_delay), int(tree.root_delay))
    step = np.maximum(np.asarray(tree.delay, np.int64), np.asarray(tree.protocol_delay, np.int64))
    step[0] = int(tree.root_delay)
    return path_sums(np.asarray(tree.parent), step)


@dataclass(frozen=True)
class HorizonInfo:
    """When the last new signal reaches the network, and through which channel.

    Attributes
    ----------
    horizon : int
        H = max_i H_i: after step H no agent receives anything for the first time.
    agent : label
        The agent that receives it (the shallowest one on ties).
    channel : {"output", "protocol"}
        Which of its channels delivers at k = H (the protocol channel ζ̂ when κ̂ > κ on its link;
        for the root the exosystem's output channel).
    sender : label or "exosystem"
        The parent on that link.
    max_path_delay : int
        max_i κ_ir (the first step at which every agent has an error).
    depth : int
        Links on the longest root path.
    per_agent : ndarray
        H_i in the tree's internal order.
    """

    horizon: int
    agent: object
    channel: str
    sender: object
    max_path_delay: int
    depth: int
    per_agent: np.ndarray = field(repr=False)

    @property
    def first_auto_steps(self) -> int:
        """The first segment of ``steps = "auto"``: past H and max κ_ir, plus one settling window.

        Also the horizon that ``check`` evaluates a ``steps = "auto"`` scenario's reference over.
        """
        return max(self.horizon, self.max_path_delay) + max(WINDOW_MIN, self.depth + 1)

    def describe(self) -> str:
        """E.g. "the protocol channel of agent 3 (from agent 2) delivers at k = 201"."""
        where = f"the {self.channel} channel of agent {self.agent} (from {_who(self.sender)})"
        return f"{where} delivers at k = {self.horizon}"

    def to_dict(self) -> dict:
        return {
            "information_horizon": self.horizon,
            "agent": _jsonable(self.agent),
            "channel": self.channel,
            "sender": _jsonable(self.sender),
            "max_path_delay": self.max_path_delay,
            "depth": self.depth,
        }


def _who(label) -> str:
    return "the exosystem" if label == "exosystem" else f"agent {label}"


def _depths(parent: np.ndarray) -> np.ndarray:
    ones = np.ones(parent.size, np.int64)
    ones[0] = 0
    return path_sums(parent, ones)


def information_horizon(tree) -> HorizonInfo:
    """The information horizon of ``tree`` (see the module notes for the derivation).

    Parameters
    ----------
    tree : Tree
        Uses only ``parent``, ``delay`` (κ, κ_1r for the root), ``protocol_delay`` (κ̂),
        ``root_delay`` and ``labels``; vectorised, 10⁶ agents in well under a second.

    Returns
    -------
    HorizonInfo
    """
    H = information_horizons(tree)
    i = int(np.argmax(H))
    if i == 0:
        channel, sender = "output", "exosystem"
    else:
        channel = "protocol" if int(tree.protocol_delay[i]) > int(tree.delay[i]) else "output"
        sender = tree.labels[int(tree.parent[i])]
    if np.asarray(tree.parent).dtype == np.int32:  # compact: the tree's own κ_ir, a depth sweep freed at once
        max_path, depth = int(tree.path_delays.max()), int(path_sums(tree.parent, None, 0).max())
    else:
        parent = np.asarray(tree.parent, np.int64)
        kappa = np.asarray(tree.delay, np.int64)
        path = path_sums(parent, np.concatenate([[int(tree.root_delay)], kappa[1:]]))
        max_path, depth = int(path.max()), int(_depths(parent).max())
    return HorizonInfo(
        horizon=int(H[i]),
        agent=tree.labels[i],
        channel=channel,
        sender=sender,
        max_path_delay=max_path,
        depth=depth,
        per_agent=H,
    )


# ------------------------------------------------------------------ the verdict
def settling_window(rho: float | None, peak: float, bound: float, depth: int = 0, minimum: int = WINDOW_MIN) -> int:
    """Steps the bound must hold after the information horizon before "synchronized" is said.

    Parameters
    ----------
    rho : float or None
        ρ_network; None or ≥ 1 falls back to ``minimum`` (the verdict is then the plain one).
    peak : float
        Largest error seen (max_k max_i ‖e_i(k)‖).
    bound : float
        The error bound.
    depth : int
        Links on the longest root path.

    Returns
    -------
    int
        max(minimum, depth + 1, ⌈ln(peak / bound) / ln(1/ρ)⌉).
    """
    w = max(int(minimum), int(depth) + 1)
    if rho is None or not (0.0 < rho < 1.0) or not (np.isfinite(peak) and np.isfinite(bound)) or bound <= 0:
        return w
    ratio = peak / bound
    if ratio > 1.0:
        w = max(w, math.ceil(math.log(ratio) / -math.log(rho)))
    return w


def roundoff_floor(peak: float, factor: float = ROUNDOFF_FACTOR) -> float:
    """≈ factor · ε · max(peak, 1): the smallest error float64 can resolve after a transient ``peak``."""
    return float(factor * EPS * max(float(peak), 1.0)) if np.isfinite(peak) else float("inf")


# ------------------------------------------------------------------ predictions
@dataclass(frozen=True)
class Prediction:
    """What the certificate predicts for a run: **estimates**, not bounds.

    Neither number is a theorem: the transient peak of a delayed cascade depends on the initial
    states, the delays and the non-normality of every local loop, and no bound is known that is
    both rigorous and within a useful factor (the rigorous ℓ∞ cascade bound multiplies the ℓ1 norm
    of a hop's impulse response per link, 10⁴–10¹⁰ times the observed peak on the paper's trees).
    Their measured error is in the documentation (:ref:`theory-verdicts`); ``kind`` says
    "estimate" in the text and JSON of ``delaysync run``.

    Attributes
    ----------
    settling_step : int
        Estimated first step from which the bound holds.
    transient_bound : float
        Estimated largest error: initial error · hop_gain^depth. Each link filters the parent's
        (y, ξ) through one local loop, whose gain on the unit circle is ``hop_gain``, so the
        transient can grow geometrically with the depth; matched delays (κ = κ̂) grow far less
        than that, mismatched ones approach it. Not a bound: a run can exceed it (by up to
        2.7× in the measured campaign, mostly single agents, whose loop amplifies its own
        initial error and g^0 = 1 does not count that).
    decay_rate : float
        ρ_network: the error's asymptotic ratio per step.
    kind : str
        "estimate".
    """

    settling_step: int
    transient_bound: float
    decay_rate: float
    depth: int
    horizon: int
    kind: str = "estimate"

    @property
    def transient_estimate(self) -> float:
        """The same number as ``transient_bound``, by what it is: an estimate."""
        return self.transient_bound

    def to_dict(self) -> dict:
        return {
            "settling_step": self.settling_step,
            "transient_bound": self.transient_bound,
            "transient_estimate": self.transient_bound,
            "decay_rate": self.decay_rate,
            "depth": self.depth,
            "information_horizon": self.horizon,
            "kind": self.kind,
        }


def decay_steps(level: float, bound: float, rho: float, depth: int) -> int:
    """The smallest k ≥ 0 with level · C(k, d) · ρ^k ≤ bound (a Jordan chain of order d = depth).

    Parameters
    ----------
    level : float
        The error's size at the start (k = 0).
    bound : float
        The error bound (> 0).
    rho : float
        The decay rate, in (0, 1).
    depth : int
        The order d of the chain (links on the longest root path).

    Returns
    -------
    int
    """
    d = int(depth)
    lr = math.log(rho)
    target = math.log(bound) - math.log(max(float(level), 1e-300))
    k = 0
    if target < 0:
        # log C(k, d) + k ln ρ ≤ target; the left side is eventually decreasing: step to its last crossing
        k = max(0, math.ceil(target / lr))
        for _ in range(200):
            lhs = _log_binom(k, d) + k * lr
            if lhs <= target:
                break
            k = k + max(1, math.ceil((lhs - target) / -lr))
    return int(k)


def _usable(rho, peak, bound) -> bool:
    return rho is not None and 0.0 < rho < 1.0 and bool(np.isfinite(peak)) and np.isfinite(bound) and bound > 0


def steps_hint(
    T: int,
    horizon: int,
    max_path_delay: int,
    depth: int,
    rho: float | None,
    bound: float,
    peak: float,
    final: float | None = None,
) -> int:
    """The "run at least R steps" of an undecided verdict: a horizon at which the run decides.

    Parameters
    ----------
    T : int
        The horizon that was run.
    horizon, max_path_delay, depth : int
        H, max_i κ_ir and the depth (:class:`HorizonInfo`).
    rho : float or None
        ρ_network.
    bound : float
        The error bound.
    peak : float
        The larger of the transient peak seen and the certificate's estimate of it.
    final : float, optional
        max_i ‖e_i(T)‖, when T ≥ H: the decay still needed is then read from the run itself.

    Returns
    -------
    int
        R = s + w(peak): s the settling step estimated as the first k ≥ H with
        peak · C(k − H, d) ρ^(k − H) ≤ bound (T < H), or, once T ≥ H, the first k ≥ T with
        final · ((k − H)/(T − H))^d ρ^(k − T) ≤ bound (the Jordan chain's envelope through the
        error at T); w(peak) the settling window. Without a usable ρ (∉ (0, 1)): max(H, max κ_ir)
        plus the window, the rule of 0.2. Measured on random scenarios: the run decides at R in
        more than 99 % of the cases (:ref:`theory-verdicts`).
    """
    H, first = int(horizon), int(max_path_delay)
    w = settling_window(rho, peak, bound, depth)
    base = max(H, first) + w
    if not _usable(rho, peak, bound):
        return int(base)
    settle = max(first, H + decay_steps(peak, bound, rho, depth))
    if final is not None and T >= H and np.isfinite(final) and final > bound:
        tau, lr, d = max(T - H, 1), math.log(rho), int(depth)
        target = math.log(bound / final)
        j = max(1, math.ceil(target / lr))
        for _ in range(200):
            lhs = d * math.log((tau + j) / tau) + j * lr
            if lhs <= target:
                break
            j += max(1, math.ceil((lhs - target) / -lr))
        settle = max(T + j, min(settle, T + 4 * j))
    return int(max(base, settle + w, T + 1))


def auto_cap(horizon: int, max_path_delay: int, depth: int, rho: float | None, bound: float, peak: float) -> int:
    """The largest horizon ``steps = "auto"`` runs to, derived from the certificate.

    Parameters
    ----------
    horizon, max_path_delay, depth : int
        H, max_i κ_ir and the depth of the tree.
    rho : float or None
        ρ_network.
    bound : float
        The error bound.
    peak : float
        The larger of the transient peak seen and the certificate's estimate
        initial error · hop_gain^depth (:func:`predict`).

    Returns
    -------
    int
        max(H, max κ_ir) + :data:`AUTO_CAP_FACTOR` · (k + w), at most :data:`AUTO_MAX_STEPS`:
        k the steps a Jordan chain of order d = depth starting from ``peak`` needs to decay below
        the bound at the rate ρ_network (:func:`decay_steps`), w the settling window at that peak.
        Four times the certificate's estimate of the horizon at which the run decides; with
        ρ_network ∉ (0, 1) (the verdict is then ``unstable``, decided at once) max(H, max κ_ir)
        plus the minimal window.
    """
    start = max(int(horizon), int(max_path_delay))
    w = settling_window(rho, peak, bound, depth)
    if not _usable(rho, peak, bound):
        return int(min(AUTO_MAX_STEPS, start + w))
    k = decay_steps(max(float(peak), bound), bound, rho, depth)
    return int(min(AUTO_MAX_STEPS, start + AUTO_CAP_FACTOR * (k + w)))


def predict(
    rho: float,
    depth: int,
    horizon: int,
    bound: float,
    initial_error: float,
    hop_gain: float = 1.0,
    max_path_delay: int = 0,
) -> Prediction:
    """Estimate the settling step and the transient peak from the certificate.

    Parameters
    ----------
    rho : float
        ρ_network (< 1).
    depth : int
        Links on the longest root path: each hop filters the parent's error through the local
        loop, which amplifies by up to ``hop_gain`` and, with repeated loops along the path, adds
        one order to the Jordan chain (decay k^d ρ^k instead of ρ^k).
    horizon : int
        The information horizon H.
    bound : float
        The error bound.
    initial_error : float
        A typical error at the start (e.g. max_i ‖e_i(κ_ir)‖ of the root, or √n for N(0, 1) states).
    hop_gain : float
        :func:`delaysync.analysis.cascade.hop_gain` of the worst loop (≥ 1 is used).
    max_path_delay : int
        max_i κ_ir: no agent settles before every agent has an error.

    Returns
    -------
    Prediction
        settling = max(κ_ir max, H + smallest k with peak · C(k, d) ρ^k ≤ bound): the last event
        (at H) re-excites the deepest agent with about the peak initial_error · max(1, hop_gain)^d,
        which then decays as a Jordan chain of order d. An estimate (see :class:`Prediction`).
    """
    if not 0.0 < rho < 1.0:
        raise ValueError(f"rho must lie in (0, 1) for a prediction; got {rho!r}")
    g = max(1.0, float(hop_gain))
    d = int(depth)
    # in logarithms: g^d overflows a float on deep paths (12.9^400); the estimate is then inf
    e0 = float(initial_error)
    log_peak = math.log(e0) + d * math.log(g) if e0 > 0 else -math.inf
    peak = math.exp(log_peak) if log_peak < 709.0 else (math.inf if e0 > 0 else 0.0)
    k = decay_steps(min(peak, 1e308), bound, rho, d)
    settle = max(int(max_path_delay), int(horizon) + k)
    return Prediction(
        settling_step=int(settle), transient_bound=peak, decay_rate=float(rho), depth=d, horizon=int(horizon)
    )


def _log_binom(k: int, d: int) -> float:
    if d <= 0 or k <= d:
        return 0.0
    return math.lgamma(k + 1) - math.lgamma(d + 1) - math.lgamma(k - d + 1)
