"""YADE clumps touching walls (``tests/data/yade/clumpwalls``, ``fixtures/yade/clumps_walls.py``):
read as rigid bodies on the clump side and as today on the wall side, YADE's ``incidentVel``
at its contact point, and configuration increments over one step on the wall contacts.

The fixture: 30 clumps of 2-3 overlapping spheres settled under gravity in a box of two
floor facets (sliding at 0.02 m/s in +x) and four side walls, YADE 2023.02a, recorder
version 3 (``ori``), ``fields="full"``; 7 snapshots 250 steps apart, then 2 consecutive
steps (61500-61502). Every wall contact's sphere is a clump member. The snapshots are
float64: the tolerances are the rounding of the few operations YADE and the reader do, or
the analysis of what differs between a finite step and a rate times dt (each test says).
"""

import glob
import os

import numpy as np
import pytest
import xarray as xr
from scipy.spatial.transform import Rotation

import fabric
from fabric.analyses import configuration_increments
from fabric.io import read_yade

PATTERN = os.path.join(os.path.dirname(__file__), "data", "yade", "clumpwalls", "*.npz")
EPS = np.finfo(float).eps
MOTIONS = ("rolling_1", "twisting", "rolling_3", "sliding")


@pytest.fixture(scope="module")
def ds():
    return read_yade(PATTERN, arms="contact_point")


def _norm(v):
    return np.linalg.norm(v, axis=-1)


def _per_contact(ds, name, side="p"):
    """A particle or clump variable at each contact's p (time, contact, ...)."""
    if name.startswith("clump_"):
        return ds[name].sel(clump=ds[f"body_{side}"]).transpose("time", "contact", ...).values
    return ds[name].sel(particle=ds[side]).transpose("time", "contact", ...).values


def test_fixture_has_clumps_touching_walls_and_no_contacts_inside_one():
    raw = [dict(np.load(f)) for f in sorted(glob.glob(PATTERN))]
    walls = 0
    for d in raw:
        assert int(d["recorderVersion"]) == 3 and "ori" in d
        member = d["clumpId"] >= 0
        clump_ids, sizes = np.unique(d["clumpId"][member], return_counts=True)
        assert len(clump_ids) == 30 and set(sizes) == {2, 3}
        clump = dict(zip(d["id"].tolist(), d["clumpId"].tolist()))
        boundary = set(d["id"][np.isin(d["kind"], (1, 2))].tolist())  # facets, walls
        assert not any(clump[a] == clump[b] >= 0 for a, b in zip(d["id1"].tolist(), d["id2"].tolist()))
        at_walls = [(a, b) for a, b in zip(d["id1"].tolist(), d["id2"].tolist()) if a in boundary or b in boundary]
        assert all(clump[b if a in boundary else a] >= 0 for a, b in at_walls)  # a member at every wall contact
        walls += len(at_walls)
    assert walls >= 150


def test_clump_side_arm_from_the_centre_of_mass_wall_side_as_for_spheres(ds):
    """p (a clump member): arm from its clump's centre of mass to YADE's contact point, the
    clump's velocity and spin, the member's radius. q (the wall): arm from the wall's
    reference point, the wall's velocity, an infinite radius, ``body_q`` the wall itself."""
    wall, active = ds["q_is_wall"].values, ds["active"].values
    at = active & wall[None]
    assert at.sum() >= 150 and np.isin(ds["body_p"].values[wall], ds["clump"].values).all()
    point = ds["contact_point"].values
    scale = 8 * EPS * float(np.abs(ds["position"]).max())  # differences of positions: eps |x| each
    centre = _per_contact(ds, "clump_position")
    assert np.abs(ds["arm_p"].values - (point - centre))[at].max() <= scale
    # not along the normal: the member's centre is off the clump's
    along = np.abs(np.sum(ds["arm_p"].values * ds["normal"].values, axis=-1)) / _norm(ds["arm_p"].values)
    assert along[at].min() < 0.9
    # the member's velocity moved to the centre (v + w x d): rounding of the product's terms
    moved = 8 * EPS * float(np.abs(ds["velocity"]).max() + np.abs(ds["spin"]).max() * np.abs(ds["position"]).max())
    assert np.abs(ds["velocity_p"].values - _per_contact(ds, "clump_velocity"))[at].max() <= moved
    np.testing.assert_array_equal(ds["spin_p"].values[at], _per_contact(ds, "clump_spin")[at])
    np.testing.assert_array_equal(ds["radius_p"].values[at], _per_contact(ds, "radius")[at])
    assert np.abs(ds["arm_q"].values - (point - ds["wall_point"].values))[at].max() <= scale
    np.testing.assert_array_equal(ds["velocity_q"].values[at], ds["wall_velocity"].values[at])
    assert np.isinf(ds["radius_q"].values[at]).all() and (ds["spin_q"].values[at] == 0).all()
    np.testing.assert_array_equal(ds["body_q"].values[wall], ds["q"].values[wall])
    floor = at & np.isin(-1 - ds["q"].values, [0, 1])[None]  # the two facets (ids 0, 1)
    assert floor.sum() > 0 and (ds["velocity_q"].values[floor] == [0.02, 0, 0]).all()  # sliding from the first


