"""Particle states gathered onto contacts: arms, normals, periodic images.

``gather`` turns a dataset of particle variables (``position``, ``velocity``, ``spin``,
``radius`` over ``time x particle``) and a contact topology (coordinates ``p``, ``q``,
``active``, and the periodic ``image`` of q) into the contact variables that
``fabric.decompose`` needs (``normal``, ``arm_p``, ``arm_q``, ``velocity_p``, ...).
It is written with xarray indexing only, so it stays lazy on dask input.

Periodic images. The image of q that touches p sits at ``x^q + H k``, where the columns
of the cell matrix ``H`` (variable ``cell``, dims ``time, i, j``: component i of base
vector j) span the periodic cell and ``k`` (``image``, integers) counts cells. In a
deforming cell (Lees-Edwards shear, YADE's ``velGrad``, LAMMPS ``fix deform ... remap v``)
that image moves with ``v^q + (dH/dt) k``: the particle's velocity plus the cell's affine
velocity at the image shift. Without that term a contact across the boundary gets a
relative velocity of the order of the cell rate times the cell size, often tens of
times its real value. ``dH/dt`` is the variable ``cell_rate``; where it is absent the
cell is taken as fixed. Where the engine wrote them per contact, its own branch vector
(from p's centre to q's touching image) and image velocity are used instead of
``x^q + H k - x^p`` and ``(dH/dt) k``: engines write positions and cells with few
digits (LIGGGHTS: 6 for the box), and a servo-controlled cell's rate is not in its
box history.

Walls. A contact whose coordinate ``q_is_wall`` is True is between the particle p and
a flat wall (plane, facet, mesh face) with id ``-1 - q``: q is never a particle id.
Its state comes from the contact variables ``wall_point`` (the wall's reference point),
``wall_normal`` (the wall's unit normal at the contact, toward p), ``wall_velocity`` and
``wall_spin`` (the wall's rigid motion). Then ``normal = -wall_normal``; ``radius_q =
inf`` (zero curvature); ``overlap = R^p - d`` with ``d`` the distance from p's centre to
the plane; ``arm_p = R^p n`` (``arms="spheres"``: the limit of the ratio point for
R^q -> inf; the effective radius ``fabric.decompose`` uses stays R^p) or to the engine's
contact point; ``arm_q = x^p + arm_p - wall_point``; ``velocity_q = wall_velocity``
(the velocity of the reference point), ``spin_q = wall_spin``. Motions that use only
the material velocities at the contact point (deformation, sliding, rolling 1 and 3,
twisting) do not depend on the choice of the reference point; ``rigid_*`` and
``rolling_2``, which use the arms themselves, do.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .errors import UnknownParticles, require_variables
from .schema import INPUTS, OPTIONAL


def _matvec(matrix, vector):
    """``M @ v`` over the labelled dims: ``matrix (..., i, j)``, ``vector (..., i)`` -> ``(..., i)``
    (DataArrays or Variables)."""
    return xr.dot(matrix, _renamed(vector, "i", "j"), dim="j")


def _renamed(array, old: str, new: str):
    """``array`` (a DataArray or a Variable) with its dim ``old`` called ``new``."""
    if isinstance(array, xr.Variable):
        return xr.Variable(tuple(new if d == old else d for d in array.dims), array.data, array.attrs)
    return array.rename({old: new})


def particle_index(ds: xr.Dataset, ids: xr.DataArray) -> xr.DataArray:
    """Positions along ``particle`` of the particle ids in ``ids``.

    Parameters
    ----------
    ds : xarray.Dataset
        With the ``particle`` coordinate (particle ids).
    ids : xarray.DataArray
        Particle ids to look up (``p`` or ``q``).

    Returns
    -------
    xarray.DataArray
        Integer positions, dims of ``ids``.

    Raises
    ------
    UnknownParticles
        (a ``KeyError``) naming every id of ``ids`` that is not in ``particle``.
    """
    known = ds["particle"].values
    wanted = ids.values  # (once: on an archive the coordinate is lazy)
    order = np.argsort(known)
    where = np.searchsorted(known, wanted, sorter=order)
    where = np.clip(where, 0, len(known) - 1)
    found = order[where]
    bad = known[found] != wanted
    if bad.any():
        unknown = sorted(set(wanted[bad].tolist()))
        shown = ", ".join(map(str, unknown[:20])) + (f", ... ({len(unknown)} in all)" if len(unknown) > 20 else "")
        raise UnknownParticles(f"contacts name particle ids that are not in the particle coordinate: {shown}", unknown)
    return xr.DataArray(found, dims=ids.dims)


def wall_flags(ds: xr.Dataset) -> xr.DataArray | None:
    """The coordinate ``q_is_wall`` where some contact's q is a flat wall, else None."""
    return ds["q_is_wall"] if "q_is_wall" in ds.coords and bool(ds["q_is_wall"].any()) else None


