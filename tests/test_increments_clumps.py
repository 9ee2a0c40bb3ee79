"""Configuration increments on the real YADE clumps (``tests/data/yade/clumps``), through
the xarray functions: convergence at one step, observer objectivity, laziness, and what
``increments=`` means in the analyses.

The fixture's last three snapshots are consecutive steps (85800-85802). YADE's velocities and
spins are leapfrog mid-step values: the spin recorded at a snapshot is the one YADE turned the
bodies by over the step before it. So over one step the configuration increment is that rate
times dt, and the trapezoid of the two recorded rates differs from it by half the rates'
change over the step.
"""

import os
import warnings

import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from scipy.spatial.transform import Rotation

import fabric
from fabric.analyses import classify, configuration_increments, increment_kind, motion_magnitudes
from fabric.cautions import SparseIncrementsWarning
from fabric.errors import ContractError, MissingVariable
from fabric.io import read_yade

from .test_configuration_increments import rotations

PATTERN = os.path.join(os.path.dirname(__file__), "data", "yade", "clumps", "*.npz")
MOTIONS = ("rolling_1", "twisting", "rolling_3", "sliding")
EPS = np.finfo(float).eps


@pytest.fixture(scope="module")
def out():
    return fabric.decompose(read_yade(PATTERN, arms="contact_point"), motions=list(MOTIONS))


def _ends(a):
    a = a.drop_vars([c for c in a.coords if "time" in a[c].dims])
    return a.isel(time=slice(None, -1)), a.isel(time=slice(1, None))


def test_one_step_increments_are_the_rate_yade_applied_not_the_trapezoid(out):
    steps = out.isel(time=slice(-3, None))
    assert np.diff(steps["step"].values).tolist() == [1, 1]
    dt = xr.DataArray(np.diff(steps["time"].values), dims="time")
    conf = configuration_increments(steps)
    for name in MOTIONS:
        before, after = _ends(steps[name])
        leapfrog, trapezoid = (after * dt).values, (0.5 * (before + after) * dt).values
        rate_change = np.nanmax(np.abs(after - before).values * dt.values.reshape(-1, *[1] * (after.ndim - 1)))
        c = conf[f"{name}_increment"].values
        # the trapezoid's error is half the rates' change over the step ...
        assert np.nanmax(np.abs(c - trapezoid)) <= 0.5 * rate_change * (1 + 0.1)
        # ... and the configuration increments sit at least 10 times closer to the rate applied
        assert np.nanmax(np.abs(c - leapfrog)) <= 0.1 * 0.5 * rate_change
        persists = np.logical_and(*_ends(steps["active"])).values
        assert persists.sum() > 150 and (np.isfinite(c).reshape(*persists.shape, -1).all(-1) == persists).all()


def observed(ds, q, c):
    """The history seen by an observer rotated by q[k] and displaced by c[k] at snapshot k."""
    mats = np.stack([r.as_matrix() for r in q])  # (time, 3, 3)
    m = xr.DataArray(mats, dims=("time", "i", "_j"))
    new = {}
    for name in ("position", "contact_point", "normal", "arm_p", "arm_q", "velocity", "spin"):
        v = ds[name]
        turned = xr.dot(m, v.rename(i="_j"), dim="_j").transpose(*v.dims)
        new[name] = turned + (xr.DataArray(np.asarray(c), dims=("time", "i")) if name in ("position", "contact_point")
                              else 0.0)
    quats = np.stack([(q[k] * Rotation.from_quat(ds["orientation"].values[k], scalar_first=True))
                      .as_quat(scalar_first=True) for k in range(ds.sizes["time"])])
    new["orientation"] = (ds["orientation"].dims, quats)
    return ds.assign(new)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rotations(), rotations(), rotations())
def test_objective_under_finite_rigid_motions_of_the_observer_on_the_fixture(out, q0, q1, q2):
    ds = out.isel(time=[0, 5, 11])
    seen = configuration_increments(observed(ds, [q0, q1, q2], np.arange(9.0).reshape(3, 3) * 1e-3))
    base = configuration_increments(ds)
    assert np.allclose(seen["twisting_increment"], base["twisting_increment"], rtol=0, atol=64 * EPS * np.pi, equal_nan=True)
    # rounding: a few eps of a rotation's angle (quaternion products of O(1) terms), times
    # the radius for the distances travelled
    radius = float(np.nanmax(ds["radius_p"]))
    for name, scale in (("rolling_1", 1.0), ("rolling_3", radius), ("sliding", radius)):
        assert np.allclose(fabric.analyses.norm(seen[f"{name}_increment"]), fabric.analyses.norm(base[f"{name}_increment"]),
                           rtol=0, atol=64 * EPS * np.pi * scale, equal_nan=True)


