"""Four doubles as one value: the explicit packed arithmetic of the lane kernels (:mod:`.lanes`).

A *vector* is a numba ``UniTuple(float64, 4)``; each function here is a numba intrinsic that
turns its operands into an LLVM ``<4 x double>``, applies one IEEE operation to all four lanes and
hands the tuple back. LLVM folds the tuple ↔ vector conversions between two intrinsics away, so a
chain of them is a chain of packed instructions (``vfmadd…pd ymm``), the gathered operands are
built straight in registers (``vmovsd``/``vmovhpd``/``vinsertf128``) and nothing passes through
memory. A scalar operand (a matrix entry, the step as a float) is broadcast to the four lanes.

Why not leave it to LLVM's loop vectoriser, as the lane kernels did until 0.3: a loop over the
lanes vectorises only when every operand is contiguous, so each step's gathered operands (the
parents' delayed outputs, the reference delayed by κ_ir) had to be copied into scratch rows first
— a scalar store and load per operand and lane, most of the kernel's instructions. With the
operations written out, the loads feed the arithmetic directly.

Every operation is the one the scalar kernel performs (``fma`` is ``llvm.fma``: one rounding;
``vadd``/``vsub``/``vmul``/``vneg`` one rounding each; the selections exact), applied lane by lane, so
a lane's numbers are the scalar kernel's bit for bit.
"""

from __future__ import annotations

from .common import numba

#: part of every generated kernel's text that uses these intrinsics: numba's cache knows a kernel by its
#: file, not by the intrinsics it calls, so a change of their code generation must change the text
CODEGEN_VERSION = 1

__all__ = [
    "CODEGEN_VERSION",
    "MAXPD",
    "V4",
    "vadd",
    "vfma",
    "vge_select",
    "vld",
    "vmax",
    "vmul",
    "vneg",
    "vst",
    "vsub",
]

