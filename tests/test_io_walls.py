"""Contacts with walls: ``from_frames``/``gather`` design, and real YADE and LIGGGHTS runs.

Fixtures (real engine output): ``tests/data/yade/walls`` (``fixtures/yade/make_walls.sh``:
30 spheres in a box of two sliding floor facets and four side walls, YADE 2023.02a) and
``tests/data/liggghts/walls`` (``fixtures/liggghts/make_walls.sh``: 18 spheres on a planar
mesh sliding at 0.02 m/s, LIGGGHTS 3.8.0, ``compute wall/gran/local``).
"""

from __future__ import annotations

import glob
import os

import numpy as np
import pandas as pd
import pytest

import fabric
from fabric.io.frames import FrameError, from_frames
from fabric.io.lammps import read_liggghts
from fabric.io.yade import read_yade


HERE = os.path.dirname(__file__)
YADE = os.path.join(HERE, "data", "yade", "walls", "walls_*.npz")
LIG = os.path.join(HERE, "data", "liggghts", "walls")
FLOOR_V = 0.02  # m/s, both fixtures' sliding floor


def _type3_on_wall(ds, out):
    """R (w_roll1 x n) - v_t / 2 (fabric/kinematics/rolling_3.py with 1/R^q = 0)."""
    return ds["radius_p"].values[..., None] * np.cross(out["rolling_1"].values, ds["normal"].values) \
        - 0.5 * out["sliding"].values


# ----------------------------------------------------------------------------- frames


def _frames(wall_id=1):
    R = 1e-3
    parts = pd.DataFrame([dict(time=t, id=i, x=x, y=0.0, z=0.99 * R, vx=0.04, vy=0.0, vz=0.0, wx=0.0, wy=50.0,
                               wz=0.0, radius=R) for t in (0.0, 1.0) for i, x in ((1, 0.0), (2, 0.0021))])
    cont = pd.DataFrame([dict(time=t, id1=i, id2=wall_id, id2_is_wall=True) for t in (0.0, 1.0) for i in (1, 2)]
                        + [dict(time=0.0, id1=2, id2=1)])  # id2_is_wall missing (NaN): a particle pair
    walls = pd.DataFrame(dict(id=[wall_id], x=[0.5], y=[0.0], z=[0.0], nx=[0.0], ny=[0.0], nz=[-1.0], vx=[0.01],
                              vy=[0.0], vz=[0.0], kind=["plane"]))
    return parts, cont, walls


def test_frames_wall_ids_never_mixed_with_particle_ids():
    parts, cont, walls = _frames(wall_id=1)  # wall 1 and particle 1 both exist
    ds = from_frames(parts, cont, walls=walls)
    fabric.validate(ds)
    pairs = set(zip(ds.p.values.tolist(), ds.q.values.tolist(), ds.q_is_wall.values.tolist()))
    assert pairs == {(1, -2, True), (2, -2, True), (1, 2, False)}
    w = ds.q_is_wall.values
    assert np.all(np.isinf(ds.radius_q.values[:, w]))
    assert np.allclose(ds.normal.values[:, w], [0, 0, -1])  # toward the wall (its normal was turned to p)
    assert np.allclose(ds.overlap.values[:, w], 1e-5)
    assert np.allclose(ds.velocity_q.values[:, w], [0.01, 0, 0])
    assert np.allclose(ds.arm_q.values[:, w][..., 2], -1e-5)  # from the plane point to x_p + R n
    out = fabric.decompose(ds)
    # material speeds at the contact: sphere 0.04 - 50 R = -0.01, wall 0.01: sliding 0.02;
    # the contact point moves at 0.04: 0.03 over the wall, 0.05 over the sphere -> rolling_3 0.04
    assert np.allclose(out.sliding.values[:, w], [0.02, 0, 0])
    assert np.allclose(out.rolling_3.values[:, w], [0.04, 0, 0])
    assert np.allclose(out.rolling_3.values[:, w], _type3_on_wall(ds, out)[:, w])


