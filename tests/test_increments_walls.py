"""Configuration increments of contacts with flat walls, and of 2D scenes, through the
xarray function (issue 17, item 4: walls and 2D).

Neither wall fixture records orientations (YADE's is recorder v1; LIGGGHTS's spheres have
none), so the tests give the spheres the orientations their engine's own update rule
gives them over each step, from the spins it dumped: YADE's NewtonIntegrator turns a
sphere by ``exp(w dt)`` with the recorded (leapfrog mid-step) spin; LIGGGHTS's nve/sphere
by its half-step spin, the mean of the two dumped ones. The rotations (Type 1 rolling,
twisting) are then the spins times dt by construction; what is tested on the real data is
the travel of the contact point over the wall (its dumped positions and the wall's
velocity) and over the sphere (the normals), i.e. sliding and Type 3 rolling.
"""

import os

import numpy as np
import pandas as pd
import xarray as xr
from scipy.spatial.transform import Rotation

import fabric
from fabric.analyses import configuration_increments
from fabric.io import from_frames, read_yade
from fabric.io.lammps import read_liggghts
from fabric.kinematics.increments import configuration_increments as kernel

DATA = os.path.join(os.path.dirname(__file__), "data")
LIG = os.path.join(DATA, "liggghts", "walls")
EPS = np.finfo(float).eps
TOL = 64 * EPS
MOTIONS = ("rolling_1", "twisting", "rolling_3", "sliding")
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def with_orientations(ds, spins):
    """``ds`` with orientations: the identity at the first snapshot, then ``exp(spins[k] dt)``
    applied over each interval k - 1 -> k."""
    turned = Rotation.identity(ds.sizes["particle"])
    dt = np.diff(ds["time"].values)
    quats = [turned.as_quat(scalar_first=True)]
    for k in range(1, ds.sizes["time"]):
        turned = Rotation.from_rotvec(spins[k] * dt[k - 1]) * turned
        quats.append(turned.as_quat(scalar_first=True))
    return ds.assign(orientation=(("time", "particle", "quaternion"), np.stack(quats))).assign_coords(
        quaternion=list("wxyz"))


def one_step_check(ds, applied):
    """Configuration increments over each one-step interval against the rates ``applied`` over
    the step times dt ("leapfrog": the later snapshot's; "trapezoid": the two snapshots' mean)."""
    out = fabric.decompose(ds, motions=list(MOTIONS))
    conf = configuration_increments(out)
    wall = ds["q_is_wall"].values
    dt = np.diff(ds["time"].values)
    found = {}
    for name in MOTIONS:
        rate = out[name].values
        step = dt.reshape(-1, *[1] * (rate.ndim - 1))
        expected = rate[1:] * step if applied == "leapfrog" else 0.5 * (rate[:-1] + rate[1:]) * step
        c = conf[f"{name}_increment"].values
        found[name] = (c[:, wall], expected[:, wall], np.abs(rate[1:] - rate[:-1])[:, wall] * step)
    persists = (ds["active"].values[:-1] & ds["active"].values[1:])[:, wall]
    return found, persists


