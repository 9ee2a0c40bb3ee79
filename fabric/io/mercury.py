"""MercuryDPM output: ``read_mercury(data, fstat)``, particles from ``.data``, contacts from ``.fstat``.

MercuryDPM is not packaged for Debian or PyPI, so no fixture here was written by it: the
layout below was taken from MercuryDPM's public source (read, not copied) and the tests
(``tests/test_io_mercury.py``) are format tests on hand-written files.

``.data`` (``DPMBase::outputXBallsData``; read back by ``DPMBase::readNextDataFile``, in
``Kernel/DPMBase.cc`` of the MercuryDPM 0.x/1.0 sources, e.g. GitHub ``gladk/MercuryDPM``):
one block per snapshot, a header line then one line per particle, in particle-index order
(the index is the particle's id here and in the ``.fstat``).

* 3D ("format 14"): header ``N t xmin ymin zmin xmax ymax zmax``; particle line
  ``x y z vx vy vz r ax ay az wx wy wz info`` (14 columns: position, velocity, radius,
  orientation angles, angular velocity, an info/species column).
* 2D ("format 8"): header ``N t xmin ymin xmax ymax``; particle line
  ``x y vx vy r a w info`` (8 columns) where ``a`` and ``w`` are MINUS the orientation and
  angular velocity about z (the reader of format 8 sets ``-a`` and ``-w``): the spin is
  negated here.

``.fstat`` (``DPMBase::writeFstatHeader`` and ``BaseInteraction::writeToFStat(os, time)``,
``Kernel/Interactions/BaseInteraction.cc``, e.g. GitHub ``kuwt/MercuryDPM_fork``): per
snapshot three comment lines ``# t 0``, ``# xmin ymin zmin xmax ymax zmax``,
``# rmin rmax 0 0 0 0``, then one line per (interaction, non-fixed particle) with 17
columns::

    t  i  j  cx cy cz  delta  delta_t  fn  ft  nx ny nz  tx ty tz

``i`` is a particle index; ``j`` another particle's index or, for a wall, ``-(wall index)
- 1`` (negative); ``c`` the contact point, ``delta`` the overlap, ``delta_t`` the
tangential overlap (spring length), ``fn``/``ft`` the normal and tangential force
magnitudes, ``n``/``t`` unit vectors. A particle pair is written twice, ``(i, j)`` and
``(j, i)`` with ``n``, ``t`` negated, and ``fn n + ft t`` is the force on ``i``; a wall
contact once, where (an old MercuryDPM sign quirk) ``fn n + ft t`` is the force on the
wall. This reader keeps one row per pair (``i < j``), checks that the two agree (same
contact point, overlap and forces, opposite vectors) and raises where they do not.

Walls become contacts with a flat wall (``walls="keep"``; ``q = -1 - wall index``,
coordinate ``q_is_wall``, ``radius_q = inf``) whose normal is the ``.fstat`` normal
turned toward the particle and whose reference point is the point of the plane under
the particle, ``x + (r - delta) n`` with the engine's overlap (MercuryDPM's own contact
point is mid-overlap, inside the wall). The files do not
hold the walls' motion: walls are at rest unless ``wall_velocity=`` gives it.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping

import numpy as np
import pandas as pd

from ..errors import MercuryError
from .frames import FrameError, from_frames
from .sources import expand

FSTAT_COLUMNS = ("t", "i", "j", "cx", "cy", "cz", "delta", "delta_t", "fn", "ft",
                 "nx", "ny", "nz", "tx", "ty", "tz")


def _numbers(line: str, path, number: int):
    try:
        return [float(v) for v in line.split()]
    except ValueError:
        raise MercuryError(f"{path}:{number}: not a line of numbers: {line.strip()[:80]!r}") from None


def _read_data(paths) -> tuple[pd.DataFrame, int]:
    """Particle frame of ``.data`` file(s), and the dimension (2 or 3)."""
    rows, dim = [], None
    for path in paths:
        with open(path) as f:
            lines = f.readlines()
        k = 0
        while k < len(lines):
            if not lines[k].strip():
                k += 1
                continue
            head = _numbers(lines[k], path, k + 1)
            this = {6: 2, 8: 3}.get(len(head))
            if this is None:
                raise MercuryError(f"{path}:{k + 1}: a .data header has 6 (2D) or 8 (3D) numbers "
                                   f"(N t xmin ymin [zmin] xmax ymax [zmax]), found {len(head)}")
            if dim is not None and this != dim:
                raise MercuryError(f"{path}:{k + 1}: a {this}D snapshot in a {dim}D series")
            dim = this
            n, t = int(head[0]), head[1]
            width = 14 if dim == 3 else 8
            for m in range(n):
                number = k + 2 + m
                if number > len(lines):
                    raise MercuryError(f"{path}: the snapshot at line {k + 1} announces {n} particles, the file "
                                       f"ends after {m}")
                values = _numbers(lines[number - 1], path, number)
                if len(values) != width:
                    raise MercuryError(f"{path}:{number}: a {dim}D particle line has {width} columns, found "
                                       f"{len(values)}")
                if dim == 3:
                    x, y, z, vx, vy, vz, r, _, _, _, wx, wy, wz, _ = values
                    rows.append((t, m, x, y, z, vx, vy, vz, wx, wy, wz, r))
                else:
                    x, y, vx, vy, r, _, w, _ = values
                    rows.append((t, m, x, y, vx, vy, -w, r))  # format 8 stores minus the spin
            k += n + 1
    if dim is None:
        raise MercuryError(f"no snapshot in the .data files {list(paths)}")
    names = (("time", "id", "x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz", "radius") if dim == 3
             else ("time", "id", "x", "y", "vx", "vy", "wz", "radius"))
    return pd.DataFrame(rows, columns=names), dim


def _read_fstat(paths) -> pd.DataFrame:
    """Contact rows of ``.fstat`` file(s), with the file and line of each."""
    rows, where = [], []
    for path in paths:
        with open(path) as f:
            for number, line in enumerate(f, 1):
                if not line.strip() or line.lstrip().startswith("#"):
                    continue
                values = _numbers(line, path, number)
                if len(values) != len(FSTAT_COLUMNS):
                    raise MercuryError(f"{path}:{number}: an .fstat contact line has {len(FSTAT_COLUMNS)} columns "
                                       f"({' '.join(FSTAT_COLUMNS)}), found {len(values)}")
                rows.append(values)
                where.append(f"{path}:{number}")
    frame = pd.DataFrame(rows, columns=FSTAT_COLUMNS)
    frame["where"] = where
    for c in ("i", "j"):
        if (frame[c] != np.round(frame[c])).any():
            k = int(np.flatnonzero((frame[c] != np.round(frame[c])).to_numpy())[0])
            raise MercuryError(f"{frame['where'].iloc[k]}: index column {c} holds {frame[c].iloc[k]}, not an integer")
        frame[c] = frame[c].astype(np.int64)
    return frame


def _one_row_per_pair(rows: pd.DataFrame, rtol: float, atol: float) -> pd.DataFrame:
    """Keep ``i < j`` of the two rows of each particle pair, after checking they agree."""
    walls = rows[rows["j"] < 0]
    pairs = rows[rows["j"] >= 0]
    if pairs.duplicated(["t", "i", "j"]).any():
        k = int(np.flatnonzero(pairs.duplicated(["t", "i", "j"]).to_numpy())[0])
        raise MercuryError(f"{pairs['where'].iloc[k]}: the pair ({pairs['i'].iloc[k]}, {pairs['j'].iloc[k]}) "
                           "appears twice in the same order at one time")
    first = pairs[pairs["i"] < pairs["j"]]
    second = pairs[pairs["i"] > pairs["j"]].rename(columns={"i": "j", "j": "i"})
    both = first.merge(second, on=["t", "i", "j"], how="outer", suffixes=("", "_2"), indicator=True)
    for name in ("cx", "cy", "cz", "delta", "delta_t", "fn", "ft"):
        a, b = both[name].to_numpy(), both[f"{name}_2"].to_numpy()
        bad = (both["_merge"] == "both").to_numpy() & ~np.isclose(a, b, rtol=rtol, atol=atol * _scale(a, b))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise MercuryError(f"the two .fstat rows of the pair ({both['i'].iloc[k]}, {both['j'].iloc[k]}) at t = "
                               f"{both['t'].iloc[k]} disagree on {name}: {a[k]!r} ({both['where'].iloc[k]}) and "
                               f"{b[k]!r} ({both['where_2'].iloc[k]})")
    for name in ("nx", "ny", "nz", "tx", "ty", "tz"):
        a, b = both[name].to_numpy(), both[f"{name}_2"].to_numpy()
        bad = (both["_merge"] == "both").to_numpy() & ~np.isclose(a, -b, rtol=rtol, atol=max(atol, 1e-12))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise MercuryError(f"the two .fstat rows of the pair ({both['i'].iloc[k]}, {both['j'].iloc[k]}) at t = "
                               f"{both['t'].iloc[k]} do not have opposite {name[0]} vectors: {a[k]!r} "
                               f"({both['where'].iloc[k]}) and {b[k]!r} ({both['where_2'].iloc[k]})")
    only_second = (both["_merge"] == "right_only").to_numpy()
    kept = both.copy()
    for name in FSTAT_COLUMNS[3:10] + ("where",):
        kept.loc[only_second, name] = both.loc[only_second, f"{name}_2"]
    for name in FSTAT_COLUMNS[10:]:  # a lone (j, i) row: turn its vectors to the i < j order
        kept.loc[only_second, name] = -both.loc[only_second, f"{name}_2"]
    kept = kept[list(FSTAT_COLUMNS) + ["where"]]
    return pd.concat([kept, walls], ignore_index=True)


def _scale(a, b):
    m = np.nanmax(np.abs(np.r_[a, b])) if len(a) else 1.0
    return m if m > 0 else 1.0


def read_mercury(
    data: str | os.PathLike | Iterable,
    fstat: str | os.PathLike | Iterable,
    *,
    walls: str = "keep",
    wall_velocity: Mapping[int, Iterable[float]] | None = None,
    arms: str = "spheres",
    rtol: float = 1e-6,
    atol: float = 1e-9,
    version: str | None = None,
) -> "xarray.Dataset":  # noqa: F821
    """Load a MercuryDPM run from its ``.data`` (particles) and ``.fstat`` (contacts) output.

    Parameters
    ----------
    data, fstat : str, path or list
        The files (a path, a glob pattern, or a list; one or many snapshots each), in the
        layouts of the module docstring. Snapshots are matched by their time.
    walls : {"keep", "drop"}
        Contacts with walls (negative ``j`` in the ``.fstat``): kept as contacts with a
        flat wall (default) or dropped.
    wall_velocity : mapping, optional
        ``{wall index: (vx, vy[, vz])}`` for moving walls (constant); others are at rest.
    arms : {"spheres", "contact_point"}
        As for :func:`fabric.io.from_frames` (``contact_point``: MercuryDPM's).
    rtol, atol : float
        Tolerances of the check that the two rows of a pair agree (``atol`` relative to
        the largest value of the column).
    version : str, optional
        The MercuryDPM version, for ``attrs``.

    Returns
    -------
    xarray.Dataset
        Per :func:`fabric.io.from_frames` (2D scenes with ``i = ("x", "y")`` and scalar
        spins), with ``contact_point``, ``force_normal``, ``force_tangential`` (on q) and
        ``mercury_overlap`` (the ``.fstat`` delta).

    Raises
    ------
    MercuryError
        A malformed line (file and line named), the two rows of a pair disagreeing, or
        snapshot times present in one file only.
    """
    data_files = [str(p) for p in expand(data, "MercuryDPM .data files")]
    fstat_files = [str(p) for p in expand(fstat, "MercuryDPM .fstat files")]
    particles, dim = _read_data(data_files)
    rows = _read_fstat(fstat_files)
    axes = ("x", "y", "z")[:dim]
    times = np.unique(particles["time"].to_numpy())
    # the two files print the time alike, but match to a relative 1e-9 to be safe
    at = np.clip(np.searchsorted(times, rows["t"].to_numpy()), 0, len(times) - 1)
    lo = np.clip(at - 1, 0, len(times) - 1)
    near = np.where(np.abs(times[lo] - rows["t"].to_numpy()) < np.abs(times[at] - rows["t"].to_numpy()), lo, at)
    ok = np.isclose(times[near], rows["t"].to_numpy(), rtol=1e-9, atol=0)
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        raise MercuryError(f"{rows['where'].iloc[k]}: contacts at t = {rows['t'].iloc[k]}, a time without a "
                           f"snapshot in the .data files ({data_files[0]}...)")
    rows["t"] = times[near]
    rows = _one_row_per_pair(rows, rtol, atol)
    wall = (rows["j"] < 0).to_numpy()
    n = rows[["nx", "ny", "nz"]].to_numpy()
    t = rows[["tx", "ty", "tz"]].to_numpy()
    f_first = rows[["fn"]].to_numpy() * n + rows[["ft"]].to_numpy() * t
    # force on id2: pair rows give the force on i (= id1), wall rows the force on the wall (= id2)
    f_on_2 = np.where(wall[:, None], f_first, -f_first)
    fn_on_2 = np.sum(f_on_2 * n, axis=1, keepdims=True) * n
    frame = {"time": rows["t"].to_numpy(), "id1": rows["i"].to_numpy(),
             "id2": np.where(wall, -rows["j"].to_numpy() - 1, rows["j"].to_numpy()), "id2_is_wall": wall}
    # a point ON the wall plane, from the particle, its radius and the engine's overlap
    # (MercuryDPM's contact point is mid-overlap, inside the wall)
    key = pd.MultiIndex.from_arrays([particles["time"].to_numpy(), particles["id"].to_numpy()])
    where = key.get_indexer(pd.MultiIndex.from_arrays([rows["t"].to_numpy(), rows["i"].to_numpy()]))
    if (where < 0).any():
        k = int(np.flatnonzero(where < 0)[0])
        raise MercuryError(f"{rows['where'].iloc[k]}: particle index {rows['i'].iloc[k]} is not in the .data "
                           f"snapshot at t = {rows['t'].iloc[k]}")
    x_i = particles[list(axes)].to_numpy()[where]
    r_i = particles["radius"].to_numpy()[where]
    toward_wall = n[:, :dim] * np.sign(np.sum((rows[[f"c{a}" for a in axes]].to_numpy() - x_i) * n[:, :dim], axis=1)
                                       + (np.sum((rows[[f"c{a}" for a in axes]].to_numpy() - x_i) * n[:, :dim],
                                                 axis=1) == 0))[:, None]
    plane = x_i + (r_i - rows["delta"].to_numpy())[:, None] * toward_wall
    for k, a in enumerate(axes):
        frame[f"contact_point_{a}"] = rows[f"c{a}"].to_numpy()
        frame[f"force_normal_{a}"] = fn_on_2[:, k]
        frame[f"force_tangential_{a}"] = (f_on_2 - fn_on_2)[:, k]
        frame[f"wall_point_{a}"] = np.where(wall, plane[:, k], np.nan)
        frame[f"wall_normal_{a}"] = np.where(wall, n[:, k], np.nan)  # turned toward the particle by from_frames
        frame[f"wall_v{a}"] = 0.0
    for a in (("x", "y", "z") if dim == 3 else ("z",)):
        frame[f"wall_w{a}"] = 0.0
    frame["mercury_overlap"] = rows["delta"].to_numpy()
    contacts = pd.DataFrame(frame)
    for index, v in (wall_velocity or {}).items():
        v = list(v)
        if len(v) != dim:
            raise ValueError(f"wall_velocity[{index}] has {len(v)} components; the scene is {dim}D")
        sel = wall & (contacts["id2"].to_numpy() == int(index))
        for k, a in enumerate(axes):
            contacts.loc[sel, f"wall_v{a}"] = float(v[k])
    if (wall & (np.abs(n[:, 2]) > 1e-12 if dim == 2 else False)).any():
        raise MercuryError("a 2D run with a wall normal out of the plane")
    try:
        ds = from_frames(particles, contacts, planar=(dim == 2), arms=arms, wall_policy=walls,
                         source=f"{data_files[0]} + {fstat_files[0]}",
                         attrs={"engine": "MercuryDPM", "engine_version": version or "unknown",
                                "source_data": ", ".join(data_files), "source_fstat": ", ".join(fstat_files),
                                "force_convention": ".fstat: force on i = fn n + ft t (pairs), on the wall (walls); "
                                                    "stored: the force on q",
                                "wall_motion": "walls at rest" if not wall_velocity else
                                               f"wall_velocity={dict(wall_velocity)!r}, other walls at rest"})
    except FrameError as err:
        raise MercuryError(str(err)) from None
    # the engine's overlap, kept for comparison
    values = np.full(ds["active"].shape, np.nan)
    key = {(int(p), int(q)): c for c, (p, q) in enumerate(zip(ds["p"].values, ds["q"].values))}
    tindex = np.searchsorted(ds["time"].values, contacts["time"].to_numpy())
    kept = contacts if walls == "keep" else contacts[~wall]
    for ti, a, b, w, d in zip(tindex[kept.index], kept["id1"], kept["id2"], kept["id2_is_wall"], kept["mercury_overlap"]):
        values[ti, key[(a, -1 - b) if w else (min(a, b), max(a, b))]] = d
    ds["mercury_overlap"] = (("time", "contact"), values, {"units": "m", "long_name": "MercuryDPM's overlap (.fstat delta)"})
    return ds