def test_lazy_on_dask_and_equal_to_eager(out):
    lazy = configuration_increments(out.chunk(time=5, contact=64))
    assert all(v.chunks is not None for v in lazy.data_vars.values())
    eager = configuration_increments(out)
    # the same operations on other block shapes: numpy's vector loops may round differently
    radius = float(np.nanmax(out["radius_p"]))
    for name in MOTIONS:
        scale = radius if name in ("rolling_3", "sliding") else 1.0
        xr.testing.assert_allclose(lazy[f"{name}_increment"].compute(), eager[f"{name}_increment"], rtol=0, atol=64 * EPS * np.pi * scale)


def test_increments_true_means_configuration_where_orientations_exist(out):
    with warnings.catch_warnings():
        warnings.simplefilter("error", SparseIncrementsWarning)  # configurations need no stride caution
        auto = classify(out, increments=True)
        conf = classify(out, increments="configuration")
    xr.testing.assert_identical(auto, conf)
    assert "from the two configurations" in auto.attrs["over"]
    with pytest.warns(SparseIncrementsWarning):
        rates = classify(out, increments="rates")
    assert "integrated rates" in rates.attrs["over"]
    # at 400 steps the two kinds disagree on some contacts: the point of configuration increments
    assert (rates != conf).any()
    mags = motion_magnitudes(out, "rolling_1", increments=True)
    assert mags["rolling_magnitude"].attrs["increments"] == "configuration" and mags["rolling_magnitude"].attrs["units"] == "m"
    without = out.drop_vars("orientation")
    assert increment_kind(without, True) == "rates" and increment_kind(out, True, "rolling_2") == "rates"
    with pytest.raises(MissingVariable, match="orientation"):
        motion_magnitudes(without, increments="configuration")
    with pytest.raises(ValueError, match="Type 2"):
        motion_magnitudes(out, "rolling_2", increments="configuration")
    with pytest.raises(ValueError, match="increments must be"):
        motion_magnitudes(out, increments="configurations")
    with pytest.raises(MissingVariable, match="in 2D needs the variables \\['angle'\\]"):
        configuration_increments(out.isel(i=[0, 1]))  # 2D takes angles, not quaternions
    with pytest.raises(ContractError, match="two snapshots"):
        configuration_increments(out.isel(time=[3]))


def test_summarize_increments_on_an_archive_with_orientations(tmp_path):
    """``fabric summarize --increments`` on the clumps fixture as an archive: configuration
    increments (the orientations are read with the contacts), stated in the attrs, equal to
    the summary of the history in memory; lazy on the opened archive."""
    from fabric.cli import main
    from fabric.pipeline import summary_dataset, summary_variables

    archive = tmp_path / "clumps.nc"
    whole = read_yade(PATTERN, arms="contact_point")
    ds = whole.isel(time=slice(0, 5))  # four 400-step intervals
    fabric.io.to_archive(ds, archive)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SparseIncrementsWarning)  # rates at 400 steps would warn
        assert main(["summarize", str(archive), "-o", str(tmp_path / "summary.nc"), "--increments",
                     "--no-progress"]) == 0
        expected = summary_dataset(ds, increments=True)
    with fabric.open_archive(tmp_path / "summary.nc") as got:
        assert got.attrs["increment_kind"].startswith("configuration: from the two configurations")
        xr.testing.assert_allclose(got["fraction"].load(), expected["fraction"], rtol=0, atol=1e-12)
    with fabric.open_archive(archive, chunks={"time": 5, "contact": 64}) as lazy:
        reads = summary_variables(lazy, increments=True)
        assert "orientation" in reads and "orientation" not in summary_variables(lazy)
        summary = summary_dataset(lazy[reads], increments=True)
        assert all(v.chunks is not None for v in summary.data_vars.values())
        xr.testing.assert_allclose(summary["fraction"].compute(), expected["fraction"], rtol=0, atol=1e-12)
    rates = summary_dataset(whole.drop_vars("orientation").isel(time=slice(-3, None)), increments=True)  # 1 step
    assert rates.attrs["increment_kind"].startswith("rates: the trapezoid")
