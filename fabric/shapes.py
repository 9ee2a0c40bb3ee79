"""Curvature tensors at the contact points from the particles' shapes (ellipsoids, superquadrics).

The labelled shell of :mod:`fabric.kinematics.shapes`: for each contact, the shape of p
and of q (particle variables ``semi_axes``, ``orientation`` and, for superquadrics,
``blockiness``; ``fabric.schema.PARTICLES_OPTIONAL``) is gathered onto the contact and
evaluated at the contact point, which the arms give: ``arm_p`` is the contact point
less p's reference point, which must be the shape's centre (the particle's
``position``). ``fabric.decompose`` calls :func:`contact_curvatures` when the dataset
carries shapes (``geometry="shapes"``, what ``"auto"`` picks then) and goes on with the
curvature tensors as if they had been given (``curvature_p``, ``curvature_q``).

Which surface: the particle's shape scaled about its centre through the contact point
(:mod:`fabric.kinematics.shapes`), so the curvature of the surface itself where the point
is on it, and for overlapping particles that of the shrunken shape through the point, as
the effective radii of overlapping spheres (README, "Non-spherical particles"). A contact
with a flat wall (coordinate ``q_is_wall``) has ``curvature_q = 0``.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .contacts import contact_indices, wall_flags
from .errors import MissingVariable
from .kinematics import shapes as kernels
from .schema import GEOMETRIES, INPUTS, core_dims

__all__ = ["contact_curvatures", "contact_normals", "shape_variables"]


def shape_variables(ds: xr.Dataset) -> list[str]:
    """The particle-shape variables of ``ds`` that :func:`contact_curvatures` reads.

    ``semi_axes`` and ``orientation``, and ``blockiness`` where present.
    """
    return [*GEOMETRIES["shapes"], *(["blockiness"] if "blockiness" in ds else [])]


def _curvature(arm, axes, orientation, blockiness=None):
    with np.errstate(invalid="ignore", divide="ignore"):  # (NaN arms of inactive contacts)
        return kernels.curvature_tensor(arm, axes, blockiness, orientation)


def _on_contacts(ds: xr.Dataset, side: str, index) -> tuple:
    """The arm of ``side`` and its particle's shape variables on the contacts, with their core dims."""
    names = shape_variables(ds)
    return (ds[f"arm_{side}"].variable, [ds[n].variable.isel(particle=index) for n in names],
            [list(core_dims(n)) for n in names])


def _normal(arm, axes, orientation, blockiness=None):
    with np.errstate(invalid="ignore", divide="ignore"):
        return kernels.surface_normal(arm, axes, blockiness, orientation)


def contact_normals(ds: xr.Dataset) -> xr.DataArray:
    """The outward unit normal of p's surface at each contact point, from its shape.

    What ``fabric.io.from_frames`` takes as the contact normal of shaped particles where
    the engine gives none: the line of centres is not normal to an ellipsoid.

    Parameters
    ----------
    ds : xarray.Dataset
        As for :func:`contact_curvatures` (``arm_p`` and p's shape are read).

    Returns
    -------
    xarray.DataArray
        (time, contact, i): ``R grad F / |grad F|`` at ``arm_p`` (dimensionless).
    """
    arm, shape, core = _on_contacts(ds, "p", contact_indices(ds, None, sides=("p",))["p"])
    normal = xr.apply_ufunc(_normal, arm, *shape, input_core_dims=[["i"], *core], output_core_dims=[["i"]],
                            dask="parallelized", output_dtypes=[np.float64])
    dims = [d for d in ("time", "contact", "i") if d in normal.dims]
    return xr.DataArray(normal.transpose(*dims), attrs={
        **INPUTS["normal"].attrs(), "source": "outward normal of p's shape (semi_axes, orientation) at the contact point"})


def contact_curvatures(ds: xr.Dataset) -> dict[str, xr.DataArray]:
    """The curvature tensors of p's and q's surfaces at each contact point, from their shapes.

    Parameters
    ----------
    ds : xarray.Dataset
        With the particle variables ``semi_axes`` ((time,) particle, i) [m], ``orientation``
        ((time,) particle, quaternion) and optionally ``blockiness`` ((time,) particle,
        exponent); the contact variables ``arm_p``, ``arm_q`` (time, contact, i) [m] from
        the shapes' centres to the contact point, and the coordinates ``p``, ``q``.
        numpy- or dask-backed (the result is lazy then: only the coordinates ``p``, ``q``,
        one particle id per contact, are read, to know which particle's shape to take).

    Returns
    -------
    dict
        ``curvature_p``, ``curvature_q``: (time, contact, i, j) DataArrays [m-1], the
        ``K^p``, ``K^q`` of Kuhn & Bagi (2005), eq. 44, in the lab frame; zero for a flat
        wall q; NaN where the arm is.

    Raises
    ------
    MissingVariable
        Naming what of the above is missing.
    """
    needed = [*shape_variables(ds), "arm_p", "arm_q"]
    missing = [n for n in needed if n not in ds]
    if missing or not {"p", "q"} <= set(ds.coords):
        raise MissingVariable(
            f"curvatures from particle shapes need the variables {needed} and the coordinates p, q; missing: "
            f"{missing + [c for c in ('p', 'q') if c not in ds.coords]}", missing)
    wall = wall_flags(ds)
    indices = contact_indices(ds, wall)
    out = {}
    for side in ("p", "q"):
        arm, shape, core = _on_contacts(ds, side, indices[side])
        curvature = xr.apply_ufunc(
            _curvature, arm, *shape, input_core_dims=[["i"], *core],
            output_core_dims=[["i", "j"]], dask="parallelized", output_dtypes=[np.float64],
            dask_gufunc_kwargs={"output_sizes": {"j": arm.sizes["i"]}})
        if side == "q" and wall is not None:
            curvature = curvature.where(~wall.variable, 0.0)
        dims = [d for d in ("time", "contact", "i", "j") if d in curvature.dims]
        out[f"curvature_{side}"] = xr.DataArray(curvature.transpose(*dims), attrs={
            **INPUTS[f"curvature_{side}"].attrs(),
            "source": "from the particle shapes (semi_axes, orientation, blockiness) at the contact point"})
    return out
