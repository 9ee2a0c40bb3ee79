"""The direction of rolling in the tangent plane, and orientation distributions.

Rolling directions (unit vectors in the tangent plane of each contact):

``rolling_3``
    Type 3 rolling (Kuhn and Bagi 2005, eq. 44) is a velocity; its direction is
    ``v_roll3 / |v_roll3|``.
``rolling_1``
    Type 1 rolling (eq. 33) is a relative rotation rate about a tangential axis. Its
    direction of *travel* is ``(v_roll1 x n) / |v_roll1 x n|`` (``axis=False``, default):
    for spheres without sliding, eq. 44 gives ``v_roll3 = R* v_roll1 x n`` exactly, so
    the two definitions agree in sign and sense. ``axis=True`` gives the rotation axis
    ``v_roll1 / |v_roll1|`` instead. In 2D ``rolling_1`` is the scalar z rate ``w`` and
    the direction is ``sign(w) t`` with the tangent ``t = e_z x n = (-n_y, n_x)``.

Angles (:func:`angle_to`) are objective scalars: they do not change under a rotation of
the frame applied to the motions and to the reference tensor or direction.

Distributions:

* 2D (or a projection onto a plane): circular histograms, the circular mean and mean
  resultant length, a von Mises fit. Axial data (contact normals, principal axes;
  ``axial=True``) are handled by angle doubling: the statistics of ``2 theta`` are
  computed and the mean direction halved, so the mean resultant length and the
  concentration ``kappa`` refer to the doubled angles (Mardia and Jupp 2000, sec. 9.3).
  Rolling directions are directed data (``axial=False``).
* 3D: the second-order orientation tensor ``<d d>`` and its eigen-decomposition over
  time; spherical histograms on an equal-area grid (equal steps in ``cos theta`` and in
  ``phi``).

References
----------
Kuhn, M.R. and Bagi, K. (2005). Alternative definition of particle rolling in a granular
assembly. Mech. Res. Commun. 32, 463-480.
Mardia, K.V. and Jupp, P.E. (2000). Directional Statistics. Wiley.
Best, D.J. and Fisher, N.I. (1981). The bias of the maximum likelihood estimators of the
von Mises-Fisher concentration parameters. Commun. Stat. B 10, 493-502.
Kanatani, K. (1984). Distribution of directional data and fabric tensors. Int. J. Eng.
Sci. 22, 149-164.
"""

from __future__ import annotations

import warnings

import numpy as np
import xarray as xr

from ..kinematics.vectors import spin_cross
from .reductions import safe_divide
from .common import active_mask, eigh, norm, plain_coords, require, velocity_gradient
from .rolling_sliding import binned_sum
from .._deprecation import outside_stacklevel, renamed_arguments

__all__ = [
    "angle_to",
    "azimuth",
    "circular_histogram",
    "circular_mean",
    "orientation_tensor",
    "principal_axes",
    "rolling_direction",
    "spherical_histogram",
    "velocity_gradient",
    "von_mises_fit",
]

_K = "Kuhn and Bagi (2005)"


def _unit(v: xr.DataArray) -> xr.DataArray:
    """``v / |v|`` over ``i``; NaN where ``|v| = 0`` or NaN (no warning)."""
    length = norm(v)
    return v / length.where(length > 0)


