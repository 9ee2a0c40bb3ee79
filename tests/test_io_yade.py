"""``fabric.io.read_yade`` on the real YADE fixtures (periodic simple shear, velGrad).

The fixtures were written inside YADE by ``fabric/io/yade_recorder.py``
(``fixtures/yade/``); these tests never run YADE.
"""

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import fabric
import fabric.io
from fabric.data import load_sample, sample_path

SHEAR = sample_path("yade-shear")
DENSE = Path(__file__).parent / "data" / "yade" / "dense"


@pytest.fixture(scope="module")
def shear():
    return load_sample()


@pytest.fixture(scope="module")
def raw():
    files = sorted(SHEAR.glob("*.npz"))
    return [dict(np.load(f)) for f in files]


def test_counts_and_values_match_the_raw_snapshots(shear, raw):
    assert shear.sizes["time"] == len(raw) == 20
    assert shear.sizes["particle"] == 150
    for t, d in enumerate(raw):
        assert int(shear["active"][t].sum()) == len(d["id1"])
        assert float(shear["time"][t]) == float(d["time"])
        assert int(shear["step"][t]) == int(d["iter"])
    d = raw[7]
    np.testing.assert_array_equal(shear["position"][7].values, d["pos"])
    np.testing.assert_array_equal(shear["spin"][7].values, d["angVel"])
    # a sampled contact: its pair, its overlap and its force
    k = 11
    a, b = int(d["id1"][k]), int(d["id2"][k])
    c = int(np.nonzero((shear.p.values == min(a, b)) & (shear.q.values == max(a, b)))[0][0])
    assert shear["active"][7, c]
    np.testing.assert_allclose(float(shear["overlap"][7, c]), d["penetrationDepth"][k], rtol=1e-9)
    sign = 1 if a < b else -1
    np.testing.assert_array_equal(shear["force_normal"][7, c].values, sign * d["normalForce"][k])


def test_passes_the_contract_and_decomposes(shear):
    fabric.validate(shear)
    out = fabric.decompose(shear)
    active = shear["active"]
    for m in fabric.ALL_MOTIONS:
        assert bool(out[m].where(active).notnull().any()), m
        assert bool(out[m].where(~active).isnull().all()), m


def test_normals_and_overlaps_agree_with_yade(shear, raw):
    for t in (0, 19):
        d = raw[t]
        index = {(int(p), int(q)): c for c, (p, q) in enumerate(zip(shear.p.values, shear.q.values))}
        cols = [index[(min(a, b), max(a, b))] for a, b in zip(d["id1"], d["id2"])]
        sign = np.where(d["id1"] < d["id2"], 1.0, -1.0)[:, None]
        np.testing.assert_allclose(shear["normal"][t, cols].values, sign * d["normal"], atol=1e-12)
        np.testing.assert_allclose(shear["overlap"][t, cols].values, d["penetrationDepth"], rtol=1e-8, atol=1e-15)


def test_relative_velocity_equals_yade_incident_velocity_across_the_boundary():
    """The deformation rate at YADE's contact point equals YADE's own exact ``incidentVel``,
    for contacts inside the cell and across its sheared boundary; without the cell's
    affine velocity at the image shift the crossing contacts are far off."""
    ds = fabric.io.read_yade(str(SHEAR / "*.npz"), arms="contact_point")
    out = fabric.decompose(ds, ["deformation"])
    crossing = (np.abs(ds["image"]).sum("i") > 0) & ds["active"]
    assert int(crossing.sum()) > 1000
    error = np.abs(out["deformation"] - ds["yade_incident_velocity"]).max("i")
    typical = float(np.abs(ds["yade_incident_velocity"]).mean())
    assert float(error.max()) < 1e-12 * typical * 1e3  # ~1e-17 m/s: machine precision
    # Leave the image velocity out: contacts across the boundary get a spurious velocity.
    wrong = fabric.decompose(ds.drop_vars("cell_rate").pipe(fabric.contacts.gather, arms="contact_point"), ["deformation"])
    spurious = np.abs(wrong["deformation"] - ds["yade_incident_velocity"]).max("i")
    assert float(spurious.where(crossing).max()) > 5 * typical
    assert float(spurious.where(~crossing & ds["active"]).max()) < 1e-12