def test_yade_walls_one_step_increments_are_the_rates_yade_applied():
    """The YADE walls fixture's three consecutive steps (43000-43002): floor facets sliding
    at 0.02 m/s, side walls at rest. Over a step YADE moves the spheres by their recorded
    velocity times dt, so the contact point's travel over the wall is the rate applied
    times dt to float64 rounding: a difference of two positions (each rounded by eps |x|)
    and a geodesic of a few operations, within 64 eps of the largest position [m]; the
    trapezoid of the two recorded rates is off by half their change."""
    ds = read_yade(os.path.join(DATA, "yade", "walls", "walls_*.npz")).isel(time=slice(-3, None))
    assert np.diff(ds["step"].values).tolist() == [1, 1]
    ds = with_orientations(ds, ds["spin"].values)
    found, persists = one_step_check(ds, "leapfrog")
    assert persists.sum() >= 40
    scale = TOL * float(np.nanmax(np.abs(ds["contact_point"].values)))
    for name in ("rolling_3", "sliding"):
        c, applied, change = found[name]
        assert (np.isfinite(c).all(-1) == persists).all()
        assert np.nanmax(np.abs(c)) > 1e3 * scale  # the wall contacts do move
        assert np.nanmax(np.abs(c - applied)) <= scale
        assert np.nanmax(0.5 * change) > 2 * scale  # the trapezoid (off by half the change) would fail
    # The rotations are the spins times dt by construction; their split along the normal is
    # not: the kernel's midpoint normal (p's frame, back to the lab at p's midpoint) tilts
    # from the wall's fixed normal by at most theta^2 / 8 for a turn theta over the step, which
    # moves up to 2 theta^3 / 8 between the two parts.
    turn = np.nanmax(np.hypot(np.linalg.norm(found["rolling_1"][0], axis=-1), found["twisting"][0]))
    for name in ("rolling_1", "twisting"):
        c, applied, change = found[name]
        assert np.nanmax(np.abs(c - applied)) <= turn**3 / 4 + TOL * np.pi


def test_wall_increments_do_not_depend_on_an_observer_moving_at_constant_velocity():
    """Galilean observers: positions shifted by c + V t, velocities by V. (One turning with
    respect to the lab sees the walls turn: their increments are NaN, no wall orientation
    being in the data.) Rounding: the shifted positions' eps |x| per difference."""
    ds = read_yade(os.path.join(DATA, "yade", "walls", "walls_*.npz")).isel(time=[0, 6, 12])
    ds = with_orientations(ds, ds["spin"].values)
    shift, velocity = np.array([0.3, -0.2, 0.1]), np.array([0.05, 0.02, -0.04])
    moved = ds["time"] * xr.DataArray(velocity, dims="i") + xr.DataArray(shift, dims="i")
    seen = ds.assign(contact_point=ds["contact_point"] + moved,
                     wall_velocity=ds["wall_velocity"] + xr.DataArray(velocity, dims="i"))
    base, other = configuration_increments(ds), configuration_increments(seen)
    wall = ds["q_is_wall"].values
    scale = 8 * EPS * float(np.nanmax(np.abs(seen["contact_point"].values)))
    for name in ("rolling_3", "sliding"):
        a, b = base[f"{name}_increment"].values[:, wall], other[f"{name}_increment"].values[:, wall]
        assert np.isfinite(a).sum() > 100 and np.nanmax(np.abs(a - b)) <= scale


def test_liggghts_walls_one_step_increments_are_the_trapezoid_of_the_rates():
    """The LIGGGHTS mesh-wall fixture's five consecutive steps (10000-10004): velocity Verlet
    moves a sphere by the mean of its two velocities times dt (exact for a constant force),
    so the travels equal the trapezoid of the rates, to the dumps' printed digits: every
    coordinate written with 10 significant digits (half a unit of the last: 5e-10 of the
    value at most), a difference of two contact points per component, sqrt(3) components."""
    ds = read_liggghts(os.path.join(LIG, "dense_atoms_*.dump.gz"), os.path.join(LIG, "dense_pairs_*.dump.gz"),
                       wall_contacts=os.path.join(LIG, "dense_walls_*.dump.gz"), dt=2e-6)
    assert np.diff(ds["step"].values).tolist() == [1, 1, 1, 1]
    spin = ds["spin"].values
    ds = with_orientations(ds, np.concatenate([spin[:1], 0.5 * (spin[1:] + spin[:-1])]))
    found, persists = one_step_check(ds, "trapezoid")
    assert persists.sum() >= 40
    printed = 2 * np.sqrt(3) * 5e-10 * float(np.nanmax(np.abs(ds["contact_point"].values[:, ds["q_is_wall"].values])))
    for name in ("rolling_3", "sliding"):
        c, trapezoid, change = found[name]
        assert (np.isfinite(c).all(-1) == persists).all()
        assert np.nanmax(np.abs(c)) > 1e3 * printed
        assert np.nanmax(np.abs(c - trapezoid)) <= printed
        assert np.nanmax(0.5 * change) > 2 * printed  # the later rate times dt (off by half the change) would fail


