"""Lane kernels of the compiled engine: up to ``LANES`` agents of one model advance in lock-step (SIMD).

The scalar agent-major kernel (:mod:`.engine`) runs one or two agents at a time with their states in
registers: its ≈ 110 flops per agent-step run at the scalar FMA peak. Here a *batch* of up to
:data:`~.lanes_schedule.LANES` agents of the same model (an agent and its parent only over a delayed
link, κ, κ̂ ≥ 1, the parent at an earlier lane) runs the whole horizon together, four lanes to a
vector (:mod:`.vec4`): each step loads the lanes' states from a scratch row per quantity, computes
(y, ξ) and writes it to each lane's ring (one packed store per four components), gathers the
parents' delayed (y, ξ) and the reference delayed by κ_ir straight into vectors, and runs the update
as packed fused multiply-adds (``vfmadd…pd ymm``). The per-step largest error is kept per lane
(``cm``, squared); the square roots are taken once, on the maxima, the final and the recorded
errors.

Each lane computes exactly the expressions of the scalar kernel in the same order — the step of
:mod:`~delaysync.simulation.engines.step`, translated to vector operations by
:func:`_vector_text`: the same left-to-right sums of the same non-zero constants, each fused
multiply-add explicit (:mod:`.common`) — so the two kernels agree bit for bit (the square root
is monotone and correctly rounded: the root of the largest square is the largest root).

A ring holds an agent's (y, ξ) over the run, D slots of history first (slot r + D is step
k0 + r); the exosystem's y_r, read by the root with its delay κ_1r, has a region of its own after
the agents' rings. A run may continue an earlier one (:class:`~.base.EngineState`): it starts at
k0 = the state's step, with the D slots before k0 loaded from the state, and a run asked to keep
its state copies each parent's last D slots out when the parent has finished.

Where the time goes (Example 1, 10⁶ agents, T = 200, one core of this project's 2-core test
machine, 0.3): ≈ 2 ns per agent-step of packed arithmetic at the FMA ports' rate, the rest the
gathers, the ring and scratch traffic and LLVM's register spills; a batch's start (its agents'
parameters, scattered over N-sized arrays) is prefetched during the batch before.
"""

from __future__ import annotations

import ast
import time

import numpy as np

from ..kernel_cache import load_module
from ..step import Args, KernelBuilder, Step, names
from . import vec4
from .common import FASTMATH, FMA_IMPORT, OUTPUT_ARGS, max_link_delay, model_hash, numba, own, recordings
from .lanes_schedule import LANES, lane_schedule
from .memory import DEFAULT_HISTORY_BUDGET

__all__ = [
    "LANES",
    "MIN_FILL",
    "error_maxima",
    "exo_region",
    "get_kernel",
    "lane_reference",
    "lanes_source",
    "largest_errors",
    "run_lanes",
]

#: below this mean number of occupied lanes ``kernel="auto"`` keeps the scalar kernel (chains)
MIN_FILL = 3.0

#: one batch's argument table (flat rings: hist, ref, the saved histories), in call order
ADV_ARGS = Args(
    ("b", "int64"),
    ("T", "int64"),
    ("k0", "int64"),
    ("D", "int64"),
    ("R", "int64"),
    ("init_hist", "boolean"),
    ("cont", "boolean"),
    ("seq", "i1"),
    ("bat_ptr", "i1"),
    ("W", "f2"),
    ("hist", "f1"),
    ("ref", "f1"),
    ("cvec", "f1"),
    ("ybase", "i1"),
    ("xbase", "i1"),
    ("pd", "i1"),
    ("row", "i1"),
    ("srow", "i1"),
    ("sv_in", "f1"),
    ("sv_out", "f1"),
    ("crow", "int64"),
    ("cm", "f1"),
)
ADV_ARGS += OUTPUT_ARGS + Args(("S", "f1"), ("I", "i1"))  # the scratch rows of doubles and integers
#: the driver's: the top batches, the chunks' batch ranges and every batch's group, then the batches'
RUN_ARGS = (
    Args(("top_b0", "int64"), ("top_b1", "int64"), ("cb_lo", "i1"), ("cb_hi", "i1"), ("bat_g", "i1"))
    + ADV_ARGS.without("b", "crow", "S", "I")
    + Args(("lanes", "int64"))
)
#: the serial driver's (:mod:`.lane_blocks`: one time block of a run of batches, on one thread)
SERIAL_ARGS = Args(("b0", "int64"), ("b1", "int64"), ("bat_g", "i1")) + ADV_ARGS.without("b", "crow", "S", "I")
SERIAL_ARGS += Args(("lanes", "int64"))
#: rows of ``lanes`` integers: 0 agent, 1 own ring offset (−1: none), 2 path delay · nsig, 3/4 start of
#: the y/ξ read at relative step 0, 5 first step with an error (T + 1: never, padding), 6 record row,
#: 7 offset of the saved history (−1: none)
INT_ROWS = 8
#: bump when the generated code changes shape (12: inner kernels without signatures; 11: R, run_serial;
#: 10: explicit vectors)
_SOURCE_VERSION = 12
#: the names :func:`_vector_text` gives the operations of a scalar expression
_VECTOR_OPS = {ast.Add: "vadd", ast.Sub: "vsub", ast.Mult: "vmul"}


