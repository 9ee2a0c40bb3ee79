"""``fabric.analyses.directions``: rolling directions, angles and orientation statistics."""

import warnings

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from scipy.spatial.transform import Rotation

import fabric
import fabric.data
from fabric.analyses import directions as dr
from fabric.synthetic import random_contacts

from . import raise_if_dask_computes
from .test_rolling_sliding import constructed


def vectors_from_angles(theta, dims=("time", "contact")):
    v = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    return xr.DataArray(v, dims=dims + ("i",), coords={"i": ["x", "y"]})


@pytest.fixture(params=[False, True], ids=["3d", "2d"])
def planar(request):
    return request.param


# ----------------------------------------------------------------------------- directions
def test_rolling_1_and_rolling_3_directions_agree_without_slip(planar):
    out = fabric.decompose(constructed(planar))
    n = out.sizes["contact"] // 2
    d1 = dr.rolling_direction(out, "rolling_1")[:, :n]
    d3 = dr.rolling_direction(out, "rolling_3")[:, :n]
    assert d1.dims == ("time", "contact", "i") and d1.attrs["units"] == "1"
    np.testing.assert_allclose(d1, d3, atol=1e-12)
    np.testing.assert_allclose(np.sqrt((d3 ** 2).sum("i")), 1.0)
    # tangent plane
    np.testing.assert_allclose((d3 * out["normal"][:, :n]).sum("i"), 0.0, atol=1e-12)
    if planar:  # sign(w) e_z x n
        t = np.stack([-out.normal[:, :n, 1], out.normal[:, :n, 0]], axis=-1)
        np.testing.assert_allclose(d1, np.sign(out.rolling_1[:, :n].values)[..., None] * t, atol=1e-12)
    # the sliding contacts do not roll: no direction
    assert dr.rolling_direction(out)[:, n:].isnull().all()
    with pytest.raises(ValueError, match="not a vector"):
        dr.rolling_direction(out, "rolling_2")


def _one_contact(normal, roll, slide):
    """A hand-made decomposed dataset with one contact per snapshot."""
    normal, roll, slide = (np.atleast_2d(np.asarray(a, float))[None] for a in (normal, roll, slide))
    coords = {"i": ["x", "y", "z"][: normal.shape[-1]], "time": [0.0]}
    dims = ("time", "contact", "i")
    return xr.Dataset({"normal": (dims, normal), "rolling_3": (dims, roll), "sliding": (dims, slide),
                       "active": (("time", "contact"), np.ones(normal.shape[:2], bool))}, coords=coords)


def test_angle_to_sliding_and_to_principal_axes():
    out = _one_contact([[0, 0, 1], [0, 0, 1], [0, 0, 1]],
                       [[1, 1, 0], [1, 0, 0], [0, 1, 0]], [[2, 2, 0], [-1, 0, 0], [1, 0, 0]])
    a = dr.angle_to(out, "sliding")
    np.testing.assert_allclose(a[0], [0, np.pi, np.pi / 2], atol=1e-7)
    assert a.attrs["units"] == "rad"
    # simple shear v_x = g y: extension along (1, 1, 0), compression along (1, -1, 0)
    grad = xr.DataArray([[0, 2.0, 0], [0, 0, 0], [0, 0, 0]], dims=("i", "j"),
                        coords={"i": ["x", "y", "z"], "j": ["x", "y", "z"]})
    b = dr.angle_to(out, grad)
    assert b.dims == ("time", "contact", "principal")
    np.testing.assert_allclose(b[0, 0], [0, np.nan, np.pi / 2], atol=1e-7)  # axis 2 (z) is along n
    np.testing.assert_allclose(b[0, 1], [np.pi / 4, np.nan, np.pi / 4], atol=1e-7)
    ax = dr.angle_to(out, xr.DataArray([0.0, 1.0, 0.0], dims="i", coords={"i": ["x", "y", "z"]}))
    np.testing.assert_allclose(ax[0], [np.pi / 4, np.pi / 2, 0.0], atol=1e-7)


