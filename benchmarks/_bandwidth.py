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