# ----------------------------------------------------------------------------- directions
@renamed_arguments(out="ds")
def rolling_direction(ds: xr.Dataset, rolling: str = "rolling_3", *, axis: bool = False) -> xr.DataArray:
    """Unit direction of rolling in the tangent plane, per contact.

    Parameters
    ----------
    ds : xarray.Dataset
        Output of :func:`fabric.decompose` (with ``normal`` for ``rolling_1``).
    rolling : {"rolling_3", "rolling_1"}
        ``rolling_2`` is three scalars, not a vector, and has no direction.
    axis : bool
        For ``rolling_1`` in 3D: the rotation axis instead of the direction of travel.

    Returns
    -------
    (time, contact, i) xarray.DataArray
        Unit vectors [1]; NaN where inactive or where the rolling rate is zero.
    """
    if rolling == "rolling_2":
        raise ValueError("rolling_2 is three scalars per global axis, not a vector: it has no direction")
    if rolling not in ("rolling_1", "rolling_3"):
        raise ValueError(f"rolling must be 'rolling_1' or 'rolling_3', not {rolling!r}")
    require(ds, [rolling], "rolling_direction")
    v = ds[rolling]
    if rolling == "rolling_1" and not (axis and "i" in v.dims):
        require(ds, ["normal"], "the direction of rolling_1")
        core = [[] if "i" not in v.dims else ["i"], ["i"]]
        v = xr.apply_ufunc(spin_cross, v, ds["normal"], input_core_dims=core, output_core_dims=[["i"]],
                           dask="parallelized", output_dtypes=[v.dtype])
        how = "v_roll1 x n / |v_roll1 x n| (2D: sign(w) e_z x n)"
    elif rolling == "rolling_1":
        how = "rotation axis v_roll1 / |v_roll1|"
    else:
        how = "v_roll3 / |v_roll3|"
    d = _unit(v).where(active_mask(ds))
    d.name = f"{rolling}_direction"
    return d.transpose(*[x for x in ("time", "contact", "i") if x in d.dims], ...).assign_attrs(
        units="1", long_name=f"direction of {rolling.replace('_', ' ')}", definition=how,
        reference=f"{_K}, eq. {'33' if rolling == 'rolling_1' else '44'}",
    )


def principal_axes(tensor: xr.DataArray) -> xr.Dataset:
    """Deprecated: :func:`fabric.analyses.eigh`, whose ``principal`` is numbered from 0.

    The same ``eigenvalue`` and ``eigenvector`` with ``principal = 1 .. d`` (the old
    numbering); warns ``DeprecationWarning``. Removed in the release after next.
    """
    warnings.warn("fabric.analyses.principal_axes is deprecated: use fabric.analyses.eigh (the same eigenvalue "
                  "and eigenvector, with principal numbered from 0)", DeprecationWarning, stacklevel=outside_stacklevel())
    out = eigh(tensor)
    return out.assign_coords(principal=out["principal"] + 1)


def _angle(a: xr.DataArray, b: xr.DataArray, axial: bool) -> xr.DataArray:
    c = (a * b).sum("i", skipna=False).clip(-1.0, 1.0)
    if axial:
        c = abs(c)
    return np.arccos(c)


