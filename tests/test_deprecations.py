"""Renamed arguments (session 6): each old spelling still works for one release, warns a
DeprecationWarning naming the new one, pointed at the caller's line, and gives the same result.

The embedded YADE sample, decomposed once (Type 3 rolling and sliding): a few seconds in all.
"""

from __future__ import annotations

import importlib
import warnings

import numpy as np
import pytest
import xarray as xr

import fabric
import fabric.data
from fabric import analyses, cautions
from fabric.analyses import directions
from fabric.pipeline import decompose_archive


@pytest.fixture(scope="module")
def sample():
    ds = fabric.data.load_sample()
    return xr.merge([ds, fabric.decompose(ds, ["sliding", "rolling_3", "normal_deformation"])], compat="override")


def _decompose_module():
    return importlib.import_module("fabric.decompose")  # (fabric.decompose is the function)


def _old_and_new(call_old, call_new, old, new):
    """The old spelling's result and warning, and the new spelling's result (which must not warn)."""
    with pytest.warns(DeprecationWarning, match=rf"\({old}=\.\.\.\) is deprecated: use {new}=") as caught:
        got_old = call_old()
    assert all(w.filename == __file__ for w in caught if w.category is DeprecationWarning), \
        [(w.filename, str(w.message)) for w in caught]
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        got_new = call_new()
    return got_old, got_new


def _same(a, b):
    if isinstance(a, (xr.DataArray, xr.Dataset)):
        xr.testing.assert_identical(a, b)
    else:
        assert a == b


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_decompose_engine_is_backend(backend):
    ds = fabric.data.load_sample().isel(time=slice(0, 2))
    for call in (lambda **kw: fabric.decompose(ds, ["sliding", "rolling_3"], **kw),
                 lambda **kw: ds.fabric.decompose(["sliding", "rolling_3"], **kw)):
        _same(*_old_and_new(lambda: call(engine=backend), lambda: call(backend=backend), "engine", "backend"))


def test_decompose_arrays_engine_is_backend():
    ds = fabric.data.load_sample().isel(time=slice(0, 2))
    arrays = {n: ds[n].values for n in fabric.schema.inputs_of(["sliding"])}
    old, new = _old_and_new(lambda: _decompose_module().decompose_arrays(arrays, ["sliding"], planar=False, engine="numpy"),
                            lambda: _decompose_module().decompose_arrays(arrays, ["sliding"], planar=False, backend="numpy"),
                            "engine", "backend")
    np.testing.assert_array_equal(old["sliding"], new["sliding"])


def test_decompose_archive_engine_is_backend(tmp_path):
    archive = fabric.io.to_archive(fabric.data.load_sample().isel(time=slice(0, 2)), tmp_path / "in.nc")
    _old_and_new(lambda: decompose_archive(archive, tmp_path / "old.nc", ["sliding"], progress=False, engine="numpy"),
                 lambda: decompose_archive(archive, tmp_path / "new.nc", ["sliding"], progress=False, backend="numpy"),
                 "engine", "backend")
    with fabric.open_archive(tmp_path / "old.nc") as a, fabric.open_archive(tmp_path / "new.nc") as b:
        xr.testing.assert_identical(a["sliding"].load(), b["sliding"].load())


def test_the_dataset_is_ds(sample):
    for func in (analyses.classify, analyses.fractions, analyses.ratio_distribution, analyses.motion_magnitudes,
                 analyses.characteristic_rate, analyses.orientation_groups, analyses.rolling_direction,
                 analyses.angle_to):
        _same(*_old_and_new(lambda f=func: f(out=sample), lambda f=func: f(ds=sample), "out", "ds"))
    groups = xr.DataArray(np.where(sample["particle"].values % 2, "odd", "even"), dims="particle",
                          coords={"particle": sample["particle"].values})
    _same(*_old_and_new(lambda: analyses.particle_pair_groups(out=sample, particle_groups=groups),
                        lambda: analyses.particle_pair_groups(ds=sample, particle_groups=groups), "out", "ds"))
    # the sample's snapshots are 508 steps apart: both spellings warn, at the caller's line
    with pytest.warns(cautions.SparseIncrementsWarning) as sparse:
        _same(*_old_and_new(lambda: cautions.check_increment_stride(out=sample),
                            lambda: cautions.check_increment_stride(ds=sample), "out", "ds"))
    assert len(sparse.list) == 2 and all(w.filename == __file__ for w in sparse)


def test_warnings_through_the_wrappers_point_at_the_callers_line(sample):
    """classify -> motion_magnitudes -> check_increment_stride: three wrapped calls deep, the
    warning still names this file (not a module of the package, which the test run makes an error)."""
    with pytest.warns(cautions.SparseIncrementsWarning) as caught:
        analyses.classify(sample, increments="rates")  # the sample's orientations: True would not warn
    assert [w.filename for w in caught] == [__file__]


def test_a_tensor_is_tensor(sample):
    F = analyses.fabric_tensor(sample)
    for func in (analyses.deviator, analyses.anisotropy, analyses.normalize_fabric):
        _same(*_old_and_new(lambda f=func: f(F=F), lambda f=func: f(tensor=F), "F", "tensor"))
    _same(*_old_and_new(lambda: analyses.kanatani_second_kind(N=F), lambda: analyses.kanatani_second_kind(tensor=F),
                        "N", "tensor"))


def test_fabric_tensor_weight_is_weights(sample):
    w = sample["active"].astype(float) * 2.0
    old, new = _old_and_new(lambda: analyses.fabric_tensor(sample, weight=w), lambda: analyses.fabric_tensor(sample, weights=w),
                            "weight", "weights")
    _same(old, new)
    np.testing.assert_allclose(new.values, 2.0 * analyses.fabric_tensor(sample).values, rtol=1e-14)


def test_directions_are_directions(sample):
    d = analyses.rolling_direction(sample)
    for func in (directions.circular_histogram, directions.circular_mean, directions.von_mises_fit):
        _same(*_old_and_new(lambda f=func: f(data=d), lambda f=func: f(directions=d), "data", "directions"))


def test_both_spellings_at_once_is_an_error(sample):
    with pytest.raises(TypeError, match=r"got both out= \(deprecated\) and ds="):
        analyses.fractions(out=sample, ds=sample)
