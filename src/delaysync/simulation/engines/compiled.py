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
  steps), where per-depth rings over the whole horizon would not fit.

Either way memory is O(rings · (D + B)), never O(N · T). Summary errors (per-agent final error
and the per-step maximum over agents) are reduced as the run goes.

numba is optional (``pip install delaysync[fast]``): :func:`numba_available` tells whether this
engine can run; the time-major numpy engine gives the same numbers (to rounding) without it.
Arithmetic is IEEE double without reassociation (numba fastmath off except fused multiply-add
contraction), so the two engines agree to rounding: ~1e-15 relative to the largest value the run
went through (its transient peak), well inside 1e-12.
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

from ...closedloop import local_loop
from ...errors import DelaysyncError
from .base import EngineInput, EngineOutput, Schedule
from .compiled_memory import (  # noqa: F401 - part of this engine's interface
    DEFAULT_HISTORY_BUDGET,
    MAX_BLOCK,
    choose_block,
    estimate_memory,
    fixed_bytes,
    history_rows_bound,
    ring_bytes,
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

try:  # pragma: no cover - depends on the environment
    import numba

    _NUMBA_ERROR = None
except Exception as exc:  # pragma: no cover - depends on the environment
    numba = None
    _NUMBA_ERROR = exc

#: numba fastmath flags of the per-agent kernels: only 'contract' (a·b + c may become one fused
#: multiply-add, rounded once); no reassociation, no NaN/inf assumptions, so the order of every
#: sum is the one written and results agree with the numpy engine to rounding (~1e-15 relative)
FASTMATH = {"contract"}


def numba_available() -> bool:
    """True when numba can be imported (the compiled engine can run)."""
    return numba is not None


def require_numba() -> None:
    if numba is None:
        raise DelaysyncError(
            "engine 'compiled' needs numba, which is not installed (pip install 'delaysync[fast]'); "
            f"use engine='numpy' or 'auto' ({type(_NUMBA_ERROR).__name__}: {_NUMBA_ERROR})"
        )


def n_threads() -> int:
    return int(numba.get_num_threads()) if numba is not None else 1


# ------------------------------------------------------------------------------- kernels
# The per-agent update is generated as straight-line code with each group's matrices as
# constants (only the non-zero entries, exact float literals), so an agent's state lives in
# registers; the module is written once per set of models to a cache folder and compiled by
# numba with cache=True, so later runs load the machine code instead of compiling it.

_ARR = {"i1": "int64[::1]", "f1": "float64[::1]", "f2": "float64[:, ::1]", "f3": "float64[:, :, ::1]",
        "b1": "boolean[::1]"}
_ADV_ARGS = [("a", "int64"), ("t0", "int64"), ("t1", "int64"), ("T", "int64"), ("L", "int64"),
             ("init_hist", "boolean"), ("W", "f2"), ("hist", "f3"), ("ref", "f2"), ("yr", "f2"), ("cvec", "f1"),
             ("kap", "i1"), ("kaph", "i1"), ("pd", "i1"), ("hpar", "i1"), ("hrow", "i1"), ("cm", "f2"),
             ("crow", "int64"), ("ef", "f1"), ("errors", "f2"), ("rec_row", "i1"), ("states", "f3"),
             ("outputs", "f3")]
_RUN_ARGS = [("t0", "int64"), ("t1", "int64"), ("T", "int64"), ("L", "int64"), ("init_hist", "boolean"),
             ("seg_lo", "i1"), ("seg_hi", "i1"), ("seg_par", "b1"), ("chunk_ptr", "i1"), ("chunk_lo", "i1"),
             ("chunk_hi", "i1"), ("pair_ok", "b1"), ("gid", "i1")] + [x for x in _ADV_ARGS[6:] if x[0] != "crow"]


def _sig(args, extra=()) -> str:
    return "void(" + ", ".join(_ARR.get(t, t) for t in list(extra) + [t for _, t in args]) + ")"


def _lin(row, names) -> str:
    """Left-to-right sum of the non-zero terms coefficient · name, with exact float literals."""
    terms = []
    for v, nm in zip(row, names):
        v = float(v)
        if v == 0.0:
            continue
        if v == 1.0:
            t, neg = nm, False
        elif v == -1.0:
            t, neg = nm, True
        else:
            t, neg = f"{abs(v)!r} * {nm}", v < 0
        if not terms:
            terms.append(f"-{t}" if neg else t)
        else:
            terms.append(f" - {t}" if neg else f" + {t}")
    return "".join(terms) if terms else "0.0"


def _lane_prologue(add, lanes: int, nw: int) -> None:
    """Each lane's agent index, state registers and per-agent parameters, loaded once per block."""
    for ln in range(lanes):
        add(f"    a{ln} = a + {ln}")
        for i in range(nw):
            add(f"    w{i}_{ln} = W[a{ln}, {i}]")
        for nm, arr in (("ca", "cvec"), ("ka", "kap"), ("kh", "kaph"), ("pda", "pd"), ("hp", "hpar"),
                        ("hr", "hrow"), ("rr", "rec_row")):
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
            add(f"            d = {sig[r]} - ref[jr, {r}]\n            e += d * d")
        add("            e = np.sqrt(e)\n            if e > cm[crow, k - t0]:\n                cm[crow, k - t0] = e")
        add(f"            if k == T:\n                ef[a{ln}] = e")
        add(f"            if rec_err:\n                errors[k, a{ln}] = e")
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
            un = [f"w{i}_{ln}" for i in range(nw)] + [f"z{i}_{ln}" for i in range(p)] + \
                 [f"h{i}_{ln}" for i in range(nxi)]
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
    parts = ["# generated by delaysync.engine_compiled: do not edit", "import numpy as np",
             "from numba import njit, prange", ""]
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
    rr_args = [("a0", "int64"), ("a1", "int64"), ("crow", "int64")] + _ADV_ARGS[1:6] + \
        [("pair_ok", "b1"), ("gid", "i1")] + [x for x in _ADV_ARGS[6:] if x[0] != "crow"]
    rr_names = ", ".join(nm for nm, _ in rr_args[3:])
    parts.append(f"@njit({_sig(rr_args)!r}, cache=True, nogil=True)")
    parts.append(f"def run_range({', '.join(nm for nm, _ in rr_args)}):")
    parts.append("""    a = a0
    while a < a1:
        if a + 1 < a1 and gid[a + 1] == gid[a] and pair_ok[a]:
            dispatch2(gid[a], CALL)
            a += 2
        else:
            dispatch1(gid[a], CALL)
            a += 1
""".replace("CALL", adv_names))
    parts.append(f"@njit({_sig(_RUN_ARGS)!r}, cache=True, parallel=True, nogil=True)")
    parts.append(f"def run_block({run_names}):")
    rest = rr_names
    parts.append("""    for s in range(seg_lo.size):
        if seg_par[s]:
            c0 = chunk_ptr[s]
            for c in prange(chunk_ptr[s + 1] - c0):
                run_range(chunk_lo[c0 + c], chunk_hi[c0 + c], c, REST)
        else:
            run_range(seg_lo[s], seg_hi[s], 0, REST)
""".replace("REST", rest))
    return "\n".join(parts)


_KERNELS: dict = {}
_SOURCE_VERSION = 3  #: bump when the generated code changes shape


def get_kernel(groups, hetero: bool, nsig: int):
    """The compiled module for these models (generated, written and compiled/loaded once per process)."""
    require_numba()
    h = hashlib.sha1(f"{bool(hetero)} {int(nsig)} {numba.__version__} {_SOURCE_VERSION}".encode())
    for g in groups:
        for m in (g.agent.A, g.agent.B, g.agent.C, g.agent.Cm, g.controller.Ac, g.controller.B1, g.controller.B2,
                  g.controller.Bz, g.controller.Fc, g.controller.Hc):
            m = np.ascontiguousarray(m, dtype=np.float64)
            h.update(repr(m.shape).encode())
            h.update(m.tobytes())
    fast = h.hexdigest()
    mod = _KERNELS.get(fast)
    if mod is not None:
        return mod
    src = kernel_source(groups, hetero, nsig)
    key = hashlib.sha1((src + numba.__version__).encode()).hexdigest()[:20]
    # the source run is the one just generated, never the file's contents (kernel_cache)
    mod = load_module(src, f"dsk_{key}.py", f"_delaysync_kernel_{key}")
    _KERNELS[fast] = mod
    return mod


def _max_link_delay(tree) -> int:
    """Longest delay kept in a ring: the root reads y_r(k − κ_1r) from the trajectory (no ring of κ_1r)."""
    return max(int(tree.delay[1:].max(initial=0)), int(tree.protocol_delay[1:].max(initial=0)))


def plan(tree, groups, steps: int, history_budget: int | None = None):
    """Block length and ring sizes the run would use (for estimates and tests)."""
    q = groups[0].agent.p + groups[0].controller.n_shared
    D = _max_link_delay(tree)
    nrows = int(np.count_nonzero(np.bincount(tree.parent[1:], minlength=tree.n_agents))) if tree.n_agents > 1 else 0
    budget = DEFAULT_HISTORY_BUDGET if history_budget is None else int(history_budget)
    B = choose_block(steps, D, nrows, q, budget)
    return {"block": B, "ring_length": D + B, "ring_rows": nrows, "ring_bytes": ring_bytes(nrows, q, D + B),
            "max_link_delay": D}


def prepare(groups, hetero: bool, nsig: int | None = None) -> float:
    """Generate and compile (or load from cache) the kernels for these models; returns the seconds spent.

    :func:`delaysync.simulate` calls it before starting the clock, so ``simulate_seconds`` excludes
    the JIT start-up.
    """
    t = time.perf_counter()
    if nsig is None:
        nsig = groups[0].agent.p if hetero else groups[0].agent.n
    get_kernel(groups, hetero, nsig)
    return time.perf_counter() - t


def _own(x, dtype) -> np.ndarray:
    """A writable, C-contiguous copy-if-needed (numba's eager signatures take no read-only arrays)."""
    x = np.ascontiguousarray(x, dtype=dtype)
    return x if x.flags.writeable else x.copy()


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
        raise DelaysyncError("compiled engine: state errors need every agent's state to match the exosystem's")
    p = groups[0].agent.p
    q = p + groups[0].controller.n_shared
    if any(g.agent.p != p or g.controller.n_shared != q - p for g in groups):
        raise DelaysyncError("compiled engine: all groups must share the output and shared-variable sizes")
    return p, q


def _recordings(inp: EngineInput, pos, T: int, N: int, p: int):
    """(errors, rec_row, states, outputs) buffers, in processing order where per agent."""
    n_rec = int(inp.rec_idx.size)
    errors = np.full((T + 1, N), np.nan) if inp.record_errors else np.zeros((0, 0))
    rec_row = np.full(N, -1, np.int64)
    if n_rec:
        if np.unique(inp.rec_idx).size != n_rec:
            raise DelaysyncError("compiled engine: recorded agents must be distinct")
        rec_row[pos[inp.rec_idx]] = np.arange(n_rec)
    n_max = max(g.agent.n for g in inp.groups)
    states = np.full((T + 1, n_rec, n_max), np.nan) if n_rec else np.zeros((0, 0, 0))
    outputs = np.empty((T + 1, n_rec, p)) if n_rec else np.zeros((0, 0, 0))
    return errors, rec_row, states, outputs


def run(inp: EngineInput, *, history_budget: int | None = None, threads: int | None = None,
        layout: str = "auto") -> EngineOutput:
    """The compiled, agent-major engine; same results as the numpy engine (to rounding).

    ``extra`` of the result: ``block`` (time-block length B), ``ring_bytes``, ``threads`` and
    ``schedule`` (``"subtrees"`` or ``"levels"``).
    """
    require_numba()
    tree, groups, progress = inp.tree, inp.groups, inp.progress
    N = tree.n_agents
    T = int(inp.steps)
    ref = _own(inp.reference, np.float64)
    nsig = ref.shape[1]
    p, q = _check_groups(inp, nsig)
    kern = get_kernel(groups, inp.hetero, nsig)
    nwmax = max(g.agent.n + g.controller.nc for g in groups)
    threads = n_threads() if threads is None else max(1, int(threads))
    D = _max_link_delay(tree)
    budget = DEFAULT_HISTORY_BUDGET if history_budget is None else int(history_budget)
    t_setup = time.perf_counter()  # scheduling and buffers are start-up, reported apart from the run
    sc = _pick_schedule(tree, threads, T, D, q, budget, layout)
    nchunk = max(4 * threads, int(sc.chunk_lo.size)) if sc.mode == "subtrees" else max(1, 4 * threads)
    # every per-agent array is laid out in processing order, so a block streams through memory
    gid = np.empty(N, np.int64)
    W = np.zeros((N, nwmax))
    for gi, (g, x0) in enumerate(zip(groups, inp.X0)):
        where = sc.pos[g.index]
        gid[where] = gi
        W[where, : g.agent.n] = x0
    B = T + 1 if sc.mode == "subtrees" else choose_block(T, D, sc.nrows, q, budget)
    L = D + B
    hist = np.empty((max(sc.nrows, 1), L, q))
    hist.fill(0.0)  # fault the pages in now: on a VM first touch costs ~1-3 s/GB, start-up rather than simulation
    order = sc.order
    cvec = _own(tree.coefficients[order], np.float64)
    kap = _own(tree.delay[order], np.int64)
    kaph = _own(tree.protocol_delay[order], np.int64)
    pd = _own(tree.path_delays[order], np.int64)
    yr_c = _own(inp.yr, np.float64)
    ef = np.full(N, np.nan)
    errors, rec_row, states, outputs = _recordings(inp, sc.pos, T, N, p)
    chunk_max = np.empty((nchunk, B))
    max_error = np.full(T + 1, np.nan)
    init_hist = inp.history == "initial"
    setup_seconds = time.perf_counter() - t_setup
    for t0 in range(0, T + 1, B):
        t1 = min(T + 1, t0 + B)
        chunk_max.fill(-1.0)
        kern.run_block(t0, t1, T, L, init_hist, sc.seg_lo, sc.seg_hi, sc.seg_par, sc.chunk_ptr, sc.chunk_lo,
                       sc.chunk_hi, sc.pair_ok, gid, W, hist, ref, yr_c,
                       cvec, kap, kaph, pd, sc.hpar, sc.hrow, chunk_max, ef, errors, rec_row, states, outputs)
        m = chunk_max[:, : t1 - t0].max(axis=0)
        max_error[t0:t1] = np.where(m >= 0.0, m, np.nan)
        if progress is not None and t1 <= T:
            progress(t1 - 1, T)
    if progress is not None:
        progress(T, T)
    return EngineOutput(ef[sc.pos], max_error, NAME, errors=errors[:, sc.pos] if inp.record_errors else None,
                        states=states if inp.rec_idx.size else None, outputs=outputs if inp.rec_idx.size else None,
                        setup_seconds=setup_seconds,
                        extra={"block": B, "ring_bytes": int(hist.nbytes), "threads": threads, "schedule": sc.mode})
