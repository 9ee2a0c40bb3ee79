"""``fabric.analyses.rolling_sliding``: rolling vs sliding classes and fractions."""

import warnings

import numpy as np
import pytest
import xarray as xr

import fabric
import fabric.data
from fabric.analyses import rolling_sliding as rs
from fabric.cautions import SparseIncrementsWarning
from fabric.kinematics.vectors import spin_cross
from fabric.synthetic import random_contacts

from . import raise_if_dask_computes

ROLLINGS = ["rolling_3", "rolling_1", "rolling_2"]


def constructed(planar: bool, n: int = 20, n_time: int = 3, seed: int = 1) -> xr.Dataset:
    """Equal spheres (disks), p at rest: the first half roll without slip, the rest slide."""
    ds = random_contacts(n_time, n, planar=planar, seed=seed, max_radius_ratio=1.0)
    rng = np.random.default_rng(seed + 1000)  # not the stream that drew the normals
    normal = ds["normal"].values
    d = normal.shape[-1]
    if planar:
        tangent = np.stack([-normal[..., 1], normal[..., 0]], axis=-1)
    else:
        r = rng.normal(size=normal.shape)
        tangent = r - (r * normal).sum(-1, keepdims=True) * normal
        tangent /= np.linalg.norm(tangent, axis=-1, keepdims=True)
    half = n // 2
    zeros = np.zeros(normal.shape)
    spin_q = np.zeros(normal.shape[:-1]) if planar else np.zeros(normal.shape[:-1] + (3,))
    omega = 2.0  # rad s-1
    if planar:
        spin_q[:, :half] = omega
    else:
        spin_q[:, :half] = omega * np.cross(normal, tangent)[:, :half]  # a tangential axis
    arm_q = ds["arm_q"].values
    # rolling without slip: the material point of q at the contact is at rest
    v_q = -spin_cross(spin_q, arm_q)
    v_q[:, half:] = 1e-3 * tangent[:, half:]  # pure tangential translation: sliding
    ds["velocity_p"].values[:] = zeros
    ds["velocity_q"].values[:] = v_q
    ds["spin_p"].values[:] = 0.0
    ds["spin_q"].values[:] = spin_q
    assert d in (2, 3)
    return ds


@pytest.fixture(params=[False, True], ids=["3d", "2d"])
def planar(request):
    return request.param


@pytest.fixture
def made(planar):
    return fabric.decompose(constructed(planar))


@pytest.fixture(scope="module")
def sample():
    return fabric.decompose(fabric.data.load_sample())


