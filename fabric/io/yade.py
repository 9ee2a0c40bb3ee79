"""YADE snapshots written by ``fabric/io/yade_recorder.py`` (run inside YADE's own Python).

Each snapshot is one ``.npz`` file with the bodies, the real interactions and the
periodic cell; ``read_yade`` loads a series of them into the labelled dataset. The
recorder's docstring lists every key and YADE's conventions; the ones this reader relies
on: ``normal`` points from id1 to id2's image, id2's image is at
``pos[id2] + hSize @ cellDist`` and moves with ``vel[id2] + velGrad @ (hSize @ cellDist)``,
and the stored forces act on id2.

Walls. Interactions of a sphere with a facet, a wall (``utils.wall``) or a box are kept
(``walls="keep"``, the default) as contacts with a flat surface: ``q = -1 - body id``
(coordinate ``q_is_wall``), ``radius_q = inf``, the wall's reference point its body
``pos`` (a facet's centroid, a wall's position), its normal YADE's ``geom.normal``
turned toward the sphere (YADE orders such an interaction wall first: the normal points
from the wall to the sphere), its motion the body's ``vel`` and ``angVel``. They need
the recorder's ``fields="full"`` (the normals). ``walls="drop"`` removes them.
"""

from __future__ import annotations

import os
import warnings
import zipfile
from collections.abc import Iterable

import numpy as np
import pandas as pd

from ..checks import FabricWarning
from .frames import from_frames
from .sources import expand

AXES = ("x", "y", "z")
#: Recorder body kinds: names, and the codes read as flat walls (facet, wall, box).
BODY_KINDS = ("sphere", "facet", "wall", "box", "clump", "other", "none")
_WALL_KINDS = (1, 2, 3)
_REQUIRED = ("time", "iter", "id", "pos", "vel", "angVel", "radius", "kind", "id1", "id2", "cellDist", "hSize", "velGrad", "periodic")


def _load(path) -> dict:
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as err:
        raise ValueError(f"{path}: not a YADE snapshot written by fabric's recorder (.npz): {err}") from None
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise ValueError(f"{path}: not a complete YADE recorder snapshot; missing keys {missing}, found {sorted(data)}")
    return data


def _columns(prefix, values):
    return {f"{prefix}{a}": values[:, k] for k, a in enumerate(AXES)}


