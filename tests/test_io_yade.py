"""``fabric.io.read_yade`` on the real YADE fixtures (periodic simple shear, velGrad).

The fixtures were written inside YADE by ``fabric/io/yade_recorder.py``
(``fixtures/yade/``); these tests never run YADE.
"""

import shutil
from pathlib import Path

import numpy as np
import pytest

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
    assert ds.sizes["time"] == 64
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
    with pytest.raises(ValueError, match=r"partial.npz: not a complete YADE recorder snapshot; missing keys \['iter'"):
        fabric.io.read_yade(partial)
    with pytest.raises(FileNotFoundError, match="no YADE snapshots match"):
        fabric.io.read_yade(str(tmp_path / "nothing_*.npz"))


def test_half_written_last_snapshot_is_skipped_with_a_warning(tmp_path):
    files = sorted(SHEAR.glob("*.npz"))[:3]
    for f in files:
        shutil.copy(f, tmp_path / f.name)
    last = tmp_path / files[-1].name
    last.write_bytes(last.read_bytes()[:5000])  # killed mid-write
    with pytest.warns(fabric.FabricWarning, match="skipped 1 unreadable snapshot"):
        ds = fabric.io.read_yade(str(tmp_path / "*.npz"))
    assert ds.sizes["time"] == 2
    with pytest.raises(ValueError, match="not a YADE snapshot"):
        fabric.io.read_yade(str(tmp_path / "*.npz"), strict=True)
