"""Helpers for compiled code that calls, or is called, by C address (perception imports no other library,
tests/unit/sim/test_layering.py, so these are its own copies of controller.native's).

numba's cache keys on a function's own file only: a kernel in another file (sim/inflight/scan_hook.py) calls
this package's in-flight scan and map update through `cfunc` addresses, which are always the current code.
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
def call_void(typingctx, address, args):
    """Call the C function at `address` (void return) with the tuple `args` (ints, floats)."""
    def codegen(context, builder, signature, llargs):
        values = [builder.extract_value(llargs[1], i) for i in range(len(signature.args[1]))]
        fnty = ir.FunctionType(ir.VoidType(), [value.type for value in values])
        builder.call(builder.inttoptr(llargs[0], fnty.as_pointer()), values)
        return context.get_dummy_value()
    return types.void(address, args), codegen
