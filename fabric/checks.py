"""Checking data against the data contract: ``fabric.validate`` and the kernels' own check.

Two passes, one rule book. :func:`validate` checks the structure of a dataset (names,
dims, dtypes, the ``p < q`` order of its pairs) without touching data values, and on
request their values; :func:`check_values` checks the values of one chunk of numpy
arrays (vectors last), and is what ``fabric.decompose`` runs on every chunk before either
engine computes anything, so that the numba and numpy engines see the same contract and
raise the same error, on numpy and dask input alike (on dask input, inside the chunk's
task: nothing computes early).

The value rules:

- normals finite and of unit length within :data:`NORMAL_TOLERANCE` (with
  ``normalize=True``: finite and non-zero); NaN only where a contact is not active;
- radii positive (``inf`` for a flat wall) or NaN;
- ``overlap < radius_p + radius_q`` (a larger overlap is no pair of touching spheres);
- no ``inf`` in any other contact variable;
- NaN in an active contact is not an error: it propagates into that contact's motions,
  and is counted (a :class:`FabricWarning` with the exact number of entries per variable).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping

import numpy as np
import xarray as xr

from .schema import COMPONENTS_2D, COMPONENTS_3D, MOTIONS, VARIABLES


class ContractError(ValueError):
    """A dataset does not follow the data contract; the message lists every problem."""


class FabricWarning(UserWarning):
    """Something in the data is suspicious but computable (e.g. NaN in active contacts)."""


#: The floating dtypes the kernels compute in; any other is refused up front.
SUPPORTED_DTYPES = (np.dtype("float32"), np.dtype("float64"))

#: Largest accepted | |n| - 1 | per dtype; beyond it use ``normalize=True``.
NORMAL_TOLERANCE = {np.dtype("float64"): 1e-6, np.dtype("float32"): 1e-4}

#: Contact variables that may be ``inf`` (a flat wall's radius).
_RADII = ("radius_p", "radius_q")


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


def dtype_problem(dtype, name: str) -> str | None:
    """A message if ``dtype`` is not one the kernels compute in (float32, float64)."""
    dtype = np.dtype(dtype)
    if dtype in SUPPORTED_DTYPES:
        return None
    supported = ", ".join(str(d) for d in SUPPORTED_DTYPES)
    if np.issubdtype(dtype, np.floating):
        return f"{name} has dtype {dtype}; supported dtypes: {supported} (convert with .astype('float64'))"
    return (f"{name} has dtype {dtype}; expected floating point, supported dtypes: {supported} "
            "(convert with .astype('float64'))")


def _dims_ok(found: tuple[str, ...], expected: tuple[str, ...]) -> bool:
    # A single snapshot (no time dim) is accepted; dim order is free (apply_ufunc aligns by name).
    return set(found) == set(expected) or set(found) == set(expected) - {"time"}


def _order_problem(ds: xr.Dataset) -> str | None:
    """A message if some particle pair is not ordered ``p < q`` (wall contacts excepted)."""
    if not {"p", "q"} <= set(ds.coords) or any(is_lazy(ds[c]) for c in ("p", "q")):
        return None
    p, q = np.asarray(ds["p"].values), np.asarray(ds["q"].values)
    bad = ~(p < q)
    if "q_is_wall" in ds.coords:
        bad &= ~np.asarray(ds["q_is_wall"].values, bool)
    if not bad.any():
        return None
    k = int(np.flatnonzero(bad)[0])
    return (f"coordinates p, q: {int(bad.sum())} of {bad.size} contacts have p >= q (first: contact {k}, "
            f"p={p.flat[k]}, q={q.flat[k]}); the contract orders every pair p < q (q = -1 - wall id "
            "for a wall, with the coordinate q_is_wall)")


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
        checked for dims and dtype (float32 or float64) whether required or not.
    values : bool, optional
        Also check values (:func:`check_values`: finite unit normals, positive radii,
        overlaps below ``radius_p + radius_q``, no inf; NaN in active contacts is counted
        in a warning). Default: only for numpy-backed data, so that a lazy dataset is
        never computed; pass True to compute the checks on dask data.

    Raises
    ------
    ContractError
        Naming each missing variable, each variable with wrong dims (expected and
        found), an unsupported dtype, pairs not ordered ``p < q``, or bad values.

    Warns
    -----
    FabricWarning
        NaN in active contacts (or in particle variables), with the number of entries.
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
            spec = VARIABLES[name]
            problems.append(f"missing variable {name!r} (dims {spec.dims_for(planar)}, {spec.long_name})")

    for name in ds.data_vars:
        if name not in VARIABLES:
            continue
        expected = VARIABLES[name].dims_for(planar)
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
        else:
            msg = dtype_problem(dtype, f"variable {name!r}")
            if msg:
                problems.append(msg)
    order = _order_problem(ds)
    if order:
        problems.append(order)

    if values is None:
        values = not is_lazy(ds)
    if values and not problems:
        problems += _dataset_value_problems(ds, planar)
    if problems:
        raise ContractError("dataset does not follow the data contract:\n  - " + "\n  - ".join(problems))


def _dataset_arrays(ds: xr.Dataset, names) -> tuple[dict, np.ndarray | None, dict]:
    """The contract variables ``names`` of ``ds`` as numpy arrays, vectors last: contact
    variables with leading dims (time, contact) as ``active``'s, particle variables with
    (time, particle). Returns (contact arrays, active or None, particle arrays)."""

    def leading(a: xr.DataArray, lead: list[str]) -> np.ndarray:
        a = a.expand_dims([d for d in lead if d not in a.dims])
        return np.asarray(a.transpose(*lead, *[d for d in a.dims if d not in lead]).values)

    contact_lead = [d for d in ("time", "contact") if d in ds.dims]
    particle_lead = [d for d in ("time", "particle") if d in ds.dims]
    contact, particle = {}, {}
    for name in names:
        if name == "active" or name in MOTIONS or name not in VARIABLES or name not in ds.data_vars:
            continue  # (the motions are outputs: NaN is theirs to have, e.g. rolling_2 along an axis)
        if "contact" in ds[name].dims:
            contact[name] = leading(ds[name], contact_lead)
        elif "particle" in ds[name].dims:
            particle[name] = leading(ds[name], particle_lead)
    active = leading(ds["active"], contact_lead) if "active" in ds.data_vars else None
    return contact, active, particle


def _dataset_value_problems(ds: xr.Dataset, planar: bool) -> list[str]:
    """:func:`check_values` over a whole dataset (a warning with the NaN counts)."""
    contact, active, particle = _dataset_arrays(ds, list(ds.data_vars))
    problems, nan = check_values(contact, active=active, planar=planar)
    more, nan_particles = check_values(particle, active=True, planar=planar)
    warn_nan({**nan, **nan_particles}, stacklevel=4)
    return problems + more


def normal_problem(normal: np.ndarray, name: str = "normal") -> str | None:
    """A message if any finite normal (vectors along the last axis) is not of unit length
    within the dtype's tolerance."""
    length = np.sqrt(np.einsum("...i,...i->...", normal, normal, dtype=np.float64))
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


