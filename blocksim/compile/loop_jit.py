"""The pieces of :mod:`blocksim.compile.loop_kernels` jitted by numba, once per process.

Imported by the generated numba modules and :mod:`.loop_generic` only (so numba
is imported only where it is used). Each function is compiled on its first call and cached on disk
with numba's cache (beside this package, or in numba's user-wide cache where
the package is read-only): a plan's compile finds them compiled. Each is
compiled with the jitted others as its globals, so they may call one another.
"""

from __future__ import annotations

import types as _types

from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from . import loop_kernels as _k

__all__ = list(_k.__all__) + ["frame_pointer", "call_f"]


@intrinsic
def frame_pointer(typingctx, address):
    """The integer ``address`` of an array's data as a pointer (``numba.carray`` views it):
    how the generated ``_f`` reads the arrays of its frame (codegen's ``_frame``)."""
    sig = types.voidptr(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.voidptr))
    return sig, codegen


@intrinsic
def call_f(typingctx, address, t, xa, da, fa):
    """``_f(t, xa, da, fa)`` of the plan's module called at its integer ``address``
    (a ``cfunc`` of ``codegen._F_SIG``): how ``loop_generic.rhs_at`` calls it from
    code compiled once, where a ``cfunc`` passed from Python would be typed at
    every call."""
    if not all(isinstance(a, types.Integer) and a.bitwidth == 64
               for a in (address, xa, da, fa)) \
            or not isinstance(t, types.Float):
        return None
    sig = types.int64(address, t, xa, da, fa)

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        fnty = ir.FunctionType(i64, [ir.DoubleType(), i64, i64, i64])
        time = context.cast(builder, args[1], signature.args[1], types.float64)
        return builder.call(builder.inttoptr(args[0], fnty.as_pointer()),
                            [time] + list(args[2:]))
    return sig, codegen


_jit = njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
_namespace = dict(vars(_k))
for _name in _k.__all__:
    _f = getattr(_k, _name)
    _namespace[_name] = _jit(_types.FunctionType(_f.__code__, _namespace, _f.__name__,
                                                 _f.__defaults__, _f.__closure__))
    globals()[_name] = _namespace[_name]
