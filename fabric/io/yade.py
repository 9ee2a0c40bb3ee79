"""YADE snapshots written by ``fabric/io/yade_recorder.py`` (run inside YADE's own Python).

Each snapshot is one ``.npz`` file with the bodies, the real interactions and the
periodic cell; ``read_yade`` loads a series of them into the labelled dataset. The
recorder's docstring lists every key and YADE's conventions; the ones this reader relies
on: ``normal`` points from id1 to id2's image, id2's image is at
``pos[id2] + hSize @ cellDist`` and moves with ``vel[id2] + velGrad @ prevHSize @ cellDist``,
and the stored forces act on id2.

Periodic images and the time level. YADE starts each step with the cell update
(``Cell::integrateAndUpdate``: ``prevHSize = hSize``, then ``hSize += dt velGrad hSize``)
and moves an image with ``velGrad @ prevHSize @ cellDist`` (``Cell::intrShiftVel``), the
cell's rate over the step before the snapshot: ``(hSize - prevHSize) / dt``, exactly the
leapfrog rate that goes with YADE's mid-step velocities. The dataset's ``cell_rate`` is
that matrix, ``velGrad @ prevHSize``, so the image velocity ``cell_rate @ image`` is
YADE's own; ``cell`` is ``hSize`` (positions, geometry and forces of the snapshot's
instant). ``velGrad @ hSize`` differs from it by ``dt velGrad @ velGrad @ prevHSize``:
nothing in simple shear in one plane; on the servo-controlled y-z shear fixture
(``tests/data/yade/servo``) up to 2.9e-5 (median 1.4e-6) of a boundary contact's relative
velocity. Snapshots of recorder version 1 have no ``prevHSize``; it is rebuilt as
``solve(I + dt velGrad, hSize)``, the cell update inverted, exact to rounding (2e-16 of
``hSize``; the cell update does not depend on ``homoDeform``) where the recorder ran
between InteractionLoop and NewtonIntegrator (the documented place: velGrad is then the
one the step's update used) and no TimeStepper changed ``dt`` within the step. A
recorded ``prevHSize`` that does not satisfy ``hSize = (I + dt velGrad) prevHSize`` (a
recorder after NewtonIntegrator with a changing velGrad) is reported with a
``FabricWarning`` and the bound on the image velocity. ``ds.attrs`` say which
(``cell_rate_source``, ``image_velocity_source``, ``time_level``).

Walls. Interactions of a sphere with a facet, a wall (``utils.wall``) or a box are kept
(``walls="keep"``, the default) as contacts with a flat surface: ``q = -1 - body id``
(coordinate ``q_is_wall``), ``radius_q = inf``, the wall's reference point its body
``pos`` (a facet's centroid, a wall's position), its normal YADE's ``geom.normal``
turned toward the sphere (YADE orders such an interaction wall first: the normal points
from the wall to the sphere), its motion the body's ``vel`` and ``angVel``. They need
the recorder's ``fields="full"`` (the normals). ``walls="drop"`` removes them. A series
whose snapshots hold wall bodies is a series with walls: with ``walls="keep"`` every
snapshot, and every block of :func:`iter_yade`, has the coordinate ``q_is_wall`` and the
``wall_*`` variables, also where no sphere touches a wall (False, NaN), and the
attributes ``wall_contacts`` (what was done, without counts) and ``wall_kinds`` (every
wall body of the series, ``"0-1: facet, 2-5: wall"``), so that the blocks of a series fit
one archive and equal the one-shot reader's slices.

Clumps and orientations. Each sphere that is a clump member (the recorder's
``clumpId``) is read as part of a rigid body: a contact between members of two clumps
is a contact between the two bodies, measured at their centres of mass (coordinates
``body_p``, ``body_q``; the clumps' state ``clump_position``, ``clump_velocity``,
``clump_spin``, ``clump_orientation``), see :mod:`fabric.io.yade_clumps`. Where every
snapshot has ``ori`` (recorder version 3, or ``fields="extra"``), the particles'
``orientation`` (w, x, y, z) is read too.

Moments. Where the physics has them (``CohFrictPhys``: rolling and twisting moments of
``Law2_ScGeom6D_CohFrictPhys_CohesionMoment``), the recorder stores ``momentBending`` and
``momentTwist``, the moments YADE applies on id2 (id1 gets minus them; verified by the
torque balance in ``fixtures/yade/periodic_shear.py``), NaN rows for physics without
moments. They become ``torque_rolling`` (the bending moment on q: the recorded one where
q is YADE's id2, minus it where q is YADE's id1, e.g. the wall of a wall-first
interaction) and ``torque_twisting`` (the twist moment's component along YADE's normal,
which is the same number about the normal from p to q whichever of id1, id2 is q: the
moment and the normal flip together), in N m. A series whose rows are all NaN (or which
lacks the keys: ``fields="kinematics"``) has neither variable.
"""