def test_relative_velocity_at_yades_contact_point_is_incident_vel(ds):
    """v_q + w_q x arm_q - v_p - w_p x arm_p against YADE's exact ``incidentVel``, on wall and
    clump-clump contacts alike: within 8 eps of the sum's terms (and of the positions the arms
    are differences of, times the spins)."""
    v = {k: ds[k].values for k in ("velocity_p", "spin_p", "arm_p", "velocity_q", "spin_q", "arm_q")}
    rel = v["velocity_q"] + np.cross(v["spin_q"], v["arm_q"]) - v["velocity_p"] - np.cross(v["spin_p"], v["arm_p"])
    size = (_norm(v["velocity_p"]) + _norm(v["velocity_q"])
            + (_norm(v["spin_p"]) + _norm(v["spin_q"])) * (_norm(v["arm_p"]) + _norm(v["arm_q"])
                                                            + 2 * float(np.abs(ds["position"]).max())))
    yade = ds["yade_incident_velocity"].values
    active, wall = ds["active"].values, ds["q_is_wall"].values
    err = _norm(rel - yade)
    assert (err[active] <= 8 * EPS * size[active]).all()
    assert (err / _norm(yade))[active & wall[None]].max() < 1e-9  # issue 17's criterion
    # and through the decomposition
    out = fabric.decompose(ds, motions=["deformation"])
    assert (_norm(out["deformation"].values - yade)[active] <= 8 * EPS * size[active]).all()


