"""One definition of each shared concept (``fabric.analyses.common``, ``fabric.kinematics.radii``)."""

import numpy as np
import pytest
import xarray as xr

import fabric
from fabric import analyses
from fabric.analyses import common
from fabric.kinematics import engines, radii
from fabric.synthetic import random_contacts


def test_one_effective_radius_nan_for_two_flat_faces():
    """R* of a sphere and a wall is the sphere's radius; of two flat faces NaN, in the
    kernels and in the analyses alike (the analyses gave inf)."""
    rp = np.array([1.0, 2.0, np.inf, 3.0])
    rq = np.array([1.0, np.inf, np.inf, 6.0])
    expected = [0.5, 2.0, np.nan, 2.0]
    np.testing.assert_array_equal(radii.effective_radius(rp, rq), expected)
    assert engines.effective_radius is radii.effective_radius
    ds = xr.Dataset({"radius_p": ("contact", rp), "radius_q": ("contact", rq)})
    np.testing.assert_array_equal(analyses.effective_radius(ds).values, expected)
    lazy = analyses.effective_radius(ds.chunk({"contact": 2}))
    assert lazy.chunks is not None
    np.testing.assert_array_equal(lazy.values, expected)


def test_contact_radii_is_another_quantity():
    """The radii of overlapping spheres at their contact point: the point divides the
    centre distance L = R^p + R^q - overlap in the ratio R^p : R^q; a wall keeps R^p."""
    rp, rq, overlap = np.array([1.0, 1.0]), np.array([3.0, np.inf]), np.array([0.4, 0.1])
    a, b = radii.contact_radii(rp, rq, overlap)
    np.testing.assert_allclose(a + b, [4.0 - 0.4, np.inf])
    np.testing.assert_allclose(a[0] / b[0], 1 / 3)
    assert a[1] == 1.0


def test_active_mask_is_active_else_finite_normals():
    ds = random_contacts(2, 10, seed=3)
    np.testing.assert_array_equal(common.active_mask(ds), ds["active"])
    plain = ds.drop_vars("active")
    np.testing.assert_array_equal(common.active_mask(plain), ds["normal"].notnull().all("i"))
    with pytest.raises(KeyError, match="neither 'active' nor 'normal'"):
        common.active_mask(plain.drop_vars("normal"))


def test_the_analyses_share_active_mask():
    """Without ``active``: the tensors, the rolling directions and the fractions mask the
    contacts of ``active_mask`` (finite normals); with neither it nor ``normal`` they say
    so (the fractions fell back on finite sliding, the tensors on finite normals)."""
    ds = random_contacts(2, 40, seed=5).drop_vars("active")
    out = fabric.decompose(ds, ["sliding", "rolling_3"])
    mask = common.active_mask(out)
    np.testing.assert_array_equal(analyses.fabric_tensor(out)["n_contacts"].values, mask.sum("contact").values)
    assert not analyses.rolling_direction(out).where(~mask).notnull().any()
    with pytest.raises(KeyError, match="neither 'active' nor 'normal'"):
        analyses.fractions(out.drop_vars("normal"))


def test_one_norm():
    v = xr.DataArray([[3.0, 4.0, 0.0], [1.0, np.nan, 0.0]], dims=("contact", "i"))
    np.testing.assert_array_equal(common.norm(v), [5.0, np.nan])
    np.testing.assert_array_equal(common.norm(v, skipna=True), [5.0, 1.0])
    np.testing.assert_array_equal(fabric.kinematics.vectors.norm(v.values), [5.0, np.nan])


def test_eigh_numbered_from_zero_and_the_old_names_warn():
    t = xr.DataArray(np.diag([1.0, 3.0, 2.0]), dims=("i", "j"), attrs={"units": "s-1"})
    e = analyses.eigh(t)
    assert e["principal"].values.tolist() == [0, 1, 2]
    np.testing.assert_array_equal(e["eigenvalue"].values, [3.0, 2.0, 1.0])
    np.testing.assert_array_equal(e["eigenvector"].sel(principal=0).values, [0.0, 1.0, 0.0])
    with pytest.warns(DeprecationWarning, match="use fabric.analyses.eigh"):
        old = analyses.principal_axes(t)
    assert old["principal"].values.tolist() == [1, 2, 3]
    np.testing.assert_array_equal(old["eigenvalue"].values, e["eigenvalue"].values)
    with pytest.warns(DeprecationWarning, match="use fabric.analyses.eigh"):
        values = analyses.principal_values(t)
    np.testing.assert_array_equal(values["value"].values, e["eigenvalue"].values)
    np.testing.assert_array_equal(values["direction"].values, e["eigenvector"].values)
    assert values["principal"].values.tolist() == [0, 1, 2]