def test_sphere_arms_versus_yade_contact_point(shear, raw):
    """Sphere-geometry arms put the contact point at the ratio point; YADE's contactPoint is at
    mid-overlap: they differ by overlap * |1/2 - R^p / (R^p + R^q)|, at most half the overlap."""
    ds = fabric.io.read_yade(str(SHEAR / "*.npz"), arms="contact_point")
    ratio_point = shear["arm_p"]
    yade_point = ds["arm_p"]
    gap = np.sqrt(((ratio_point - yade_point) ** 2).sum("i", skipna=False))
    expected = shear["overlap"] * np.abs(0.5 - shear["radius_p"] / (shear["radius_p"] + shear["radius_q"]))
    np.testing.assert_allclose(gap.values, expected.values, rtol=1e-6, atol=1e-15)
    assert float((gap / shear["overlap"]).max()) <= 0.5


def test_contact_identity_is_kept_when_pairs_separate_and_touch_again(shear):
    active = shear["active"].values
    changes = np.abs(np.diff(active.astype(int), axis=0)).sum(axis=0)
    assert (changes >= 2).any()  # some pairs leave and come back, in the same column
    assert len(set(zip(shear.p.values, shear.q.values))) == shear.sizes["contact"]
    assert (shear.p.values < shear.q.values).all()


def test_dense_history_without_contact_detail():
    """The 'kinematics' field set (topology only): the geometry follows from the spheres."""
    ds = fabric.io.read_yade(str(DENSE / "*.npz"))
    assert ds.sizes["time"] == 65
    assert "force_normal" not in ds and "contact_point" not in ds
    fabric.validate(ds)
    assert float(ds["overlap"].where(ds["active"]).min()) > 0


def test_bad_input(tmp_path):
    not_npz = tmp_path / "snap_0.npz"
    not_npz.write_text("ITEM: TIMESTEP\n0\n")
    with pytest.raises(ValueError, match=r"snap_0.npz: not a YADE snapshot"):
        fabric.io.read_yade(not_npz)
    partial = tmp_path / "partial.npz"
    np.savez(partial, time=0.0, id=np.arange(3))
    with pytest.raises(ValueError, match=r"partial.npz: not a complete YADE recorder snapshot; missing keys \['iter'"
                       r".*`fabric yade-recorder` prints the lines.*fabric.io.from_frames"):
        fabric.io.read_yade(partial)
    with pytest.raises(FileNotFoundError, match="no YADE snapshots match"):
        fabric.io.read_yade(str(tmp_path / "nothing_*.npz"))


def test_half_written_last_snapshot_is_skipped_with_a_warning(tmp_path):
    files = sorted(SHEAR.glob("*.npz"))[:3]
    for f in files:
        shutil.copy(f, tmp_path / f.name)
    last = tmp_path / files[-1].name
    last.write_bytes(last.read_bytes()[:5000])  # killed mid-write
    with pytest.warns(fabric.FabricWarning, match=r"_\d+\.npz: the last snapshot is incomplete \(5000 bytes, no zip end record\); dropped the file"):
        ds = fabric.io.read_yade(str(tmp_path / "*.npz"))
    assert ds.sizes["time"] == 2
    with pytest.raises(ValueError, match=r"the last snapshot is incomplete .*\(strict=True"):
        fabric.io.read_yade(str(tmp_path / "*.npz"), strict=True)


# ----------------------------------------------------------------------------- moments


#: per-interaction vectors that change sign when id1 and id2 are exchanged: the normal and
#: the image shift (they point the other way), the forces and moments on id2 (the old id1's),
#: the relative velocity (of the other body's material); the contact point does not change
SWAPPED_SIGN = ("normal", "cellDist", "normalForce", "shearForce", "momentTwist", "momentBending", "incidentVel")


def write_swapped(files, dest, rows=slice(None, None, 2)):
    """Copies of recorder snapshots with id1 and id2 exchanged on ``rows`` of the interactions
    (every other one by default), everything that depends on the order turned with them:
    the same physical state as YADE would record it with the other order."""
    for f in files:
        d = dict(np.load(f))
        k = np.arange(len(d["id1"]))[rows]
        d["id1"][k], d["id2"][k] = d["id2"][k].copy(), d["id1"][k].copy()
        d["refR1"][k], d["refR2"][k] = d["refR2"][k].copy(), d["refR1"][k].copy()
        for key in SWAPPED_SIGN:
            d[key][k] = -d[key][k]
        np.savez_compressed(Path(dest) / Path(f).name, **d)
    return str(Path(dest) / "*.npz")


