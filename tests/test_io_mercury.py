"""``fabric.io.read_mercury``: FORMAT TESTS on hand-written files, not real engine output.

MercuryDPM is not installable here (not in Debian 12, not on PyPI), so these files were not
written by it: each test computes a small, physically consistent configuration (spheres or
disks with known motions, a flat wall) and writes it in the exact ``.data`` / ``.fstat``
layout documented in ``fabric/io/mercury.py`` (MercuryDPM's public ``DPMBase.cc`` and
``BaseInteraction.cc``): 14-column 3D and 8-column 2D ``.data`` lines (2D spin stored
negated), 16-column ``.fstat`` lines with three ``#`` header lines per snapshot, each
particle pair written twice and each wall contact once with a negative index.
"""

from __future__ import annotations

import numpy as np
import pytest

import fabric
from fabric.io.mercury import MercuryError, read_mercury

R = 1e-3
K = 1e4  # N/m, a linear spring for the (made-up but consistent) forces


def _fmt(values):
    return " ".join("%.15g" % v for v in values)


def _scene_3d(t):
    """Spheres 0 and 1 on the wall z = 0 (wall index 0), touching each other; 2 free."""
    x = np.array([[0.0 + 0.04 * t, 0.0, 0.99 * R], [1.99 * R + 0.04 * t, 0.0, 0.995 * R], [0.0, 3 * R, 2 * R]])
    v = np.array([[0.04, 0.0, 0.0], [0.04, 0.0, 0.001], [0.0, 0.0, 0.0]])
    w = np.array([[0.0, 30.0, 0.0], [0.0, 40.0, 5.0], [1.0, 2.0, 3.0]])
    r = np.array([R, R, 0.8 * R])
    return x, v, w, r


def _write_3d(tmp_path, times=(0.0, 0.01), wall_sign=-1.0, tamper=None, lone=False):
    data, fstat = [], []
    for t in times:
        x, v, w, r = _scene_3d(t)
        data.append(_fmt([len(r), t, -0.01, -0.01, 0.0, 0.01, 0.01, 0.01]))
        for k in range(len(r)):
            data.append(_fmt([*x[k], *v[k], r[k], 0.1, 0.2, 0.3, *w[k], 0]))
        fstat += [f"# {t:.15g} 0", "# -0.01 -0.01 0 0.01 0.01 0.01", f"# {0.8 * R:.15g} {R:.15g} 0 0 0 0"]
        # pair (0, 1): n from 1 to 0 in the (0, 1) row (force on 0 = fn n + ft t)
        d = x[1] - x[0]
        L = np.linalg.norm(d)
        n01 = d / L
        delta = r[0] + r[1] - L
        c = x[0] + (r[0] - delta / 2) * n01
        tang = np.cross(n01, [0.0, 1.0, 0.0])
        tang /= np.linalg.norm(tang)
        rows = [[t, 0, 1, *c, delta, 1e-7, K * delta, 0.1 * K * delta, *(-n01), *tang],
                [t, 1, 0, *c, delta, 1e-7, K * delta, 0.1 * K * delta, *n01, *(-tang)]]
        if tamper is not None:
            rows[1][tamper[0]] += tamper[1]
        if lone:
            rows = rows[1:]
        fstat += [_fmt(row) for row in rows]
        for k in (0, 1):  # wall contacts: j = -(0) - 1 = -1
            delta_w = r[k] - x[k, 2]
            c = x[k] - np.array([0, 0, r[k] - delta_w / 2])
            fstat.append(_fmt([t, k, -1, *c, delta_w, 0.0, K * delta_w, 0.0, 0, 0, wall_sign, 1, 0, 0]))
    (tmp_path / "run.data").write_text("\n".join(data) + "\n")
    (tmp_path / "run.fstat").write_text("\n".join(fstat) + "\n")
    return str(tmp_path / "run.data"), str(tmp_path / "run.fstat")


