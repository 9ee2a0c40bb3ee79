"""``fabric.decompose``: the Kuhn & Bagi (2005) contact motions over labelled, chunked data.

A thin wrapper: it checks the dataset against the contract, picks the inputs the
requested motions need, and maps one kernel call per chunk with
``xarray.apply_ufunc(..., dask="parallelized")``, so dask input stays lazy and keeps
its chunking over ``time`` and ``contact``.
"""

from __future__ import annotations

from collections.abc import Iterable

import dask.array
import numba
import numpy as np
import xarray as xr

from . import kinematics as kin
from .checks import ContractError, check_values, dtype_problem, is_lazy, is_planar, validate, warn_nan
from .blockwise import map_blocks_multi
from .kinematics.fused import decompose_spheres
from .schema import MOTIONS

ALL_MOTIONS = tuple(MOTIONS)

_KINEMATIC = ("velocity_p", "spin_p", "arm_p", "velocity_q", "spin_q", "arm_q")
#: The inputs each motion needs (before geometry).
NEEDS = {
    "rigid_velocity": _KINEMATIC,
    "rigid_spin": _KINEMATIC,
    "deformation": _KINEMATIC,
    "normal_deformation": _KINEMATIC + ("normal",),
    "sliding": _KINEMATIC + ("normal",),
    "rolling_1": ("spin_p", "spin_q", "normal"),
    "twisting": ("spin_p", "spin_q", "normal"),
    "rolling_2": _KINEMATIC,
    "rolling_3": _KINEMATIC + ("normal",),
}
_VECTOR_INPUTS = {"normal", "arm_p", "arm_q", "velocity_p", "velocity_q", "spin_p", "spin_q"}


def _resolve_motions(motions, planar: bool) -> tuple[str, ...]:
    if motions is None:
        return tuple(m for m in ALL_MOTIONS if not (planar and m == "twisting"))
    if isinstance(motions, str):
        motions = [motions]
    motions = tuple(dict.fromkeys(motions))
    unknown = [m for m in motions if m not in MOTIONS]
    if unknown:
        raise ValueError(f"unknown motions {unknown}; choose from {list(ALL_MOTIONS)}")
    if planar and "twisting" in motions:
        raise ValueError("'twisting' does not exist in a 2D scene (the relative spin is tangential)")
    return motions


def _geometry(ds: xr.Dataset, geometry: str) -> str:
    has_radius = {"radius_p", "radius_q"} <= set(ds.data_vars)
    has_curvature = {"curvature_p", "curvature_q"} <= set(ds.data_vars)
    if geometry == "auto":
        if has_radius:
            return "spheres"
        if has_curvature:
            return "curvature"
        raise ContractError(
            "rolling_3 needs the surface curvature: variables 'radius_p' and 'radius_q' "
            "(spheres, disks; inf for a wall) or 'curvature_p' and 'curvature_q' (dims "
            "(time, contact, i, j)); neither pair is in the dataset"
        )
    if geometry not in ("spheres", "curvature"):
        raise ValueError(f"geometry must be 'auto', 'spheres' or 'curvature', not {geometry!r}")
    return geometry


def _numpy_chunk(inputs: dict, motions: tuple[str, ...], geometry: str, normalize: bool) -> dict:
    """Reference path: the numpy kernels, computing only what ``motions`` need."""
    out: dict = {}
    wanted = set(motions)
    g = inputs.get
    if "normal" in inputs and normalize:
        n = inputs["normal"]
        inputs = {**inputs, "normal": n / np.sqrt(kin.vectors.dot(n, n))[..., None]}
        g = inputs.get
    kinematic = [g(k) for k in _KINEMATIC]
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


def _effective_radii(radius_p, radius_q, overlap):
    """Radii of the two spheres that touch at the point dividing the centre distance
    ``L = R^p + R^q - overlap`` in the ratio R^p : R^q: ``R L / (R^p + R^q)``, written as
    ``R (1 - overlap / (R^p + R^q))`` so that a wall (``R^q = inf``) keeps ``R^p``."""
    shrink = 1.0 - overlap / (radius_p + radius_q)
    return radius_p * shrink, radius_q * shrink


def _single_chunk(array: xr.DataArray, dims) -> xr.DataArray:
    split = [d for d in dims if array.chunks and len(array.chunksizes.get(d, (0,))) > 1]
    return array.chunk({d: -1 for d in split}) if split else array


