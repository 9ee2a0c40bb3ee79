"""YADE clumps as rigid bodies, and every body's orientation, for :func:`fabric.io.read_yade`.

A YADE clump is a body of its own (recorder kind 4, no shape) whose ``state.pos`` is its
centre of mass and whose ``vel``, ``angVel``, ``ori`` are its rigid motion; YADE moves
every member sphere with it (``Clump::moveMembers``: the member's velocity is the clump's
``vel + angVel x (x_member - pos)``, its spin the clump's) and collides only member
spheres, never two members of one clump. The recorder writes each sphere's ``clumpId``.

Here a contact between members of two bodies stays one contact (labelled by the two
member spheres ``p``, ``q``: two clumps may touch at several points at once) and becomes
a contact between the two rigid bodies (coordinates ``body_p``, ``body_q``): its
reference points are the bodies' centres of mass, ``arm_p``/``arm_q`` run from them to
the contact point (no longer along the normal), ``velocity_p``/``velocity_q`` are the
centres' velocities (q's periodic image velocity included) and the spins the bodies'
(:func:`fabric.kinematics.move_reference`). ``radius_p``/``radius_q`` stay the member
spheres' radii: the surface's curvature at the contact point, which Type 3 rolling
reads. The objective motions do not change (Kuhn and Bagi 2005, Table 1); Type 2
rolling and the rigid motion do, as they depend on the reference points.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .. import contacts
from ..errors import YadeError
from ..schema import ORIENTATION_CONVENTION, PARTICLES_OPTIONAL, QUATERNION
from . import rigid_bodies

_CLUMP_KIND = 4


def membership(snapshots) -> dict:
    """``{sphere id: clump id}`` of the clump members of a series; the same in every snapshot.

    Raises
    ------
    YadeError
        Where a sphere's clump differs between two snapshots (naming both files).
    """
    first = None
    for f, d in snapshots:
        if "clumpId" not in d:
            continue
        sphere = d["kind"] == 0
        ids, clump = d["id"][sphere], d["clumpId"][sphere]
        if first is None:
            first = (f, ids, clump)
            continue
        f0, ids0, clump0 = first
        common, at0, at = np.intersect1d(ids0, ids, assume_unique=True, return_indices=True)
        moved = clump0[at0] != clump[at]
        if moved.any():
            k = int(np.flatnonzero(moved)[0])
            raise YadeError(f"{f}: sphere {int(common[k])} belongs to clump {_clump(clump[at][k])}, in {f0} to clump "
                            f"{_clump(clump0[at0][k])} ({int(moved.sum())} spheres changed); expected clumps that keep "
                            "their members")
        extra = ~np.isin(ids, ids0)  # spheres that appear later (a series starts with all of them as a rule)
        if extra.any():
            first = (f0, np.r_[ids0, ids[extra]], np.r_[clump0, clump[extra]])
    if first is None:
        return {}
    _, ids, clump = first
    member = clump >= 0
    return dict(zip(ids[member].tolist(), clump[member].tolist()))


def _clump(c) -> str:
    return str(int(c)) if c >= 0 else "none"


def internal(d, clump_of: dict) -> np.ndarray:
    """(m,) bool: the interactions of snapshot ``d`` between two members of one clump."""
    return rigid_bodies.internal(d["id1"], d["id2"], clump_of)


def warn_internal(path, n: int) -> None:
    """FabricWarning: ``n`` interactions inside one clump dropped (YADE itself makes none)."""
    rigid_bodies.warn_internal(path, n, "YADE's collider makes no such interactions", "interaction", "clump")


def add_orientation(ds: xr.Dataset, snapshots) -> xr.Dataset:
    """``ds`` with ``orientation`` (time, particle, quaternion), where every snapshot has ``ori``."""
    if not all("ori" in d for _, d in snapshots):
        return ds
    ids = ds["particle"].values
    values = np.stack([_rows(f, d, ids)[1]["ori"] for f, d in snapshots])
    spec = PARTICLES_OPTIONAL["orientation"]
    ds["orientation"] = (spec.dims, values, {**spec.attrs(), "convention": ORIENTATION_CONVENTION})
    return ds.assign_coords(quaternion=list(QUATERNION))


def _rows(f, d, ids):
    """(positions of ``ids`` in the snapshot's body rows, the snapshot)."""
    at = np.searchsorted(d["id"], ids)
    at = np.clip(at, 0, len(d["id"]) - 1)
    if (d["id"][at] != ids).any():
        missing = ids[d["id"][at] != ids]
        raise YadeError(f"{f}: bodies {missing[:10].tolist()} of the series are missing from this snapshot")
    return at, {k: d[k][at] for k in ("pos", "vel", "angVel", "ori") if k in d}


def as_bodies(ds: xr.Dataset, snapshots, clump_of: dict) -> xr.Dataset:
    """``ds`` (spheres, contacts between spheres) with the clumps' members measured as rigid bodies.

    Parameters
    ----------
    ds : xarray.Dataset
        What :func:`fabric.io.from_frames` made of the snapshots: contacts between member
        spheres, arms from the spheres' centres.
    snapshots : list of (path, dict)
        The snapshots, in the order of ``ds.time``.
    clump_of : dict
        :func:`membership`.

    Returns
    -------
    xarray.Dataset
        With the particle coordinate ``body`` (the rigid body of each sphere: its clump's
        id, or its own), the contact coordinates ``body_p``, ``body_q`` (``q`` for a wall),
        the clumps' ``clump_position``, ``clump_velocity``, ``clump_spin`` (time, clump, i)
        and ``clump_orientation`` (time, clump, quaternion) where recorded, and
        ``arm_p``, ``velocity_p`` (and q's) measured at the bodies' centres of mass.
    """
    ids = ds["particle"].values
    body = np.array([clump_of.get(int(i), int(i)) for i in ids], dtype=np.int64)
    clumps = np.unique(body[body != ids])
    states = [_rows(f, d, clumps)[1] for f, d in snapshots]
    for f, d in snapshots:
        kind = d["kind"][np.searchsorted(d["id"], clumps)]
        if (kind != _CLUMP_KIND).any():
            raise YadeError(f"{f}: clump ids {clumps[kind != _CLUMP_KIND][:10].tolist()} are no clump bodies")
    state: dict[str, np.ndarray | None] = {key: np.stack([s[yade] for s in states]) for key, yade in
                                           (("position", "pos"), ("velocity", "vel"), ("spin", "angVel"))}
    state["orientation"] = np.stack([s["ori"] for s in states]) if all("ori" in s for s in states) else None
    # YADE does not wrap positions into the cell: a member and its clump are in one image
    offset = rigid_bodies.centre_offsets(ds, body, clumps, body != ids, state["position"])
    return rigid_bodies.attach(
        ds, body, clumps, state, offset,
        f"{len(clumps)} YADE clumps as rigid bodies: arm_p, arm_q from the body's centre of mass "
        "(clump_position) to the contact point, velocity_p, velocity_q the centre's velocity, "
        "spins the body's; radius_p, radius_q the member sphere's (its curvature at the contact); "
        "contacts labelled by the member spheres p, q and the bodies body_p, body_q",
        {"source": "YADE clump body (state.pos, vel, angVel, ori)"})


#: :func:`fabric.contacts.reference_offset`, importable from here as before
reference_offset = contacts.reference_offset
