"""Comparisons of fabric results, for tests and benchmarks (as ``xarray.testing``)."""

from __future__ import annotations

import numpy as np
import xarray as xr


def assert_summaries_agree(got: xr.Dataset, expected: xr.Dataset) -> None:
    """Two summaries (``fabric.pipeline.summary_dataset``) of the same contacts agree.

    Same variables, attrs, counts and fractions bit for bit; sums over contacts taken in
    another order or grouping (an archive's dask chunks, a block's columns) to rounding:
    the means to 1e-15 relative, the fabric tensor to 4e-15 of its largest component.

    Raises
    ------
    AssertionError
        Naming the variable that differs.
    """
    assert got.attrs == expected.attrs
    assert set(got.variables) == set(expected.variables)
    rounded = [v for v in expected.data_vars if v.startswith("mean_") or v == "fabric_normal"]
    xr.testing.assert_identical(got.drop_vars(rounded), expected.drop_vars(rounded))
    for name in rounded:
        a, b = got[name].values, expected[name].values
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        scale = np.abs(b).max(axis=(1, 2), keepdims=True) if name == "fabric_normal" else np.abs(b)
        bound = 4e-15 if name == "fabric_normal" else 1e-15
        assert np.nanmax(np.abs(a - b) / scale) <= bound, name
