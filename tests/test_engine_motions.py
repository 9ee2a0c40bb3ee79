"""The engines' rolling motions (fabric.engine_motions) beside Kuhn and Bagi's types."""

from __future__ import annotations

import glob
import gzip
from pathlib import Path

import dask.array
import numpy as np
import pytest
import xarray as xr

import fabric
import fabric.data
from fabric.engine_motions import ATTRS, engine_motions
from fabric.kinematics import engines as kern
from fabric.kinematics.vectors import cross, dot, spin_cross
from fabric.synthetic import random_contacts

from . import raise_if_dask_computes

DATA = Path(__file__).parent / "data"
ALL_VARIABLES = ("rolling_lammps", "rolling_mercurydpm", "rolling_liggghts", "bending_yade", "twist_yade")
RATES = ("rolling_lammps", "rolling_mercurydpm", "rolling_liggghts")


def _without_sliding(ds: xr.Dataset) -> xr.Dataset:
    """The same contacts with q's velocity chosen so that the contact deformation is normal."""
    planar = ds.sizes["i"] == 2
    wp = ds.spin_p.values
    wq = ds.spin_q.values
    n = ds.normal.values
    material_p = ds.velocity_p.values + spin_cross(wp, ds.arm_p.values)
    spin_arm_q = spin_cross(wq, ds.arm_q.values)
    normal_rate = np.random.default_rng(1).normal(size=n.shape[:-1])[..., None] * 1e-3
    vq = material_p - spin_arm_q + normal_rate * n
    out = ds.copy()
    out["velocity_q"] = (ds.velocity_q.dims, vq)
    assert planar == (out.sizes["i"] == 2)
    return out


def _numpy(ds, **kw):
    return fabric.decompose(ds, motions=["sliding", "rolling_1", "rolling_3"] + ([] if ds.sizes["i"] == 2 else ["twisting"]),
                            backend="numpy", **kw)


# ------------------------------------------------------------------- exact identities


@pytest.mark.parametrize("planar", [False, True])
def test_lammps_equals_rolling_3_for_spheres_without_sliding(planar):
    ds = _without_sliding(random_contacts(3, 200, planar=planar, seed=2, max_radius_ratio=50))
    out = engine_motions(_numpy(ds, effective_radii=False), ["lammps"])
    assert float(abs(out.sliding).max()) < 1e-15 * float(abs(ds.velocity_q).max()) * 10
    scale = float(abs(out.rolling_3).max())
    np.testing.assert_allclose(out.rolling_lammps, out.rolling_3, rtol=0, atol=1e-13 * scale)


@pytest.mark.parametrize("planar", [False, True])
def test_rolling_3_minus_lammps_is_kuhn_bagis_sliding_term(planar):
    """rolling_3 = (1 - overlap/(R^p+R^q)) rolling_lammps + (R^p - R^q)/(2 (R^p + R^q)) v_t."""
    ds = random_contacts(3, 200, planar=planar, seed=3, max_radius_ratio=20, overlap_fraction=0.02)
    rp, rq = ds.radius_p, ds.radius_q
    spread = (rp - rq) / (2 * (rp + rq))
    for effective, factor in ((False, 1.0), (True, 1 - ds.overlap / (rp + rq))):
        out = engine_motions(_numpy(ds, effective_radii=effective), ["lammps"])
        expected = factor * out.rolling_lammps + spread * out.sliding
        scale = float(abs(out.rolling_3).max())
        np.testing.assert_allclose(out.rolling_3, expected.transpose(*out.rolling_3.dims), rtol=0, atol=1e-13 * scale)


def test_mercurydpm_is_twice_lammps():
    out = engine_motions(random_contacts(3, 100, seed=4), ["lammps", "mercurydpm"])
    np.testing.assert_array_equal(out.rolling_mercurydpm, 2 * out.rolling_lammps)


@pytest.mark.parametrize("planar", [False, True])
def test_liggghts_equals_rolling_1(planar):
    ds = random_contacts(3, 100, planar=planar, seed=5)
    out = engine_motions(_numpy(ds), ["liggghts"])
    np.testing.assert_array_equal(out.rolling_liggghts, out.rolling_1)