def _vector_text(expr: str) -> str:
    """A scalar expression of :class:`~..step.Step` as the same operations on vectors (:mod:`.vec4`).

    ``fma`` → ``vfma`` (with a coefficient ±1 the sum ``vadd``/``vsub``: the same single rounding, on
    the adders instead of the multipliers), ``a - b`` → ``vsub(a, b)`` (likewise ``+``, ``*``),
    ``-name`` → ``vneg(name)``;
    literals stay scalars (broadcast by the intrinsics). An expression without operands (a row of
    zeros: ``0.0``) becomes a vector literal, so that its lanes can be read like any other's.
    """

    class _ToVectors(ast.NodeTransformer):
        def visit_BinOp(self, node):
            self.generic_visit(node)
            return ast.Call(ast.Name(_VECTOR_OPS[type(node.op)]), [node.left, node.right], [])

        def visit_UnaryOp(self, node):
            self.generic_visit(node)
            if isinstance(node.op, ast.USub) and not isinstance(node.operand, ast.Constant):
                return ast.Call(ast.Name("vneg"), [node.operand], [])
            return node

        def visit_Call(self, node):
            self.generic_visit(node)
            if isinstance(node.func, ast.Name) and node.func.id == "fma":
                c, x, acc = node.args
                if isinstance(c, ast.Constant) and c.value == 1.0:  # 1·x + acc rounded once is acc + x
                    return ast.Call(ast.Name("vadd"), [acc, x], [])
                if isinstance(c, ast.UnaryOp) and isinstance(c.operand, ast.Constant) and c.operand.value == 1.0:
                    return ast.Call(ast.Name("vsub"), [acc, x], [])  # −1·x + acc is acc − x
                node.func = ast.Name("vfma")
            return node

    tree = ast.parse(expr, mode="eval")
    if not any(isinstance(n, ast.Name) for n in ast.walk(tree)):
        return f"({expr}, {expr}, {expr}, {expr})"
    return ast.unparse(_ToVectors().visit(tree))


def _layout(nw: int) -> tuple[dict, int]:
    """Row offsets (in rows) of the scratch quantities: state, squared error, first error step, c_i."""
    rows = [("w", nw), ("e", 1), ("act", 1), ("ca", 1)]
    off, at = {}, 0
    for nm, cnt in rows:
        off[nm] = at
        at += cnt
    return off, at


