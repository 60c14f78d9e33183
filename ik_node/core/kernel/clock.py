"""
The kernels' clock: CLOCK_MONOTONIC in seconds, callable in nopython mode.

nopython mode has no time.perf_counter. CLOCK_MONOTONIC from libc's clock_gettime is
called by name, so the call survives numba's on-disk cache (a ctypes pointer would be
an address, stale in the next process). Calls nothing in the kernels.
"""

import ctypes
import time

from ik_node.core import kernel_cache
from numba import config, njit

kernel_cache.register()

if config.DISABLE_JIT:
    def monotonic_seconds():
        """Return CLOCK_MONOTONIC in [s]."""
        return time.monotonic()
else:
    from llvmlite import binding as _llvm, ir as _ir
    from numba import types as _types
    from numba.core import cgutils as _cgutils
    from numba.extending import intrinsic as _intrinsic

    _llvm.add_symbol('clock_gettime',
                     ctypes.cast(ctypes.CDLL(None).clock_gettime, ctypes.c_void_p).value)
    _CLOCK_MONOTONIC = 1  # Linux

    @_intrinsic
    def _monotonic_nanoseconds(typing_context):
        def codegen(context, builder, signature, arguments):
            int64, int32 = _ir.IntType(64), _ir.IntType(32)
            timespec = _ir.LiteralStructType([int64, int64])
            function = _cgutils.get_or_insert_function(
                builder.module, _ir.FunctionType(int32, [int32, timespec.as_pointer()]),
                'clock_gettime')
            spec = _cgutils.alloca_once(builder, timespec)
            builder.call(function, [_ir.Constant(int32, _CLOCK_MONOTONIC), spec])
            seconds = builder.load(_cgutils.gep_inbounds(builder, spec, 0, 0))
            nanoseconds = builder.load(_cgutils.gep_inbounds(builder, spec, 0, 1))
            return builder.add(builder.mul(seconds, _ir.Constant(int64, 1_000_000_000)),
                               nanoseconds)
        return _types.int64(), codegen

    @njit(cache=True, nogil=True)
    def monotonic_seconds():
        """Return CLOCK_MONOTONIC in [s]."""
        return _monotonic_nanoseconds() * 1e-9