def check_values(
    arrays: Mapping[str, np.ndarray],
    *,
    active=None,
    planar: bool = False,
    normalize: bool = False,
    effective_radii: bool = True,
) -> tuple[list[str], dict[str, int]]:
    """The value rules of the contract (module docstring) on one chunk of numpy arrays.

    Parameters
    ----------
    arrays : mapping of str to ndarray
        Contract variables of one chunk: leading dims (time, contact; or time,
        particle) first, the vector and tensor dims (``i``, ``j``) last; leading shapes
        broadcastable to ``active``'s.
    active : bool ndarray, True or None
        Where contacts exist (NaN is counted there); True: everywhere (particle
        variables); None: NaN is not counted.
    planar : bool
        A 2D scene (spins are scalars).
    normalize : bool
        The normals are to be renormalized: they need be finite and non-zero only.
    effective_radii : bool
        Check ``overlap < radius_p + radius_q`` where the three are given.

    Returns
    -------
    problems : list of str
        One message per broken rule, naming the variable and counting the entries.
    nan : dict of str to int
        Per variable, the active leading entries (e.g. (time, contact)) holding NaN: a
        vector with one NaN component is one entry.
    """
    problems: list[str] = []
    nan: dict[str, int] = {}
    with np.errstate(invalid="ignore", over="ignore"):
        for name, a in arrays.items():
            a = np.asarray(a)
            n_core = sum(d in ("i", "j") for d in (VARIABLES[name].dims_for(planar) or ()))
            core = tuple(range(a.ndim - n_core, a.ndim))
            total = a.sum(axis=core) if core else a  # NaN where a component is NaN, inf where one is inf
            is_nan = np.isnan(total)
            if name in ("radius_p", "radius_q", "radius"):
                bad = ~is_nan & ~(total > 0)
                if bad.any():
                    problems.append(f"variable {name!r}: {int(bad.sum())} radii are not positive "
                                    "(use inf for a flat wall)")
            else:
                infinite = np.isinf(total)
                if is_nan.any() and core:  # inf and -inf in one vector sum to NaN
                    infinite[is_nan] = np.isinf(a[is_nan]).any(axis=tuple(range(1, a.ndim - total.ndim + 1)))
                    is_nan &= ~infinite
                if infinite.any():
                    problems.append(f"variable {name!r}: {int(infinite.sum())} of {infinite.size} entries "
                                    "hold inf (only finite values are valid, NaN where a contact is not active)")
                elif name == "normal":
                    problems += _normal_rules(a, normalize)
            if active is not None:
                count = int((is_nan if active is True else is_nan & np.asarray(active, bool)).sum())
                if count:
                    nan[name] = count
        if effective_radii and {"overlap", "radius_p", "radius_q"} <= set(arrays):
            reach = np.asarray(arrays["radius_p"]) + np.asarray(arrays["radius_q"])
            overlap = np.asarray(arrays["overlap"])
            bad = overlap >= reach  # False where NaN, and for a wall (reach inf)
            if bad.any():
                worst = float(np.max(np.where(bad, overlap / reach, -np.inf)))
                problems.append(f"variable 'overlap': {int(bad.sum())} contacts overlap by radius_p + radius_q "
                                f"or more (largest overlap / (radius_p + radius_q) = {worst:.3g}); touching "
                                "spheres overlap by less")
    return problems, nan


