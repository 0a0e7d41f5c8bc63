"""Compiled agent-major engine (numba): a tree is a cascade, so agents advance one after another.

Once a parent's outputs over a time block [t0, t0 + B) are known, each child runs that whole
block with its state in registers, reading the parent's (y, ξ) history. The per-agent update
(:mod:`~delaysync.simulation.engines.step`) is generated straight-line code with the models' non-zero matrix entries as
constants, two agents interleaved to hide the latency of their sums (see :func:`kernel_source`).
Two schedules:

* **subtrees** (:func:`subtree_schedule`, the default whenever its rings fit): a small top of
  the tree runs first; below it, independent subtrees are dealt to balanced chunks that run in
  parallel, each in depth-first preorder over the whole horizon (B = T + 1). In preorder the
  ring of depth d is free again when the next agent of depth d starts, so a chunk needs one
  ring per depth: a few hundred rings for 10⁶ agents, all in cache.
* **levels** (:func:`schedule`): breadth-first, level by level (wide levels split over threads),
  every agent with children keeping a ring of its last L = D + B outputs (D the largest link
  delay), B chosen from a memory budget. Used for deep chains (a path of 10⁴ agents over 2·10⁵
  steps), where per-depth rings over the whole horizon would not fit. A serial run of levels
  (a chain) is *pipelined* on two threads (:mod:`.pipeline`): the first half of the
  agents runs block b + 1 while the second runs block b.

With ``DELAYSYNC_KERNEL`` at "auto" (the default) a run whose whole-horizon rings fit goes to the
lane kernels of :mod:`.lanes` instead (8 agents of one model in lock-step, packed
instructions; a chain's consecutive agents share a batch over delayed links), and a deep, narrow
tree (no level of :data:`PARALLEL_LEVEL_WIDTH` agents) over more than
:data:`~.lane_blocks.LANE_BLOCK` steps to the same kernels in time blocks (:mod:`.lane_blocks`,
pipelined like the levels); "scalar" keeps the kernels described here, for comparisons in one
process.

Either way memory is O(rings · (D + B)), never O(N · T). Summary errors (per-agent final error
and the per-step maximum over agents) are reduced as the run goes. A run can return the state it
reached (:class:`~.base.EngineState`) and a later run continue from it, bit for bit as one long
run: the lane kernels and the levels schedule support it (the subtree schedule reuses its rings).

numba is a core dependency; without it (:mod:`.common`) :func:`numba_available` is
False and ``engine="auto"`` runs the numpy engine. Every fused multiply-add is written out, so all
compiled kernels (scalar, lanes, pipelined) give the same bits, and they agree with the numpy
engine to rounding: ~1e-15 relative to the largest value the run went through (its transient
peak), well inside 1e-12.
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

from ....errors import DelaysyncError
from ..base import EngineInput, EngineOutput, EngineState, Schedule
from ..kernel_cache import KERNEL_DIR_ENV, kernel_dir, load_module  # noqa: F401 - kernel_dir is public
from ..step import Args, KernelBuilder, Step, names
from . import lane_blocks
from . import lanes as compiled_lanes
from .common import (  # noqa: F401 - part of this engine's interface
    AGENT_ARGS,
    BLOCK_ARGS,
    FASTMATH,
    FMA_IMPORT,
    KERNELS,
    NUMBA_ERROR,
    OUTPUT_ARGS,
    PAIR_ARGS,
    SEGMENT_ARGS,
    agent_arrays,
    check_groups,
    emit_block_driver,
    fma,
    kernel_choice,
    max_link_delay,
    model_hash,
    numba,
    own,
    recordings,
    segment_arrays,
)
from .memory import (  # noqa: F401 - part of this engine's interface
    DEFAULT_HISTORY_BUDGET,
    MAX_BLOCK,
    choose_block,
    estimate_memory,
    fixed_bytes,
    history_rows_bound,
    ring_bytes,
)
from .pipeline import (  # noqa: F401 - part of this engine's interface
    PIPELINE_MIN_AGENTS,
    PIPELINE_MIN_BLOCKS,
    PIPELINE_SLACK,
    pipeline_split,
    run_pipelined,
)
from .schedule import (  # noqa: F401 - part of this engine's interface
    MAX_TOP,
    PARALLEL_LEVEL_WIDTH,
    PARALLEL_MIN_WORK,
    even_chunks,
    pick_schedule,
    schedule,
    subtree_schedule,
)

NAME = "compiled"
_NUMBA_ERROR = NUMBA_ERROR
#: runs of fewer agent-steps than this (≈ 0.5 ms of one core's work) stay on one thread: waking the
#: other thread costs more, and on a shared machine it may wait a whole time slice for its core
SERIAL_MAX_AGENT_STEPS = 100_000
#: the processing orders ``run(layout=...)`` accepts
LAYOUTS = ("auto", "lanes", "subtrees", "levels")


def numba_available() -> bool:
    """True when numba can be imported (the compiled engine can run)."""
    return numba is not None


def require_numba() -> None:
    if numba is None:
        raise DelaysyncError(
            "engine 'compiled' needs numba, which could not be imported (pip install numba); "
            f"use engine='numpy' or 'auto' ({type(_NUMBA_ERROR).__name__}: {_NUMBA_ERROR})"
        )


def n_threads() -> int:
    return int(numba.get_num_threads()) if numba is not None else 1


# ------------------------------------------------------------------------------- kernels
# The per-agent step (engines/step.py) is generated as straight-line code with each group's
# matrices as constants (only the non-zero entries, exact float literals), so an agent's state lives
# in registers; this module only says where its operands live (registers per lane, the rings). The
# module is written once per set of models to a cache folder and compiled by numba with
# cache=True, so later runs load the machine code instead of compiling it.

#: the scalar kernels' argument tables (:mod:`.common`): one agent or pair, a range, a block
ADV_ARGS = Args(("a", "int64")) + BLOCK_ARGS + AGENT_ARGS + Args(("crow", "int64")) + OUTPUT_ARGS
RANGE_ARGS = Args(("a0", "int64"), ("a1", "int64"), ("crow", "int64")) + BLOCK_ARGS + PAIR_ARGS + AGENT_ARGS
RANGE_ARGS += OUTPUT_ARGS
RUN_ARGS = BLOCK_ARGS + SEGMENT_ARGS + PAIR_ARGS + AGENT_ARGS + OUTPUT_ARGS


def _parent_reads(b: KernelBuilder, st: Step, ln: int) -> None:
    """Lane ``ln``'s received (y, ξ): the parent's ring κ (κ̂) slots back, or y_r (ξ = 0) for the root.

    Before step 0 (k < κ) the channel holds step 0's value (history "initial") or 0.
    """
    y, x = names("y", st.p, ln), names("x", st.nxi, ln)
    for j, kk in (("jy", f"kappa_i_{ln}"), ("jx", f"kappa_hat_i_{ln}")):
        b(f"{j} = k - {kk}")
        with b.block(f"if {j} < 0:"):
            b(f"{j} = 0 if init_hist else -1")
    with b.block(f"if parent_row_{ln} < 0:  # the exosystem: y = y_r, ξ = 0"):
        with b.block("if jy >= 0:"):
            b(*(f"{v} = yr[jy, {r}]" for r, v in enumerate(y)))
        with b.block("else:"):
            b(*(f"{v} = 0.0" for v in y))
        b(*(f"{v} = 0.0" for v in x))
    with b.block("else:"):
        for j, slot, kk, dst, at in (("jy", "sy", f"kappa_i_{ln}", y, 0), ("jx", "sx", f"kappa_hat_i_{ln}", x, st.p)):
            with b.block(f"if {j} >= 0:"):
                b(f"{slot} = sl - {kk} if k >= {kk} else 0")
                with b.block(f"if {slot} < 0:"):
                    b(f"{slot} += L")
                b(*(f"{v} = hist[parent_row_{ln}, {slot}, {at + r}]" for r, v in enumerate(dst)))
            with b.block("else:"):
                b(*(f"{v} = 0.0" for v in dst))


def _group_source(gi: int, g, err_state: bool, nsig: int, lanes: int) -> str:
    """``adv{lanes}_{gi}``: agents a .. a+lanes-1 (same group, consecutive positions) in lockstep.

    Interleaving independent agents hides the latency of each agent's chain of adds; within a
    step every lane's outputs are stored before any lane reads its parent, so lane 1 may even be
    lane 0's child (zero delay included).
    """
    st = Step.of(g)
    ls = range(lanes)
    w, o = [names("w", st.nw, ln) for ln in ls], [names("o", st.q, ln) for ln in ls]
    zb, zh = [names("z", st.p, ln) for ln in ls], [names("h", st.nxi, ln) for ln in ls]
    b = KernelBuilder()
    with b.kernel(f"adv{lanes}_{gi}", ADV_ARGS, inner=True, fastmath=FASTMATH):
        b("rec_err = errors.shape[0] > 0")
        for ln in ls:
            st.emit_load_agent(b, ln)
        b("sl = t0 % L - 1  # ring slot of step k, advanced without a division per step")
        with b.block("for k in range(t0, t1):"):
            b("sl += 1")
            with b.block("if sl == L:"):
                b("sl = 0")
            st.emit_own_step(b, ls, w, o, slot="sl", col="k - t0", state_errors=err_state, nsig=nsig, fused=True)
            with b.block("if k == T:"):
                b("break")
            for ln in ls:
                _parent_reads(b, st, ln)
                st.emit_innovations(
                    b, zb[ln] + zh[ln], o[ln], names("y", st.p, ln) + names("x", st.nxi, ln), f"ca_{ln}"
                )
            st.emit_update_lanes(b, ls, w, zb, zh)
        for ln in ls:
            b(*(f"W[a{ln}, {i}] = {v}" for i, v in enumerate(w[ln])))
    return b.text()


def kernel_source(groups, hetero: bool, nsig: int) -> str:
    """The generated module: ``adv1_g``/``adv2_g`` per group, dispatchers and the block driver ``run_block``."""
    b = KernelBuilder(
        "# generated by delaysync.simulation.engines.compiled.engine: do not edit",
        "import numpy as np",
        "from numba import njit, prange",
        FMA_IMPORT,
        "",
    )
    for gi, g in enumerate(groups):
        for lanes in (1, 2):
            b(_group_source(gi, g, not hetero, nsig, lanes))
    adv = ADV_ARGS.call()
    for lanes in (1, 2):
        b.dispatch(f"dispatch{lanes}", ADV_ARGS, [f"adv{lanes}_{gi}" for gi in range(len(groups))], adv)
    with b.kernel("run_range", RANGE_ARGS):
        b("a = a0")
        with b.block("while a < a1:"):
            with b.block("if a + 1 < a1 and gid[a + 1] == gid[a] and pair_ok[a]:"):
                b(f"dispatch2(gid[a], {adv})", "a += 2")
            with b.block("else:"):
                b(f"dispatch1(gid[a], {adv})", "a += 1")
    emit_block_driver(b, RUN_ARGS, RANGE_ARGS)
    return b.text()


_KERNELS: dict = {}
#: bump when the generated code changes shape (7: inner kernels without signatures; 6: the step module's
#: builder; 5: tail maxima)
_SOURCE_VERSION = 7


def kernels_loaded() -> bool:
    """Whether any scalar kernel module is loaded in this process."""
    return bool(_KERNELS)


def get_kernel(groups, hetero: bool, nsig: int):
    """The compiled module for these models (generated, written and compiled/loaded once per process)."""
    require_numba()
    fast = model_hash(f"{bool(hetero)} {int(nsig)} {numba.__version__} {_SOURCE_VERSION}", groups)
    mod = _KERNELS.get(fast)
    if mod is not None:
        return mod
    src = kernel_source(groups, hetero, nsig)
    key = hashlib.sha1((src + numba.__version__).encode()).hexdigest()[:20]
    # the source run is the one just generated, never the file's contents (kernel_cache)
    mod = load_module(src, f"dsk_{key}.py", f"_delaysync_kernel_{key}")
    _KERNELS[fast] = mod
    return mod


def plan(tree, groups, steps: int, history_budget: int | None = None):
    """Block length and ring sizes the run would use (for estimates and tests)."""
    q = groups[0].agent.p + groups[0].controller.n_shared
    D = max_link_delay(tree)
    nrows = int(np.count_nonzero(np.bincount(tree.parent[1:], minlength=tree.n_agents))) if tree.n_agents > 1 else 0
    budget = DEFAULT_HISTORY_BUDGET if history_budget is None else int(history_budget)
    B = choose_block(steps, D, nrows, q, budget)
    return {
        "block": B,
        "ring_length": D + B,
        "ring_rows": nrows,
        "ring_bytes": ring_bytes(nrows, q, D + B),
        "max_link_delay": D,
    }


def prepare(groups, hetero: bool, nsig: int | None = None) -> float:
    """Generate and compile (or load from cache) the kernels for these models; returns the seconds spent.

    :func:`delaysync.simulate` calls it before starting the clock, so ``simulate_seconds`` excludes
    the JIT start-up.
    """
    t = time.perf_counter()
    if nsig is None:
        nsig = groups[0].agent.p if hetero else groups[0].agent.n
    if kernel_choice() != "scalar":
        # the lane kernels run every run whose whole-horizon rings fit; the scalar module (two
        # kernels per model, ≈ 30 ms each to load from numba's cache) is loaded only by the runs
        # that fall back to it (:func:`_run_scalar`)
        compiled_lanes.get_kernel(groups, hetero, nsig)
    else:
        get_kernel(groups, hetero, nsig)
    return time.perf_counter() - t


def _start(inp: EngineInput, T: int, nwmax: int) -> tuple[int, np.ndarray]:
    """(k0, W): the first step and the stacked states (N, nwmax) in internal order, from X0 or the state."""
    st, N = inp.state, inp.tree.n_agents
    if st is None:
        W = np.zeros((N, nwmax))
        for g, x0 in zip(inp.groups, inp.X0):
            W[g.index, : g.agent.n] = x0
        return 0, W
    if st.engine != NAME:
        raise DelaysyncError(
            f"resume_from: the compiled engine cannot continue a run of the {st.engine} engine (rounding differs)"
        )
    kids = np.bincount(inp.tree.parent[1:], minlength=N) if N > 1 else np.zeros(N, np.int64)
    if (
        not 0 <= st.step < T
        or st.W.shape != (N, nwmax)
        or st.max_delay != max_link_delay(inp.tree)
        or not np.array_equal(st.parents, np.flatnonzero(kids))
    ):
        raise DelaysyncError(
            f"resume_from: the state (step {st.step}) of the compiled engine does not continue this run to T = {T}"
        )
    return int(st.step), own(st.W, np.float64).copy()


def _merged_max_error(inp: EngineInput, m: np.ndarray, k0: int) -> np.ndarray:
    """Per-step maximum error: this run's from k0 on (−1: no agent had one), the state's before k0."""
    out = np.where(m >= 0.0, m, np.nan)
    if k0:
        out[:k0] = inp.state.max_error[:k0]
    return out


def _ring_slots(k0: int, D: int, L: int) -> tuple[np.ndarray, np.ndarray]:
    """Steps k0 − D .. k0 − 1 that exist (≥ 0), their index among them and their ring slot (step mod L)."""
    steps = np.arange(k0 - D, k0)
    ok = steps >= 0
    return np.flatnonzero(ok), steps[ok] % L


def _load_history(hist, sc: Schedule, inp: EngineInput, k0: int, D: int, L: int) -> None:
    """The levels rings of a continued run: every parent's outputs of steps k0 − D .. k0 − 1 (those ≥ 0)."""
    rows = sc.hrow[sc.pos[inp.state.parents]]
    j, slots = _ring_slots(k0, D, L)
    hist[rows[:, None], slots[None, :]] = inp.state.history[:, j]


