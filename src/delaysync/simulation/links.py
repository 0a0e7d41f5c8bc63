"""Non-ideal links: per-sample jitter and loss on top of the nominal delays κ, κ̂ (the ``[links]`` table).

The paper's Theorems assume constant delays on ideal links. Here every sample may be delayed a
little more, or lost, and the receiver holds the newest sample it has::

    [links]
    jitter = [0, 3]          # extra delay δ(s) of the sample sent at step s: an integer in [lo, hi]
    # jitter_pattern = [0, 2, 1]   # or deterministic: δ(s) = pattern[s mod len(pattern)], every link
    loss = 0.05              # probability that a sample is lost, in [0, 1)
    seed = 4                 # the draws' seed (integer ≥ 0)
    packets = "independent"  # or "joint": y and ξ of a send step travel in one packet (one draw for both)
    align = false            # true: the receiver pairs y and ξ by send step (sequence numbers)

Semantics
---------
* A sample sent at step s over a link with nominal delay κ (κ for y on the output channel of
  eq. (8), κ̂ for ξ on the protocol channel) arrives at step s + κ + δ(s), unless it is lost.
* At step k the receiver uses the newest sample that has arrived (largest s with
  s + κ + δ(s) ≤ k and not lost); an older sample arriving later is ignored, and a lost one never
  arrives, so the receiver keeps its last accepted value through a burst of losses.
* Before any sample has arrived the default applies, as on ideal links: zero
  (``history = "zero"``) or the sender's value at step 0 (``history = "initial"``).
* ``packets = "independent"`` (the default): both channels of every link draw independently.
  ``packets = "joint"``: y_j(s) and ξ_j(s) travel in one packet, so both channels use the draws of
  channel 0: δ_1(s) := δ_0(s) and lost_1(s) := lost_0(s) (each channel keeps its own nominal delay).
* ``align = true`` (sequence-number pairing): the receiver uses y_j(s) and ξ_j(s) of the *same*
  send step s, the newest s for which both samples have arrived and neither was lost::

      s*(k) = max{ s : s + κ + δ_0(s) ≤ k,  s + κ̂ + δ_1(s) ≤ k,  not lost_0(s),  not lost_1(s) }

  (the default before the first pair). It needs no knowledge of κ or κ̂. The link then acts as one
  channel of nominal delay m = max(κ, κ̂) with jitter δ_a(s) = max(κ + δ_0(s), κ̂ + δ_1(s)) − m,
  again in [lo, hi], lost when either sample is (joint packets: δ_a = δ_0, lost_a = lost_0); on
  ideal links that is κ = κ̂ := max(κ, κ̂), which the simulator runs on the ideal code path
  (:func:`aligned_tree`). The exosystem → root link is not paired (ξ_r ≡ 0 is no message): the root
  reads y_r with κ_1r as without align. Path delays become κ_ir = κ_1r + Σ max(κ, κ̂) over the
  path (``path_delay_rule = "aligned"`` in ``run --json``; "nominal", κ_1r + Σ κ, without align).
* The exosystem → root link is a link like the others on the output channel (y_r reaches the
  root jittered and lossy with nominal delay κ_1r); its protocol channel carries ξ = 0, so jitter
  and loss change nothing there.
* Errors are still e_i(k) = x_i(k) − x_r(k − κ_ir) with the path delays κ_ir of the rule (paper
  eq. (delayed-reg-sync)); :func:`best_lag_errors` measures against the best lag in the jitter
  window, :func:`error_floor` gives the steady-state floor (max over the last quarter of the run)
  and :func:`error_floor_by_depth` the same per depth of the tree.
* jitter = 0 and loss = 0 are ideal links: the simulator takes the ideal code path, bitwise
  (with ``align``, on the tree of :func:`aligned_tree`).

Draws
-----
Nothing is stored per sample: δ(s) and lost(s) are a counter-based hash of (seed, link, channel, s),
computed on the fly by both engines (:func:`link_draws` is the reference). Link i is the link into
agent i in the tree's internal order (``tree.labels[i]``; link 0 is exosystem → root); channel 0 is
the output channel (y, κ), channel 1 the protocol channel (ξ, κ̂). With
mix(z) = splitmix64's finaliser (z ^= z >> 30; z *= 0xBF58476D1CE4E5B9; z ^= z >> 27;
z *= 0x94D049BB133111EB; z ^= z >> 31, all mod 2⁶⁴) and G = 0x9E3779B97F4A7C15::

    key = mix(mix(seed ^ G) ^ (2·link + channel))
    h   = mix(key + (s + 1)·G)                       (the (s+1)-th output of splitmix64 seeded with key)
    lost(s)  = (h >> 32) / 2³² < loss
    δ(s)     = lo + (((h & 0xFFFFFFFF) · (hi − lo + 1)) >> 32)      (random jitter in [lo, hi])
    δ(s)     = pattern[s mod len(pattern)]                           (jitter_pattern)

Memory: a receiver needs the sender's samples back to k − κ − hi only (older ones arrived earlier
and were accepted or superseded then), so the ring buffers hold κ + hi + 1 samples, plus one held
sample per link and channel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import as_float, as_int
from ..errors import DelaysyncError

__all__ = [
    "Links",
    "LINK_KEYS",
    "link_draws",
    "link_keys",
    "draws_array",
    "mix64",
    "error_floor",
    "best_lag_errors",
    "error_floor_by_depth",
    "aligned_tree",
    "PACKETS",
    "effective_jitter",
]

LINK_KEYS = {"jitter", "jitter_pattern", "loss", "seed", "align", "packets"}
#: the ``packets`` rules: one draw per channel, or one per packet carrying both channels
PACKETS = ("independent", "joint")
MASK64 = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15
MIX1, MIX2 = 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
#: largest extra delay a link may add (keeps κ + hi far from int64 limits and rings small)
MAX_JITTER = 2**20


def mix64(z: int) -> int:
    """splitmix64's finaliser on a Python integer (mod 2⁶⁴)."""
    z &= MASK64
    z = ((z ^ (z >> 30)) * MIX1) & MASK64
    z = ((z ^ (z >> 27)) * MIX2) & MASK64
    return z ^ (z >> 31)


