"""``fabric demo``: the whole pipeline on the embedded sample, written to ``./fabric-demo/``.

Loads the embedded YADE simple-shear history (``fabric.data``), decomposes every contact's
motion (Kuhn & Bagi 2005), keeps the result as a chunked, compressed netCDF archive,
computes the fractions of predominantly rolling and sliding contacts (instantaneous and
over the increments between snapshots: from the two configurations, the sample having the
spheres' orientations), the rolling directions and the fabric's evolution, and writes PNG
figures and a short text summary. That sample is homogeneous; the second embedded sample,
a LAMMPS split-bottom cell, shows a shear band forming (``shear_band.png``: the
coarse-grained sliding and rolling rates across the split over time, with the fitted band).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
import xarray as xr

from .cautions import SUPPORTED_STRIDE

STEPS = 7
#: The band sample's floor speed [m s-1] (fixtures/lammps/in.band): a band's peak rate must be
#: at least 1 % of it (grains at rest move at 1e-5 m/s).
FLOOR_SPEED = 0.03


def _step(k: int, message: str):
    bar = "#" * k + "." * (STEPS - k)
    print(f"[fabric demo] [{bar}] {message}", file=sys.stderr, flush=True)


def shear_strain(ds: xr.Dataset) -> xr.DataArray:
    """Simple-shear strain of the periodic cell since the first snapshot (x driven by y)."""
    cell = ds["cell"]
    gamma = (cell.sel(i="x", j="y") - cell.sel(i="x", j="y").isel(time=0)) / cell.sel(i="y", j="y")
    return gamma.drop_vars([c for c in gamma.coords if c not in ("time",)]).assign_attrs(
        units="1", long_name="shear strain of the cell")


def run(out: str | Path = "fabric-demo") -> Path:
    """Run the demo; returns the output folder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import fabric
    from fabric import checks
    from fabric.analyses import directions, rolling_sliding, tensors
    from fabric.data import load_sample
    from fabric.kinematics import fused

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    _step(0, "loading the embedded YADE sample (periodic simple shear, 150 spheres)")
    ds = load_sample()
    ds = ds.assign_coords(shear_strain=shear_strain(ds))
    _step(1, f"decomposing {int(ds['active'].sum())} contact-snapshots (Kuhn & Bagi 2005)")
    motions = fabric.decompose(ds)
    # Every version of the fused kernels (2D/3D, float64/float32, the specialised motion
    # sets) and of the value checks into numba's disk cache, so that later processes load
    # them instead of compiling (~10 s a version, once; the two dimensions in parallel).
    fused.warm(processes=os.cpu_count() or 1)
    checks.warm()
    _step(2, "writing the netCDF archive")
    fabric.io.to_archive(motions, out / "history.nc", mode="w")
    _step(3, "rolling versus sliding, rolling directions, fabric")
    instantaneous = rolling_sliding.fractions(motions, rolling="rolling_3")
    # the sample has orientations (recorder v3): increments from the two configurations of
    # each interval, exact at its 508-step stride (no sampled rate integrated, no caution)
    increments = rolling_sliding.fractions(motions, rolling="rolling_3", increments=True)
    normal_fabric = tensors.fabric_tensor(motions, kind="normal")
    anisotropy = tensors.anisotropy(normal_fabric)
    rolling_dirs = directions.rolling_direction(motions, "rolling_3")
    rolling_fabric = directions.orientation_tensor(rolling_dirs.where(motions["active"]))
    results = xr.Dataset({
        "fraction": instantaneous.reset_coords(drop=True),
        # increments are labelled by interval midpoints: their own dim
        "fraction_over_increments": increments.reset_coords(drop=True).rename(time="interval"),
        "normal_fabric": normal_fabric.reset_coords(drop=True),
        "anisotropy": anisotropy.reset_coords(drop=True),
        "rolling_direction_tensor": rolling_fabric.reset_coords(drop=True),
    })
    results.to_netcdf(out / "analyses.nc")
    _step(4, "drawing the figures")
    figures = draw(motions, instantaneous, increments, normal_fabric, rolling_dirs)
    for name, fig in figures.items():
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        plt.close(fig)
    _step(5, "a shear band forming: the embedded LAMMPS split-bottom cell (704 grains)")
    fig, bands = band_figure()
    fig.savefig(out / "shear_band.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    figures["shear_band.png"] = fig
    _step(6, "summary")
    summary = summarize(motions, instantaneous, anisotropy, ds["shear_strain"], increments) + summarize_band(bands)
    (out / "summary.txt").write_text(summary)
    print(summary)
    _step(7, f"done in {time.perf_counter() - start:.1f} s: {out}/ (history.nc, analyses.nc, "
             f"summary.txt, {', '.join(figures)})")
    return out


def draw(motions: xr.Dataset, instantaneous, increments, normal_fabric, rolling_dirs) -> dict:
    """The demo's figures, ``{file name: matplotlib Figure}``.

    Both fraction plots are drawn against the cell's shear strain over the same range
    (the increments at their intervals' midpoints), so they can be read side by side.
    The increments' title says which they are (``increments.attrs["over"]``, as
    :func:`fabric.analyses.rolling_sliding.fractions` sets it): from the two configurations,
    or integrated rates, with a caution where the snapshots are sparser than
    :data:`fabric.cautions.SUPPORTED_STRIDE` steps (configurations need none).
    """
    from fabric import plot

    strain = motions["shear_strain"]
    span = (float(strain[0]), float(strain[-1]))
    # the shear strain at each interval's midpoint (it grows linearly in time here)
    mid = np.interp(increments["time"].values, motions["time"].values, strain.values)
    increments = increments.assign_coords(shear_strain=("time", mid, strain.attrs))
    figures = {}
    ax = plot.fractions_timeseries(instantaneous.assign_coords(shear_strain=strain), x="shear_strain",
                                   title="Contacts rolling or sliding, from the instantaneous rates\n"
                                         "(Type 3 rolling against sliding, Kuhn and Bagi 2005)")
    ax.set_xlim(*span)
    figures["fractions.png"] = ax.figure
    gaps = np.diff(motions["step"].values)
    steps = int(np.median(gaps))
    configuration = "configurations" in increments.attrs.get("over", "")
    if configuration:
        said = f"from the two configurations: positions and orientations; snapshots {steps} steps apart"
    else:
        said = f"integrated rates, snapshots {steps} steps apart"
        if gaps.max() > SUPPORTED_STRIDE:
            said += f"; caution: the stride study supports at most {SUPPORTED_STRIDE} steps"
    ax = plot.fractions_timeseries(increments, x="shear_strain",
                                   title=f"Contacts rolling or sliding, over the increments between snapshots\n({said})")
    ax.set_xlim(*span)
    figures["fractions_increments.png"] = ax.figure
    ax = plot.rose_normals(motions, time=-1, axial=True,
                           title=f"Contact normals at shear strain {span[1]:.3f}")
    figures["rose_normals.png"] = ax.figure
    ax = plot.anisotropy_timeseries(normal_fabric.assign_coords(shear_strain=strain), x="shear_strain",
                                    title="Contact-normal fabric tensor: principal values")
    ax.set_xlim(*span)
    figures["fabric.png"] = ax.figure
    ax = plot.lambert(rolling_dirs.where(motions["active"]), axial=False,
                      title="Directions of Type 3 rolling, all snapshots pooled")
    figures["rolling_directions.png"] = ax.figure
    return figures


def summarize(out, fractions=None, anisotropy=None, strain=None, increments=None) -> str:
    """A few lines on the decomposed history: sizes, typical rates, fractions (of the
    instantaneous rates, ``fractions``, and over the increments between snapshots,
    ``increments``), fabric."""
    active = out["active"]
    lines = [
        f"granular-fabric demo: {out.attrs.get('engine', 'unknown engine')} "
        f"{out.attrs.get('engine_version', '')}".rstrip(),
        f"snapshots: {out.sizes['time']}, particles: {out.sizes.get('particle', 0)}, "
        f"contacts (pairs ever touching): {out.sizes['contact']}, "
        f"active contact-snapshots: {int(active.sum())}",
        "median magnitude over active contacts (Kuhn & Bagi 2005):",
    ]
    for name in ("normal_deformation", "sliding", "rolling_1", "twisting", "rolling_3"):
        if name not in out:
            continue
        value = out[name]
        magnitude = np.abs(value) if "i" not in value.dims else np.sqrt((value**2).sum("i", skipna=False))
        median = float(magnitude.where(active).median())
        lines.append(f"  {name:20s} {median:.3e} {value.attrs.get('units', '')}   ({value.attrs.get('reference', '')})")
    if fractions is not None:
        rolling = fractions.sel(motion="rolling").values
        lines.append(
            f"predominantly rolling (rolling_3 vs sliding): {rolling[0]:.2f} at the start, "
            f"{np.nanmean(rolling[len(rolling) // 2:]):.2f} on average over the second half"
        )
    if increments is not None:
        rolling = increments.sel(motion="rolling").values
        lines.append(
            f"  {increments.attrs.get('over', 'increments between snapshots')}: {rolling[0]:.2f} over the first, "
            f"{np.nanmean(rolling[len(rolling) // 2:]):.2f} on average over the second half"
        )
    if anisotropy is not None:
        a = anisotropy.values
        at = f" (shear strain {float(strain[-1]):.3f})" if strain is not None else ""
        lines.append(f"contact-normal anisotropy {anisotropy.attrs.get('long_name', '')}: "
                     f"{a[0]:.3f} -> {a[-1]:.3f}{at}")
    return "\n".join(lines) + "\n"


def band_profiles(ds: xr.Dataset | None = None, width: float = 2e-3, bins: int = 40):
    """The band sample's coarse-grained rate profiles across the split and the fitted bands.

    Parameters
    ----------
    ds : xarray.Dataset, optional
        Default: ``fabric.data.load_sample("lammps-band")``.
    width : float
        Lucy kernel width w [m] (inside the plateau of w that ``width_scan`` finds, 1-2 mm:
        notebook 07).
    bins : int
        Voxels across x (40: 1 mm).

    Returns
    -------
    (xarray.Dataset, dict)
        ``mean_abs_sliding``, ``mean_abs_rolling_3`` (time, x) [m s-1] with ``x_position``
        [m] and ``floor_displacement`` [mm]; ``{motion: shear_band Dataset}`` (Gaussian rate
        peaks, NaN with a verdict where a snapshot has no band).
    """
    import fabric
    from fabric.analyses import fields, shear_band
    from fabric.data import load_sample

    ds = load_sample("lammps-band") if ds is None else ds
    motions = fabric.decompose(ds, motions=["sliding", "rolling_3"])
    rates = fields.motion_fields(motions, ["sliding", "rolling_3"], along="x", bins=bins, width=width, moving=True)
    rates = rates.assign_coords(floor_displacement=("time", 1e3 * FLOOR_SPEED * (ds["time"].values - float(ds["time"][0])),
                                                    {"units": "mm", "long_name": "floor displacement"}))
    bands = {}
    for motion in ("sliding", "rolling_3"):
        profile = rates[f"mean_abs_{motion}"]
        # the walls do not move: the voxels' positions [m] of the first snapshot are all of them
        profile = profile.assign_coords(x=("x", profile["x_position"].values[0], {"units": "m"}))
        bands[motion] = shear_band(profile, dim="x", kind="rate", min_amplitude=0.01 * FLOOR_SPEED, errors="nan")
    return rates, bands


def band_figure(ds: xr.Dataset | None = None):
    """``(Figure, bands)``: space-time maps of the sliding and Type 3 rolling rates across the
    split, each with its fitted band (centre +- width, :func:`fabric.plot.band_track`), the
    horizontal axis the floor's displacement on a symlog scale (the snapshots are log-spaced)."""
    import matplotlib.pyplot as plt

    from fabric import plot

    rates, bands = band_profiles(ds)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
    for ax, motion, words in zip(axes, ("sliding", "rolling_3"), ("sliding", "Type 3 rolling")):
        plot.field_spacetime(rates[f"mean_abs_{motion}"], x="floor_displacement", ax=ax,
                             title=f"Local mean |{words}| rate across the split (x = 20 mm)")
        plot.band_track(bands[motion], ax=ax, x="floor_displacement")
        ax.set_xscale("symlog", linthresh=0.2)
    fig.suptitle("A shear band forming: LAMMPS split-bottom cell, floor x > 20 mm sliding at 0.03 m/s", y=1.02)
    return fig, bands


def summarize_band(bands: dict) -> str:
    """A line per motion: where and how wide the band is once formed."""
    lines = ["shear band (split-bottom sample, split at x = 20 mm; centre +- standard error, width w):"]
    for motion, band in bands.items():
        found = band.where(np.isfinite(band["centre"]), drop=True)
        if not found.sizes.get("time", 0):
            lines.append(f"  {motion:10s} no band in any snapshot")
            continue
        each = ", ".join(f"{1e3 * c:.1f}+-{1e3 * e:.1f}" for c, e in zip(found["centre"].values,
                                                                        found["centre_error"].values))
        lines.append(f"  {motion:10s} band in {found.sizes['time']} of {band.sizes['time']} snapshots (from "
                     f"floor displacement {float(found['floor_displacement'][0]):.2f} mm): centre {each} mm; "
                     f"width {1e3 * np.nanmin(found['width']):.1f}-{1e3 * np.nanmax(found['width']):.1f} mm")
    return "\n".join(lines) + "\n"