def test_frames_drop_and_errors():
    parts, cont, walls = _frames()
    ds = from_frames(parts, cont, walls=walls, wall_policy="drop")
    assert ds.sizes["contact"] == 1 and "q_is_wall" not in ds.coords and "dropped 4" in ds.attrs["wall_contacts"]
    with pytest.raises(FrameError, match="need the wall's point"):
        from_frames(parts, cont)  # no wall state anywhere
    with pytest.raises(FrameError, match="negative"):
        from_frames(parts.assign(id=parts["id"] - 2), cont.assign(id1=cont["id1"] - 2, id2=np.where(
            cont["id2_is_wall"].eq(True), cont["id2"], cont["id2"] - 2)), walls=walls)
    with pytest.raises(FrameError, match="does not have"):
        from_frames(parts, cont, walls=walls.assign(id=7))
    with pytest.raises(ValueError):
        from_frames(parts, cont, walls=walls, wall_policy="ignore")
    # rows can carry the wall state themselves
    rows = cont.assign(**{"wall_point_x": 0.0, "wall_point_y": 0.0, "wall_point_z": 0.0, "wall_normal_x": 0.0,
                          "wall_normal_y": 0.0, "wall_normal_z": 1.0})
    ds = from_frames(parts, rows)
    assert np.allclose(ds.velocity_q.values[:, ds.q_is_wall.values], 0.0)  # at rest by default


# ----------------------------------------------------------------------------- YADE


@pytest.fixture(scope="module")
def yade_walls():
    return read_yade(YADE, arms="contact_point"), read_yade(YADE), read_yade(YADE, walls="drop")


def test_yade_wall_contacts(yade_walls):
    ds, spheres, dropped = yade_walls
    w = ds.q_is_wall.values
    files = sorted(glob.glob(YADE))
    first = np.load(files[0])
    wall_bodies = set(first["id"][first["kind"] != 0].tolist())  # 0, 1 facets; 2-5 walls
    assert w.sum() >= 10
    assert set((-1 - ds.q.values[w]).tolist()) <= wall_bodies
    assert set(ds.p.values.tolist()) <= set(first["id"][first["kind"] == 0].tolist())
    assert np.all(ds.q.values[~w] > ds.p.values[~w]) and np.all(ds.q.values[w] < 0)
    act = ds.active.values
    assert np.all(np.isinf(ds.radius_q.values[act & w]))
    # overlap = YADE's penetrationDepth, contacts by contacts
    for t, f in enumerate(files):
        d = np.load(f)
        for a, b, pd_ in zip(d["id1"], d["id2"], d["penetrationDepth"]):
            if a in wall_bodies:
                c = np.flatnonzero((ds.p.values == b) & (ds.q.values == -1 - a))[0]
                assert abs(ds.overlap.values[t, c] - pd_) < 1e-6 * d["radius"][b] * 1e-3 + 1e-15
    # the floor facets slide at FLOOR_V
    floor = w & np.isin(-1 - ds.q.values, [0, 1])
    assert np.allclose(ds.velocity_q.values[1:][act[1:] & floor], [FLOOR_V, 0, 0])


def test_yade_wall_deformation_equals_incident_velocity(yade_walls):
    ds, spheres, _ = yade_walls
    w = ds.q_is_wall.values
    out = fabric.decompose(ds)
    yade = ds.yade_incident_velocity.values
    scale = np.nanmean(np.abs(yade[:, w]))
    err = np.abs(out.deformation.values - yade)
    assert np.nanmax(err[:, w]) <= 1e-12 * scale and np.nanmax(err[:, ~w]) <= 1e-12 * scale
    # arms to the ratio point (R^p n for a wall): the normal part is unchanged
    out_s = fabric.decompose(spheres, motions=["normal_deformation", "sliding", "rolling_1", "rolling_3"])
    n = spheres.normal.values
    assert np.nanmax(np.abs(out_s.normal_deformation.values - np.sum(yade * n, axis=-1))) <= 1e-12 * scale
    r3 = _type3_on_wall(spheres, out_s)
    assert np.nanmax(np.abs(out_s.rolling_3.values[:, w] - r3[:, w])) <= 1e-12 * np.nanmax(np.abs(r3[:, w]))


def test_yade_drop_removes_exactly_the_wall_contacts(yade_walls):
    ds, spheres, dropped = yade_walls
    w = spheres.q_is_wall.values
    assert dropped.sizes["contact"] == (~w).sum() and "q_is_wall" not in dropped.coords
    assert (dropped.p.values == spheres.p.values[~w]).all() and (dropped.q.values == spheres.q.values[~w]).all()
    n_rows = sum(int(np.isin(np.load(f)["id1"], range(6)).sum()) for f in sorted(glob.glob(YADE)))
    assert int(spheres.active.values[:, w].sum()) == n_rows
    assert "dropped (walls='drop')" in dropped.attrs["wall_contacts"]  # the rule, not a count: blocks share it
    np.testing.assert_array_equal(dropped.normal.values, spheres.normal.values[:, ~w])