def _key(seed: int, link: int, channel: int) -> int:
    return mix64(mix64(seed ^ GOLDEN) ^ (2 * link + channel))


@dataclass(frozen=True)
class Links:
    """The ``[links]`` table, validated: jitter window [lo, hi] or a pattern, loss rate, seed,
    the packet rule (``"independent"`` or ``"joint"``) and sequence-number pairing (``align``)."""

    jitter: tuple[int, int] = (0, 0)
    pattern: tuple[int, ...] | None = None
    loss: float = 0.0
    seed: int = 0
    packets: str = "independent"
    align: bool = False

    @classmethod
    def from_table(cls, t, where: str = "links", error: type = DelaysyncError) -> Links:
        """Strict parse of a ``[links]`` table (one-line errors naming ``links.<field>``)."""
        if isinstance(t, Links):
            return t
        if not isinstance(t, dict):
            raise error(f"{where} must be a table {{ jitter = [lo, hi], loss = ..., seed = ... }}")
        unknown = sorted(set(t) - LINK_KEYS)
        if unknown:
            raise error(f"{where}.{unknown[0]}: unknown key (allowed: {', '.join(sorted(LINK_KEYS))})")
        if "jitter" in t and "jitter_pattern" in t:
            raise error(f"{where}.jitter_pattern: give either jitter or jitter_pattern, not both")
        jitter, pattern = (0, 0), None
        if "jitter" in t:
            jitter = _jitter(t["jitter"], f"{where}.jitter", error)
        if "jitter_pattern" in t:
            pattern = _pattern(t["jitter_pattern"], f"{where}.jitter_pattern", error)
            jitter = (min(pattern), max(pattern))
        loss = as_float(t.get("loss", 0.0), f"{where}.loss", nonnegative=True, error=error)
        if not loss < 1.0:
            raise error(f"{where}.loss must be in [0, 1) (a probability below 1); got {loss!r}")
        seed = as_int(t.get("seed", 0), f"{where}.seed", low=0, high=2**63 - 1, error=error)
        align = t.get("align", False)
        if not isinstance(align, (bool, np.bool_)):
            raise error(f"{where}.align must be true or false; got {align!r}")
        packets = t.get("packets", "independent")
        if not isinstance(packets, str) or packets not in PACKETS:
            raise error(f"{where}.packets must be 'independent' or 'joint'; got {packets!r}")
        return cls(jitter, pattern, loss, seed, packets, bool(align))

    @property
    def lo(self) -> int:
        return self.jitter[0]

    @property
    def hi(self) -> int:
        return self.jitter[1]

    @property
    def ideal(self) -> bool:
        """No jitter and no loss: the ideal links of the paper (the simulator's ideal code path).

        ``align`` keeps links ideal (they become κ = κ̂ := max(κ, κ̂): :func:`aligned_tree`), and
        ``packets`` changes nothing without draws."""
        return self.hi == 0 and self.loss == 0.0

    @property
    def joint(self) -> bool:
        """y and ξ in one packet: one draw (channel 0's) for both channels."""
        return self.packets == "joint"

    @property
    def path_delay_rule(self) -> str:
        """ "aligned" (κ_ir = κ_1r + Σ max(κ, κ̂)) with ``align``, else "nominal" (κ_1r + Σ κ)."""
        return "aligned" if self.align else "nominal"

    def to_dict(self) -> dict:
        """The table as written (``align`` and ``packets`` only when not the defaults)."""
        d: dict = {"jitter_pattern": list(self.pattern)} if self.pattern is not None else {"jitter": list(self.jitter)}
        d.update(loss=self.loss, seed=self.seed)
        if self.packets != "independent":
            d["packets"] = self.packets
        if self.align:
            d["align"] = True
        return d