def _normal_rules(normal: np.ndarray, normalize: bool) -> list[str]:
    if normalize:
        zero = np.einsum("...i,...i->...", normal, normal) == 0
        return [f"variable 'normal': {int(zero.sum())} vectors are zero (normalize=True cannot "
                "renormalize them)"] if zero.any() else []
    msg = normal_problem(normal)
    return [msg] if msg else []


def warn_nan(nan: Mapping[str, int], stacklevel: int = 2) -> int:
    """Warn (``FabricWarning``) with the entries holding NaN, per variable; returns their sum."""
    total = sum(nan.values())
    if total:
        detail = ", ".join(f"{k}: {v}" for k, v in nan.items())
        warnings.warn(f"NaN in active contacts (they propagate into the motions): {detail}",
                      FabricWarning, stacklevel=stacklevel + 1)
    return total


def count_nan_in_active(ds: xr.Dataset, names: Iterable[str] | None = None) -> int:
    """Warn (``FabricWarning``) with the entries of active contacts (and of particle
    variables) holding NaN, per variable; returns the total.

    NaN in an active contact propagates into its motions; it is not an error, but it
    is counted so that it is never silent. A vector with one NaN component is one entry.
    """
    if "active" not in ds:
        return 0
    planar = ds.sizes.get("i") == 2
    contact, active, particle = _dataset_arrays(ds, list(names or ds.data_vars))
    _, nan = check_values(contact, active=active, planar=planar, effective_radii=False)
    _, nan_particles = check_values(particle, active=True, planar=planar, effective_radii=False)
    return warn_nan({**nan, **nan_particles}, stacklevel=3)