def contact_indices(ds: xr.Dataset, wall: xr.DataArray | None, sides=("p", "q")) -> dict[str, xr.Variable]:
    """Positions along ``particle`` of each contact's p and q (:func:`particle_index`), of
    ``sides``; q's is p's where ``wall`` (:func:`wall_flags`) marks q a wall."""
    ids = {side: xr.DataArray(np.asarray(ds[side].values), dims=ds[side].dims)  # (read once)
           for side in dict.fromkeys(("p", *sides))}
    if "q" in ids and wall is not None:
        ids["q"] = ids["q"].where(~xr.DataArray(np.asarray(wall.values), dims=wall.dims), ids["p"])
    return {side: particle_index(ds, ids[side]).variable for side in sides}


def cell_inverse(cell: xr.DataArray) -> xr.DataArray:
    """``H^-1`` of each snapshot's cell matrix (dims ``(..., i, j)`` in and out) [1/m]; lazy on dask."""
    return xr.apply_ufunc(np.linalg.inv, cell.transpose(..., "i", "j"), input_core_dims=[["i", "j"]],
                          output_core_dims=[["i", "j"]], dask="parallelized", output_dtypes=[float])


def nearest_image(offset: xr.DataArray, cell: xr.DataArray, periodic: xr.DataArray) -> xr.DataArray:
    """``offset - H k`` with ``k`` the integer image shift (periodic directions) that makes it shortest
    in the cell's fractional coordinates (offsets shorter than half the cell); lazy on dask.

    Parameters
    ----------
    offset : (..., i) xarray.DataArray
        Vectors [m].
    cell : (..., i, j) xarray.DataArray
        The cell matrix H (columns: the cell vectors) [m].
    periodic : (i,) bool xarray.DataArray
        The periodic directions; the others are left as they are.

    Returns
    -------
    xarray.DataArray
        ``offset`` moved by whole cells in the periodic directions.
    """
    fraction = xr.dot(cell_inverse(cell), offset.rename(i="j"), dim="j")
    shift = xr.apply_ufunc(np.round, fraction, dask="allowed").where(periodic, 0.0)
    return offset - xr.dot(cell, shift.rename(i="j"), dim="j")


def reference_offset(ds: xr.Dataset) -> xr.DataArray | None:
    """(time, particle, i) [m]: each sphere's body's reference point (its centre of mass)
    minus the sphere's centre, 0 for a free sphere; None for a dataset without bodies.

    ``arm_p - arm_q`` of a contact is then the branch between the bodies' centres; the
    spheres' branch is ``arm_p - arm_q + offset_p - offset_q``. In periodic directions the
    nearest image of the centre is taken (LAMMPS wraps centres and members into the box
    separately; YADE does not wrap them). Lazy data stay lazy (only the coordinates
    ``body`` and ``clump`` and the box are read).
    """
    if "clump_position" not in ds or "body" not in ds.coords:
        return None
    body = np.asarray(ds["body"].values)
    clumps = np.asarray(ds["clump"].values)
    # a member's body is a clump (YADE: a clump's own id; LAMMPS: the atom storing the body, maybe the member)
    member = np.isin(body, clumps)
    at = np.where(member, np.searchsorted(clumps, np.where(member, body, clumps[0])), 0)
    centre = ds["clump_position"].isel(clump=xr.DataArray(at, dims="particle")).drop_vars("clump")
    offset = centre - ds["position"]
    if "cell" in ds and "periodic" in ds and bool(np.asarray(ds["periodic"].values).any()):
        offset = nearest_image(offset, ds["cell"], ds["periodic"])
    return offset.where(xr.DataArray(member, dims="particle"), 0.0).reset_coords(drop=True)


