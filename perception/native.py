"""An address as a pointer for compiled code called by C address (perception imports no other library,
tests/unit/sim/test_layering.py, so this is its own copy of controller.native's helper).

numba's cache keys on a function's own file only: a kernel in another file (sim/mission/scan_hook.py) calls
this package's in-flight scan and map update through `cfunc` addresses, which are always the current code.
"""
from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def voidptr(typingctx, address):
    """An integer address as a pointer, for `numba.carray`."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)
    return types.voidptr(types.intp), codegen