@renamed_arguments(out="ds")
def angle_to(
    ds: xr.Dataset,
    reference: str | xr.DataArray = "sliding",
    rolling: str = "rolling_3",
    *,
    axial: bool | None = None,
    project: bool | None = None,
) -> xr.DataArray:
    """Angle between the rolling direction and a reference direction, per contact.

    Parameters
    ----------
    ds : xarray.Dataset
        Decomposed contacts.
    reference : "sliding", "strain_rate", or DataArray
        ``"sliding"``: the sliding direction ``sliding / |sliding|`` (eq. 45).
        A tensor (DataArray with dims ``i`` and ``j``, optionally ``time``), e.g. the
        velocity gradient: the principal axes of its symmetric part (the strain rate),
        one angle per axis (dim ``principal``, largest eigenvalue first, i.e. the most
        extensional axis is 1). ``"strain_rate"``: that tensor from the periodic cell
        (:func:`velocity_gradient`). A vector (dim ``i``, optionally ``time``): that
        direction.
    rolling : {"rolling_3", "rolling_1"}
        Rolling measure (:func:`rolling_direction`).
    axial : bool, optional
        Treat the reference as an axis (angle in [0, 90] degrees). Default: False for
        sliding (angle in [0, 180]: 0 is rolling along the sliding, 180 against), True
        for principal axes and given directions.
    project : bool, optional
        Project the reference onto each contact's tangent plane before measuring (default
        True in 3D). In 2D the tangent plane is a line and the projected axis would be
        parallel to the rolling direction, so the default there is False: the in-plane
        angle to the axis itself.

    Returns
    -------
    (time, contact[, principal]) xarray.DataArray
        Angle [rad]; NaN where inactive, where a direction is undefined, or where the
        projected reference vanishes (the axis along the normal).
    """
    d = rolling_direction(ds, rolling)
    planar = ds.sizes["i"] == 2
    if isinstance(reference, str) and reference == "sliding":
        require(ds, ["sliding"], "angle_to('sliding')")
        ang = _angle(d, _unit(ds["sliding"]), bool(axial))
        what = "the sliding direction"
    else:
        if isinstance(reference, str):
            if reference != "strain_rate":
                raise ValueError(f"reference must be 'sliding', 'strain_rate' or a DataArray, not {reference!r}")
            reference = velocity_gradient(ds)
        axial = True if axial is None else axial
        project = (not planar) if project is None else project
        if "j" in reference.dims:
            e = eigh(reference)["eigenvector"]
            what = "the principal axes of the strain rate"
        elif "i" in reference.dims:
            e = reference
            what = "the given direction"
        else:
            raise ValueError("a reference DataArray needs dim 'i' (a direction) or 'i' and 'j' (a tensor)")
        if project:
            n = ds["normal"]
            e = e - (e * n).sum("i") * n
        ang = _angle(d, _unit(e), axial)
    ang = ang.where(active_mask(ds))
    ang.name = f"angle_{rolling}_to_reference"
    return ang.assign_attrs(units="rad", long_name=f"angle between the {rolling.replace('_', ' ')} direction and {what}",
                            axial=int(bool(axial)))


# ----------------------------------------------------------------------------- circular
def azimuth(vectors: xr.DataArray, plane: tuple[str, str] = ("x", "y")) -> xr.DataArray:
    """Angle of each vector's projection onto ``plane``, ``atan2(v_b, v_a)`` in (-pi, pi] [rad]."""
    a, b = vectors.sel(i=plane[0], drop=True), vectors.sel(i=plane[1], drop=True)
    ok = ((a != 0) | (b != 0)) & a.notnull() & b.notnull()
    ang = np.arctan2(b, a).where(ok)
    return ang.assign_attrs(units="rad", long_name=f"azimuth in the {plane[0]}-{plane[1]} plane")


def _as_angles(data, plane):
    return azimuth(data, plane) if "i" in data.dims else data


@renamed_arguments(data="directions")
def circular_histogram(
    directions: xr.DataArray,
    bins: int = 36,
    *,
    axial: bool = False,
    weights: xr.DataArray | None = None,
    plane: tuple[str, str] = ("x", "y"),
    normalize: bool = True,
) -> xr.DataArray:
    """Circular histogram of angles (or of vectors' azimuths), per snapshot.

    Parameters
    ----------
    directions : (time, contact) angles [rad] or (time, contact, i) vectors
        Vectors are reduced to their azimuth in ``plane``.
    bins : int
        Equal sectors of [-pi, pi).
    axial : bool
        Axial data: each datum counts half at ``theta`` and half at ``theta + pi``, so
        the histogram is centrally symmetric (as a rose of contact normals should be).
    weights : (time, contact) DataArray, optional
    normalize : bool
        Fractions (sum 1 per snapshot; NaN if empty) or raw (weighted) counts.

    Returns
    -------
    (time, angle) xarray.DataArray
        ``angle`` is the sector centre [rad]; ``angle_lower``/``angle_upper`` the edges.
    """
    theta = _as_angles(directions, plane)
    width = 2 * np.pi / bins

    def code_of(t):
        return xr.where(t.notnull(), np.floor((np.mod(t + np.pi, 2 * np.pi)) / width).clip(0, bins - 1), -1).astype(np.int64)

    w = weights
    counts = binned_sum(code_of(theta), w, bins, "angle")
    if axial:
        counts = 0.5 * (counts + binned_sum(code_of(theta + np.pi), w, bins, "angle"))
    if normalize:
        counts = safe_divide(counts, counts.sum("angle"))
    lower = -np.pi + width * np.arange(bins)
    counts = counts.assign_coords(
        angle=("angle", lower + 0.5 * width, {"units": "rad", "long_name": "sector centre"}),
        angle_lower=("angle", lower), angle_upper=("angle", lower + width),
    )
    counts.name = "circular_histogram"
    return counts.assign_attrs(units="1" if normalize else "", axial=int(axial),
                               long_name="fraction per sector" if normalize else "count per sector")


