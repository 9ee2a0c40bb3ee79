"""Choosing the coarse-graining width: fields against ``w``, and the plateau where they do not
depend on it (Weinhart et al. 2016), with what each width costs in noise and CPU time.

Too narrow a kernel resolves single contacts (the field is noise: it changes with ``w``
because each voxel sees a different few contacts); too wide a kernel smooths the structure
away (the field changes with ``w`` because gradients are averaged out). In between, where
the scale of the kernel lies between the particle scale and the scale of the structure,
the field is insensitive to ``w``: the plateau. A homogeneous sample has no upper end.

:func:`width_scan` computes a field at each width and reports, per width:

* ``resolution`` [m]: the kernel's standard deviation ``STD[kernel] w`` (the length below
  which structure is not resolved);
* ``noise`` [1]: the voxel-to-voxel scatter of the field, ``rms(second difference along
  the first gridded axis) / sqrt(6)`` (a white noise of variance s^2 has second
  differences of variance 6 s^2; a smooth profile has none), over the field's rms;
* ``sensitivity`` [1]: ``|d f / d ln w|`` as an rms over grid and time, over the field's
  rms (centred differences in ``ln w``);
* ``cpu_seconds`` [s]: process CPU time to compute the field at that width;
* ``plateau`` (bool): in the longest run of consecutive widths at least one voxel wide
  (narrower kernels resolve no more than the voxel: the field tends to binning, and stops
  changing with ``w`` for that reason alone) with ``sensitivity <= tolerance``; its ends are the attrs ``plateau_low`` and ``plateau_high`` [m] (NaN if
  no width qualifies).

References
----------
Weinhart, T., Labra, C., Luding, S. and Ooi, J.Y. (2016). Influence of coarse-graining
    parameters on the analysis of DEM simulations of silo flow. Powder Technology 293, 138-148.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
import xarray as xr

from . import coarse_graining as cg
from . import fields

__all__ = ["width_scan"]


def _rms(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a * a))) if a.size else np.nan


def width_scan(
    ds: xr.Dataset,
    field: Callable[..., xr.DataArray],
    widths: Sequence[float],
    *,
    tolerance: float = 0.05,
    kernel: str = "lucy",
    **grid,
) -> xr.Dataset:
    """A field at each coarse-graining width, its noise, sensitivity and cost, and the plateau.

    Parameters
    ----------
    ds : xarray.Dataset
        What ``field`` takes (decomposed contacts with ``contact_point`` and a cell).
    field : callable
        ``field(ds, kernel=..., width=..., **grid) -> DataArray``, e.g.
        :func:`fabric.analyses.fields.number_density`; a field of
        :func:`~fabric.analyses.fields.class_fractions` through a lambda that selects one class.
    widths : sequence of float
        Widths ``w`` [m], increasing, at least 3.
    tolerance : float
        Largest relative sensitivity ``|d f / d ln w| / rms(f)`` inside the plateau.
    kernel : {"lucy", "gaussian"}
    **grid
        Further keywords of :func:`fabric.analyses.fields.coarse_grain` (``along``, ``bins``...).

    Returns
    -------
    xarray.Dataset
        ``field`` (width, ...), ``resolution``, ``noise``, ``sensitivity``, ``cpu_seconds``,
        ``plateau`` (width); attrs ``plateau_low``, ``plateau_high``, ``voxel`` (the
        smallest voxel spacing along the first gridded axis) [m], ``tolerance``.
        Computes (it reports numbers): run it on the snapshots that matter.
    """
    scanned = np.asarray(widths, dtype=np.float64)
    if scanned.ndim != 1 or scanned.size < 3 or not (np.diff(scanned) > 0).all() or not (scanned > 0).all():
        raise ValueError(f"widths must be at least 3 increasing positive lengths, got {scanned!r}")
    if kernel not in ("lucy", "gaussian"):
        raise ValueError(f"kernel must be 'lucy' or 'gaussian' (a width to vary), got {kernel!r}")
    results, cpu = [], []
    for w in scanned:
        start = time.process_time()
        results.append(field(ds, kernel=kernel, width=float(w), **grid).compute())
        cpu.append(time.process_time() - start)
    stacked = xr.concat(results, dim=xr.DataArray(scanned, dims="width", name="width",
                                                  attrs={"units": "m", "long_name": "coarse-graining width w"}))
    values = stacked.values
    spatial = [d for d in stacked.dims if d not in ("width", "time")]
    axis = stacked.dims.index(spatial[0])
    noise, scale = [], []
    for k in range(scanned.size):
        f = values[k]
        second = np.diff(f, n=2, axis=axis - 1) if f.shape[axis - 1] >= 3 else np.full(1, np.nan)
        rms = _rms(f)
        scale.append(rms)
        noise.append(_rms(second) / np.sqrt(6) / rms if rms > 0 else np.nan)
    slope = np.gradient(values, np.log(scanned), axis=0)
    sensitivity = np.array([_rms(slope[k]) / scale[k] if scale[k] > 0 else np.nan for k in range(scanned.size)])
    along = grid.get("along", ("y",))
    first = along if isinstance(along, str) else along[0]
    voxel = float((fields.face_spacing(ds, grid.get("box")).sel(i=first).min() / stacked.sizes[first]).compute())
    ok = (sensitivity <= tolerance) & (scanned >= voxel)
    best, run, plateau = (0, 0), None, np.zeros(scanned.size, dtype=np.bool_)
    for k in range(scanned.size + 1):
        if k < scanned.size and ok[k]:
            run = k if run is None else run
        elif run is not None:
            if k - run > best[1] - best[0]:
                best = (run, k)
            run = None
    plateau[best[0]:best[1]] = True
    low, high = (scanned[best[0]], scanned[best[1] - 1]) if best[1] > best[0] else (np.nan, np.nan)
    std = cg.STD[kernel]
    width_dim = ("width", scanned, stacked["width"].attrs)
    out = xr.Dataset(
        {
            "field": stacked,
            "resolution": ("width", std * scanned, {"units": "m", "long_name": f"kernel standard deviation "
                                                                           f"({std:.3f} w, {kernel})"}),
            "noise": ("width", np.array(noise), {"units": "1", "long_name": "voxel-to-voxel noise / rms field"}),
            "sensitivity": ("width", sensitivity, {"units": "1", "long_name": "|d field / d ln w| / rms field"}),
            "cpu_seconds": ("width", np.array(cpu), {"units": "s", "long_name": "CPU time of the field"}),
            "plateau": ("width", plateau, {"long_name": f"in the plateau (sensitivity <= {tolerance})"}),
        },
        coords={"width": width_dim},
    )
    out.attrs = {"voxel": voxel, "plateau_low": low, "plateau_high": high, "tolerance": tolerance, "kernel": kernel,
                 "reference": "Weinhart et al. (2016), Powder Technology 293"}
    return out
