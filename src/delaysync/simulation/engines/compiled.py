"""Compiled agent-major engine (numba): a tree is a cascade, so agents advance one after another.

Once a parent's outputs over a time block [t0, t0 + B) are known, each child runs that whole
block with its state in registers, reading the parent's (y, ξ) history. The per-agent update is
generated straight-line code with the models' non-zero matrix entries as constants, two agents
interleaved to hide the latency of their sums (see :func:`kernel_source`). Two schedules:

* **subtrees** (:func:`subtree_schedule`, the default whenever its rings fit): a small top of
  the tree runs first; below it, independent subtrees are dealt to balanced chunks that run in
  parallel, each in depth-first preorder over the whole horizon (B = T + 1). In preorder the
  ring of depth d is free again when the next agent of depth d starts, so a chunk needs one
  ring per depth: a few hundred rings for 10⁶ agents, all in cache.
* **levels** (:func:`schedule`): breadth-first, level by level (wide levels split over threads),
  every agent with children keeping a ring of its last L = D + B outputs (D the largest link
  delay), B chosen from a memory budget. Used for deep chains (a path of 10⁴ agents over 2·10⁵
  steps), where per-depth rings over the whole horizon would not fit. A serial run of levels
  (a chain) is *pipelined* on two threads (:mod:`.compiled_pipeline`): the first half of the
  agents runs block b + 1 while the second runs block b.

With ``DELAYSYNC_KERNEL`` at "auto" (the default) a run whose whole-horizon rings fit goes to the
lane kernels of :mod:`.compiled_lanes` instead (8 agents of one model in lock-step, packed
instructions); "scalar" keeps the kernels described here, for comparisons in one process.

Either way memory is O(rings · (D + B)), never O(N · T). Summary errors (per-agent final error
and the per-step maximum over agents) are reduced as the run goes. A run can return the state it
reached (:class:`~.base.EngineState`) and a later run continue from it, bit for bit as one long
run: the lane kernels and the levels schedule support it (the subtree schedule reuses its rings).

numba is a core dependency; without it (:mod:`.compiled_common`) :func:`numba_available` is
False and ``engine="auto"`` runs the numpy engine. Every fused multiply-add is written out, so all
compiled kernels (scalar, lanes, pipelined) give the same bits, and they agree with the numpy
engine to rounding: ~1e-15 relative to the largest value the run went through (its transient
peak), well inside 1e-12.
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

from ...closedloop import local_loop
from ...errors import DelaysyncError, InternalError
from . import compiled_lanes
from .base import EngineInput, EngineOutput, EngineState, Schedule
from .compiled_common import (  # noqa: F401 - part of this engine's interface
    FASTMATH,
    FMA_IMPORT,
    KERNELS,
    NUMBA_ERROR,
    fma,
    kernel_choice,
    model_hash,
    numba,
)
from .compiled_common import lin as _lin
from .compiled_common import max_link_delay as _max_link_delay
from .compiled_common import own as _own
from .compiled_common import recordings as _recordings
from .compiled_memory import (  # noqa: F401 - part of this engine's interface
    DEFAULT_HISTORY_BUDGET,
    MAX_BLOCK,
    choose_block,
    estimate_memory,
    fixed_bytes,
    history_rows_bound,
    ring_bytes,
)
from .compiled_pipeline import (  # noqa: F401 - part of this engine's interface
    PIPELINE_MIN_AGENTS,
    PIPELINE_MIN_BLOCKS,
    PIPELINE_SLACK,
    pipeline_split,
    run_pipelined,
)
from .compiled_schedule import (  # noqa: F401 - part of this engine's interface
    MAX_TOP,
    PARALLEL_LEVEL_WIDTH,
    PARALLEL_MIN_WORK,
    even_chunks,
    schedule,
    subtree_schedule,
)
from .kernel_cache import KERNEL_DIR_ENV, kernel_dir, load_module  # noqa: F401 - kernel_dir is public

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
# The per-agent update is generated as straight-line code with each group's matrices as
# constants (only the non-zero entries, exact float literals), so an agent's state lives in
# registers; the module is written once per set of models to a cache folder and compiled by
# numba with cache=True, so later runs load the machine code instead of compiling it.

_ARR = {
    "i1": "int64[::1]",
    "f1": "float64[::1]",
    "f2": "float64[:, ::1]",
    "f3": "float64[:, :, ::1]",
    "b1": "boolean[::1]",
}
_ADV_ARGS = [
    ("a", "int64"),
    ("t0", "int64"),
    ("t1", "int64"),
    ("T", "int64"),
    ("L", "int64"),
    ("init_hist", "boolean"),
    ("W", "f2"),
    ("hist", "f3"),
    ("ref", "f2"),
    ("yr", "f2"),
    ("cvec", "f1"),
    ("kap", "i1"),
    ("kaph", "i1"),
    ("pd", "i1"),
    ("hpar", "i1"),
    ("hrow", "i1"),
    ("cm", "f2"),
    ("crow", "int64"),
    ("ef", "f1"),
    ("errors", "f2"),
    ("rec_row", "i1"),
    ("states", "f3"),
    ("outputs", "f3"),
    ("tq", "int64"),  # per agent, the largest error over k ≥ tq goes to tm (the error floor by depth)
    ("tm", "f1"),
]
_RUN_ARGS = [
    ("t0", "int64"),
    ("t1", "int64"),
    ("T", "int64"),
    ("L", "int64"),
    ("init_hist", "boolean"),
    ("seg_lo", "i1"),
    ("seg_hi", "i1"),
    ("seg_par", "b1"),
    ("chunk_ptr", "i1"),
    ("chunk_lo", "i1"),
    ("chunk_hi", "i1"),
    ("pair_ok", "b1"),
    ("gid", "i1"),
] + [x for x in _ADV_ARGS[6:] if x[0] != "crow"]


def _sig(args, extra=()) -> str:
    return "void(" + ", ".join(_ARR.get(t, t) for t in list(extra) + [t for _, t in args]) + ")"


def _lane_prologue(add, lanes: int, nw: int) -> None:
    """Each lane's agent index, state registers and per-agent parameters, loaded once per block."""
    for ln in range(lanes):
        add(f"    a{ln} = a + {ln}")
        for i in range(nw):
            add(f"    w{i}_{ln} = W[a{ln}, {i}]")
        for nm, arr in (
            ("ca", "cvec"),
            ("ka", "kap"),
            ("kh", "kaph"),
            ("pda", "pd"),
            ("hp", "hpar"),
            ("hr", "hrow"),
            ("rr", "rec_row"),
        ):
            add(f"    {nm}_{ln} = {arr}[a{ln}]")


