"""The machine's streaming bound, measured in the benchmark's own process.

Copy bandwidth with every core copying (a numba ``prange`` copy into memory that is
already paged in): bytes read plus bytes written per second. Divided into the bytes a
kernel must read and write per item, it bounds the kernel's throughput.
"""

from __future__ import annotations

import time

import numba
import numpy as np


@numba.njit(parallel=True, nogil=True)
def _copy(src, dst):
    for k in numba.prange(src.shape[0]):
        dst[k] = src[k]


def copy_bandwidth(nbytes: int = 1 << 30, repeats: int = 5) -> float:
    """Best of ``repeats`` all-core copies of ``nbytes``: (read + written) bytes per second."""
    src = np.ones(nbytes // 8)
    dst = np.zeros_like(src)
    _copy(src, dst)  # compile, and page both buffers in
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        _copy(src, dst)
        best = min(best, time.perf_counter() - start)
    return 2 * src.nbytes / best


def best_time(func, repeats: int = 3) -> float:
    """Best wall time of ``func()`` over ``repeats`` calls (after one warm-up call)."""
    func()
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - start)
    return best


@numba.njit(parallel=True, nogil=True)
def _same_streams(a, b, c, d, e, f, g, h, k, o1, o2, o3, o4, o5, o6, o7, o8, o9):
    for i in numba.prange(a.shape[0]):
        for j in range(3):
            o1[i, j] = a[i, j] + b[i, j]
            o2[i, j] = b[i, j] + c[i, j]
            o3[i, j] = c[i, j] + d[i, j]
            o4[i, j] = d[i, j] + e[i, j]
            o5[i, j] = e[i, j] + f[i, j]
            o6[i, j] = f[i, j] + g[i, j]
            o7[i, j] = g[i, j] + a[i, j]
        o8[i] = h[i] * k[i]
        o9[i] = h[i] + k[i]


def same_streams(inputs, outputs):
    """A call of the trivial kernel of :func:`same_streams_rate` on these arrays, to time."""
    vec_out = [o for o in outputs if o.ndim == 2][:7]
    sca_out = [o for o in outputs if o.ndim == 1][:2]
    return lambda: _same_streams(*inputs, *vec_out, *sca_out)


def same_streams_rate(inputs, outputs, repeats: int = 3) -> float:
    """Items per second of a trivial kernel reading and writing the same arrays as the
    decomposition (7 vectors and 2 scalars in, 7 vectors and 2 scalars out): the ceiling
    that this many concurrent memory streams leave, below the two-stream copy."""
    n = inputs[0].shape[0]
    vec_out = [o for o in outputs if o.ndim == 2][:7]
    sca_out = [o for o in outputs if o.ndim == 1][:2]
    return n / best_time(lambda: _same_streams(*inputs, *vec_out, *sca_out), repeats)
