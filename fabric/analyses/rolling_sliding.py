"""Which contacts predominantly roll, which predominantly slide?

The question of Oda, Konishi and Nemat-Nasser (1982), Bardet (1994), Iwashita and Oda
(1998) and Kuhn and Bagi (2004): at each contact compare a rolling *rate* with the
sliding rate ``|sliding|`` (Kuhn and Bagi 2005, eq. 45) in the same units, m s-1, and
count the contacts (or their normal force) in each class, over time, over contact
orientations and over particle groups.

Making the rolling measures comparable with sliding (all in m s-1):

``rolling_3``
    Type 3 rolling (eq. 44) is a velocity already: the mean rate at which the contact
    point travels over the two surfaces. ``|rolling_3|``.
``rolling_1``
    Type 1 rolling (eq. 33) is a relative rotation rate [rad s-1]. Times the effective
    radius ``R* = R^p R^q / (R^p + R^q)`` (``R^p`` for a flat wall ``R^q = inf``):
    ``R* |rolling_1|``. For spheres without sliding this is exactly ``|rolling_3|``
    (eq. 44 with ``K = P / R`` gives ``v_roll3 = R* v_roll1 x n`` when ``v_def,t = 0``),
    so the two measures differ only by the sliding-dependent term of eq. 44. In 2D
    ``rolling_1`` is the scalar z rate and ``R* |rolling_1|`` is used the same way.
``rolling_2``
    Type 2 rolling (eq. 43) is three scalars, one per global axis, not a vector.
    ``rolling_2="norm"`` (default) takes ``sqrt(sum of the squares of the finite
    components)``; for touching spheres with centre reference points the three scalars
    *are* the Cartesian components of a vector (ERRATA 3), so this is that vector's
    length; a component that is NaN because ``l`` is parallel to its axis (a removable
    singularity for spheres) is left out of the sum. ``rolling_2="spheres"`` evaluates
    the vector of ERRATA 3 instead, ``v_roll2 = -v_roll3 - (a - b) / (2 L) (v_def . n) n``
    with ``a = |r^p|``, ``b = |r^q|``, ``L = |r^p - r^q|``, which has no singularity (it
    needs centre reference points: the arms along the normal).

Classes (codes of :func:`classify`; CF ``flag_values``/``flag_meanings``):

* ``0`` predominantly rolling: ``|rolling| > ratio |sliding|`` and not quiescent;
* ``1`` predominantly sliding: ``|rolling| <= ratio |sliding|`` and not quiescent;
* ``2`` quiescent: both ``|rolling|`` and ``|sliding|`` below the threshold;
* ``-1`` no class: inactive contact, or a rate that is NaN (e.g. Type 3 rolling between
  two flat faces).

References
----------
Oda, M., Konishi, J. and Nemat-Nasser, S. (1982). Experimental micromechanical evaluation
of strength of granular materials: effects of particle rolling. Mech. Mater. 1, 269-283.
Bardet, J.P. (1994). Observations on the effects of particle rotations on the failure of
idealized granular materials. Mech. Mater. 18, 159-182.
Iwashita, K. and Oda, M. (1998). Rolling resistance at contacts in simulation of shear
band development by DEM. J. Eng. Mech. 124(3), 285-292.
Kuhn, M.R. and Bagi, K. (2004). Contact rolling and deformation in granular media.
Int. J. Solids Struct. 41, 5793-5820.
Kuhn, M.R. and Bagi, K. (2005). Alternative definition of particle rolling in a granular
assembly. Mech. Res. Commun. 32, 463-480.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import dask.array
import numpy as np
import xarray as xr

from ..cautions import check_increment_stride
from ..errors import ContractError
from .outputs import declared
from .common import (active_mask, effective_radius, interval_active, interval_coords, interval_ends, norm, plain_coords, require,
                     velocity_gradient)
from .increments import configuration_increments, increment_kind
from .reductions import safe_divide
from .._deprecation import renamed_arguments

__all__ = [
    "CLASSES",
    "characteristic_rate",
    "classify",
    "fractions",
    "motion_magnitudes",
    "orientation_groups",
    "particle_pair_groups",
    "ratio_distribution",
]

#: Class names in code order (codes 0, 1, 2; -1 is "no class").
CLASSES = ("rolling", "sliding", "quiescent")
ROLLING, SLIDING, QUIESCENT, UNDEFINED = 0, 1, 2, -1

_ROLLINGS = ("rolling_1", "rolling_2", "rolling_3")
_K = "Kuhn and Bagi (2005)"
_OVER = {"configuration": "from the two configurations", "rates": "integrated rates"}


# ----------------------------------------------------------------------------- helpers
def _bincount_block(codes, weights, nbins):
    t = codes.shape[0]
    ok = codes >= 0
    if weights is not None:
        ok &= np.isfinite(weights)
    flat = (np.arange(t)[:, None] * nbins + codes)[ok]
    w = None if weights is None else weights[ok]
    return np.bincount(flat, weights=w, minlength=t * nbins).reshape(t, nbins).astype(float)


def binned_sum(
    codes: xr.DataArray, weights: xr.DataArray | None, nbins: int, dim: str
) -> xr.DataArray:
    """Sum ``weights`` (or count) per integer code over ``contact``, per snapshot.

    One pass over the data, lazy on dask input: one ``numpy.bincount`` per block, the
    blocks' partial sums added over ``contact``.

    Parameters
    ----------
    codes : (time, contact) xarray.DataArray of int
        Bin of each contact; negative codes are left out.
    weights : (time, contact) xarray.DataArray, optional
        Weight of each contact (non-finite weights are left out); default 1.
    nbins : int
        Number of bins (codes ``0 .. nbins - 1``).
    dim : str
        Name of the new dimension.

    Returns
    -------
    (time, dim) xarray.DataArray of float
    """
    squeeze = "time" not in codes.dims
    if squeeze:
        codes = codes.expand_dims("time")
        weights = None if weights is None else weights.expand_dims("time")
    codes = codes.transpose("time", "contact")
    if weights is not None:
        weights = weights.broadcast_like(codes).transpose("time", "contact")
    c = codes.data
    lazy = isinstance(c, dask.array.Array) or (weights is not None and isinstance(weights.data, dask.array.Array))
    if lazy:
        c = dask.array.asarray(c)
        args = [c]
        if weights is not None:
            args.append(dask.array.asarray(weights.data).rechunk(c.chunks))
        n_blocks = len(c.chunks[1])

        def block(cb, wb=None):
            return _bincount_block(cb, wb, nbins)[:, None, :]

        parts = dask.array.map_blocks(
            block, *args, new_axis=[2], chunks=(c.chunks[0], (1,) * n_blocks, (nbins,)), dtype=float
        )
        data = parts.sum(axis=1)
    else:
        data = _bincount_block(np.asarray(c), None if weights is None else np.asarray(weights.data), nbins)
    result = xr.DataArray(data, dims=("time", dim), coords=plain_coords(codes))
    return result.isel(time=0, drop=True) if squeeze else result


def _masked_median(x: xr.DataArray, mask: xr.DataArray) -> xr.DataArray:
    """Median over ``contact`` of ``x`` where ``mask``; NaN (without a warning) where empty."""
    x = x.where(mask)
    some = x.notnull().any("contact")
    # An all-NaN snapshot would make numpy warn "All-NaN slice"; fill it, then restore NaN.
    return x.where(some, 0.0).median("contact").where(some)


def _increment(v: xr.DataArray) -> xr.DataArray:
    """Trapezoid integral of a rate over each snapshot interval, labelled by interval midpoint."""
    t = v["time"]
    dt = t.diff("time").values if not isinstance(t.data, dask.array.Array) else t.diff("time")
    start, end = interval_ends(v)
    inc = 0.5 * (start + end) * xr.DataArray(np.asarray(dt), dims="time")
    return inc.assign_coords(interval_coords(t))


def _rolling_vector(ds, rolling, rolling_2, length):
    """The rolling measure as a vector (or 3-tuple, or 2D scalar) in m s-1, and a note."""
    if rolling not in _ROLLINGS:
        raise ValueError(f"rolling must be one of {_ROLLINGS}, not {rolling!r}")
    if rolling == "rolling_3":
        require(ds, ["rolling_3"], "rolling='rolling_3'")
        return ds["rolling_3"], "|rolling_3| (eq. 44)", None
    if rolling == "rolling_1":
        require(ds, ["rolling_1"], "rolling='rolling_1'")
        r = effective_radius(ds) if length is None else length
        if not isinstance(r, xr.DataArray):
            r = xr.DataArray(float(r))
        note = ("R* |rolling_1| with R* = R^p R^q / (R^p + R^q) (eq. 33)" if length is None
                else "length |rolling_1| with a user-given length (eq. 33)")
        return ds["rolling_1"], note, r
    if rolling_2 == "norm":
        require(ds, ["rolling_2"], "rolling='rolling_2'")
        return ds["rolling_2"], "sqrt of the sum of squares of the finite rolling_2 components (eq. 43)", "norm"
    if rolling_2 == "spheres":
        require(ds, ["rolling_3", "normal_deformation", "normal", "arm_p", "arm_q"], "rolling_2='spheres'")
        if "body_p" in ds.coords:
            # the collapse reads |arm_p|, |arm_q| as the radii: arms from a clump's centre of
            # mass are neither radii nor along the normal
            raise ContractError("rolling_2='spheres' holds for spheres with centre reference points; "
                                "these contacts are between rigid bodies (coordinate 'body_p': clumps), "
                                "whose arms are not radii: use rolling_2='norm'")
        a, b = norm(ds["arm_p"]), norm(ds["arm_q"])
        length_l = norm(ds["arm_p"] - ds["arm_q"])
        v2 = -ds["rolling_3"] - ((a - b) / (2 * length_l) * ds["normal_deformation"]) * ds["normal"]
        return v2, "|v_roll2| of the spheres' collapse of eq. 43 (ERRATA 3)", None
    raise ValueError(f"rolling_2 must be 'norm' or 'spheres', not {rolling_2!r}")


# ----------------------------------------------------------------------------- magnitudes
@renamed_arguments(out="ds")
def motion_magnitudes(
    ds: xr.Dataset,
    rolling: str = "rolling_3",
    *,
    increments: bool | str = False,
    rolling_2: str = "norm",
    length: float | xr.DataArray | None = None,
) -> xr.Dataset:
    """Rolling and sliding magnitudes in the same units, per contact.

    Parameters
    ----------
    ds : xarray.Dataset
        Output of :func:`fabric.decompose` with ``sliding`` and the chosen rolling
        (``radius_p``/``radius_q`` too for ``rolling_1``).
    rolling : {"rolling_3", "rolling_1", "rolling_2"}
        Which rolling (see the module docstring for how each is made a speed).
    increments : bool or {"configuration", "rates"}
        False: instantaneous rates of each snapshot [m s-1]. Otherwise increments over
        each interval between snapshots [m], defined where the contact is active at both
        ends; ``time`` is then the interval midpoint, with ``time_start``/``time_end``.
        ``"rates"``: the trapezoid integral of the rate *vectors*
        (``(t_{k+1} - t_k) (v_k + v_{k+1}) / 2``, the rotation of the contact frame
        within the interval neglected); snapshots more than 4 steps apart warn
        (:class:`fabric.cautions.SparseIncrementsWarning`, with the stride study's
        figures). ``"configuration"``: from the two configurations
        (:func:`fabric.analyses.increments.configuration_increments`: orientations,
        2D angles; spheres, disks, flat walls; any stride; Type 1 and Type 3 rolling only).
        True: configuration increments where ``ds`` has ``orientation`` or ``angle`` (and ``rolling`` is not
        ``"rolling_2"``), rates otherwise (:func:`fabric.analyses.increments.increment_kind`);
        the result's attribute ``increments`` says which.
    rolling_2 : {"norm", "spheres"}
        Reduction of the three Type 2 scalars (module docstring).
    length : float or xarray.DataArray, optional
        Length [m] that turns ``rolling_1`` into a speed; default ``R*``.

    Returns
    -------
    xarray.Dataset
        ``rolling_magnitude`` and ``sliding_magnitude`` (time, contact) [m s-1, or m for increments], NaN
        where inactive.
    """
    kind = increment_kind(ds, increments, rolling)
    if kind == "configuration":
        return _configuration_magnitudes(ds, rolling, length)
    require(ds, ["sliding"], "comparing rolling with sliding")
    active = active_mask(ds)
    vec, note, extra = _rolling_vector(ds, rolling, rolling_2, length)
    sliding = ds["sliding"]
    if kind == "rates":
        if "time" not in ds.dims or ds.sizes["time"] < 2:
            raise ValueError("increments need at least two snapshots along 'time'")
        check_increment_stride(ds)  # warns where the snapshots are sparser than the stride study supports
        vec, sliding = _increment(vec), _increment(sliding)
        if isinstance(extra, xr.DataArray) and "time" in extra.dims:
            # mean of the effective radius at the two ends of the interval
            extra = _increment(extra) / xr.DataArray(np.diff(ds["time"].values), dims="time")
        active = interval_active(active)
    if isinstance(extra, str) and extra == "norm":
        mag = norm(vec, skipna=True)
    else:
        mag = norm(vec)
        if isinstance(extra, xr.DataArray):
            mag = mag * extra
    return _magnitudes(mag.where(active), norm(sliding).where(active), note, rolling, kind)


def _magnitudes(rolling_magnitude, sliding_magnitude, note, rolling, kind):
    units = "m s-1" if kind is None else "m"
    what = "rate" if kind is None else "increment"
    over = {} if kind is None else {"increments": kind}
    roll = declared(rolling_magnitude, "rolling_magnitude", units=units, long_name=f"rolling {what} magnitude",
                    definition=note, rolling=rolling, reference=f"{_K}; Kuhn and Bagi (2004)", **over)
    slide = declared(sliding_magnitude, "sliding_magnitude", units=units,
                     long_name=f"sliding {what} magnitude", definition="|sliding| (eq. 45)", **over)
    return xr.Dataset({"rolling_magnitude": roll, "sliding_magnitude": slide})


def _configuration_magnitudes(ds, rolling, length):
    """Magnitudes of the configuration increments (:func:`fabric.analyses.increments.configuration_increments`)."""
    inc = configuration_increments(ds)
    sliding = norm(inc["sliding_increment"])
    if rolling == "rolling_3":
        return _magnitudes(norm(inc["rolling_3_increment"]), sliding,
                           "|rolling_3| over the interval: mean geodesic travel of the contact point (eq. 44)",
                           rolling, "configuration")
    if rolling != "rolling_1":
        raise ValueError(f"rolling must be one of {_ROLLINGS}, not {rolling!r}")
    if length is None:
        start, end = interval_ends(effective_radius(ds))
        r, note = 0.5 * (start + end), "R* |rolling_1| over the interval, R* the mean of its ends (eq. 33)"
    else:
        r, note = length, "length |rolling_1| over the interval, a user-given length (eq. 33)"
    return _magnitudes(norm(inc["rolling_1_increment"]) * r, sliding, note, rolling, "configuration")


def _strain_rate_norm(ds: xr.Dataset, strain_rate) -> xr.DataArray:
    """Equivalent shear rate ``sqrt(2 D:D)`` [s-1] (= gamma-dot in simple shear)."""
    if strain_rate is None:
        require(ds, ["cell", "cell_rate"], "relative_to='strain_rate' without a strain_rate")
        strain_rate = velocity_gradient(ds)
    if not isinstance(strain_rate, xr.DataArray) or strain_rate.ndim == 0:
        return xr.DataArray(float(strain_rate))
    jt = strain_rate.rename(i="_a", j="_b")
    d = 0.5 * (jt + jt.rename(_a="_b", _b="_a"))
    return np.sqrt(2.0 * (d * d).sum(["_a", "_b"]))


@renamed_arguments(out="ds")
def characteristic_rate(
    ds: xr.Dataset,
    relative_to: str | float | xr.DataArray = "median_sliding",
    *,
    magnitudes: xr.Dataset | None = None,
    strain_rate: float | xr.DataArray | None = None,
    increments: bool | str = False,
    **kwargs: Any,
) -> xr.DataArray:
    """A characteristic rate (or increment) of the assembly, per snapshot.

    Parameters
    ----------
    ds : xarray.Dataset
        Decomposed contacts.
    relative_to : {"median_sliding", "median_motion", "strain_rate"} or float or DataArray
        ``median_sliding``: median ``|sliding|`` over the snapshot's active contacts;
        ``median_motion``: median of ``max(|rolling|, |sliding|)``; ``strain_rate``: the
        equivalent shear rate ``sqrt(2 D:D)`` [s-1] (``D`` the symmetric part of the
        velocity gradient: ``strain_rate``, or ``dH/dt H^-1`` from the periodic cell
        ``cell``/``cell_rate``) times the mean particle radius (``radius``, else the mean
        of ``radius_p``, ``radius_q`` over active contacts), times the interval for
        increments. A number or DataArray is returned as it is [m s-1].
    magnitudes : xarray.Dataset, optional
        Output of :func:`motion_magnitudes` (computed from ``kwargs`` if absent).

    Returns
    -------
    xarray.DataArray
        Per snapshot (interval) [m s-1, or m for increments].
    """
    if not isinstance(relative_to, str):
        return relative_to if isinstance(relative_to, xr.DataArray) else xr.DataArray(float(relative_to))
    if magnitudes is None:
        magnitudes = motion_magnitudes(ds, increments=increments, **kwargs)
    units = magnitudes["sliding_magnitude"].attrs["units"]
    valid = magnitudes["sliding_magnitude"].notnull()
    if relative_to == "median_sliding":
        rate = _masked_median(magnitudes["sliding_magnitude"], valid)
    elif relative_to == "median_motion":
        both = np.maximum(magnitudes["sliding_magnitude"], magnitudes["rolling_magnitude"])
        rate = _masked_median(both, both.notnull())
    elif relative_to == "strain_rate":
        gamma = _strain_rate_norm(ds, strain_rate)
        if "radius" in ds:
            r = ds["radius"].mean("particle")
        else:
            require(ds, ["radius_p", "radius_q"], "relative_to='strain_rate'")
            act = active_mask(ds)
            r = (0.5 * (ds["radius_p"] + ds["radius_q"])).where(act).mean("contact")
        rate = gamma * r
        if increments:
            rate = _increment(rate)
    else:
        raise ValueError(
            f"relative_to must be 'median_sliding', 'median_motion', 'strain_rate' or a number, not {relative_to!r}"
        )
    return declared(rate, "characteristic_rate", units=units,
                    long_name=f"characteristic {relative_to.replace('_', ' ')}")


# ----------------------------------------------------------------------------- classes
@renamed_arguments(out="ds")
def classify(
    ds: xr.Dataset,
    rolling: str = "rolling_3",
    *,
    threshold: float = 0.1,
    relative_to: str | float | xr.DataArray | None = "median_sliding",
    ratio: float = 1.0,
    increments: bool | str = False,
    rolling_2: str = "norm",
    length: float | xr.DataArray | None = None,
    strain_rate: float | xr.DataArray | None = None,
) -> xr.DataArray:
    """Classify each contact as predominantly rolling, predominantly sliding or quiescent.

    Parameters
    ----------
    ds : xarray.Dataset
        Output of :func:`fabric.decompose` (``sliding`` and the chosen rolling).
    rolling : {"rolling_3", "rolling_1", "rolling_2"}
        Rolling measure, made a speed as the module docstring says.
    threshold : float
        Quiescence threshold: a contact with ``|rolling| < c`` and ``|sliding| < c`` is
        quiescent, ``c = threshold * characteristic`` (or ``c = threshold`` [m s-1, m for
        increments] with ``relative_to=None``). Default: 10 % of the snapshot's median
        sliding rate.
    relative_to : str, float, DataArray or None
        The characteristic rate (:func:`characteristic_rate`); None: absolute threshold.
    ratio : float
        A non-quiescent contact is rolling if ``|rolling| > ratio |sliding|``, else
        sliding (default 1: whichever is larger).
    increments : bool or {"configuration", "rates"}
        Classify increments over snapshot intervals instead of instantaneous rates
        (:func:`motion_magnitudes`); published results are over strain increments. True
        takes configuration increments where ``ds`` has orientations, the integrated
        rates otherwise; the result's ``over`` attribute says which.
    rolling_2, length
        See :func:`motion_magnitudes`.
    strain_rate : float or DataArray (i, j), optional
        For ``relative_to="strain_rate"``: velocity gradient [s-1] or its scalar size.

    Returns
    -------
    (time, contact) xarray.DataArray of int8
        0 rolling, 1 sliding, 2 quiescent, -1 inactive or undefined; ``flag_values`` and
        ``flag_meanings`` in the attrs; lazy on dask input.

    Examples
    --------
    >>> out = fabric.decompose(ds, motions=["sliding", "rolling_3"])   # doctest: +SKIP
    >>> c = classify(out, threshold=0.1, relative_to="median_sliding")  # doctest: +SKIP
    """
    mags = motion_magnitudes(ds, rolling, increments=increments, rolling_2=rolling_2, length=length)
    r, s = mags["rolling_magnitude"], mags["sliding_magnitude"]
    if relative_to is None:
        cut = xr.DataArray(float(threshold))
        how = f"absolute threshold {threshold} {r.attrs['units']}"
    else:
        char = characteristic_rate(ds, relative_to, magnitudes=mags, strain_rate=strain_rate,
                                   increments=increments)
        cut = threshold * char
        how = f"threshold {threshold} x {relative_to if isinstance(relative_to, str) else 'given rate'}"
    valid = r.notnull() & s.notnull()
    quiet = (r < cut) & (s < cut)
    code = xr.where(r > ratio * s, ROLLING, SLIDING)
    code = xr.where(quiet, QUIESCENT, code)
    code = xr.where(valid, code, UNDEFINED).astype(np.int8)
    code.name = "motion_class"
    code.attrs = {
        "long_name": f"predominant contact motion ({rolling} vs sliding)",
        "units": "1",
        "flag_values": np.array([UNDEFINED, ROLLING, SLIDING, QUIESCENT], np.int8),
        "flag_meanings": "undefined rolling sliding quiescent",
        "rule": f"rolling if |rolling| > {ratio} |sliding|, quiescent if both < c; {how}",
        "rolling_definition": r.attrs["definition"],
        "over": (f"increments between snapshots ({_OVER[r.attrs['increments']]})" if "increments" in r.attrs
                 else "instantaneous rates"),
        "reference": "Kuhn and Bagi (2004); Kuhn and Bagi (2005), eq. 33, 43-45; Iwashita and Oda (1998)",
    }
    return code


# ----------------------------------------------------------------------------- groups
@renamed_arguments(out="ds")
def orientation_groups(
    ds: xr.Dataset,
    bins: int = 6,
    *,
    kind: str = "azimuth",
    plane: tuple[str, str] = ("x", "y"),
    axis: str = "z",
) -> xr.DataArray:
    """Bin each contact by the orientation of its normal (an axial direction).

    Parameters
    ----------
    bins : int
        Number of bins.
    kind : {"azimuth", "polar"}
        ``azimuth``: the angle of the normal's projection onto ``plane`` folded to
        [0, 180) degrees, ``bins`` equal sectors (2D: the normal's own angle).
        ``polar`` (3D): ``|n . axis|`` in ``bins`` equal steps of [0, 1], i.e.
        equal-area bands of the unit sphere.

    Returns
    -------
    (time, contact) xarray.DataArray of int
        Bin codes (-1 where undefined), with attrs ``group_labels`` (bin centres) and
        ``group_name``; pass it to :func:`fractions` as ``by``.
    """
    require(ds, ["normal"], "orientation groups")
    n = ds["normal"]
    if kind == "azimuth":
        a, b = n.sel(i=plane[0], drop=True), n.sel(i=plane[1], drop=True)
        angle = np.mod(np.arctan2(b, a), np.pi)
        x = angle / np.pi
        width = 180.0 / bins
        labels = (np.arange(bins) + 0.5) * width
        name, units = f"normal_azimuth_{plane[0]}{plane[1]}", "degree"
    elif kind == "polar":
        if ds.sizes["i"] == 2:
            raise ValueError("kind='polar' needs a 3D scene")
        x = abs(n.sel(i=axis, drop=True))
        labels = (np.arange(bins) + 0.5) / bins
        name, units = f"normal_abs_cos_{axis}", "1"
    else:
        raise ValueError(f"kind must be 'azimuth' or 'polar', not {kind!r}")
    code = np.floor(x * bins).clip(0, bins - 1)
    code = xr.where(x.notnull() & active_mask(ds), code, -1).astype(np.int64)
    return declared(code, "orientation_group", group_labels=labels, group_name=name, group_units=units)


@renamed_arguments(out="ds")
def particle_pair_groups(ds: xr.Dataset, particle_groups: xr.DataArray) -> xr.DataArray:
    """Label each contact by the (sorted) pair of its particles' groups, ``"a|b"``.

    Parameters
    ----------
    particle_groups : (particle,) xarray.DataArray
        A group label per particle id (coordinate ``particle``), e.g. size classes.

    Returns
    -------
    (contact,) xarray.DataArray of str
        For :func:`fractions` ``by``.
    """
    gp = particle_groups.sel(particle=ds["p"].values).values.astype(str)
    gq = particle_groups.sel(particle=ds["q"].values).values.astype(str)
    label = np.where(gp <= gq, np.char.add(np.char.add(gp, "|"), gq), np.char.add(np.char.add(gq, "|"), gp))
    return declared(xr.DataArray(label, dims="contact"), "particle_groups")


def _group_codes(by, ds):
    """Integer codes (time?, contact), labels, name."""
    if isinstance(by, str):
        by = orientation_groups(ds, kind=by if by in ("azimuth", "polar") else "azimuth")
    if "group_labels" in by.attrs:
        return by, np.asarray(by.attrs["group_labels"]), by.attrs.get("group_name", "group")
    if isinstance(by.data, dask.array.Array):
        raise TypeError("labels in 'by' must be numpy-backed (or codes from orientation_groups)")
    values, codes = np.unique(by.values, return_inverse=True)
    codes = xr.DataArray(codes.reshape(by.shape), dims=by.dims, coords=by.coords)
    return codes, values, by.name or "group"


# ----------------------------------------------------------------------------- fractions
def _weights(ds, weights, like):
    if weights is None:
        return None
    if isinstance(weights, str):
        require(ds, [weights], f"weights={weights!r}")
        w = ds[weights]
        w = norm(w) if "i" in w.dims else w
    else:
        w = weights
    if "time" in w.dims and "time" in like.dims and w.sizes["time"] == like.sizes["time"] + 1:
        # increments: the weight over an interval is the mean of its two ends
        w = _increment(w) / xr.DataArray(np.diff(w["time"].values), dims="time")
    return w


@renamed_arguments(out="ds")
def fractions(
    ds: xr.Dataset,
    rolling: str = "rolling_3",
    *,
    classes: xr.DataArray | None = None,
    weights: str | xr.DataArray | None = None,
    by: str | xr.DataArray | None = None,
    **classify_kwargs: Any,
) -> xr.DataArray:
    """Fractions of rolling, sliding and quiescent contacts, over time.

    Parameters
    ----------
    ds : xarray.Dataset
        Decomposed contacts.
    rolling : str
        Rolling measure for :func:`classify` (ignored with ``classes``).
    classes : (time, contact) DataArray, optional
        Output of :func:`classify`; computed with ``classify_kwargs`` if absent.
    weights : str or DataArray, optional
        Weight of each contact: a variable name (a vector variable is weighted by its
        length, e.g. ``"force_normal"`` [N]) or a DataArray over (time, contact). Default:
        each contact counts once.
    by : str or DataArray, optional
        Group the contacts: ``"azimuth"``/``"polar"`` (normal orientation bins, see
        :func:`orientation_groups`), the output of :func:`orientation_groups` or
        :func:`particle_pair_groups`, or any numpy-backed labels over ``contact`` or
        (time, contact).
    **classify_kwargs
        ``threshold``, ``relative_to``, ``ratio``, ``increments``, ... (:func:`classify`).

    Returns
    -------
    (time, motion[, group]) xarray.DataArray
        Weighted share of each class among the classified contacts (of each group); sums
        to 1 over ``motion`` (NaN for an empty snapshot or group). ``count`` coordinate:
        the total weight per snapshot (and group). Lazy on dask input; one pass.
    """
    if classes is None:
        classes = classify(ds, rolling, **classify_kwargs)
    w = _weights(ds, weights, classes)
    ncls = len(CLASSES)
    if by is None:
        codes, labels, gname = None, None, None
        combined = classes.astype(np.int64)
        nbins = ncls
    else:
        codes, labels, gname = _group_codes(by, ds)
        if "time" in codes.dims and codes.sizes["time"] == classes.sizes.get("time", -1) + 1:
            # orientation at the interval's start for increments
            codes = codes.isel(time=slice(None, -1)).drop_vars("time").assign_coords(time=classes["time"])
        ng = len(labels)
        codes = codes.broadcast_like(classes)
        combined = xr.where((classes >= 0) & (codes >= 0), classes.astype(np.int64) * ng + codes, -1)
        nbins = ncls * ng
    sums = binned_sum(combined, w, nbins, "_bin")
    if by is None:
        sums = sums.rename(_bin="motion")
    else:
        shape = sums.shape[:-1] + (ncls, ng)
        sums = xr.DataArray(
            sums.data.reshape(shape), dims=sums.dims[:-1] + ("motion", gname), coords=sums.coords
        ).assign_coords({gname: labels})
    total = sums.sum("motion")
    frac = safe_divide(sums, total).assign_coords(motion=list(CLASSES))
    frac = frac.assign_coords(count=total.assign_attrs(long_name="total weight of classified contacts"))
    frac.name = "fraction"
    frac.attrs = {
        "units": "1",
        "long_name": "fraction of contacts" + (f" weighted by {weights}" if isinstance(weights, str) else
                                             " (weighted)" if weights is not None else ""),
        **{k: v for k, v in classes.attrs.items() if k in ("rule", "rolling_definition", "over", "reference")},
    }
    return frac


@renamed_arguments(out="ds")
def ratio_distribution(
    ds: xr.Dataset,
    rolling: str = "rolling_3",
    *,
    bins: Sequence[float] | None = None,
    weights: str | xr.DataArray | None = None,
    exclude_quiescent: bool = False,
    **classify_kwargs: Any,
) -> xr.DataArray:
    """Distribution of ``|rolling| / |sliding|`` over the contacts, per snapshot.

    Parameters
    ----------
    bins : sequence of float, optional
        Bin edges of the ratio (default ``logspace(-3, 3, 25)``); ratios outside are
        counted in the first or last bin (0 and inf included).
    weights : str or DataArray, optional
        As in :func:`fractions`.
    exclude_quiescent : bool
        Leave out quiescent contacts (per :func:`classify` with ``classify_kwargs``).
    **classify_kwargs
        ``increments``, ``rolling_2``, ``length`` (and the threshold options).

    Returns
    -------
    (time, ratio) xarray.DataArray
        Fraction of contacts in each bin (sums to 1 per snapshot; NaN if empty);
        coordinates ``ratio`` (geometric bin centre), ``ratio_lower``, ``ratio_upper``.
    """
    edges = np.logspace(-3, 3, 25) if bins is None else np.asarray(bins, float)
    nb = len(edges) - 1
    mag_kw = {k: classify_kwargs[k] for k in ("increments", "rolling_2", "length") if k in classify_kwargs}
    mags = motion_magnitudes(ds, rolling, **mag_kw)
    r, s = mags["rolling_magnitude"], mags["sliding_magnitude"]
    valid = r.notnull() & s.notnull() & ((r > 0) | (s > 0))
    # r / s without a divide warning: inf where s == 0 < r
    ratio = xr.where(s > 0, r / s.where(s > 0), np.inf)

    def digitize(x):
        return np.clip(np.searchsorted(edges, x, side="right") - 1, 0, nb - 1)

    code = xr.apply_ufunc(digitize, ratio.fillna(1.0), dask="parallelized", output_dtypes=[np.int64])
    keep = valid
    if exclude_quiescent:
        keep = keep & (classify(ds, rolling, **classify_kwargs) != QUIESCENT)
    code = xr.where(keep, code, -1)
    w = _weights(ds, weights, code)
    counts = binned_sum(code, w, nb, "ratio")
    total = counts.sum("ratio")
    dist = safe_divide(counts, total)
    centres = np.sqrt(edges[:-1] * edges[1:]) if edges[0] > 0 else 0.5 * (edges[:-1] + edges[1:])
    dist = dist.assign_coords(ratio=("ratio", centres, {"long_name": "|rolling| / |sliding|", "units": "1"}),
                              ratio_lower=("ratio", edges[:-1]), ratio_upper=("ratio", edges[1:]))
    dist.name = "ratio_fraction"
    dist.attrs = {"units": "1", "long_name": f"fraction of contacts by |{rolling}| / |sliding|",
                  "rolling_definition": r.attrs["definition"]}
    return dist
