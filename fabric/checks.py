"""Checking a dataset against the data contract (``fabric.validate``)."""

from __future__ import annotations

import warnings
from collections.abc import Iterable

import numpy as np
import xarray as xr

from .schema import COMPONENTS_2D, COMPONENTS_3D, VARIABLES


class ContractError(ValueError):
    """A dataset does not follow the data contract; the message lists every problem."""


class FabricWarning(UserWarning):
    """Something in the data is suspicious but computable (e.g. NaN in active contacts)."""


#: Largest accepted | |n| - 1 | per dtype; beyond it use ``normalize=True``.
NORMAL_TOLERANCE = {np.dtype("float64"): 1e-6, np.dtype("float32"): 1e-4}


def is_planar(ds: xr.Dataset) -> bool:
    """True for a 2D scene (``i`` has 2 components), False for 3D."""
    if "i" not in ds.dims:
        raise ContractError("the dataset has no vector dim 'i' (expected 'x','y','z' or 'x','y')")
    size = ds.sizes["i"]
    if size not in (2, 3):
        raise ContractError(f"dim 'i' has {size} components; expected 3 (x, y, z) or 2 (x, y)")
    return size == 2


def is_lazy(obj) -> bool:
    """True if any variable of a Dataset (or the DataArray) is dask-backed."""
    arrays = obj.data_vars.values() if isinstance(obj, xr.Dataset) else [obj]
    return any(getattr(a, "chunks", None) is not None for a in arrays)


def _dims_ok(found: tuple[str, ...], expected: tuple[str, ...]) -> bool:
    # A single snapshot (no time dim) is accepted; dim order is free (apply_ufunc aligns by name).
    return set(found) == set(expected) or set(found) == set(expected) - {"time"}


def validate(
    ds: xr.Dataset,
    variables: Iterable[str] | None = None,
    *,
    values: bool | None = None,
) -> None:
    """Check ``ds`` against the data contract; raise one error listing every problem.

    Parameters
    ----------
    ds : xarray.Dataset
        Contact data per ``fabric.schema``.
    variables : iterable of str, optional
        Names that must be present. Default: the inputs of a full decomposition
        (``normal``, arms, velocities, spins, and ``radius_p``/``radius_q`` or
        ``curvature_p``/``curvature_q``). Every contract variable that *is* present is
        checked for dims and dtype whether required or not.
    values : bool, optional
        Also check values: unit normals, positive radii, NaN in active contacts (a
        warning, not an error). Default: only for numpy-backed data, so that a lazy
        dataset is never computed; pass True to compute the checks on dask data.

    Raises
    ------
    ContractError
        Naming each missing variable, each variable with wrong dims (expected and
        found), wrong dtype or bad values.
    """
    problems: list[str] = []
    try:
        planar = is_planar(ds)
    except ContractError as err:
        raise ContractError(str(err)) from None
    if "i" in ds.coords:
        labels = tuple(str(v) for v in ds["i"].values)
        expected = COMPONENTS_2D if planar else COMPONENTS_3D
        if labels != expected:
            problems.append(f"coordinate 'i' is {labels}; expected {expected}")

    if variables is None:
        variables = ["normal", "arm_p", "arm_q", "velocity_p", "velocity_q", "spin_p", "spin_q"]
        if not {"radius_p", "radius_q"} <= set(ds.data_vars):
            variables += ["curvature_p", "curvature_q"]
    for name in variables:
        if name not in ds.data_vars:
            spec = VARIABLES[name].dims_for(planar)
            problems.append(f"missing variable {name!r} (dims {spec}, {VARIABLES[name].long_name})")

    for name in ds.data_vars:
        if name not in VARIABLES:
            continue
        spec = VARIABLES[name]
        expected = spec.dims_for(planar)
        found = ds[name].dims
        if expected is None:
            problems.append(f"variable {name!r} does not exist in a 2D scene")
            continue
        if not _dims_ok(found, expected):
            problems.append(f"variable {name!r} has dims {found}; expected {expected}")
        dtype = ds[name].dtype
        if name == "active":
            if dtype != bool:
                problems.append(f"variable 'active' has dtype {dtype}; expected bool")
        elif not np.issubdtype(dtype, np.floating):
            problems.append(
                f"variable {name!r} has dtype {dtype}; expected floating point "
                f"(convert with ds[{name!r}].astype('float64'))"
            )

    if values is None:
        values = not is_lazy(ds)
    if values and not problems:
        problems += _value_problems(ds, planar)
    if problems:
        raise ContractError("dataset does not follow the data contract:\n  - " + "\n  - ".join(problems))


def normal_problem(normal: np.ndarray, name: str = "normal") -> str | None:
    """A message if any finite normal is not of unit length within the dtype's tolerance."""
    length = np.sqrt(np.sum(np.asarray(normal, dtype=np.float64) ** 2, axis=-1))
    error = np.abs(length - 1.0)
    tolerance = NORMAL_TOLERANCE.get(np.dtype(normal.dtype), 1e-6)
    bad = np.isfinite(error) & (error > tolerance)
    if not bad.any():
        return None
    worst = np.nanmax(np.where(bad, error, np.nan))
    return (
        f"variable {name!r}: {int(bad.sum())} of {error.size} vectors are not unit length "
        f"(largest | |n| - 1 | = {worst:.3g}, tolerance {tolerance:g}); "
        "pass normalize=True to renormalize"
    )


def _value_problems(ds: xr.Dataset, planar: bool) -> list[str]:
    problems = []
    if "normal" in ds:
        msg = normal_problem(ds["normal"].values)
        if msg:
            problems.append(msg)
    for name in ("radius_p", "radius_q"):
        if name in ds:
            r = ds[name].values
            bad = ~np.isnan(r) & ~(r > 0)
            if bad.any():
                problems.append(f"variable {name!r}: {int(bad.sum())} radii are not positive (use inf for a flat wall)")
    count_nan_in_active(ds)
    return problems


def count_nan_in_active(ds: xr.Dataset, names: Iterable[str] | None = None) -> int:
    """Warn (``FabricWarning``) with the number of active contacts whose inputs hold NaN.

    NaN in an active contact propagates into its motions; it is not an error, but it
    is counted so that it is never silent. Returns the count.
    """
    if "active" not in ds:
        return 0
    names = [n for n in (names or ds.data_vars) if n != "active" and n in VARIABLES and n in ds]
    active = ds["active"]
    found = {}
    for name in names:
        arr = ds[name]
        nan = arr.isnull()
        extra = [d for d in nan.dims if d not in active.dims]
        if extra:
            nan = nan.any(extra)
        n = int((nan & active).sum())
        if n:
            found[name] = n
    total = sum(found.values())
    if total:
        detail = ", ".join(f"{k}: {v}" for k, v in found.items())
        warnings.warn(
            f"NaN in active contacts (they propagate into the motions): {detail}",
            FabricWarning,
            stacklevel=3,
        )
    return total