def decompose(
    ds: xr.Dataset,
    motions: Iterable[str] | str | None = None,
    *,
    engine: str = "auto",
    geometry: str = "auto",
    normalize: bool = False,
    effective_radii: bool | None = None,
    dtype=None,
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
        Which motions to compute (default all): ``rigid_velocity``, ``rigid_spin``
        (eq. 24), ``deformation`` (eq. 29-31), ``normal_deformation``, ``sliding``
        (eq. 45), ``rolling_1`` (eq. 33), ``twisting`` (eq. 34, 3D), ``rolling_2``
        (eq. 43), ``rolling_3`` (eq. 44). Only these, and the inputs they need, are
        computed and read.
    engine : {"auto", "numba", "numpy"}
        ``numba``: one fused compiled pass per chunk (spheres and disks).
        ``numpy``: the reference kernels. ``auto``: numba unless the geometry is a
        general curvature tensor.
    geometry : {"auto", "spheres", "curvature"}
        Surface curvature for Type 3 rolling: from the radii (spheres, disks), or from
        curvature tensors. ``auto`` takes the radii when present.
    normalize : bool
        Renormalize the contact normals before use (default: a clear error if any
        normal is not of unit length). The dataset's own ``normal`` is not changed.
    effective_radii : bool, optional
        For spheres with an ``overlap`` variable, use for the curvature the radii of
        the two spheres that touch at the point dividing the centre distance in the
        ratio R^p : R^q, ``R (R^p + R^q - overlap) / (R^p + R^q)``: with arms to that
        point, Type 3 rolling is then exact contact kinematics (see the README).
        Default: True when ``overlap`` is present.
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

    Checks. The dataset's structure (names, dims, float32/float64 dtypes, pairs p < q) is
    checked at once. Values are checked chunk by chunk before either engine computes
    (``fabric.checks.check_values``, the rules ``fabric.validate`` applies): non-finite or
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
    motions = _resolve_motions(motions, planar)
    needed = sorted({name for m in motions for name in NEEDS[m]})
    geom = None
    if "rolling_3" in motions:
        geom = _geometry(ds, geometry)
        needed += ["radius_p", "radius_q"] if geom == "spheres" else ["curvature_p", "curvature_q"]
    # Structure now; values (fabric.checks.check_values) chunk by chunk, before either engine
    # runs, so that both refuse the same inputs and a lazy input stays lazy.
    validate(ds, needed, values=False)
    lazy = is_lazy(ds)

    if engine == "auto":
        engine = "numpy" if geom == "curvature" else "numba"
    if engine not in ("numba", "numpy"):
        raise ValueError(f"engine must be 'auto', 'numba' or 'numpy', not {engine!r}")
    if engine == "numba" and geom == "curvature":
        raise ValueError("the numba engine handles spheres and disks; use engine='numpy' for curvature tensors")

    radius_note = None
    if geom == "spheres":
        if effective_radii is None:
            effective_radii = "overlap" in ds
        if effective_radii:
            if "overlap" not in ds:
                raise ContractError("effective_radii=True needs the variable 'overlap' (time, contact)")
            needed += ["overlap"]
            radius_note = "effective radii R (R^p + R^q - overlap) / (R^p + R^q) from 'overlap'"
        else:
            radius_note = "radii radius_p, radius_q as given"

    with_active = "active" in ds
    if with_active:
        needed += ["active"]
    arrays = [ds[name] for name in needed]
    if dtype is None:
        dtype = np.result_type(*(a.dtype for a in arrays if a.name != "active"))
    dtype = np.dtype(dtype)
    if dtype_problem(dtype, "dtype="):
        raise ContractError(dtype_problem(dtype, "dtype="))
    core = {name: (["i", "j"] if name.startswith("curvature") else ["i"] if name in _VECTOR_INPUTS else [])
            for name in needed}
    if planar:
        core["spin_p"] = core["spin_q"] = [] if "spin_p" in core else None
    core = {k: v for k, v in core.items() if v is not None}
    out_core = [MOTIONS[m].dims_for(planar)[2:] for m in motions]
    nan_counts = []
    threads = numba.config.NUMBA_NUM_THREADS  # as the fused kernel's, on numpy input

    def chunk(*values):
        inputs = {name: np.asarray(v, dtype=dtype) for name, v in zip(needed, values) if name != "active"}
        active = np.asarray(values[-1]) if with_active else None
        # The contract's values, checked alike for both engines (fabric.checks), in the chunk
        # itself: on dask input nothing computes before the motions do.
        problems, nan = check_values(inputs, active=active, planar=planar, normalize=normalize,
                                     effective_radii="overlap" in inputs, threads=1 if lazy else threads)
        if problems:
            raise ContractError("dataset does not follow the data contract:\n  - " + "\n  - ".join(problems))
        if nan and lazy:
            warn_nan(nan, stacklevel=0)
        nan_counts.append(nan)
        if "overlap" in inputs:
            inputs["radius_p"], inputs["radius_q"] = _effective_radii(
                inputs["radius_p"], inputs["radius_q"], inputs.pop("overlap")
            )
        with np.errstate(all="ignore"):
            if engine == "numba":
                result, _ = decompose_spheres(inputs, motions, normalize=normalize, parallel=not lazy, dtype=dtype)
            else:
                result = _numpy_chunk(inputs, motions, geom, normalize)
        arrays_out = tuple(np.asarray(result[m], dtype=dtype) for m in motions)
        return arrays_out if len(arrays_out) > 1 else arrays_out[0]

    if lazy:
        # Core dims must be single chunks; chunking over time and contact is kept.
        # (rechunk only where needed: even a no-op rechunk copies every block)
        arrays = [_single_chunk(a, core[n]) for a, n in zip(arrays, needed)]
    d = ds.sizes["i"]
    core_shapes = [(d,) * len(c) for c in out_core]

    def labelled(*values):
        if any(isinstance(v, dask.array.Array) for v in values):
            lazy_out = map_blocks_multi(chunk_tuple, values, [len(core[n]) for n in needed], core_shapes, dtype)
            return tuple(lazy_out) if len(lazy_out) > 1 else lazy_out[0]
        return chunk(*values)

    def chunk_tuple(*values):
        result = chunk(*values)
        return result if isinstance(result, tuple) else (result,)

    results = xr.apply_ufunc(
        labelled,
        *arrays,
        input_core_dims=[core[n] for n in needed],
        output_core_dims=[list(c) for c in out_core],
        dask="allowed",
        keep_attrs=False,
    )
    if len(motions) == 1:
        results = (results,)
    if not lazy and nan_counts:
        warn_nan(nan_counts[0], stacklevel=2)
    new = {}
    for name, result in zip(motions, results):
        attrs = MOTIONS[name].attrs()
        if name.startswith("rigid"):
            attrs["note"] = "depends on the unit of length (G = l.l + 4, eq. 24)"
        if name == "rolling_3" and radius_note:
            attrs["curvature"] = radius_note
        # A bare Variable: the dataset's own coordinates (and their attrs) stay as they are.
        new[name] = xr.Variable(result.dims, result.data, attrs)
    if diagnostics:
        new.update(_diagnostics(ds, motions, geom, dtype))
    return ds.assign(new)


_DIAGNOSTICS = {
    "condition_deformation": (
        {"deformation", "normal_deformation", "sliding", "rolling_3"}, _KINEMATIC,
        "relative condition number of the deformation rate (cancellation of the two material velocities)"),
    "condition_rolling_1": (
        {"rolling_1", "twisting", "rolling_3"}, ("spin_p", "spin_q"),
        "relative condition number of the relative spin (Type 1 rolling, twisting)"),
    "condition_rolling_2": (
        {"rolling_2"}, _KINEMATIC,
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

    def core_of(name):
        if name.startswith("curvature"):
            return ["i", "j"]
        if name.startswith("spin") and planar:
            return []
        return ["i"] if name in _VECTOR_INPUTS else []

    def apply(func, names):
        arrays = [ds[n].astype(dtype) for n in names]
        with np.errstate(all="ignore"):
            return xr.apply_ufunc(func, *arrays, input_core_dims=[core_of(n) for n in names],
                                  dask="parallelized", output_dtypes=[dtype])

    for name, (uses, names, long_name) in _DIAGNOSTICS.items():
        if uses & set(motions):
            result = apply(functions[name], names)
            out[name] = xr.Variable(result.dims, result.data, {"units": "1", "long_name": long_name})
    if "rolling_3" in motions:
        if geom == "spheres":
            result = apply(lambda n, rp, rq: cond.rolling_3_condition(n, radius_p=rp, radius_q=rq),
                           ["normal", "radius_p", "radius_q"])
        else:
            result = apply(lambda n, kp, kq: cond.rolling_3_condition(n, kp, kq),
                           ["normal", "curvature_p", "curvature_q"])
        out["condition_rolling_3"] = xr.Variable(result.dims, result.data, {
            "units": "1", "long_name": "condition number of K^p + K^q on the tangent plane (inf: Type 3 undefined)"})
    return out
