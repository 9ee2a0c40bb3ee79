"""YADE clumps as rigid bodies, and orientations (``tests/data/yade/clumps``).

The fixture (``fixtures/yade/clumps_shear.py``, YADE 2023.02a): 40 clumps of 2, 3 or 4
overlapping spheres in a periodic cell, compressed and then sheared; recorder version 3
(``ori`` in "full"). Tolerances: the snapshots are float64, so what is left is the rounding
of the few float64 operations YADE and the reader each do: a few units of 2.2e-16 of the
largest term of a sum (the bounds below, per contact).
"""

import glob
import os
import shutil

import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import fabric
from fabric.checks import FabricWarning
from fabric.io import iter_yade, read_yade
from fabric.kinematics import move_reference

from .rigid_body_checks import (EPS, assert_numba_equals_numpy, assert_only_table_1_dependent_motions_move,
                                norm, relative_velocity)
from .strategies import vectors

DATA = os.path.join(os.path.dirname(__file__), "data", "yade", "clumps")
PATTERN = os.path.join(DATA, "*.npz")


@pytest.fixture(scope="module")
def raw():
    return [dict(np.load(f)) for f in sorted(glob.glob(PATTERN))]


@pytest.fixture(scope="module")
def clumps():
    return read_yade(PATTERN, arms="contact_point")


def test_fixture_has_clumps_of_2_to_4_spheres_and_no_contacts_inside_one(raw):
    for d in raw:
        assert int(d["recorderVersion"]) == 3 and "ori" in d
        member = d["clumpId"] >= 0
        clump_ids, sizes = np.unique(d["clumpId"][member], return_counts=True)
        assert len(clump_ids) == 40 and set(sizes) == {2, 3, 4}
        assert (d["kind"][np.searchsorted(d["id"], clump_ids)] == 4).all()
        assert (d["kind"][member] == 0).all()
        clump = dict(zip(d["id"].tolist(), d["clumpId"].tolist()))
        # YADE's collider makes no interaction between members of one clump (verified here)
        assert not any(clump[a] == clump[b] for a, b in zip(d["id1"].tolist(), d["id2"].tolist()))
        assert len(d["id1"]) > 150


def test_quaternions_are_scalar_first_and_rotate_body_to_lab(raw):
    """R(q)^T (x_member - x_clump) is the member's fixed body-frame offset at every snapshot,
    with q read as (w, x, y, z) and R the active rotation; the clumps turn meanwhile."""
    first = raw[0]
    member = first["clumpId"] >= 0
    offsets, turned = [], []
    for d in raw:
        q = d["ori"]
        assert np.abs(norm(q) - 1).max() < 4 * EPS
        rot = Rotation.from_quat(q[d["clumpId"][member]], scalar_first=True)
        offsets.append(rot.inv().apply(d["pos"][member] - d["pos"][d["clumpId"][member]]))
        clumps = d["kind"] == 4
        turned.append((Rotation.from_quat(d["ori"][clumps], scalar_first=True)
                       * Rotation.from_quat(first["ori"][clumps], scalar_first=True).inv()).magnitude())
    size = float(np.abs(first["pos"]).max())
    assert np.abs(np.array(offsets) - offsets[0]).max() < 16 * EPS * size
    assert np.max(turned) > 0.01  # rad: the test would see a wrong convention
    # the other readings are not constant
    for wrong in (lambda q: Rotation.from_quat(q, scalar_first=False),
                  lambda q: Rotation.from_quat(q, scalar_first=True).inv()):
        off = [wrong(d["ori"][d["clumpId"][member]]).inv().apply(d["pos"][member] - d["pos"][d["clumpId"][member]])
               for d in (raw[0], raw[-1])]
        assert np.abs(off[1] - off[0]).max() > 1e-6 * size