def read_yade(
    paths: str | os.PathLike | Iterable,
    *,
    arms: str = "spheres",
    strict: bool = False,
    walls: str = "keep",
) -> "xarray.Dataset":  # noqa: F821
    """Load a series of YADE recorder snapshots.

    Parameters
    ----------
    paths : str, path, or list
        A snapshot file, a glob pattern (e.g. ``"out/snap_*.npz"``) or a list; ordered by
        simulation time whatever the names.
    arms : {"spheres", "contact_point"}
        Arms to the ratio point of the centre distance (default; exact for Type 3 rolling
        with the overlap) or to YADE's ``contactPoint`` (mid-overlap).
    strict : bool
        Error instead of a warning on an unreadable (e.g. half-written) snapshot.
    walls : {"keep", "drop"}
        Contacts with facets, walls and boxes: kept as contacts with a flat wall
        (default; see the module docstring) or dropped (explicitly).

    Returns
    -------
    xarray.Dataset
        Per ``fabric.io.from_frames``; in addition ``force_normal`` and
        ``force_tangential`` (on q), ``yade_incident_velocity`` (YADE's exact relative
        velocity at its contact point, q minus p), ``yade_fabric_tensor`` (time, i, j:
        ``utils.fabricTensor()``), ``yade_stress`` (``utils.getStress()``, negative in
        compression) where the snapshots have them. Units are the scene's (SI).

    Raises
    ------
    ValueError
        A file that is not a recorder snapshot (with its name); interactions with bodies
        that are neither spheres nor walls (clumps, other shapes), or between two walls.
    """
    files = expand(paths, "YADE snapshots")
    snapshots, skipped = [], []
    for f in files:
        try:
            snapshots.append((f, _load(f)))
        except ValueError as err:
            if strict or len(files) == 1:
                raise
            skipped.append(str(err))
    if skipped:
        warnings.warn(f"skipped {len(skipped)} unreadable snapshot(s): {skipped}", FabricWarning, stacklevel=2)
    if not snapshots:
        raise ValueError(f"no readable YADE snapshots in {paths!r}")
    snapshots.sort(key=lambda s: float(s[1]["time"]))

    if walls not in ("keep", "drop"):
        raise ValueError(f"walls must be 'keep' or 'drop', not {walls!r}")
    particles, contacts, boxes, extras = [], [], [], []
    wall_kinds = {}
    for f, d in snapshots:
        t = float(d["time"])
        spheres = d["kind"] == 0
        ids = d["id"]
        particles.append(pd.DataFrame({
            "time": t, "step": int(d["iter"]), "id": ids[spheres],
            **_columns("", d["pos"][spheres]), **_columns("v", d["vel"][spheres]),
            **_columns("w", d["angVel"][spheres]), "radius": d["radius"][spheres],
        }))
        kind = dict(zip(ids.tolist(), d["kind"].tolist()))
        k1 = np.array([kind.get(i, 6) for i in d["id1"].tolist()], dtype=int)
        k2 = np.array([kind.get(i, 6) for i in d["id2"].tolist()], dtype=int)
        wall1, wall2 = np.isin(k1, _WALL_KINDS), np.isin(k2, _WALL_KINDS)
        bad = ~(((k1 == 0) | wall1) & ((k2 == 0) | wall2)) | (wall1 & wall2)
        if bad.any():
            odd = sorted({int(i) for i, k in zip(np.r_[d["id1"][bad], d["id2"][bad]], np.r_[k1[bad], k2[bad]])
                          if k not in (0,)})
            raise ValueError(
                f"{f}: interactions with bodies that are neither spheres nor walls/facets/boxes, or between two "
                f"walls (ids {odd[:10]}, kinds {sorted({BODY_KINDS[k] for k in np.r_[k1[bad], k2[bad]]})})")
        on_wall = wall1 | wall2
        if on_wall.any() and walls == "keep" and "normal" not in d:
            raise ValueError(f"{f}: contacts with walls need the interaction normals (record with "
                             "fields='full'), or drop them with walls='drop'")
        sphere_first = ~wall1  # our id1 is the sphere; id2 the other sphere or the wall
        a = np.where(sphere_first, d["id1"], d["id2"])
        b = np.where(sphere_first, d["id2"], d["id1"])
        flip = np.where(sphere_first, 1.0, -1.0)[:, None]  # YADE's id2 -> our id2
        rows = {"time": t, "id1": a, "id2": b, "id2_is_wall": on_wall, **_columns("image_", d["cellDist"])}
        if on_wall.any() and "normal" in d:
            at = np.searchsorted(ids, b)  # ids are in body order
            at = np.clip(at, 0, len(ids) - 1)
            # YADE's normal points from its id1 to its id2: from the wall to the sphere when the wall is id1
            rows.update(_columns("wall_normal_", np.where(wall1[:, None], d["normal"], -d["normal"])))
            rows.update(_columns("wall_point_", d["pos"][at]))
            rows.update(_columns("wall_v", d["vel"][at]))
            rows.update(_columns("wall_w", d["angVel"][at]))
            for i in b[on_wall].tolist():
                wall_kinds[int(i)] = BODY_KINDS[kind[int(i)]]
        if "contactPoint" in d:
            rows.update(_columns("contact_point_", d["contactPoint"]))
        if "normalForce" in d:
            rows.update(_columns("force_normal_", flip * d["normalForce"]))
            rows.update(_columns("force_tangential_", flip * d["shearForce"]))
        contacts.append(pd.DataFrame(rows))
        h, rate = d["hSize"], d["velGrad"] @ d["hSize"]
        box = {"time": t, **{f"origin_{a}": 0.0 for a in AXES}}
        for r, a in enumerate(AXES):
            box[f"periodic_{a}"] = bool(d["periodic"])
            for c, b in enumerate(AXES):
                box[f"cell_{a}{b}"] = h[r, c]
                box[f"cell_rate_{a}{b}"] = rate[r, c]  # dH/dt = velGrad H, exact
        boxes.append(box)
        extras.append(d)
    ds = from_frames(
        pd.concat(particles, ignore_index=True),
        pd.concat(contacts, ignore_index=True),
        pd.DataFrame(boxes),
        arms=arms,
        source=str(paths),
        wall_policy=walls,
        attrs={
            "source": "YADE",
            "engine": "YADE",
            "engine_version": str(extras[0].get("yadeVersion", "unknown")),
            "cell_rate_source": "YADE's O.cell.velGrad @ O.cell.hSize in each snapshot",
            "files": f"{len(files)} snapshots from {paths}",
        },
    )
    ds.attrs["cell_rate_source"] = "YADE's O.cell.velGrad @ O.cell.hSize in each snapshot"
    if wall_kinds and walls == "keep":
        ds.attrs["wall_kinds"] = ", ".join(f"{k}: {v}" for k, v in sorted(wall_kinds.items()))
    _add_engine_variables(ds, extras)
    return ds