def test_velocity_gradient_of_the_sample():
    ds = fabric.data.load_sample()
    grad = dr.velocity_gradient(ds)
    np.testing.assert_allclose(grad.isel(time=slice(1, None)).sel(i="x", j="y"), 2.0, rtol=1e-6)
    p = fabric.analyses.eigh(grad.isel(time=5))
    np.testing.assert_allclose(p["eigenvalue"], [1, 0, -1], atol=1e-9)
    np.testing.assert_allclose(abs(p["eigenvector"].sel(principal=0)), [2 ** -0.5, 2 ** -0.5, 0], atol=1e-9)


@st.composite
def rotations(draw):
    q = draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1))
    return Rotation.from_quat(q).as_matrix()


def _rotate(ds, q):
    out = ds.copy()
    for name in ("normal", "arm_p", "arm_q", "velocity_p", "velocity_q", "spin_p", "spin_q"):
        out[name] = ds[name].copy(data=ds[name].values @ q.T)
    return out


_BASE = random_contacts(2, 12, seed=11)
_GRAD = xr.DataArray(np.random.default_rng(2).normal(size=(3, 3)), dims=("i", "j"),
                     coords={"i": ["x", "y", "z"], "j": ["x", "y", "z"]})


@settings(max_examples=15, deadline=None)
@given(rotations())
def test_frame_rotation_keeps_angles_and_eigenvalues(q):
    a = fabric.decompose(_BASE, backend="numpy")
    b = fabric.decompose(_rotate(_BASE, q), backend="numpy")
    grad_b = _GRAD.copy(data=q @ _GRAD.values @ q.T)
    for rolling in ("rolling_3", "rolling_1"):
        np.testing.assert_allclose(dr.angle_to(b, "sliding", rolling), dr.angle_to(a, "sliding", rolling), atol=1e-7)
        np.testing.assert_allclose(dr.angle_to(b, grad_b, rolling), dr.angle_to(a, _GRAD, rolling), atol=1e-7)
    ta = fabric.analyses.eigh(dr.orientation_tensor(dr.rolling_direction(a)))["eigenvalue"]
    tb = fabric.analyses.eigh(dr.orientation_tensor(dr.rolling_direction(b)))["eigenvalue"]
    np.testing.assert_allclose(tb, ta, atol=1e-12)


# ----------------------------------------------------------------------------- circular
@pytest.mark.parametrize("axial", [False, True])
def test_von_mises_recovers_its_parameters(axial):
    rng = np.random.default_rng(7)
    mu, kappa = 0.6, 3.0
    m = 2 if axial else 1
    theta = stats.vonmises.rvs(kappa, loc=m * mu, size=(2, 20000), random_state=rng) / m
    if axial:  # an axis has no sense: flip half of them
        theta = theta + np.pi * rng.integers(0, 2, theta.shape)
    v = vectors_from_angles(theta)
    fit = dr.von_mises_fit(v, axial=axial)
    np.testing.assert_allclose(fit["mu"], mu, atol=0.02)
    np.testing.assert_allclose(fit["kappa"], kappa, rtol=0.05)
    mle = dr.von_mises_fit(v.isel(contact=slice(0, 2000)), axial=axial, method="mle")
    mom = dr.von_mises_fit(v.isel(contact=slice(0, 2000)), axial=axial)
    np.testing.assert_allclose(mle["kappa"], mom["kappa"], rtol=1e-3)
    np.testing.assert_allclose(mle["mu"], mom["mu"], atol=1e-3)


def test_circular_mean_and_histogram():
    theta = np.array([[0.1, 0.2, 0.3, np.nan], [np.nan] * 4])
    cm = dr.circular_mean(xr.DataArray(theta, dims=("time", "contact")))
    np.testing.assert_allclose(cm["mean_direction"][0], 0.2)
    np.testing.assert_allclose(cm["count"], [3, 0])
    assert cm["mean_direction"][1].isnull() and cm["resultant_length"][1].isnull()
    # uniform angles: R ~ 0; a single direction: R = 1
    u = np.random.default_rng(0).uniform(-np.pi, np.pi, (1, 5000))
    assert float(dr.circular_mean(xr.DataArray(u, dims=("time", "contact")))["resultant_length"][0]) < 0.05
    h = dr.circular_histogram(xr.DataArray(theta, dims=("time", "contact")), bins=12)
    np.testing.assert_allclose(h.sum("angle")[0], 1.0)
    assert h.isel(time=1).isnull().all()
    assert float(h[0].sel(angle=0.1, method="nearest")) == 1.0
    # axial: centrally symmetric
    ha = dr.circular_histogram(xr.DataArray(theta, dims=("time", "contact")), bins=12, axial=True)
    np.testing.assert_allclose(ha[0].values, np.roll(ha[0].values, 6))