@renamed_arguments(data="directions")
def circular_mean(
    directions: xr.DataArray,
    *,
    axial: bool = False,
    weights: xr.DataArray | None = None,
    plane: tuple[str, str] = ("x", "y"),
    dim: str = "contact",
) -> xr.Dataset:
    """Circular mean direction and mean resultant length over ``dim``.

    Parameters
    ----------
    directions : angles [rad] or vectors (dim ``i``; their azimuth in ``plane``)
    axial : bool
        Angle doubling: statistics of ``2 theta``, the mean direction halved (in
        (-pi/2, pi/2]); the resultant length is that of the doubled angles.
    weights : DataArray, optional

    Returns
    -------
    xarray.Dataset
        ``mean_direction`` [rad], ``resultant_length`` ``R`` in [0, 1] [1] and ``count``
        (the total weight); NaN where there are no data. Lazy on dask input.

    Notes
    -----
    .. math:: \\bar C = \\langle \\cos m\\theta \\rangle, \\; \\bar S = \\langle \\sin m\\theta \\rangle,
              \\; R = (\\bar C^2 + \\bar S^2)^{1/2}, \\; \\bar\\theta = \\operatorname{atan2}(\\bar S, \\bar C)/m

    with ``m = 2`` for axial data (Mardia and Jupp 2000, sec. 2.2 and 9.3).
    """
    theta = _as_angles(directions, plane)
    m = 2.0 if axial else 1.0
    ok = theta.notnull()
    w = xr.ones_like(theta) if weights is None else weights.where(ok, 0.0)
    w = w.where(ok, 0.0)
    total = w.sum(dim)
    c = safe_divide((w * np.cos(m * theta)).sum(dim), total)
    s = safe_divide((w * np.sin(m * theta)).sum(dim), total)
    r = np.sqrt(c * c + s * s)
    mean = np.arctan2(s, c) / m
    return xr.Dataset({
        "mean_direction": mean.where(r > 0).assign_attrs(units="rad", long_name="circular mean direction"),
        "resultant_length": r.assign_attrs(units="1", long_name="mean resultant length" + (" (doubled angles)" if axial else "")),
        "count": total.assign_attrs(units="1", long_name="number (total weight) of directions"),
    }, attrs={"axial": int(axial), "reference": "Mardia and Jupp (2000), sec. 2.2, 9.3"})


def _a1inv(r):
    """Inverse of A1(k) = I1(k)/I0(k): the von Mises MLE of kappa from R (Best & Fisher start, Newton)."""
    from scipy.special import i0e, i1e

    r = np.asarray(r, dtype=float)
    with np.errstate(all="ignore"):
        k = np.where(r < 0.53, 2 * r + r**3 + 5 * r**5 / 6,
                     np.where(r < 0.85, -0.4 + 1.39 * r + 0.43 / (1 - r), 1 / (r**3 - 4 * r**2 + 3 * r)))
        for _ in range(6):
            a = i1e(k) / i0e(k)
            deriv = 1 - a / k - a * a
            step = np.where((k > 0) & (deriv > 0), (a - r) / deriv, 0.0)
            k = np.maximum(k - step, 0.0)
        k = np.where(r >= 1, np.inf, np.where(r <= 0, 0.0, k))
    return np.where(np.isnan(r), np.nan, k)


