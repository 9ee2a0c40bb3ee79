"""``from_frames``: the engine's own per-contact geometry and image velocity, radii, and the
warning with its bound where the cell rate has to be estimated from the box history.

The frames here are made so that the particle positions and the cell are rounded (as a
dump with few digits writes them) while the engine's branch vector and image velocity are
exact: the dataset must follow the engine's numbers, whichever of the two ids is written
first.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fabric.checks import FabricWarning
from fabric.io.frames import DIFFERENCED, FrameError, from_frames

DATA = Path(__file__).parent / "data"
L = 0.01  # m, the cell's edge
R = 1.05e-3  # m


def _pair_across_the_boundary(swap: bool, digits: int = 6, times=(0.0, 1e-3)):
    """Two spheres touching across x = 0 of a periodic cube sheared at dH/dt."""
    rate = np.array([[0.0213579, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -0.0112468]])  # m/s
    rows, contacts, boxes, exact = [], [], [], {}
    for t in times:
        cell = np.diag([L, L, L]) + rate * t
        x1 = np.array([2.0123457e-4, 3.1234567e-3, 4.7654321e-3])
        branch = np.array([-2.0 * R * 0.98123457, 1.3123457e-4, -2.2123457e-4])  # from 1 to 2's image, across x = 0
        x2 = x1 + branch + cell[:, 0]  # 2 is held one cell to the right of its touching image
        image_velocity = -rate[:, 0]  # image k = (-1, 0, 0): velocity shift dH/dt k
        exact[t] = (branch, image_velocity)
        rnd = lambda v: float(f"{v:.{digits}g}")  # noqa: E731
        for pid, x in ((1, x1), (2, x2)):
            rows.append(dict(time=t, id=pid, x=rnd(x[0]), y=rnd(x[1]), z=rnd(x[2]), vx=0.01 * pid, vy=0.0, vz=0.0,
                             wx=0.0, wy=0.0, wz=3.0 * pid, radius=R))
        a, b, s = (2, 1, -1.0) if swap else (1, 2, 1.0)  # the branch and image velocity are of id2's image
        contacts.append(dict(time=t, id1=a, id2=b, **{f"branch_{c}": s * branch[k] for k, c in enumerate("xyz")},
                             **{f"image_velocity_{c}": s * image_velocity[k] for k, c in enumerate("xyz")}))
        box = dict(time=t, **{f"origin_{c}": 0.0 for c in "xyz"}, **{f"periodic_{c}": True for c in "xyz"})
        box.update({f"cell_{a}{b}": rnd(cell[r, k]) for r, a in enumerate("xyz") for k, b in enumerate("xyz")})
        boxes.append(box)
    return pd.DataFrame(rows), pd.DataFrame(contacts), pd.DataFrame(boxes), exact


@pytest.mark.parametrize("swap", [False, True])
def test_the_engine_branch_vector_is_the_geometry(swap):
    particles, contacts, box, exact = _pair_across_the_boundary(swap)
    ds = from_frames(particles, contacts, box)
    for k, t in enumerate(ds["time"].values):
        branch, _ = exact[t]
        length = np.linalg.norm(branch)
        np.testing.assert_allclose(ds["normal"].values[k, 0], branch / length, rtol=0, atol=4e-16)
        assert abs(ds["overlap"].values[k, 0] - (2 * R - length)) <= 4 * np.finfo(float).eps * length
        assert ds["image"].values[k, 0].tolist() == [-1.0, 0.0, 0.0]
    assert "branch vectors" in ds.attrs["geometry_source"]
    # from the 6-digit positions and cell alone the normal is off by far more than rounding
    rebuilt = from_frames(particles, contacts.drop(columns=[c for c in contacts if c.startswith("branch_")]), box)
    off = np.abs(rebuilt["normal"].values - ds["normal"].values).max()
    assert off > 1e-7  # 6 digits of positions ~1e-2 m: ~5e-9 m over a 2e-3 m branch
    assert "positions" in rebuilt.attrs["geometry_source"]


@pytest.mark.parametrize("swap", [False, True])
def test_the_engine_image_velocity_replaces_the_cell_rate(swap):
    particles, contacts, box, exact = _pair_across_the_boundary(swap)
    ds = from_frames(particles, contacts, box)
    velocity = {pid: 0.01 * pid for pid in (1, 2)}
    for k, t in enumerate(ds["time"].values):
        _, image_velocity = exact[t]
        relative = ds["velocity_q"].values[k, 0] - ds["velocity_p"].values[k, 0]
        np.testing.assert_allclose(relative, [velocity[2] - velocity[1], 0, 0] + image_velocity, rtol=0, atol=1e-17)
    assert "per-contact image velocities" in ds.attrs["image_velocity_source"]
    # without it: the 6-digit cell's differences, a rate 0.02 m/s rounded to 1e-8 m / 1e-3 s
    plain = from_frames(particles, contacts.drop(columns=[c for c in contacts if c.startswith("image_velocity")]), box)
    assert "cell_rate @ image" in plain.attrs["image_velocity_source"]
    assert plain.attrs["cell_rate_source"] == DIFFERENCED
    # and the rounded cell's differences do miss the engine's image velocity
    off = np.abs((plain["velocity_q"] - ds["velocity_q"]).values).max()
    assert off > 1e-7  # 6 digits of a 1e-2 m cell over 1e-3 s: up to 1e-8 m / 1e-3 s


@settings(max_examples=25, deadline=None)
@given(order=st.permutations([0, 1, 2]), flips=st.lists(st.booleans(), min_size=3, max_size=3))
def test_row_order_and_id_order_do_not_change_the_dataset(order, flips):
    """Three pairs of a chain across the boundary, written in any order with either id first."""
    particles, contacts, box, _ = _pair_across_the_boundary(False, times=(0.0,))
    extra = particles.iloc[[0]].assign(id=3, x=particles["x"].iloc[0] + 2.05 * R)
    particles = pd.concat([particles, extra], ignore_index=True)
    base = contacts.iloc[0]
    rows = [base.to_dict(),
            dict(time=0.0, id1=1, id2=3, **{f"branch_{c}": v for c, v in zip("xyz", (2.05 * R, 0.0, 0.0))},
                 **{f"image_velocity_{c}": 0.0 for c in "xyz"}),
            dict(time=0.0, id1=2, id2=3, **{f"branch_{c}": np.nan for c in "xyz"},
                 **{f"image_velocity_{c}": np.nan for c in "xyz"})]
    reference = from_frames(particles, pd.DataFrame(rows), box)
    shuffled = []
    for k in order:
        row = dict(rows[k])
        if flips[k]:
            row["id1"], row["id2"] = row["id2"], row["id1"]
            for c in "xyz":
                row[f"branch_{c}"], row[f"image_velocity_{c}"] = -row[f"branch_{c}"], -row[f"image_velocity_{c}"]
        shuffled.append(row)
    got = from_frames(particles, pd.DataFrame(shuffled), box)
    for name in ("normal", "overlap", "arm_p", "arm_q", "velocity_p", "velocity_q", "image"):
        np.testing.assert_array_equal(got[name].values, reference[name].values, err_msg=name)


@pytest.mark.parametrize("radius", [0.0, -1e-3, np.inf, np.nan])
def test_a_radius_that_is_not_positive_and_finite_is_an_error(radius):
    particles, contacts, box, _ = _pair_across_the_boundary(False)
    particles.loc[3, "radius"] = radius
    with pytest.raises(FrameError, match=rf"particle 2 at time 0.001 s has radius {radius!r}; .*positive finite"):
        from_frames(particles, contacts, box)


def _servo_box(rates, dt=1e-3):
    """Box rows of a cell whose x edge grows at ``rates[k]`` over the k-th interval (exact floats)."""
    lengths = np.concatenate([[L], L + np.cumsum(np.asarray(rates) * dt)])
    rows = []
    for k, lx in enumerate(lengths):
        cell = np.diag([lx, L, L])
        row = dict(time=k * dt, **{f"origin_{c}": 0.0 for c in "xyz"}, **{f"periodic_{c}": True for c in "xyz"})
        row.update({f"cell_{a}{b}": cell[r, q] for r, a in enumerate("xyz") for q, b in enumerate("xyz")})
        rows.append(row)
    return pd.DataFrame(rows)


def _particles_at(times):
    return pd.DataFrame([dict(time=t, id=i, x=1e-3 + 2.1e-3 * i, y=5e-3, z=5e-3, vx=0.0, vy=0.0, vz=0.0, wx=0.0,
                              wy=0.0, wz=0.0, radius=R) for t in times for i in (1, 2)])


def test_a_servo_controlled_box_warns_with_the_bound():
    box = _servo_box([0.02, 0.02, 0.05, 0.01, 0.01])
    particles = _particles_at(box["time"])
    contacts = pd.DataFrame(dict(time=box["time"], id1=1, id2=2))
    with pytest.warns(FabricWarning, match=r"change by up to 0.04 m/s at time 0.003 s \(80.00% of the largest "
                                           r"rate 0.05 m/s\).*off by 0.02 m/s or more"):
        ds = from_frames(particles, contacts, box)
    assert ds.attrs["cell_rate_source"] == DIFFERENCED
    constant = _servo_box([0.02] * 5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = from_frames(particles, contacts, constant)
    np.testing.assert_allclose(ds["cell_rate"].values[:, 0, 0], 0.02, rtol=1e-9)


def test_the_shipped_series_warn_only_where_the_rate_is_not_known():
    """LIGGGHTS: the reader takes the rate from the ghosts' velocities; without the masses
    (no mass column, no density=) their half kick stays in, and that estimate is warned
    with its bound (its 6-digit box would have differenced to a rate that is not constant).
    The LAMMPS box (full precision, constant erate) differences to a constant rate (silent)."""
    from fabric.io.dump import DumpWarning
    from fabric.io.lammps import read_lammps, read_liggghts

    lig = DATA / "liggghts" / "series"
    with pytest.warns(DumpWarning, match=r"half kick cannot be removed.*missing it by up to 0.00\d+ m/s"):
        read_liggghts(lig / "atoms_*.dump.gz", lig / "pairs_*.dump.gz", dt=2e-6)
    lmp = DATA / "lammps" / "series"
    with warnings.catch_warnings():
        warnings.simplefilter("error", FabricWarning)
        ds = read_lammps(lmp / "atoms_*.dump.gz", lmp / "pairs_*.dump.gz", dt=2e-6)
    assert ds.attrs["cell_rate_source"] == DIFFERENCED


def test_planar_on_particles_that_move_in_3d_is_an_error():
    particles, contacts, box, _ = _pair_across_the_boundary(False)
    flat = particles.assign(z=0.0)
    box2 = box[[c for c in box if c[-1] != "z" and c[-2:-1] != "z"]]
    ds = from_frames(flat, contacts.drop(columns=[c for c in contacts if c.endswith("_z")]), box2, planar=True)
    assert ds.sizes["i"] == 2
    with pytest.raises(FrameError, match=r"planar=True .* move in 3D: z spans 0.00\d+ m \(z = .*\), particle \d+ at time \S+ s; read it as 3D"):
        from_frames(particles, contacts, box2, planar=True)
    with pytest.raises(FrameError, match=r"move in 3D: x spin up to 0.5"):
        from_frames(flat.assign(wx=0.5), contacts, box2, planar=True)
