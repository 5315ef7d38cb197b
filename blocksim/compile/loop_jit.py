"""The pieces of :mod:`blocksim.compile.loop_kernels` jitted by numba, once per process.

Imported by the generated numba modules only (so numba is imported only where
it is used). Each function is compiled on its first call and cached on disk
with numba's cache (beside this package, or in numba's user-wide cache where
the package is read-only): a plan's compile finds them compiled.
"""

from __future__ import annotations

from numba import njit

from . import loop_kernels as _k

__all__ = list(_k.__all__)

_jit = njit(cache=True, error_model="numpy", no_cpython_wrapper=True)

axpy = _jit(_k.axpy)
heun_sum = _jit(_k.heun_sum)
rk4_sum = _jit(_k.rk4_sum)
all_finite = _jit(_k.all_finite)
any_changed = _jit(_k.any_changed)
log_point = _jit(_k.log_point)
copy_into = _jit(_k.copy_into)
same_signals = _jit(_k.same_signals)
replays = _jit(_k.replays)
illinois_point = _jit(_k.illinois_point)
illinois_update = _jit(_k.illinois_update)
masked_max = _jit(_k.masked_max)
start_location = _jit(_k.start_location)
record_event = _jit(_k.record_event)
