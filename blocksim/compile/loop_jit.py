"""The pieces of :mod:`blocksim.compile.loop_kernels` jitted by numba, once per process.

Imported by the generated numba modules and :mod:`.loop_generic` only (so numba
is imported only where it is used). Each function is compiled on its first call and cached on disk
with numba's cache (beside this package, or in numba's user-wide cache where
the package is read-only): a plan's compile finds them compiled. Each is
compiled with the jitted others as its globals, so they may call one another.
"""

from __future__ import annotations

import types as _types

from numba import njit, types
from numba.extending import intrinsic

from . import loop_kernels as _k

__all__ = list(_k.__all__) + ["frame_pointer"]


@intrinsic
def frame_pointer(typingctx, address):
    """The integer ``address`` of an array's data as a pointer (``numba.carray`` views it):
    how the generated ``_f`` reads the arrays of its frame (codegen's ``_frame``)."""
    sig = types.voidptr(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.voidptr))
    return sig, codegen

_jit = njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
_namespace = dict(vars(_k))
for _name in _k.__all__:
    _f = getattr(_k, _name)
    _namespace[_name] = _jit(_types.FunctionType(_f.__code__, _namespace, _f.__name__,
                                                 _f.__defaults__, _f.__closure__))
    globals()[_name] = _namespace[_name]
