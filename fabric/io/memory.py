"""Memory of a streaming process: the heap freed by a block, and HDF5's chunk cache.

Shared by the pipelines (``fabric.pipeline``) and the VTK export (``fabric.io.vtk``),
which both compute and write a long history one block after another.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator


def release_memory() -> None:
    """Give the heap freed by a block back to the OS (glibc keeps it per thread arena
    otherwise, and the resident size creeps up block after block)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            ctypes.CDLL("libc.so.6").malloc_trim(0)


#: HDF5 chunk cache per variable while a pipeline runs (netCDF-C's default: 64 MiB).
CHUNK_CACHE = 4 << 20


def set_chunk_cache(size: int) -> None:
    import netCDF4

    netCDF4.set_chunk_cache(size, 1009, netCDF4.get_chunk_cache()[2])


@contextlib.contextmanager
def small_chunk_cache(size: int = CHUNK_CACHE) -> Iterator[None]:
    """A small HDF5 chunk cache for files opened meanwhile in this process.

    The writer writes whole chunks, each once, and the dask tasks read whole chunks: a
    cache buys little, while netCDF-C's default (64 MiB *per variable*, for every
    variable of the input and of the output) measured 0.7 GB of resident memory on an
    archive of 10^5 contacts per snapshot. It applies to files opened meanwhile.
    """
    import netCDF4

    old = netCDF4.get_chunk_cache()
    netCDF4.set_chunk_cache(size, 1009, old[2])
    try:
        yield
    finally:
        netCDF4.set_chunk_cache(*old)
