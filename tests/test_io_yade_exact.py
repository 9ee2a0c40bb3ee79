"""YADE's own image velocity on a cell with velGrad @ velGrad != 0 (``tests/data/yade/servo``).

The fixture (``fixtures/yade/periodic_servo.py``) shears a periodic cell in y-z, stretches it
in x and servo-controls z: velGrad changes every step and velGrad @ velGrad != 0, so YADE's
image velocity ``velGrad @ prevHSize @ cellDist`` (Cell::intrShiftVel) differs from
``velGrad @ hSize @ cellDist`` (by 1.4e-6 of the contact's relative velocity, median, on
boundary contacts). Tolerances: the snapshots are float64 (exact); what is left is the
rounding of the few float64 operations that YADE and the reader each do, at most a few
units of 2.2e-16 of the largest term of a sum (bounds below, per contact).
"""

import glob
import os
import shutil

import numpy as np
import pytest
import xarray as xr

import fabric
from fabric.checks import FabricWarning
from fabric.io import iter_yade, read_yade

DATA = os.path.join(os.path.dirname(__file__), "data", "yade", "servo")
PATTERN = os.path.join(DATA, "*.npz")
EPS = np.finfo(float).eps


def _norm(v):
    return np.sqrt((v**2).sum("i"))


def _cross(a, b):
    return xr.apply_ufunc(np.cross, a, b, input_core_dims=[["i"], ["i"]], output_core_dims=[["i"]])


def contact_point_velocity(ds):
    """Relative velocity of q's material to p's at YADE's contact point, from the dataset, and
    the rounding bound [m/s] of the float64 sums that make it (here and in YADE)."""
    vq = ds["velocity_q"] + _cross(ds["spin_q"], ds["arm_q"])
    vp = ds["velocity_p"] + _cross(ds["spin_p"], ds["arm_p"])
    # every term of both sums, with the positions the arms are differences of (their rounding
    # is eps |x|, times the spin)
    size = (_norm(ds["velocity_p"]) + _norm(ds["velocity_q"])
            + (_norm(ds["spin_p"]) + _norm(ds["spin_q"])) * (_norm(ds["contact_point"]) + _norm(ds["arm_q"]))
            + _norm(xr.dot(ds["cell_rate"], ds["image"].fillna(0).rename(i="j"), dim="j"))
            + float(np.abs(ds["position"]).max()) * (_norm(ds["spin_p"]) + _norm(ds["spin_q"])))
    return vq - vp, 8 * EPS * size


def errors(ds):
    """``(error, bound, crossing, size)``: |v_rel - incidentVel| [m/s] per active contact-snapshot."""
    rel, bound = contact_point_velocity(ds)
    active = ds["active"].values
    err = _norm(rel - ds["yade_incident_velocity"]).values[active]
    size = _norm(ds["yade_incident_velocity"]).values[active]
    crossing = (np.abs(ds["image"].fillna(0)) > 0).any("i").values[active]
    return err, bound.values[active], crossing, size


@pytest.fixture(scope="module")
def servo():
    return read_yade(PATTERN, arms="contact_point")


def test_fixture_has_what_the_test_needs(servo):
    """velGrad @ velGrad != 0 and velGrad changes between snapshots; prevHSize recorded."""
    raw = [np.load(f) for f in sorted(glob.glob(PATTERN))]
    grad = np.stack([z["velGrad"] for z in raw])
    assert np.abs(grad @ grad).max() > 1.0
    assert np.abs(np.diff(grad, axis=0)).max() > 0.1
    assert all("prevHSize" in z.files and int(z["recorderVersion"]) == 2 for z in raw)
    _, _, crossing, _ = errors(servo)
    assert crossing.sum() > 500 and (~crossing).sum() > 1500


def assert_equals_incident_velocity(ds):
    err, bound, crossing, size = errors(ds)
    for where in (crossing, ~crossing):  # boundary contacts, interior ones: separately
        assert (err[where] <= bound[where]).all(), float((err[where] / bound[where]).max())
        assert (err[where] / size[where]).max() < 1e-9


def test_relative_velocity_equals_yade_incident_velocity(servo):
    """Boundary-crossing contacts included: velocity_q carries YADE's image velocity.

    The old reader (velGrad @ hSize) missed boundary contacts by 1.4e-6 of |incidentVel|
    (median; max 2.9e-5), 1e7 times the rounding bound."""
    assert_equals_incident_velocity(servo)
    assert "prevHSize (recorded)" in servo.attrs["cell_rate_source"]
    assert "Cell::intrShiftVel" in servo.attrs["image_velocity_source"]
    assert "t - dt/2" in servo.attrs["time_level"]


def _copy_without(tmp_path, drop=(), edit=None):
    out = tmp_path / "copy"
    out.mkdir()
    for f in sorted(glob.glob(PATTERN)):
        d = dict(np.load(f))
        for k in drop:
            d.pop(k)
        if edit is not None:
            edit(d)
        np.savez_compressed(out / os.path.basename(f), **d)
    return str(out / "*.npz")


def test_recordings_without_prevhsize_are_rebuilt_exactly(servo, tmp_path):
    """Recorder version 1 (no prevHSize): solve(I + dt velGrad, hSize) gives the same cell rate
    to rounding (a few eps of |velGrad| |hSize|), and the same exact contact velocities."""
    ds = read_yade(_copy_without(tmp_path, drop=("prevHSize",)), arms="contact_point")
    assert "rebuilt as solve(I + dt velGrad, hSize)" in ds.attrs["cell_rate_source"]
    grad = np.stack([np.load(f)["velGrad"] for f in sorted(glob.glob(PATTERN))])
    scale = np.abs(grad).max() * float(np.abs(ds["cell"]).max())
    assert float(np.abs(ds["cell_rate"] - servo["cell_rate"]).max()) <= 4 * EPS * scale
    assert_equals_incident_velocity(ds)


