"""``fabric.contacts.contact_point``: p's reference point plus its arm, against the engines' own points.

The engines' contact point is the mid-overlap point ``x_1 + (R_1 - delta/2) n`` (YADE's
``contactPoint``; LAMMPS ``pair granular``'s torque lever ``radi - 0.5*delta``, not dumped:
rebuilt here from the pair dump's own ``x_i - x_j``). With the readers' default arms
(``arms="spheres"``) the point divides the centre distance in the ratio R^p : R^q instead,
``x^p + R^p L / (R^p + R^q) n``: the two differ by ``delta (R^q - R^p) / (2 (R^p + R^q)) n``
exactly (``L = R^p + R^q - delta``), which is what is checked; with ``arms="contact_point"``
the helper gives the engine's point back.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import fabric
from fabric.contacts import contact_point
from fabric.data import sample_path
from fabric.errors import MissingVariable

from . import raise_if_dask_computes


DATA = Path(__file__).parent / "data"
EPS = np.finfo(float).eps


def _dump(path):
    """(box bounds (3, 2), rows) of one text dump, plain numpy (independent of fabric's reader)."""
    with gzip.open(path, "rt") as f:
        lines = f.read().splitlines()
    n = int(lines[3])
    box = np.array([[float(v) for v in lines[5 + k].split()[:2]] for k in range(3)])
    return box, np.loadtxt(lines[9:9 + n], ndmin=2)


def _half_unit(largest: float, digits: int = 10) -> float:
    """Half a unit of the last of ``digits`` significant digits of numbers up to ``largest``."""
    return 0.5 * 10.0 ** (np.floor(np.log10(largest)) - (digits - 1))


@pytest.fixture(scope="module")
def band():
    return fabric.data.load_sample("lammps-band")


def test_band_contact_point_is_lammps_lever_point_to_the_printed_digits(band):
    """On the split-bottom sample (periodic in y, every snapshot): the helper's point equals
    LAMMPS's ``x_i - (R_i - delta/2) (x_i - x_j)/|x_i - x_j|`` plus the ratio point's offset,
    taken to the image next to p. Printed with ``%.10g``: the positions of p and of the
    engine's i (two numbers below 0.04 m) and ``x_i - x_j`` (below 3 mm) each carry half a
    unit of their 10th digit."""
    point = contact_point(band.drop_vars("contact_point"))
    column = {(p, q): k for k, (p, q) in enumerate(zip(band["p"].values.tolist(), band["q"].values.tolist()))}
    got, want = [], []
    flipped = shifted = 0
    for t, step in enumerate(band["step"].values):
        box, atoms = _dump(sample_path("lammps-band") / f"atoms_{step}.dump.gz")
        _, pairs = _dump(sample_path("lammps-band") / f"pairs_{step}.dump.gz")
        at = {int(a): k for k, a in enumerate(atoms[:, 0])}
        i, j = pairs[:, 0].astype(int), pairs[:, 1].astype(int)
        xi = atoms[[at[a] for a in i], 2:5]
        ri, rj = atoms[[at[a] for a in i], 11], atoms[[at[a] for a in j], 11]
        d = pairs[:, 3:6]  # x_i - x_j, the image the pair style used
        length = np.linalg.norm(d, axis=1)
        delta = ri + rj - length
        lever = xi - ((ri - delta / 2) / length)[:, None] * d
        p_is_i = i < j
        normal = np.where(p_is_i[:, None], -d, d) / length[:, None]  # from p to q
        rp, rq = np.where(p_is_i, ri, rj), np.where(p_is_i, rj, ri)
        expected = lever + (delta * (rq - rp) / (2 * (rp + rq)))[:, None] * normal
        # to the image next to p (periodic in y only: "ff pp ff")
        xp = atoms[[at[a] for a in np.minimum(i, j)], 2:5]
        span = box[1, 1] - box[1, 0]
        shift = np.round((expected[:, 1] - xp[:, 1]) / span)
        expected[:, 1] -= shift * span
        flipped += int((~p_is_i).sum())
        shifted += int((shift != 0).sum())
        cols = [column[(min(a, b), max(a, b))] for a, b in zip(i.tolist(), j.tolist())]
        got.append(point.isel(time=t).values[cols])
        want.append(expected)
        # every active contact is in the dump, and nothing else
        assert sorted(cols) == np.flatnonzero(band["active"].isel(time=t).values).tolist()
    assert flipped > 1000 and shifted > 100  # both the p/q flip and the periodic image are exercised
    tolerance = 2 * _half_unit(0.04) + _half_unit(3e-3)
    np.testing.assert_allclose(np.concatenate(got), np.concatenate(want), rtol=0, atol=tolerance)
    assert point.attrs["units"] == "m"
    assert point.dims == ("time", "contact", "i")


@pytest.mark.parametrize("fixture", ["servo", "clumps"])
@pytest.mark.parametrize("arms", ["contact_point", "spheres"])
def test_yade_contact_point_is_yades_own(fixture, arms):
    """YADE's ``contactPoint`` (float64) back from the arms: on the servo-controlled
    deforming periodic cell, and on clumps (p's reference point is its body's centre of
    mass: ``x^p + offset + arm_p``), within 2 eps of the points' size."""
    ds = fabric.io.read_yade(str(DATA / "yade" / fixture / "*.npz"), arms=arms)
    assert ("clumps" in ds.attrs) == (fixture == "clumps")
    engine = ds["contact_point"]
    if arms == "spheres":
        rp, rq = ds["radius_p"], ds["radius_q"]
        engine = engine + ds["overlap"] * (rq - rp) / (2 * (rp + rq)) * ds["normal"]
    point = contact_point(ds.drop_vars("contact_point"))
    active = ds["active"].values
    assert np.isnan(point.values[~active]).all() and np.isfinite(point.values[active]).all()
    scale = float(abs(ds["contact_point"]).max())
    np.testing.assert_allclose(point.values[active], engine.values[active], rtol=0, atol=2 * EPS * scale)


@pytest.fixture(scope="module")
def band_archive(band, tmp_path_factory):
    """Three snapshots of the band sample without ``contact_point``, as a real archive."""
    path = tmp_path_factory.mktemp("band") / "band.nc"
    return fabric.io.to_archive(band.isel(time=slice(0, 3)).drop_vars("contact_point"), path)


def test_contact_point_is_lazy_on_an_archive_and_equal_to_eager(band, band_archive):
    """Opened lazily, only the contact coordinate ``p`` is read (one compute: which particle
    is p); the point stays a dask array, equal to the eager one."""
    with fabric.open_archive(band_archive, chunks={"time": 1, "contact": 1000}) as lazy:
        with raise_if_dask_computes(max_computes=1):
            point = contact_point(lazy)
        assert point.chunks is not None
        xr.testing.assert_allclose(point.compute(), contact_point(band.isel(time=slice(0, 3))), rtol=0, atol=0)


def test_fields_make_the_contact_point_where_it_is_missing(band, band_archive):
    """``coarse_grain`` (so every field, and ``branch_coarse_grain``) gives the same field with
    or without the variable, eagerly and lazily on an archive."""
    from fabric.analyses import fields

    ds = band.isel(time=slice(0, 3))
    grid = dict(along="x", bins=20, width=2e-3, kernel="lucy")
    with_point = fields.number_density(ds, **grid)
    bare = ds.drop_vars("contact_point")
    xr.testing.assert_identical(fields.number_density(bare, **grid), with_point)
    xr.testing.assert_identical(fields.branch_coarse_grain(bare, nodes=2, **grid),
                                fields.branch_coarse_grain(ds, nodes=2, **grid))
    with fabric.open_archive(band_archive, chunks={"time": 1, "contact": 1000}) as lazy:
        with raise_if_dask_computes(max_computes=1):
            density = fields.number_density(lazy, **grid)
        assert density.chunks is not None
        xr.testing.assert_allclose(density.compute(), with_point, rtol=1e-14, atol=0)


def test_a_contact_point_needs_the_position_and_arm(band):
    from fabric.analyses import fields

    bare = band.isel(time=[0]).drop_vars(["contact_point", "position"])
    with pytest.raises(MissingVariable, match=r"\['position'\]"):
        contact_point(bare)
    with pytest.raises(MissingVariable, match="'position' and 'arm_p'"):
        fields.number_density(bare, along="x")