@pytest.mark.parametrize("planar", [False, True])
def test_yade_step_increments_are_dt_times_rolling_1_and_twisting(planar):
    ds = random_contacts(3, 100, planar=planar, seed=6)
    dt = 2.07e-6
    out = engine_motions(_numpy(ds), ["yade"], yade="step", time_step=dt)
    np.testing.assert_allclose(out.bending_yade, dt * out.rolling_1, rtol=1e-15, atol=0)
    assert out.bending_yade.attrs["units"] == "rad" and out.bending_yade.attrs["kind"] == "increment"
    if planar:
        assert "twist_yade" not in out
    else:
        np.testing.assert_allclose(out.twist_yade, dt * out.twisting, rtol=1e-15, atol=0)
    # the time step may also come from the dataset
    ds.attrs["time_step"] = dt
    again = engine_motions(ds, ["yade"], yade="step")
    np.testing.assert_allclose(again.bending_yade, out.bending_yade, rtol=1e-15)


def test_wall_effective_radius_is_the_particle_radius():
    assert kern.effective_radius(np.array(2.0), np.array(np.inf)) == 2.0
    assert np.isnan(kern.effective_radius(np.array(np.inf), np.array(np.inf)))
    w = np.array([[0.0, 0.0, 3.0]])
    n = np.array([[1.0, 0.0, 0.0]])
    v = kern.lammps_rolling(np.zeros((1, 3)), w, n, np.array([2.0]), np.array([np.inf]))
    np.testing.assert_array_equal(v, 2.0 * cross(w, n))


# --------------------------------------------------------- YADE increments over intervals


def test_interval_increment_converges_to_the_step_sum_on_a_smooth_history():
    """Trapezoid over an interval h vs the sum of per-step increments (step dt << h): O(h^2)."""
    dt = 1e-6
    steps = np.arange(0, 4097) * dt
    rng = np.random.default_rng(7)
    a, b, c = (rng.normal(size=3) for _ in range(3))
    omega = 2 * np.pi * 50.0
    spin_q = a + b * np.sin(omega * steps)[:, None] + c * (steps[:, None] / steps[-1]) ** 2
    spin_p = np.zeros_like(spin_q)
    angle = 0.3 * steps / steps[-1]
    normal = np.stack([np.cos(angle), np.sin(angle), 0 * angle], -1)
    per_step, _ = kern.yade_increments(spin_p, spin_q, normal, dt)
    errors = []
    for h in (1024, 512, 256):
        exact = np.add.reduceat(per_step[1:], np.arange(0, 4096, h))  # steps (k h, (k+1) h]
        rate = kern.liggghts_rolling(spin_p[::h], spin_q[::h], normal[::h])
        estimate = kern.trapezoid_increment(rate[:-1], rate[1:], h * dt)
        errors.append(np.abs(estimate - exact).max() / np.abs(exact).max())
    assert errors[0] > errors[1] > errors[2]
    assert errors[0] / errors[1] > 3 and errors[1] / errors[2] > 3  # second order
    assert errors[2] < 1e-2


@pytest.mark.skipif(not (DATA / "yade" / "dense").is_dir(), reason="dense YADE fixture not present")
def test_yade_dense_fixture_interval_increments_approach_the_engines_step_sums():
    """Every-step YADE history: YADE's own per-step increments, summed, against the
    interval increments of the sub-sampled history. The relative spins oscillate at the
    scale of a few steps here, so the trapezoid rule is only good to ~10% even over 1-2
    steps and degrades quickly with longer intervals: the numbers are pinned."""
    files = sorted(glob.glob(str(DATA / "yade" / "dense" / "*.npz")))
    dt = float(np.load(files[0])["dt"])
    ds = fabric.io.read_yade(files)
    step = engine_motions(ds, ["yade"], yade="step", time_step=dt)
    np.testing.assert_allclose(np.diff(ds.time.values), dt, rtol=1e-9)
    summed = step.bending_yade.fillna(0).cumsum("time")
    errors = {}
    for m in (2, 8, 16):
        sub = ds.isel(time=slice(0, None, m))
        estimate = engine_motions(sub, ["yade"]).bending_yade.isel(time=slice(1, None)).values
        exact = summed.isel(time=slice(0, None, m)).diff("time").values
        ok = np.isfinite(estimate).all(-1) & sub.active.values[1:] & sub.active.values[:-1]
        errors[m] = np.abs(estimate - exact)[ok].sum() / np.abs(exact)[ok].sum()
    assert errors[2] < 0.12
    assert errors[2] < errors[8] < errors[16]