def aligned_tree(tree):
    """The tree the aligned links act as: κ = κ̂ := max(κ, κ̂) on every link, κ_1r kept at the root.

    Its ``path_delays`` are κ_1r + Σ max(κ, κ̂), the path delays of ``align = true``; on ideal
    links the aligned run *is* the ideal run on this tree (a pair s arrives at s + max(κ, κ̂)).
    """
    from ..network import Tree

    m = np.maximum(np.asarray(tree.delay, np.int64), np.asarray(tree.protocol_delay, np.int64))
    m[:1] = np.asarray(tree.delay[:1], np.int64)  # the exosystem link is not paired: κ_1r
    hat = m.copy()
    hat[:1] = np.asarray(tree.protocol_delay[:1], np.int64)
    return Tree(tree.labels, tree.parent, tree.weight, m, hat)


def _jitter(v, where: str, error: type) -> tuple[int, int]:
    if isinstance(v, list):
        if len(v) != 2:
            raise error(f"{where} must be an integer or [lo, hi] of integers ≥ 0; got {v!r}")
        lo, hi = (as_int(x, where, low=0, high=MAX_JITTER, error=error) for x in v)
    else:
        lo = hi = as_int(v, where, low=0, high=MAX_JITTER, error=error)
    if hi < lo:
        raise error(f"{where}: hi {hi} < lo {lo} (give [lo, hi] with lo ≤ hi)")
    return lo, hi


def _pattern(v, where: str, error: type) -> tuple[int, ...]:
    if not isinstance(v, list) or not v:
        raise error(f"{where} must be a non-empty list of integers ≥ 0; got {v!r}")
    return tuple(as_int(x, f"{where}[{i}]", low=0, high=MAX_JITTER, error=error) for i, x in enumerate(v))


def link_draws(links: Links, link: int, channel: int, s: int) -> tuple[int, bool]:
    """(δ(s), lost(s)) of the sample sent at step s on ``channel`` of ``link`` (the documented formula)."""
    h = mix64(_key(int(links.seed), int(link), int(channel)) + (int(s) + 1) * GOLDEN)
    lost = (h >> 32) / 2.0**32 < links.loss
    if links.pattern is not None:
        return links.pattern[s % len(links.pattern)], lost
    span = links.hi - links.lo + 1
    return links.lo + (((h & 0xFFFFFFFF) * span) >> 32), lost


# ---------------------------------------------------------------- vectorised (numpy engine, compiled keys)
_U = np.uint64


def _mix_array(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> _U(30))) * _U(MIX1)
    z = (z ^ (z >> _U(27))) * _U(MIX2)
    return z ^ (z >> _U(31))


def link_keys(seed: int, links: np.ndarray) -> np.ndarray:
    """key(seed, link, channel) for the given link indices: shape (len(links), 2), uint64."""
    base = _U(mix64(int(seed) ^ GOLDEN))
    idx = np.asarray(links, dtype=np.uint64)[:, None] * _U(2) + np.arange(2, dtype=np.uint64)[None, :]
    with np.errstate(over="ignore"):
        return np.ascontiguousarray(_mix_array(base ^ idx))