def test_orientation_in_the_contract(clumps):
    fabric.validate(clumps)
    spec = fabric.schema.VARIABLES["orientation"]
    assert clumps["orientation"].dims == spec.dims == ("time", "particle", "quaternion")
    assert tuple(clumps["quaternion"].values) == ("w", "x", "y", "z")
    assert "scalar first" in clumps["orientation"].attrs["convention"]
    raw0 = np.load(sorted(glob.glob(PATTERN))[0])
    at = np.searchsorted(raw0["id"], clumps["particle"].values)
    np.testing.assert_array_equal(clumps["orientation"].values[0], raw0["ori"][at])


@pytest.mark.parametrize("name", ["walls", "servo"])
def test_older_recorder_versions_read_without_orientation(name):
    ds = read_yade(os.path.join(os.path.dirname(DATA), name, "*.npz"))
    assert int(np.load(sorted(glob.glob(os.path.join(os.path.dirname(DATA), name, "*.npz")))[0])["recorderVersion"]) < 3
    assert "orientation" not in ds and "body_p" not in ds.coords


def test_contacts_are_between_bodies_measured_at_their_centres_of_mass(clumps, raw):
    ds = clumps
    clump_of = dict(zip(raw[0]["id"].tolist(), raw[0]["clumpId"].tolist()))
    np.testing.assert_array_equal(ds["body_p"].values, [clump_of[int(p)] for p in ds["p"].values])
    np.testing.assert_array_equal(ds["body_q"].values, [clump_of[int(q)] for q in ds["q"].values])
    assert (ds["body_p"] != ds["body_q"]).all()
    # two clumps touch at more than one point at once: one contact per pair of member spheres
    pairs = list(zip(ds["body_p"].values.tolist(), ds["body_q"].values.tolist()))
    assert len(set(pairs)) < len(pairs)
    centre = ds["clump_position"].sel(clump=ds["body_p"])
    image = xr.dot(ds["cell"], ds["image"].rename(i="j"), dim="j")
    centre_q = ds["clump_position"].sel(clump=ds["body_q"]) + image
    active = ds["active"].values
    # arms from the centres of mass to YADE's contact point, not along the normal
    for arm, x in (("arm_p", centre), ("arm_q", centre_q)):
        point = (x + ds[arm]).transpose(*ds["contact_point"].dims)
        err = norm((point - ds["contact_point"]).values)[active]
        assert err.max() < 8 * EPS * float(np.abs(ds["position"]).max() + np.abs(image).max())
        along = np.abs((ds[arm] * ds["normal"]).sum("i")) / np.sqrt((ds[arm] ** 2).sum("i"))
        assert float(along.where(ds["active"]).min()) < 0.9
    # the bodies' velocities and spins; the radii the member spheres'
    np.testing.assert_array_equal(ds["spin_p"].values[active],
                                  ds["clump_spin"].sel(clump=ds["body_p"]).transpose(*ds["spin_p"].dims).values[active])
    vp = ds["clump_velocity"].sel(clump=ds["body_p"]).transpose(*ds["velocity_p"].dims).values[active]
    assert np.abs(ds["velocity_p"].values[active] - vp).max() < 8 * EPS * float(
        np.abs(ds["velocity"]).max() + np.abs(ds["spin"]).max() * np.abs(ds["position"]).max())
    radius = ds["radius"].sel(particle=ds["p"]).transpose(*ds["radius_p"].dims)
    np.testing.assert_array_equal(ds["radius_p"].values[active], radius.values[active])


def test_members_move_rigidly_with_their_clumps(clumps):
    """The spheres' own velocities (YADE's, particle variables) are the clumps' rigid motion."""
    ds = clumps
    member = ds["body"] != ds["particle"]
    c = ds["body"].where(member, drop=True).astype(int)
    m = ds.sel(particle=c["particle"])
    rigid = ds["clump_velocity"].sel(clump=c) + xr.apply_ufunc(
        np.cross, ds["clump_spin"].sel(clump=c), m["position"] - ds["clump_position"].sel(clump=c),
        input_core_dims=[["i"], ["i"]], output_core_dims=[["i"]])
    scale = float(np.abs(ds["velocity"]).max() + np.abs(ds["spin"]).max() * np.abs(ds["position"]).max())
    assert float(np.abs(rigid - m["velocity"]).max()) < 8 * EPS * scale
    np.testing.assert_array_equal(m["spin"].values, ds["clump_spin"].sel(clump=c).values)