def _yade_sample_moments(ds):
    """momentBending (on id2 = q) from the sample's npz files, laid out on ds's contacts."""
    files = sorted(glob.glob(str(fabric.data.sample_path() / "*.npz")))
    column = {(int(p), int(q)): c for c, (p, q) in enumerate(zip(ds.p.values, ds.q.values))}
    moments = np.full(ds.normal.shape, np.nan)
    for t, f in enumerate(files):
        with np.load(f) as z:
            if "momentBending" not in z.files:
                pytest.skip("the sample has no momentBending")
            for k, (a, b) in enumerate(zip(z["id1"], z["id2"])):
                sign = 1.0 if a < b else -1.0  # a moment on id2 becomes one on q
                moments[t, column[(min(a, b), max(a, b))]] = sign * z["momentBending"][k]
    return moments


def test_yade_recorded_bending_moments_oppose_the_bending_increments():
    """YADE's moment_bending on id2 accumulates -k_r times the bending increments: with the
    right sign convention it points against them (most contacts are at the plastic limit,
    where the moment keeps the direction of the recent increments)."""
    ds = fabric.data.load_sample()
    out = engine_motions(ds, ["yade"])
    moments = _yade_sample_moments(ds)
    bending = out.bending_yade.values
    cosine = dot(moments, bending) / np.linalg.norm(moments, axis=-1) / np.linalg.norm(bending, axis=-1)
    cosine = cosine[np.isfinite(cosine)]
    assert cosine.size > 5000
    assert np.median(cosine) < -0.9
    assert np.mean(cosine < 0) > 0.8


@pytest.mark.skipif(not (DATA / "lammps" / "series").is_dir(), reason="LAMMPS fixture not present")
def test_lammps_dumped_rolling_force_opposes_rolling_lammps():
    """pair/local p5-p7 (the rolling spring-dashpot force, -k xi - gamma v_rl, capped)
    against rolling_lammps on the same contacts; the force needs no flip under i <-> j."""
    series = DATA / "lammps" / "series"
    ds = fabric.io.read_lammps(atoms=str(series / "atoms_*.dump.gz"), contacts=str(series / "pairs_*.dump.gz"),
                               dt=2e-6, time_origin=0.08).isel(time=slice(0, None, 6))
    out = engine_motions(ds, ["lammps"])
    column = {(int(p), int(q)): c for c, (p, q) in enumerate(zip(ds.p.values, ds.q.values))}
    force = np.full(ds.normal.shape, np.nan)
    for t, step in enumerate(ds.step.values):
        with gzip.open(series / f"pairs_{int(step)}.dump.gz", "rt") as f:
            rows = np.loadtxt(f.readlines()[9:], ndmin=2)
        for row in rows:
            i, j = int(row[0]), int(row[1])
            force[t, column[(min(i, j), max(i, j))]] = row[11:14]
    rolling = out.rolling_lammps.values
    cosine = dot(force, rolling) / np.linalg.norm(force, axis=-1) / np.linalg.norm(rolling, axis=-1)
    cosine = cosine[np.isfinite(cosine)]
    assert cosine.size > 1500
    assert np.median(cosine) < -0.8
    assert np.mean(cosine < 0) > 0.8


# ------------------------------------------------------- objectivity and relabelling


@pytest.mark.parametrize("planar", [False, True])
def test_an_observer_spin_leaves_every_engine_motion_unchanged(planar):
    ds = random_contacts(3, 150, planar=planar, seed=8, max_radius_ratio=30)
    rng = np.random.default_rng(9)
    observer = rng.normal(size=() if planar else (3,)) * 5.0
    moved = ds.copy()
    spin_dims = ds.spin_p.dims
    moved["spin_p"] = (spin_dims, ds.spin_p.values + observer)
    moved["spin_q"] = (spin_dims, ds.spin_q.values + observer)
    before = engine_motions(ds)
    after = engine_motions(moved)
    for name in ALL_VARIABLES:
        if name in before:
            scale = float(abs(before[name]).max())
            np.testing.assert_allclose(after[name], before[name], rtol=0, atol=1e-12 * scale, err_msg=name)