# ----------------------------------------------------------------------------- LIGGGHTS


def _lig(prefix="", **kw):
    return read_liggghts(os.path.join(LIG, f"{prefix}atoms_*.dump.gz"), os.path.join(LIG, f"{prefix}pairs_*.dump.gz"),
                         wall_contacts=os.path.join(LIG, f"{prefix}walls_*.dump.gz"), dt=2e-6, **kw)


def test_liggghts_wall_contacts():
    ds = _lig()
    w = ds.q_is_wall.values
    act = ds.active.values
    assert w.sum() >= 10 and set(ds.q.values[w].tolist()) == {-1}  # mesh 0
    assert np.all(np.isinf(ds.radius_q.values[act & w]))
    # fix move/mesh linear 0.02 0 0 (from step 1: the step-0 dump is written before the mesh moves)
    assert np.allclose(ds.velocity_q.values[1:][act[1:] & w], [FLOOR_V, 0, 0])
    assert np.allclose(ds.velocity_q.values[0][act[0] & w], 0.0)
    assert np.allclose(ds.normal.values[act & w], [0, 0, -1])
    out = fabric.decompose(ds)
    r3 = _type3_on_wall(ds, out)
    assert np.nanmax(np.abs(out.rolling_3.values[:, w] - r3[:, w])) <= 1e-12 * np.nanmax(np.abs(r3[:, w]))
    pairs = read_liggghts(os.path.join(LIG, "atoms_*.dump.gz"), os.path.join(LIG, "pairs_*.dump.gz"), dt=2e-6)
    np.testing.assert_array_equal(pairs.q.values, ds.q.values[~w])
    np.testing.assert_array_equal(pairs.normal.values, ds.normal.values[:, ~w])
    dropped = _lig(walls="drop")
    assert dropped.sizes["contact"] == pairs.sizes["contact"]
    np.testing.assert_array_equal(dropped.normal.values, pairs.normal.values)


def test_liggghts_wall_overlap_and_normal_rate_against_the_dumps():
    ds = _lig("dense_")  # five consecutive steps
    w = ds.q_is_wall.values
    from fabric.io.dump import read_dump

    local = read_dump(os.path.join(LIG, "dense_walls_*.dump.gz"), kind="ENTRIES")
    rows = local.rows
    delta = np.full(ds.active.shape, np.nan)
    for t, step in enumerate(ds.step.values):
        sel = rows[rows["step"] == step]
        for pid, d in zip(sel["c_wgl[15]"].astype(int), sel["c_wgl[22]"]):
            delta[t, np.flatnonzero((ds.p.values == pid) & w)[0]] = d
    assert np.nanmax(np.abs(ds.overlap.values[:, w] - delta[:, w])) < 1e-12  # m; overlaps ~ 1e-6 m
    out = fabric.decompose(ds, motions=["normal_deformation"])
    rate = -(delta[2:] - delta[:-2]) / (2 * 2e-6)  # separation rate from LIGGGHTS's own delta
    mine = out.normal_deformation.values[1:-1]
    both = np.isfinite(rate) & np.isfinite(mine) & w
    assert both.sum() >= 10
    assert np.max(np.abs(rate[both] - mine[both])) < 1e-5 * FLOOR_V


def test_wall_layout_of_a_wall_less_block_has_the_contract_dims_in_2d_and_3d(tmp_path):
    """A block without wall contacts gets the wall variables with the dims from_frames
    gives them: in a 2D scene ``wall_spin`` is the scalar z rate, not an (x, y) pair."""
    from fabric.io.frames import with_wall_layout
    from fabric.io.lammps import read_lammps
    from fabric.schema import WALLS

    from .test_io_lammps import _flattened  # planar=True on a 3D dump is an error

    lmp = os.path.join(HERE, "data", "lammps", "series")
    for planar in (False, True):
        atoms = os.path.join(lmp, "atoms_0.dump.gz")
        if planar:
            atoms = _flattened(atoms, tmp_path / "atoms_0.dump")
        ds = read_lammps(atoms, os.path.join(lmp, "pairs_0.dump.gz"), planar=planar, dt=2e-6)
        out = with_wall_layout(ds)
        assert not out["q_is_wall"].any()
        for name, spec in WALLS.items():
            assert out[name].dims == spec.dims_for(planar), (name, planar)
            assert np.isnan(out[name]).all()
        assert out["wall_spin"].ndim == (2 if planar else 3)
        fabric.validate(out)