def _columns_of(ds, d):
    index = {(int(p), int(q)): c for c, (p, q) in enumerate(zip(ds.p.values, ds.q.values))}
    return np.array([index[(min(a, b), max(a, b))] for a, b in zip(d["id1"].tolist(), d["id2"].tolist())])


def test_moments_against_the_raw_snapshots(shear, raw):
    """``torque_rolling`` = momentBending (on YADE's id2 = q here: id1 < id2 in every row),
    ``torque_twisting`` = momentTwist . normal (YADE's normal, from id1 to id2 = from p to q)."""
    assert shear["torque_rolling"].dims == ("time", "contact", "i")
    assert shear["torque_twisting"].dims == ("time", "contact")
    assert shear["torque_rolling"].attrs["units"] == shear["torque_twisting"].attrs["units"] == "N m"
    for t in (0, 9, 19):
        d = raw[t]
        assert (d["id1"] < d["id2"]).all() and np.isfinite(d["momentBending"]).all()
        c = _columns_of(shear, d)
        np.testing.assert_array_equal(shear["torque_rolling"].values[t, c], d["momentBending"])
        np.testing.assert_array_equal(shear["torque_twisting"].values[t, c],
                                      np.einsum("ij,ij->i", d["momentTwist"], d["normal"]))
        # the twist moment is along the normal and the bending moment across it, to YADE's rounding
        twist = d["momentTwist"] - shear["torque_twisting"].values[t, c][:, None] * d["normal"]
        assert np.abs(twist).max() < 1e-4 * np.abs(d["momentTwist"]).max()
        active = shear["active"].values[t]
        assert np.isnan(shear["torque_rolling"].values[t, ~active]).all()
    fabric.validate(shear)


def test_moments_resist_the_relative_rotation_of_q(shear):
    """YADE's moments at their plastic limit (CohFrictPhys: |M_bend| = etaRoll min(R) |F_n|,
    |M_twist| = etaTwist min(R) |F_n|, eta = 0.1 in the fixture) oppose q's rotation
    relative to p: Type 1 rolling and twisting rates (from the spins alone) have the other
    sign on about 95 % of those contacts; the opposite mapping would give about 5 %."""
    out = fabric.decompose(shear, motions=["rolling_1", "twisting"])
    active = shear["active"].values
    limit = 0.1 * np.minimum(shear["radius_p"].values, shear["radius_q"].values) * np.linalg.norm(
        shear["force_normal"].values, axis=-1)
    rolling = shear["torque_rolling"].values
    at_limit = active & (np.linalg.norm(rolling, axis=-1) > 0.999 * limit)
    assert at_limit.sum() > 1000
    assert np.nanmax(np.linalg.norm(rolling, axis=-1)[active] / limit[active]) < 1 + 1e-12
    opposed = np.sum(rolling * out["rolling_1"].values, axis=-1)[at_limit] < 0
    assert opposed.mean() > 0.9
    twisting = shear["torque_twisting"].values
    at_limit = active & (np.abs(twisting) > 0.999 * limit)
    assert at_limit.sum() > 1000
    assert ((twisting * out["twisting"].values)[at_limit] < 0).mean() > 0.9


def test_moments_flip_with_the_order_of_the_pair(shear, tmp_path):
    """The sample with id1 > id2 on every other interaction: the moment on q is then the
    one YADE applies on its id1, minus the recorded one; the twisting torque about the
    normal from p to q is the same number. Everything equals the sample's."""
    files = sorted(SHEAR.glob("*.npz"))
    swapped = fabric.io.read_yade(write_swapped(files, tmp_path))
    xr.testing.assert_identical(swapped.drop_attrs(), shear.drop_attrs())
    d = np.load(sorted(tmp_path.glob("*.npz"))[4])
    later = d["id1"] > d["id2"]
    assert later.sum() > 100
    c = _columns_of(swapped, d)
    np.testing.assert_array_equal(swapped["torque_rolling"].values[4, c[later]], -d["momentBending"][later])
    np.testing.assert_array_equal(swapped["torque_rolling"].values[4, c[~later]], d["momentBending"][~later])
    np.testing.assert_array_equal(swapped["torque_twisting"].values[4, c],
                                  np.einsum("ij,ij->i", d["momentTwist"], d["normal"]))