def _group_source(gi: int, g, err_state: bool, nsig: int, lanes: int) -> str:
    """``adv{lanes}_{gi}``: agents a .. a+lanes-1 (same group, consecutive positions) in lockstep.

    Interleaving independent agents hides the latency of each agent's chain of adds; within a
    step every lane's outputs are stored before any lane reads its parent, so lane 1 may even be
    lane 0's child (zero delay included).
    """
    a, k = g.agent, g.controller
    n, nc, p, nxi = a.n, k.nc, a.p, k.n_shared
    nw = n + nc
    M, Nin, O = local_loop(a, k)
    U = np.hstack([M, Nin])
    q = p + nxi
    out = []
    add = out.append
    add(f"@njit({_sig(_ADV_ARGS)!r}, cache=True, nogil=True, fastmath={FASTMATH!r})")
    add(f"def adv{lanes}_{gi}(" + ", ".join(nm for nm, _ in _ADV_ARGS) + "):")
    add("    rec_err = errors.shape[0] > 0")
    _lane_prologue(add, lanes, nw)
    add("    sl = t0 % L - 1  # ring slot of step k, advanced without a division per step")
    add("    for k in range(t0, t1):")
    add("        sl += 1\n        if sl == L:\n            sl = 0")
    for ln in range(lanes):
        w = [f"w{i}_{ln}" for i in range(nw)]
        for r in range(q):
            add(f"        o{r}_{ln} = {_lin(O[r], w)}")
    for ln in range(lanes):
        add(f"        if hr_{ln} >= 0:")
        for r in range(q):
            add(f"            hist[hr_{ln}, sl, {r}] = o{r}_{ln}")
    for ln in range(lanes):
        sig = [f"w{i}_{ln}" for i in range(nsig)] if err_state else [f"o{i}_{ln}" for i in range(nsig)]
        add(f"        if k >= pda_{ln}:\n            jr = k - pda_{ln}\n            e = 0.0")
        for r in range(nsig):
            add(f"            d = {sig[r]} - ref[jr, {r}]\n            e = fma(d, d, e)")
        add("            e = np.sqrt(e)\n            if e > cm[crow, k - t0]:\n                cm[crow, k - t0] = e")
        add(f"            if k == T:\n                ef[a{ln}] = e")
        add(f"            if rec_err:\n                errors[k, a{ln}] = e")
        add(f"            if k >= tq and e > tm[a{ln}]:\n                tm[a{ln}] = e")
        add(f"        if rr_{ln} >= 0:")
        for i in range(n):
            add(f"            states[k, rr_{ln}, {i}] = w{i}_{ln}")
        for i in range(p):
            add(f"            outputs[k, rr_{ln}, {i}] = o{i}_{ln}")
    add("        if k == T:\n            break")
    for ln in range(lanes):
        add(f"        jy = k - ka_{ln}\n        if jy < 0:\n            jy = 0 if init_hist else -1")
        add(f"        jx = k - kh_{ln}\n        if jx < 0:\n            jx = 0 if init_hist else -1")
        add(f"        if hp_{ln} < 0:")  # the exosystem: y = y_r, ξ = 0
        add("            if jy >= 0:")
        for r in range(p):
            add(f"                y{r}_{ln} = yr[jy, {r}]")
        add("            else:")
        for r in range(p):
            add(f"                y{r}_{ln} = 0.0")
        for r in range(nxi):
            add(f"            x{r}_{ln} = 0.0")
        add(f"        else:\n            if jy >= 0:\n                sy = sl - ka_{ln} if k >= ka_{ln} else 0")
        add("                if sy < 0:\n                    sy += L")
        for r in range(p):
            add(f"                y{r}_{ln} = hist[hp_{ln}, sy, {r}]")
        add("            else:")
        for r in range(p):
            add(f"                y{r}_{ln} = 0.0")
        add(f"            if jx >= 0:\n                sx = sl - kh_{ln} if k >= kh_{ln} else 0")
        add("                if sx < 0:\n                    sx += L")
        for r in range(nxi):
            add(f"                x{r}_{ln} = hist[hp_{ln}, sx, {p + r}]")
        add("            else:")
        for r in range(nxi):
            add(f"                x{r}_{ln} = 0.0")
        for r in range(p):
            add(f"        z{r}_{ln} = (o{r}_{ln} - y{r}_{ln}) * ca_{ln}")
        for r in range(nxi):
            add(f"        h{r}_{ln} = (o{p + r}_{ln} - x{r}_{ln}) * ca_{ln}")
    for r in range(nw):
        for ln in range(lanes):
            un = (
                [f"w{i}_{ln}" for i in range(nw)]
                + [f"z{i}_{ln}" for i in range(p)]
                + [f"h{i}_{ln}" for i in range(nxi)]
            )
            add(f"        n{r}_{ln} = {_lin(U[r], un)}")
    for ln in range(lanes):
        for r in range(nw):
            add(f"        w{r}_{ln} = n{r}_{ln}")
    for ln in range(lanes):
        for i in range(nw):
            add(f"    W[a{ln}, {i}] = w{i}_{ln}")
    return "\n".join(out) + "\n"


