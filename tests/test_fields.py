"""Coarse-grained fields (``fabric.analyses.fields``): conservation, binning, fabric, laziness.

Tolerances: 1e-12 relative is the issue's bar for conservation (float64 rounding over a
few hundred terms is ~1e-15); the fabric integral against ``fabric_tensor`` is two sums
of the same terms in different orders, also rounding-level.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

import fabric.data
from fabric.analyses import coarse_graining as cg
from fabric.analyses import fields, tensors
from fabric.errors import ContractError
from fabric.synthetic import random_contacts
from tests import raise_if_dask_computes
from tests.reference_coarse_graining import deposit_reference

HERE = os.path.dirname(__file__)
SHEARED = np.array([[1.0, 0.7, 0.1], [0.0, 0.9, 0.2], [0.0, 0.0, 1.1]])  # columns: cell vectors


def points(cell=SHEARED, n_time=3, n=200, planar=False, seed=0, spread=(-0.3, 1.3), periodic=True):
    """Random contacts whose points lie in fractional coordinates ``spread`` of ``cell``
    (outside [0, 1): across the periodic boundary), with a shearing cell over time."""
    d = 2 if planar else 3
    ds = random_contacts(n_time, n, planar=planar, seed=seed)
    rng = np.random.default_rng(seed)
    h = np.asarray(cell)[:d, :d]
    cells = np.stack([h + t * 0.05 * np.eye(d, k=1) for t in range(n_time)])
    s = rng.uniform(*spread, size=(n_time, n, d))
    origin = np.full((n_time, d), -0.2)
    x = np.einsum("tij,tcj->tci", cells, s) + origin[:, None]
    ds["contact_point"] = (("time", "contact", "i"), x, {"units": "m"})
    ds["cell"] = (("time", "i", "j"), cells, {"units": "m"})
    ds["origin"] = (("time", "i"), origin, {"units": "m"})
    ds["periodic"] = (("i",), np.full(d, periodic))
    ds = ds.assign_coords(j=ds["i"].values)
    active = rng.uniform(size=(n_time, n)) < 0.8
    ds["active"] = (("time", "contact"), active)
    return ds


def voxel_volume(ds, n_voxels):
    return xr.DataArray(np.abs(np.linalg.det(ds["cell"].values)) / n_voxels, dims="time")


def integral(density, ds, dims):
    n_voxels = int(np.prod([density.sizes[d] for d in dims]))
    return (density * voxel_volume(ds, n_voxels)).sum(dims)


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("kernel", cg.KERNELS)
@pytest.mark.parametrize("along", [("y",), ("x", "y")])
def test_grid_sum_of_a_density_is_the_contact_sum_in_a_sheared_periodic_cell(kernel, along, planar):
    ds = points(planar=planar)
    q = ds["radius_p"].where(ds["active"]).assign_attrs(units="m")
    dens = fields.coarse_grain(ds, q, along=along, bins=7, kernel=kernel, width=0.15)
    expected = q.sum("contact")
    np.testing.assert_allclose(integral(dens, ds, along), expected, rtol=1e-12, atol=0)
    assert dens.attrs["units"] == ("m m-2" if planar else "m m-3")


@pytest.mark.parametrize("boundary", ["mirror", "renormalize"])
@pytest.mark.parametrize("kernel", cg.KERNELS)
def test_walls_conserve_and_truncate_loses_what_crosses_them(kernel, boundary):
    ds = points(periodic=False, spread=(0.0, 1.0))
    dens = fields.coarse_grain(ds, None, along=("x", "y", "z"), bins=(5), kernel=kernel, width=0.2,
                               boundary=boundary)
    np.testing.assert_allclose(integral(dens, ds, ("x", "y", "z")), ds["active"].sum("contact"), rtol=1e-12)
    if kernel != "heaviside":
        lost = fields.coarse_grain(ds, None, along="y", bins=5, kernel=kernel, width=0.2, boundary="truncate")
        assert (integral(lost, ds, ("y",)) < ds["active"].sum("contact") * (1 - 1e-3)).all()


def test_heaviside_bins_are_direct_binning_counts_exactly():
    rng = np.random.default_rng(1)
    s = rng.uniform(-1, 2, size=(5000, 3))
    counts = cg.deposit(s, np.ones((5000, 1)), (6, 4, 3), "heaviside", (0, 0, 0), ("periodic",) * 3)[..., 0]
    wrapped = s - np.floor(s)
    reference, _ = np.histogramdd(wrapped, bins=(6, 4, 3), range=[(0, 1)] * 3)
    np.testing.assert_array_equal(counts, reference)
    # and through the labelled layer: count = density * voxel volume, to the last bits
    ds = points()
    dens = fields.number_density(ds, along=("x", "y"), bins={"x": 6, "y": 4}, kernel="heaviside")
    frac = np.einsum("tij,tcj->tci", np.linalg.inv(ds["cell"].values),
                     ds["contact_point"].values - ds["origin"].values[:, None])
    for t in range(ds.sizes["time"]):
        f = frac[t][ds["active"].values[t]] % 1.0
        ref, _ = np.histogramdd(f[:, :2], bins=(6, 4), range=[(0, 1)] * 2)
        np.testing.assert_allclose(dens.isel(time=t) * voxel_volume(ds, 24)[t], ref, rtol=4e-16, atol=0)


@settings(max_examples=25, deadline=None)
@given(shift=st.integers(-3, 3), n=st.integers(4, 12), width=st.floats(0.02, 0.3),
       kernel=st.sampled_from(["lucy", "gaussian"]))
def test_a_voxel_shift_of_every_point_rolls_the_periodic_field(shift, n, width, kernel):
    rng = np.random.default_rng(n)
    s = rng.uniform(0, 1, size=(50, 1))
    v = rng.normal(size=(50, 1))
    a = cg.deposit(s, v, (n,), kernel, (width,), ("periodic",))
    b = cg.deposit(s + shift / n, v, (n,), kernel, (width,), ("periodic",))
    np.testing.assert_allclose(np.roll(a, shift, axis=0), b, rtol=1e-9, atol=1e-12 * np.abs(v).sum())


def test_a_field_does_not_change_when_points_jump_by_a_cell_vector():
    ds = points(spread=(0.0, 1.0))
    jumped = ds.copy()
    jumped["contact_point"] = ds["contact_point"] + ds["cell"].isel(j=1).rename(i="i")  # + a_y
    a = fields.number_density(ds, along=("x", "y"), bins=5, width=0.2)
    b = fields.number_density(jumped, along=("x", "y"), bins=5, width=0.2)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * float(a.max()))


def test_the_fabric_density_integrates_to_fabric_tensor_on_the_embedded_sheared_sample():
    ds = fabric.data.load_sample()
    assert float(ds["cell"].sel(i="x", j="y")[-1]) > 0  # sheared: triclinic
    for kernel in cg.KERNELS:
        dens = fields.fabric_density(ds, along=("x", "y"), bins=5, kernel=kernel, width=2e-3)
        F = integral(dens, ds, ("x", "y")) / ds["active"].sum("contact")
        np.testing.assert_allclose(F, tensors.fabric_tensor(ds), rtol=1e-12, atol=1e-15)
    local = fields.fabric_field(ds, along="y", bins=4, width=2e-3)
    np.testing.assert_allclose(np.trace(local.values, axis1=-2, axis2=-1), 1.0, rtol=1e-12)


def test_fields_are_lazy_and_equal_the_eager_ones():
    ds = fabric.data.load_sample()
    out = fabric.decompose(ds, motions=["sliding", "rolling_1", "rolling_3", "twisting"])
    lazy = out.chunk({"time": 7, "contact": 200})
    grid = dict(along="y", bins=6, width=1.5e-3, moving=True)

    def every_field(data):
        return {
            "n": fields.number_density(data, **grid),
            "z": fields.coordination_field(data, **grid),
            "fabric": fields.fabric_field(data, **grid),
            "motions": fields.motion_fields(data, **grid),
            "fractions": fields.class_fractions(data, relative_to=None, threshold=1e-5, grid=grid),
            "directions": fields.rolling_direction_tensor(data, **grid),
            "branch": fields.branch_coarse_grain(data, "overlap", **grid),
        }

    with raise_if_dask_computes():
        built = every_field(lazy)
    assert all(v.chunks is not None for v in built.values())
    eager = every_field(out)
    for k in built:
        xr.testing.assert_allclose(built[k].compute(), eager[k], rtol=1e-12)
    assert set(eager["motions"]) == {"mean_abs_sliding", "mean_abs_rolling_1", "mean_abs_rolling_3",
                                     "mean_abs_twisting"}
    assert eager["motions"]["mean_abs_sliding"].attrs["units"] == "m s-1"


def test_fractions_sum_to_one_and_are_nan_without_contacts():
    ds = points(spread=(0.0, 0.5), n=300)  # nothing in the upper half of y (heaviside: no spill)
    ds["sliding"] = ds["velocity_p"].assign_attrs(units="m s-1")
    ds["rolling_3"] = ds["velocity_q"].assign_attrs(units="m s-1")
    frac = fields.class_fractions(ds, relative_to=None, threshold=1e-4,
                                  grid=dict(along="y", bins=4, kernel="heaviside"))
    assert frac.dims == ("time", "y", "motion")
    total = frac.sum("motion", skipna=False)
    np.testing.assert_allclose(total.isel(y=[0, 1]), 1.0, rtol=1e-12)
    assert bool(frac.isel(y=[2, 3]).isnull().all())


def test_coordination_field_averages_to_the_coordination_number_in_a_uniform_box():
    # one snapshot of the embedded sample, one voxel: Z = 2 N_c / N_p exactly
    ds = fabric.data.load_sample().isel(time=[0, -1])
    z = fields.coordination_field(ds, along="y", bins=1, kernel="heaviside")
    np.testing.assert_allclose(z.isel(y=0), tensors.coordination_number(ds), rtol=1e-12)


def test_yade_walls_need_a_box_and_then_conserve_with_their_wall_contacts():
    from fabric.io import read_yade

    ds = read_yade(os.path.join(HERE, "data", "yade", "walls", "walls_*.npz"))
    with pytest.raises(ContractError, match="box="):
        fields.number_density(ds)
    box = {"x": (-0.0043, 0.0083), "y": (-0.0043, 0.0083), "z": (0.0, 0.008)}
    assert not bool(ds["periodic"].any())
    dens = fields.number_density(ds, along="z", bins=8, width=1e-3, box=box)
    vol = np.prod([hi - lo for lo, hi in box.values()]) / 8
    np.testing.assert_allclose((dens * vol).sum("z"), ds["active"].sum("contact"), rtol=1e-12)
    assert "mirror" in dens.attrs["boundary"]


def test_mask_blanks_the_outside_and_moving_coordinates_follow_the_cell():
    ds = points()
    mask = xr.DataArray([True, True, False, True], dims="y")
    dens = fields.number_density(ds, along="y", bins=4, mask=mask, moving=True)
    assert bool(dens.isel(y=2).isnull().all()) and bool(dens.isel(y=[0, 1, 3]).notnull().all())
    # the planes s_y = const sit at n_y . o + s_y h_y; h_y = 1 / |row y of H^-1|
    hinv = np.linalg.inv(ds["cell"].values)
    h_y = 1 / np.linalg.norm(hinv[:, 1], axis=-1)
    n_y = hinv[:, 1] * h_y[:, None]
    expected = (n_y * ds["origin"].values).sum(-1)[:, None] + dens["y"].values * h_y[:, None]
    np.testing.assert_allclose(dens["y_position"], expected, rtol=1e-12)
    assert dens["y_position"].attrs["units"] == "m"


@pytest.mark.parametrize("bad, match", [
    (dict(along="w"), "along"), (dict(kernel="box"), "kernel"), (dict(width=-1.0), "width"),
    (dict(boundary="periodic"), "boundary"), (dict(bins=0), "bins"),
])
def test_bad_arguments_say_what_was_expected(bad, match):
    with pytest.raises(ValueError, match=match):
        fields.number_density(points(), **bad)


def test_width_scan_finds_the_plateau_between_noise_and_smoothing():
    from fabric.analyses.field_width import width_scan

    # one snapshot of 40 000 points whose density along y is 1 + 0.6 sin(2 pi s_y): noise at
    # small w, the sine flattened at large w, a plateau between
    rng = np.random.default_rng(3)
    s = rng.uniform(size=(200_000, 3))
    keep = rng.uniform(size=200_000) < (1 + 0.6 * np.sin(2 * np.pi * s[:, 1])) / 1.6
    s = s[keep][:40_000]
    ds = points(n_time=1, n=len(s))
    ds["contact_point"] = (("time", "contact", "i"), np.einsum("ij,cj->ci", ds["cell"].values[0], s)[None]
                           + ds["origin"].values[:, None])
    ds["active"][:] = True
    widths = np.geomspace(0.005, 0.4, 12)
    scan = width_scan(ds, fields.number_density, widths, along="y", bins=64, tolerance=0.1)
    assert scan["noise"].dims == ("width",) and bool((scan["noise"].diff("width") < 0).all())
    low, high = scan.attrs["plateau_low"], scan.attrs["plateau_high"]
    assert widths[0] < low < high < widths[-1]
    assert scan["resolution"].attrs["units"] == "m" and (scan["cpu_seconds"] >= 0).all()
    with pytest.raises(ValueError, match="widths"):
        width_scan(ds, fields.number_density, [0.1, 0.05, 0.2])


@settings(max_examples=30, deadline=None)
@given(kernel=st.sampled_from(cg.KERNELS), wall=st.sampled_from(cg.BOUNDARIES[1:]),
       shape=st.tuples(st.integers(1, 9), st.integers(1, 9)), widths=st.tuples(st.floats(0.01, 0.3),
                                                                               st.floats(0.01, 0.3)),
       seed=st.integers(0, 2**16))
def test_the_numba_deposit_equals_the_numpy_reference(kernel, wall, shape, widths, seed):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-0.5, 1.5, size=(300, 2))
    v = rng.normal(size=(300, 3))
    args = (shape, kernel, widths, ("periodic", wall))
    np.testing.assert_allclose(cg.deposit(s, v, *args), deposit_reference(s, v, *args),
                               rtol=0, atol=1e-13 * np.abs(v).sum())


def test_one_voxel_fields_are_the_whole_cell_analyses():
    # with a single voxel the local fabric, its anisotropy and the mean |sliding| are the
    # cell's: tensors.fabric_tensor / anisotropy and the contact mean
    out = fabric.decompose(fabric.data.load_sample(), motions=["sliding"])
    grid = dict(along="y", bins=1, kernel="heaviside")
    F = fields.fabric_field(out, **grid).isel(y=0, drop=True)
    np.testing.assert_allclose(F, tensors.fabric_tensor(out), rtol=1e-12)
    a = fields.fabric_anisotropy(out, **grid).isel(y=0, drop=True)
    np.testing.assert_allclose(a, tensors.anisotropy(tensors.fabric_tensor(out)), rtol=1e-10)
    s = fields.motion_fields(out, ["sliding"], **grid)["mean_abs_sliding"].isel(y=0, drop=True)
    mag = np.linalg.norm(out["sliding"].values, axis=-1)
    np.testing.assert_allclose(s, np.nanmean(np.where(out["active"].values, mag, np.nan), axis=1), rtol=1e-12)


def test_magnitudes_and_outer_products_formed_in_the_kernel_equal_the_precomputed_ones():
    ds = points(planar=False)
    ds["sliding"] = ds["velocity_p"].assign_attrs(units="m s-1")
    grid = dict(along=("x", "y"), bins=4, width=0.2)
    both = fields.coarse_grain(ds, {"s": fields.Magnitude("sliding"), "nv": ("normal", "sliding")}, **grid)
    s = fields.coarse_grain(ds, np.sqrt((ds["sliding"] ** 2).sum("i")).assign_attrs(units="m s-1"), **grid)
    nv = fields.coarse_grain(ds, (ds["normal"] * ds["sliding"].rename(i="j")).assign_attrs(units="m s-1"), **grid)
    np.testing.assert_allclose(both["s"], s, rtol=1e-12)
    np.testing.assert_allclose(both["nv"], nv.transpose(*both["nv"].dims), rtol=1e-12, atol=1e-12 * float(abs(nv).max()))
    assert both["s"].attrs["units"] == "m s-1 m-3" and both["nv"].dims[-2:] == ("i", "j")


@pytest.mark.parametrize("kernel", ["lucy", "gaussian"])
def test_branch_lines_conserve_across_the_boundary_of_a_sheared_cell(kernel):
    ds = points(spread=(-0.1, 1.1))
    ds["arm_p"] = ds["arm_p"] * 100.0  # branches of ~0.1-1 cell: many cross the boundary
    ds["arm_q"] = ds["arm_q"] * 100.0
    q = ds["radius_p"].where(ds["active"]).assign_attrs(units="m")
    dens = fields.branch_coarse_grain(ds.assign(quantity=q), "quantity", along=("x", "y"), bins=5,
                                      kernel=kernel, width=0.1)
    np.testing.assert_allclose(integral(dens, ds, ("x", "y")), q.sum("contact"), rtol=1e-12)
    assert "Gauss-Legendre" in dens.attrs["branch"]


def test_a_branch_of_zero_length_is_the_point_and_a_long_one_spreads_by_length():
    ds = points(n_time=1, n=1)
    ds["active"][:] = True
    ds["arm_p"][:] = 0.0
    ds["arm_q"][:] = 0.0
    grid = dict(along="y", bins=4, width=0.1)
    np.testing.assert_allclose(fields.branch_coarse_grain(ds, None, **grid), fields.number_density(ds, **grid),
                               rtol=1e-12)
    # one branch from s_y = 0.1 to 0.6 in a cube: 0.15, 0.25, 0.1 of its length in voxels 0-2
    cube = points(cell=np.eye(3), n_time=1, n=1)
    cube["cell"][:] = np.eye(3)
    cube["origin"][:] = 0.0
    cube["active"][:] = True
    cube["contact_point"][:] = [[[0.5, 0.6, 0.5]]]
    cube["arm_p"][:] = [[[0.0, 0.5, 0.0]]]  # x_p = contact point - arm_p: s_y = 0.1
    cube["arm_q"][:] = 0.0
    line = fields.branch_coarse_grain(cube, None, nodes=200, along="y", bins=4, kernel="heaviside")
    # Gauss-Legendre samples the segment: off by at most the largest node weight (< 0.008)
    np.testing.assert_allclose(line.isel(time=0) * 0.25, [0.3, 0.5, 0.2, 0.0], atol=0.008)


def test_block_kernel_takes_vectors_as_read_and_spreads_a_symmetric_product_once():
    # vectors passed as a sequence (not joined) give the joined array's densities bit for
    # bit, and n_i n_j, spread once for i <= j and copied, equals n_j n_i exactly; each
    # column is checked against its own product spread alone.
    rng = np.random.default_rng(3)
    n_t, n_c = 3, 200
    mask = rng.uniform(size=(n_t, n_c)) < 0.8
    pos = rng.uniform(size=(n_t, n_c, 3)) @ SHEARED.T
    cell = np.broadcast_to(SHEARED, (n_t, 3, 3)).copy()
    origin = np.zeros((n_t, 3))
    a, b = rng.normal(size=(n_t, n_c, 3)), rng.normal(size=(n_t, n_c, 3))
    a[0, 5] = np.nan  # a NaN quantity does not count
    recipe = np.array([(0, 0, 0)] + [(2, i, j) for i in range(3) for j in range(3)] + [(3, 3, 6)])
    grid = (mask, pos, cell, origin, [1, 2], (7, 5), "lucy", np.full((n_t, 2), 0.2), ["periodic", "periodic"])
    joined = cg.deposit_snapshots(*grid, vectors=np.concatenate([a, b], axis=-1), recipe=recipe)
    apart = cg.deposit_snapshots(*grid, vectors=[a, b], recipe=recipe)
    assert np.array_equal(joined, apart)
    nn = apart[..., 1:10].reshape(n_t, 7, 5, 3, 3)
    assert np.array_equal(nn, np.swapaxes(nn, -1, -2))
    for q in range(recipe.shape[0]):
        alone = cg.deposit_snapshots(*grid, vectors=[a, b], recipe=recipe[q:q + 1])
        assert np.array_equal(alone[..., 0], apart[..., q])