class _Gen:
    """One group's lane kernel: where each operand of the step lives (scratch rows), and its pieces."""

    def __init__(self, g, err_state: bool, nsig: int, lanes: int):
        if lanes % 4:
            raise ValueError(f"lanes must be a multiple of 4, got {lanes}")
        self.step = st = Step.of(g)
        self.n, self.p, self.nxi, self.nw, self.q = st.n, st.p, st.nxi, st.nw, st.q
        self.nsig, self.lanes, self.err_state = nsig, lanes, err_state
        self.off, self.rows = _layout(self.nw)
        self.b = KernelBuilder()

    def S(self, nm: str, r: int = 0) -> str:
        return f"S[{(self.off[nm] + r) * self.lanes} + l]"

    def Ss(self, nm: str, count: int) -> list[str]:
        return [self.S(nm, r) for r in range(count)]

    def at(self, nm: str, r: int = 0) -> str:
        """Where the vector of lanes v .. v + 3 of row r of ``nm`` starts in S."""
        return f"{(self.off[nm] + r) * self.lanes} + v"

    def I(self, row: int, lane: str = "l") -> str:  # noqa: E743 - the integer rows of the kernel's I
        return f"I[{row * self.lanes} + {lane}]"

    def prologue(self) -> None:
        """Each lane's agent, integer rows and parameters; the state; the saved history of a continued run."""
        b, L, q, S, I = self.b, self.lanes, self.q, self.S, self.I
        b(
            "p0 = bat_ptr[b]",
            "m = bat_ptr[b + 1] - p0",
            "rec_err = errors.shape[0] > 0",
            "any_rec = False",
            "rings = False  # some lane has children (the schedule batches leaves apart)",
        )
        with b.block(f"for l in range({L}):"):
            b(f"""a = seq[p0 + min(l, m - 1)]  # padding lanes repeat the last agent; their results are dropped
{I(0)} = a
{I(1)} = row[a] * R if (l < m and row[a] >= 0) else -1
{I(2)} = (T + 1 - min(pd[a], T + 1)) * {self.nsig}  # the reference's row k − κ_ir, padded by T + 1 rows
{I(3)} = ybase[a]
{I(4)} = xbase[a]
{I(5)} = pd[a] if l < m else T + 1
{S("act")} = float({I(5)})
{I(6)} = rec_row[a] if (l < m and rec_row.size > 0) else -1
{I(7)} = srow[a] * D * {q} if (l < m and row[a] >= 0 and srow.size > 0 and srow[a] >= 0) else -1
any_rec = any_rec or {I(6)} >= 0
rings = rings or {I(1)} >= 0
{S("ca")} = cvec[a]""")
            b(*(f"{v} = W[a, {i}]" for i, v in enumerate(self.Ss("w", self.nw))))
        with b.block("if b + 2 < bat_ptr.size:  # the next batch's parameters and states, read in while this one runs"):
            with b.block(f"for t in range(bat_ptr[b + 1], min(bat_ptr[b + 2], bat_ptr[b + 1] + {L})):"):
                b("a = seq[t]")
                b(*(f"prefetch({arr}, a)" for arr in ("row", "pd", "ybase", "xbase", "cvec", "ef")))
                b("prefetch(W, a * W.shape[1])", "prefetch(W, a * W.shape[1] + W.shape[1] - 1)")
        with b.block("if cont:  # the D slots before k0 from the state"):
            with b.block("for l in range(m):"):
                b(f"j = {I(1)}", f"s = {I(7)}")
                with b.block("if j >= 0 and s >= 0:"), b.block(f"for t in range(D * {q}):"):
                    b("hist[u8(j + t)] = sv_in[u8(s + t)]")

    def initial_history(self) -> None:
        """History 'initial': the slots before step 0 get step 0's (y, ξ), right after its ring write —
        before any lane reads it, so that a child in the same batch (a chain) reads it at k < κ."""
        b, q = self.b, self.q
        with b.block("if k == 0 and init_hist and not cont:"):
            with b.block("for t in range(D):"), b.block(f"for r in range({q}):"):
                b(f"hist[u8(j + t * {q} + r)] = hist[u8(j + D * {q} + r)]")

    def step_records(self) -> None:
        """Step k's recorded states and outputs; at T the state reached (a continuation starts from it)."""
        b, I = self.b, self.I
        with b.block("if any_rec:"), b.block("for l in range(m):"):
            b(f"j = {I(6)}")
            with b.block("if j >= 0:"):
                self.step.emit_record(b, "j", self.Ss("w", self.n), self.step.outputs(self.Ss("w", self.nw))[: self.p])
        with b.block("if k == T:"), b.block("for l in range(m):"):
            b(*(f"W[{I(0)}, {i}] = {v}" for i, v in enumerate(self.Ss("w", self.nw))))

    def vector_step(self) -> None:
        """Four lanes at a time: (y, ξ) into the rings, the squared error, ζ̄ and ζ̂, and W⁺.

        (y, ξ) = O W of step k is computed from the state (cheaper than keeping it) and written to
        each lane's ring at step k's slot; the parent's (y, ξ) κ and κ̂ steps ago and the reference
        delayed by κ_ir are loaded lane by lane straight into vectors; W⁺ = M W + N (ζ̄, ζ̂) with
        ζ̄ = c (y − y_parent), ζ̂ = c (ξ − ξ_parent) — the scalar kernel's expressions on vectors. The
        error is kept squared: the square root is monotone, so maxima are taken on squares and the
        root once (exactly the maximum of the roots).
        """
        b, st, p, q, L, I = self.b, self.step, self.p, self.q, self.lanes, self.I
        w, o, n = names("w", self.nw), names("o", q), names("n", self.nw)
        lanes4 = range(4)
        with b.block(f"for v in range(0, {L}, 4):"):
            b(*(f"{x} = vld(S, {self.at('w', i)})" for i, x in enumerate(w)))
            b(*(f"{x} = {_vector_text(e)}" for x, e in zip(o, st.outputs(w))))
            with b.block("if rings:"):
                for i in lanes4:
                    b(f"j = {I(1, f'v + {i}')}")
                    with b.block("if j >= 0:"):
                        b(*self._ring_write(o, i))
                        self.initial_history()
            b(f"ca = vld(S, {self.at('ca')})", f"act = vld(S, {self.at('act')})")
            for i in lanes4:
                b(
                    f"sy{i} = {I(3, f'v + {i}')} + rq",
                    f"sx{i} = {I(4, f'v + {i}')} + rq",
                    f"jr{i} = kr + {I(2, f'v + {i}')}",
                )
            sig = w[: self.nsig] if self.err_state else o[: self.nsig]
            for r, x in enumerate(sig):
                b(f"d = vsub({x}, ({', '.join(f'ref[u8(jr{i} + {r})]' for i in lanes4)}))")
                b("e = vfma(d, d, 0.0)" if r == 0 else "e = vfma(d, d, e)")
            b(f"vst(S, {self.at('e')}, e)", "em = vge_select(kf, act, e, -1.0)  # −1: no error yet, or a padding lane")
            b("vst(cm, cmk + v, vmax(em, vld(cm, cmk + v)))")
            zb, zh = names("z", p), names("h", self.nxi)
            received = self._received(b)
            for d, x, g in zip(zb + zh, o, received):
                b(f"{d} = {_vector_text(st.innovation(x, g, 'ca'))}")
            for d, e in zip(n, st.update(w, zb, zh)):
                b(f"{d} = {_vector_text(e)}")
            b(*(f"vst(S, {self.at('w', i)}, {x})" for i, x in enumerate(n)))

    def _ring_write(self, o, i: int) -> list[str]:
        """Lane i's (y, ξ) into its ring slot: four components at a time with one packed store (a
        store per component filled the store queue), the rest one by one."""
        q, full = self.q, self.q // 4 * 4
        out = [
            f"vst(hist, j + s0 + {c}, ({', '.join(f'{o[c + t]}[{i}]' for t in range(4))}))" for c in range(0, full, 4)
        ]
        return out + [f"hist[u8(j + s0 + {r})] = {o[r]}[{i}]" for r in range(full, q)]

    def _received(self, b) -> list[str]:
        """The parents' (y, ξ) as received, one vector per component: y κ steps ago (ring offset ``sy``),
        ξ κ̂ steps ago (``sx``). Where four components of a slot lie side by side, each lane loads
        them with one packed load (from the y read where they hold y, else from the ξ read) and the
        vectors are assembled from those lanes; the rest are loaded one by one."""
        p, q, full = self.p, self.q, self.q // 4 * 4
        for c in range(0, full, 4):
            srcs = sorted({"sy" if r < p else "sx" for r in range(c, c + 4)})
            for base in srcs:
                b(*(f"p{base}{i} = vld(hist, {base}{i} + {c})" for i in range(4)))
            for r in range(c, c + 4):
                base = "sy" if r < p else "sx"
                b(f"g{r} = ({', '.join(f'p{base}{i}[{r - c}]' for i in range(4))})")
        for r in range(full, q):
            base = "sy" if r < p else "sx"
            b(f"g{r} = ({', '.join(f'hist[u8({base}{i} + {r})]' for i in range(4))})")
        return [f"g{r}" for r in range(q)]

    def epilogue(self) -> None:
        """Final and recorded errors (square roots taken here); the tail maxima, squared."""
        S, I = self.S, self.I
        self.b(f"""if rec_err or k == T:
    for l in range(m):
        if k >= {I(5)}:
            if k == T:
                ef[{I(0)}] = np.sqrt({S("e")})
            if rec_err:
                errors[k, {I(0)}] = np.sqrt({S("e")})
if k >= tq:  # the largest squared error over k ≥ tq, per agent (the error floor by depth)
    for l in range(m):
        if k >= {I(5)} and {S("e")} > tm[{I(0)}]:
            tm[{I(0)}] = {S("e")}""")

    def saved_history(self) -> None:
        """After the run: steps T − D .. T − 1 of every parent, for a continuation from T."""
        I = self.I
        self.b(f"""if sv_out.size > 0:  # steps T − D .. T − 1 of every parent, for a continuation from T
    for l in range(m):
        j = {I(1)}
        s = {I(7)}
        if j >= 0 and s >= 0:
            for t in range(D * {self.q}):
                sv_out[u8(s + t)] = hist[u8(j + (T - k0) * {self.q} + t)]""")


