"""Orientations through ``from_frames``: quaternions in 3D, an angle in 2D (issue 17, item 1).

The convention is the contract's (``fabric.schema.ORIENTATION_CONVENTION``): scalar first,
active body -> lab. The unit-length tolerance is ``fabric.checks.QUATERNION_TOLERANCE``
(1e-6: 7 significant digits of each component).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

import fabric
from fabric.checks import QUATERNION_TOLERANCE
from fabric.errors import ContractError
from fabric.io.frames import FrameError, from_frames


def _frames(planar=False, n=3, times=(0.0, 1e-3)):
    """Three spheres in a row, touching 0-1 and 1-2, at two times; ``n`` particles."""
    rows = []
    for t in times:
        for k in range(n):
            row = dict(time=t, id=k, x=1.9 * k, y=0.0, vx=0.0, vy=0.0, wz=0.0, radius=1.0)
            if not planar:
                row.update(z=0.0, vz=0.0, wx=0.0, wy=0.0)
            rows.append(row)
    particles = pd.DataFrame(rows)
    contacts = pd.DataFrame([dict(time=t, id1=k, id2=k + 1) for t in times for k in range(n - 1)])
    return particles, contacts


def test_quaternions_in_the_contract_order_and_convention():
    particles, contacts = _frames()
    rotations = Rotation.random(len(particles), random_state=np.random.default_rng(1))
    # scipy gives (x, y, z, w): scalar last; the frame takes scalar first
    xyzw = rotations.as_quat()
    particles = particles.assign(qw=xyzw[:, 3], qx=xyzw[:, 0], qy=xyzw[:, 1], qz=xyzw[:, 2])
    ds = from_frames(particles, contacts)
    fabric.validate(ds)
    assert ds["orientation"].dims == ("time", "particle", "quaternion")
    assert ds["quaternion"].values.tolist() == ["w", "x", "y", "z"]
    assert ds["orientation"].attrs["convention"] == fabric.schema.ORIENTATION_CONVENTION
    # row k of the frame is (time index k // 3, particle k % 3); the matrices are the same
    got = Rotation.from_quat(ds["orientation"].values.reshape(-1, 4), scalar_first=True).as_matrix()
    assert np.array_equal(got, Rotation.from_quat(xyzw).as_matrix())


def test_an_angle_in_2d():
    particles, contacts = _frames(planar=True)
    angles = np.linspace(-4.0, 4.0, len(particles))  # any real number: no wrapping
    ds = from_frames(particles.assign(angle=angles), contacts)
    fabric.validate(ds)
    assert ds["angle"].dims == ("time", "particle") and ds["angle"].attrs["units"] == "rad"
    assert np.array_equal(ds["angle"].values.reshape(-1), angles)
    assert "orientation" not in ds


def test_archives_keep_both(tmp_path):
    for planar in (False, True):
        particles, contacts = _frames(planar=planar)
        if planar:
            particles = particles.assign(angle=np.arange(len(particles)) * 0.1)
        else:
            q = Rotation.random(len(particles), random_state=np.random.default_rng(2)).as_quat(scalar_first=True)
            particles = particles.assign(qw=q[:, 0], qx=q[:, 1], qy=q[:, 2], qz=q[:, 3])
        ds = from_frames(particles, contacts)
        path = tmp_path / f"planar{planar}.nc"
        fabric.io.to_archive(ds, path)
        with fabric.open_archive(path) as back:
            name = "angle" if planar else "orientation"
            xr_back = back[name].load()
            assert np.array_equal(xr_back.values, ds[name].values)
            assert xr_back.dims == ds[name].dims and xr_back.attrs["convention"] == ds[name].attrs["convention"]
            fabric.validate(back, values=True)


def test_frames_refuse_quaternions_off_unit_length_naming_the_worst_row():
    particles, contacts = _frames()
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(particles), 1))
    q[4, 0] = 1.0 + 2 * QUATERNION_TOLERANCE  # particle 1 at time 1e-3
    q[1, 0] = 1.0 + 0.5 * QUATERNION_TOLERANCE  # within tolerance: not counted
    frame = particles.assign(qw=q[:, 0], qx=q[:, 1], qy=q[:, 2], qz=q[:, 3])
    with pytest.raises(FrameError, match=r"1 particle rows .* particle 1 at time 0.001 s: quaternion"):
        from_frames(frame, contacts)
    with pytest.raises(FrameError, match=r"lack the columns \['qz'\]"):
        from_frames(frame.drop(columns="qz"), contacts)
    with pytest.raises(FrameError, match="2 atan2"):
        from_frames(_frames(planar=True)[0].assign(qw=1.0, qz=0.0), contacts)
    planar = _frames(planar=True)[0]
    with pytest.raises(FrameError, match="angle nan is not finite"):
        from_frames(planar.assign(angle=np.where(planar.index == 2, np.nan, 0.0)), contacts)


def test_validate_checks_unit_length_and_the_scene():
    particles, contacts = _frames()
    ds = from_frames(particles.assign(qw=1.0, qx=0.0, qy=0.0, qz=0.0), contacts)
    fabric.validate(ds)
    bad = ds.copy(deep=True)
    bad["orientation"][1, 2] = [0.9, 0.0, 0.0, 0.0]
    with pytest.raises(ContractError, match=r"'orientation': 1 of 6 quaternions .* 0.1 at time 0.001, particle 2"):
        fabric.validate(bad)
    # at the tolerance's edge: 7 significant digits of a random unit quaternion pass
    q = Rotation.random(6, random_state=np.random.default_rng(3)).as_quat(scalar_first=True)
    printed = np.array([[float(f"{c:.7g}") for c in row] for row in q]).reshape(2, 3, 4)
    fabric.validate(ds.assign(orientation=(ds["orientation"].dims, printed)))
    with pytest.raises(ContractError, match="'angle' does not exist in a 3D scene"):
        fabric.validate(ds.assign(angle=(("time", "particle"), np.zeros((2, 3)))))
    flat = from_frames(*_frames(planar=True))
    with pytest.raises(ContractError, match="'orientation' does not exist in a 2D scene .*'angle'"):
        fabric.validate(flat.assign(orientation=ds["orientation"]))
    # lazy data is not computed unless asked
    fabric.validate(bad.chunk(time=1))
    with pytest.raises(ContractError, match="not unit length"):
        fabric.validate(bad.chunk(time=1), values=True)
