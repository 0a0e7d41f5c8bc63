"""What every compiled kernel family shares: numba (or why not), the explicit fused multiply-add, the
argument tables of the scalar layout (:mod:`.engine`, :mod:`.links`) with the arrays that
fill them by name, and the block driver they both generate.

numba is a core dependency; where it cannot be imported (or ``DELAYSYNC_DISABLE_NUMBA=1``) a
one-line notice goes to stderr once per process and ``engine="auto"`` runs the time-major numpy
engine, which gives the same numbers to rounding.

Arithmetic is IEEE double without reassociation or automatic contraction (:data:`FASTMATH` off),
every fused multiply-add written out as :func:`fma` in the generated text: which products LLVM
would contract on its own depends on the shape of the machine code (scalar or packed, how the code
is split into blocks), so the scalar kernels (:mod:`.engine`), the lane kernels
(:mod:`.lanes`) and the pipelined chains would differ in the last bit. Written out, every
kernel does the same operations in the same order and they agree bit for bit.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from ....errors import DelaysyncError, InternalError
from ..step import Args

__all__ = [
    "AGENT_ARGS",
    "BLOCK_ARGS",
    "FASTMATH",
    "FMA_IMPORT",
    "KERNELS",
    "NUMBA_ERROR",
    "OUTPUT_ARGS",
    "PAIR_ARGS",
    "SEGMENT_ARGS",
    "agent_arrays",
    "check_groups",
    "emit_block_driver",
    "fma",
    "kernel_choice",
    "max_link_delay",
    "model_hash",
    "numba",
    "own",
    "recordings",
    "segment_arrays",
]


class _Disabled(ImportError):
    """numba switched off on purpose (``DELAYSYNC_DISABLE_NUMBA``)."""


try:  # pragma: no cover - depends on the environment
    if os.environ.get("DELAYSYNC_DISABLE_NUMBA", "").strip() not in ("", "0"):
        raise _Disabled("is disabled by DELAYSYNC_DISABLE_NUMBA")
    import numba

    NUMBA_ERROR = None
except Exception as exc:  # pragma: no cover - depends on the environment
    numba = None
    NUMBA_ERROR = exc
    # numba is a core dependency: say once per process that runs fall back to the numpy engine
    _why = str(exc) if isinstance(exc, _Disabled) else f"cannot be imported: {type(exc).__name__}: {exc}"
    print(f"delaysync: numba {_why}; using the numpy engine (10-20x slower)", file=sys.stderr)

#: numba fastmath flags of every kernel: none (each fused multiply-add is an explicit :func:`fma`)
FASTMATH = False

if numba is not None:
    from llvmlite import ir as _llir
    from numba.extending import intrinsic as _intrinsic

    @_intrinsic
    def fma(typingctx, a, b, c):
        """a · b + c rounded once (llvm.fma: one vfmadd instruction, packed when the loop is vectorised)."""
        sig = numba.types.float64(numba.types.float64, numba.types.float64, numba.types.float64)

        def codegen(context, builder, signature, args):
            args = [context.cast(builder, v, t, numba.types.float64) for v, t in zip(args, signature.args)]
            d = _llir.DoubleType()
            f = builder.module.declare_intrinsic("llvm.fma", [d], _llir.FunctionType(d, [d, d, d]))
            return builder.call(f, args)

        return sig, codegen

else:  # pragma: no cover - without numba no kernel is generated

    def fma(a, b, c):
        """a · b + c (numba's intrinsic stands here when numba is there)."""
        return a * b + c


#: how generated kernel modules import :func:`fma` (follows this module if it moves)
FMA_IMPORT = f"from {__name__} import fma"

#: the kernels the compiled engine may use: "auto" (lanes of agents in lock-step wherever the whole
#: horizon's rings fit, the scalar kernel's time blocks otherwise, chains pipelined), "simd" (the
#: same, lanes even when sparsely filled) or "scalar" (the one- and two-agent kernels only, serial
#: chains; benchmarks compare the two in one process)
KERNELS = ("auto", "simd", "scalar")


def kernel_choice() -> str:
    """The kernel family from ``$DELAYSYNC_KERNEL`` (default "auto"), read at every run."""
    k = os.environ.get("DELAYSYNC_KERNEL", "auto").strip().lower() or "auto"
    if k not in KERNELS:
        raise DelaysyncError(f"DELAYSYNC_KERNEL must be one of {', '.join(KERNELS)}; got {k!r}")
    return k


# The argument tables the scalar-layout kernels (:mod:`.engine`, :mod:`.links`) share,
# in call order: every per-agent array is in processing order, the rings are (row, slot, component).
#: a time block [t0, t1) of a run to T; rings of L slots; "initial" history
BLOCK_ARGS = Args(("t0", "int64"), ("t1", "int64"), ("T", "int64"), ("L", "int64"), ("init_hist", "boolean"))
#: states, rings, reference, y_r, per-agent c, κ, κ̂, κ_ir, parent's and own ring rows; per-chunk maxima
AGENT_ARGS = Args(
    ("W", "f2"),
    ("hist", "f3"),
    ("ref", "f2"),
    ("yr", "f2"),
    ("cvec", "f1"),
    ("kappa", "i1"),
    ("kappa_hat", "i1"),
    ("pd", "i1"),
    ("hpar", "i1"),
    ("hrow", "i1"),
    ("cm", "f2"),
)
#: final errors, recorded errors, record rows, recorded states and outputs; per agent, the largest
#: error over k ≥ tq goes to tm (the error floor by depth)
OUTPUT_ARGS = Args(
    ("ef", "f1"),
    ("errors", "f2"),
    ("rec_row", "i1"),
    ("states", "f3"),
    ("outputs", "f3"),
    ("tq", "int64"),
    ("tm", "f1"),
)
#: the schedule's segments (levels or the subtree top, serial or split into parallel chunks)
SEGMENT_ARGS = Args(
    ("seg_lo", "i1"),
    ("seg_hi", "i1"),
    ("seg_par", "b1"),
    ("chunk_ptr", "i1"),
    ("chunk_lo", "i1"),
    ("chunk_hi", "i1"),
)
#: which agents may run as a pair, and every agent's group
PAIR_ARGS = Args(("pair_ok", "b1"), ("gid", "i1"))


def emit_block_driver(b, args: Args, range_args: Args) -> None:
    """``run_block(args)``: the schedule's segments in order, each through ``run_range`` (its
    ``range_args`` but the agent range and chunk row), a parallel segment's chunks over threads."""
    rest = range_args.without("a0", "a1", "crow").call()
    with b.kernel("run_block", args, parallel=True):
        with b.block("for s in range(seg_lo.size):"):
            with b.block("if seg_par[s]:"):
                b("c0 = chunk_ptr[s]")
                with b.block("for c in prange(chunk_ptr[s + 1] - c0):"):
                    b(f"run_range(chunk_lo[c0 + c], chunk_hi[c0 + c], c, {rest})")
            with b.block("else:"):
                b(f"run_range(seg_lo[s], seg_hi[s], 0, {rest})")


def agent_arrays(tree, sc) -> dict:
    """The per-agent arrays of :data:`AGENT_ARGS` in processing order (``sc``: the Schedule), by name."""
    o = sc.order
    return {
        "cvec": own(tree.coefficients[o], np.float64),
        "kappa": own(tree.delay[o], np.int64),
        "kappa_hat": own(tree.protocol_delay[o], np.int64),
        "pd": own(tree.path_delays[o], np.int64),
        "hpar": sc.hpar,
        "hrow": sc.hrow,
    }


def segment_arrays(sc) -> dict:
    """The schedule's :data:`SEGMENT_ARGS` and its ``pair_ok``, by name."""
    names = ("seg_lo", "seg_hi", "seg_par", "chunk_ptr", "chunk_lo", "chunk_hi", "pair_ok")
    return {nm: getattr(sc, nm) for nm in names}


def check_groups(inp, nsig: int) -> tuple[int, int]:
    """(p, q): the output and ring sizes every group shares (the kernels' rings hold q = p + n_ξ values)."""
    groups = inp.groups
    if not inp.hetero and any(g.agent.n != nsig for g in groups):
        raise InternalError("compiled engine: state errors need every agent's state to match the exosystem's")
    p = groups[0].agent.p
    q = p + groups[0].controller.n_shared
    if any(g.agent.p != p or g.controller.n_shared != q - p for g in groups):
        raise InternalError("compiled engine: all groups must share the output and shared-variable sizes")
    return p, q


def own(x, dtype) -> np.ndarray:
    """A writable, C-contiguous copy-if-needed (numba's eager signatures take no read-only arrays)."""
    x = np.ascontiguousarray(x, dtype=dtype)
    return x if x.flags.writeable else x.copy()


def max_link_delay(tree) -> int:
    """Longest delay kept in a ring: the root reads y_r(k − κ_1r) from the trajectory (no ring of κ_1r)."""
    return max(int(tree.delay[1:].max(initial=0)), int(tree.protocol_delay[1:].max(initial=0)))


def recordings(inp, pos, T: int, N: int, p: int, all_rows: bool = True):
    """(errors, rec_row, states, outputs) buffers of a run, in processing order ``pos`` where per agent.

    ``all_rows=False``: ``rec_row`` is empty when no agent is recorded (the lane kernels then read none).
    """
    n_rec = int(inp.rec_idx.size)
    errors = np.full((T + 1, N), np.nan) if inp.record_errors else np.zeros((0, 0))
    rec_row = np.full(N, -1, np.int64) if n_rec or all_rows else np.zeros(0, np.int64)
    if n_rec:
        if np.unique(inp.rec_idx).size != n_rec:
            raise InternalError("compiled engine: recorded agents must be distinct")
        rec_row[pos[inp.rec_idx]] = np.arange(n_rec)
    n_max = max(g.agent.n for g in inp.groups)
    states = np.full((T + 1, n_rec, n_max), np.nan) if n_rec else np.zeros((0, 0, 0))
    outputs = np.empty((T + 1, n_rec, p)) if n_rec else np.zeros((0, 0, 0))
    return errors, rec_row, states, outputs


def model_hash(prefix: str, groups) -> str:
    """A key for the generated code of these models (their matrices, byte for byte)."""
    import hashlib

    h = hashlib.sha1(prefix.encode())
    for g in groups:
        a, k = g.agent, g.controller
        for m in (a.A, a.B, a.C, a.Cm, k.Ac, k.B1, k.B2, k.Bz, k.Fc, k.Hc):
            m = np.ascontiguousarray(m, dtype=np.float64)
            h.update(repr(m.shape).encode())
            h.update(m.tobytes())
    return h.hexdigest()