def test_wall_first_interactions_in_either_order(tmp_path):
    """The walls fixture (YADE puts the wall first) with every other interaction recorded
    sphere first: the same dataset, forces, wall state and YADE's relative velocity included."""
    walls = Path(__file__).parent / "data" / "yade" / "walls"
    original = fabric.io.read_yade(str(walls / "*.npz"))
    swapped = fabric.io.read_yade(write_swapped(sorted(walls.glob("*.npz")), tmp_path))
    xr.testing.assert_identical(swapped.drop_attrs(), original.drop_attrs())
    assert original["q_is_wall"].values.sum() >= 10


def test_no_moments_no_torque_variables():
    """FrictPhys (the walls fixture: NaN rows) and fields="kinematics" (no keys): no torques."""
    folder = Path(__file__).parent / "data" / "yade" / "walls"
    walls = fabric.io.read_yade(str(folder / "*.npz"))
    assert all(np.isnan(np.load(f)["momentBending"]).all() for f in folder.glob("*.npz"))
    dense = fabric.io.read_yade(str(DENSE / "*.npz"))
    for ds in (walls, dense):
        assert "torque_rolling" not in ds and "torque_twisting" not in ds and "force_rolling" not in ds


def test_moments_in_blocks(shear):
    from .test_io_lammps import assert_blocks_are_slices

    blocks = list(fabric.io.iter_yade(str(SHEAR / "*.npz"), block=7))
    assert all({"torque_rolling", "torque_twisting"} <= set(b.data_vars) for b in blocks)
    assert_blocks_are_slices(blocks, shear)


# ----------------------------------------------------------------------------- from_frames: resistance columns


def _sample_frames(raw, snapshots=(3, 4), swap=None, planar=False):
    """Long-format frames of sample snapshots, resistance columns from YADE's moments:
    ``torque_rolling`` the bending moment on id2, ``torque_twisting`` the twist moment
    along the normal from id1 to id2, ``force_rolling`` = n x M_bend / R_eff (the force
    whose torque on id2 is -R_eff n x F, the bending moment's tangential part). ``swap``:
    rows given with id1 and id2 exchanged, their columns turned as the frame layout says."""
    axes = ("x", "y") if planar else ("x", "y", "z")
    parts, conts, boxes = [], [], []
    for t in snapshots:
        d = raw[t]
        time = float(d["time"])
        cols = {"time": time, "id": d["id"], "radius": d["radius"], "wz": d["angVel"][:, 2]}
        for k, a in enumerate(axes):
            cols.update({a: d["pos"][:, k], f"v{a}": d["vel"][:, k]})
            if not planar:  # a 2D scene spins about z only (planar=True rejects in-plane spins)
                cols[f"w{a}"] = d["angVel"][:, k]
        parts.append(pd.DataFrame(cols))
        r1, r2 = d["radius"][d["id1"]], d["radius"][d["id2"]]
        n, bending = d["normal"], d["momentBending"]
        rolling_force = np.cross(n, bending) / (r1 * r2 / (r1 + r2))[:, None]
        one = np.ones(len(n))
        rows = {"time": time, "id1": d["id1"], "id2": d["id2"], "image": d["cellDist"].astype(float),
                "force_normal": d["normalForce"], "force_tangential": d["shearForce"], "torque_rolling": bending,
                "force_rolling": rolling_force, "torque_twisting": np.einsum("ij,ij->i", d["momentTwist"], n)}
        if swap is not None:
            k = np.arange(len(n))[swap]
            rows["id1"], rows["id2"] = rows["id1"].copy(), rows["id2"].copy()
            rows["id1"][k], rows["id2"][k] = d["id2"][k], d["id1"][k]
            sign = one.copy()
            sign[k] = -1.0
            for key in ("image", "force_normal", "force_tangential", "torque_rolling"):  # on id2 / of id2
                rows[key] = rows[key] * sign[:, None]
            # force_rolling: the same on both; torque_twisting: torque and normal both turn
        frame = {"time": rows["time"], "id1": rows["id1"], "id2": rows["id2"]}
        for key in ("image", "force_normal", "force_tangential", "torque_rolling", "force_rolling"):
            frame.update({f"{key}_{a}": rows[key][:, j] for j, a in enumerate(("x", "y", "z"))})
        frame["torque_twisting"] = rows["torque_twisting"]
        conts.append(pd.DataFrame(frame))
        h = d["hSize"]
        box = {"time": time, **{f"periodic_{a}": True for a in axes}}
        box.update({f"cell_{a}{b}": h[i, j] for i, a in enumerate(axes) for j, b in enumerate(axes)})
        box.update({f"cell_rate_{a}{b}": (d["velGrad"] @ h)[i, j] for i, a in enumerate(axes)
                    for j, b in enumerate(axes)})
        boxes.append(box)
    return pd.concat(parts, ignore_index=True), pd.concat(conts, ignore_index=True), pd.DataFrame(boxes)