def contact_point(ds: xr.Dataset) -> xr.DataArray:
    """The contact point ``c = x^p + r^p`` [m] of every contact: p's reference point plus its arm.

    Kuhn and Bagi (2005), section 2 (Fig. 1): the arm ``r^p`` (``arm_p``) runs from p's
    reference point ``x^p`` to the contact point. ``x^p`` is p's ``position`` as the dataset
    holds it (wrapped into a periodic cell or not, as the engine wrote it), or, for a member
    of a rigid body (``clump_position``, coordinate ``body``), its body's centre of mass at
    the image nearest the member (:func:`reference_offset`). The point is therefore the one
    next to p; q's touching image is at ``c - r^q``, and for a wall contact (``q_is_wall``)
    ``c`` lies on the wall. Which point it is depends on how the arms were made (the
    attribute ``contact_point`` of ``arm_p``): with ``arms="spheres"`` (the readers'
    default) the point dividing the centre distance in the ratio R^p : R^q, with
    ``arms="contact_point"`` the engine's own (to rounding).

    Parameters
    ----------
    ds : xarray.Dataset
        Particle ``position`` (time, particle, i), contact coordinate ``p`` and ``arm_p``
        (time, contact, i) (the readers' output, or that of :func:`fabric.decompose`).

    Returns
    -------
    xarray.DataArray
        (time, contact, i) [m], NaN where the contact is inactive (as ``arm_p``); lazy on
        dask input.

    Raises
    ------
    MissingVariable
        Naming ``position`` or ``arm_p`` where one is missing.
    """
    require_variables(ds, ["position", "arm_p"], "the contact point x^p + arm_p",
                      hint="read the dataset with fabric.io (the arms come from fabric.contacts.gather)")
    index_p = particle_index(ds, ds["p"])
    reference = ds["position"]
    offset = reference_offset(ds)
    if offset is not None:
        reference = reference + offset
    point = reference.isel(particle=index_p).drop_vars(["particle", "body"], errors="ignore") + ds["arm_p"]
    how = ds["arm_p"].attrs.get("contact_point", "p's reference point plus arm_p")
    return point.transpose(*[d for d in ds["arm_p"].dims]).rename("contact_point").assign_attrs(
        {**OPTIONAL["contact_point"].attrs(), "long_name": "contact point x^p + arm_p", "contact_point": how})


def contact_point_of(ds: xr.Dataset) -> xr.DataArray | None:
    """``ds["contact_point"]`` where given, else :func:`contact_point` where ``position`` and
    ``arm_p`` make it, else None."""
    if "contact_point" in ds:
        return ds["contact_point"]
    return contact_point(ds) if "position" in ds and "arm_p" in ds else None


def _at_contacts(variable: xr.Variable, index: xr.Variable, active) -> xr.Variable:
    """``variable.isel(particle=index).where(active)``: a particle variable at each contact's
    particle, NaN where the contact is inactive. In numpy for an in-memory float64 ``(time,
    particle, ...)`` variable (the same values and attributes, one copy instead of xarray's
    indexed copy and masked copy: most of the cost of gathering a block), else by xarray
    (lazy stays lazy)."""
    if (isinstance(active, xr.Variable) and type(variable.data) is np.ndarray and type(active.data) is np.ndarray
            and type(index.data) is np.ndarray and variable.dtype == np.float64
            and variable.dims[:2] == ("time", "particle") and active.dims == ("time", "contact")
            and index.dims == ("contact",) and active.shape == (variable.shape[0], index.shape[0])):
        values = np.take(variable.data, index.data, axis=1)
        values[~active.data] = np.nan
        return xr.Variable(("time", "contact", *variable.dims[2:]), values, dict(variable.attrs))
    return variable.isel(particle=index).where(active)