from __future__ import annotations

import copy
import os
import warnings
import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from ..checks import FabricWarning
from ..errors import YadeError
from .damage import Damage, natural_key, settle
from .frames import check_wall_policy, from_frames, with_wall_layout
from .sources import expand
from .yade_clumps import add_orientation, as_bodies, internal, membership, warn_internal

AXES = ("x", "y", "z")
#: Recorder body kinds: names, and the codes read as flat walls (facet, wall, box).
BODY_KINDS = ("sphere", "facet", "wall", "box", "clump", "other", "none")
_WALL_KINDS = (1, 2, 3)
#: What a message about a file that is no recorder snapshot tells the user to do instead.
FOREIGN_HINT = ("; record YADE runs with fabric's recorder (`fabric yade-recorder` prints the lines for a YADE "
                "script), or build a dataset from your own arrays with fabric.io.from_frames")
_REQUIRED = ("time", "iter", "id", "pos", "vel", "angVel", "radius", "kind", "id1", "id2", "cellDist", "hSize", "velGrad", "periodic")


def _load(path) -> dict:
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:  # closed also if np.load fails
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, zlib.error) as err:
        raise YadeError(f"{path}: not a YADE snapshot written by fabric's recorder (.npz): {err}{FOREIGN_HINT}") from None
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise YadeError(f"{path}: not a complete YADE recorder snapshot; missing keys {missing}, found {sorted(data)}"
                         f"{FOREIGN_HINT}")
    return data


def _scan(path, series) -> float:
    """The time [s] of one snapshot, its wall bodies and moments taken into ``series``.

    Reads only the entries needed (``time``, ``id``, ``kind``, the moments until a finite
    row is found). Raises ValueError, naming the file, as :func:`_load` does.
    """
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            missing = [k for k in _REQUIRED if k not in z.files]
            if not missing:
                t = float(z["time"])
                series.add(z)
            found = sorted(z.files)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError, zlib.error) as err:
        raise YadeError(f"{path}: not a YADE snapshot written by fabric's recorder (.npz): {err}{FOREIGN_HINT}") from None
    if missing:
        raise YadeError(f"{path}: not a complete YADE recorder snapshot; missing keys {missing}, found {found}{FOREIGN_HINT}")
    return t


#: Largest |hSize - (I + dt velGrad) prevHSize| / max|hSize| that is rounding: YADE's update
#: is one product and one sum of 3x3 matrices (2e-16 seen on every fixture).
_CELL_ROUNDING = 16 * np.finfo(float).eps

_RATE_RECORDED = ("YADE's O.cell.velGrad @ O.cell.prevHSize (recorded) in each snapshot: the image velocity "
                  "YADE uses (Cell::intrShiftVel), the cell's rate (hSize - prevHSize)/dt over the step before "
                  "the snapshot")
_RATE_REBUILT = ("YADE's O.cell.velGrad @ prevHSize in each snapshot, prevHSize rebuilt as solve(I + dt velGrad, "
                 "hSize) (recorder version 1): YADE's cell update inverted, exact to rounding where the recorder ran "
                 "between InteractionLoop and NewtonIntegrator and dt did not change within the step")
