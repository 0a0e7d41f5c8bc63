"""What every engine takes and returns (typed, in place of the 0.1 positional tuples)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ...errors import DelaysyncError

__all__ = ["EngineInput", "EngineOutput", "EngineState", "MemorySpec", "Schedule", "check_state"]


@dataclass(frozen=True)
class EngineState:
    """Where a run stopped: enough to continue it to a longer horizon, bit for bit.

    Memory is O(N · D) (D the longest link delay), not O(N · T): the agents' states at the last
    step and the last D outputs of every agent with children, which is all that later steps read.

    Attributes
    ----------
    step : int
        The run's horizon T; ``W`` holds the stacked agent and controller states [x_i(T), x_c,i(T)].
        A continuation starts at k0 = T (recomputing step T's outputs and errors, the same bits).
    W : ndarray, shape (N, max(n + n_c))
        Per agent in the tree's internal order, zero-padded.
    parents : ndarray of int
        The agents with children (internal indices, increasing).
    history : ndarray, shape (len(parents), D, q)
        Their (y_i, ξ_i) of steps T − D .. T − 1 (before step 0: what the history rule gives,
        y_i(0) for "initial", 0 for "zero"), q = p + n_shared.
    max_error : ndarray, shape (T + 1,)
        The per-step maximum error of steps 0 .. T (a continuation keeps steps 0 .. T − 1).
    engine : str
        The engine that ran (a continuation runs the same one: engines differ in the last bit).
    """

    step: int
    W: np.ndarray
    parents: np.ndarray
    history: np.ndarray
    max_error: np.ndarray
    engine: str

    @property
    def max_delay(self) -> int:
        """D: the slots of history kept per parent."""
        return int(self.history.shape[1])


def check_state(state: EngineState, n_agents: int, parents: np.ndarray, q: int, width: int, engines) -> None:
    """Refuse an :class:`EngineState` that this run cannot continue, naming ``resume_from`` (issue 17).

    A state is the user's object (mutable arrays): checked here, before any engine indexes with
    it, for types (integer step and parents, real float arrays), shapes (N rows of ``width``
    stacked states; a history row per parent of ``q`` values; T + 1 errors), the parents this
    tree has, and finite states (NaN or inf would be continued silently). Whether its delay
    depth and engine fit the run is checked by the engine.
    """

    def bad(why: str) -> DelaysyncError:
        return DelaysyncError(
            f"resume_from: the state does not continue this run: {why} (give the engine_state of an earlier "
            "run of this network, unchanged)"
        )

    if isinstance(state.step, bool) or not isinstance(state.step, (int, np.integer)):
        raise bad(f"step must be an integer; got {type(state.step).__name__}")
    if not isinstance(state.engine, str) or state.engine not in engines:
        raise bad(f"engine must be one of {', '.join(engines)}; got {state.engine!r}")
    for name, ndim in (("W", 2), ("parents", 1), ("history", 3), ("max_error", 1)):
        a = getattr(state, name)
        if not isinstance(a, np.ndarray) or a.ndim != ndim:
            raise bad(f"{name} must be a {ndim}-D array; got {type(a).__name__} {getattr(a, 'shape', '')}")
        want = "iu" if name == "parents" else "f"
        if a.dtype.kind not in want:
            raise bad(f"{name} must hold {'integers' if name == 'parents' else 'real floats'}; got dtype {a.dtype}")
    if state.W.shape != (n_agents, width):
        raise bad(f"W has shape {state.W.shape}; this run needs ({n_agents}, {width})")
    if not np.array_equal(state.parents, parents):
        raise bad("parents are not the agents with children of this tree")
    if state.history.shape[0] != parents.size or state.history.shape[2] != q:
        raise bad(f"history has shape {state.history.shape}; this run needs ({parents.size}, D, {q})")
    if state.max_error.shape != (int(state.step) + 1,):
        raise bad(f"max_error has {state.max_error.size} entries for step {state.step} (needs {int(state.step) + 1})")
    if not (np.all(np.isfinite(state.W)) and np.all(np.isfinite(state.history))):
        raise bad("W or history holds NaN or inf (a diverged run cannot be continued)")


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
    state : EngineState or None
        Continue this run from its last step (``X0`` is then not used) instead of starting at k = 0.
    keep_state : bool
        Return the :class:`EngineState` reached at T (``EngineOutput.state``).
    tail_from : int or None
        Also return, per agent (internal order), max over k ≥ ``tail_from`` of ‖e_i(k)‖ as
        ``extra["tail_max"]`` (NaN: no error in that window); the error floor per depth of a run on
        ``[links]`` (:func:`~delaysync.simulation.links.error_floor_by_depth`).
    nominal_tree : Tree or None
        Aligned links (``links.align``): ``tree`` is then the aligned tree (κ = κ̂ := max(κ, κ̂),
        :func:`~delaysync.simulation.links.aligned_tree`) and this is the tree of the nominal κ, κ̂,
        whose draws the links engines pair.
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
    state: EngineState | None = None
    keep_state: bool = False
    tail_from: int | None = None
    nominal_tree: object = None

    @property
    def reference(self) -> np.ndarray:
        """The tracked signal: y_r (output errors) or x_r (state errors)."""
        return self.yr if self.hetero else self.xr


@dataclass
class EngineOutput:
    """What an engine returns; arrays over agents are in the tree's internal order.

    ``extra`` holds engine-specific facts (the compiled engine's ``block``, ``ring_bytes``,
    ``threads``, ``schedule``). ``state`` is the :class:`EngineState` at T when it was asked for.
    """

    errors_final: np.ndarray
    max_error: np.ndarray
    engine: str
    errors: np.ndarray | None = None
    states: np.ndarray | None = None
    outputs: np.ndarray | None = None
    setup_seconds: float = 0.0
    extra: dict = field(default_factory=dict)
    state: EngineState | None = None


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
