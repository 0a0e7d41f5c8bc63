"""What every engine takes and returns (typed, in place of the 0.1 positional tuples)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["EngineInput", "EngineOutput", "MemorySpec", "Schedule"]


@dataclass(frozen=True)
class EngineInput:
    """One run for an engine.

    Attributes
    ----------
    tree : Tree
    groups : list of Group
        Agents sharing a model and controller (internal indices, sorted).
    X0 : list of ndarray
        Initial agent states per group, shape (group size, n).
    xr, yr : ndarray
        x_r(k) and y_r(k) for k = 0..T.
    steps : int
        T.
    hetero : bool
        Output errors (Protocol 3) rather than state errors.
    history : {"zero", "initial"}
    rec_idx : ndarray of int
        Internal indices whose trajectories are recorded.
    record_errors : bool
    progress : callable(k, T) or None
    links : Links or None
        Non-ideal links (:mod:`delaysync.simulation.links`); None or ideal links take the ideal path.
    """

    tree: object
    groups: list
    X0: list
    xr: np.ndarray
    yr: np.ndarray
    steps: int
    hetero: bool
    history: str = "zero"
    rec_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    record_errors: bool = False
    progress: Callable[[int, int], None] | None = None
    links: object = None

    @property
    def reference(self) -> np.ndarray:
        """The tracked signal: y_r (output errors) or x_r (state errors)."""
        return self.yr if self.hetero else self.xr


@dataclass
class EngineOutput:
    """What an engine returns; arrays over agents are in the tree's internal order.

    ``extra`` holds engine-specific facts (the compiled engine's ``block``, ``ring_bytes``,
    ``threads``, ``schedule``).
    """

    errors_final: np.ndarray
    max_error: np.ndarray
    engine: str
    errors: np.ndarray | None = None
    states: np.ndarray | None = None
    outputs: np.ndarray | None = None
    setup_seconds: float = 0.0
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class MemorySpec:
    """The sizes that decide a run's peak memory (no arrays: estimates come before allocation)."""

    N: int
    steps: int
    n_state: int
    n_ctrl: int
    p: int
    n_shared: int
    max_delay: int
    max_protocol_delay: int
    record_errors: bool = False
    n_recorded: int = 0


@dataclass(frozen=True)
class Schedule:
    """Processing order of the compiled engine and the ring rows of its agents.

    ``order`` is the processing order (``pos`` its inverse); ``hrow``/``hpar`` are, by position,
    the agent's own ring row (-1 for a leaf) and its parent's (-1 for the root). Segments
    ``[seg_lo, seg_hi)`` cover positions, parallel ones (``seg_par``) cut into the chunks
    ``[chunk_lo, chunk_hi)`` listed from ``chunk_ptr``; ``pair_ok[a]`` says agents a and a+1 may
    run in lockstep. ``mode`` is ``"levels"`` or ``"subtrees"``.
    """

    order: np.ndarray
    pos: np.ndarray
    hrow: np.ndarray
    hpar: np.ndarray
    nrows: int
    seg_lo: np.ndarray
    seg_hi: np.ndarray
    seg_par: np.ndarray
    chunk_ptr: np.ndarray
    chunk_lo: np.ndarray
    chunk_hi: np.ndarray
    pair_ok: np.ndarray
    mode: str