@pytest.mark.parametrize("wall_sign", [-1.0, 1.0])  # either orientation of the wall normal is read alike
def test_mercury_3d_pairs_once_walls_apart(tmp_path, wall_sign):
    ds = read_mercury(*_write_3d(tmp_path, wall_sign=wall_sign))
    fabric.validate(ds)
    got = sorted(zip(ds.p.values.tolist(), ds.q.values.tolist(), ds.q_is_wall.values.tolist()))
    assert got == [(0, -1, True), (0, 1, False), (1, -1, True)]
    w = ds.q_is_wall.values
    assert np.all(np.isinf(ds.radius_q.values[:, w])) and np.all(ds.radius_q.values[:, ~w] == R)
    assert np.allclose(ds.normal.values[:, w], [0, 0, -1])
    np.testing.assert_allclose(ds.overlap.values, ds.mercury_overlap.values, rtol=1e-9, atol=1e-18)
    # repulsive contacts: the normal force on q points along n, away from p (wall rows written as
    # MercuryDPM does, fn n = force on the wall, only in the wall_sign = -1 files)
    if wall_sign < 0:
        assert np.all(np.sum(ds.force_normal.values * ds.normal.values, axis=-1) > 0)
    out = fabric.decompose(ds)
    x, v, wv, r = _scene_3d(0.0)
    c0 = np.flatnonzero((ds.p.values == 0) & w)[0]
    # sphere 0 on the wall: material speed at R n = v + w x (-R e_z) = 0.04 - 30 R; the wall is at rest
    assert np.allclose(out.sliding.values[0, c0], [-(0.04 - 30 * R), 0, 0])
    # the contact point moves with the centre (0.04): 0.04 over the wall, 30 R over the sphere; Type 3 = mean
    assert np.allclose(out.rolling_3.values[0, c0], [(0.04 + 30 * R) / 2, 0, 0])
    r3 = ds.radius_p.values[..., None] * np.cross(out.rolling_1.values, ds.normal.values) - out.sliding.values / 2
    assert np.allclose(out.rolling_3.values[:, w], r3[:, w])


def test_mercury_wall_velocity_and_drop(tmp_path):
    files = _write_3d(tmp_path)
    ds = read_mercury(*files, wall_velocity={0: (0.01, 0.0, 0.0)})
    w = ds.q_is_wall.values
    assert np.allclose(ds.velocity_q.values[:, w], [0.01, 0, 0])
    dropped = read_mercury(*files, walls="drop")
    assert dropped.sizes["contact"] == 1 and (dropped.p.values, dropped.q.values) == ([0], [1])
    assert "dropped 4" in dropped.attrs["wall_contacts"]


def test_mercury_pair_rows_must_agree(tmp_path):
    with pytest.raises(MercuryError, match="disagree on fn"):
        read_mercury(*_write_3d(tmp_path, tamper=(8, 1e-3)))
    with pytest.raises(MercuryError, match="opposite n vectors"):
        read_mercury(*_write_3d(tmp_path, tamper=(10, 0.5)))
    ds = read_mercury(*_write_3d(tmp_path, lone=True))  # one partner fixed: its row is absent
    pair = ~ds.q_is_wall.values
    assert ds.sizes["contact"] == 3 and np.all(np.sum(ds.force_normal.values[:, pair] * ds.normal.values[:, pair], -1) > 0)


def test_mercury_2d_spin_sign(tmp_path):
    """A disk rolling without slip on the wall y = 0: v = 0.01 m/s, spin -v/R about z."""
    v, spin = 0.01, -0.01 / R
    y0 = 0.99 * R
    data = [_fmt([1, 0.0, -0.01, -0.01, 0.01, 0.01]), _fmt([0.0, y0, v, 0.0, R, 0.0, -spin, 0])]  # file: minus the spin
    delta = R - y0
    fstat = ["# 0 0", "# -0.01 -0.01 0 0.01 0.01 0", f"# {R} {R} 0 0 0 0",
             _fmt([0.0, 0, -1, 0.0, -delta / 2, 0.0, delta, 0.0, K * delta, 0.0, 0, -1, 0, 0, 0, 0])]
    (tmp_path / "d.data").write_text("\n".join(data) + "\n")
    (tmp_path / "d.fstat").write_text("\n".join(fstat) + "\n")
    ds = read_mercury(str(tmp_path / "d.data"), str(tmp_path / "d.fstat"))
    assert list(ds.i.values) == ["x", "y"] and ds.spin.dims == ("time", "particle")
    assert np.isclose(float(ds.spin[0, 0]), spin)
    out = fabric.decompose(ds)
    assert np.allclose(out.sliding.values, 0.0, atol=1e-15)
    assert np.allclose(out.rolling_3.values, [v, 0.0])


def test_mercury_format_errors(tmp_path):
    (tmp_path / "a.data").write_text(_fmt([1, 0.0, 0, 0, 0, 1, 1, 1]) + "\n" + _fmt([0.0] * 13) + "\n")
    (tmp_path / "a.fstat").write_text("# 0 0\n")
    with pytest.raises(MercuryError, match=r"a.data:2: a 3D particle line has 14 columns, found 13"):
        read_mercury(str(tmp_path / "a.data"), str(tmp_path / "a.fstat"))
    data, _ = _write_3d(tmp_path)
    (tmp_path / "b.fstat").write_text("# 0 0\n" + _fmt([0.0] * 15) + "\n")
    with pytest.raises(MercuryError, match=r"b.fstat:2: an .fstat contact line has 16 columns"):
        read_mercury(data, str(tmp_path / "b.fstat"))
    (tmp_path / "c.fstat").write_text("# 5 0\n" + _fmt([5.0, 0, 1] + [0.0] * 13) + "\n")
    with pytest.raises(MercuryError, match="a time without a snapshot"):
        read_mercury(data, str(tmp_path / "c.fstat"))