def _scratch_rows(g, nsig: int) -> int:
    """Rows of ``lanes`` doubles that group g's kernel keeps in its scratch."""
    a, k = g.agent, g.controller
    return _layout(a.n + k.nc)[1]


def _group_source(gi: int, g, err_state: bool, nsig: int, lanes: int) -> str:
    """``sadv_{gi}``: batch ``b`` (agents of group gi) over steps k0..T.

    Scratch ``S`` holds one row of ``lanes`` doubles per quantity (state W, squared error, first
    error step, coefficient); each step reads and writes them four lanes at a time
    (:mod:`.vec4`), the parents' outputs and the reference gathered into registers.
    """
    gen = _Gen(g, err_state, nsig, lanes)
    b, q = gen.b, gen.q
    with b.kernel(f"sadv_{gi}", ADV_ARGS, inner=True, fastmath=FASTMATH):
        gen.prologue()
        with b.block("for k in range(k0, T + 1):"):
            b(
                "kf = float(k)",
                f"rq = (k - k0) * {q}",
                f"kr = k * {nsig}",
                f"s0 = (k - k0 + D) * {q}",
                f"cmk = (crow * (T + 1) + k) * {lanes}",
            )
            gen.step_records()
            gen.vector_step()
            gen.epilogue()
        gen.saved_history()
    return b.text()