def _relative_velocity(ds):
    v = {k: ds[k].values for k in ("velocity_p", "spin_p", "arm_p", "velocity_q", "spin_q", "arm_q")}
    rel = relative_velocity(ds)
    # every term of both sums, and the positions the arms are differences of (rounding eps |x|, times the spin)
    image_velocity = norm(xr.dot(ds["cell_rate"], ds["image"].fillna(0).rename(i="j"), dim="j")
                           .transpose("time", "contact", "i").values)
    size = (norm(v["velocity_p"]) + norm(v["velocity_q"]) + image_velocity
            + (norm(v["spin_p"]) + norm(v["spin_q"])) * (norm(v["arm_p"]) + norm(v["arm_q"])
                                                            + 2 * float(np.abs(ds["position"]).max())))
    return rel, 8 * EPS * size


def test_relative_velocity_at_yades_contact_point_is_incident_vel(clumps):
    rel, bound = _relative_velocity(clumps)
    yade = clumps["yade_incident_velocity"].values
    active = clumps["active"].values
    err = norm(rel - yade)[active]
    assert (err <= bound[active]).all(), (err / bound[active]).max()
    assert (err / norm(yade)[active]).max() < 1e-9  # issue 17's criterion
    crossing = (np.abs(clumps["image"].fillna(0)) > 0).any("i").values[active]
    assert crossing.sum() > 100  # periodic images are part of it


def test_numba_engine_and_general_curvature_agree_with_the_numpy_reference(clumps):
    assert_numba_equals_numpy(clumps)
    # the member sphere's curvature as a tensor (I - n n) / R, the general path
    plain = fabric.decompose(clumps, backend="numpy", effective_radii=False, motions=["rolling_3"])
    n = clumps["normal"]
    eye = xr.DataArray(np.eye(3), dims=("i", "j"))
    tensors = clumps.assign(**{
        f"curvature_{s}": (eye - n * n.rename(i="j")) / clumps[f"radius_{s}"] for s in ("p", "q")})
    general = fabric.decompose(tensors.drop_vars(["radius_p", "radius_q"]), geometry="curvature",
                               motions=["rolling_3"])
    scale = float(np.abs(plain["rolling_3"]).max())
    np.testing.assert_allclose(general["rolling_3"], plain["rolling_3"], rtol=0, atol=1e-12 * scale)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), size=st.floats(1e-4, 1e-2))
def test_only_type_2_rolling_depends_on_where_a_clumps_reference_point_is(clumps, seed, size):
    """Move every body's reference point by a random offset (up to ``size`` m): the motions
    independent of x^p, x^q in the paper's Table 1 do not change, Type 2 rolling and the
    rigid motion do (:func:`tests.rigid_body_checks.assert_only_table_1_dependent_motions_move`)."""
    assert_only_table_1_dependent_motions_move(clumps, seed, size)


@settings(max_examples=50, deadline=None)
@given(d=st.sampled_from([2, 3]), data=st.data())
def test_move_reference_keeps_the_material_velocity_at_the_contact_point(d, data):
    """v + w x r at the contact point is the same whichever reference point measures it; the
    new arm ends at the same point. 2D: the spin is a scalar z rate."""
    velocity, arm, offset = (data.draw(vectors(d)) for _ in range(3))
    spin = data.draw(vectors(3)) if d == 3 else np.float64(data.draw(st.floats(-1, 1)))
    new_arm, new_velocity = move_reference(velocity, spin, arm, offset)
    np.testing.assert_allclose(offset + new_arm, arm, rtol=0, atol=4 * EPS)
    np.testing.assert_allclose(fabric.kinematics.vectors.spin_cross(spin, new_arm) + new_velocity,
                               fabric.kinematics.vectors.spin_cross(spin, arm) + velocity, rtol=0, atol=16 * EPS)