if numba is not None:
    import platform

    from llvmlite import binding as _binding
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    #: the numba type of a vector
    V4 = types.UniTuple(types.float64, 4)
    _VT = ir.VectorType(ir.DoubleType(), 4)
    _I32 = ir.IntType(32)

    def _is_vector(t) -> bool:
        return isinstance(t, types.UniTuple) and t.count == 4 and t.dtype == types.float64

    def _operand(t) -> bool:
        return _is_vector(t) or isinstance(t, (types.Float, types.Integer))

    def _to_llvm(context, builder, val, ty):
        """The ``<4 x double>`` of a vector, or of a scalar broadcast to the four lanes."""
        if _is_vector(ty):
            v = ir.Constant(_VT, ir.Undefined)
            for i in range(4):
                v = builder.insert_element(v, builder.extract_value(val, i), _I32(i))
            return v
        x = context.cast(builder, val, ty, types.float64)
        v = builder.insert_element(ir.Constant(_VT, ir.Undefined), x, _I32(0))
        return builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(_I32, 4), [0, 0, 0, 0]))

    def _from_llvm(context, builder, vec):
        t = ir.Constant(context.get_value_type(V4), ir.Undefined)
        for i in range(4):
            t = builder.insert_value(t, builder.extract_element(vec, _I32(i)), i)
        return t

    def _function(module, name: str, fnty):
        try:
            return module.get_global(name)
        except KeyError:
            return ir.Function(module, fnty, name=name)

    def _binary(op: str, doc: str):
        @intrinsic
        def f(typingctx, a, b):
            if not (_operand(a) and _operand(b)):
                return None

            def codegen(context, builder, sig, args):
                x, y = (_to_llvm(context, builder, v, t) for v, t in zip(args, sig.args))
                return _from_llvm(context, builder, getattr(builder, op)(x, y))

            return V4(a, b), codegen

        f.__doc__ = doc
        return f

    vadd = _binary("fadd", "a + b, lane by lane.")
    vsub = _binary("fsub", "a − b, lane by lane.")
    vmul = _binary("fmul", "a · b, lane by lane.")

    @intrinsic
    def vfma(typingctx, a, b, c):
        """a · b + c rounded once, lane by lane (``llvm.fma.v4f64``)."""
        if not all(_operand(t) for t in (a, b, c)):
            return None

        def codegen(context, builder, sig, args):
            xs = [_to_llvm(context, builder, v, t) for v, t in zip(args, sig.args)]
            f = _function(builder.module, "llvm.fma.v4f64", ir.FunctionType(_VT, [_VT] * 3))
            return _from_llvm(context, builder, builder.call(f, xs))

        return V4(a, b, c), codegen

    #: x86 with AVX: the running maxima use ``vmaxpd`` itself (see :func:`vmax`)
    def _has_avx() -> bool:
        try:
            return "+avx" in _binding.get_host_cpu_features().flatten()
        except RuntimeError:  # llvmlite cannot read this host's features: the portable select
            return False

    MAXPD = platform.machine().lower() in ("x86_64", "amd64") and _has_avx()

    @intrinsic
    def vmax(typingctx, a, b):
        """``a if a > b else b``, lane by lane (b where either is NaN): the scalar kernel's running maximum.

        On x86 this is exactly ``vmaxpd``, called as the target's intrinsic: written as a compare and
        select, LLVM turns the load–maximum–store of one address (``cm`` below) into a masked store
        (``vmaskmovpd``), which costs more than the rest of a lane step.
        """
        if not (_operand(a) and _operand(b)):
            return None

        def codegen(context, builder, sig, args):
            x, y = (_to_llvm(context, builder, v, t) for v, t in zip(args, sig.args))
            if MAXPD:
                f = _function(builder.module, "llvm.x86.avx.max.pd.256", ir.FunctionType(_VT, [_VT] * 2))
                return _from_llvm(context, builder, builder.call(f, [x, y]))
            return _from_llvm(context, builder, builder.select(builder.fcmp_ordered(">", x, y), x, y))

        return V4(a, b), codegen

    @intrinsic
    def vneg(typingctx, a):
        """−a, lane by lane (exact)."""
        if not _operand(a):
            return None

        def codegen(context, builder, sig, args):
            return _from_llvm(context, builder, builder.fneg(_to_llvm(context, builder, args[0], sig.args[0])))

        return V4(a), codegen

    def _select(cmp: str, doc: str):
        @intrinsic
        def f(typingctx, a, b, c, d):
            if not all(_operand(t) for t in (a, b, c, d)):
                return None

            def codegen(context, builder, sig, args):
                x = [_to_llvm(context, builder, v, t) for v, t in zip(args, sig.args)]
                return _from_llvm(context, builder, builder.select(builder.fcmp_ordered(cmp, x[0], x[1]), x[2], x[3]))

            return V4(a, b, c, d), codegen

        f.__doc__ = doc
        return f

    vge_select = _select(">=", "c where a ≥ b else d, lane by lane (false where either is NaN).")

    def _contiguous_1d(t) -> bool:
        return isinstance(t, types.Array) and t.ndim == 1 and t.layout == "C" and t.dtype == types.float64

    def _address(context, builder, aryty, ary, idx):
        a = context.make_array(aryty)(context, builder, ary)
        return builder.bitcast(builder.gep(a.data, [idx]), _VT.as_pointer())

    @intrinsic
    def vld(typingctx, arr, i):
        """``arr[i : i + 4]`` as a vector (a contiguous float64 array; no bounds check)."""
        if not (_contiguous_1d(arr) and isinstance(i, types.Integer)):
            return None

        def codegen(context, builder, sig, args):
            return _from_llvm(context, builder, builder.load(_address(context, builder, sig.args[0], *args), align=8))

        return V4(arr, i), codegen

    @intrinsic
    def vst(typingctx, arr, i, v):
        """``arr[i : i + 4] = v`` (a contiguous float64 array; no bounds check)."""
        if not (_contiguous_1d(arr) and isinstance(i, types.Integer) and _operand(v)):
            return None

        def codegen(context, builder, sig, args):
            ptr = _address(context, builder, sig.args[0], args[0], args[1])
            builder.store(_to_llvm(context, builder, args[2], sig.args[2]), ptr, align=8)
            return context.get_dummy_value()

        return types.none(arr, i, v), codegen

    @intrinsic
    def prefetch(typingctx, arr, i):
        """Ask for the cache line of ``arr.flat[i]`` (a contiguous array; a hint: never faults, returns nothing).

        A batch of the lane kernels reads its agents' parameters and states scattered over arrays of
        N entries — in a large tree a memory access each — and then runs for microseconds; it
        announces the next batch's, which arrive while it runs.
        """
        if not (isinstance(arr, types.Array) and arr.layout == "C" and isinstance(i, types.Integer)):
            return None

        def codegen(context, builder, sig, args):
            a = context.make_array(sig.args[0])(context, builder, args[0])
            ptr = builder.bitcast(builder.gep(a.data, [args[1]]), ir.IntType(8).as_pointer())
            i32 = ir.IntType(32)
            fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(8).as_pointer(), i32, i32, i32])
            builder.call(_function(builder.module, "llvm.prefetch.p0i8", fnty), [ptr, i32(0), i32(3), i32(1)])
            return context.get_dummy_value()

        return types.none(arr, i), codegen

else:  # pragma: no cover - without numba no kernel is generated
    V4 = vadd = vfma = vge_select = vld = vmax = vmul = vneg = vst = vsub = None
    MAXPD = False
    prefetch = None