def lanes_source(groups, hetero: bool, nsig: int, lanes: int = LANES) -> str:
    """The generated module: ``sadv_g`` per group, ``sdispatch`` and the parallel driver ``run_lanes``."""
    b = KernelBuilder(
        "# generated by delaysync.simulation.engines.compiled.lanes: do not edit",
        f"# vector intrinsics: {vec4.__name__} version {vec4.CODEGEN_VERSION} ({'vmaxpd' if vec4.MAXPD else 'select'})",
        "import numpy as np",
        "from numba import njit, prange",
        "from numpy import uint64 as u8",
        FMA_IMPORT,
        f"from {vec4.__name__} import prefetch, vadd, vfma, vge_select, vld, vmax, vmul, vneg, vst, vsub",
        "",
    )
    for gi, g in enumerate(groups):
        b(_group_source(gi, g, not hetero, nsig, lanes))
    b.dispatch("sdispatch", ADV_ARGS, [f"sadv_{gi}" for gi in range(len(groups))], ADV_ARGS.call())
    call = ADV_ARGS.call(b="bb", crow="cc")  # batch bb of chunk cc (0: the top, run serially first)
    rows = max(_scratch_rows(g, nsig) for g in groups)  # the scratch of the largest model
    with b.kernel("run_lanes", RUN_ARGS, parallel=True):
        b(f"""S = np.empty({rows} * lanes)
I = np.empty({INT_ROWS} * lanes, np.int64)
cc = np.int64(0)  # one type for the chunk row everywhere: the inner kernels compile once
for bb in range(top_b0, top_b1):
    sdispatch(bat_g[bb], {call})
for c in prange(cb_lo.size):
    S = np.empty({rows} * lanes)
    I = np.empty({INT_ROWS} * lanes, np.int64)
    cc = np.int64(c)  # prange's index is unsigned
    for bb in range(cb_lo[c], cb_hi[c]):
        sdispatch(bat_g[bb], {call})""")
    with b.kernel("run_serial", SERIAL_ARGS):  # batches b0 .. b1 − 1 in turn, on the calling thread
        b(f"""S = np.empty({rows} * lanes)
I = np.empty({INT_ROWS} * lanes, np.int64)
cc = np.int64(0)
for bb in range(b0, b1):
    sdispatch(bat_g[bb], {call})""")
    return b.text()


_KERNELS: dict = {}