@renamed_arguments(data="directions")
def von_mises_fit(
    directions: xr.DataArray,
    *,
    axial: bool = False,
    weights: xr.DataArray | None = None,
    plane: tuple[str, str] = ("x", "y"),
    method: str = "moments",
) -> xr.Dataset:
    """Fit a von Mises distribution to angles, per snapshot.

    Parameters
    ----------
    directions : angles [rad] or vectors (their azimuth in ``plane``), dims (time, contact[, i])
    axial : bool
        Fit the doubled angles ``2 theta`` (a bimodal axial von Mises); ``mu`` is halved,
        ``kappa`` is the concentration of the doubled angles.
    method : {"moments", "mle"}
        ``moments``: ``mu`` the circular mean and ``kappa = A1^-1(R)`` with
        ``A1 = I1/I0``, which is also the maximum-likelihood estimate (Mardia and Jupp
        2000, sec. 5.3.1); lazy and one pass. ``mle``: ``scipy.stats.vonmises.fit``
        (``fscale=1``) per snapshot, unweighted; needs ``contact`` in one chunk.

    Returns
    -------
    xarray.Dataset
        ``mu`` [rad], ``kappa`` [1], ``resultant_length`` [1], per snapshot.
    """
    if method == "moments":
        cm = circular_mean(directions, axial=axial, weights=weights, plane=plane)
        kappa = xr.apply_ufunc(_a1inv, cm["resultant_length"], dask="parallelized", output_dtypes=[float])
        mu = cm["mean_direction"]
    elif method == "mle":
        from scipy import stats

        theta = _as_angles(directions, plane)
        m = 2.0 if axial else 1.0

        def fit(row):
            x = row[np.isfinite(row)]
            if x.size < 2:
                return np.array([np.nan, np.nan])
            # wrap the doubled angles back to (-pi, pi]: scipy's fit expects that support
            x = np.angle(np.exp(1j * m * x))
            kap, loc, _ = stats.vonmises.fit(x, fscale=1)
            return np.array([loc / m, kap])

        def fit_all(a):
            return np.apply_along_axis(fit, -1, a) if a.shape[-1] else np.full(a.shape[:-1] + (2,), np.nan)

        th = theta.chunk({"contact": -1}) if theta.chunks else theta
        res = xr.apply_ufunc(fit_all, th, input_core_dims=[["contact"]], output_core_dims=[["_p"]],
                             dask="parallelized", output_dtypes=[float],
                             dask_gufunc_kwargs={"output_sizes": {"_p": 2}})
        mu, kappa = res.isel(_p=0, drop=True), res.isel(_p=1, drop=True)
        cm = circular_mean(theta, axial=axial)
    else:
        raise ValueError(f"method must be 'moments' or 'mle', not {method!r}")
    return xr.Dataset({
        "mu": mu.assign_attrs(units="rad", long_name="von Mises mean direction"),
        "kappa": kappa.assign_attrs(units="1", long_name="von Mises concentration" + (" (doubled angles)" if axial else "")),
        "resultant_length": cm["resultant_length"],
    }, attrs={"axial": int(axial), "method": method, "reference": "Mardia and Jupp (2000), sec. 5.3"})


# ----------------------------------------------------------------------------- 3D
def orientation_tensor(
    vectors: xr.DataArray,
    *,
    weights: xr.DataArray | None = None,
    dim: str = "contact",
) -> xr.DataArray:
    """Second-order orientation tensor ``<d_i d_j>`` of unit vectors over ``dim``.

    Parameters
    ----------
    vectors : (time, contact, i) xarray.DataArray
        Directions (normalised here); NaN entries (inactive, undefined) are left out.
    weights : (time, contact) DataArray, optional

    Returns
    -------
    (time, i, j) xarray.DataArray
        Symmetric, trace 1 [1]; NaN for an empty snapshot; lazy on dask input. With
        :func:`principal_axes` its eigen-decomposition over time (Kanatani 1984).
    """
    d = _unit(vectors)
    ok = d.notnull().all("i")
    d = d.where(ok, 0.0)
    w = ok.astype(float) if weights is None else weights.where(ok, 0.0)
    dj = d.rename(i="j")
    total = w.sum(dim)
    t = safe_divide((w * d * dj).sum(dim), total)
    t = t.transpose(*[x for x in t.dims if x not in ("i", "j")], "i", "j")
    t.name = "orientation_tensor"
    return t.assign_attrs(units="1", long_name="orientation tensor <d d>", reference="Kanatani (1984)")


