"""Checking data against the data contract: ``fabric.validate`` and the kernels' own check.

Two passes, one rule book. :func:`validate` checks the structure of a dataset (names,
dims, dtypes, the ``p < q`` order of its pairs) without touching data values, and on
request their values; :func:`check_values` checks the values of one chunk of numpy
arrays (vectors last), and is what ``fabric.decompose`` runs on every chunk (before the
numpy engine and the 2D kernels compute; after the 3D fused kernel, which screens the same
rules in its own pass, only where that flags a contact), so that the numba and numpy
engines see the same contract and raise the same error, on numpy and dask input alike (on
dask input, inside the chunk's task: nothing computes early).

The value rules:

- normals of unit length within :data:`NORMAL_TOLERANCE` (with ``normalize=True``:
  non-zero), vectors by the dim ``i`` whatever its place;
- radii positive (``inf`` for a flat wall) or NaN;
- ``overlap < radius_p + radius_q`` (a larger overlap is no pair of touching spheres);
- no ``inf`` in any other variable;
- NaN in an active contact is not an error: it propagates into that contact's motions,
  and is counted (a :class:`FabricWarning` with the exact number of entries per variable).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping

import numpy as np
from numpy.typing import DTypeLike
import xarray as xr

from .errors import ContractError, FabricWarning, MissingVariable
from .schema import COMPONENTS_2D, COMPONENTS_3D, MOTIONS, VARIABLES


#: The floating dtypes the kernels compute in; any other is refused up front.
SUPPORTED_DTYPES = (np.dtype("float32"), np.dtype("float64"))

#: Largest accepted | |n| - 1 | per dtype; beyond it use ``normalize=True``.
NORMAL_TOLERANCE = {np.dtype("float64"): 1e-6, np.dtype("float32"): 1e-4}

#: Why an orientation variable is refused in the other kind of scene.
_ORIENTATION_HINT = {"orientation": " (2D scenes give a scalar 'angle' [rad] per particle)",
                     "angle": " (it is the 2D orientation; 3D scenes give 'orientation' quaternions)"}

#: Largest accepted | |q| - 1 | of an ``orientation`` quaternion: 7 significant digits round
#: each component by 5e-7 of it at most, so | |q| - 1 | <= 5e-7 (|w| + |x| + |y| + |z|) <= 1e-6
#: (a source written with 7 digits or more; float32's rounding, a few 1.2e-7, stays below).
QUATERNION_TOLERANCE = 1e-6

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


def is_lazy(obj: object) -> bool:
    """True if any variable of a Dataset (or the DataArray) is dask-backed."""
    arrays = obj.data_vars.values() if isinstance(obj, xr.Dataset) else [obj]
    return any(getattr(a, "chunks", None) is not None for a in arrays)


def dtype_problem(dtype: DTypeLike, name: str) -> str | None:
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
        (``normal``, arms, velocities, spins, and ``semi_axes``/``orientation`` where
        ``semi_axes`` is present, else ``radius_p``/``radius_q`` or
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
        found), an unsupported dtype, pairs not ordered ``p < q``, or bad values. Where
        a variable is missing, a :class:`~fabric.errors.MissingVariable` (a
        ``ContractError`` and a ``KeyError``; ``names``: the missing ones), its message
        still listing every problem.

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
        if "semi_axes" in ds.data_vars:
            variables += ["semi_axes", "orientation"]
        elif not {"radius_p", "radius_q"} <= set(ds.data_vars):
            variables += ["curvature_p", "curvature_q"]
    missing = [name for name in variables if name not in ds.data_vars]
    for name in missing:
        spec = VARIABLES[name]
        problems.append(f"missing variable {name!r} (dims {spec.dims_for(planar)}, {spec.long_name})")

    for name in ds.data_vars:
        if name not in VARIABLES:
            continue
        expected = VARIABLES[name].dims_for(planar)
        found = ds[name].dims
        if expected is None:
            problems.append(f"variable {name!r} does not exist in a {'2D' if planar else '3D'} scene"
                            + _ORIENTATION_HINT.get(name, ""))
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
        message = "dataset does not follow the data contract:\n  - " + "\n  - ".join(problems)
        # every problem in one message; the class says what a caller can act on first
        raise MissingVariable(message, missing) if missing else ContractError(message)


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
    warn_nan(nan, stacklevel=4, particles=nan_particles)
    unit = orientation_problem(ds["orientation"]) if "orientation" in particle else None
    return problems + more + ([unit] if unit else []) + shape_problems(ds)


#: The smallest value of each particle-shape variable (semi-axes above it, blockiness at
#: least it), and what it means.
SHAPE_BOUNDS = {"semi_axes": (0.0, "positive semi-axes [m]"),
                "blockiness": (2.0, "blockiness n1, n2 >= 2 (LIGGGHTS' convex, smooth superquadrics)")}


def shape_out_of_bounds(name: str, values: np.ndarray) -> np.ndarray:
    """Where ``values`` of the shape variable ``name`` break :data:`SHAPE_BOUNDS`: below
    its bound (semi-axes: at it too) or inf; NaN is not flagged."""
    low = SHAPE_BOUNDS[name][0]
    with np.errstate(invalid="ignore"):
        return (values <= low if low == 0 else values < low) | np.isinf(values)


def _particle_at(a: xr.DataArray, index: tuple) -> str:
    """``"time t, particle p"`` of the entry of particle variable ``a`` at ``index`` (its
    coordinate values where labelled, else positions)."""
    return ", ".join(f"{d} {a[d].values[k].item()!r}" if d in a.coords else f"{d} index {k}"
                     for d, k in zip(a.dims, index) if d in ("time", "particle"))


def shape_problems(ds: xr.Dataset) -> list[str]:
    """Messages for particle shapes that are no convex smooth bodies (``fabric.kinematics.shapes``).

    Parameters
    ----------
    ds : xarray.Dataset
        With ``semi_axes`` and/or ``blockiness`` (:data:`fabric.schema.PARTICLES_OPTIONAL`);
        NaN (a particle absent from a snapshot) is not checked. Computes them if lazy.

    Returns
    -------
    list of str
        One per variable with a semi-axis <= 0 or a blockiness < 2 (inf counts too), naming how
        many entries and the worst one's particle and time.
    """
    out = []
    for name, (_, what) in SHAPE_BOUNDS.items():
        if name not in ds:
            continue
        a = ds[name]
        values = np.asarray(a.values, dtype=np.float64)
        bad = shape_out_of_bounds(name, values)
        if not bad.any():
            continue
        worst = np.unravel_index(int(np.argmax(bad)), bad.shape)
        out.append(f"variable {name!r}: {int(bad.sum())} of {bad.size} entries are not {what} (first: "
                   f"{values[worst]!r} at {_particle_at(a, worst)})")
    return out


def orientation_problem(orientation: xr.DataArray) -> str | None:
    """A message if some finite quaternion of ``orientation`` is not of unit length.

    Parameters
    ----------
    orientation : xarray.DataArray
        ``(time, particle, quaternion)`` (:data:`fabric.schema.PARTICLES_OPTIONAL`); NaN rows
        (a particle absent from a snapshot) are not checked.

    Returns
    -------
    str or None
        Naming the variable, how many quaternions are off by more than
        :data:`QUATERNION_TOLERANCE`, and the worst one's particle and time.
    """
    q = orientation.transpose(..., "quaternion")
    values = np.asarray(q.values)
    off = np.abs(np.sqrt(np.sum(values.astype(np.float64) ** 2, axis=-1)) - 1.0)
    bad = off > QUATERNION_TOLERANCE  # (NaN compares False)
    if not bad.any():
        return None
    worst = np.unravel_index(int(np.argmax(np.where(bad, off, -1.0))), off.shape)
    return (f"variable 'orientation': {int(bad.sum())} of {bad.size} quaternions are not unit length (worst: "
            f"| |q| - 1 | = {off[worst]:.3g} at {_particle_at(q, worst)}; tolerance {QUATERNION_TOLERANCE:g}); "
            "normalise them (q / |q|), or "
            "write them with 7 significant digits or more")


def check_values(
    arrays: Mapping[str, np.ndarray],
    *,
    active: np.ndarray | bool | None = None,
    planar: bool = False,
    normalize: bool = False,
    effective_radii: bool = True,
    threads: int = 1,
) -> tuple[list[str], dict[str, int]]:
    """The value rules of the contract (module docstring) on one chunk of numpy arrays.

    One compiled pass over every entry (:func:`fabric.value_counts.count`): a numpy
    expression a rule makes several passes and temporaries, which cost 2.5 times the fused
    kernel itself (``benchmarks/results/checks.md``).

    Parameters
    ----------
    arrays : mapping of str to ndarray
        Contract variables of one chunk: leading dims (time, contact; or time,
        particle) first, the vector and tensor dims (``i``, ``j``) last; leading shapes
        broadcastable to one another and to ``active``'s.
    active : bool ndarray, True or None
        Where contacts exist (NaN is counted there); True: everywhere (particle
        variables); None: NaN is not counted.
    planar : bool
        A 2D scene (spins are scalars).
    normalize : bool
        The normals are to be renormalized: they need be finite and non-zero only.
    effective_radii : bool
        Check ``overlap < radius_p + radius_q`` where the three are given.
    threads : int
        Threads sharing the pass (from 10^5 entries a thread on).

    Returns
    -------
    problems : list of str
        One message per broken rule, naming the variable and counting the entries.
    nan : dict of str to int
        Per variable, the active leading entries (e.g. (time, contact)) holding NaN: a
        vector with one NaN component is one entry.
    """
    names = [n for n in arrays if n in VARIABLES]
    if not names:
        return [], {}
    cores = {n: len(VARIABLES[n].core_dims(planar) or ()) for n in names}
    values = {n: np.asarray(arrays[n]) for n in names}
    dtype = np.result_type(*(v.dtype for v in values.values()))
    dtype = dtype if dtype in SUPPORTED_DTYPES else np.dtype(np.float64)
    leads = [v.shape[: v.ndim - cores[n]] for n, v in values.items()]
    if active is not None and active is not True:
        leads.append(np.shape(active))
    lead = np.broadcast_shapes(*leads)
    size = int(np.prod(lead))

    def flat(v, core):
        v = np.broadcast_to(v.astype(dtype, copy=False), lead + v.shape[v.ndim - core:])
        return _read_only(np.ascontiguousarray(v).reshape(size, -1))  # a view where v is whole and contiguous

    flats = tuple(flat(values[n], cores[n]) for n in names)
    kinds = np.array([_KINDS.get(n, _PLAIN) for n in names], np.int64)
    if normalize:
        kinds[kinds == _NORMAL] = _NORMAL_ANY_LENGTH
    mask = _read_only(np.ones(size, bool) if active is True or active is None else
                      np.ascontiguousarray(np.broadcast_to(np.asarray(active, bool), lead)).reshape(size))
    if effective_radii and {"overlap", "radius_p", "radius_q"} <= set(names):
        radii = [flats[names.index(n)][:, 0] for n in ("radius_p", "radius_q")]
    else:
        kinds[kinds == _OVERLAP] = _PLAIN
        radii = [_read_only(np.zeros(1, dtype))] * 2
    tolerance = NORMAL_TOLERANCE.get(dtype, 1e-6)
    counts, worst = _count_parts(flats, kinds, mask, tolerance, radii, threads if size >= _MIN_PART * threads else 1)
    problems = []
    for k, name in enumerate(names):
        n_nan, n_inf, n_bad, n_zero = (int(c) for c in counts[k])
        if n_inf:
            problems.append(f"variable {name!r}: {n_inf} of {size} entries hold inf (only finite values are valid, "
                            "NaN where a contact is not active)")
        elif kinds[k] == _NORMAL and n_bad:
            problems.append(f"variable {name!r}: {n_bad} of {size} vectors are not unit length (largest | |n| - 1 | "
                            f"= {worst[k]:.3g}, tolerance {tolerance:g}); pass normalize=True to renormalize")
        elif n_zero:
            problems.append(f"variable {name!r}: {n_zero} vectors are zero (normalize=True cannot renormalize them)")
        if kinds[k] == _RADIUS and n_bad:
            problems.append(f"variable {name!r}: {n_bad} radii are not positive (use inf for a flat wall)")
        if kinds[k] == _OVERLAP and n_bad:
            problems.append(f"variable 'overlap': {n_bad} contacts overlap by radius_p + radius_q or more (largest "
                            f"overlap / (radius_p + radius_q) = {worst[k]:.3g}); touching spheres overlap by less")
    nan = {name: int(counts[k, 0]) for k, name in enumerate(names) if counts[k, 0]} if active is not None else {}
    return problems, nan


#: Entries below which a thread of its own does not pay.
_MIN_PART = 100_000


def _count_parts(flats, kinds, mask, tolerance, radii, threads: int):
    """:func:`fabric.value_counts.count` over ``threads`` parts of the entries at once (it
    releases the GIL), :data:`_SLOTS` variables a call; counts summed, worst values the largest."""
    from .value_counts import count  # (numba: imported on first use, not with fabric)

    size = mask.shape[0]
    cuts = np.linspace(0, size, threads + 1).astype(np.int64)
    dtype = flats[0].dtype
    empty = _read_only(np.zeros((0, 1), dtype))
    wide = len(radii[0]) == size  # (dummies of length 1 where no overlap is checked)

    def part(k):
        lo, hi = cuts[k], cuts[k + 1]
        counts, worst = np.zeros((len(flats), 4), np.int64), np.zeros(len(flats))
        for b in range(0, len(flats), _SLOTS):
            batch = [f[lo:hi] for f in flats[b:b + _SLOTS]]
            n = len(batch)
            batch_kinds = np.full(_SLOTS, _PLAIN, np.int64)
            batch_kinds[:n] = kinds[b:b + n]
            c, w = np.zeros((_SLOTS, 4), np.int64), np.zeros(_SLOTS)
            arguments = (tuple(batch + [empty] * (_SLOTS - n)), batch_kinds, mask[lo:hi], tolerance,
                         *(_read_only(r[lo:hi]) if wide else r for r in radii), c, w)
            count(*arguments)
            counts[b:b + n], worst[b:b + n] = c[:n], w[:n]
        return counts, worst

    if threads == 1:
        return part(0)
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(threads) as pool:
        parts = list(pool.map(part, range(threads)))
    return sum(c for c, _ in parts), np.max([w for _, w in parts], axis=0)


#: Variables a call of the compiled pass takes: a fixed number, so that one compiled version
#: (per dtype) serves every set of variables.
_SLOTS = 12


def _read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view: every array of a call then has one numba type (one compiled version)."""
    a = a.view()
    a.flags.writeable = False
    return a