def test_iter_yade_blocks_equal_read_yade(clumps):
    blocks = list(iter_yade(PATTERN, block=4, arms="contact_point"))
    assert len(blocks) == 4
    for block in blocks:
        part = clumps.sel(time=block["time"]).sel(contact=clumps["active"].sel(time=block["time"]).any("time"))
        for name in ("arm_p", "velocity_q", "orientation", "clump_position"):
            np.testing.assert_array_equal(block[name].values, part[name].values, err_msg=name)
        np.testing.assert_array_equal(block["body_q"].values, part["body_q"].values)


def test_an_interaction_inside_one_clump_is_dropped_with_a_warning(tmp_path, raw):
    path = sorted(glob.glob(PATTERN))[0]
    d = dict(raw[0])
    members = d["id"][d["clumpId"] == d["clumpId"][d["clumpId"] >= 0][0]]
    m = len(d["id1"])
    for key, value in list(d.items()):
        if np.ndim(value) and len(value) == m and key not in ("id", "kind", "clumpId", "pos", "vel", "angVel",
                                                               "ori", "radius", "dynamic"):
            d[key] = np.concatenate([value, value[:1]])
    d["id1"][-1], d["id2"][-1] = members[0], members[1]
    np.savez_compressed(tmp_path / "inside.npz", **d)
    shutil.copy(path, tmp_path / "plain.npz")
    with pytest.warns(FabricWarning, match="between members of one clump dropped"):
        ds = read_yade(tmp_path / "inside.npz")
    plain = read_yade(tmp_path / "plain.npz")
    assert ds.sizes["contact"] == plain.sizes["contact"]
    np.testing.assert_array_equal(ds["arm_p"].values, plain["arm_p"].values)


def test_a_sphere_changing_clump_is_an_error(tmp_path, raw):
    for k, d in enumerate((raw[0], raw[1])):
        d = dict(d)
        if k:
            d["clumpId"] = d["clumpId"].copy()
            first = int(np.flatnonzero(d["clumpId"] >= 0)[0])
            others = np.unique(d["clumpId"][d["clumpId"] >= 0])
            d["clumpId"][first] = others[others != d["clumpId"][first]][0]
        np.savez_compressed(tmp_path / f"snap_{k}.npz", **d)
    with pytest.raises(fabric.errors.YadeError, match=r"snap_1.npz: sphere \d+ belongs to clump \d+, in .*snap_0"):
        read_yade(tmp_path / "snap_*.npz")


def test_archive_keeps_orientations_and_bodies(tmp_path, clumps):
    path = tmp_path / "clumps.nc"
    fabric.io.to_archive(clumps, path)
    with fabric.io.open_archive(path) as back:
        for name in ("orientation", "clump_orientation", "clump_position", "arm_p", "velocity_q"):
            np.testing.assert_array_equal(back[name].values, clumps[name].values, err_msg=name)
        for name in ("body", "body_p", "body_q", "clump", "quaternion"):
            np.testing.assert_array_equal(back[name].values, clumps[name].values, err_msg=name)
        assert back["orientation"].attrs["convention"] == clumps["orientation"].attrs["convention"]


def test_the_spheres_collapse_of_type_2_rolling_is_refused_for_clumps(clumps):
    """rolling_2='spheres' reads |arm| as a radius: wrong for arms from a clump's centre."""
    out = fabric.decompose(clumps.isel(time=[0]))
    with pytest.raises(fabric.ContractError, match="body_p"):
        fabric.analyses.classify(out, rolling="rolling_2", rolling_2="spheres")
    assert fabric.analyses.classify(out, rolling="rolling_2", rolling_2="norm").notnull().any()
