"""``fabric.decompose``: the Kuhn & Bagi (2005) contact motions over labelled, chunked data.

Two layers, as flox's ``xarray_reduce`` over ``groupby_reduce``: :func:`decompose_arrays`
computes the motions of plain numpy or dask arrays (one kernel call per chunk, mapped
with :func:`fabric.blockwise.map_blocks_multi`, so dask input stays lazy and keeps its
chunking over ``time`` and ``contact``); :func:`decompose` is its labelled shell. What
each motion reads, its core dims, units and equation are declared once, in
``fabric.schema.MOTIONS``.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import DTypeLike
import xarray as xr

from . import kinematics as kin
from .checks import (NORMAL_TOLERANCE, ContractError, check_values, dtype_problem, is_lazy, is_planar, shape_problems,
                     validate, warn_nan)
from .kinematics.radii import contact_radii
from ._deprecation import outside_stacklevel, renamed_arguments
from .schema import GEOMETRIES, KINEMATIC, MOTIONS, OVERLAP, core_dims, inputs_of, motion_list
from .shapes import contact_curvatures, shape_variables

if TYPE_CHECKING:  # (dask.array is imported by dask input, not with fabric)
    import dask.array

ALL_MOTIONS = tuple(MOTIONS)


def _geometry(ds: xr.Dataset, geometry: str) -> str:
    present = {g for g, names in GEOMETRIES.items() if set(names) <= set(ds.data_vars)}
    if "semi_axes" in ds.data_vars:
        present.add("shapes")  # (shaped particles: their orientation is then required, and named if missing)
    if geometry == "auto":
        for g in GEOMETRIES:  # (shapes, then spheres, then curvature tensors)
            if g in present:
                return g
        raise ContractError(
            "rolling_3 needs the surface curvature: variables 'radius_p' and 'radius_q' "
            "(spheres, disks; inf for a wall), 'curvature_p' and 'curvature_q' (dims "
            "(time, contact, i, j)) or the particle shapes 'semi_axes' and 'orientation'; "
            "none is in the dataset"
        )
    if geometry not in GEOMETRIES:
        raise ValueError(f"geometry must be 'auto', 'shapes', 'spheres' or 'curvature', not {geometry!r}")
    return geometry


def variables_read(
    ds: xr.Dataset,
    motions: Iterable[str] | str | None = None,
    *,
    geometry: str = "auto",
    effective_radii: bool | None = None,
) -> list[str]:
    """The variables of ``ds`` that :func:`decompose` reads for ``motions``, in the order of ``ds``.

    The inputs the motions declare (``fabric.schema.MOTIONS``), the surface curvature
    where a motion reads it, ``overlap`` for effective radii and ``active`` where present.
    Missing inputs are not listed (``decompose`` names them in its error).
    """
    names = _reads(ds, motion_list(motions, is_planar(ds)), geometry, effective_radii)[0]
    return [n for n in ds.data_vars if n in names]


def _reads(ds, motions, geometry, effective_radii) -> tuple[list[str], str | None, bool]:
    """(names read, geometry or None, whether effective radii are used)."""
    geom = _geometry(ds, geometry) if any(MOTIONS[m].curvature for m in motions) else None
    names = list(inputs_of(motions, geom))
    if geom == "shapes":
        names += shape_variables(ds)
    if geom == "spheres":
        if effective_radii is None:
            effective_radii = OVERLAP in ds
        if effective_radii:
            if OVERLAP not in ds:
                raise ContractError("effective_radii=True needs the variable 'overlap' (time, contact)")
            names.append(OVERLAP)
    if "active" in ds:
        names.append("active")
    return names, geom, bool(geom == "spheres" and effective_radii)


@renamed_arguments(engine="backend")
def decompose(
    ds: xr.Dataset,
    motions: Iterable[str] | str | None = None,
    *,
    backend: str = "auto",
    geometry: str = "auto",
    normalize: bool = False,
    effective_radii: bool | None = None,
    dtype: DTypeLike | None = None,
    diagnostics: bool = False,
) -> xr.Dataset:
    """Decompose each contact's relative motion (Kuhn & Bagi 2005).

    Parameters
    ----------
    ds : xarray.Dataset
        Contact data per the contract (``fabric.schema``): ``normal``, ``arm_p``,
        ``arm_q``, ``velocity_p``, ``velocity_q``, ``spin_p``, ``spin_q`` and, for
        ``rolling_3``, ``radius_p``/``radius_q`` or ``curvature_p``/``curvature_q``.
        numpy- or dask-backed; 3D (``i = x, y, z``) or 2D (``i = x, y``, scalar spins).
    motions : list of str, optional
        Which motions to compute (default all; a comma-separated string is accepted):
        ``rigid_velocity``, ``rigid_spin`` (eq. 24), ``deformation`` (eq. 29-31),
        ``normal_deformation``, ``sliding`` (eq. 45), ``rolling_1`` (eq. 33),
        ``twisting`` (eq. 34, 3D), ``rolling_2`` (eq. 43), ``rolling_3`` (eq. 44). Only
        these, and the inputs they declare in ``fabric.schema.MOTIONS``
        (:func:`variables_read`), are computed and read.
    backend : {"auto", "numba", "numpy"}
        The compute backend (``engine=`` until this release: deprecated, it warns).
        ``numba``: one fused compiled pass per chunk (spheres and disks).
        ``numpy``: the reference kernels. ``auto``: numba unless the geometry is a
        general curvature tensor.
    geometry : {"auto", "shapes", "spheres", "curvature"}
        Surface curvature for Type 3 rolling: from the particles' shapes (ellipsoids,
        superquadrics: ``semi_axes``, ``orientation``, ``blockiness``, evaluated at the
        contact point, :func:`fabric.shapes.contact_curvatures`), from the radii
        (spheres, disks), or from curvature tensors. ``auto`` takes the shapes when
        present, else the radii when present.
    normalize : bool
        Renormalize the contact normals before use (default: a clear error if any
        normal is not of unit length). The dataset's own ``normal`` is not changed.
    effective_radii : bool, optional
        For spheres with an ``overlap`` variable, use for the curvature the radii of
        the two spheres that touch at the point dividing the centre distance in the
        ratio R^p : R^q, ``R (R^p + R^q - overlap) / (R^p + R^q)``
        (:func:`fabric.kinematics.radii.contact_radii`): with arms to that point, Type 3
        rolling is then exact contact kinematics (see the README). Default: True when
        ``overlap`` is present.
    dtype : dtype, optional
        Computation and output dtype. Default: the common type of the inputs (float32
        input stays float32; any float64 input makes the result float64).
    diagnostics : bool
        Also add per-contact relative condition numbers of the requested motions
        (``fabric.kinematics.conditioning``): ``condition_deformation``,
        ``condition_rolling_1``, ``condition_rolling_2``, ``condition_rolling_3``. Times
        the data's relative precision (1e-16 in float64, 6e-8 in float32, 1e-9 for a
        ``%.9g`` dump) they give the relative error to expect, so that unreliable
        contacts can be masked: ``out.sliding.where(out.condition_deformation * 1e-9 < 1e-3)``.

    Returns
    -------
    xarray.Dataset
        ``ds`` with the motions added as variables (units, long_name and the paper's
        equation in ``reference``). Lazy if ``ds`` is dask-backed.

    Notes
    -----
    The rigid motion depends on the unit of length (``G = l.l + 4`` in eq. 24 adds a
    squared length to a pure number); the objective motions do not.

    A labelled shell over :func:`decompose_arrays`, which does the work on numpy or
    dask arrays (as ``flox.xarray.xarray_reduce`` over ``flox.core.groupby_reduce``):
    this function picks the variables, checks the structure, and lays each input out
    as (loop dims, core dims) and the outputs back as labelled variables.

    Checks. The dataset's structure (names, dims, float32/float64 dtypes, pairs p < q) is
    checked at once. Values are checked chunk by chunk (``fabric.checks.check_values``, the
    rules ``fabric.validate`` applies; the 3D fused kernel screens them in its own pass and
    the exact check runs where it flags a contact: ``fabric.kinematics.fused``): non-finite or
    non-unit normals, radii that are not positive, overlaps of ``radius_p + radius_q`` or
    more and inf raise ``ContractError`` (for dask input, when that chunk is computed);
    NaN in active contacts is counted in a ``FabricWarning`` (one per chunk on dask input).

    Dtypes. float32 input stays float32, computed and stored in float32 (relative errors
    about 1e-6: benchmarks/results/speed_accuracy.md) for half the memory traffic;
    mixing float32 and float64 promotes to float64, as numpy does, since promoting loses
    nothing; ``dtype=`` overrides. Integer input is an error, not promoted: it is almost always a mistake.

    Examples
    --------
    >>> out = fabric.decompose(ds, motions=["sliding", "rolling_3"])   # doctest: +SKIP
    >>> out = ds.fabric.decompose()                                    # doctest: +SKIP
    """
    planar = is_planar(ds)
    motions = motion_list(motions, planar)
    needed, geom, effective = _reads(ds, motions, geometry, effective_radii)
    validate(ds, needed, values=False)  # structure now; values chunk by chunk (decompose_arrays)
    given, from_shapes = ds, geom == "shapes"
    if from_shapes:
        if not is_lazy(ds[shape_variables(ds)]):  # (dask: the kernel refuses them when computed)
            problems = shape_problems(ds)
            if problems:
                raise _contract_error(problems)
        # the curvature tensors at the contact points, then the general curvature path
        ds = ds.assign(contact_curvatures(ds))
        needed = [n for n in needed if n not in shape_variables(ds)] + list(GEOMETRIES["curvature"])
        geom = "curvature"
    loop_dims = list(dict.fromkeys(d for n in needed for d in ds[n].dims if d not in core_dims(n, planar)))
    arrays = {n: _laid_out(ds[n].variable, loop_dims, core_dims(n, planar)) for n in needed}
    active = arrays.pop("active", None)
    results = decompose_arrays(arrays, motions, planar=planar, backend=backend, geometry=geom,
                               normalize=normalize, dtype=dtype, active=active)
    new = {}
    for name, result in results.items():
        attrs = MOTIONS[name].attrs()
        if name.startswith("rigid"):
            attrs["note"] = "depends on the unit of length (G = l.l + 4, eq. 24)"
        if name == "rolling_3" and geom == "spheres":
            attrs["curvature"] = ("effective radii R (R^p + R^q - overlap) / (R^p + R^q) from 'overlap'"
                                  if effective else "radii radius_p, radius_q as given")
        if name == "rolling_3" and from_shapes:
            attrs["curvature"] = ("from the particle shapes (semi_axes, orientation, blockiness) at the contact "
                                  "point: the shape scaled about its centre through the point")
        # A bare Variable: the dataset's own coordinates (and their attrs) stay as they are.
        new[name] = xr.Variable([*loop_dims, *core_dims(name, planar)], result, attrs)
    if diagnostics:
        new.update(_diagnostics(ds, motions, geom, next(iter(results.values())).dtype))
    return given.assign(new)


def _laid_out(variable: xr.Variable, loop_dims, core) -> np.ndarray:
    """The data of ``variable`` as (loop dims, core dims), size 1 where a loop dim is missing."""
    missing = [d for d in loop_dims if d not in variable.dims]
    if missing:
        variable = variable.set_dims([*missing, *variable.dims])
    return variable.transpose(*loop_dims, *core).data


@renamed_arguments(engine="backend")
def decompose_arrays(
    inputs: Mapping[str, np.ndarray],
    motions: Iterable[str],
    *,
    planar: bool,
    backend: str = "auto",
    geometry: str | None = None,
    normalize: bool = False,
    dtype: DTypeLike | None = None,
    active: np.ndarray | dask.array.Array | None = None,
    stacklevel: int | None = None,
) -> dict[str, np.ndarray]:
    """The motions of contacts held in plain numpy or dask arrays: the array core of :func:`decompose`.

    Parameters
    ----------
    inputs : mapping of str to (..., *core) numpy or dask array
        Contract inputs (``fabric.schema``): loop dims first (broadcastable: size 1 for
        a missing one), then the core dims (``fabric.schema.core_dims``: ``(d,)`` for a
        vector, ``()`` for a scalar or a 2D spin, ``(d, d)`` for a curvature tensor),
        each a single chunk on dask. With ``overlap``, the radii are replaced by the
        effective contact radii (:func:`fabric.kinematics.radii.contact_radii`).
    motions : iterable of str
        Names of ``fabric.schema.MOTIONS``; their declared inputs must be given.
    planar : bool
        A 2D scene (``d = 2``, scalar spins).
    backend : {"auto", "numba", "numpy"}
        As for :func:`decompose`.
    geometry : {"spheres", "curvature"}, optional
        The surface curvature given for ``rolling_3``.
    normalize : bool
        Renormalize the normals.
    dtype : dtype, optional
        Of the computation and the outputs (default: the inputs' common type).
    active : (...) bool array, optional
        Where contacts exist: NaN there is counted in a ``FabricWarning``.
    stacklevel : int, optional
        Of that warning, on numpy input (on dask input it is raised in each chunk's task); default:
        the first caller outside the package.

    Returns
    -------
    dict of str to (..., *core) array
        Each requested motion, numpy or (lazy) dask like the inputs, loop dims the
        broadcast of the inputs'.

    Raises
    ------
    ContractError
        For values the contract refuses (``fabric.checks.check_values``): on dask input
        when the chunk is computed.
    """
    motions = tuple(motions)
    if backend == "auto":
        backend = "numpy" if geometry == "curvature" else "numba"
    if backend not in ("numba", "numpy"):
        raise ValueError(f"backend must be 'auto', 'numba' or 'numpy', not {backend!r}")
    if backend == "numba" and geometry == "curvature":
        raise ValueError("the numba backend handles spheres and disks; use backend='numpy' for curvature tensors")
    dtype = np.dtype(np.result_type(*(a.dtype for a in inputs.values())) if dtype is None else dtype)
    if dtype_problem(dtype, "dtype="):
        raise ContractError(dtype_problem(dtype, "dtype="))
    names = list(inputs)
    values = [inputs[n] for n in names] + ([] if active is None else [active])
    cores = [len(core_dims(n, planar)) for n in names] + ([] if active is None else [0])
    out_cores = [core_dims(m, planar) for m in motions]
    lazy = any(_is_dask_array(v) for v in values)
    options = dict(motions=motions, planar=planar, backend=backend, geometry=geometry, normalize=normalize,
                   dtype=dtype, lazy=lazy)

    def chunk(*blocks):
        arrays = dict(zip(names, blocks))
        return _motions_of_chunk(arrays, blocks[-1] if active is not None else None, **options)

    if lazy:
        from .blockwise import map_blocks_multi  # (dask.array: imported by dask input, not with fabric)

        d = 2 if planar else 3
        return dict(zip(motions, map_blocks_multi(lambda *b: chunk(*b)[0], values, cores,
                                                  [(d,) * len(c) for c in out_cores], dtype)))
    results, nan = chunk(*values)
    warn_nan(nan, stacklevel=outside_stacklevel() if stacklevel is None else stacklevel)
    return dict(zip(motions, results))


def _is_dask_array(value) -> bool:
    """Whether ``value`` is a dask array (none is before dask.array is imported)."""
    module = sys.modules.get("dask.array")
    return module is not None and isinstance(value, module.Array)


def _motions_of_chunk(inputs: dict, active, *, motions, planar, backend, geometry, normalize, dtype, lazy):
    """One chunk of numpy arrays: the checks and the backend. Returns (outputs, NaN counts).

    The contract's values are checked alike for both backends (``fabric.checks``), in the
    chunk itself: on dask input nothing computes before the motions do. The numpy backend
    (and the 2D fused loop) runs the exact pass first; the 3D fused loop screens the rules
    in its own pass over the inputs (``fabric.kinematics.fused``, "Checks"), and the exact
    pass (which words the error and counts NaN per variable) runs only on a chunk where a
    contact is flagged: one pass over memory, not two.
    """
    inputs = {name: np.asarray(v, dtype=dtype) for name, v in inputs.items()}
    active = None if active is None else np.asarray(active)
    from numba import config  # (imported on the first call, not with fabric)

    threads = 1 if lazy else config.NUMBA_NUM_THREADS  # (dask tasks are parallel already)
    check = dict(planar=planar, normalize=normalize, threads=threads)
    if backend == "numba":
        from .kinematics.fused import SCREENED, decompose_spheres
    screened = backend == "numba" and (2 if planar else 3) in SCREENED
    nan = {} if screened else _checked(inputs, active, **check)
    computed = dict(inputs)
    if OVERLAP in inputs:
        # The overlap rule reads the radii as given, the kernel the effective ones: those
        # three first (their exact pass: three scalars), all of them where one breaks a rule.
        if screened and check_values({n: inputs[n] for n in (*GEOMETRIES["spheres"], OVERLAP)},
                                     planar=planar, threads=threads)[0]:
            _checked(inputs, active, **check)
        computed["radius_p"], computed["radius_q"] = contact_radii(inputs["radius_p"], inputs["radius_q"],
                                                                   computed.pop(OVERLAP))
    with np.errstate(all="ignore"):
        if backend == "numba":
            tolerance = _SCREEN_MARGIN * NORMAL_TOLERANCE[dtype] if screened and not normalize else np.inf
            result, flagged = decompose_spheres(computed, motions, normalize=normalize, parallel=not lazy,
                                                dtype=dtype, active=active if screened else None,
                                                tolerance=tolerance)
            if screened and any(flagged):
                nan = _checked(inputs, active, **check)
        else:
            result = _numpy_chunk(computed, motions, geometry, normalize)
    if nan and lazy:
        warn_nan(nan, stacklevel=0)
    return tuple(np.asarray(result[m], dtype=dtype) for m in motions), nan


#: The fused kernels screen normals at this fraction of the tolerance, so that every normal
#: the exact pass refuses is flagged whatever the two passes' last bits (multiply-adds fused
#: in one, not the other); a normal flagged but within tolerance costs one exact pass.
_SCREEN_MARGIN = 0.5


def _contract_error(problems: list[str]) -> ContractError:
    """The error naming every broken rule of ``problems``, one a line."""
    return ContractError("dataset does not follow the data contract:\n  - " + "\n  - ".join(problems))


def _checked(inputs: dict, active, *, planar, normalize, threads) -> dict[str, int]:
    """:func:`fabric.checks.check_values` of one chunk: raises ``ContractError`` naming
    every broken rule, else returns the NaN counts of the active contacts."""
    problems, nan = check_values(inputs, active=active, planar=planar, normalize=normalize,
                                 effective_radii=OVERLAP in inputs, threads=threads)
    if problems:
        raise _contract_error(problems)
    return nan


def _numpy_chunk(inputs: dict, motions: tuple[str, ...], geometry: str, normalize: bool) -> dict:
    """Reference path: the numpy kernels, computing only what ``motions`` need."""
    out: dict = {}
    wanted = set(motions)
    g = inputs.get
    if "normal" in inputs and normalize:
        n = inputs["normal"]
        inputs = {**inputs, "normal": n / kin.vectors.norm(n)[..., None]}
        g = inputs.get
    kinematic = [g(k) for k in KINEMATIC]
    if wanted & {"rigid_velocity", "rigid_spin"}:
        out["rigid_velocity"], out["rigid_spin"] = kin.rigid_motion(*kinematic)
    if wanted & {"deformation", "normal_deformation", "sliding", "rolling_3"}:
        out["deformation"] = kin.deformation(*kinematic)
        if wanted & {"normal_deformation", "sliding", "rolling_3"}:
            out["normal_deformation"], out["sliding"] = kin.split_deformation(out["deformation"], g("normal"))
    if wanted & {"rolling_1", "rolling_3"}:
        out["rolling_1"] = kin.rolling_1(g("spin_p"), g("spin_q"), g("normal"))
    if "twisting" in wanted:
        out["twisting"] = kin.twisting(g("spin_p"), g("spin_q"), g("normal"))
    if "rolling_2" in wanted:
        out["rolling_2"] = kin.rolling_2(*kinematic)
    if "rolling_3" in wanted:
        if geometry == "spheres":
            out["rolling_3"] = kin.rolling_3_spheres(
                out["rolling_1"], out["sliding"], g("normal"), g("radius_p"), g("radius_q")
            )
        else:
            out["rolling_3"] = kin.rolling_3(
                out["rolling_1"], out["sliding"], g("normal"), g("curvature_p"), g("curvature_q")
            )
    return out


_DIAGNOSTICS = {
    "condition_deformation": (
        {"deformation", "normal_deformation", "sliding", "rolling_3"}, KINEMATIC,
        "relative condition number of the deformation rate (cancellation of the two material velocities)"),
    "condition_rolling_1": (
        {"rolling_1", "twisting", "rolling_3"}, ("spin_p", "spin_q"),
        "relative condition number of the relative spin (Type 1 rolling, twisting)"),
    "condition_rolling_2": (
        {"rolling_2"}, KINEMATIC,
        "relative condition number of Type 2 rolling (grows as 1/sin^2 of the angle of l to an axis)"),
}


def _diagnostics(ds, motions, geom, dtype) -> dict:
    """Per-contact conditioning of the requested motions (numpy kernels, lazy on dask)."""
    from .kinematics import conditioning as cond

    planar = is_planar(ds)
    functions = {
        "condition_deformation": cond.deformation_condition,
        "condition_rolling_1": cond.relative_spin_condition,
        "condition_rolling_2": cond.rolling_2_condition,
    }
    out = {}

    def apply(func, names):
        arrays = [ds[n].astype(dtype) for n in names]
        with np.errstate(all="ignore"):
            return xr.apply_ufunc(func, *arrays, input_core_dims=[list(core_dims(n, planar)) for n in names],
                                  dask="parallelized", output_dtypes=[dtype])

    for name, (uses, names, long_name) in _DIAGNOSTICS.items():
        if uses & set(motions):
            result = apply(functions[name], names)
            out[name] = xr.Variable(result.dims, result.data, {"units": "1", "long_name": long_name})
    if "rolling_3" in motions:
        if geom == "spheres":
            result = apply(lambda n, rp, rq: cond.rolling_3_condition(n, radius_p=rp, radius_q=rq),
                           ["normal", *GEOMETRIES["spheres"]])
        else:
            result = apply(lambda n, kp, kq: cond.rolling_3_condition(n, kp, kq),
                           ["normal", *GEOMETRIES["curvature"]])
        out["condition_rolling_3"] = xr.Variable(result.dims, result.data, {
            "units": "1", "long_name": "condition number of K^p + K^q on the tangent plane (inf: Type 3 undefined)"})
    return out