def _add_engine_variables(ds, snapshots):
    """YADE's own per-contact and per-snapshot results, kept for comparison."""
    if all("fabricTensor" in d for d in snapshots):
        ds["yade_fabric_tensor"] = (("time", "i", "j"), np.stack([d["fabricTensor"] for d in snapshots]),
                                    {"long_name": "YADE utils.fabricTensor(): raw (1/N_c) sum n n", "units": "1"})
    if all("stress" in d for d in snapshots):
        ds["yade_stress"] = (("time", "i", "j"), np.stack([d["stress"] for d in snapshots]),
                             {"long_name": "YADE utils.getStress() (negative in compression)", "units": "Pa"})
    if all("incidentVel" in d for d in snapshots):
        values = np.full(ds["normal"].shape, np.nan)
        pairs = {(int(p), int(q)): c for c, (p, q) in enumerate(zip(ds["p"].values, ds["q"].values))}
        for t, d in enumerate(snapshots):
            kind = dict(zip(d["id"].tolist(), d["kind"].tolist()))
            for k, (a, b) in enumerate(zip(d["id1"].tolist(), d["id2"].tolist())):
                if kind[a] in _WALL_KINDS or kind[b] in _WALL_KINDS:  # (sphere, -1 - wall)
                    key = (b, -1 - a) if kind[a] in _WALL_KINDS else (a, -1 - b)
                    sign = 1.0 if key[0] == a else -1.0
                else:
                    key, sign = (min(a, b), max(a, b)), (1.0 if a < b else -1.0)
                if key in pairs:  # wall contacts are absent with walls="drop"
                    values[t, pairs[key]] = sign * d["incidentVel"][k]
        ds["yade_incident_velocity"] = (("time", "contact", "i"), values, {
            "units": "m s-1",
            "long_name": "YADE's velocity of q's material relative to p's at YADE's contact point",
        })


def iter_yade(
    paths: str | os.PathLike | Iterable,
    *,
    block: int = 64,
    skip_times: Iterable[float] | None = None,
    on_file=None,
    arms: str = "spheres",
    strict: bool = False,
    walls: str = "keep",
):
    """Read YADE recorder snapshots block by block: :func:`read_yade` in bounded memory.

    Parameters
    ----------
    paths, arms, strict, walls
        As for :func:`read_yade`.
    block : int
        Snapshots per yielded dataset.
    skip_times : iterable of float, optional
        Snapshot times [s] not to read (those already archived, when resuming).
    on_file : callable, optional
        ``on_file(path, n_bytes)`` after each snapshot is read (progress reporting).

    Yields
    ------
    xarray.Dataset
        Consecutive time blocks of what :func:`read_yade` returns, each holding the
        contacts active in it, with the attributes of the whole series.

    Notes
    -----
    Only the ``time`` entry of every file is read up front (to order the series); each
    block is then read whole. Every quantity is per snapshot (YADE stores the cell rate),
    so the blocks equal the one-shot reader's slices exactly.
    """
    if block < 1:
        raise ValueError(f"block must be at least 1 snapshot, not {block}")
    files = expand(paths, "YADE snapshots")
    timed, skipped = [], []
    for f in files:
        try:
            with np.load(f, allow_pickle=False) as z:
                timed.append((float(z["time"]), f))
        except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as err:
            if strict or len(files) == 1:
                _load(f)  # raises the one-shot reader's error
                raise ValueError(f"{f}: not a YADE snapshot written by fabric's recorder (.npz): {err}") from None
            skipped.append(f"{f}: not a YADE snapshot written by fabric's recorder (.npz): {err}")
    if skipped:
        warnings.warn(f"skipped {len(skipped)} unreadable snapshot(s): {skipped}", FabricWarning, stacklevel=2)
    if not timed:
        raise ValueError(f"no readable YADE snapshots in {paths!r}")
    timed.sort(key=lambda tf: tf[0])
    if skip_times is not None:
        done = np.asarray(list(skip_times), dtype=np.float64)
        timed = [(t, f) for t, f in timed if not np.isin(t, done)]
    attrs = {"files": f"{len(files)} snapshots from {paths}"}
    for k in range(0, len(timed), block):
        group = [f for _, f in timed[k:k + block]]
        ds = read_yade(group, arms=arms, strict=strict, walls=walls)
        if on_file is not None:
            for f in group:
                on_file(str(f), os.path.getsize(f))
        ds.attrs.update(attrs)
        yield ds
