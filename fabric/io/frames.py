"""Any engine's output through pandas: ``from_frames``, and the frame layout every reader uses.

The readers of ``fabric.io`` parse an engine's files into three long-format pandas
frames and hand them to :func:`from_frames`, which builds the labelled dataset. A user
with another engine (PFC, in-house codes) builds the same frames.

Particles (one row per particle and snapshot)
    ``time`` [s]; ``id`` (int); ``x, y, z`` [m]; ``vx, vy, vz`` [m s-1]; ``wx, wy, wz``
    [rad s-1]; ``radius`` [m]. In 2D: ``x, y``, ``vx, vy`` and ``wz`` only. Optional:
    ``step`` (int); the orientation, in 3D ``qw, qx, qy, qz``, a unit quaternion scalar
    first, the active rotation from the body frame to the lab frame (``x_lab = x +
    R(q) x_body``: :data:`fabric.schema.ORIENTATION_CONVENTION`; scipy's
    ``Rotation.as_quat()`` is scalar LAST, ``as_quat(scalar_first=True)`` gives this
    order; a scalar-last ``(x, y, z, w)`` row is ``qw = w, qx = x, ...``), in 2D ``angle``
    [rad], counterclockwise about z, body -> lab (from a quaternion about z,
    ``2 atan2(qz, qw)``). Other columns are ignored.
Contacts (one row per touching pair and snapshot)
    ``time``; ``id1``, ``id2`` (particle ids, in any order). Optional:
    ``image_x, image_y, image_z`` (ints: id2's image touching id1 is at
    ``x[id2] + H @ image``, as YADE's ``cellDist``); ``branch_x, ...`` [m] (the engine's
    own vector from id1 to the touching image of id2: where a row has it, it IS the
    geometry, i.e. the normal, centre distance, overlap and arms, and the image is
    deduced from it; rows without it use the positions); ``image_velocity_x, ...``
    [m s-1] (the velocity of id2's touching image minus id2's own, where the engine
    gives it per contact: it replaces ``dH/dt @ image``);
    ``contact_point_x, ...`` [m]; ``normal_x, ...`` (particles with semi-axes only: the
    engine's unit contact normal from id1 to id2; without it, id1's outward surface
    normal at the contact point); ``force_normal_x, ...`` and ``force_tangential_x, ...``
    [N], the force that id1 exerts **on id2** (a reader converts its engine's sign).
    Rolling and twisting resistance (:mod:`fabric.schema`; couples, not action and
    reaction): ``force_rolling_x, ...`` [N], the rolling resistance force, the same on
    id1 and id2 (never flipped); ``torque_rolling_x, ...`` [N m] (2D: ``torque_rolling_z``),
    the rolling resistance torque **on id2** (id1 feels the opposite: flipped onto q like
    the forces); ``torque_twisting`` [N m] (3D only), the twisting torque on id2 about the
    unit normal from id1 to id2 (torque ``torque_twisting n`` on id2, the opposite on id1).
    The latter is the same number about the normal from p to q whichever of the two is
    id1 (both the torque and the normal change sign), so it is never flipped.
    Without image or branch columns the minimum image is used in periodic directions.
    Walls: a row whose optional bool column ``id2_is_wall`` is True names in ``id2`` a
    WALL (a plane, a facet, a mesh: any flat boundary), not a particle; wall ids are
    their own namespace (ints >= 0, e.g. YADE body ids, a LIGGGHTS mesh index,
    MercuryDPM's wall index) and ``id1`` is the particle. Such a row may carry the
    wall's state at the contact: ``wall_point_x, ...`` (a point of the wall: the
    reference point its arm is measured from) [m], ``wall_normal_x, ...`` (the
    wall surface's unit normal at the contact), ``wall_vx, ...`` (velocity of the
    reference point) [m s-1], ``wall_wx, ...`` (2D: ``wall_wz``) [rad s-1]; what a row
    lacks is taken from the walls frame. Forces are the force on id2 (the wall).
Walls (optional: one row per wall and snapshot, or per wall with no ``time`` for fixed walls)
    ``id`` (wall id); ``x, y, z`` (reference point on the wall) [m]; ``nx, ny, nz``
    (unit normal of the plane); optional ``vx, vy, vz``, ``wx, wy, wz`` (default 0: at
    rest) and ``kind`` (str: "plane", "facet", "mesh", ...). Walls are two-sided: at each
    contact the normal is turned toward the particle.
Box (one row per snapshot; optional: no box means no periodicity)
    ``time``; ``origin_x, ...`` (lower corner) [m]; ``cell_xx, cell_xy, ...``: entry
    ``cell_ab`` is component a of base vector b (the columns of H span the cell) [m];
    ``periodic_x, ...`` (bool); optional ``cell_rate_xx, ...``, dH/dt [m s-1]. Without
    ``cell_rate`` columns the cell rate is estimated from the box history by central
    differences (exact for a constant-rate ``fix deform`` or ``velGrad``); the dataset's
    attribute ``cell_rate_source`` says so, and a :class:`~fabric.checks.FabricWarning`
    gives the bound where the one-sided differences show that the rate was not constant
    (a servo-controlled box, or a box written with few digits).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import xarray as xr

from .. import contacts as _contacts
from .. import shapes as _shapes
from ..errors import FrameError
from ..checks import QUATERNION_TOLERANCE, shape_out_of_bounds
from ..schema import (ANGLE_CONVENTION, BLOCKINESS, COMPONENTS_2D, COMPONENTS_3D, INPUTS, OPTIONAL,
                      ORIENTATION_CONVENTION, PARTICLES, PARTICLES_OPTIONAL, QUATERNION, SHAPE_DEFINITION, WALLS)


def _require(frame: pd.DataFrame, columns, what: str, source: str):
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise FrameError(
            f"{source}: the {what} lack the columns {missing}; found {list(frame.columns)}"
        )


def _vector(frame, stem, axes):
    return frame[[f"{stem}{a}" for a in axes]].to_numpy(dtype=np.float64)


def _has(frame, stem, axes):
    return all(f"{stem}{a}" in frame.columns for a in axes)


def from_frames(
    particles: pd.DataFrame,
    contacts: pd.DataFrame,
    box: pd.DataFrame | None = None,
    *,
    planar: bool | None = None,
    arms: str = "spheres",
    attrs: dict | None = None,
    source: str = "frames",
    walls: pd.DataFrame | None = None,
    wall_policy: str = "keep",
) -> xr.Dataset:
    """Build the labelled time x contact dataset from long-format frames.

    Parameters
    ----------
    particles, contacts, box : pandas.DataFrame
        As laid out in this module's docstring.
    planar : bool, optional
        A 2D scene (default: when the particles have no ``z`` column).
    arms : {"spheres", "contact_point"}
        How the arms are built (see :func:`fabric.contacts.gather`).
    attrs : dict, optional
        Attributes of the dataset (engine, version, units...).
    source : str
        Named in error messages (a reader passes its file pattern).
    walls : pandas.DataFrame, optional
        The walls frame (module docstring): the state of the walls that contact rows
        with ``id2_is_wall`` name, where the rows do not carry it themselves.
    wall_policy : {"keep", "drop"}
        ``keep`` (default): contacts with walls are contacts of their own, with
        ``q = -1 - wall id`` (negative, so never a particle id; coordinate
        ``q_is_wall`` True), a flat surface (``radius_q = inf``), ``arm_q`` from the
        wall's reference point, ``velocity_q``/``spin_q`` the wall's motion, and the
        per-contact ``wall_point``, ``wall_normal``, ``wall_velocity``, ``wall_spin``.
        ``drop``: the wall rows are removed (``attrs["wall_contacts"]`` says how many).

    Returns
    -------
    xarray.Dataset
        Particle variables (``time, particle[, i]``), the contact variables of the
        contract (``time, contact[, i]``), with ``force_normal``, ``force_tangential``
        [N], ``force_rolling`` [N], ``torque_rolling`` [N m] and ``torque_twisting`` [N m]
        (all on q) where the contact frame has their columns, with coordinates ``p < q`` (for a wall contact
        p is the particle and ``q = -1 - wall id``, ``q_is_wall``), ``active``, the
        periodic ``image`` of q, the box (``cell``, ``cell_rate``, ``origin``,
        ``periodic``) and the particles' ``orientation (time, particle, quaternion)`` (3D)
        or ``angle (time, particle)`` [rad] (2D) where given. Passes ``fabric.validate``.

    Raises
    ------
    FrameError
        Missing columns (named, with the columns found), duplicate rows, contacts at
        times without particle data, unknown particle ids, NaN or inf in a contact's
        geometry, orientations that are not finite unit quaternions (or finite angles).
    """
    if planar is None:
        planar = "z" not in particles.columns
    elif planar:
        _check_planar(particles, source)
    axes = COMPONENTS_2D if planar else COMPONENTS_3D
    spin_axes = ("z",) if planar else COMPONENTS_3D
    required = ["time", "id", *axes, *(f"v{a}" for a in axes), *(f"w{a}" for a in spin_axes), "radius"]
    _require(particles, required, "particles", source)
    _require(contacts, ["time", "id1", "id2"], "contacts", source)

    times = np.unique(particles["time"].to_numpy(dtype=np.float64))
    ids = np.unique(particles["id"].to_numpy())
    t_index = np.searchsorted(times, particles["time"].to_numpy(dtype=np.float64))
    p_index = np.searchsorted(ids, particles["id"].to_numpy())
    flat = t_index * len(ids) + p_index
    # distinct (time, particle) cells counted on a mask of the grid the variables fill anyway
    # (np.unique sorted or hashed them all: the largest cost of assembling a block)
    seen = np.zeros(len(times) * len(ids), bool)
    seen[flat] = True
    if np.count_nonzero(seen) != len(flat):
        dup = particles[pd.Series(flat).duplicated().to_numpy()].iloc[0]
        raise FrameError(f"{source}: particle {dup['id']} appears twice at time {dup['time']}")

    def grid(values):
        out = np.full((len(times), len(ids)) + values.shape[1:], np.nan)
        out[t_index, p_index] = values
        return out

    _check_radii(particles, source)
    spin = _vector(particles, "w", spin_axes)
    data = {
        "position": grid(_vector(particles, "", axes)),
        "velocity": grid(_vector(particles, "v", axes)),
        "spin": grid(spin[:, 0] if planar else spin),
        "radius": grid(particles["radius"].to_numpy(dtype=np.float64)),
    }
    coords = {"time": ("time", times, {"units": "s", "long_name": "time"}), "particle": ids, "i": list(axes)}
    if "step" in particles.columns:
        step = particles["step"].to_numpy()
        if np.issubdtype(step.dtype, np.integer):  # each time's first row (what groupby().first() gives)
            steps = step[np.unique(t_index, return_index=True)[1]]
        else:
            steps = particles.groupby("time")["step"].first().reindex(times).to_numpy()
        coords["step"] = ("time", steps.astype(np.int64))
    ds = xr.Dataset({k: (PARTICLES[k].dims_for(planar), v, PARTICLES[k].attrs()) for k, v in data.items()},
                    coords=coords)
    oriented = _orientation(particles, planar, source)
    if oriented is not None:
        name, values, convention = oriented
        spec = PARTICLES_OPTIONAL[name]
        ds[name] = (spec.dims, grid(values), {**spec.attrs(), "convention": convention})
        if name == "orientation":
            ds = ds.assign_coords(quaternion=list(QUATERNION))
    shaped = _particle_shapes(particles, planar, arms, source)
    if shaped:
        ds = ds.assign({name: (PARTICLES_OPTIONAL[name].dims, grid(values), PARTICLES_OPTIONAL[name].attrs())
                        for name, values in shaped.items()})
        ds = ds.assign_coords({dim: labels for name, (dim, labels) in _SHAPE_DIMS.items() if name in shaped})
        ds["semi_axes"].attrs["definition"] = SHAPE_DEFINITION

    check_wall_policy(wall_policy)
    is_wall = (contacts["id2_is_wall"].eq(True).to_numpy() if "id2_is_wall" in contacts.columns  # NaN: no wall
               else np.zeros(len(contacts), bool))
    wall_note = None
    if is_wall.any() and wall_policy == "drop":
        wall_note = f"dropped {int(is_wall.sum())} contact rows with walls (walls='drop')"
        contacts = contacts[~is_wall].reset_index(drop=True)
        is_wall = np.zeros(len(contacts), bool)
    elif is_wall.any() and (ids < 0).any():
        raise FrameError(
            f"{source}: particle ids {ids[ids < 0][:10].tolist()} are negative: wall contacts are kept as "
            "q = -1 - wall id (negative), which needs particle ids >= 0; renumber the particles or drop "
            "the walls (walls='drop')")

    # Contacts: order each pair so that p < q, then one column per unordered pair.
    c_time = contacts["time"].to_numpy(dtype=np.float64)
    ct_index = np.searchsorted(times, c_time)
    ct_index = np.clip(ct_index, 0, len(times) - 1)
    unknown_t = times[ct_index] != c_time
    if unknown_t.any():
        raise FrameError(f"{source}: contacts at times without particle data: {np.unique(c_time[unknown_t])[:10].tolist()}")
    id1, id2 = contacts["id1"].to_numpy(), contacts["id2"].to_numpy()
    for name, col, rows in (("id1", id1, slice(None)), ("id2", id2, ~is_wall)):
        bad = ~np.isin(col[rows], ids)
        if bad.any():
            raise FrameError(
                f"{source}: contacts name particle ids absent from the particle data "
                f"({name}): {sorted(set(col[rows][bad].tolist()))[:20]}"
            )
    if is_wall.any():
        wall_ids = id2[is_wall]
        if (wall_ids < 0).any() or (wall_ids != np.round(wall_ids)).any():
            raise FrameError(f"{source}: wall ids must be integers >= 0 (their own namespace); found "
                             f"{sorted(set(wall_ids[wall_ids < 0].tolist()))[:10]}")
    swap = (id1 > id2) & ~is_wall
    p, q = np.where(swap, id2, id1), np.where(swap, id1, id2)
    q = np.where(is_wall, -1 - id2, q).astype(p.dtype if np.issubdtype(p.dtype, np.integer) else np.int64)
    if ((p == q) & ~is_wall).any():
        raise FrameError(f"{source}: a contact of particle {p[p == q][0]} with itself")
    pairs, column = _unique_pairs(p, q)
    active = np.zeros((len(times), len(pairs)), bool)
    active[ct_index, column] = True
    if np.count_nonzero(active) != len(column):  # (distinct cells, as for the particles)
        k = pd.Series(ct_index * len(pairs) + column).duplicated().to_numpy().nonzero()[0][0]
        raise FrameError(f"{source}: duplicate contact rows for the pair ({p[k]}, {q[k]}) at time {c_time[k]}")
    sign = np.where(swap, -1.0, 1.0)[:, None]

    def contact_grid(values):
        out = np.full((len(times), len(pairs)) + values.shape[1:], np.nan)
        out[ct_index, column] = values
        return out

    # the contact variables and coordinates, added to the dataset at once (each addition
    # aligns and copies the whole dataset: most of the time of a block of a few snapshots)
    new_coords = {"p": ("contact", pairs[:, 0]), "q": ("contact", pairs[:, 1])}
    new = {"active": (("time", "contact"), active, OPTIONAL["active"].attrs())}
    new_attrs = {}
    if is_wall.any():
        column_is_wall = np.zeros(len(pairs), bool)
        column_is_wall[column[is_wall]] = True
        new_coords["q_is_wall"] = ("contact", column_is_wall, dict(_Q_IS_WALL_ATTRS))
        walled, kinds = _wall_variables(data["position"], ids, len(pairs), contacts, is_wall, walls, ct_index,
                                        column, axes, spin_axes, planar, source)
        new.update(walled)
        if kinds is not None:
            new_attrs["wall_kinds"] = kinds

    engine_branch = None
    if _has(contacts, "branch_", axes):
        engine_branch = _vector(contacts, "branch_", axes) * sign
        engine_branch[is_wall] = np.nan  # a wall contact's geometry is the plane's
    periodic = None
    if box is not None:
        boxed, periodic, new_attrs["cell_rate_source"] = _box_variables(box, times, axes, source)
        new.update(boxed)
        new_coords["j"] = list(axes)
    if periodic is not None and periodic.any():
        if _has(contacts, "image_", axes):
            image = _vector(contacts, "image_", axes) * sign
            image[is_wall] = 0.0
        else:
            x1 = data["position"][ct_index, np.searchsorted(ids, p)]
            x2 = data["position"][ct_index, np.clip(np.searchsorted(ids, np.where(is_wall, p, q)), 0, len(ids) - 1)]
            gap = x2 - x1
            target = np.zeros_like(gap) if engine_branch is None else np.nan_to_num(engine_branch)  # 0: minimum image
            image = _whole_cells(new["cell"][1], ct_index, target - gap, periodic)
            image[is_wall] = 0.0  # a wall has no periodic image: it is met where it is
        new["image"] = (("time", "contact", "i"), contact_grid(image),
                        {"long_name": "cells added to q's position to reach the image touching p", "units": "1"})
    for stem, flip in (("contact_point_", False), ("force_normal_", True), ("force_tangential_", True)):
        if _has(contacts, stem, axes):
            values = _vector(contacts, stem, axes)
            if flip:  # force on id2 -> force on q
                values = values * sign
            new[stem[:-1]] = (("time", "contact", "i"), contact_grid(values), OPTIONAL[stem[:-1]].attrs())
    ds = ds.assign_coords(new_coords).assign(new)
    ds.attrs.update(new_attrs)
    given = {}
    if engine_branch is not None:
        given["branch"] = xr.DataArray(contact_grid(engine_branch), dims=("time", "contact", "i"))
    if _has(contacts, "image_velocity_", axes):
        values = _vector(contacts, "image_velocity_", axes) * sign
        values[is_wall] = np.nan
        given["image_velocity"] = xr.DataArray(contact_grid(values), dims=("time", "contact", "i"))
    ds = _contacts.gather(ds, arms=arms, **given)
    if "semi_axes" in ds:
        # the line of centres is not normal to an ellipsoid: the engine's normal, else p's surface normal
        if _has(contacts, "normal_", axes):
            normal = xr.DataArray(contact_grid(_vector(contacts, "normal_", axes) * sign), dims=("time", "contact", "i"),
                                  attrs={**INPUTS['normal'].attrs(), "source": "the engine's (contact columns normal_*)"})
        else:
            normal = _shapes.contact_normals(ds)
        ds = ds.assign(normal=normal.where(ds["active"])).drop_vars(["radius_p", "radius_q", "overlap"])
    ds.attrs["geometry_source"] = (
        "the engine's branch vectors (contact columns branch_*)" if engine_branch is not None and not is_wall.all()
        else "particle positions and the periodic image (x_q + H k - x_p)")
    if "image" in ds:
        ds.attrs["image_velocity_source"] = (
            "the engine's per-contact image velocities (contact columns image_velocity_*)"
            if "image_velocity" in given else "cell_rate @ image (dH/dt k)")
    resistance = {name: (OPTIONAL[name].dims_for(planar), contact_grid(values), OPTIONAL[name].attrs())
                  for name, values in _resistance(contacts, axes, planar, sign[:, 0]).items()}
    if resistance:
        ds = ds.assign(resistance)
    bad = active & np.isnan(ds["normal"].values).any(axis=-1)
    if bad.any():
        t, c = np.argwhere(bad)[0]
        raise FrameError(
            f"{source}: {int(bad.sum())} active contacts have NaN or inf geometry (first: pair "
            f"({int(ds.p[c])}, {int(ds.q[c])}) at time {float(ds.time[t])}): check the particle data"
        )
    ds.attrs.update(attrs or {})
    if wall_note:
        ds.attrs["wall_contacts"] = wall_note
    elif is_wall.any():
        ds.attrs["wall_contacts"] = (f"{int(ds['q_is_wall'].sum())} contacts with walls kept: q = -1 - wall id "
                                     "(q_is_wall), flat surface radius_q = inf, the wall's motion")
    return ds


def planar_violation(xyz: np.ndarray, velocity_z: np.ndarray, spin_xy: np.ndarray) -> tuple[int, str] | None:
    """``(row, what)`` of the worst row that leaves the plane, or None: the one rule of ``planar=True``.

    A 2D run keeps every particle at one z, without z velocity or x/y spin (LAMMPS's 2D
    zeroes them); a 3D run read as 2D would silently lose a dimension of every branch
    vector (overlaps tens of times too large). z may differ from its median by 1e-9 of
    the in-plane extent (printing); any z velocity or in-plane spin is motion.

    Parameters
    ----------
    xyz : (n, 3) array
        Positions [m].
    velocity_z : (n,) array
        z velocities [m s-1].
    spin_xy : (n, 2) array
        x and y spins [rad s-1].
    """
    if len(xyz) == 0:
        return None
    span = float(np.ptp(xyz[:, :2], axis=0).max())
    off = np.abs(xyz[:, 2] - np.median(xyz[:, 2]))
    if off.max() > 1e-9 * max(span, np.finfo(float).tiny):
        r = int(np.argmax(off))
        return r, f"z spans {np.ptp(xyz[:, 2]):.3g} m (z = {xyz[r, 2]!r} against the median {np.median(xyz[:, 2])!r})"
    moving = np.abs(np.column_stack([velocity_z, spin_xy]))
    if moving.max() > 0:
        r, c = np.unravel_index(int(np.argmax(moving)), moving.shape)
        return int(r), f"{('z velocity', 'x spin', 'y spin')[c]} up to {moving[r, c]:.3g}"
    return None


def _check_planar(particles, source):
    """FrameError where ``planar=True`` is asked of particles that move out of a plane (:func:`planar_violation`)."""
    def column(name, n):
        return particles[name].to_numpy(dtype=np.float64) if name in particles else np.zeros(n)

    n = len(particles)
    found = planar_violation(np.column_stack([column("x", n), column("y", n), column("z", n)]), column("vz", n),
                             np.column_stack([column("wx", n), column("wy", n)]))
    if found is not None:
        r, what = found
        raise FrameError(f"{source}: planar=True (a 2D scene) but the particles move in 3D: {what}, particle "
                         f"{particles['id'].iloc[r]} at time {float(particles['time'].iloc[r])!r} s; read it as 3D "
                         "(planar=False)")


_QUATERNION_COLUMNS = tuple(f"q{c}" for c in QUATERNION)


def _orientation(particles, planar, source):
    """``(name, values per row, convention)`` of the particles' orientation columns, or None.

    3D: ``qw, qx, qy, qz`` (all four), each row a finite unit quaternion within
    :data:`fabric.checks.QUATERNION_TOLERANCE`; 2D: ``angle``, finite [rad]. FrameError
    otherwise, naming the worst row's particle and time.
    """
    given = [c for c in _QUATERNION_COLUMNS if c in particles.columns]
    if planar and given:
        raise FrameError(f"{source}: a 2D scene takes its orientations as 'angle' [rad], not quaternion columns "
                         f"{given} (about z: angle = 2 atan2(qz, qw))")
    if planar:
        if "angle" not in particles.columns:
            return None
        values, name, convention = particles["angle"].to_numpy(dtype=np.float64), "angle", ANGLE_CONVENTION
        off = np.where(np.isfinite(values), 0.0, np.inf)
    else:
        if not given:
            return None
        _require(particles, _QUATERNION_COLUMNS, "particles (orientation quaternions)", source)
        values, name, convention = particles[list(_QUATERNION_COLUMNS)].to_numpy(dtype=np.float64), "orientation", \
            ORIENTATION_CONVENTION
        with np.errstate(invalid="ignore"):
            off = np.abs(np.linalg.norm(values, axis=1) - 1.0)
        off[~np.isfinite(off)] = np.inf
    bad = off > (QUATERNION_TOLERANCE if name == "orientation" else 0.0)
    if bad.any():
        k = int(np.argmax(off))
        pid, t = particles["id"].iloc[k], float(particles["time"].iloc[k])
        what = (f"angle {float(values[k])!r} is not finite" if name == "angle" else
                f"quaternion {values[k].tolist()} is not a finite unit quaternion (| |q| - 1 | = {off[k]:.3g}, "
                f"tolerance {QUATERNION_TOLERANCE:g}: 7 significant digits or more)")
        raise FrameError(f"{source}: {int(bad.sum())} particle rows have a bad orientation; the worst, particle "
                         f"{pid} at time {t!r} s: {what}")
    return name, values, convention


#: The particles frame's optional shape columns, per contract variable.
_SHAPE_COLUMNS = {"semi_axes": ("semi_axis_x", "semi_axis_y", "semi_axis_z"),
                  "blockiness": ("blockiness_1", "blockiness_2")}
_SHAPE_DIMS = {"blockiness": ("exponent", list(BLOCKINESS))}


def _particle_shapes(particles, planar, arms, source) -> dict:
    """The shape columns of the particles frame, as (rows, k) arrays by variable (the orientation:
    :func:`_orientation`, required with them)."""
    out = {}
    for name, columns in _SHAPE_COLUMNS.items():
        present = [c for c in columns if c in particles.columns]
        if present and len(present) < len(columns):
            raise FrameError(f"{source}: the particles have the columns {present} but not "
                             f"{[c for c in columns if c not in present]} (variable {name!r} needs all of {list(columns)})")
        if present:
            out[name] = particles[list(columns)].to_numpy(dtype=np.float64)
    if not out:
        return out
    if planar:
        raise FrameError(f"{source}: ellipsoids and superquadrics (columns {list(_SHAPE_COLUMNS['semi_axes'])}) "
                         "are 3D only")
    if "semi_axes" not in out or not set(_QUATERNION_COLUMNS) <= set(particles.columns):
        raise FrameError(f"{source}: shaped particles need the semi-axis columns {list(_SHAPE_COLUMNS['semi_axes'])} "
                         f"and the orientation {list(_QUATERNION_COLUMNS)}; found "
                         f"{[c for c in (*_SHAPE_COLUMNS['semi_axes'], *_QUATERNION_COLUMNS) if c in particles]}")
    if arms != "contact_point":
        raise FrameError(f"{source}: particles with semi-axes are no spheres: their contact point is not on the "
                         "line of centres; give the contact columns contact_point_x, ... and arms='contact_point'")
    for name, what in (("semi_axes", "positive finite semi-axes [m]"),
                       ("blockiness", "blockiness of at least 2 (convex, smooth)")):
        values = out.get(name)
        bad = None if values is None else ~np.isfinite(values) | shape_out_of_bounds(name, values)
        if bad is not None and bad.any():
            k = int(np.argmax(bad.any(axis=-1)))
            raise FrameError(f"{source}: particle {particles['id'].iloc[k]} at time {float(particles['time'].iloc[k])!r}"
                             f" s has {name} {values[k].tolist()}; every shaped particle needs {what}")
    return out


def _check_radii(particles, source):
    """FrameError for a radius that is not a positive finite number (a particle; walls are no particles)."""
    radius = particles["radius"].to_numpy(dtype=np.float64)
    bad = ~(np.isfinite(radius) & (radius > 0))
    if bad.any():
        k = int(np.argmax(bad))
        pid, t = particles["id"].iloc[k], float(particles["time"].iloc[k])
        raise FrameError(
            f"{source}: particle {pid} at time {t!r} s has radius {float(radius[k])!r}; every particle "
            f"needs a positive finite radius [m] ({int(bad.sum())} rows do not)")


#: ``cell_rate_source`` of a rate estimated from the box history (no numbers: the same for
#: every block of a streamed series; the warning carries them).
DIFFERENCED = ("ESTIMATED from differences of the box history (central; one-sided at the ends): exact only "
               "for a rate that is constant between snapshots")


def three_point_rate(values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """d values / d time along axis 0: central (second order, uneven steps), one-sided at the ends.

    numpy's ``np.gradient(values, times, axis=0)`` formula for uneven spacing, used for
    evenly spaced times too: ``np.gradient`` switches to another formula when a whole
    array's steps are equal, so its result at one snapshot could depend on how far the
    array reaches. Here the rate at snapshot k is ``a f[k-1] + b f[k] + c f[k+1]`` with
    weights from ``times[k-1:k+2]`` alone.

    Parameters
    ----------
    values : numpy.ndarray
        ``(time, ...)``, e.g. the cell matrices [m].
    times : numpy.ndarray
        ``(time,)`` [s], increasing, at least two.

    Returns
    -------
    numpy.ndarray
        Same shape as ``values`` [units of values per s].
    """
    f = np.asarray(values, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    shape = (-1,) + (1,) * (f.ndim - 1)
    out = np.empty_like(f)
    dt = np.diff(t)
    out[0] = (f[1] - f[0]) / dt[0]
    out[-1] = (f[-1] - f[-2]) / dt[-1]
    if len(t) > 2:
        h1, h2 = dt[:-1].reshape(shape), dt[1:].reshape(shape)
        a = -h2 / (h1 * (h1 + h2))
        b = (h2 - h1) / (h1 * h2)
        c = h1 / (h2 * (h1 + h2))
        out[1:-1] = a * f[:-2] + b * f[1:-1] + c * f[2:]
    return out


def _differenced_rate(cell, times, source):
    """dH/dt by central differences, with a :class:`~fabric.errors.CellRateWarning` where the
    rate was not constant.

    The one-sided differences on either side of a snapshot agree when the rate is
    constant (a ``fix deform ... erate`` box, a fixed ``velGrad``); where they do not, the
    central difference is only an estimate: its error at a snapshot is at least half
    their disagreement, and the image velocity of a contact across the boundary is
    off by that times its image shift.

    Every snapshot's rate is a function of itself and its two neighbours only
    (:func:`three_point_rate`), so a series read in ranges, each with one neighbour
    snapshot on either side, gets the rates of the series read whole, bit for bit.
    """
    rate = three_point_rate(cell, times)
    if len(times) < 3:
        return rate
    one_sided = np.diff(cell, axis=0) / np.diff(times)[:, None, None]
    jump = np.abs(np.diff(one_sided, axis=0))  # (n - 2, i, j): change of rate around each inner snapshot
    scale = np.abs(one_sided).max()
    # a constant rate leaves only the rounding of the box: |H| eps / dt per difference
    rounding = 8 * np.finfo(np.float64).eps * np.abs(cell).max() / np.diff(times).min()
    worst = float(jump.max())
    if worst > rounding and worst > 1e-9 * scale:
        t, r, c = np.unravel_index(int(np.argmax(jump)), jump.shape)
        import warnings

        from ..errors import CellRateWarning

        # a CellRateWarning carries its numbers: a conversion's blocks and ranges show one, merged
        warnings.warn(CellRateWarning(source, (r, c), worst, times[t + 1], scale), stacklevel=4)
    return rate


def _resistance(contacts, axes, planar, sign):
    """Rolling and twisting resistance of the contact rows, on q (module docstring).

    Parameters
    ----------
    contacts : pandas.DataFrame
        The contact rows (``force_rolling_x, ...`` [N], ``torque_rolling_x, ...`` [N m],
        ``torque_twisting`` [N m], where present).
    axes : tuple of str
        The scene's components.
    planar : bool
        A 2D scene: ``torque_rolling`` from ``torque_rolling_z`` (a scalar z torque), no
        ``torque_twisting``.
    sign : numpy.ndarray
        Per row, -1 where id1 > id2 were swapped into ``(p, q)`` (rows with walls never are).

    Returns
    -------
    dict
        Name -> values per row (``(rows, len(axes))`` or ``(rows,)``), in the order of
        :data:`fabric.schema.OPTIONAL`.

    Notes
    -----
    The three act as couples on id1 and id2, not as action and reaction
    (:mod:`fabric.schema`): ``force_rolling`` is the same force on both (not flipped);
    ``torque_rolling`` on id2 is minus the one on id1, so on q it is ``sign`` times the
    column; ``torque_twisting n`` with n from id1 to id2 flips both factors when p = id2,
    so the number is not flipped.
    """
    out = {}
    if _has(contacts, "force_rolling_", axes):
        out["force_rolling"] = _vector(contacts, "force_rolling_", axes)
    rolling_axes = ("z",) if planar else axes
    if _has(contacts, "torque_rolling_", rolling_axes):
        torque = _vector(contacts, "torque_rolling_", rolling_axes) * sign[:, None]
        out["torque_rolling"] = torque[:, 0] if planar else torque
    if not planar and "torque_twisting" in contacts.columns:  # no twisting in the plane
        out["torque_twisting"] = contacts["torque_twisting"].to_numpy(dtype=np.float64)
    return out


_WALL_STATE = (("wall_point_", "", "wall_point"), ("wall_normal_", "n", "wall_normal"),
               ("wall_v", "v", "wall_velocity"), ("wall_w", "w", "wall_spin"))


def _wall_variables(position, ids, n_contacts, contacts, is_wall, walls, ct_index, column, axes, spin_axes, planar,
                    source):
    """Per-contact wall state (``wall_point``, ``wall_normal``, ``wall_velocity``, ``wall_spin``):
    ``({name: (dims, values, attrs)}, the "wall_kinds" attribute or None)``; ``position``
    the particles' ``(time, particle, i)`` grid, ``ids`` theirs (sorted)."""
    rows = contacts[is_wall]
    n = len(rows)
    looked_up = None
    if walls is not None:
        _require(walls, ["id", *axes, *(f"n{a}" for a in axes)], "walls", source)
        key = ["time", "id"] if "time" in walls.columns else ["id"]
        if walls.duplicated(key).any():
            raise FrameError(f"{source}: the walls frame has duplicate rows for {key}")
        want = rows[["time", "id2"]].rename(columns={"id2": "id"})[key].reset_index(drop=True)
        looked_up = want.merge(walls, on=key, how="left", validate="many_to_one")
        missing = looked_up[list(axes)].isnull().any(axis=1).to_numpy()
        if missing.any():
            k = int(np.flatnonzero(missing)[0])
            raise FrameError(f"{source}: a contact names wall {int(want['id'].iloc[k])} that the walls frame "
                             f"does not have (time {float(rows['time'].iloc[k])})")
    values = {}
    for stem, wall_stem, name in _WALL_STATE:
        comp = spin_axes if name == "wall_spin" else axes
        if _has(rows, stem, comp):
            v = _vector(rows, stem, comp)
        elif looked_up is not None and _has(looked_up, wall_stem, comp):
            v = _vector(looked_up, wall_stem, comp)
        elif name in ("wall_velocity", "wall_spin"):
            v = np.zeros((n, len(comp)))  # a wall at rest
        else:
            raise FrameError(
                f"{source}: contacts with walls need the wall's {name.replace('wall_', '')}: columns "
                f"{[stem + a for a in comp]} in the contact rows, or a walls frame with "
                f"{[wall_stem + a for a in comp] if wall_stem else list(comp)}")
        values[name] = v
    normal = values["wall_normal"]
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    if not (np.isfinite(length) & (length > 0)).all():
        raise FrameError(f"{source}: wall normals of zero length or not finite")
    normal = normal / length
    # two-sided: turn the normal toward the particle
    x_p = position[ct_index[is_wall], np.searchsorted(ids, rows["id1"].to_numpy())]
    side = np.sum((x_p - values["wall_point"]) * normal, axis=1, keepdims=True)
    values["wall_normal"] = np.where(side < 0, -normal, normal)
    t_index, c_index = ct_index[is_wall], column[is_wall]
    out_vars = {}
    for name, v in values.items():
        out = np.full((len(position), n_contacts, v.shape[1]), np.nan)
        out[t_index, c_index] = v
        if planar and name == "wall_spin":
            out_vars[name] = (("time", "contact"), out[..., 0], WALLS[name].attrs())
        else:
            out_vars[name] = (("time", "contact", "i"), out, WALLS[name].attrs())
    kinds = None
    if looked_up is not None and "kind" in looked_up:
        kinds = dict(zip(rows["id2"].to_numpy().tolist(), looked_up["kind"].astype(str).tolist()))
        kinds = ", ".join(f"{k}: {v}" for k, v in sorted(kinds.items()))
    return out_vars, kinds