def _engine_where_given(engine: xr.Variable, active, computed: xr.Variable) -> xr.Variable:
    """``xr.where(engine.notnull().all("i"), engine.where(active), computed)``: the engine's
    vector where all its components are given (NaN there where inactive), else the computed
    one; in numpy for in-memory float64 ``(time, contact, i)`` variables, else by xarray."""
    dims = ("time", "contact", "i")
    if (isinstance(active, xr.Variable) and all(type(v.data) is np.ndarray for v in (engine, active, computed))
            and engine.dims == dims and computed.dims == dims and active.dims == dims[:2]
            and engine.shape == computed.shape and active.shape == engine.shape[:2]
            and engine.dtype == np.float64 and computed.dtype == np.float64):
        given = ~np.isnan(engine.data).any(axis=-1)
        values = computed.data.copy()
        values[given & active.data] = engine.data[given & active.data]
        values[given & ~active.data] = np.nan
        return xr.Variable(dims, values, dict(engine.attrs))  # (xr.where keeps its x's)
    return xr.where(engine.notnull().all("i"), engine.where(active), computed)


def gather(
    ds: xr.Dataset,
    *,
    arms: str = "spheres",
    branch: xr.DataArray | None = None,
    image_velocity: xr.DataArray | None = None,
) -> xr.Dataset:
    """Derive the contact variables of the data contract from particle variables.

    Parameters
    ----------
    ds : xarray.Dataset
        Particle variables ``position``, ``velocity``, ``spin``, ``radius`` (dims
        ``time, particle[, i]``); coordinates ``p``, ``q`` on ``contact`` (particle ids,
        p < q); ``active`` (time, contact); optionally ``image`` (time, contact, i:
        cells to add to q's position, float with NaN where inactive), ``cell`` and
        ``cell_rate`` (time, i, j), and ``contact_point`` (time, contact, i).
    arms : {"spheres", "contact_point"}
        ``spheres``: the contact point divides the centre distance L in the ratio
        R^p : R^q, so ``arm_p = R^p L / (R^p + R^q) n`` and ``arm_q = arm_p - l``:
        with the ``overlap`` this is exact contact kinematics for Type 3 rolling (the
        README's section on overlapping spheres). ``contact_point``: arms to the
        engine's own contact point (``contact_point``), taken to the image nearest p.
    branch : xarray.DataArray, optional
        (time, contact, i) [m]: the engine's own vector from p's centre to q's touching
        image, where it wrote one. Where finite it is the geometry (normal, centre
        distance, overlap, arms), instead of ``x^q + H k - x^p`` from rounded positions
        and a possibly rounded cell.
    image_velocity : xarray.DataArray, optional
        (time, contact, i) [m s-1]: the velocity of q's touching image minus q's own
        velocity, where the engine gives it per contact. Where finite it replaces
        ``(dH/dt) k``.

    Returns
    -------
    xarray.Dataset
        ``ds`` with ``normal`` (from p's centre to q's image), ``arm_p``, ``arm_q``,
        ``velocity_p``, ``velocity_q`` (q's image velocity), ``spin_p``, ``spin_q``,
        ``radius_p``, ``radius_q`` and ``overlap`` (``R^p + R^q - L``), NaN where inactive.
    """
    if arms not in ("spheres", "contact_point"):
        raise ValueError(f"arms must be 'spheres' or 'contact_point', not {arms!r}")
    missing = [v for v in ("position", "velocity", "spin", "radius") if v not in ds]
    if missing or "p" not in ds.coords or "q" not in ds.coords:
        raise ValueError(
            f"gather needs particle variables position, velocity, spin, radius and contact "
            f"coordinates p, q; missing: {missing + [c for c in ('p', 'q') if c not in ds.coords]}"
        )
    flags = ds["q_is_wall"] if "q_is_wall" in ds.coords else None
    if flags is not None and not bool(flags.any()):
        flags = None
    if flags is not None:
        missing = [v for v in ("wall_point", "wall_normal") if v not in ds]
        if missing:
            raise ValueError(f"contacts with walls (q_is_wall) need the variables {missing}")
    # Variables (labelled by dims, no coordinates): the same arithmetic as DataArrays, without
    # aligning coordinates at every step (most of the time of a block of a few snapshots)
    variables = ds.variables
    index_p = particle_index(ds, ds["p"]).variable
    index_q = particle_index(ds, ds["q"] if flags is None else ds["q"].where(~flags, ds["p"])).variable
    wall = None if flags is None else flags.variable
    active = variables["active"] if "active" in ds else True

    def on(name, index):
        return _at_contacts(variables[name], index, active)

    position_p, position_q = on("position", index_p), on("position", index_q)
    velocity_q = on("velocity", index_q)
    shift_velocity = None  # velocity of q's touching image less q's own
    if "image" in ds:
        image = variables["image"].fillna(0.0)
        if "cell" not in ds:
            raise ValueError("variable 'image' needs the cell matrix 'cell' (time, i, j)")
        position_q = position_q + _matvec(variables["cell"], image)
        if "cell_rate" in ds:
            shift_velocity = _matvec(variables["cell_rate"], image)
    if image_velocity is not None:
        image_velocity = getattr(image_velocity, "variable", image_velocity)
        given = image_velocity.notnull().all("i")
        shift_velocity = xr.where(given, image_velocity, 0.0 if shift_velocity is None else shift_velocity)
    if shift_velocity is not None:
        velocity_q = velocity_q + shift_velocity
    engine_branch, branch = getattr(branch, "variable", branch), position_q - position_p
    if engine_branch is not None:
        # the engine's own branch vector: exact where positions and the cell are rounded
        branch = _engine_where_given(engine_branch, active, branch)
    length = np.sqrt((branch**2).sum("i", skipna=False))
    normal = branch / length
    radius_p, radius_q = on("radius", index_p), on("radius", index_q)
    overlap = radius_p + radius_q - length
    spin_q = on("spin", index_q)
    if wall is not None:
        # the wall's reference point plays q's centre; the plane, not the centre distance, gives the overlap
        wall_normal = variables["wall_normal"].where(active)
        branch = xr.where(wall, variables["wall_point"].where(active) - position_p, branch)
        normal = xr.where(wall, -wall_normal, normal)
        distance = -(branch * wall_normal).sum("i", skipna=False)
        overlap = xr.where(wall, radius_p - distance, overlap)
        radius_q = xr.where(wall, np.inf, radius_q).where(active)
        if "wall_velocity" in ds:
            velocity_q = xr.where(wall, variables["wall_velocity"], velocity_q).where(active)
        else:
            velocity_q = xr.where(wall, 0.0, velocity_q).where(active)
        if "wall_spin" in ds:
            spin_q = xr.where(wall, variables["wall_spin"], spin_q).where(active)
        else:
            spin_q = xr.where(wall, 0.0, spin_q).where(active)
    if arms == "spheres":
        arm_p = (radius_p * length / (radius_p + radius_q)) * normal
        if wall is not None:
            arm_p = xr.where(wall, radius_p * normal, arm_p)
    else:
        if "contact_point" not in ds:
            raise ValueError("arms='contact_point' needs the variable 'contact_point'")
        arm_p = variables["contact_point"] - position_p
        if "cell" in ds and "periodic" in ds and bool(ds["periodic"].any()):
            # the engine may have wrapped the contact point: take the image nearest p
            arm_p = nearest_image(xr.DataArray(arm_p), xr.DataArray(variables["cell"]),
                                  xr.DataArray(variables["periodic"])).variable
    arm_q = arm_p - branch
    out = {
        "normal": normal,
        "arm_p": arm_p,
        "arm_q": arm_q,
        "velocity_p": on("velocity", index_p),
        "velocity_q": velocity_q,
        "spin_p": on("spin", index_p),
        "spin_q": spin_q,
        "radius_p": radius_p,
        "radius_q": radius_q,
        "overlap": overlap,
    }
    specs = {**INPUTS, **OPTIONAL}
    for name, value in out.items():
        dims = [d for d in ("time", "contact", "i") if d in value.dims]
        value = value.transpose(*dims)
        value.attrs = {**value.attrs, **specs[name].attrs()}  # (a new Variable: its attrs are its own)
        out[name] = value
    out["arm_p"].attrs["contact_point"] = (
        "point dividing the centre distance in the ratio R^p : R^q" if arms == "spheres"
        else "the engine's contact point"
    )
    return ds.assign(out)