# ----------------------------------------------------------------------------- constructed
def test_rolling_without_slip_and_sliding_on_a_moving_plane_are_exact():
    """A sphere of radius a on a plane below it (n = -z from p to the wall) translating at a
    velocity the contact point's travel already excludes: rolling without slip by d along e
    turns p by d / a about e x n; pure sliding by d moves the point over the wall only."""
    rng = np.random.default_rng(5)
    a, d = 0.7, 0.3
    n = np.array([0.0, 0.0, -1.0])
    for e in (np.array([1.0, 0.0, 0.0]), np.array([0.6, 0.8, 0.0])):
        start = Rotation.random(random_state=rng)
        rolled = Rotation.from_rotvec(d / a * np.cross(e, n)) * start
        q0 = start.as_quat(scalar_first=True)
        inc = kernel(q0, IDENTITY, n, rolled.as_quat(scalar_first=True), IDENTITY, n, a, np.inf, wall_travel=d * e)
        assert np.allclose(inc["rolling_3"], d * e, rtol=0, atol=TOL)
        assert np.abs(inc["sliding"]).max() <= TOL and abs(inc["twisting"]) <= TOL
        assert np.allclose(inc["rolling_1"], -d / a * np.cross(e, n), rtol=0, atol=TOL)  # the wall's relative turn
        # the travel's normal part (a change of overlap) is not travel over the plane
        slid = kernel(q0, IDENTITY, n, q0, IDENTITY, n, a, np.inf, wall_travel=d * e + 0.01 * n)
        assert np.allclose(slid["sliding"], -d * e, rtol=0, atol=TOL) and np.allclose(slid["rolling_3"], 0.5 * d * e,
                                                                                       rtol=0, atol=TOL)
    none = kernel(q0, IDENTITY, n, q0, IDENTITY, n, a, np.inf)  # no travel given: no travels; the turns
    assert np.isnan(none["sliding"]).all() and np.isnan(none["rolling_3"]).all() and none["twisting"] == 0.0


def planar_frames(theta_p, x_p, wall_x, times=(0.0, 0.5)):
    """2D: disk 0 (radius 1) on a floor wall at y = 0 moving along x by wall_x over the
    interval (constant velocity), and touching disk 1 (radius 0.5, above it, fixed)."""
    rows, contacts = [], []
    v_wall = (wall_x[1] - wall_x[0]) / (times[1] - times[0])
    for k, t in enumerate(times):
        rows.append(dict(time=t, id=0, x=x_p[k], y=1.0, vx=0.0, vy=0.0, wz=0.0, radius=1.0, angle=theta_p[k]))
        rows.append(dict(time=t, id=1, x=x_p[k], y=2.5, vx=0.0, vy=0.0, wz=0.0, radius=0.5, angle=0.0))
        contacts.append(dict(time=t, id1=0, id2=7, id2_is_wall=True, contact_point_x=x_p[k], contact_point_y=0.0,
                             wall_point_x=wall_x[k], wall_point_y=0.0, wall_nx=0.0, wall_ny=1.0,
                             wall_vx=v_wall, wall_vy=0.0))
        contacts.append(dict(time=t, id1=0, id2=1, id2_is_wall=False, contact_point_x=x_p[k], contact_point_y=2.0))
    frame = pd.DataFrame(contacts).rename(columns={"wall_nx": "wall_normal_x", "wall_ny": "wall_normal_y"})
    return pd.DataFrame(rows), frame