_RATE_DT_ESTIMATED = ("YADE's O.cell.velGrad @ prevHSize in each snapshot, prevHSize rebuilt as solve(I + dt velGrad, "
                      "hSize) with dt estimated as time/iter (the snapshot has no dt: warned, with the bound)")
_IMAGE_VELOCITY = ("q's image moves with velocity_q + cell_rate @ image: YADE's Cell::intrShiftVel, "
                   "velGrad @ prevHSize @ cellDist")
_TIME_LEVEL = ("YADE iteration `step` of each snapshot (recorder between InteractionLoop and NewtonIntegrator): "
               "position, cell, geometry and forces at `time`; velocity, spin and cell_rate are YADE's leapfrog "
               "mid-step values, over the step from time - dt to time (v(t - dt/2), cell_rate = (hSize - prevHSize)/dt)")


def _check_finite(path, d) -> None:
    """ValueError naming the file and the body (or the cell entry) where a value is NaN or inf."""
    for key in ("pos", "vel", "angVel"):
        bad = ~np.isfinite(d[key]).all(axis=1)
        if bad.any():
            ids = d["id"][bad]
            raise YadeError(f"{path}: body {int(ids[0])} has a non-finite {key} {d[key][bad][0].tolist()} "
                             f"({int(bad.sum())} bodies in all, ids {ids[:10].tolist()}); expected finite values")
    sphere = d["kind"] == 0
    bad = sphere & ~(np.isfinite(d["radius"]) & (d["radius"] > 0))
    if bad.any():
        raise YadeError(f"{path}: sphere {int(d['id'][bad][0])} has radius {float(d['radius'][bad][0])!r}; "
                         "expected a finite radius > 0")
    for key in ("hSize", "velGrad", "prevHSize", "dt"):
        if key in d and not np.isfinite(d[key]).all():
            raise YadeError(f"{path}: the cell's {key} is not finite: {np.asarray(d[key]).tolist()}")


def _cell_how(keys) -> str:
    """How a snapshot's prevHSize is had: ``"recorded"``, ``"rebuilt"`` (from ``dt``) or ``"dt estimated"``."""
    return "recorded" if "prevHSize" in keys else "rebuilt" if "dt" in keys else "dt estimated"


def _prev_hsize(d):
    """``(prevHSize, how, bound)`` of one snapshot: recorded, or rebuilt from ``hSize``, ``velGrad``, ``dt``.

    ``how`` is ``"recorded"``, ``"rebuilt"`` or ``"dt estimated"`` (no ``dt``: taken as
    time/iter). ``bound`` [m/s per cell period] is how far the image velocity may be off
    where that is more than rounding: a recorded prevHSize that does not follow from
    YADE's cell update (``|hSize - (I + dt velGrad) prevHSize| / dt``), or an estimated dt
    (``|velGrad @ velGrad @ hSize| dt``, first order); else 0.
    """
    h, grad = d["hSize"], d["velGrad"]
    how = _cell_how(_keys(d))
    if how == "recorded":
        prev, bound = d["prevHSize"], 0.0
        if "dt" in d and float(d["dt"]) > 0:
            dt = float(d["dt"])
            residual = np.abs(h - prev - dt * grad @ prev).max()
            if residual > _CELL_ROUNDING * np.abs(h).max():
                bound = float(residual / dt)
        return prev, "recorded", bound
    if how == "rebuilt":
        return np.linalg.solve(np.eye(3) + float(d["dt"]) * grad, h), "rebuilt", 0.0
    iters = int(d["iter"])
    dt = float(d["time"]) / iters if iters > 0 else 0.0
    bound = float(np.abs(grad @ grad @ h).max()) * dt if iters > 0 else (np.inf if np.abs(grad).max() > 0 else 0.0)
    return np.linalg.solve(np.eye(3) + dt * grad, h), "dt estimated", bound


