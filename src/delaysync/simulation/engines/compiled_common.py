"""What every compiled kernel family shares: numba (or why not), the explicit fused multiply-add, code pieces.

numba is a core dependency; where it cannot be imported (or ``DELAYSYNC_DISABLE_NUMBA=1``) a
one-line notice goes to stderr once per process and ``engine="auto"`` runs the time-major numpy
engine, which gives the same numbers to rounding.

Arithmetic is IEEE double without reassociation or automatic contraction (:data:`FASTMATH` off),
every fused multiply-add written out as :func:`fma` in the generated text: which products LLVM
would contract on its own depends on the shape of the machine code (scalar or packed, how the code
is split into blocks), so the scalar kernels (:mod:`.compiled`), the lane kernels
(:mod:`.compiled_lanes`) and the pipelined chains would differ in the last bit. Written out, every
kernel does the same operations in the same order and they agree bit for bit.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from ...errors import DelaysyncError, InternalError

__all__ = ["FASTMATH", "FMA_IMPORT", "KERNELS", "fma", "kernel_choice", "numba", "NUMBA_ERROR"]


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


def lin(row, names) -> str:
    """Left-to-right sum of the non-zero terms coefficient · name, with exact float literals.

    The first term is a product (or ±name); every later one is folded in by an explicit
    ``fma(coefficient, name, sum)`` (coefficient ±1 included: exact product, one rounding), so the
    rounding of each step is fixed by this text, not by the compiler.
    """
    acc = None
    for v, nm in zip(row, names):
        v = float(v)
        if v == 0.0:
            continue
        if acc is None:
            acc = nm if v == 1.0 else (f"-{nm}" if v == -1.0 else f"{v!r} * {nm}")
        else:
            acc = f"fma({v!r}, {nm}, {acc})"
    return acc if acc is not None else "0.0"


def own(x, dtype) -> np.ndarray:
    """A writable, C-contiguous copy-if-needed (numba's eager signatures take no read-only arrays)."""
    x = np.ascontiguousarray(x, dtype=dtype)
    return x if x.flags.writeable else x.copy()


def max_link_delay(tree) -> int:
    """Longest delay kept in a ring: the root reads y_r(k − κ_1r) from the trajectory (no ring of κ_1r)."""
    return max(int(tree.delay[1:].max(initial=0)), int(tree.protocol_delay[1:].max(initial=0)))


def recordings(inp, pos, T: int, N: int, p: int):
    """(errors, rec_row, states, outputs) buffers of a run, in processing order ``pos`` where per agent."""
    n_rec = int(inp.rec_idx.size)
    errors = np.full((T + 1, N), np.nan) if inp.record_errors else np.zeros((0, 0))
    rec_row = np.full(N, -1, np.int64)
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
        for m in (g.agent.A, g.agent.B, g.agent.C, g.agent.Cm, g.controller.Ac, g.controller.B1, g.controller.B2,
                  g.controller.Bz, g.controller.Fc, g.controller.Hc):  # fmt: skip
            m = np.ascontiguousarray(m, dtype=np.float64)
            h.update(repr(m.shape).encode())
            h.update(m.tobytes())
    return h.hexdigest()