def _box_variables(box, times, axes, source):
    """The box's variables (``cell``, ``origin``, ``periodic``, ``cell_rate``) at ``times`` [s]:
    ``({name: (dims, values, attrs)}, periodic, the "cell_rate_source" attribute)``."""
    _require(box, ["time", *(f"cell_{a}{b}" for a in axes for b in axes)], "box", source)
    box = box.drop_duplicates("time").set_index("time").reindex(times)
    if box.isnull().any().any():
        missing = box.index[box.isnull().any(axis=1)].tolist()
        raise FrameError(f"{source}: no box for the times {missing[:10]}")
    cell = np.stack([[box[f"cell_{a}{b}"].to_numpy(dtype=float) for b in axes] for a in axes]).transpose(2, 0, 1)
    out = {"cell": (("time", "i", "j"), cell, {"units": "m", "long_name": "periodic cell: component i of base vector j"})}
    if _has(box, "origin_", axes):
        out["origin"] = (("time", "i"), _vector(box, "origin_", axes), {"units": "m", "long_name": "lower corner of the cell"})
    periodic = np.array([bool(box[f"periodic_{a}"].iloc[0]) if f"periodic_{a}" in box else False for a in axes])
    out["periodic"] = ("i", periodic, {"long_name": "periodic in this direction"})
    if _has(box, "cell_rate_", [f"{a}{b}" for a in axes for b in axes]):
        rate = np.stack([[box[f"cell_rate_{a}{b}"].to_numpy(dtype=float) for b in axes] for a in axes]).transpose(2, 0, 1)
        rate_source = "given with the box"
    elif len(times) > 1:
        rate = _differenced_rate(cell, times, source)
        rate_source = DIFFERENCED
    else:
        rate = np.zeros_like(cell)
        rate_source = "one snapshot: the cell is taken as fixed"
    out["cell_rate"] = (("time", "i", "j"), rate, {"units": "m s-1", "long_name": "rate of change of the cell matrix"})
    return out, periodic, rate_source


