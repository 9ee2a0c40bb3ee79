"""Shear bands: the centre and width of one band per snapshot, from a fitted 1D profile.

Given a profile across the band (dims ``(time, y)``, or any dims with the one named by
``dim``), each snapshot's profile is fitted by least squares (:func:`scipy.optimize.curve_fit`)
with one of two models of a single band:

- ``kind="velocity"`` (the velocity along the shear direction, or a displacement): an error
  function, the profile Fenistein & van Hecke (2003, Nature 425) found for split-bottom cells,

  .. math:: v(y) = v_0 + \\Delta v \\, \\Phi\\!\\left(\\frac{y - y_c}{w}\\right),
            \\qquad \\Phi(s) = \\tfrac12 \\left(1 + \\operatorname{erf}(s/\\sqrt2)\\right);

- ``kind="rate"`` (a rate density that peaks in the band: the shear rate, a coarse-grained
  sliding or rolling rate): a Gaussian on a constant background,

  .. math:: r(y) = r_0 + A \\exp\\!\\left(-\\frac{(y - y_c)^2}{2 w^2}\\right), \\qquad A > 0.

The derivative of the first is the second, so both give the same band:
**centre** :math:`y_c` and **width** :math:`w`, *the standard deviation of the Gaussian rate
profile* (68 % of the shear between :math:`y_c \\pm w`, 95 % within :math:`\\pm 2w`;
Fenistein and van Hecke's :math:`W` in :math:`\\tfrac12 + \\tfrac12\\operatorname{erf}((r -
R_c)/W)` is :math:`\\sqrt2\\,w`; the full width at half maximum of the rate is
:math:`2\\sqrt{2\\ln2}\\,w \\approx 2.355\\,w`).

What it assumes: **one band**, straight and parallel to the other dims (the profile has
been averaged over them: the scene is homogeneous along the band); the profile's points
carry independent errors. Their standard deviations may be given (``sigma``, e.g. the
standard errors of binned means); otherwise they are taken as equal and estimated from the
fit's residuals. The uncertainties returned are the standard errors of the fit's covariance
(curve_fit's ``pcov``, scaled by the residuals when ``sigma`` is not given): about 68 % of
:math:`y_c \\pm` ``centre_error`` cover the true centre, 95 % within 1.96 errors, when the
model holds and the noise is independent (tested on constructed profiles). Correlated
noise, as neighbouring bins of a smoothing kernel have, makes them too small.

A band is reported only where the data say there is one, by the Bayesian information
criterion (BIC, :math:`n \\ln(\\mathrm{RSS}/n) + k \\ln n`, or :math:`\\chi^2 + k\\ln n` with
``sigma``): the one-band model must beat both a constant and a straight line (homogeneous
shear) by more than ``evidence`` (default 10: "very strong" on Kass & Raftery's scale), its
centre must lie inside the profile and :math:`4w` within its span. Where a model of two
bands (two steps, or two peaks, separated by more than twice the sum of their widths, each
of at least a quarter of the larger one's amplitude) beats it by ``evidence`` too, the
snapshot has two bands (that model is tried where the one-band residuals run in fewer
sign runs than noise would: a Wald-Wolfowitz runs test at 1 %). Otherwise (``errors="raise"``, default) a
:class:`fabric.errors.BandError` names the snapshot and what was found; with
``errors="nan"`` its values are NaN and ``verdict`` says why. A band narrower than half
the spacing of the profile's points is ``"unresolved"``: its width is NaN and its centre's
error at least the spacing over :math:`\\sqrt{12}` (the step lies anywhere between two points).
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import xarray as xr
from scipy.optimize import OptimizeWarning, curve_fit
from scipy.special import ndtr

from ..errors import BandError
from .outputs import ANALYSES, declared

__all__ = ["shear_band", "fit_band", "VERDICTS", "FIT_FIELDS"]

#: Values of ``verdict``: what a snapshot's profile holds.
VERDICTS = ("one_band", "no_band", "two_bands", "too_few_points", "unresolved")

#: The last axis of :func:`fit_band`'s result, in order: the outputs of :func:`shear_band` as
#: declared in :data:`fabric.analyses.outputs.ANALYSES`.
FIT_FIELDS = tuple(o.name for o in ANALYSES["shear_band"])

_MIN_POINTS = 8  # four parameters and enough residual degrees of freedom to estimate the noise


def _erf_step(y, baseline, amplitude, centre, width):
    return baseline + amplitude * ndtr((y - centre) / width)


def _gauss_peak(y, baseline, amplitude, centre, width):
    return baseline + amplitude * np.exp(-0.5 * ((y - centre) / width) ** 2)


def _erf_step_jac(y, baseline, amplitude, centre, width):
    s = (y - centre) / width
    out = np.empty(y.shape + (4,))
    out[:, 0] = 1.0
    out[:, 1] = ndtr(s)
    out[:, 2] = -amplitude / width / np.sqrt(2 * np.pi) * np.exp(-0.5 * s ** 2)
    out[:, 3] = out[:, 2] * s
    return out


def _gauss_peak_jac(y, baseline, amplitude, centre, width):
    s = (y - centre) / width
    out = np.empty(y.shape + (4,))
    out[:, 0] = 1.0
    out[:, 1] = np.exp(-0.5 * s ** 2)
    out[:, 2] = amplitude / width * out[:, 1] * s
    out[:, 3] = out[:, 2] * s
    return out


def _two(model, jac):
    def both(y, baseline, a1, c1, w1, a2, c2, w2):
        return model(y, baseline, a1, c1, w1) + model(y, 0.0, a2, c2, w2)

    def both_jac(y, baseline, a1, c1, w1, a2, c2, w2):
        return np.concatenate([jac(y, baseline, a1, c1, w1), jac(y, 0.0, a2, c2, w2)[:, 1:]], -1)
    return both, both_jac


_MODELS = {"velocity": (_erf_step, _erf_step_jac), "rate": (_gauss_peak, _gauss_peak_jac)}
_TWO = {kind: _two(*pair) for kind, pair in _MODELS.items()}


def _bic(residual, sigma, k):
    n = residual.size
    if sigma is not None:
        return float(np.sum((residual / sigma) ** 2) + k * np.log(n))
    # floored (the data are scaled to order one) so that an exact fit stays finite
    rss = max(float(np.sum(residual ** 2)), n * 1e-28)
    return n * np.log(rss / n) + k * np.log(n)


def _fit(model, y, v, sigma, p0):
    """``(params, covariance, residual)``, or None where the fit fails. ``model`` is the
    pair (function, its Jacobian). Levenberg-Marquardt without bounds (10x faster than
    bounded trust-region fits here); the widths enter the models squared or divided by, and
    are made positive after."""
    function, jac = model
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OptimizeWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            p, cov = curve_fit(function, y, v, p0=p0, sigma=sigma, absolute_sigma=sigma is not None, jac=jac,
                               maxfev=400)
        except (RuntimeError, ValueError):
            return None
    if not np.all(np.isfinite(cov)):
        return None
    return p, cov, v - function(y, *p)


def _guess(kind, t, u, su=None):
    """Starting values ``(baseline, amplitude, centre, width)``: the best of a grid of centres
    and widths (``t`` scaled to 0..1), baseline and amplitude solved linearly at each (the
    models are linear in them), so that the fit starts in the right valley."""
    centres = np.linspace(0.0, 1.0, 41)[:, None, None]
    widths = np.geomspace(0.01, 0.25, 12)[None, :, None]
    s = (t - centres) / widths
    basis = ndtr(s) if kind == "velocity" else np.exp(-0.5 * s ** 2)
    weight = np.ones_like(t) if su is None else su ** -2.0
    weight = weight / weight.sum()
    mean_f, mean_u = np.sum(weight * basis, -1), np.sum(weight * u)
    var_f = np.sum(weight * (basis - mean_f[..., None]) ** 2, -1)
    cov_fu = np.sum(weight * (basis - mean_f[..., None]) * (u - mean_u), -1)
    amplitude = np.where(var_f > 1e-12, cov_fu / np.where(var_f > 1e-12, var_f, 1.0), 0.0)
    if kind == "rate":
        amplitude = np.clip(amplitude, 0.0, None)
    baseline = mean_u - amplitude * mean_f
    rss = np.sum(weight * (u - baseline[..., None] - amplitude[..., None] * basis) ** 2, -1)
    k, j = np.unravel_index(np.argmin(rss), rss.shape)
    return baseline[k, j], amplitude[k, j], centres[k, 0, 0], widths[0, j, 0]


def _peaks(kind, y, v, count=2):
    """Positions of the ``count`` largest local maxima of the profile's rate (the smoothed
    slope of a velocity profile, its size; a rate profile itself)."""
    g = np.abs(np.gradient(v, y)) if kind == "velocity" else v - np.min(v)
    g = np.convolve(g, np.ones(3) / 3, mode="same")
    top = [k for k in range(1, g.size - 1) if g[k] >= g[k - 1] and g[k] >= g[k + 1]]
    top = sorted(top, key=lambda k: -g[k])[:count]
    return y[top]


def fit_band(y, values, sigma=None, *, kind: str = "velocity", evidence: float = 10.0, min_amplitude: float = 0.0,
             errors: str = "raise", labels=None) -> np.ndarray:
    """Fit one band to each profile of ``values`` (the kernel of :func:`shear_band`).

    Parameters
    ----------
    y : (n,) array_like
        Positions across the band, increasing [any length unit].
    values : (..., n) array_like
        The profiles; NaN points are left out.
    sigma : (..., n) array_like, optional
        Standard deviations of ``values`` (absolute); default: equal, from the residuals.
    kind : {"velocity", "rate"}
        Error-function step or Gaussian peak (module docstring).
    evidence : float
        BIC difference that a model must win by.
    min_amplitude : float
        The smallest velocity jump (or peak rate) that counts as a band [units of ``values``].
    errors : {"raise", "nan"}
        What a profile without exactly one band gives.
    labels : (...) array_like, optional
        A label per profile for the error messages (e.g. its time).

    Returns
    -------
    (..., 9) float64 ndarray
        Along the last axis :data:`FIT_FIELDS`: centre, its standard error, width (the
        Gaussian's standard deviation), its error [units of ``y``], amplitude (velocity jump or
        peak rate above the background), its error, baseline [units of ``values``], the BIC
        margin of one band over the better of a constant and a line, and the verdict (index
        into :data:`VERDICTS`).

    Raises
    ------
    BandError
        With ``errors="raise"``, for the first profile without exactly one band.
    """
    if kind not in _MODELS:
        raise ValueError(f"kind={kind!r}: expected 'velocity' (error-function step) or 'rate' (Gaussian peak)")
    if errors not in ("raise", "nan"):
        raise ValueError(f"errors={errors!r}: expected 'raise' or 'nan'")
    y = np.asarray(y, dtype=float)
    values = np.asarray(values, dtype=float)
    if y.ndim != 1 or values.shape[-1:] != y.shape:
        raise ValueError(f"fit_band: values of shape {values.shape} do not end with the {y.size} positions of y")
    if y.size > 1 and not np.all(np.diff(y) > 0):
        raise ValueError("fit_band: the positions y must increase strictly")
    sig = None if sigma is None else np.broadcast_to(np.asarray(sigma, dtype=float), values.shape)
    lead = values.shape[:-1]
    out = np.full(lead + (len(FIT_FIELDS),), np.nan)
    for index in np.ndindex(*lead):
        result, verdict, why = _fit_one(kind, y, values[index], None if sig is None else sig[index], evidence,
                                        min_amplitude)
        out[index] = result
        out[index + (-1,)] = VERDICTS.index(verdict)
        if verdict not in ("one_band", "unresolved") and errors == "raise":
            label = index if labels is None else np.asarray(labels)[index]
            raise BandError(f"profile {label}: {why} (kind={kind!r}; errors='nan' gives NaN for such "
                            "snapshots, with the reason in 'verdict')")
    return out


def _fit_one(kind, y, v, sigma, evidence, min_amplitude):
    """``(fields, verdict, why)`` for one profile."""
    nan = np.full(len(FIT_FIELDS), np.nan)
    keep = np.isfinite(v) if sigma is None else np.isfinite(v) & np.isfinite(sigma) & (sigma > 0)
    y, v = y[keep], v[keep]
    sigma = None if sigma is None else sigma[keep]
    if y.size < _MIN_POINTS:
        return nan, "too_few_points", f"{y.size} finite points, at least {_MIN_POINTS} needed"
    # fit in units of the span and of the profile's range: the problem is then of order one
    y0, span = y[0], y[-1] - y[0]
    mid, scale = np.mean(v), np.ptp(v)
    scale = scale if scale > 0 else max(abs(mid), 1.0)
    t, u = (y - y0) / span, (v - mid) / scale
    su = None if sigma is None else sigma / scale
    model = _MODELS[kind]
    line = np.polyfit(t, u, 1, w=None if su is None else 1 / su)
    bic_line = _bic(u - np.polyval(line, t), su, 2)
    bic_const = _bic(u - (np.mean(u) if su is None else np.average(u, weights=su ** -2.0)), su, 1)
    simpler = min(bic_const, bic_line)
    guess = np.array(_guess(kind, t, u, su))
    one = _fit(model, t, u, su, guess)
    if one is None:  # no single band fits; two still may
        p, err, bic_one = guess, np.full(4, np.nan), np.inf
    else:
        p, cov, residual = one
        p[3] = abs(p[3])
        bic_one = _bic(residual, su, 4)
        err = np.sqrt(np.clip(np.diag(cov), 0, None))
    margin = simpler - bic_one
    fields = np.array([y0 + span * p[2], span * err[2], span * p[3], span * err[3], scale * p[1],
                       scale * err[1], mid + scale * p[0], margin, np.nan])
    # a second band leaves the one-band residuals in long runs of one sign; where they are
    # not (runs test), the seven-parameter fit is not tried
    two = _best_two(kind, t, u, su, p) if one is None or _few_runs(residual) else None
    if two is not None:
        q, residual2 = two
        (a1, c1, w1), (a2, c2, w2) = q[1:4], q[4:7]
        apart = abs(c2 - c1) > 2 * (w1 + w2)
        both = min(abs(a1), abs(a2)) >= 0.25 * max(abs(a1), abs(a2))
        inside = all(0 <= c <= 1 for c in (c1, c2))
        large = scale * min(abs(a1), abs(a2)) >= min_amplitude
        if apart and both and inside and large and _bic(residual2, su, 7) < min(bic_one, simpler) - evidence:
            return _with_nan(fields), "two_bands", (
                f"two bands, at {y0 + span * c1:.6g} and {y0 + span * c2:.6g} (widths {span * w1:.3g}, "
                f"{span * w2:.3g}; amplitudes {scale * a1:.3g}, {scale * a2:.3g})")
    if one is None:
        return _with_nan(fields), "no_band", "no band: no single band fits (the fit did not converge)"
    if margin <= evidence:
        return _with_nan(fields), "no_band", (f"no band: a constant or a straight line (homogeneous shear) fits "
                                              f"as well (BIC margin of one band {margin:.3g} <= evidence "
                                              f"{evidence:g})")
    if abs(fields[4]) < min_amplitude:
        return _with_nan(fields), "no_band", (f"no band: the fitted {'jump' if kind == 'velocity' else 'peak'} "
                                              f"{fields[4]:.3g} is below min_amplitude {min_amplitude:g}")
    if kind == "rate" and p[1] <= 0:
        return _with_nan(fields), "no_band", "no band: the fitted peak is a dip (negative amplitude)"
    if not (0 <= p[2] <= 1) or 4 * p[3] > 1:
        return _with_nan(fields), "no_band", (
            f"no band inside the profile: centre {fields[0]:.6g}, width {fields[2]:.6g} for positions "
            f"{y[0]:.6g} to {y[-1]:.6g} (needs the centre inside and 4 widths within the span)")
    gap = np.diff(y)[min(max(np.searchsorted(y, fields[0]) - 1, 0), y.size - 2)]
    if fields[2] < gap / 2:
        # the whole step lies between two neighbouring points: its width is not measured, and
        # the centre is anywhere between them (the standard deviation of a uniform position)
        fields[[2, 3]] = np.nan
        fields[1] = max(fields[1], gap / np.sqrt(12)) if np.isfinite(fields[1]) else gap / np.sqrt(12)
        return fields, "unresolved", ""
    return fields, "one_band", ""


def _few_runs(residual, z=-2.33):
    """Whether the residuals' signs form fewer runs than independent noise would, at the 1 %
    level (Wald-Wolfowitz runs test, normal approximation)."""
    positive = residual > 0
    n1, n2 = int(positive.sum()), int((~positive).sum())
    if n1 == 0 or n2 == 0:
        return True
    runs = 1 + int(np.count_nonzero(positive[1:] != positive[:-1]))
    n = n1 + n2
    mean = 2.0 * n1 * n2 / n + 1
    variance = (mean - 1) * (mean - 2) / (n - 1)
    return variance <= 0 or (runs - mean) / np.sqrt(variance) < z


def _with_nan(fields):
    """The diagnostics kept (BIC margin), the band's values NaN."""
    out = np.full_like(fields, np.nan)
    out[FIT_FIELDS.index("delta_bic")] = fields[FIT_FIELDS.index("delta_bic")]
    return out


