"""What every analysis shares, one definition each: the contacts that exist, a vector's
length, the velocity gradient of the cell, an eigen-decomposition, the radius R*.

Each was written two or three times with different rules (issue 14); the one semantics
kept is documented here:

- :func:`active_mask`: ``active`` where the dataset has it, otherwise the contacts whose
  ``normal`` is finite (readers write NaN normals for contacts absent from a snapshot);
- :func:`norm`: the Euclidean length over ``i``, NaN if any component is;
- :func:`velocity_gradient`: ``L = dH/dt H^-1`` of the periodic cell;
- :func:`eigh`: eigenvalues major first, ``principal`` numbered from 0 (the position, as
  in ``numpy.linalg.eigh`` and ``xarray_einstats.linalg.eigh``), each eigenvector signed
  so that its largest component is positive;
- :func:`effective_radius`: ``R^p R^q / (R^p + R^q)``, NaN for two flat surfaces
  (:func:`fabric.kinematics.radii.effective_radius`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import xarray as xr

from ..errors import MissingVariable, require_variables
from ..kinematics import radii
from .outputs import declared

__all__ = ["active_mask", "component_labels", "effective_radius", "eigh", "interval_active", "interval_coords", "interval_ends",
           "norm", "plain_coords", "require", "velocity_gradient"]


def require(ds: xr.Dataset, names: Sequence[str], why: str) -> None:
    """Raise :class:`fabric.errors.MissingVariable` (a ContractError and a KeyError) naming the
    variables of ``names`` missing from ``ds`` and ``why`` they are needed."""
    require_variables(ds, names, why)


def active_mask(ds: xr.Dataset, dim: str = "contact") -> xr.DataArray:
    """The contacts that exist: ``ds["active"]``, else where every ``normal`` component is finite.

    Parameters
    ----------
    ds : xarray.Dataset
        Contact data per the data contract.
    dim : str
        The contact dim.

    Returns
    -------
    xarray.DataArray of bool, dims ``(time, contact)`` (lazy if ``ds`` is).

    Raises
    ------
    MissingVariable
        (a ContractError and a KeyError) if ``ds`` has neither ``active`` nor ``normal``.
    """
    if "active" in ds:
        active = ds["active"]
        return active if active.dtype == bool else active.astype(bool)
    if "normal" in ds:
        return ds["normal"].notnull().all("i")
    raise MissingVariable("the dataset has neither 'active' nor 'normal': cannot tell which contacts exist",
                          ["active"])


def norm(v: xr.DataArray, skipna: bool = False) -> xr.DataArray:
    """Euclidean length over ``i`` (``|v|`` for a scalar), ``sqrt((v_x^2 + v_y^2) + v_z^2)``.

    NaN in a component gives NaN (``skipna=False``); ``skipna=True`` sums the finite
    components only (for ``rolling_2``, three scalars of which one may be undefined).
    """
    if "i" not in v.dims:
        return abs(v)
    return np.sqrt((v * v).sum("i", skipna=skipna))


def plain_coords(a: xr.DataArray, drop_dim: str = "contact") -> dict:
    """The coordinates of ``a`` that survive a reduction over ``drop_dim`` and ``i``."""
    return {k: c for k, c in a.coords.items() if drop_dim not in c.dims and "i" not in c.dims}


def component_labels(ds_or_da: xr.Dataset | xr.DataArray, d: int) -> list[str]:
    """The labels of the vector dim ``i``: its coordinate, else ``x, y(, z)``."""
    if "i" in ds_or_da.coords:
        return [str(v) for v in ds_or_da["i"].values]
    return ["x", "y", "z"][:d]


def velocity_gradient(ds: xr.Dataset) -> xr.DataArray:
    """Velocity gradient ``L = dH/dt H^-1`` [s-1] of a periodic cell (``cell``, ``cell_rate``).

    Returns
    -------
    (time, i, j) xarray.DataArray
        ``L_ij = d v_i / d x_j``; lazy on dask input.
    """
    require(ds, ["cell", "cell_rate"], "the velocity gradient of the periodic cell")
    h, hdot = ds["cell"].transpose(..., "i", "j"), ds["cell_rate"].transpose(..., "i", "j")
    grad = xr.apply_ufunc(lambda a, b: a @ np.linalg.inv(b), hdot, h,
                          input_core_dims=[["i", "j"], ["i", "j"]], output_core_dims=[["i", "j"]],
                          dask="parallelized", output_dtypes=[float])
    return declared(grad, "velocity_gradient")


def _eigh_major_first(tensor: np.ndarray):
    """Eigenvalues (major first) and unit eigenvectors (columns) of the symmetric part."""
    tensor = np.asarray(tensor, dtype=np.float64)
    bad = ~np.isfinite(tensor).all(axis=(-2, -1))
    safe = np.where(bad[..., None, None], np.eye(tensor.shape[-1]), tensor)
    w, v = np.linalg.eigh(0.5 * (safe + np.swapaxes(safe, -1, -2)))
    w, v = w[..., ::-1], v[..., ::-1]  # major first
    # Deterministic sign: the largest component of each eigenvector is positive.
    big = np.take_along_axis(v, np.abs(v).argmax(axis=-2)[..., None, :], axis=-2)
    v = v * np.where(big < 0, -1.0, 1.0)
    w = np.where(bad[..., None], np.nan, w)
    v = np.where(bad[..., None, None], np.nan, v)
    return w, v


def eigh(tensor: xr.DataArray) -> xr.Dataset:
    """Eigen-decomposition of the symmetric part of a second-order tensor, major first (lazy).

    Parameters
    ----------
    tensor : (..., i, j) xarray.DataArray
        E.g. a fabric tensor, an orientation tensor or a velocity gradient (whose
        symmetric part is the strain rate).

    Returns
    -------
    xarray.Dataset
        ``eigenvalue`` (..., principal), in the tensor's units, in decreasing order;
        ``eigenvector`` (..., i, principal), unit (column ``k`` goes with eigenvalue
        ``k``), signed so that its largest component is positive; ``principal`` is
        ``0 .. d-1``. NaN where the tensor is not finite.
    """
    if not {"i", "j"} <= set(tensor.dims):
        raise ValueError(f"expected a tensor with dims ('i', 'j'), got {tensor.dims}")
    d = tensor.sizes["i"]
    w, v = xr.apply_ufunc(
        _eigh_major_first, tensor.transpose(..., "i", "j"),
        input_core_dims=[["i", "j"]], output_core_dims=[["principal"], ["i", "principal"]],
        dask="parallelized", output_dtypes=[np.float64, np.float64],
        dask_gufunc_kwargs={"output_sizes": {"principal": d}},
    )
    name = tensor.attrs.get("long_name", "tensor")
    reference = {"reference": tensor.attrs["reference"]} if tensor.attrs.get("reference") else {}
    return xr.Dataset(
        {"eigenvalue": w.assign_attrs(units=tensor.attrs.get("units", "1"),
                                      long_name=f"eigenvalues of {name} (decreasing)", **reference),
         "eigenvector": v.assign_attrs(units="1", long_name=f"unit eigenvectors of {name}", **reference)},
        coords={"principal": np.arange(d)},
    )


def effective_radius(ds: xr.Dataset) -> xr.DataArray:
    """``R* = R^p R^q / (R^p + R^q)`` [m] per contact: ``R^p`` when ``R^q = inf``, NaN
    for two flat surfaces (:func:`fabric.kinematics.radii.effective_radius`); lazy on dask."""
    require(ds, ["radius_p", "radius_q"], "the effective radius R*")
    r = xr.apply_ufunc(radii.effective_radius, ds["radius_p"], ds["radius_q"], dask="parallelized",
                       output_dtypes=[np.result_type(ds["radius_p"].dtype, ds["radius_q"].dtype)])
    return declared(r, "effective_radius")


def interval_coords(t: xr.DataArray) -> dict:
    """Coordinates of the intervals between consecutive snapshots of ``t`` (increments).

    Returns
    -------
    dict
        ``time`` (the interval's midpoint), ``time_start``, ``time_end``, with ``t``'s attrs.
    """
    ts, te = np.asarray(t.values[:-1]), np.asarray(t.values[1:])
    attrs = dict(t.attrs)
    return {
        "time": ("time", 0.5 * (ts + te), {**attrs, "long_name": "midpoint of the snapshot interval"}),
        "time_start": ("time", ts, {**attrs, "long_name": "start of the snapshot interval"}),
        "time_end": ("time", te, {**attrs, "long_name": "end of the snapshot interval"}),
    }


def interval_ends(a: xr.DataArray) -> tuple[xr.DataArray, xr.DataArray]:
    """The values at the start and at the end of each snapshot interval, the time coordinates
    dropped (so that the two align); lazy on dask."""
    a = a.drop_vars([c for c in a.coords if "time" in a[c].dims])
    return a.isel(time=slice(None, -1)), a.isel(time=slice(1, None))


def interval_active(active: xr.DataArray) -> xr.DataArray:
    """The contacts active at both ends of each interval (a contact that persists), labelled
    by :func:`interval_coords`; lazy on dask."""
    start, end = interval_ends(active)
    return (end & start).assign_coords(interval_coords(active["time"]))
