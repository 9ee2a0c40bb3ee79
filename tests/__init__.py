"""Test helpers (after xarray's and flox's ``raise_if_dask_computes``)."""

from __future__ import annotations

import contextlib

import dask


class _CountingScheduler:
    """A dask scheduler that counts (and optionally forbids) computations."""

    def __init__(self, max_computes: int = 0):
        self.total_computes = 0
        self.max_computes = max_computes

    def __call__(self, dsk, keys, **kwargs):
        self.total_computes += 1
        if self.total_computes > self.max_computes:
            raise RuntimeError(
                f"Too many computes. Total: {self.total_computes} > max: {self.max_computes}."
            )
        return dask.get(dsk, keys, **kwargs)


@contextlib.contextmanager
def raise_if_dask_computes(max_computes: int = 0):
    """Fail if anything inside computes a dask graph more than ``max_computes`` times."""
    scheduler = _CountingScheduler(max_computes)
    with dask.config.set(scheduler=scheduler):
        yield scheduler


#: The shipped LIGGGHTS series (6-digit box bounds, no rate in the dumps) read without a rate:
#: ``from_frames`` rightly warns that the differenced cell rate is not constant
#: (``tests/test_io_frames_exact.py`` asserts that warning and its bound). Tests about
#: other things mark themselves with this filter instead of repeating the rate.
DIFFERENCED_RATE = "ignore:.*cell_rate estimated from differences of the box history"