def _warn_cell(notes) -> None:
    """One FabricWarning per kind for ``[(path, how, bound), ...]`` of the snapshots with a bound > 0."""
    for how, message in (("recorded", _late_cell_message), ("dt estimated", _guessed_dt_message)):
        found = [(f, b) for f, h, b in notes if h == how and b > 0]
        if found:
            path, bound = max(found, key=lambda fb: fb[1])
            warnings.warn(message(len(found), path, bound), FabricWarning, stacklevel=4)


def _late_cell_message(n, path, bound) -> str:
    return (f"{n} snapshot(s) with hSize != (I + dt velGrad) prevHSize beyond rounding (e.g. {path}): "
            "velGrad or dt changed after the step's cell update (a recorder after NewtonIntegrator with a changing "
            "velGrad, or a TimeStepper); the image velocity velGrad @ prevHSize @ cellDist may be off by up to "
            f"{bound:.3g} m/s per cell period")


def _guessed_dt_message(n, path, bound) -> str:
    return (f"{n} snapshot(s) without dt (e.g. {path}): YADE's prevHSize = solve(I + dt velGrad, "
            "hSize) rebuilt with dt = time/iter (the mean step: exact for a constant dt); the image velocity is off "
            "by |velGrad @ velGrad @ prevHSize| |dt - time/iter| per cell period, "
            + (f"of the order of {bound:.3g} m/s" if np.isfinite(bound) else
               "not bounded at iteration 0 (no mean step: dt taken as 0, velGrad @ hSize)"))


def _columns(prefix, values):
    return {f"{prefix}{a}": values[:, k] for k, a in enumerate(AXES)}


def _readable(files, load, strict, paths, skip_bad=False):
    """``(file, load(file))`` of every readable file; the unreadable ones per the damage
    policy (:mod:`fabric.io.damage`): a half-written last file (in name order) dropped with
    a warning (``strict``: an error), any other an error (``skip_bad``: skipped with a
    warning). A file that is a complete zip but no recorder snapshot is always an error."""
    out, damages = [], []
    last = max(files, key=lambda f: natural_key(f.name))
    for f in files:
        try:
            out.append((f, load(f)))
        except ValueError as err:
            if len(files) == 1:
                raise
            damages.append(_damage(f, err, last=f == last))
    settle(damages, strict=strict, skip_bad=skip_bad, error=YadeError, warning=FabricWarning, stacklevel=3)
    if not out:
        raise YadeError(f"no readable YADE snapshots in {paths!r}")
    return out


def _damage(path, err: ValueError, last: bool) -> Damage:
    """The damage an unreadable snapshot file is: cut short (empty, or a zip without its
    end record: a recorder still writing it) or corrupt (a complete zip that does not
    read); a file that is no zip, or a zip without the recorder's keys, is not damage
    but the wrong file: ``err`` is raised."""
    with open(path, "rb") as fh:
        start = fh.read(4)
        fh.seek(0, os.SEEK_END)
        size = fh.tell()
        fh.seek(max(0, size - (1 << 16) - 22))
        complete = b"PK\x05\x06" in fh.read()  # the zip's end of central directory record
    if "missing keys" in str(err) or (size and start != b"PK\x03\x04"):
        raise err
    if not complete:
        return Damage(f"{path}: the {'last ' if last else ''}snapshot is incomplete ({size} bytes, no zip end record)",
                      cut=True, last=last, lost="the file")
    return Damage(f"{path}: corrupt snapshot ({str(err).split(': ', 1)[-1]})", cut=False, last=False)


