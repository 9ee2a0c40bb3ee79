"""Rigid bodies made of spheres (YADE clumps, LAMMPS ``fix rigid/small`` bodies) as contact bodies.

Shared by :mod:`fabric.io.yade_clumps` and :mod:`fabric.io.lammps_rigid`. Both engines
move every member sphere with its body (the member's velocity is the body's
``v_cm + w x (x_member - x_cm)``, its spin the body's) and collide only member spheres,
never two members of one body. An engine adapter gives each sphere's body, the bodies'
state and each member's offset to its body's centre of mass; :func:`attach` then
measures every contact at the bodies:

- a contact between members of two bodies stays one contact, labelled by the member
  spheres ``p``, ``q`` (two bodies may touch at several points at once), with the
  coordinates ``body_p``, ``body_q``;
- ``arm_p``/``arm_q`` run from the bodies' centres of mass to the contact point (no
  longer along the normal), ``velocity_p``/``velocity_q`` are the centres' velocities
  (q's periodic image velocity included), the spins the bodies'
  (:func:`fabric.kinematics.move_reference`);
- ``radius_p``/``radius_q`` stay the member spheres' radii: the surface's curvature at
  the contact point, which Type 3 rolling reads.

The objective motions do not change (Kuhn and Bagi 2005, Table 1); Type 2 rolling and the
rigid motion do, as they depend on the reference points. The bodies' own state is in
``clump_position``, ``clump_velocity``, ``clump_spin`` and ``clump_orientation`` on the
dim ``clump`` (the name YADE gives them; LAMMPS bodies use the same variables).
"""

from __future__ import annotations

import warnings

import numpy as np
import xarray as xr

from .._deprecation import outside_stacklevel
from ..checks import FabricWarning
from ..contacts import particle_index
from ..contacts import nearest_image as nearest_image, reference_offset as reference_offset  # (moved to fabric.contacts)
from ..kinematics import move_reference
from ..schema import ORIENTATION_CONVENTION

_BODY_VARIABLES = {
    "position": ("clump_position", "m", "position of the body's centre of mass"),
    "velocity": ("clump_velocity", "m s-1", "velocity of the body's centre of mass"),
    "spin": ("clump_spin", "rad s-1", "angular velocity of the body"),
}


def internal(id1, id2, body_of: dict) -> np.ndarray:
    """(m,) bool: the pairs ``(id1, id2)`` between two members of one body (``body_of``: sphere id -> body)."""
    ids = np.fromiter(body_of, dtype=np.int64, count=len(body_of))
    bodies = np.fromiter(body_of.values(), dtype=np.int64, count=len(body_of))
    order = np.argsort(ids)
    ids, bodies = ids[order], bodies[order]
    if not len(ids):
        return np.zeros(len(id1), bool)

    def body(sphere, missing):
        sphere = np.asarray(sphere, dtype=np.int64)
        at = np.clip(np.searchsorted(ids, sphere), 0, len(ids) - 1)
        return np.where(ids[at] == sphere, bodies[at], missing)

    return body(id1, -1) == body(id2, -2)


def warn_internal(path, n: int, engine_note: str, what: str = "contact", body: str = "rigid body") -> None:
    """FabricWarning (at the user's line): ``n`` contacts (``what``) inside one ``body`` dropped
    (``engine_note``: why the engine makes none)."""
    warnings.warn(f"{path}: {n} {what}(s) between members of one {body} dropped: a {body} is one rigid body, "
                  f"its members do not touch each other ({engine_note})", FabricWarning, stacklevel=outside_stacklevel())


def centre_offsets(ds: xr.Dataset, body: np.ndarray, bodies: np.ndarray, member: np.ndarray,
                   centre: np.ndarray) -> np.ndarray:
    """(time, particle, i) [m]: each member's body's centre (``centre``: (time, clump, i), the
    bodies ``bodies`` sorted) minus the member's ``position`` as the dataset holds it, 0 where
    ``member`` is False (a free sphere). No periodic image is taken: the engine adapter does."""
    at = np.searchsorted(bodies, np.where(member, body, bodies[0]))
    return np.where(member[None, :, None], centre[:, at] - ds["position"].transpose("time", "particle", "i").values,
                    0.0)


def attach(ds: xr.Dataset, body: np.ndarray, bodies: np.ndarray, state: dict, offset: np.ndarray,
           description: str, body_attrs: dict | None = None) -> xr.Dataset:
    """``ds`` (spheres, contacts between spheres) with its contacts measured at rigid bodies.

    Parameters
    ----------
    ds : xarray.Dataset
        Contacts between member spheres, arms from the spheres' centres, velocities of the
        spheres' centres (:func:`fabric.io.from_frames`).
    body : (particle,) int array
        Each sphere's body: the body's id for a member, the sphere's own id otherwise (a
        free sphere's id is no body's id).
    bodies : (clump,) int array
        The bodies' ids, sorted.
    state : dict
        ``position``, ``velocity``, ``spin`` (time, clump, i) and optionally
        ``orientation`` (time, clump, quaternion: w, x, y, z) of the bodies, in SI units.
    offset : (time, particle, i) array [m]
        Each member's body's centre of mass minus the member's centre, as the engine placed
        the member (the same periodic image); 0 for a free sphere.
    description : str
        ``attrs["clumps"]``: where the bodies come from and what was done.
    body_attrs : dict, optional
        Extra attributes of the body variables (e.g. their source).

    Returns
    -------
    xarray.Dataset
        With the particle coordinate ``body``, the contact coordinates ``body_p``,
        ``body_q`` (``q`` for a wall), the dim ``clump`` with the bodies' state, and
        ``arm_p``, ``velocity_p`` (and q's) measured at the bodies' centres of mass.
    """
    out = ds.assign_coords(body=("particle", body), clump=bodies)
    extra = body_attrs or {}
    for key, (name, units, long_name) in _BODY_VARIABLES.items():
        out[name] = (("time", "clump", "i"), state[key], {"units": units, "long_name": long_name, **extra})
    if state.get("orientation") is not None:
        out["clump_orientation"] = (("time", "clump", "quaternion"), state["orientation"],
                                    {"units": "1", "long_name": "orientation of the body",
                                     "convention": ORIENTATION_CONVENTION, **extra})
    wall = ds["q_is_wall"].values if "q_is_wall" in ds.coords else np.zeros(ds.sizes["contact"], bool)
    q_ids = np.where(wall, ds["p"].values, ds["q"].values)
    at_q = particle_index(ds, xr.DataArray(q_ids, dims="contact")).values
    at_p = particle_index(ds, ds["p"]).values
    for side, at, keep in (("p", at_p, np.ones_like(wall)), ("q", at_q, ~wall)):
        d = offset[:, at] * keep[None, :, None]
        arm, velocity = move_reference(out[f"velocity_{side}"].values, out[f"spin_{side}"].values,
                                       out[f"arm_{side}"].values, d)
        out[f"arm_{side}"] = out[f"arm_{side}"].copy(data=arm)
        out[f"velocity_{side}"] = out[f"velocity_{side}"].copy(data=velocity)
    out = out.assign_coords(body_p=("contact", body[at_p]),
                            body_q=("contact", np.where(wall, ds["q"].values, body[at_q])))
    out.attrs["clumps"] = description
    return out
