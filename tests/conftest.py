"""Fixtures shared across test files: one dask.distributed cluster for the whole session.

Starting a LocalCluster of worker processes costs seconds (each worker imports distributed,
then fabric and numba's cached kernels on its first task); the tests that need a real
cluster share this one. Its client is never the default scheduler
(``set_as_default=False``): the other tests keep computing on dask's local schedulers.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def dask_cluster():
    """Two single-threaded worker processes on 127.0.0.1 (nannies restart a killed worker)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=":0",
                                  processes=True) as cluster:
        yield cluster


@pytest.fixture()
def dask_client(dask_cluster):
    """A client of the shared cluster, its two workers up (a test before may have killed one)."""
    distributed = pytest.importorskip("distributed")
    with distributed.Client(dask_cluster, set_as_default=False) as client:
        client.wait_for_workers(2, timeout=300)
        yield client