def spherical_histogram(
    vectors: xr.DataArray,
    n_polar: int = 10,
    n_azimuth: int = 24,
    *,
    axial: bool = False,
    weights: xr.DataArray | None = None,
    normalize: bool = True,
) -> xr.DataArray:
    """Histogram of 3D directions on an equal-area grid, per snapshot.

    The cells are equal steps of ``cos theta`` (polar angle from +z) and of ``phi``
    (azimuth from +x): every cell has the solid angle ``4 pi / (n_polar n_azimuth)``
    (``2 pi / ...`` for axial data), Archimedes' hat-box theorem.

    Parameters
    ----------
    vectors : (time, contact, i) DataArray with ``i = x, y, z``
    n_polar, n_azimuth : int
        Number of steps in ``cos theta`` and in ``phi``.
    axial : bool
        Fold each direction into the upper hemisphere ``z >= 0`` (``d`` and ``-d`` the
        same); ``cos theta`` then spans [0, 1].
    normalize : bool
        Fractions (sum 1 per snapshot) or raw (weighted) counts.

    Returns
    -------
    (time, cos_theta, phi) xarray.DataArray
        Coordinates are the cell centres, with ``*_lower``/``*_upper`` edges; attr
        ``cell_solid_angle`` [sr]. Divide by it for a density per steradian.
    """
    if vectors.sizes["i"] != 3:
        raise ValueError("spherical_histogram needs 3D vectors (i = x, y, z); use circular_histogram in 2D")
    d = _unit(vectors)
    if axial:
        flip = xr.where(d.sel(i="z") < 0, -1.0, 1.0)
        d = d * flip
    z = d.sel(i="z", drop=True)
    phi = np.arctan2(d.sel(i="y", drop=True), d.sel(i="x", drop=True))
    lo = 0.0 if axial else -1.0
    cz = np.floor((z - lo) / (1.0 - lo) * n_polar).clip(0, n_polar - 1)
    cp = np.floor(np.mod(phi + np.pi, 2 * np.pi) / (2 * np.pi) * n_azimuth).clip(0, n_azimuth - 1)
    code = xr.where(z.notnull() & phi.notnull(), cz * n_azimuth + cp, -1).astype(np.int64)
    counts = binned_sum(code, weights, n_polar * n_azimuth, "_cell")
    if normalize:
        counts = safe_divide(counts, counts.sum("_cell"))
    dims = counts.dims[:-1] + ("cos_theta", "phi")
    counts = xr.DataArray(counts.data.reshape(counts.shape[:-1] + (n_polar, n_azimuth)), dims=dims,
                          coords=plain_coords(counts, "_cell"))
    ze = np.linspace(lo, 1.0, n_polar + 1)
    pe = np.linspace(-np.pi, np.pi, n_azimuth + 1)
    counts = counts.assign_coords(
        cos_theta=("cos_theta", 0.5 * (ze[:-1] + ze[1:]), {"units": "1", "long_name": "cos of the polar angle from +z"}),
        cos_theta_lower=("cos_theta", ze[:-1]), cos_theta_upper=("cos_theta", ze[1:]),
        phi=("phi", 0.5 * (pe[:-1] + pe[1:]), {"units": "rad", "long_name": "azimuth from +x"}),
        phi_lower=("phi", pe[:-1]), phi_upper=("phi", pe[1:]),
    )
    counts.name = "spherical_histogram"
    return counts.assign_attrs(
        units="1" if normalize else "", axial=int(axial),
        cell_solid_angle=(2 * np.pi if axial else 4 * np.pi) / (n_polar * n_azimuth),
        long_name="fraction per equal-area cell" if normalize else "count per equal-area cell",
    )