# ----------------------------------------------------------------------------- 3D
def test_orientation_tensor_and_eigen():
    rng = np.random.default_rng(3)
    iso = rng.normal(size=(2, 20000, 3))
    iso[1] = [1.0, 0, 0]
    v = xr.DataArray(iso, dims=("time", "contact", "i"), coords={"i": ["x", "y", "z"]})
    t = dr.orientation_tensor(v)
    assert t.dims == ("time", "i", "j")
    np.testing.assert_allclose(t[0], np.eye(3) / 3, atol=0.01)
    np.testing.assert_allclose(t[1], np.diag([1.0, 0, 0]))
    np.testing.assert_allclose(t.values.trace(axis1=1, axis2=2), 1.0)
    p = fabric.analyses.eigh(t)
    np.testing.assert_allclose(p["eigenvalue"][1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(p["eigenvector"][1].sel(principal=0), [1, 0, 0])


@pytest.mark.parametrize("axial", [False, True])
def test_spherical_histogram_is_equal_area(axial):
    rng = np.random.default_rng(4)
    v = xr.DataArray(rng.normal(size=(1, 60000, 3)), dims=("time", "contact", "i"), coords={"i": ["x", "y", "z"]})
    h = dr.spherical_histogram(v, 6, 12, axial=axial)
    assert h.dims == ("time", "cos_theta", "phi") and h.shape == (1, 6, 12)
    np.testing.assert_allclose(h.sum(["cos_theta", "phi"]), 1.0)
    # isotropic directions fill equal-area cells equally (binomial sd ~ 4 % here)
    np.testing.assert_allclose(h * 72, 1.0, atol=0.2)
    assert h.attrs["cell_solid_angle"] == pytest.approx((2 if axial else 4) * np.pi / 72)
    if axial:
        assert float(h["cos_theta_lower"][0]) == 0.0


def test_empty_snapshot_quietly_nan():
    out = fabric.decompose(random_contacts(2, 10, seed=2))
    out["active"][1] = False
    for name in ("rolling_3", "sliding", "rolling_1", "normal"):
        out[name][1] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = dr.rolling_direction(out)
        t = dr.orientation_tensor(d)
        e = fabric.analyses.eigh(t)
        h = dr.spherical_histogram(d)
        f = dr.von_mises_fit(out["normal"], axial=True)
    assert t[1].isnull().all() and e["eigenvalue"][1].isnull().all() and h[1].isnull().all()
    assert f["kappa"][1].isnull() and f["kappa"][0].notnull()


def test_lazy_and_equal_to_eager(planar):
    out = fabric.decompose(random_contacts(6, 40, planar=planar, seed=9))
    lazy = out.chunk({"time": 2, "contact": 15})
    k = 2 if planar else 3
    grad = xr.DataArray(np.arange(k * k, dtype=float).reshape(k, k), dims=("i", "j"),
                        coords={"i": out.i.values, "j": out.i.values})

    def run(o):
        d = dr.rolling_direction(o, "rolling_1")
        res = {
            "sliding": dr.angle_to(o, "sliding"),
            "grad": dr.angle_to(o, grad),
            "tensor": dr.orientation_tensor(d),
            "eig": fabric.analyses.eigh(dr.orientation_tensor(d))["eigenvalue"],
            "rose": dr.circular_histogram(d),
            "vm": dr.von_mises_fit(o["normal"], axial=True)["kappa"],
        }
        if not planar:
            res["sphere"] = dr.spherical_histogram(d, axial=True)
        return res

    with raise_if_dask_computes():
        lazy_res = run(lazy)
    eager = run(out)
    for key, value in lazy_res.items():
        assert value.chunks is not None, key
        xr.testing.assert_allclose(value.compute(), eager[key])