def test_from_frames_resistance_columns(shear, raw):
    ds = fabric.io.from_frames(*_sample_frames(raw))
    fabric.validate(ds)
    for name in ("force_rolling", "torque_rolling", "torque_twisting"):
        assert ds[name].attrs == fabric.schema.OPTIONAL[name].attrs()
    # the torques equal read_yade's (the same mapping)
    reference = shear.isel(time=[3, 4])
    c = _columns_of(reference, {"id1": ds.p.values, "id2": ds.q.values})
    for name in ("torque_rolling", "torque_twisting", "force_normal"):
        np.testing.assert_array_equal(ds[name].values, reference[name].values[:, c])
    # the schema's lever: the torque of force_rolling on q is the bending moment's tangential part
    n, f = ds["normal"].values, ds["force_rolling"].values
    rp, rq = ds["radius_p"].values, ds["radius_q"].values
    torque = -(rp * rq / (rp + rq))[..., None] * np.cross(n, f)
    m = ds["torque_rolling"].values
    tangential = m - np.sum(m * n, axis=-1, keepdims=True) * n
    scale = np.nanmax(np.abs(m))
    assert np.nanmax(np.abs(torque - tangential)) < 1e-9 * scale


def test_from_frames_resistance_under_reordering(raw):
    """Half of the rows given as (id2, id1), as an engine that names either grain first
    writes them: force_rolling as is, torque_rolling negated (on the other grain),
    torque_twisting as is: the same dataset, with the p < q flip done by from_frames."""
    straight = fabric.io.from_frames(*_sample_frames(raw))
    for swap in (slice(None, None, 2), slice(None)):
        turned = fabric.io.from_frames(*_sample_frames(raw, swap=swap))
        xr.testing.assert_identical(turned, straight)
    # not flipping torque_rolling where from_frames swaps (or flipping force_rolling) is caught
    parts, conts, box = _sample_frames(raw, swap=slice(None))
    wrong = fabric.io.from_frames(parts, conts.assign(**{f"torque_rolling_{a}": -conts[f"torque_rolling_{a}"]
                                                          for a in "xyz"}), box)
    np.testing.assert_array_equal(wrong["torque_rolling"].values, -straight["torque_rolling"].values)


def test_from_frames_resistance_in_the_plane(raw):
    """2D: ``torque_rolling`` is a scalar z torque from ``torque_rolling_z`` (flipped like the
    forces); ``torque_twisting`` does not exist in the plane (the column is not used)."""
    straight = fabric.io.from_frames(*_sample_frames(raw, planar=True), planar=True)
    turned = fabric.io.from_frames(*_sample_frames(raw, planar=True, swap=slice(None, None, 3)), planar=True)
    assert straight["torque_rolling"].dims == ("time", "contact") and "torque_twisting" not in straight
    assert straight["force_rolling"].dims == ("time", "contact", "i") and straight.sizes["i"] == 2
    xr.testing.assert_identical(turned, straight)
    d = raw[3]
    c = _columns_of(straight, d)
    np.testing.assert_array_equal(straight["torque_rolling"].values[0, c], d["momentBending"][:, 2])