def test_planar_disks_and_walls_through_the_dataset_and_lazily():
    """Disk 0 rolls without slip over a floor that itself moves by 0.2: it advances by 1.0, so
    the contact point travels 0.8 over the floor and the disk turns by -0.8 rad (radius 1).
    Disk 1 on top moves with disk 0's centre without turning: over disk 0 the contact point
    (at the top) travels 0.8 the other way round, over disk 1 nothing; they slide."""
    particles, contacts = planar_frames(theta_p=[0.3, 0.3 - 0.8], x_p=[0.0, 1.0], wall_x=[0.0, 0.2])
    ds = from_frames(particles, contacts, planar=True)
    fabric.validate(ds)
    inc = configuration_increments(ds)
    assert set(inc) == {"rolling_1_increment", "rolling_3_increment", "sliding_increment"}
    assert inc["rolling_1_increment"].dims == ("time", "contact")
    wall = ds["q_is_wall"].values
    (w,), (pair,) = np.flatnonzero(wall), np.flatnonzero(~wall)
    at = {name: inc[f"{name}_increment"].values[0] for name in ("rolling_1", "rolling_3", "sliding")}
    tol = TOL * 4
    assert abs(at["rolling_1"][w] - 0.8) <= tol  # the floor, not turning, relative to the disk
    assert np.allclose(at["rolling_3"][w], [0.8, 0.0], rtol=0, atol=tol)
    assert np.abs(at["sliding"][w]).max() <= tol
    # the pair: n = +y from 0 to 1, tangent e_z x n = -x; over disk 0 the top point runs +0.8 rad
    # of body angle (the disk turned -0.8), over disk 1 nothing
    assert abs(at["rolling_1"][pair] - 0.8) <= tol
    assert np.allclose(at["sliding"][pair], [-0.8, 0.0], rtol=0, atol=tol)
    assert np.allclose(at["rolling_3"][pair], [-0.4, 0.0], rtol=0, atol=tol)
    # without a contact point: p's position plus arm_p (here the same point)
    xr.testing.assert_allclose(configuration_increments(ds.drop_vars("contact_point")), inc, rtol=0, atol=tol)
    lazy = configuration_increments(ds.chunk(contact=1))
    assert all(v.chunks is not None for v in lazy.data_vars.values())
    xr.testing.assert_allclose(lazy.compute(), inc, rtol=0, atol=tol)
    # increments=True takes them; without angles, the rates
    assert fabric.analyses.increment_kind(ds, True) == "configuration"
    assert fabric.analyses.increment_kind(ds.drop_vars("angle"), True) == "rates"


def test_a_turning_wall_is_nan():
    particles, contacts = planar_frames(theta_p=[0.0, -0.8], x_p=[0.0, 1.0], wall_x=[0.0, 0.2])
    ds = from_frames(particles, contacts.assign(wall_wz=np.where(contacts["id2_is_wall"], 0.1, np.nan)), planar=True)
    inc = configuration_increments(ds)
    wall = ds["q_is_wall"].values
    assert np.isnan(inc["sliding_increment"].values[:, wall]).all()
    assert np.isfinite(inc["sliding_increment"].values[:, ~wall]).all()


def test_periodic_wrap_between_snapshots_is_not_travel():
    """A particle wrapped back into a periodic cell between the snapshots: its contact
    point jumps by the cell, which is not travel over the wall (the nearest image)."""
    particles, contacts = planar_frames(theta_p=[0.0, -0.8], x_p=[4.5, 5.5 - 10.0], wall_x=[0.0, 0.2])
    box = pd.DataFrame(dict(time=[0.0, 0.5], cell_xx=10.0, cell_xy=0.0, cell_yx=0.0, cell_yy=10.0,
                            periodic_x=True, periodic_y=False, cell_rate_xx=0.0, cell_rate_xy=0.0,
                            cell_rate_yx=0.0, cell_rate_yy=0.0))
    ds = from_frames(particles, contacts, box, planar=True)
    wall = ds["q_is_wall"].values
    inc = configuration_increments(ds)
    assert np.allclose(inc["rolling_3_increment"].values[0, wall], [[0.8, 0.0]], rtol=0, atol=1e-12)