def draws_array(links: Links, keys: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(δ(s), lost(s)) for one channel's keys and steps s ≥ 0 (arrays of one shape), as :func:`link_draws`."""
    s = np.asarray(s, dtype=np.int64)
    with np.errstate(over="ignore"):
        h = _mix_array(keys + (s.astype(np.uint64) + _U(1)) * _U(GOLDEN))
    lost = (h >> _U(32)).astype(np.float64) * 2.0**-32 < links.loss
    if links.pattern is not None:
        pat = np.asarray(links.pattern, dtype=np.int64)
        return pat[s % pat.size], lost
    span = _U(links.hi - links.lo + 1)
    return links.lo + (((h & _U(0xFFFFFFFF)) * span) >> _U(32)).astype(np.int64), lost


def effective_jitter(links: Links, steps: int) -> int:
    """The part of the jitter window a run of ``steps`` steps can see: min(hi, T).

    A sample sent at s ≥ 0 with δ(s) > T − s − κ arrives after the horizon T, so within the run it
    is exactly a sample that never arrives; and at step k ≤ T a receiver looks back at most k steps
    (to s = 0). So a window hi ≫ T (``jitter = [0, 65536]`` on 300 steps) behaves exactly like
    hi = T: the numpy engine's rings and its per-step scan are sized by min(hi, T), not by hi
    (0.2: cost and memory grew with hi). The draws δ(s) themselves are unchanged.
    """
    return min(int(links.hi), max(int(steps), 0))


# ---------------------------------------------------------------- what a run reports
def error_floor(max_error: np.ndarray) -> float:
    """The steady-state error floor: max over k ≥ ⌈3T/4⌉ of max_i ‖e_i(k)‖ (NaN when no agent has one)."""
    T = max_error.size - 1
    tail = max_error[-(-3 * T // 4) :] if T > 0 else max_error
    tail = tail[np.isfinite(tail)] if np.any(np.isnan(tail)) else tail
    return float(np.max(tail)) if tail.size else float("nan")


def error_floor_by_depth(tail_max: np.ndarray, depths: np.ndarray) -> list:
    """Per depth d = 0 .. max depth: the max over the agents of depth d of their tail maxima.

    ``tail_max`` is each agent's max over k ≥ ⌈3T/4⌉ of ‖e_i(k)‖ (the window of :func:`error_floor`;
    NaN: no error in that window), in the order of ``depths``; so the largest entry is the error
    floor. None where a depth has no error in the window or its maximum is not finite (overflow).
    """
    depths = np.asarray(depths, dtype=np.int64)
    if depths.size == 0:
        return []
    tm = np.asarray(tail_max, dtype=np.float64)
    out = np.full(int(depths.max()) + 1, np.nan)
    ok = ~np.isnan(tm)
    np.fmax.at(out, depths[ok], tm[ok])
    return [float(v) if np.isfinite(v) else None for v in out]


def best_lag_errors(sig_T, ref, path_delays, depths, lo: int, hi: int) -> np.ndarray:
    """min over lags ℓ of ‖signal_i(T) − ref(T − ℓ)‖, ℓ ∈ [κ_ir + (d_i + 1)·lo, κ_ir + (d_i + 1)·hi].

    The root link and the d_i hops below it each add a jitter in [lo, hi] on the output channel,
    so that window holds every lag the signal can have reached agent i with (NaN when T − ℓ < 0
    for all of them). ``sig_T`` is (N, dim) in the order of ``path_delays``.
    """
    T = ref.shape[0] - 1
    hops = np.asarray(depths, dtype=np.int64) + 1
    first = np.asarray(path_delays, dtype=np.int64) + hops * lo
    last = np.minimum(np.asarray(path_delays, dtype=np.int64) + hops * hi, T)
    best = np.full(sig_T.shape[0], np.inf)
    if sig_T.shape[0] == 0:
        return best
    # offset j into each agent's own window, agents with the widest windows first: at offset j
    # the agents still in their window are a prefix (work ∝ the windows' total width, not N × all lags)
    by_width = np.argsort(first - last, kind="stable")
    width = (last - first + 1)[by_width]
    sig, first = sig_T[by_width], first[by_width]
    out = np.full(by_width.size, np.inf)
    for j in range(max(int(width[0]), 0)):
        n = int(np.searchsorted(-width, -j, side="left"))  # width > j for the first n
        d = np.linalg.norm(sig[:n] - ref[T - (first[:n] + j)], axis=1)
        out[:n] = np.minimum(out[:n], d)
    best[by_width] = out
    best[~np.isfinite(best)] = np.nan
    return best
