"""Helpers for compiled entry points that a compiled caller in another file reaches by C address.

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