def _best_two(kind, t, u, su, one):
    """The best two-band fit ``(params, residual)`` from a few starts, or None: the one band
    with a second at the largest other peak of the rate, and pairs of the largest peaks."""
    model = _TWO[kind]
    base, amp, centre, width = one
    peaks = _peaks(kind, t, u)
    w0 = 0.05
    starts = [(base, amp / 2, centre, width, amp / 2, c, w0) for c in peaks if abs(c - centre) > 2 * width]
    for c1, c2 in itertools.combinations(peaks, 2):
        starts.append((base, amp / 2, c1, w0, amp / 2, c2, w0))
        if kind == "velocity":  # a plug: up, then down
            starts.append((base, amp, c1, w0, -amp, c2, w0))
    best = None
    for start in starts:
        found = _fit(model, t, u, su, start)
        if found is not None and (best is None or np.sum(found[2] ** 2) < np.sum(best[1] ** 2)):
            best = (found[0], found[2])
    if best is not None:
        best[0][[3, 6]] = np.abs(best[0][[3, 6]])
    return best


def shear_band(profile: xr.DataArray, dim: str = "y", *, kind: str = "velocity", sigma: xr.DataArray | None = None,
               evidence: float = 10.0, min_amplitude: float = 0.0, errors: str = "raise") -> xr.Dataset:
    """The centre and width of the shear band in each profile, with their standard errors.

    Parameters
    ----------
    profile : xarray.DataArray, dims ``(..., dim)``
        Profiles across the band, e.g. ``(time, y)``: the velocity along the shear direction
        (``kind="velocity"``) or a rate density that peaks in the band (``kind="rate"``);
        ``dim`` must have increasing coordinate values [m or any length unit]. NaN points
        (bins without particles or contacts) are left out. Lazy on dask input (``dim`` in one
        chunk).
    dim : str
        The dim across the band.
    kind : {"velocity", "rate"}
        Error-function profile or Gaussian peak (module docstring for the models).
    sigma : xarray.DataArray, optional
        Standard deviations of ``profile``'s points (same dims, or broadcastable), e.g. the
        standard errors of binned means; default: equal, estimated from the residuals.
    evidence : float
        BIC margin by which one band must beat a constant and a line, and two bands must beat
        one, to be reported.
    min_amplitude : float
        The smallest velocity jump (or peak rate) that counts as a band [units of ``profile``]:
        set it from the scene (e.g. a tenth of the wall's speed) where the profile's noise is
        correlated and tiny motions would otherwise be significant (grains at rest).
    errors : {"raise", "nan"}
        A profile without exactly one band raises :class:`fabric.errors.BandError` (naming
        its coordinates), or gives NaN with ``verdict`` saying why.

    Returns
    -------
    xarray.Dataset, dims those of ``profile`` without ``dim``
        ``centre`` and ``width`` (the standard deviation of the Gaussian rate profile: 68 % of
        the shear within centre +- width; full width at half maximum 2.355 width) with
        ``centre_error`` and ``width_error`` (standard errors) [units of ``dim``];
        ``amplitude`` (velocity jump across the band, or peak rate above background),
        ``amplitude_error`` and ``baseline`` [units of ``profile``]; ``delta_bic`` (the BIC
        margin of one band over the better of a constant and a line); ``verdict`` (int, index
        into :data:`VERDICTS`, with CF ``flag_values``/``flag_meanings``).

    Raises
    ------
    BandError
        (a ValueError) with ``errors="raise"`` where a profile has no band or two.
    fabric.errors.ContractError
        If ``dim`` is not a dim of ``profile`` or has no increasing coordinate.

    Examples
    --------
    >>> import numpy as np, xarray as xr, fabric
    >>> from scipy.special import ndtr
    >>> y = np.linspace(0.0, 0.04, 41)                      # m, across a 40 mm gap
    >>> v = 0.03 * ndtr((y - 0.02) / 0.003)                 # m s-1: a band at 20 mm, w = 3 mm
    >>> band = fabric.analyses.shear_band(xr.DataArray(v[None], dims=("time", "y"), coords={"y": y}))
    >>> round(float(band.centre[0]), 6), round(float(band.width[0]), 6)
    (0.02, 0.003)
    """
    from ..errors import ContractError

    if dim not in profile.dims:
        raise ContractError(f"shear_band: dim {dim!r} is not a dim of the profile (dims {profile.dims})")
    if dim not in profile.coords:
        raise ContractError(f"shear_band: the profile has no coordinate {dim!r} (the positions across the band)")
    y = profile[dim].values
    lead = [d for d in profile.dims if d != dim]
    labels = xr.DataArray(np.empty(tuple(profile.sizes[d] for d in lead), dtype=object), dims=lead)
    for index in np.ndindex(*labels.shape):
        labels.values[index] = ", ".join(f"{d}={profile[d].values[k].item()!r}" if d in profile.coords
                                         else f"{d}={k}" for d, k in zip(lead, index))
    if profile.chunks is not None:
        labels = labels.chunk({d: profile.chunksizes[d] for d in lead}) if lead else labels
    inputs = [profile] + ([] if sigma is None else [sigma.broadcast_like(profile)])

    def kernel(values, *rest, labels):
        s = rest[0] if rest else None
        return fit_band(y, values, s, kind=kind, evidence=evidence, min_amplitude=min_amplitude, errors=errors,
                        labels=labels)

    fitted = xr.apply_ufunc(
        lambda values, labels, *rest: kernel(values, *rest, labels=labels),
        inputs[0], labels, *inputs[1:],
        input_core_dims=[[dim], [], *([[dim]] * (len(inputs) - 1))],
        output_core_dims=[["band_field"]],
        dask="parallelized", output_dtypes=[float],
        dask_gufunc_kwargs={"output_sizes": {"band_field": len(FIT_FIELDS)}},
    )
    # names and long names as declared (fabric.analyses.outputs); the units are the profile's
    units_y = profile[dim].attrs.get("units", "")
    units_v = profile.attrs.get("units", "")
    units = {"centre": units_y, "centre_error": units_y, "width": units_y, "width_error": units_y,
             "amplitude": units_v, "amplitude_error": units_v, "baseline": units_v}
    out = xr.Dataset()
    for k, name in enumerate(FIT_FIELDS):
        field = fitted.isel(band_field=k, drop=True)
        if name == "verdict":
            field = declared(field.astype(np.int8), name, flag_values=np.arange(len(VERDICTS), dtype=np.int8),
                             flag_meanings=" ".join(VERDICTS))
        else:
            field = declared(field, name, **({"units": units[name]} if units.get(name) else {}))
        out[name] = field
    out.attrs = {"model": "error-function velocity profile" if kind == "velocity"
                 else "Gaussian rate peak on a constant background",
                 "width_definition": "standard deviation w of the Gaussian rate profile (FWHM = 2.355 w; "
                                     "Fenistein and van Hecke's W = sqrt(2) w)",
                 "assumes": "one straight band, homogeneous along the dims averaged over; independent errors",
                 "uncertainty": "standard errors from the least-squares covariance"
                                + (" (absolute sigma)" if sigma is not None else " (scaled by the residuals)")}
    return out