def get_kernel(groups, hetero: bool, nsig: int, lanes: int = LANES):
    """The lane-kernel module for these models (generated and compiled/loaded once per process)."""
    version = f"{_SOURCE_VERSION} {vec4.CODEGEN_VERSION} {vec4.MAXPD} {numba.__version__}"
    fast = model_hash(f"lanes {version} {lanes} {bool(hetero)} {int(nsig)}", groups)
    mod = _KERNELS.get(fast)
    if mod is None:
        import hashlib

        src = lanes_source(groups, hetero, nsig, lanes)
        key = hashlib.sha1((src + numba.__version__).encode()).hexdigest()[:20]
        mod = _KERNELS[fast] = load_module(src, f"dss_{key}.py", f"_delaysync_lanes_kernel_{key}")
    return mod


def _read_bases(tree, row, R: int, D: int, q: int, T: int, k0: int, exo_at: int):
    """Where each agent's y and ξ reads of relative step 0 start in ``hist``, and the exosystem region's D0.

    A non-root agent reads its parent's ring κ (κ̂) slots before its own step; the root reads the
    exosystem's region, whose κ_1r is clipped at T + 1 (every read before step 0 then: a constant).
    """
    N = tree.n_agents
    kappa = np.minimum(np.asarray(tree.delay, np.int64), T + 1)
    kappa_hat = np.minimum(np.asarray(tree.protocol_delay, np.int64), T + 1)
    ybase, xbase = np.empty(N, np.int64), np.empty(N, np.int64)
    if N > 1:
        prow = row[tree.parent[1:]] * R
        ybase[1:] = prow + (D - kappa[1:]) * q
        xbase[1:] = prow + (D - kappa_hat[1:]) * q
    D0 = int(max(kappa[0], kappa_hat[0]))
    ybase[0] = exo_at + (D0 - kappa[0]) * q
    xbase[0] = exo_at + (D0 - kappa_hat[0]) * q
    return ybase, xbase, D0


def exo_region(yr, D0: int, T: int, k0: int, q: int, initial: bool) -> np.ndarray:
    """Steps k0 − D0 .. T of (y_r, ξ = 0); before step 0 y_r(0) (history 'initial') or 0."""
    steps = np.arange(k0 - D0, T + 1)
    ex = np.zeros((steps.size, q))
    p = yr.shape[1]
    ex[:, :p] = yr[np.maximum(steps, 0)]
    if not initial:
        ex[steps < 0, :p] = 0.0
    return ex.ravel()


def _state_rows(tree, row) -> tuple[np.ndarray, np.ndarray]:
    """The agents with children (internal order) and each agent's rank among them (−1: a leaf)."""
    parents = np.flatnonzero(row >= 0)
    srow = np.full(tree.n_agents, -1, np.int64)
    srow[parents] = np.arange(parents.size)
    return parents, srow


def lane_reference(ref: np.ndarray, T: int) -> np.ndarray:
    """The kernels' ``ref``: T + 1 rows of zeros, then the reference (row k − κ_ir + T + 1 for step k).

    The rows in front are what an agent reads before its first error step (k < κ_ir, errors not
    counted): the read needs no clamp.
    """
    ref = np.asarray(ref, np.float64)
    return np.concatenate([np.zeros((T + 1, ref.shape[1])), ref]).ravel()


def error_maxima(sch: dict, T: int, lanes: int = LANES) -> np.ndarray:
    """The kernels' ``cm``: per chunk (the top's included), step and lane the largest squared error (−1: none)."""
    return np.full(max(sch["cb_lo"].size, 1) * (T + 1) * lanes, -1.0)


def _roots(x: np.ndarray) -> np.ndarray:
    """√x where x ≥ 0 (the squared errors), −1 kept (no error)."""
    return np.where(x >= 0.0, np.sqrt(np.maximum(x, 0.0)), -1.0)


def largest_errors(cm: np.ndarray, T: int, lanes: int = LANES) -> np.ndarray:
    """Per step the largest error of the run from the kernels' ``cm`` (−1: no agent had one).

    The root of the largest square is the largest root (√ is monotone and correctly rounded), so
    this is the scalar kernel's maximum bit for bit.
    """
    return _roots(cm.reshape(-1, T + 1, lanes).max(axis=(0, 2)))