@pytest.mark.parametrize("planar", [False, True])
def test_relabelling_p_and_q(planar):
    """p <-> q (spins and radii swapped, n -> -n): the two rolling velocities and the twist
    component are invariant; the relative spins (LIGGGHTS, YADE bending) change sign."""
    ds = random_contacts(3, 150, planar=planar, seed=10, max_radius_ratio=30)
    swapped = ds.copy()
    for a, b in (("spin_p", "spin_q"), ("radius_p", "radius_q")):
        swapped[a], swapped[b] = ds[b], ds[a]
    swapped["normal"] = -ds.normal
    one, other = engine_motions(ds), engine_motions(swapped)
    signs = {"rolling_lammps": 1, "rolling_mercurydpm": 1, "rolling_liggghts": -1, "bending_yade": -1, "twist_yade": 1}
    for name, sign in signs.items():
        if name in one:
            scale = float(abs(one[name]).max())
            np.testing.assert_allclose(other[name], sign * one[name], rtol=0, atol=1e-13 * scale, err_msg=name)


def test_lammps_labelling_either_way_gives_rolling_lammps():
    """LAMMPS's own formula, R_eff (w_i - w_j) x (x_i - x_j)/|.|, with i = p or i = q."""
    ds = random_contacts(2, 50, seed=11)
    out = engine_motions(ds, ["lammps"])
    wp, wq, n = ds.spin_p.values, ds.spin_q.values, ds.normal.values
    reff = (ds.radius_p * ds.radius_q / (ds.radius_p + ds.radius_q)).values[..., None]
    as_i_p = reff * cross(wp - wq, -n)  # i = p: n_x = (x_p - x_q)/|.| = -n
    as_i_q = reff * cross(wq - wp, n)
    np.testing.assert_allclose(as_i_p, out.rolling_lammps, rtol=1e-14)
    np.testing.assert_allclose(as_i_q, out.rolling_lammps, rtol=1e-14)


# ----------------------------------------------------------------- laziness, metadata


@pytest.mark.parametrize("planar", [False, True])
def test_lazy_on_dask_and_equal_to_eager(planar):
    ds = random_contacts(6, 80, planar=planar, seed=12)
    lazy_in = ds.chunk({"time": 2, "contact": 30})
    with raise_if_dask_computes():
        lazy = engine_motions(lazy_in)
    eager = engine_motions(ds)
    for name in ALL_VARIABLES:
        if name in eager:
            assert isinstance(lazy[name].data, dask.array.Array), name
            assert lazy[name].dims == eager[name].dims
            assert lazy[name].chunks[:2] == ((2, 2, 2), (30, 30, 20)), name
            np.testing.assert_allclose(lazy[name].values, eager[name].values, rtol=1e-15, atol=0, equal_nan=True)


def test_dims_attrs_and_2d_shapes():
    out3 = engine_motions(random_contacts(3, 20, seed=13))
    for name in ALL_VARIABLES:
        attrs = out3[name].attrs
        assert {"units", "long_name", "reference", "sign_convention", "kind"} <= set(attrs), name
        assert attrs["units"] == ATTRS[name]["units"]
    assert out3.rolling_lammps.dims == ("time", "contact", "i")
    assert out3.twist_yade.dims == ("time", "contact")
    assert "trapezoid" in out3.bending_yade.attrs["increment"]
    assert np.isnan(out3.bending_yade.isel(time=0)).all()
    out2 = engine_motions(random_contacts(3, 20, planar=True, seed=13))
    assert out2.rolling_lammps.dims == ("time", "contact", "i") and out2.sizes["i"] == 2
    assert out2.rolling_liggghts.dims == ("time", "contact")
    assert out2.bending_yade.dims == ("time", "contact")
    assert "twist_yade" not in out2


def test_errors():
    ds = random_contacts(2, 10, seed=14)
    with pytest.raises(ValueError, match="unknown engines"):
        engine_motions(ds, ["pfc"])
    with pytest.raises(ValueError, match="time step"):
        engine_motions(ds, ["yade"], yade="step")
    with pytest.raises(ValueError, match="yade must be"):
        engine_motions(ds, ["yade"], yade="total")
    with pytest.raises(fabric.ContractError):
        engine_motions(ds.drop_vars("radius_q"), ["lammps"])
    # LIGGGHTS and YADE need no radii
    assert "rolling_liggghts" in engine_motions(ds.drop_vars(["radius_p", "radius_q"]), ["liggghts"])


def test_engine_names_are_case_insensitive_and_a_string_is_one_engine():
    out = engine_motions(random_contacts(2, 10, seed=15), "LAMMPS")
    assert "rolling_lammps" in out and "rolling_liggghts" not in out