@pytest.mark.parametrize("rolling", ROLLINGS)
def test_constructed_contacts_are_classified(made, rolling):
    c = rs.classify(made, rolling, threshold=1e-9, relative_to=None)
    n = made.sizes["contact"]
    assert c.dims == ("time", "contact") and c.dtype == np.int8
    assert (c.isel(contact=slice(None, n // 2)) == rs.ROLLING).all()
    assert (c.isel(contact=slice(n // 2, None)) == rs.SLIDING).all()
    assert c.attrs["flag_meanings"] == "undefined rolling sliding quiescent"
    # with a threshold above every rate, all are quiescent
    q = rs.classify(made, rolling, threshold=1.0, relative_to=None)
    assert (q == rs.QUIESCENT).all()


def test_rolling_measures_share_units_and_agree_without_slip(made):
    n = made.sizes["contact"] // 2
    m3 = rs.motion_magnitudes(made, "rolling_3")
    m1 = rs.motion_magnitudes(made, "rolling_1")
    m2 = rs.motion_magnitudes(made, "rolling_2")
    assert m3["rolling_magnitude"].attrs["units"] == m1["rolling_magnitude"].attrs["units"] == "m s-1"
    roll = slice(None, n)
    # eq. 44 with v_t = 0: |rolling_3| = R* |rolling_1|; ERRATA 3: |rolling_2| = |rolling_3| for equal radii
    np.testing.assert_allclose(m1["rolling_magnitude"][:, roll], m3["rolling_magnitude"][:, roll], rtol=1e-10)
    np.testing.assert_allclose(m2["rolling_magnitude"][:, roll], m3["rolling_magnitude"][:, roll], rtol=1e-10)
    np.testing.assert_allclose(m3["sliding_magnitude"][:, roll], 0, atol=1e-15)
    # R* = R/2 for equal spheres of radius 1 mm, omega = 2 rad/s
    np.testing.assert_allclose(m3["rolling_magnitude"][:, roll], 0.5e-3 * 2.0, rtol=1e-10)


def test_rolling_2_reductions_agree_on_spheres(sample):
    a = rs.motion_magnitudes(sample, "rolling_2", rolling_2="norm")["rolling_magnitude"]
    b = rs.motion_magnitudes(sample, "rolling_2", rolling_2="spheres")["rolling_magnitude"]
    xr.testing.assert_allclose(a, b, rtol=1e-9)


def test_fractions_sum_to_one_and_weights(made):
    f = rs.fractions(made, threshold=1e-9, relative_to=None)
    assert f.dims == ("time", "motion") and list(f.motion.values) == list(rs.CLASSES)
    np.testing.assert_allclose(f.sum("motion"), 1.0)
    np.testing.assert_allclose(f.sel(motion="rolling"), 0.5)
    n = made.sizes["contact"]
    w = xr.DataArray(np.r_[np.ones(n // 2), 3 * np.ones(n - n // 2)], dims="contact")
    fw = rs.fractions(made, weights=w, threshold=1e-9, relative_to=None)
    np.testing.assert_allclose(fw.sel(motion="rolling"), 1 / 4)
    np.testing.assert_allclose(fw["count"], 2 * n)


def test_fractions_by_orientation_and_particle_groups(sample):
    f = rs.fractions(sample, by="azimuth", weights="force_normal")
    assert f.dims == ("time", "motion", "normal_azimuth_xy") and f.sizes["normal_azimuth_xy"] == 6
    np.testing.assert_allclose(f.sum("motion"), 1.0)
    fp = rs.fractions(sample, by="polar")
    np.testing.assert_allclose(fp.sum("motion"), 1.0)
    size = xr.DataArray(np.where(sample["radius"].isel(time=0).values > 1e-3, "large", "small"),
                        dims="particle", coords={"particle": sample["particle"]})
    g = rs.fractions(sample, by=rs.particle_pair_groups(sample, size))
    assert list(g["particle_groups"].values) == ["large|large", "large|small", "small|small"]
    np.testing.assert_allclose(g.sum("motion"), 1.0)
    # the groups' counts add up to the whole
    np.testing.assert_allclose(g["count"].sum("particle_groups"), rs.fractions(sample)["count"])


def test_increments_of_constant_rates(made):
    # the same snapshot three times: constant rates
    made = made.isel(time=[0, 0, 0]).assign_coords(time=("time", [0.0, 0.1, 0.3], {"units": "s"}))
    rate = rs.motion_magnitudes(made)
    inc = rs.motion_magnitudes(made, increments=True)
    assert inc.sizes["time"] == 2 and inc["rolling_magnitude"].attrs["units"] == "m"
    np.testing.assert_allclose(inc["time"], [0.05, 0.2])
    np.testing.assert_allclose(inc["rolling_magnitude"].isel(time=1), rate["rolling_magnitude"].isel(time=0) * 0.2, rtol=1e-12)
    c = rs.classify(made, increments=True, threshold=1e-12, relative_to=None)
    n = made.sizes["contact"]
    assert (c[:, : n // 2] == rs.ROLLING).all() and (c[:, n // 2:] == rs.SLIDING).all()


def test_increment_needs_both_ends_active(made):
    made = made.copy()
    made["active"][1, 0] = False
    inc = rs.motion_magnitudes(made, increments=True)
    assert inc["rolling_magnitude"][:, 0].isnull().all() and inc["rolling_magnitude"][:, 1].notnull().all()


def test_empty_and_inactive_snapshots_give_nan_quietly(made):
    made = made.copy(deep=True)
    made["active"][1] = False
    for name in made.data_vars:
        if "contact" in made[name].dims and name != "active" and made[name].dtype.kind == "f":
            made[name][1] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = rs.fractions(made)
        r = rs.ratio_distribution(made)
        c = rs.classify(made, relative_to="median_motion")
    assert f.isel(time=1).isnull().all() and f.isel(time=0).notnull().all()
    assert r.isel(time=1).isnull().all()
    assert (c.isel(time=1) == rs.UNDEFINED).all()


@pytest.mark.parametrize("increments", [False, True])
def test_lazy_and_equal_to_eager(planar, increments):
    out = fabric.decompose(random_contacts(6, 50, planar=planar, seed=3))
    lazy = out.chunk({"time": 2, "contact": 20})
    w = xr.DataArray(np.random.default_rng(0).uniform(size=(6, 50)), dims=("time", "contact"))
    with raise_if_dask_computes():
        c = rs.classify(lazy, increments=increments)
        f = rs.fractions(lazy, by="azimuth", weights=w.chunk({"time": 2}), increments=increments)
        r = rs.ratio_distribution(lazy, increments=increments)
    assert c.chunks is not None and f.chunks is not None and r.chunks is not None
    xr.testing.assert_equal(c.compute(), rs.classify(out, increments=increments))
    xr.testing.assert_allclose(f.compute(), rs.fractions(out, by="azimuth", weights=w, increments=increments))
    xr.testing.assert_allclose(r.compute(), rs.ratio_distribution(out, increments=increments))


def test_ratio_distribution(made):
    d = rs.ratio_distribution(made)
    np.testing.assert_allclose(d.sum("ratio"), 1.0)
    # half roll (ratio inf -> last bin), half slide (ratio 0 -> first bin)
    np.testing.assert_allclose(d.isel(ratio=-1), 0.5)
    np.testing.assert_allclose(d.isel(ratio=0), 0.5)
    assert d.attrs["units"] == "1" and (d["ratio_lower"] < d["ratio_upper"]).all()


def test_strain_rate_threshold():
    out = fabric.decompose(random_contacts(2, 30, seed=5))
    big = rs.classify(out, threshold=1e6, relative_to="strain_rate", strain_rate=1.0)
    assert (big == rs.QUIESCENT).all()
    rate = rs.characteristic_rate(out, "strain_rate", strain_rate=2.0)
    mean_r = (0.5 * (out.radius_p + out.radius_q)).mean("contact")
    np.testing.assert_allclose(rate, 2.0 * mean_r)
    with pytest.raises(ValueError, match="relative_to"):
        rs.classify(out, relative_to="nonsense")
    with pytest.raises(KeyError, match="rolling_3"):
        rs.classify(out.drop_vars("rolling_3"))


def test_yade_sample_gives_plausible_fractions(sample):
    f = {r: rs.fractions(sample, r) for r in ROLLINGS}
    roll = f["rolling_3"].sel(motion="rolling")
    # the history starts before the shear has mobilised rolling; then a steady quarter or so
    assert (roll > 0.01).all() and (roll < 0.6).all()
    assert float(roll.isel(time=slice(5, None)).mean()) > float(roll.isel(time=slice(0, 2)).mean())
    assert (f["rolling_3"].sel(motion="sliding") > 0.3).all()
    for r in ("rolling_1", "rolling_2"):
        np.testing.assert_allclose(f[r].sel(motion="rolling"), roll, atol=0.05)
    with pytest.warns(SparseIncrementsWarning):  # integrated rates, 508 steps apart (fabric.cautions)
        inc = rs.fractions(sample, increments="rates")
    conf = rs.fractions(sample, increments=True)  # the sample's orientations: configuration, no caution
    for f in (inc, conf):
        assert f.sizes["time"] == sample.sizes["time"] - 1
        np.testing.assert_allclose(f.sum("motion"), 1.0)
    # imposed shear: velGrad[0, 1] = 2 s-1 after the first snapshot, mean radius ~1 mm
    rate = rs.characteristic_rate(sample, "strain_rate")
    np.testing.assert_allclose(rate.isel(time=slice(1, None)), 2.0e-3, rtol=0.1)