def read_yade(
    paths: str | os.PathLike | Iterable,
    *,
    arms: str = "spheres",
    strict: bool = False,
    skip_bad: bool = False,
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
        Error instead of a warning on a half-written last snapshot (the last file by
        name, as the recorder numbers them by iteration).
    skip_bad : bool
        Warning instead of an error on any other damaged snapshot file (cut short,
        corrupt): it is skipped. The policy for every engine: :mod:`fabric.io.damage`.
    walls : {"keep", "drop"}
        Contacts with facets, walls and boxes: kept as contacts with a flat wall
        (default; see the module docstring) or dropped (explicitly).

    Returns
    -------
    xarray.Dataset
        Per ``fabric.io.from_frames``, with ``cell_rate = velGrad @ prevHSize`` [m/s]
        (the module docstring; ``attrs["cell_rate_source"]``, ``attrs["time_level"]``);
        in addition ``force_normal`` and
        ``force_tangential`` (on q) [N], ``torque_rolling`` (time, contact, i) and
        ``torque_twisting`` (time, contact) [N m] (the moments on q, see the module
        docstring), ``yade_incident_velocity`` (YADE's exact relative
        velocity at its contact point, q minus p), ``yade_fabric_tensor`` (time, i, j:
        ``utils.fabricTensor()``), ``yade_stress`` (``utils.getStress()``, negative in
        compression) where the snapshots have them; ``orientation`` (time, particle,
        quaternion: w, x, y, z, body -> lab) where every snapshot has ``ori``. Clump
        members are parts of rigid bodies (module docstring): contacts between them have
        arms and velocities of the bodies' centres of mass, coordinates ``body_p``,
        ``body_q`` (and ``body`` on ``particle``), and the clumps' ``clump_position``,
        ``clump_velocity``, ``clump_spin``, ``clump_orientation`` (time, clump, ...).
        Units are the scene's (SI).

    Raises
    ------
    ValueError
        A file that is not a recorder snapshot (with its name); interactions with bodies
        that are neither spheres (clump members included) nor walls, or between two walls;
        a sphere whose clump changes between snapshots;
        a body with a non-finite position, velocity or spin, or a sphere whose radius is
        not finite and positive (with the file and body id).

    Warns
    -----
    FabricWarning
        A recorded ``prevHSize`` that does not follow from YADE's cell update, or a
        snapshot without ``dt`` to rebuild it: with the bound on the image velocity. An
        interaction between two members of one clump (dropped; YADE makes none).
    """
    check_wall_policy(walls)
    files = expand(paths, "YADE snapshots")
    snapshots = _readable(files, _load, strict, paths, skip_bad)
    snapshots.sort(key=lambda s: float(s[1]["time"]))
    series = _Series()
    for _, d in snapshots:
        series.add(d)
    return _assemble(snapshots, series, paths=paths, n_files=len(files), arms=arms, walls=walls)


@dataclass
class _Series:
    """What every snapshot of a series decides for all: its wall bodies and its moments.

    Attributes
    ----------
    walls : dict
        Body id -> kind name (``"facet"``, ``"wall"``, ``"box"``) of every wall body in
        any snapshot of the series.
    torque_rolling, torque_twisting : bool
        Some snapshot has a finite ``momentBending`` (``momentTwist`` with ``normal``) row.
    cell_sources : set
        How the snapshots' ``prevHSize`` is had: ``"recorded"``, ``"rebuilt"`` (from
        ``dt``), ``"dt estimated"`` (no ``dt``).
    """

    walls: dict = field(default_factory=dict)
    torque_rolling: bool = False
    torque_twisting: bool = False
    cell_sources: set = field(default_factory=set)

    def add(self, d) -> None:
        """Take in one snapshot (a dict, or an open ``.npz``: only the keys needed are read)."""
        keys = _keys(d)
        self.cell_sources.add(_cell_how(keys))
        kind = np.asarray(d["kind"])
        wall = np.isin(kind, _WALL_KINDS)
        if wall.any():
            ids = np.asarray(d["id"])
            self.walls.update({int(i): BODY_KINDS[int(k)] for i, k in zip(ids[wall], kind[wall])})
        if not self.torque_rolling and "momentBending" in keys:
            self.torque_rolling = bool(np.isfinite(d["momentBending"]).all(axis=-1).any())
        if not self.torque_twisting and {"momentTwist", "normal"} <= keys:
            self.torque_twisting = bool(np.isfinite(d["momentTwist"]).all(axis=-1).any())

    def cell_rate_source(self) -> str:
        """``cell_rate_source`` of the series (the same for each of its blocks)."""
        text = {"recorded": _RATE_RECORDED, "rebuilt": _RATE_REBUILT, "dt estimated": _RATE_DT_ESTIMATED}
        found = [k for k in ("recorded", "rebuilt", "dt estimated") if k in self.cell_sources]
        if len(found) == 1:
            return text[found[0]]
        return "; ".join(f"where {k}: {text[k]}" for k in found)

    def wall_kinds(self) -> str:
        """``"0-1: facet, 2-5: wall"``: the wall bodies, runs of consecutive ids of one kind."""
        runs = []
        for i in sorted(self.walls):
            if runs and runs[-1][1] == i - 1 and runs[-1][2] == self.walls[i]:
                runs[-1][1] = i
            else:
                runs.append([i, i, self.walls[i]])
        return ", ".join(f"{a}: {k}" if a == b else f"{a}-{b}: {k}" for a, b, k in runs)


def _keys(d) -> set:
    return set(d.files) if hasattr(d, "files") else set(d)


#: ``wall_contacts`` attribute of a series with walls (no counts: the same for every block)
_WALLS_KEPT = ("contacts with walls (facets, walls, boxes) kept: q = -1 - body id (q_is_wall), flat surface "
               "radius_q = inf, the wall's reference point its body pos, its normal YADE's geom.normal turned "
               "toward the sphere, its motion the body's vel and angVel")
_WALLS_DROPPED = "contacts with walls (facets, walls, boxes) dropped (walls='drop')"


def _assemble(snapshots, series: _Series, *, paths, n_files: int, arms: str, walls: str):
    """The dataset of loaded snapshots ``[(path, dict), ...]`` (time order) of ``series``."""
    particles, contacts, boxes, extras, cell_notes = [], [], [], [], []
    clump_of = membership(snapshots)
    for f, d in snapshots:
        t = float(d["time"])
        _check_finite(f, d)
        if clump_of:
            d = _without_internal(f, d, clump_of)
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
            raise YadeError(
                f"{f}: interactions with bodies that are neither spheres nor walls/facets/boxes, or between two "
                f"walls (ids {odd[:10]}, kinds {sorted({BODY_KINDS[k] for k in np.r_[k1[bad], k2[bad]]})})")
        on_wall = wall1 | wall2
        if on_wall.any() and walls == "keep" and "normal" not in d:
            raise YadeError(f"{f}: contacts with walls need the interaction normals (record with "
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
        if "contactPoint" in d:
            rows.update(_columns("contact_point_", d["contactPoint"]))
        if "normalForce" in d:
            rows.update(_columns("force_normal_", flip * d["normalForce"]))
            rows.update(_columns("force_tangential_", flip * d["shearForce"]))
        rows.update(_moments(d, flip, series))
        contacts.append(pd.DataFrame(rows))
        prev, how, bound = _prev_hsize(d)
        cell_notes.append((f, how, bound))
        h, rate = d["hSize"], d["velGrad"] @ prev  # (hSize - prevHSize) / dt: YADE's image velocity per period
        box = {"time": t, **{f"origin_{a}": 0.0 for a in AXES}}
        for r, a in enumerate(AXES):
            box[f"periodic_{a}"] = bool(d["periodic"])
            for c, b in enumerate(AXES):
                box[f"cell_{a}{b}"] = h[r, c]
                box[f"cell_rate_{a}{b}"] = rate[r, c]
        boxes.append(box)
        extras.append(d)
    _warn_cell(cell_notes)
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
            "files": f"{n_files} snapshots from {paths}",
        },
    )
    ds.attrs["cell_rate_source"] = series.cell_rate_source()
    ds.attrs["image_velocity_source"] = _IMAGE_VELOCITY
    ds.attrs["time_level"] = _TIME_LEVEL
    ds["cell_rate"].attrs["long_name"] = "rate of change of the cell matrix over the step before the snapshot"
    if series.walls:
        ds = _wall_layout(ds, series, walls)
    named = [(f, d) for (f, _), d in zip(snapshots, extras)]
    ds = add_orientation(ds, named)
    if clump_of:
        ds = as_bodies(ds, named, clump_of)
    _add_engine_variables(ds, extras)
    return ds


def _without_internal(path, d, clump_of: dict):
    """The snapshot without its interactions between members of one clump (warned: YADE makes none)."""
    inside = internal(d, clump_of)
    if not inside.any():
        return d
    warn_internal(path, int(inside.sum()))
    m = len(inside)
    return {k: (v[~inside] if k not in _BODY_KEYS and np.ndim(v) and len(v) == m else v) for k, v in d.items()}


#: Snapshot keys with one row per body (the others with m rows are per interaction).
_BODY_KEYS = ("id", "kind", "clumpId", "dynamic", "pos", "vel", "angVel", "ori", "radius", "mass")


def _moments(d, flip, series: _Series) -> dict:
    """``torque_rolling_x, ...`` (on our id2) and ``torque_twisting`` columns [N m] of one snapshot.

    Parameters
    ----------
    d : dict
        The snapshot.
    flip : numpy.ndarray
        (m, 1): 1 where our id2 is YADE's id2, -1 where it is YADE's id1 (a wall first).
    series : _Series
        Which of the two the series has; a snapshot without the keys gets NaN rows.

    Returns
    -------
    dict
        Contact frame columns: the bending moment on our id2 (YADE applies
        ``momentBending`` on its id2, minus it on its id1) and the twist moment's
        component along YADE's normal (from its id1 to its id2), which
        :func:`~fabric.io.frames.from_frames` takes as the twisting torque on id2 about
        the normal from id1 to id2: the same number for either order.
    """
    m = len(d["id1"])
    out = {}
    if series.torque_rolling:
        bending = d["momentBending"] if "momentBending" in d else np.full((m, 3), np.nan)
        out.update(_columns("torque_rolling_", flip * bending))
    if series.torque_twisting:
        if "momentTwist" in d and "normal" in d:
            out["torque_twisting"] = np.einsum("ij,ij->i", d["momentTwist"], d["normal"])
        else:
            out["torque_twisting"] = np.full(m, np.nan)
    return out


def _wall_layout(ds, series: _Series, walls: str):
    """The same wall coordinate, variables and attributes for every snapshot of a series with walls.

    ``from_frames`` adds ``q_is_wall`` and the ``wall_*`` state only where wall contacts
    exist: snapshots without any get them here (False, NaN), and the attributes say
    what was done without counts.
    """
    if walls == "drop":
        ds.attrs["wall_contacts"] = _WALLS_DROPPED
        return ds
    ds.attrs["wall_contacts"] = _WALLS_KEPT
    ds.attrs["wall_kinds"] = series.wall_kinds()
    return with_wall_layout(ds)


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


def _stamp(path) -> tuple[int, int]:
    st = os.stat(path)
    return st.st_size, st.st_mtime_ns


def snapshot_times(files, strict: bool, paths, skip_bad: bool = False) -> list:
    """``[(time, file), ...]`` of the snapshot files, in time order; scanned once per process
    and file set (the ranges of a parallel conversion share one scan)."""
    return _scanned(tuple((str(f), *_stamp(f)) for f in files), bool(strict), paths, skip_bad)[0]


#: (files with sizes and times, strict) -> the scan of :func:`_scanned` (a few series per process)
_SCANS: dict = {}


def _scanned(stamped: tuple, strict: bool, paths, skip_bad: bool = False) -> tuple[list, _Series]:
    """``([(time, file), ...] in time order, series)`` of the files: scanned once per process
    and file set (the ranges of a parallel conversion share one scan)."""
    key = (stamped, bool(strict), bool(skip_bad))
    if key not in _SCANS:
        series = _Series()
        files = [Path(f) for f, _, _ in stamped]
        timed = [(t, f) for f, t in _readable(files, lambda f: _scan(f, series), strict, paths, skip_bad)]
        timed.sort(key=lambda tf: tf[0])
        while len(_SCANS) >= 8:
            _SCANS.pop(next(iter(_SCANS)))
        _SCANS[key] = (timed, series)
    timed, series = _SCANS[key]
    return list(timed), copy.deepcopy(series)


def iter_yade(
    paths: str | os.PathLike | Iterable,
    *,
    block: int = 64,
    skip_times: Iterable[float] | None = None,
    start_time: float | None = None,
    stop_time: float | None = None,
    on_file: Callable[[str, int], object] | None = None,
    arms: str = "spheres",
    strict: bool = False,
    skip_bad: bool = False,
    walls: str = "keep",
) -> Iterator[xr.Dataset]:
    """Read YADE recorder snapshots block by block: :func:`read_yade` in bounded memory.

    Parameters
    ----------
    paths, arms, strict, skip_bad, walls
        As for :func:`read_yade`.
    block : int
        Snapshots per yielded dataset.
    skip_times : iterable of float, optional
        Snapshot times [s] not to read (those already archived, when resuming).
    start_time, stop_time : float, optional
        Read only the snapshots with times in ``[start_time, stop_time)`` [s] (one
        worker's range of a parallel conversion). Every quantity is per snapshot, so no
        neighbour is read.
    on_file : callable, optional
        ``on_file(path, n_bytes)`` after each snapshot is read (progress reporting).

    Yields
    ------
    xarray.Dataset
        Consecutive time blocks of what :func:`read_yade` returns, each holding the
        contacts active in it, with the variables and attributes of the whole series:
        in a series with wall bodies and ``walls="keep"`` every block has ``q_is_wall``
        and the ``wall_*`` variables (False, NaN in a block without wall contacts), and
        ``torque_rolling``/``torque_twisting`` are in every block if some snapshot of the
        series has finite moments (NaN where a block has none).

    Notes
    -----
    Up front, only the ``time``, ``id`` and ``kind`` entries of every file are read (to
    order the series and find its wall bodies), and the moments until one finite row is
    found (CohFrictPhys series: in the first file with contacts; a series without
    moments: every file's NaN rows, which compress to almost nothing). Each block is then
    read whole. Every quantity is per snapshot (YADE stores the cell rate), so the blocks
    equal the one-shot reader's slices exactly.
    """
    if block < 1:
        raise ValueError(f"block must be at least 1 snapshot, not {block}")
    check_wall_policy(walls)
    files = expand(paths, "YADE snapshots")
    series = _Series()
    timed, series = _scanned(tuple((str(f), *_stamp(f)) for f in files), strict, paths, skip_bad)
    if start_time is not None or stop_time is not None:
        lo = -np.inf if start_time is None else float(start_time)
        hi = np.inf if stop_time is None else float(stop_time)
        timed = [(t, f) for t, f in timed if lo <= t < hi]
    if skip_times is not None:
        done = np.asarray(list(skip_times), dtype=np.float64)
        timed = [(t, f) for t, f in timed if not np.isin(t, done)]
    for k in range(0, len(timed), block):
        group = []
        for _, f in timed[k:k + block]:
            try:
                group.append((f, _load(f)))
            except ValueError as err:  # damaged beyond the entries the scan read: corrupt
                settle([_damage(f, err, last=False)], strict=strict, skip_bad=skip_bad, error=YadeError,
                       warning=FabricWarning, stacklevel=2)
        if not group:
            continue
        ds = _assemble(group, series, paths=paths, n_files=len(files), arms=arms, walls=walls)
        if on_file is not None:
            for f, _ in group:
                on_file(str(f), os.path.getsize(f))
        yield ds