def _saved_history(hist, sc: Schedule, parents, T: int, D: int, L: int, initial: bool) -> np.ndarray:
    """Every parent's outputs of steps T − D .. T − 1 from the levels rings (before step 0: the history rule)."""
    rows = sc.hrow[sc.pos[parents]]
    out = np.zeros((parents.size, D, hist.shape[2]))
    j, slots = _ring_slots(T, D, L)
    out[:, j] = hist[rows[:, None], slots[None, :]]
    if initial and j.size < D:  # step 0 is still in the ring (T < D ≤ L)
        out[:, : D - j.size] = hist[rows, 0][:, None, :]
    return out


def _pipelined_block(sc: Schedule, layout: str, kernel: str, threads: int, N: int, T: int, k0: int, B: int):
    """The block of a pipelined chain (a serial levels run over two threads), or None when not pipelined."""
    if (
        sc.mode != "levels"
        or layout not in ("auto", "levels")
        or kernel == "scalar"
        or threads < 2
        or bool(np.any(sc.seg_par))
    ):
        return None
    Bp = max(1, B // (PIPELINE_SLACK + 1))
    if N < PIPELINE_MIN_AGENTS or -(-(T + 1 - k0) // Bp) < PIPELINE_MIN_BLOCKS:
        return None
    return Bp


def _run_scalar(inp: EngineInput, W0, k0: int, threads: int, budget: int, layout: str, kernel: str) -> EngineOutput:
    """The one- and two-agent kernels over the subtree or levels schedule (pipelined for a chain)."""
    tree, groups, progress = inp.tree, inp.groups, inp.progress
    N, T = tree.n_agents, int(inp.steps)
    ref = own(inp.reference, np.float64)
    nsig = ref.shape[1]
    p, q = check_groups(inp, nsig)
    kern = get_kernel(groups, inp.hetero, nsig)
    D = max_link_delay(tree)
    stateful = inp.state is not None or inp.keep_state
    if stateful and layout == "subtrees":
        raise DelaysyncError("compiled engine: a run that keeps or continues a state needs layout 'auto' or 'levels'")
    t_setup = time.perf_counter()  # scheduling and buffers are start-up, reported apart from the run
    sc = pick_schedule(tree, threads, T - k0, D, q, budget, "levels" if stateful else layout)
    nchunk = max(4 * threads, int(sc.chunk_lo.size)) if sc.mode == "subtrees" else max(1, 4 * threads)
    # every per-agent array is laid out in processing order, so a block streams through memory
    gid = np.empty(N, np.int64)
    for gi, g in enumerate(groups):
        gid[sc.pos[g.index]] = gi
    W = W0[sc.order]
    B = T + 1 if sc.mode == "subtrees" else choose_block(T - k0, D, sc.nrows, q, budget)
    Bp = _pipelined_block(sc, layout, kernel, threads, N, T, k0, B)
    L = D + B if Bp is None else D + (PIPELINE_SLACK + 1) * Bp
    B = B if Bp is None else Bp
    hist = np.empty((max(sc.nrows, 1), L, q))
    hist.fill(0.0)  # fault the pages in now: on a VM first touch costs ~1-3 s/GB, start-up rather than simulation
    if inp.state is not None:
        _load_history(hist, sc, inp, k0, D, L)
    errors, rec_row, states, outputs = recordings(inp, sc.pos, T, N, p)
    tq, tm = _tail(inp, N)
    ef = np.full(N, np.nan)
    # every kernel argument by its name (:data:`RUN_ARGS`, :data:`RANGE_ARGS`)
    values = dict(T=T, L=L, init_hist=inp.history == "initial", gid=gid, W=W, hist=hist, ref=ref)
    values.update(yr=own(inp.yr, np.float64), ef=ef, errors=errors, rec_row=rec_row, states=states, outputs=outputs)
    values.update(tq=tq, tm=tm, **agent_arrays(tree, sc), **segment_arrays(sc))
    setup_seconds = time.perf_counter() - t_setup
    if Bp is not None:

        def blocks(a0: int, a1: int, t0: int, t1: int, cm: np.ndarray) -> None:
            kern.run_range(*RANGE_ARGS.bind(values, a0=a0, a1=a1, crow=0, t0=t0, t1=t1, cm=cm))

        m = run_pipelined(blocks, pipeline_split(gid, groups), N, T, B, progress, slack=PIPELINE_SLACK, k0=k0)
    else:
        m = _run_blocks(kern, values, k0, T, B, nchunk, progress)
    if progress is not None:
        progress(T, T)
    W0[sc.order] = W
    state = None
    if inp.keep_state:
        parents = np.flatnonzero(sc.hrow[sc.pos] >= 0)
        hs = _saved_history(hist, sc, parents, T, D, L, values["init_hist"])
        state = EngineState(T, W0, parents, hs, _merged_max_error(inp, m, k0), NAME)
    return EngineOutput(
        ef[sc.pos],
        _merged_max_error(inp, m, k0),
        NAME,
        errors=errors[:, sc.pos] if inp.record_errors else None,
        states=states if inp.rec_idx.size else None,
        outputs=outputs if inp.rec_idx.size else None,
        setup_seconds=setup_seconds,
        state=state,
        extra={
            "block": B,
            "ring_bytes": int(hist.nbytes),
            "threads": threads,
            "schedule": sc.mode + (" pipelined" if Bp is not None else ""),
            **_tail_extra(inp, tm[sc.pos]),
        },
    )


def _tail(inp: EngineInput, N: int) -> tuple[int, np.ndarray]:
    """(tq, tm): the kernels keep in tm[a] each agent's largest error over k ≥ tq (T + 1: none asked for)."""
    tq = int(inp.steps) + 1 if inp.tail_from is None else int(inp.tail_from)
    return tq, np.full(N, -1.0)  # −1: no error in the window (yet)


def _tail_extra(inp: EngineInput, tm: np.ndarray) -> dict:
    """``tail_max`` (internal order, NaN: no error in the window) when the run asked for it."""
    return {} if inp.tail_from is None else {"tail_max": np.where(tm >= 0.0, tm, np.nan)}


def _run_blocks(kern, values: dict, k0: int, T: int, B: int, nchunk: int, progress) -> np.ndarray:
    """Time blocks [t0, t0 + B) from k0, every block through the whole schedule; the per-step maximum error."""
    chunk_max = np.empty((nchunk, B))
    m = np.full(T + 1, -1.0)
    for t0 in range(k0, T + 1, B):
        t1 = min(T + 1, t0 + B)
        chunk_max.fill(-1.0)
        kern.run_block(*RUN_ARGS.bind(values, t0=t0, t1=t1, cm=chunk_max))
        m[t0:t1] = chunk_max[:, : t1 - t0].max(axis=0)
        if progress is not None and t1 <= T:
            progress(t1 - 1, T)
    return m


def _lanes_output(inp: EngineInput, out: dict, W, k0: int, threads: int) -> EngineOutput:
    """The EngineOutput of a lane-kernel run (arrays already in internal order)."""
    T = int(inp.steps)
    if inp.progress is not None:
        inp.progress(T, T)
    max_error = _merged_max_error(inp, out["max_error_raw"], k0)
    state = None
    if inp.keep_state:
        state = EngineState(T, W, out["parents"], out["history"], max_error, NAME)
    rec = bool(inp.rec_idx.size)
    return EngineOutput(
        out["errors_final"],
        max_error,
        NAME,
        errors=out["errors"] if inp.record_errors else None,
        states=out["states"] if rec else None,
        outputs=out["outputs"] if rec else None,
        setup_seconds=out["setup_seconds"],
        state=state,
        extra={
            "block": out.get("block", T + 1 - k0),
            "ring_bytes": out["ring_bytes"],
            "threads": threads,
            "schedule": out.get("schedule", "lanes"),
            "lane_fill": out["lane_fill"],
            **_tail_extra(inp, out["tail_max"]),
        },
    )


def run(
    inp: EngineInput, *, history_budget: int | None = None, threads: int | None = None, layout: str = "auto"
) -> EngineOutput:
    """The compiled, agent-major engine; same results as the numpy engine (to rounding).

    ``layout``: "auto" (lane blocks for a deep, narrow tree over a long horizon; lanes where the
    whole horizon's rings fit and the batches fill; else the scalar kernel's subtrees or levels),
    "lanes", "subtrees" or "levels" (the scalar kernel's, pipelined for a chain). ``extra`` of the
    result: ``block`` (time-block length B), ``ring_bytes``, ``threads``, ``schedule`` ("lanes",
    "lane blocks", "lane blocks pipelined", "subtrees", "levels" or "levels pipelined") and, for
    the lane kernels, ``lane_fill``.
    """
    require_numba()
    if layout not in LAYOUTS:
        raise DelaysyncError(f"compiled engine: layout must be one of {', '.join(map(repr, LAYOUTS))}; got {layout!r}")
    T = int(inp.steps)
    check_groups(inp, inp.reference.shape[1])
    budget = DEFAULT_HISTORY_BUDGET if history_budget is None else int(history_budget)
    k0, W = _start(inp, T, max(g.agent.n + g.controller.nc for g in inp.groups))
    if threads is None:
        threads = 1 if inp.tree.n_agents * (T + 1 - k0) < SERIAL_MAX_AGENT_STEPS else n_threads()
    threads = max(1, int(threads))
    kernel = kernel_choice()
    sv_in = None if inp.state is None else inp.state.history
    # a deep, narrow tree (no level wide enough for threads to share) over a long horizon: the lane
    # kernels in time blocks, pipelined (its whole-horizon rings would stream from memory on one thread)
    narrow = kernel != "scalar" and layout == "auto" and _narrow(inp.tree)
    if narrow and T - k0 > lane_blocks.LANE_BLOCK:
        out = _lane_blocks(inp, W, k0, sv_in, threads, budget)
        if out is not None:
            return out
        narrow = False
    if layout == "lanes" or (kernel != "scalar" and layout == "auto"):
        forced = layout == "lanes" or kernel == "simd"
        out = compiled_lanes.run_lanes(
            inp,
            W,
            k0,
            sv_in,
            inp.keep_state,
            threads=threads,
            history_budget=budget,
            min_fill=0.0 if forced else compiled_lanes.MIN_FILL,
        )
        if out is not None:
            return _lanes_output(inp, out, W, k0, threads)
        layout = "auto"  # the rings of the whole horizon do not fit, or the lanes would stay empty: time blocks
        if narrow:
            out = _lane_blocks(inp, W, k0, sv_in, threads, budget)
            if out is not None:
                return out
    return _run_scalar(inp, W, k0, threads, budget, layout, kernel)


def _narrow(tree) -> bool:
    """No level of the tree is wide enough to be split over threads (a chain, a broom)."""
    return int(np.bincount(np.asarray(tree.depths)).max()) < PARALLEL_LEVEL_WIDTH


def _lane_blocks(inp: EngineInput, W, k0: int, sv_in, threads: int, budget: int) -> EngineOutput | None:
    """:func:`.lane_blocks.run_lane_blocks` breadth-first (a stable sort by depth is parent-first)."""
    order = np.argsort(np.asarray(inp.tree.depths), kind="stable")
    out = lane_blocks.run_lane_blocks(inp, W, k0, sv_in, inp.keep_state, order=order, threads=threads, budget=budget)
    return None if out is None else _lanes_output(inp, out, W, k0, threads)