def kernel_source(groups, hetero: bool, nsig: int) -> str:
    """The generated module: ``adv1_g``/``adv2_g`` per group, dispatchers and the block driver ``run_block``."""
    G = len(groups)
    parts = ["# generated by delaysync.simulation.engines.compiled: do not edit", "import numpy as np",
             "from numba import njit, prange", FMA_IMPORT, ""]  # fmt: skip
    for gi, g in enumerate(groups):
        for lanes in (1, 2):
            parts.append(_group_source(gi, g, not hetero, nsig, lanes))
    adv_names = ", ".join(nm for nm, _ in _ADV_ARGS)
    for lanes in (1, 2):
        parts.append(f"@njit({_sig(_ADV_ARGS, ['int64'])!r}, cache=True, nogil=True)")
        parts.append(f"def dispatch{lanes}(g, {adv_names}):")
        for gi in range(G):
            parts.append(f"    {'if' if gi == 0 else 'elif'} g == {gi}:\n        adv{lanes}_{gi}({adv_names})")
        parts.append("")
    run_names = ", ".join(nm for nm, _ in _RUN_ARGS)
    rr_args = (
        [("a0", "int64"), ("a1", "int64"), ("crow", "int64")]
        + _ADV_ARGS[1:6]
        + [("pair_ok", "b1"), ("gid", "i1")]
        + [x for x in _ADV_ARGS[6:] if x[0] != "crow"]
    )
    rr_names = ", ".join(nm for nm, _ in rr_args[3:])
    parts.append(f"@njit({_sig(rr_args)!r}, cache=True, nogil=True)")
    parts.append(f"def run_range({', '.join(nm for nm, _ in rr_args)}):")
    parts.append(
        """    a = a0
    while a < a1:
        if a + 1 < a1 and gid[a + 1] == gid[a] and pair_ok[a]:
            dispatch2(gid[a], CALL)
            a += 2
        else:
            dispatch1(gid[a], CALL)
            a += 1
""".replace("CALL", adv_names)
    )
    parts.append(f"@njit({_sig(_RUN_ARGS)!r}, cache=True, parallel=True, nogil=True)")
    parts.append(f"def run_block({run_names}):")
    rest = rr_names
    parts.append(
        """    for s in range(seg_lo.size):
        if seg_par[s]:
            c0 = chunk_ptr[s]
            for c in prange(chunk_ptr[s + 1] - c0):
                run_range(chunk_lo[c0 + c], chunk_hi[c0 + c], c, REST)
        else:
            run_range(seg_lo[s], seg_hi[s], 0, REST)
""".replace("REST", rest)
    )
    return "\n".join(parts)