def test_one_step_wall_increments_are_the_rates_yade_applied(ds):
    """Over each of the last two steps, configuration increments on the wall contacts against
    the rates YADE applied (the leapfrog rates recorded at the step's end) times dt. What
    differs between them, term by term:

    * the travel over the wall (``rolling_3 - sliding / 2``): the contact point sits on the
      member sphere, which YADE turns about the clump's centre of mass by the finite rotation
      theta: the point's path is an arc, the rate its tangent, so they differ by
      ``theta^2 |r_m| / 2`` (``r_m`` the member's offset from the centre of mass); and the
      rates take the member's radius R for the sphere's contact radius while YADE's contact
      point lies ``R - overlap / 2`` from the member's centre on a facet, ``R - overlap`` on a
      wall: ``|theta_t|`` times that difference (``theta_t`` the turn's part across the
      normal, the rolling);
    * the travel over the sphere (``rolling_3 + sliding / 2``): the member's radius times
      its turn, which differs from its recorded spin times dt by YADE's aspherical rotation
      update (measured here from the clump's recorded ``ori``, below 1e-6 of the turn);
    * Type 1 rolling and twisting: the same difference of the turn, and the midpoint normal
      tilts by up to theta^2 / 8 (theta^3 / 4 between the two parts, as for spheres on walls).

    The trapezoid of the two recorded rates is off by half their change over the step,
    10^2-10^5 times more.
    """
    steps = ds.isel(time=slice(-3, None))
    assert np.diff(steps["step"].values).tolist() == [1, 1]
    out = fabric.decompose(steps, motions=list(MOTIONS))
    conf = configuration_increments(out)
    wall = steps["q_is_wall"].values
    active = steps["active"].values
    persists = (active[:-1] & active[1:]) & wall[None]
    assert persists.sum() >= 30
    dt = np.diff(steps["time"].values)[:, None]
    spin = steps["spin_p"].values[1:]
    turn = _norm(spin) * dt
    normal = steps["normal"].values[1:]
    rolling = _norm(spin - np.sum(spin * normal, axis=-1, keepdims=True) * normal) * dt
    offset = _norm(_per_contact(steps, "position") - _per_contact(steps, "clump_position"))[1:]
    orientation = _per_contact(steps, "orientation")
    before = Rotation.from_quat(orientation[:-1].reshape(-1, 4), scalar_first=True)
    after = Rotation.from_quat(orientation[1:].reshape(-1, 4), scalar_first=True)
    yade_turn = (after * before.inv()).as_rotvec().reshape(spin.shape)
    integrator = _norm(yade_turn - spin * dt[..., None])
    assert integrator[persists].max() < 1e-6 * turn[persists].max()  # YADE's update: nearly spin x dt
    # YADE's contact point: R - overlap / 2 from the member's centre on a facet (mid-overlap),
    # R - overlap on a wall (on its plane); the rates take R
    below = (steps["radius_p"].values - _norm(steps["contact_point"].values - _per_contact(steps, "position")))[1:]
    overlap = steps["overlap"].values[1:]
    facet = np.isin(-1 - steps["q"].values, [0, 1])[None]
    expected = np.where(facet, overlap / 2, overlap)
    rounding = 64 * EPS * float(np.abs(steps["contact_point"]).max())
    assert np.nanmax(np.abs(below - expected)[persists]) <= rounding
    assert (persists & facet).sum() > 0 and (persists & ~facet).sum() > 0
    over_wall = turn**2 * offset / 2 + rolling * np.abs(below) + integrator * offset + rounding

    def pair(name):
        rate = out[name].values
        step = dt.reshape(*dt.shape, *[1] * (rate.ndim - 2))
        return conf[f"{name}_increment"].values, rate[1:] * step, np.abs(rate[1:] - rate[:-1]) * step

    (r3, r3_rate, r3_change), (sl, sl_rate, sl_change) = pair("rolling_3"), pair("sliding")
    assert (np.isfinite(r3).all(-1) == (active[:-1] & active[1:])).all()
    sphere = _norm((r3 + sl / 2) - (r3_rate + sl_rate / 2))[persists]
    plane = _norm((r3 - sl / 2) - (r3_rate - sl_rate / 2))[persists]
    over_sphere = integrator * steps["radius_p"].values[1:] + rounding
    assert (sphere <= over_sphere[persists]).all() and (plane <= over_wall[persists]).all()
    # sliding is the difference of the two travels, Type 3 rolling their mean
    assert (_norm(sl - sl_rate)[persists] <= (over_wall + over_sphere)[persists]).all()
    assert (_norm(r3 - r3_rate)[persists] <= (over_wall + over_sphere)[persists] / 2).all()
    assert np.nanmax(_norm(sl)[persists]) > 1e3 * over_wall[persists].max()  # the wall contacts do move
    for change in (r3_change, sl_change):  # the trapezoid is off by half of it: far more
        assert np.nanmax(_norm(change)[persists]) > 100 * (over_wall + over_sphere)[persists].max()

    roll_1, twist = pair("rolling_1"), pair("twisting")
    angle = np.hypot(_norm(roll_1[0]), twist[0])
    bound = integrator + angle**3 / 4 + 64 * EPS * np.pi
    assert (_norm(roll_1[0] - roll_1[1])[persists] <= bound[persists]).all()
    assert (np.abs(twist[0] - twist[1])[persists] <= bound[persists]).all()


def test_lazy_increments_equal_eager_on_the_wall_contacts(ds):
    steps = ds.isel(time=slice(-3, None))
    eager = configuration_increments(steps)
    lazy = configuration_increments(steps.chunk(contact=32))
    assert all(v.chunks is not None for v in lazy.data_vars.values())
    scale = 64 * EPS * float(np.abs(steps["contact_point"]).max())
    for name in ("rolling_3", "sliding"):
        xr.testing.assert_allclose(lazy[f"{name}_increment"].compute(), eager[f"{name}_increment"], rtol=0, atol=scale)
