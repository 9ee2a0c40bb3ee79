"""``engine_motions``: the DEM engines' own rolling motions beside Kuhn and Bagi's.

Rolling-resistance models in DEM engines are driven by their own rolling motions (LAMMPS:
``R_eff (w_rel x n)``; MercuryDPM: twice that, after Luding; LIGGGHTS: the tangential
relative spin; YADE: incremental relative rotations, bending and twist). This wrapper
adds them to a contact dataset as further variables, computed by the pure kernels of
:mod:`fabric.kinematics.engines` (whose docstrings give each engine's formula, its place
in the engine's source and its sign convention), so that an engine's rolling resistance
can be related to ``rolling_1`` and ``rolling_3`` on the same contacts.

======================  ===========  =====================================================
variable                units        definition (n from p to q, w_rel = w^q - w^p)
======================  ===========  =====================================================
``rolling_lammps``      m s-1        R_eff w_rel x n  (rate; = rolling_3 without sliding)
``rolling_mercurydpm``  m s-1        2 R_eff w_rel x n  (rate)
``rolling_liggghts``    rad s-1      w_rel - (w_rel . n) n  (rate; = rolling_1)
``bending_yade``        rad          increment of the tangential relative rotation
``twist_yade``          rad          increment of the relative rotation about n (3D only)
======================  ===========  =====================================================

The YADE variables are increments, as YADE's incremental moment law uses them: per
engine time step (``yade="step"``, ``dt rolling_1``), or accumulated over each snapshot
interval by the trapezoid rule (``yade="interval"``, the default), which is what a change
of the recorded moments between two snapshots responds to.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import xarray as xr

from .checks import is_planar, validate
from .kinematics import engines as kernels

ENGINES = ("lammps", "mercurydpm", "liggghts", "yade")

_LAMMPS_SOURCE = ("LAMMPS src/GRANULAR/pair_granular.cpp, PairGranular::compute (29 Sep 2021); "
                  "Wang et al. (2015), Particuology 23, 49, eq. 31")
_MERCURY_SOURCE = ("MercuryDPM Kernel/Interactions/FrictionForceInteractions/FrictionInteraction.cc, "
                   "FrictionInteraction::computeFrictionForce; Luding (2008), Granular Matter 10, 235, eq. 15")
_LIGGGHTS_SOURCE = ("LIGGGHTS-PUBLIC 3.x src/rolling_model_epsd2.h, rolling_model_epsd.h "
                    "(RollingModel::calcRollTorque), rolling_model_cdt.h")
_YADE_SOURCE = ("YADE pkg/dem/CohesiveFrictionalContactLaw.cpp, "
                "Law2_ScGeom6D_CohFrictPhys_CohesionMoment::go (useIncrementalForm=True); "
                "ScGeom::getRelAngVel")

#: Name -> attributes of every variable that :func:`engine_motions` can add.
ATTRS = {
    "rolling_lammps": {
        "units": "m s-1",
        "long_name": "LAMMPS pair granular rolling velocity R_eff (w^q - w^p) x n",
        "reference": _LAMMPS_SOURCE,
        "sign_convention": (
            "LAMMPS: R_eff (w_i - w_j) x n_ji with n_ji from j to i; the same vector whichever of "
            "p, q is LAMMPS's i (invariant under relabelling). R_eff from the nominal radii. "
            "Equals rolling_3 minus (R^p - R^q)/(2 (R^p + R^q)) times the sliding rate "
            "(with decompose(effective_radii=False))"),
        "kind": "rate",
    },
    "rolling_mercurydpm": {
        "units": "m s-1",
        "long_name": "MercuryDPM rolling velocity 2 R_eff (w^q - w^p) x n (Luding 2008)",
        "reference": _MERCURY_SOURCE,
        "sign_convention": (
            "MercuryDPM: -2 R_eff n_IP x (w_P - w_I) with n_IP from I to P; the same vector whichever "
            "of p, q is MercuryDPM's P (invariant under relabelling); twice rolling_lammps"),
        "kind": "rate",
    },
    "rolling_liggghts": {
        "units": "rad s-1",
        "long_name": "LIGGGHTS rolling_friction epsd/epsd2/cdt tangential relative spin",
        "reference": _LIGGGHTS_SOURCE,
        "sign_convention": (
            "LIGGGHTS: tangential part of w_i - w_j; given here for i = q, j = p, where it equals "
            "rolling_1. LIGGGHTS's own value is the negative for a pair it stores with i = p"),
        "kind": "rate",
    },
    "bending_yade": {
        "units": "rad",
        "long_name": "YADE incremental bending rotation (tangential part of (w^q - w^p) dt)",
        "reference": _YADE_SOURCE,
        "sign_convention": (
            "YADE: relAngVel = angVel2 - angVel1, n from id1 to id2; id1 = p for sphere pairs, so this "
            "is dt rolling_1. moment_bending (on id2) changes by -k_r times it (elastic range)"),
        "kind": "increment",
    },
    "twist_yade": {
        "units": "rad",
        "long_name": "YADE incremental twist rotation ((w^q - w^p) . n dt)",
        "reference": _YADE_SOURCE,
        "sign_convention": (
            "YADE: (relAngVel . n) dt along n, n from id1 (= p) to id2; this is dt twisting, the "
            "component along n. moment_twist (on id2) changes by -k_tw times it (elastic range)"),
        "kind": "increment",
    },
}


def _resolve(engines) -> tuple[str, ...]:
    if isinstance(engines, str):
        engines = [engines]
    engines = tuple(dict.fromkeys(e.lower() for e in engines))
    unknown = [e for e in engines if e not in ENGINES]
    if unknown:
        raise ValueError(f"unknown engines {unknown}; choose from {list(ENGINES)}")
    return engines


def _apply(func, arrays, core, out_core, dtype):
    """One kernel over labelled, possibly chunked data; core dims must be single chunks."""
    arrays = [a.chunk({d: -1 for d in c}) if a.chunks is not None and c else a for a, c in zip(arrays, core)]
    with np.errstate(all="ignore"):
        return xr.apply_ufunc(
            func, *arrays,
            input_core_dims=core, output_core_dims=[out_core],
            dask="parallelized", output_dtypes=[dtype], keep_attrs=False,
        )


def engine_motions(
    ds: xr.Dataset,
    engines: Iterable[str] | str = ENGINES,
    *,
    yade: str = "interval",
    time_step: float | None = None,
) -> xr.Dataset:
    """Add the engines' own rolling (and twisting) motions to a contact dataset.

    Parameters
    ----------
    ds : xarray.Dataset
        Contact data per the contract (``fabric.schema``): ``spin_p``, ``spin_q``,
        ``normal`` and, for LAMMPS and MercuryDPM, ``radius_p``, ``radius_q`` (the
        nominal radii; ``inf`` for a wall). numpy- or dask-backed; 3D or 2D.
    engines : str or iterable of str
        Any of ``"lammps"`` (adds ``rolling_lammps``), ``"mercurydpm"``
        (``rolling_mercurydpm``), ``"liggghts"`` (``rolling_liggghts``), ``"yade"``
        (``bending_yade`` and, in 3D, ``twist_yade``). Default: all four.
    yade : {"interval", "step"}
        What YADE's increments are taken over. ``"interval"``: each snapshot interval
        ``(t_{k-1}, t_k]``, by the trapezoid rule from the relative spins at its two ends,
        stored at ``t_k`` (NaN at the first snapshot and where the contact is inactive at
        either end). ``"step"``: one engine time step, ``time_step`` times the rate at the
        snapshot, which is YADE's own increment at that step (``yade_increments``).
    time_step : float, optional
        The engine's time step [s] for ``yade="step"``; default ``ds.attrs["time_step"]``.

    Returns
    -------
    xarray.Dataset
        ``ds`` with the requested variables added (attrs ``units``, ``long_name``,
        ``reference`` = the engine's source, ``sign_convention``, ``kind`` = rate or
        increment). Lazy if ``ds`` is dask-backed.

    Examples
    --------
    >>> out = fabric.decompose(ds, motions=["sliding", "rolling_1", "rolling_3"])  # doctest: +SKIP
    >>> out = engine_motions(out, ["lammps", "yade"])                              # doctest: +SKIP
    >>> (out.rolling_3 - out.rolling_lammps)                                       # doctest: +SKIP
    """
    engines = _resolve(engines)
    if yade not in ("interval", "step"):
        raise ValueError(f"yade must be 'interval' or 'step', not {yade!r}")
    planar = is_planar(ds)
    needed = ["spin_p", "spin_q", "normal"]
    if {"lammps", "mercurydpm"} & set(engines):
        needed += ["radius_p", "radius_q"]
    validate(ds, needed, values=False)
    if "yade" in engines:
        if yade == "step":
            time_step = ds.attrs.get("time_step") if time_step is None else time_step
            if time_step is None:
                raise ValueError("yade='step' needs the engine's time step: time_step= or ds.attrs['time_step']")
        elif "time" not in ds.dims:
            raise ValueError("yade='interval' needs a 'time' dim (two snapshots or more)")

    dtype = np.result_type(*(ds[n].dtype for n in needed))
    spin_core = [] if planar else ["i"]
    vector = ["i"]
    spins = [ds["spin_p"], ds["spin_q"], ds["normal"]]
    spin_cores = [spin_core, spin_core, vector]
    new = {}

    if "lammps" in engines or "mercurydpm" in engines:
        args = spins + [ds["radius_p"], ds["radius_q"]]
        cores = spin_cores + [[], []]
        if "lammps" in engines:
            new["rolling_lammps"] = _apply(kernels.lammps_rolling, args, cores, vector, dtype)
        if "mercurydpm" in engines:
            new["rolling_mercurydpm"] = _apply(kernels.mercurydpm_rolling, args, cores, vector, dtype)
    relative = None
    if "liggghts" in engines or "yade" in engines:
        relative = _apply(kernels.liggghts_rolling, spins, spin_cores, spin_core, dtype)
        if "liggghts" in engines:
            new["rolling_liggghts"] = relative
    if "yade" in engines:
        if planar:
            twist = None
        else:
            twist = _apply(lambda wp, wq, n: kernels.yade_increments(wp, wq, n, 1.0)[1],
                           spins, spin_cores, [], dtype)
        if yade == "step":
            bending = relative * time_step
            twist = None if twist is None else twist * time_step
            how = f"over one engine time step dt = {time_step!r} s (YADE's own increment)"
        else:
            # The interval ending at each snapshot; shift is lazy on dask.
            interval = ds["time"] - ds["time"].shift(time=1)
            bending = kernels.trapezoid_increment(relative.shift(time=1), relative, interval)
            twist = None if twist is None else kernels.trapezoid_increment(twist.shift(time=1), twist, interval)
            how = ("over the snapshot interval ending at this time, trapezoid rule on the rates at its ends "
                   "(tends to the sum of YADE's per-step increments for small intervals)")
        new["bending_yade"] = bending
        if twist is not None:
            new["twist_yade"] = twist

    out = {}
    for name, value in new.items():
        value = value.drop_vars([c for c in value.coords if c not in ds.coords], errors="ignore")
        dims = [d for d in ds["normal"].dims if d in value.dims]
        value = value.transpose(*dims)
        attrs = dict(ATTRS[name])
        if attrs["kind"] == "increment":
            attrs["increment"] = how
        if name == "bending_yade" and planar:
            attrs["long_name"] = "YADE incremental bending rotation ((w^q - w^p) dt, about z)"
        out[name] = xr.Variable(value.dims, value.data, attrs)
    return ds.assign(out)


__all__ = ["ATTRS", "ENGINES", "engine_motions"]