_KERNELS: dict = {}
_SOURCE_VERSION = 5  #: bump when the generated code changes shape (5: tail maxima tq, tm)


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
    D = _max_link_delay(tree)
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


def _pick_schedule(tree, threads: int, T: int, D: int, q: int, budget: int, layout: str) -> Schedule:
    """Depth-first subtrees with rings reused by depth (they stay in cache) when the whole horizon fits
    for every ring; else breadth-first levels in time blocks, one ring per parent."""
    if layout not in ("auto", "subtrees", "levels"):
        raise DelaysyncError(f"compiled engine: layout must be 'auto', 'subtrees' or 'levels'; got {layout!r}")
    sub = subtree_schedule(tree, threads) if layout != "levels" else None
    if sub is not None and (layout == "subtrees" or ring_bytes(max(sub.nrows, 1), q, D + T + 1) <= budget):
        return sub
    return schedule(tree, threads, block_of=lambda rows: choose_block(T, D, rows, q, budget))


def _check_groups(inp: EngineInput, nsig: int) -> tuple[int, int]:
    groups = inp.groups
    if not inp.hetero and any(g.agent.n != nsig for g in groups):
        raise InternalError("compiled engine: state errors need every agent's state to match the exosystem's")
    p = groups[0].agent.p
    q = p + groups[0].controller.n_shared
    if any(g.agent.p != p or g.controller.n_shared != q - p for g in groups):
        raise InternalError("compiled engine: all groups must share the output and shared-variable sizes")
    return p, q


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
    if (not 0 <= st.step < T or st.W.shape != (N, nwmax) or st.max_delay != _max_link_delay(inp.tree)
            or not np.array_equal(st.parents, np.flatnonzero(kids))):  # fmt: skip
        raise DelaysyncError(
            f"resume_from: the state (step {st.step}) of the compiled engine does not continue this run to T = {T}"
        )
    return int(st.step), _own(st.W, np.float64).copy()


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
    if sc.mode != "levels" or layout != "auto" or kernel == "scalar" or threads < 2 or bool(np.any(sc.seg_par)):
        return None
    Bp = max(1, B // (PIPELINE_SLACK + 1))
    if N < PIPELINE_MIN_AGENTS or -(-(T + 1 - k0) // Bp) < PIPELINE_MIN_BLOCKS:
        return None
    return Bp


def _run_scalar(inp: EngineInput, W0, k0: int, threads: int, budget: int, layout: str, kernel: str) -> EngineOutput:
    """The one- and two-agent kernels over the subtree or levels schedule (pipelined for a chain)."""
    tree, groups, progress = inp.tree, inp.groups, inp.progress
    N, T = tree.n_agents, int(inp.steps)
    ref = _own(inp.reference, np.float64)
    nsig = ref.shape[1]
    p, q = _check_groups(inp, nsig)
    kern = get_kernel(groups, inp.hetero, nsig)
    D = _max_link_delay(tree)
    stateful = inp.state is not None or inp.keep_state
    if stateful and layout == "subtrees":
        raise DelaysyncError("compiled engine: a run that keeps or continues a state needs layout 'auto' or 'levels'")
    t_setup = time.perf_counter()  # scheduling and buffers are start-up, reported apart from the run
    sc = _pick_schedule(tree, threads, T - k0, D, q, budget, "levels" if stateful else layout)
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
    order = sc.order
    per = [_own(a[order], dt) for a, dt in ((tree.coefficients, np.float64), (tree.delay, np.int64),
           (tree.protocol_delay, np.int64), (tree.path_delays, np.int64))]  # fmt: skip
    yr_c = _own(inp.yr, np.float64)
    ef = np.full(N, np.nan)
    errors, rec_row, states, outputs = _recordings(inp, sc.pos, T, N, p)
    init_hist = inp.history == "initial"
    tq, tm = _tail(inp, N)
    setup_seconds = time.perf_counter() - t_setup
    if Bp is not None:
        args = (T, L, init_hist, sc.pair_ok, gid, W, hist, ref, yr_c, *per, sc.hpar, sc.hrow)
        m = run_pipelined(kern.run_range, pipeline_split(gid, groups), N, T, B, args,
                          (ef, errors, rec_row, states, outputs, tq, tm), progress, slack=PIPELINE_SLACK,
                          k0=k0)  # fmt: skip
    else:
        m = _run_blocks(kern, sc, k0, T, L, B, nchunk, init_hist, gid, W, hist, ref, yr_c, per,
                        (ef, errors, rec_row, states, outputs, tq, tm), progress)  # fmt: skip
    if progress is not None:
        progress(T, T)
    W0[order] = W
    state = None
    if inp.keep_state:
        parents = np.flatnonzero(sc.hrow[sc.pos] >= 0)
        hs = _saved_history(hist, sc, parents, T, D, L, init_hist)
        state = EngineState(T, W0, parents, hs, _merged_max_error(inp, m, k0), NAME)
    return EngineOutput(ef[sc.pos], _merged_max_error(inp, m, k0), NAME,
                        errors=errors[:, sc.pos] if inp.record_errors else None,
                        states=states if inp.rec_idx.size else None, outputs=outputs if inp.rec_idx.size else None,
                        setup_seconds=setup_seconds, state=state,
                        extra={"block": B, "ring_bytes": int(hist.nbytes), "threads": threads,
                               "schedule": sc.mode + (" pipelined" if Bp is not None else ""),
                               **_tail_extra(inp, tm[sc.pos])})  # fmt: skip


def _tail(inp: EngineInput, N: int) -> tuple[int, np.ndarray]:
    """(tq, tm): the kernels keep in tm[a] each agent's largest error over k ≥ tq (T + 1: none asked for)."""
    tq = int(inp.steps) + 1 if inp.tail_from is None else int(inp.tail_from)
    return tq, np.full(N, -1.0)  # −1: no error in the window (yet)


def _tail_extra(inp: EngineInput, tm: np.ndarray) -> dict:
    """``tail_max`` (internal order, NaN: no error in the window) when the run asked for it."""
    return {} if inp.tail_from is None else {"tail_max": np.where(tm >= 0.0, tm, np.nan)}


def _run_blocks(kern, sc: Schedule, k0, T, L, B, nchunk, init_hist, gid, W, hist, ref, yr_c, per, outs, progress):
    """Time blocks [t0, t0 + B) from k0, every block through the whole schedule; the per-step maximum error."""
    chunk_max = np.empty((nchunk, B))
    m = np.full(T + 1, -1.0)
    for t0 in range(k0, T + 1, B):
        t1 = min(T + 1, t0 + B)
        chunk_max.fill(-1.0)
        kern.run_block(t0, t1, T, L, init_hist, sc.seg_lo, sc.seg_hi, sc.seg_par, sc.chunk_ptr, sc.chunk_lo,
                       sc.chunk_hi, sc.pair_ok, gid, W, hist, ref, yr_c, *per, sc.hpar, sc.hrow, chunk_max,
                       *outs)  # fmt: skip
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
    return EngineOutput(out["errors_final"], max_error, NAME, errors=out["errors"] if inp.record_errors else None,
                        states=out["states"] if rec else None, outputs=out["outputs"] if rec else None,
                        setup_seconds=out["setup_seconds"], state=state,
                        extra={"block": T + 1 - k0, "ring_bytes": out["ring_bytes"], "threads": threads,
                               "schedule": "lanes", "lane_fill": out["lane_fill"],
                               **_tail_extra(inp, out["tail_max"])})  # fmt: skip


def run(inp: EngineInput, *, history_budget: int | None = None, threads: int | None = None,
        layout: str = "auto") -> EngineOutput:  # fmt: skip
    """The compiled, agent-major engine; same results as the numpy engine (to rounding).

    ``layout``: "auto" (lanes where the whole horizon's rings fit and the batches fill, else the
    scalar kernel's subtrees or levels), "lanes", "subtrees" or "levels". ``extra`` of the result:
    ``block`` (time-block length B), ``ring_bytes``, ``threads``, ``schedule`` ("lanes",
    "subtrees", "levels" or "levels pipelined") and, for lanes, ``lane_fill``.
    """
    require_numba()
    if layout not in LAYOUTS:
        raise DelaysyncError(f"compiled engine: layout must be one of {', '.join(map(repr, LAYOUTS))}; got {layout!r}")
    T = int(inp.steps)
    _check_groups(inp, inp.reference.shape[1])
    budget = DEFAULT_HISTORY_BUDGET if history_budget is None else int(history_budget)
    k0, W = _start(inp, T, max(g.agent.n + g.controller.nc for g in inp.groups))
    if threads is None:
        threads = 1 if inp.tree.n_agents * (T + 1 - k0) < SERIAL_MAX_AGENT_STEPS else n_threads()
    threads = max(1, int(threads))
    kernel = kernel_choice()
    if layout == "lanes" or (kernel != "scalar" and layout == "auto"):
        forced = layout == "lanes" or kernel == "simd"
        sv_in = None if inp.state is None else inp.state.history
        out = compiled_lanes.run_lanes(inp, W, k0, sv_in, inp.keep_state, threads=threads, history_budget=budget,
                                       min_fill=0.0 if forced else compiled_lanes.MIN_FILL)  # fmt: skip
        if out is not None:
            return _lanes_output(inp, out, W, k0, threads)
        layout = "auto"  # the rings of the whole horizon do not fit, or the lanes would stay empty: time blocks
    return _run_scalar(inp, W, k0, threads, budget, layout, kernel)
