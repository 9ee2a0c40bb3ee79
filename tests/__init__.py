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


@contextlib.contextmanager
def allowed_failures(client, n: int):
    """The scheduler's ``allowed-failures`` (how often a task may lose its worker) set to ``n``
    on the running cluster, restored after."""
    def set_to(value, dask_scheduler=None):
        old, dask_scheduler.allowed_failures = dask_scheduler.allowed_failures, value
        return old

    old = client.run_on_scheduler(set_to, n)
    try:
        yield
    finally:
        client.run_on_scheduler(set_to, old)


def interrupt_reader(monkeypatch, engine: str, at_block: int = 4) -> None:
    """Make ``fabric convert``'s reader for ``engine`` raise KeyboardInterrupt (a user's
    Ctrl-C) when it is about to hand over its ``at_block``-th block, counted over all the
    ranges of the series (one reader call each); the real reader reads everything before."""
    import fabric.io.convert as convert_module

    reader = convert_module.ENGINES[engine]
    count = [0]

    def interrupted(*args, **kwargs):
        for ds in reader(*args, **kwargs):
            count[0] += 1
            if count[0] == at_block:
                raise KeyboardInterrupt
            yield ds

    monkeypatch.setitem(convert_module.ENGINES, engine, interrupted)