def warm() -> None:
    """Compile (or load from numba's disk cache) the value pass for float32 and float64."""
    for dtype in SUPPORTED_DTYPES:
        check_values({"normal": np.array([[1.0, 0.0, 0.0]], dtype)}, active=np.ones(1, bool))


_PLAIN, _NORMAL, _NORMAL_ANY_LENGTH, _RADIUS, _OVERLAP = range(5)
_KINDS = {"normal": _NORMAL, "radius_p": _RADIUS, "radius_q": _RADIUS, "radius": _RADIUS, "overlap": _OVERLAP}


def warn_nan(nan: Mapping[str, int], stacklevel: int = 2, particles: Mapping[str, int] | None = None) -> int:
    """Warn (``FabricWarning``) with the entries holding NaN, per variable: of active
    contacts (``nan``) and of particle variables (``particles``); returns their sum."""
    parts = []
    if nan:
        parts.append("NaN in active contacts (they propagate into the motions): "
                     + ", ".join(f"{k}: {v}" for k, v in nan.items()))
    if particles:
        parts.append("NaN in particle variables (time, particle entries): "
                     + ", ".join(f"{k}: {v}" for k, v in particles.items()))
    if parts:
        warnings.warn("; ".join(parts), FabricWarning, stacklevel=stacklevel + 1)
    return sum(nan.values()) + sum((particles or {}).values())