def _whole_cells(cells: np.ndarray, at: np.ndarray, vectors: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """The whole cells ``k`` with ``H k = v`` for each vector: ``np.where(periodic,
    np.round(np.linalg.solve(cells[at], vectors)), 0.0)``, exactly.

    One inverse a snapshot instead of one LU solve a row (a 3x3 system per contact: most
    of the cost of placing the images); the rounded result is the same wherever the two
    differ by less than the distance to the nearest half-integer. Rows within ``1e-6 (1 +
    |k|)`` of one in a periodic direction are solved one by one as before, and so is every
    row where a cell is far from orthogonal (condition number >= 1e3: the inverse's error
    grows with its square) or the result is not finite.

    Parameters
    ----------
    cells : (n_snapshots, d, d) ndarray
        ``H`` [m] of each snapshot.
    at : (n,) int ndarray
        The snapshot of each row.
    vectors : (n, d) ndarray
        ``v`` [m].
    periodic : (d,) bool ndarray
        Directions rounded (the others are 0).

    Returns
    -------
    (n, d) ndarray
        ``k`` (float, whole numbers; 0 in the directions that are not periodic).
    """
    def solved(rows):
        return np.linalg.solve(cells[at[rows]], vectors[rows][..., None])[..., 0]

    used = np.unique(at)
    try:
        inverse = np.zeros_like(cells)
        inverse[used] = np.linalg.inv(cells[used])
        conditioned = bool((np.linalg.cond(cells[used]) < 1e3).all())
    except np.linalg.LinAlgError:  # (solve raises it, as before)
        conditioned = False
    if not conditioned:
        return np.where(periodic, np.round(solved(slice(None))), 0.0)
    k = np.einsum("nij,nj->ni", inverse[at], vectors)
    if not np.isfinite(k).all():
        return np.where(periodic, np.round(solved(slice(None))), 0.0)
    near = (np.abs(k - np.floor(k) - 0.5) < 1e-6 * (1.0 + np.abs(k))) & periodic
    rows = np.flatnonzero(near.any(axis=1))
    if rows.size:
        k[rows] = solved(rows)
    return np.where(periodic, np.round(k), 0.0)


def _unique_pairs(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(np.stack([p, q], axis=1), axis=0, return_inverse=True)`` (rows sorted by p,
    then q), through one integer key where the ids allow it: the row-wise unique sorts
    structured rows, several times slower."""
    if len(p) and np.issubdtype(p.dtype, np.integer) and np.issubdtype(q.dtype, np.integer):
        p0, q0 = int(p.min()), int(q.min())
        span_p, span_q = int(p.max()) - p0 + 1, int(q.max()) - q0 + 1
        if span_p * span_q < 2**62:
            key = (p.astype(np.int64) - p0) * span_q + (q.astype(np.int64) - q0)
            if span_p * span_q <= 8 * len(key) + (1 << 20):  # few possible keys: a mask of them, no sort
                mark = np.zeros(span_p * span_q, bool)
                mark[key] = True
                keys = np.flatnonzero(mark)
                column = (np.cumsum(mark) - 1)[key]
                return np.stack([(keys // span_q + p0).astype(p.dtype), (keys % span_q + q0).astype(q.dtype)],
                                axis=1), column
            _, first, column = np.unique(key, return_index=True, return_inverse=True)
            return np.stack([p[first], q[first]], axis=1), column.reshape(-1)
    pairs, column = np.unique(np.stack([p, q], axis=1), axis=0, return_inverse=True)
    return pairs, column.reshape(-1)


def check_wall_policy(walls: str) -> None:
    """ValueError unless ``walls`` is ``"keep"`` or ``"drop"`` (the readers' wall option)."""
    if walls not in ("keep", "drop"):
        raise ValueError(f"walls must be 'keep' or 'drop', not {walls!r}")


_Q_IS_WALL_ATTRS = {"long_name": "q is a wall (flat boundary), not a particle: its id is -1 - q"}


def with_wall_layout(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` with the coordinate ``q_is_wall`` (all False) and the wall variables (NaN)
    where :func:`from_frames` left them out (no wall contact in these snapshots), so that
    every block of a series with walls has the same variables, with the same dims as
    :func:`from_frames` gives them (2D: a scalar ``wall_spin``), and can go into one archive."""
    if "contact" not in ds.dims or "q_is_wall" in ds.coords:
        return ds
    ds = ds.assign_coords(q_is_wall=("contact", np.zeros(ds.sizes["contact"], bool), dict(_Q_IS_WALL_ATTRS)))
    planar = ds.sizes["i"] == 2
    for name, spec in WALLS.items():
        dims = spec.dims_for(planar)
        ds[name] = (dims, np.full(tuple(ds.sizes[d] for d in dims), np.nan), spec.attrs())
    return ds