def run_lanes(
    inp,
    W,
    k0: int,
    sv_in,
    keep: bool,
    *,
    threads: int,
    lanes: int = LANES,
    history_budget: int | None = None,
    min_fill: float = 0.0,
):
    """The lane kernels on ``inp`` from step ``k0`` with agent states ``W`` (internal order, updated to x(T)).

    ``sv_in`` is a continued run's saved history (parents in internal order, D slots each), else
    None. Returns None (the caller takes the scalar kernel) when the rings would exceed
    ``history_budget`` or the batches would be mostly padding (mean fill below ``min_fill``);
    else a dict of the run's arrays: ``errors_final``, ``max_error`` (steps k0..T meaningful),
    ``errors``, ``states``, ``outputs``, ``ring_bytes``, ``lane_fill``, ``setup_seconds`` and, with
    ``keep``, ``parents``/``history`` (steps T − D .. T − 1 of every agent with children).
    """
    tree, groups = inp.tree, inp.groups
    N, T = tree.n_agents, int(inp.steps)
    ref = own(inp.reference, np.float64)
    nsig, p = ref.shape[1], groups[0].agent.p
    q = p + groups[0].controller.n_shared
    kern = get_kernel(groups, inp.hetero, nsig, lanes)
    D = max_link_delay(tree)
    budget = DEFAULT_HISTORY_BUDGET if history_budget is None else int(history_budget)
    t_setup = time.perf_counter()
    gid = np.empty(N, np.int64)
    for gi, g in enumerate(groups):
        gid[g.index] = gi
    sch = lane_schedule(tree, gid, threads, lanes)
    R = (D + T - k0 + 1) * q
    if 8 * R * sch["n_rows"] > budget or sch["fill"] < min_fill:
        return None  # rings too large (time blocks), or mostly empty lanes (chains): the scalar kernel
    row = sch["row"]
    exo_at = sch["n_rows"] * R
    ybase, xbase, D0 = _read_bases(tree, row, R, D, q, T, k0, exo_at)
    init_hist = inp.history == "initial"
    hist = np.concatenate([np.zeros(exo_at), exo_region(own(inp.yr, np.float64), D0, T, k0, q, init_hist)])
    # the rows of the saved history and of the recordings: empty when there are none (not read per agent)
    cont = sv_in is not None
    parents, srow = _state_rows(tree, row) if keep or cont else (np.zeros(0, np.int64), np.zeros(0, np.int64))
    sv_out = np.zeros(parents.size * D * q if keep else 0)
    sv_in = own(sv_in, np.float64).ravel() if cont else np.zeros(0)
    errors, rec_row, states, outputs = recordings(inp, np.arange(N), T, N, p, all_rows=False)
    cm = error_maxima(sch, T, lanes)
    tq = T + 1 if inp.tail_from is None else int(inp.tail_from)
    tm = np.full(N, -1.0)  # −1: no error in the window (yet)
    ef = np.full(N, np.nan)
    top_b0, top_b1 = sch["top_batches"]
    # every kernel argument by its name (:data:`RUN_ARGS`)
    values = dict(top_b0=top_b0, top_b1=top_b1, cb_lo=sch["cb_lo"], cb_hi=sch["cb_hi"], bat_g=sch["bat_g"], T=T)
    values.update(k0=k0, D=D, R=R, init_hist=init_hist, cont=cont, seq=sch["seq"], bat_ptr=sch["bat_ptr"])
    values.update(W=W, hist=hist)
    values.update(ref=lane_reference(ref, T), cvec=own(tree.coefficients, np.float64), ybase=ybase, xbase=xbase)
    values.update(pd=own(tree.path_delays, np.int64), row=row, srow=srow, sv_in=sv_in, sv_out=sv_out, cm=cm, ef=ef)
    values.update(errors=errors, rec_row=rec_row, states=states, outputs=outputs, tq=tq, tm=tm, lanes=lanes)
    setup_seconds = time.perf_counter() - t_setup
    kern.run_lanes(*RUN_ARGS.bind(values))
    out = {
        "errors_final": ef,
        "max_error_raw": largest_errors(cm, T, lanes),
        "errors": errors,
        "states": states,
        "outputs": outputs,
        "ring_bytes": int(hist.nbytes),
        "lane_fill": sch["fill"],
        "setup_seconds": setup_seconds,
        "tail_max": _roots(tm),
    }
    if keep:
        out.update(parents=parents, history=sv_out.reshape(parents.size, D, q))
    return out