def test_branch_vectors_move_with_the_image_velocity(servo):
    """Finite differences over the 4 consecutive iterations, independent of incidentVel:
    (l(n+1) - l(n)) / dt = velocity_q - velocity_p of snapshot n+1 (YADE's leapfrog:
    x(n+1) = x(n) + dt v(n+1/2), the velocity snapshot n+1 holds). Bound: the rounding of
    the positions, 8 eps |x| / dt. The old reader was off by 1.4e-5 of the rate (boundary
    contacts), 5000 times the bound."""
    steps = servo["step"].values
    later = np.flatnonzero(np.diff(steps) == 1) + 1
    assert len(later) == 4
    branch = servo["arm_p"] - servo["arm_q"]
    x = float(np.abs(servo["position"]).max()) + float(np.abs(servo["cell"]).sum("j").max())
    n_crossing = 0
    for n in later:
        a, b = servo.isel(time=n - 1), servo.isel(time=n)
        same = (a["active"] & b["active"] & (a["image"] == b["image"]).all("i")).values
        dt = float(b["time"] - a["time"])
        rate = ((branch.isel(time=n) - branch.isel(time=n - 1)) / dt).values[same]
        centre = (b["velocity_q"] - b["velocity_p"]).values[same]
        err = np.linalg.norm(rate - centre, axis=1)
        assert (err <= 8 * EPS * x / dt).all(), float(err.max() / (8 * EPS * x / dt))
        n_crossing += int((b["image"] != 0).any("i").values[same].sum())
    assert n_crossing > 200


def test_blocks_equal_the_one_shot_reader(servo):
    blocks = list(iter_yade(PATTERN, block=5, arms="contact_point"))
    assert [b.sizes["time"] for b in blocks] == [5, 5, 2]
    start = 0
    for b in blocks:
        part = servo.isel(time=slice(start, start + b.sizes["time"]))
        start += b.sizes["time"]
        assert b.attrs["cell_rate_source"] == servo.attrs["cell_rate_source"]
        xr.testing.assert_identical(b["cell_rate"], part["cell_rate"])
        whole = part.sel(contact=part["active"].any("time"))
        for name in ("velocity_q", "yade_incident_velocity"):
            np.testing.assert_array_equal(b[name].values, whole[name].values)
        assert_equals_incident_velocity(b)


def test_non_finite_body_state_is_an_error(tmp_path):
    f = sorted(glob.glob(PATTERN))[3]
    d = dict(np.load(f))
    d["vel"] = d["vel"].copy()
    d["vel"][17, 1] = np.nan
    bad = tmp_path / os.path.basename(f)
    np.savez_compressed(bad, **d)
    with pytest.raises(ValueError, match=rf"{bad.name}: body 17 has a non-finite vel"):
        read_yade(str(bad))
    d = dict(np.load(f))
    d["angVel"] = d["angVel"].copy()
    d["angVel"][4, 0] = np.inf
    np.savez_compressed(bad, **d)
    with pytest.raises(ValueError, match=r"body 4 has a non-finite angVel"):
        list(iter_yade(str(bad)))
    d = dict(np.load(f))
    d["pos"] = d["pos"].copy()
    d["pos"][9, 2] = -np.inf
    shutil.copy(f, tmp_path / "good.npz")
    np.savez_compressed(bad, **d)
    with pytest.raises(ValueError, match=r"body 9 has a non-finite pos"):
        read_yade([str(tmp_path / "good.npz"), str(bad)])


def test_prevhsize_that_does_not_follow_from_the_cell_update_is_warned(tmp_path):
    """A prevHSize of another step (here: hSize itself) is reported with the bound |dt velGrad
    prevHSize| / dt = |velGrad @ prevHSize|, the error it makes in the image velocity."""
    def stale(d):
        d["prevHSize"] = d["hSize"]
    with pytest.warns(FabricWarning, match=r"12 snapshot\(s\) with hSize != \(I \+ dt velGrad\) prevHSize") as got:
        read_yade(_copy_without(tmp_path, edit=stale))
    raw = [np.load(f) for f in sorted(glob.glob(PATTERN))]
    bound = max(np.abs(z["velGrad"] @ z["hSize"]).max() for z in raw)
    assert f"{bound:.3g} m/s per cell period" in str(got[0].message)


def test_without_dt_the_rebuild_is_warned_with_its_bound(tmp_path):
    with pytest.warns(FabricWarning, match=r"12 snapshot\(s\) without dt .* dt = time/iter") as got:
        ds = read_yade(_copy_without(tmp_path, drop=("prevHSize", "dt")), arms="contact_point")
    assert "dt estimated as time/iter" in ds.attrs["cell_rate_source"]
    raw = [np.load(f) for f in sorted(glob.glob(PATTERN))]
    bound = max(np.abs(z["velGrad"] @ z["velGrad"] @ z["hSize"]).max() * float(z["time"]) / int(z["iter"]) for z in raw)
    assert f"of the order of {bound:.3g} m/s" in str(got[0].message)
    err, _, crossing, size = errors(ds)
    assert (err[crossing] / size[crossing]).max() < 1e-3  # the estimate is close, not exact


def test_decomposed_deformation_rate_is_yade_incident_velocity(servo):
    """What ``fabric.decompose`` makes of it: the deformation rate at YADE's contact point."""
    out = fabric.decompose(servo, ["deformation"])
    _, bound, crossing, size = errors(servo)
    err = _norm(out["deformation"] - servo["yade_incident_velocity"]).values[servo["active"].values]
    assert (err[crossing] <= 4 * bound[crossing]).all()
    assert (err[crossing] / size[crossing]).max() < 1e-9
