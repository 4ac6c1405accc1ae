"""Helpers for compiled code that calls, or is called, by C address across files.

numba's cache keys on a function's own file only, so a kernel elsewhere that
inlined these control laws would keep stale copies after an edit here; a
`cfunc` called by address is always the current code.
"""
from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def voidptr(typingctx, address):
    """An integer address as a pointer, for `numba.carray`."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)
    return types.voidptr(types.intp), codegen


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c rounded once (what BLAS dot kernels and CPython's `math.hypot` compute)."""
    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        return builder.call(builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d])), args)
    return types.float64(types.float64, types.float64, types.float64), codegen


@intrinsic
def call_void(typingctx, address, args):
    """Call the C function at `address` (void return) with the tuple `args` (ints, floats)."""
    def codegen(context, builder, signature, llargs):
        values = [builder.extract_value(llargs[1], i) for i in range(len(signature.args[1]))]
        fnty = ir.FunctionType(ir.VoidType(), [value.type for value in values])
        builder.call(builder.inttoptr(llargs[0], fnty.as_pointer()), values)
        return context.get_dummy_value()
    return types.void(address, args), codegen


@intrinsic
def call_double(typingctx, address, args):
    """Call the C function at `address` returning a double with the tuple `args` (ints, floats)."""
    def codegen(context, builder, signature, llargs):
        values = [builder.extract_value(llargs[1], i) for i in range(len(signature.args[1]))]
        fnty = ir.FunctionType(ir.DoubleType(), [value.type for value in values])
        return builder.call(builder.inttoptr(llargs[0], fnty.as_pointer()), values)
    return types.float64(address, args), codegen
