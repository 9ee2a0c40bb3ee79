"""Plots: rose diagrams, Lambert equal-area projections, time series, fields over space.

matplotlib is imported inside each function, so ``import fabric`` does not need it
(install the ``plots`` extra). Every function takes an optional ``ax`` and returns the
Axes it drew on (``ax.figure`` is the Figure); data are computed (dask input is computed
once per plot).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from ._deprecation import renamed_arguments

if TYPE_CHECKING:  # (matplotlib is imported when a plot is drawn)
    from matplotlib.axes import Axes

__all__ = [
    "anisotropy_timeseries",
    "fabric_ellipses",
    "field_map",
    "field_spacetime",
    "width_chart",
    "fractions_timeseries",
    "lambert",
    "ratio_timeseries",
    "rose",
    "rose_normals",
    "rose_rolling",
]

_COLOURS = {"rolling": "tab:orange", "sliding": "tab:blue", "quiescent": "0.75"}
#: Legend words for the classes of :func:`fabric.analyses.rolling_sliding.classify`.
_CLASS_WORDS = {"rolling": "predominantly rolling", "sliding": "predominantly sliding",
                "quiescent": "quiescent (both below the threshold)"}
#: Words and units of the coordinates the plots put on an axis where the data carry none.
_QUANTITIES = {"time": ("time", "s"), "shear_strain": ("shear strain", "1"), "step": ("step", "1")}
#: Classes below this fraction in every snapshot are not drawn (an empty legend entry otherwise).
_VISIBLE = 0.005


def _unit(units: str) -> str:
    """An axis label's unit: ``[s]``, and ``[-]`` for a dimensionless quantity (UDUNITS ``1``)."""
    return "[-]" if units in ("1", "") else f"[{units}]"


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError("fabric.plot needs matplotlib: pip install 'granular-fabric[plots]'") from err
    return plt


def _axes(ax, polar: bool = False, figsize=(5, 5)):
    plt = _pyplot()
    if ax is None:
        fig = plt.figure(figsize=figsize)
        ax = fig.add_subplot(projection="polar" if polar else None)
    elif polar and getattr(ax, "name", "") != "polar":
        raise ValueError("this plot needs a polar Axes: plt.subplot(projection='polar')")
    return ax


def _select_time(data: xr.DataArray, time):
    if time is None or "time" not in data.dims:
        return data
    if isinstance(time, int | np.integer):
        return data.isel(time=[int(time)])
    if isinstance(time, slice):
        return data.sel(time=time)
    return data.sel(time=np.atleast_1d(time), method="nearest")


@renamed_arguments(data="directions")
def rose(
    directions: xr.DataArray,
    *,
    ax: Axes | None = None,
    bins: int = 36,
    axial: bool = False,
    weights: xr.DataArray | None = None,
    plane: tuple[str, str] = ("x", "y"),
    time: int | float | slice | Sequence[float] | None = None,
    title: str | None = None,
    color: str = "tab:blue",
    **bar_kwargs: Any,
) -> Axes:
    """Rose diagram (circular histogram) of angles or of vectors' azimuths.

    Parameters
    ----------
    directions : (time, contact) angles [rad] or (time, contact, i) vectors
        All selected snapshots are pooled.
    ax : polar matplotlib Axes, optional
    bins : int
        Sectors over the full circle.
    axial : bool
        Axial data (e.g. contact normals): a centrally symmetric rose.
    weights : DataArray, optional
    plane : (str, str)
        Plane of the azimuth for 3D vectors (angle from the first axis to the second).
    time : int, float, slice or sequence, optional
        Snapshots to pool (an int is a position, floats are times); default all.
    title : str, optional

    Returns
    -------
    matplotlib.axes.Axes
        Polar Axes with one bar per sector; the bar height is the fraction of the
        (weighted) directions in the sector. The x label names the azimuth and the radial
        quantity and, for 3D vectors, how they are projected (each counts once at its
        azimuth in ``plane``, whatever its third component); the radial tick labels sit
        along the shortest sector.
    """
    from .analyses.directions import circular_histogram

    ax = _axes(ax, polar=True)
    directions = _select_time(directions, time)
    w = None if weights is None else _select_time(weights, time)
    counts = circular_histogram(directions, bins, axial=axial, weights=w, plane=plane, normalize=False)
    if "time" in counts.dims:
        counts = counts.sum("time")
    counts = counts.compute()
    total = float(counts.sum())
    frac = counts.values / total if total > 0 else np.zeros(bins)
    width = 2 * np.pi / bins
    angles = counts["angle"].values
    ax.bar(angles, frac, width=width, bottom=0.0, color=color,
           edgecolor="k", linewidth=0.4, align="center", **bar_kwargs)
    ax.set_theta_zero_location("E")
    ax.set_theta_direction(1)
    # the radial tick labels along the shortest sector, so that no bar hides them
    ax.set_rlabel_position(float(np.degrees(angles[int(np.argmin(frac))])))
    for label in ax.get_yticklabels():
        label.set_bbox({"facecolor": "white", "edgecolor": "none", "alpha": 0.7, "pad": 1})
    ax.set_ylim(0, max(frac.max(), 1e-12) * 1.05)
    sector = f"{360 / bins:.3g}°"
    projected = ""
    if "i" in directions.dims and directions.sizes["i"] == 3:
        projected = (f"\n3D directions projected onto the {plane[0]}-{plane[1]} plane: each counted once at its "
                     f"azimuth, whatever its {next(a for a in 'xyz' if a not in plane)} component")
    ax.set_xlabel(f"azimuth from {plane[0]} toward {plane[1]} [°]; radius: fraction of "
                  f"{'contacts' if weights is None else 'the weight'} per {sector} sector [-]{projected}")
    if title is not None:
        ax.set_title(title)
    return ax


def rose_normals(ds: xr.Dataset, **kwargs: Any) -> Axes:
    """Rose of the contact normals (axial) of active contacts; see :func:`rose`."""
    n = ds["normal"]
    if "active" in ds:
        n = n.where(ds["active"])
    kwargs.setdefault("title", "contact normals")
    kwargs.setdefault("axial", True)
    return rose(n, **kwargs)


@renamed_arguments(out="ds")
def rose_rolling(ds: xr.Dataset, rolling: str = "rolling_3", **kwargs: Any) -> Axes:
    """Rose of the rolling directions (directed); see :func:`rose` and
    :func:`fabric.analyses.directions.rolling_direction`."""
    from .analyses.directions import rolling_direction

    kwargs.setdefault("title", f"directions of Type {rolling.rsplit('_', 1)[-1]} rolling")
    kwargs.setdefault("color", "tab:orange")
    return rose(rolling_direction(ds, rolling), **kwargs)


_VIEWS = {"z": ("x", "y", "z"), "x": ("y", "z", "x"), "y": ("z", "x", "y")}


def lambert(
    vectors: xr.DataArray,
    *,
    ax: Axes | None = None,
    axial: bool = True,
    view: str = "z",
    n_polar: int = 6,
    n_azimuth: int = 18,
    time: int | float | slice | Sequence[float] | None = None,
    weights: xr.DataArray | None = None,
    points: bool = False,
    cmap: str = "viridis",
    title: str | None = None,
    colorbar: bool = True,
) -> Axes:
    """Lambert azimuthal equal-area projection of 3D directions.

    Looking down the ``view`` axis: a direction at polar angle ``theta`` from it and
    azimuth ``phi`` is drawn at radius ``r = 2 sin(theta / 2)`` (equal areas on the
    sphere are equal areas on the map). Axial data are folded into the upper hemisphere
    (the disk ``r <= sqrt 2``); directed data fill the disk ``r <= 2`` (the far
    hemisphere outside the dashed equator circle ``r = sqrt 2``).

    The density is the spherical histogram on the equal-area grid of
    :func:`fabric.analyses.directions.spherical_histogram` (equal steps of
    ``cos theta`` and ``phi``), so the map's cells are of equal area too; it is shown
    as a multiple of the uniform density (1 = isotropic).

    Parameters
    ----------
    vectors : (time, contact, i) xarray.DataArray, 3D
    ax : polar matplotlib Axes, optional
    axial : bool
    view : {"z", "x", "y"}
        Axis at the centre of the map; the azimuth is measured from the next axis
        cyclically (view "z": from x toward y).
    n_polar, n_azimuth : int
        Grid of the density.
    time, weights
        As in :func:`rose`.
    points : bool
        Also scatter the individual directions.

    Returns
    -------
    matplotlib.axes.Axes
        Polar Axes holding one ``QuadMesh`` (the density) and, with ``points``, one
        ``PathCollection``.
    """
    from .analyses.directions import spherical_histogram

    if vectors.sizes.get("i") != 3:
        raise ValueError("lambert needs 3D vectors (i = x, y, z); use rose in 2D")
    ax = _axes(ax, polar=True)
    order = _VIEWS[view]
    v = _select_time(vectors, time)
    rotated = v.sel(i=list(order)).assign_coords(i=["x", "y", "z"])
    w = None if weights is None else _select_time(weights, time)
    counts = spherical_histogram(rotated, n_polar, n_azimuth, axial=axial, weights=w, normalize=False)
    if "time" in counts.dims:
        counts = counts.sum("time")
    counts = counts.compute()
    total = float(counts.sum())
    density = counts.values * (n_polar * n_azimuth) / total if total > 0 else np.zeros(counts.shape)
    ze = np.append(counts["cos_theta_lower"].values, counts["cos_theta_upper"].values[-1])
    pe = np.append(counts["phi_lower"].values, counts["phi_upper"].values[-1])
    r_edges = np.sqrt(np.clip(2.0 * (1.0 - ze), 0, None))  # 2 sin(theta/2)
    # cos_theta increases outward-in; flip so the radius increases
    mesh = ax.pcolormesh(pe, r_edges[::-1], density[::-1], cmap=cmap, shading="flat")
    rmax = np.sqrt(2.0) if axial else 2.0
    if not axial:  # directed data fill both hemispheres: mark where the near one ends
        th = np.linspace(0, 2 * np.pi, 200)
        ax.plot(th, np.full_like(th, np.sqrt(2.0)), "w--", lw=0.8)
    if points:
        d = rotated.stack(_n=[x for x in rotated.dims if x != "i"]).transpose("_n", "i").values
        d = d[np.isfinite(d).all(axis=1)]
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        if axial:
            d = d * np.where(d[:, 2:3] < 0, -1.0, 1.0)
        theta = np.arccos(np.clip(d[:, 2], -1, 1))
        ax.scatter(np.arctan2(d[:, 1], d[:, 0]), 2 * np.sin(theta / 2), s=2, c="w", alpha=0.6, lw=0)
    ax.set_ylim(0, rmax)
    ax.set_yticklabels([])
    ax.grid(False)
    ax.set_theta_zero_location("E")
    hemispheres = (f"axial: folded onto {order[2]} > 0" if axial else
                   f"dashed circle: the equator {order[2]} = 0; inside {order[2]} > 0, outside {order[2]} < 0")
    ax.set_xlabel(f"Lambert equal-area map, centre: {order[2]}; azimuth from {order[0]} toward {order[1]} [°]\n"
                  f"{hemispheres}")
    if colorbar:
        ax.figure.colorbar(mesh, ax=ax, shrink=0.7, pad=0.1, label="density relative to uniform [-] (1: isotropic)")
    if title is not None:
        ax.set_title(title)
    return ax


def _x_values(data: xr.DataArray, x: str | None):
    """The horizontal axis' values and its label, quantity [unit] (the coordinate's attrs,
    else :data:`_QUANTITIES`; a coordinate with neither is refused)."""
    name = "time" if x is None else x
    coord = data[name]
    words, units = _QUANTITIES.get(name, (None, None))
    label = coord.attrs.get("long_name", words)
    units = coord.attrs.get("units", units)
    if label is None or units is None:
        raise ValueError(f"coordinate {name!r} has no long_name and units attributes to label the axis with")
    return coord.values, f"{label} {_unit(units)}"


def fractions_timeseries(
    fractions: xr.DataArray,
    *,
    ax: Axes | None = None,
    x: str | None = None,
    stacked: bool = True,
    title: str | None = None,
) -> Axes:
    """Fractions of rolling, sliding and quiescent contacts over time.

    Parameters
    ----------
    fractions : (time, motion) xarray.DataArray
        Output of :func:`fabric.analyses.rolling_sliding.fractions` (without ``by``).
    ax : matplotlib Axes, optional
    x : str, optional
        Coordinate along ``time`` for the horizontal axis (e.g. a shear strain); default
        ``time``.
    stacked : bool
        A stacked area plot (the classes sum to 1) or one line per class.

    Returns
    -------
    matplotlib.axes.Axes
        y limits (0, 1); one artist per class, labelled in words ("predominantly
        rolling", ...). A class below 0.5 % in every snapshot is not drawn (it would be
        an empty legend entry): the legend's title says so, with its largest fraction.
    """
    ax = _axes(ax, figsize=(6, 3.5))
    f = fractions.compute()
    xs, xlabel = _x_values(f, x)
    motions = [str(m) for m in f["motion"].values]
    peak = {m: float(np.nanmax(f.sel(motion=m).values, initial=0.0)) for m in motions}
    hidden = [m for m in motions if peak[m] < _VISIBLE]
    shown = [m for m in motions if m not in hidden]
    ys = [f.sel(motion=m).values for m in shown]
    colours = [_COLOURS.get(m, None) for m in shown]
    labels = [_CLASS_WORDS.get(m, m) for m in shown]
    if stacked:
        ax.stackplot(xs, np.nan_to_num(ys), labels=labels, colors=colours, alpha=0.9)
    else:
        for label, y, c in zip(labels, ys, colours):
            ax.plot(xs, y, label=label, color=c, marker=".")
    ax.set_ylim(0, 1)
    ax.set_xlim(xs[0], xs[-1]) if len(xs) > 1 else None
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of contacts [-]")
    note = "; ".join(f"{_CLASS_WORDS.get(m, m)}: at most {100 * peak[m]:.1f}%, not drawn" for m in hidden)
    ax.legend(loc="upper right", fontsize="small", title=note or None, title_fontsize="x-small")
    ax.set_title(title if title is not None else fractions.attrs.get("over", ""))
    return ax


def anisotropy_timeseries(
    tensor: xr.DataArray,
    *,
    ax: Axes | None = None,
    x: str | None = None,
    title: str | None = None,
    label: str = "",
) -> Axes:
    """Principal values of an orientation (fabric) tensor over time, and its anisotropy.

    Parameters
    ----------
    tensor : (time, i, j) xarray.DataArray
        E.g. :func:`fabric.analyses.directions.orientation_tensor` or a fabric tensor.
    ax : matplotlib Axes, optional
    x : str, optional
        Coordinate for the horizontal axis (default ``time``).
    label : str
        Prefix of the legend entries.

    Returns
    -------
    matplotlib.axes.Axes
        One line per principal value (largest first) and a dashed line for the
        anisotropy ``a = lambda_1 - lambda_d`` (largest minus smallest).
    """
    from .analyses.common import eigh

    ax = _axes(ax, figsize=(6, 3.5))
    lam = eigh(tensor)["eigenvalue"].compute()
    xs, xlabel = _x_values(lam, x)
    n = lam.sizes["principal"]
    rank = {1: " (largest)", n: " (smallest)"}
    for k in lam["principal"].values:
        ax.plot(xs, lam.sel(principal=k).values, marker=".",
                label=f"{label}principal value $\\lambda_{k + 1}${rank.get(int(k) + 1, '')}")
    ax.plot(xs, (lam.isel(principal=0) - lam.isel(principal=-1)).values, "k--",
            label=f"{label}anisotropy $\\lambda_1 - \\lambda_{n}$")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("principal value [-]")
    ax.legend(fontsize="small", ncol=2)
    if title is not None:
        ax.set_title(title)
    return ax


def ratio_timeseries(
    distribution: xr.DataArray,
    *,
    ax: Axes | None = None,
    x: str | None = None,
    cmap: str = "magma",
    title: str | None = None,
    colorbar: bool = True,
) -> Axes:
    """The distribution of ``|rolling| / |sliding|`` over time, as a colour map.

    Parameters
    ----------
    distribution : (time, ratio) xarray.DataArray
        Output of :func:`fabric.analyses.rolling_sliding.ratio_distribution`.

    Returns
    -------
    matplotlib.axes.Axes
        One ``QuadMesh`` (time x ratio, log ratio axis) and a line at ratio 1.
    """
    ax = _axes(ax, figsize=(6, 3.5))
    d = distribution.compute()
    xs, xlabel = _x_values(d, x)
    edges = np.append(d["ratio_lower"].values, d["ratio_upper"].values[-1])
    if len(xs) > 1:
        mid = 0.5 * (xs[1:] + xs[:-1])
        xe = np.concatenate([[xs[0] - (mid[0] - xs[0])], mid, [xs[-1] + (xs[-1] - mid[-1])]])
    else:
        xe = np.array([xs[0] - 0.5, xs[0] + 0.5])
    mesh = ax.pcolormesh(xe, edges, d.transpose("ratio", "time").values, cmap=cmap, shading="flat")
    ax.set_yscale("log")
    ax.axhline(1.0, color="w", lw=0.8, ls="--")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("ratio |rolling| / |sliding| [-]")
    if colorbar:
        ax.figure.colorbar(mesh, ax=ax, label="fraction of contacts [-]")
    if title is not None:
        ax.set_title(title)
    return ax


# ----------------------------------------------------------------------------- fields over space
def _label(da: xr.DataArray, fallback: str = "") -> str:
    """``long_name [units]`` of a variable or coordinate; one without units is refused."""
    if "units" not in da.attrs:
        raise ValueError(f"{da.name or fallback!r} has no units attribute to label the axis with")
    return f"{da.attrs.get('long_name', da.name or fallback)} {_unit(da.attrs['units'])}"


def _edges(centres: np.ndarray) -> np.ndarray:
    if len(centres) == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5])
    mid = 0.5 * (centres[1:] + centres[:-1])
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])


def field_spacetime(
    profile: xr.DataArray,
    *,
    ax=None,
    x: str | None = None,
    cmap: str = "viridis",
    title: str | None = None,
    colorbar: bool = True,
    **mesh_kwargs,
):
    """A space-time map of profiles: a field ``(time, axis)`` of :mod:`fabric.analyses.fields`.

    Parameters
    ----------
    profile : (time, axis) xarray.DataArray
        E.g. ``class_fractions(out, grid=dict(along="y")).sel(motion="rolling")``. With the
        ``<axis>_position`` coordinate (``moving=True``) the vertical axis is that distance
        [m], moving with the cell; else the cell-fixed fraction of the cell.
    x : str, optional
        Coordinate along ``time`` for the horizontal axis (e.g. a shear strain).

    Returns
    -------
    matplotlib.axes.Axes
        One ``QuadMesh``; the colour bar is labelled with the field's long name and units.
    """
    ax = _axes(ax, figsize=(6, 3.5))
    f = profile.compute()
    space = [d for d in f.dims if d != "time"]
    if len(space) != 1 or "time" not in f.dims:
        raise ValueError(f"expected a profile with dims (time, axis), got {f.dims}")
    axis = space[0]
    f = f.transpose("time", axis)
    xs, xlabel = _x_values(f, x)
    xe = _edges(np.asarray(xs, float))
    moving = f"{axis}_position"
    if moving in f.coords:
        pos = f[moving].transpose("time", axis).values
        ylabel = _label(f[moving])
        # cell edges from centres per snapshot, then corners shared between snapshots
        ye = np.stack([_edges(p) for p in pos])
        ye = np.concatenate([ye, ye[-1:]], axis=0)
        xe2 = np.broadcast_to(xe[:, None], ye.shape)
        mesh = ax.pcolormesh(xe2, ye, f.values, cmap=cmap, shading="flat", **mesh_kwargs)
    else:
        ylabel = _label(f[axis])
        mesh = ax.pcolormesh(xe, _edges(f[axis].values), f.values.T, cmap=cmap, shading="flat", **mesh_kwargs)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if colorbar:
        ax.figure.colorbar(mesh, ax=ax, label=_label(f, "field"))
    if title is not None:
        ax.set_title(title)
    return ax


def _map_corners(f: xr.DataArray, dims, cell, origin):
    """Voxel corners in cell fractions, or in the lab frame [m] given the cell."""
    a, b = dims
    sa, sb = (np.linspace(0, 1, f.sizes[d] + 1) for d in dims)
    if cell is None:
        return np.meshgrid(sa, sb, indexing="ij"), (_label(f[a]), _label(f[b]))
    h = np.asarray(cell, float)
    o = np.zeros(h.shape[-1]) if origin is None else np.asarray(origin, float)
    ia, ib = ("xyz".index(a), "xyz".index(b))
    A, B = np.meshgrid(sa, sb, indexing="ij")
    X = o[ia] + h[ia, ia] * A + h[ia, ib] * B
    Y = o[ib] + h[ib, ia] * A + h[ib, ib] * B
    return (X, Y), (f"{a} [m]", f"{b} [m]")


def field_map(
    field: xr.DataArray,
    *,
    time: int = -1,
    ax=None,
    cell: xr.DataArray | None = None,
    origin: xr.DataArray | None = None,
    cmap: str = "viridis",
    title: str | None = None,
    colorbar: bool = True,
    **mesh_kwargs,
):
    """A 2D map of a field ``(time, a, b)`` at one snapshot (``along=("x", "y")``).

    Parameters
    ----------
    field : (time, a, b) xarray.DataArray
    time : int
        The snapshot (position).
    cell, origin : xarray.DataArray, optional
        The dataset's ``cell`` (time, i, j) and ``origin``: voxels drawn where they are in
        the lab frame [m] (sheared cells as parallelograms); without, in cell fractions.

    Returns
    -------
    matplotlib.axes.Axes
        One ``QuadMesh``, equal aspect, colour bar labelled with long name and units.
    """
    ax = _axes(ax, figsize=(5, 4.5))
    f = field.isel(time=time) if "time" in field.dims else field
    f = f.compute()
    if f.ndim != 2:
        raise ValueError(f"expected a map with two grid dims after time, got {field.dims}")
    dims = f.dims
    c = None if cell is None else (cell.isel(time=time) if "time" in cell.dims else cell).values
    o = None if origin is None else (origin.isel(time=time) if "time" in origin.dims else origin).values
    (X, Y), (xl, yl) = _map_corners(f, dims, c, o)
    mesh = ax.pcolormesh(X, Y, f.values, cmap=cmap, shading="flat", **mesh_kwargs)
    ax.set_aspect("equal")
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    if colorbar:
        ax.figure.colorbar(mesh, ax=ax, label=_label(f, "field"))
    if title is not None:
        ax.set_title(title)
    return ax


def fabric_ellipses(
    tensor: xr.DataArray,
    *,
    time: int = -1,
    plane: tuple[str, str] = ("x", "y"),
    ax=None,
    title: str | None = None,
    color: str = "tab:blue",
):
    """A field of fabric ellipses: the in-plane part of a local tensor at each voxel.

    Parameters
    ----------
    tensor : (time, axis[, axis2], i, j) xarray.DataArray
        E.g. :func:`fabric.analyses.fields.fabric_field` (trace 1) on a profile or a map.
        A profile (one grid dim) is drawn along the vertical axis at the cell's middle.
    time : int
    plane : (str, str)
        The components ``i`` drawn (horizontal, vertical).

    Returns
    -------
    matplotlib.axes.Axes
        One ``EllipseCollection``: per voxel, semi-axes along the eigenvectors of the
        ``plane`` block, proportional to its eigenvalues (the largest ellipse spans 90 % of
        a voxel's width); a line along each major axis (the principal direction). Voxels without
        contacts (NaN) are left empty. Positions in cell fractions.
    """
    from matplotlib.collections import EllipseCollection, LineCollection

    ax = _axes(ax, figsize=(5, 5))
    t = tensor.isel(time=time) if "time" in tensor.dims else tensor
    t = t.sel(i=list(plane), j=list(plane)).compute()
    grid = [d for d in t.dims if d not in ("i", "j")]
    if len(grid) not in (1, 2):
        raise ValueError(f"expected one or two grid dims besides i, j, got {tensor.dims}")
    t = t.transpose(*grid, "i", "j")
    if len(grid) == 1:
        ys = t[grid[0]].values
        xs = np.full_like(ys, 0.5)
        spacing = 1.0 / len(ys)
        xlabel, ylabel = "none: a profile, averaged over the other cell axes", _label(t[grid[0]])
        vals = t.values
    else:
        X, Y = np.meshgrid(t[grid[0]].values, t[grid[1]].values, indexing="ij")
        xs, ys = X.ravel(), Y.ravel()
        spacing = 1.0 / max(t.sizes[grid[0]], t.sizes[grid[1]])
        xlabel, ylabel = _label(t[grid[0]]), _label(t[grid[1]])
        vals = t.values.reshape(-1, 2, 2)
    vals = vals.reshape(-1, 2, 2)
    ok = np.isfinite(vals).all(axis=(1, 2))
    w, v = np.linalg.eigh(np.where(ok[:, None, None], 0.5 * (vals + np.swapaxes(vals, 1, 2)), np.eye(2)))
    scale = 0.45 * spacing / np.nanmax(w[ok, -1]) if ok.any() else 1.0  # semi-axis: 0.45 voxel
    angle = np.degrees(np.arctan2(v[:, 1, -1], v[:, 0, -1]))
    offsets = np.column_stack([xs, ys])[ok]
    ell = EllipseCollection(2 * scale * w[ok, -1], 2 * scale * np.clip(w[ok, 0], 0, None), angle[ok],
                            units="xy", offsets=offsets, offset_transform=ax.transData,
                            facecolors="none", edgecolors=color)
    ax.add_collection(ell)
    major = scale * w[ok, -1, None] * v[ok, :, -1]
    ax.add_collection(LineCollection(np.stack([offsets - major, offsets + major], axis=1), colors=color, lw=0.8))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")
    ax.set_xlabel(xlabel)
    if len(grid) == 1:
        ax.set_xticks([])
    ax.set_ylabel(ylabel)
    ax.set_title(title if title is not None else
                 f"{tensor.attrs.get('long_name', 'tensor')}, {plane[0]}-{plane[1]} part:\n"
                 "ellipse axes along its eigenvectors, in proportion to its eigenvalues")
    return ax


def width_chart(scan: xr.Dataset, *, ax=None, title: str | None = None):
    """Resolution against noise and cost of a coarse-graining width scan.

    Parameters
    ----------
    scan : xarray.Dataset
        Output of :func:`fabric.analyses.field_width.width_scan`.

    Returns
    -------
    matplotlib.axes.Axes
        Noise and sensitivity against the resolution (log-log), the plateau shaded, and
        on a twin axis (``ax.figure.axes[1]``) the CPU time of each width.
    """
    ax = _axes(ax, figsize=(6, 3.5))
    res = scan["resolution"].values
    ax.loglog(res, scan["noise"].values, "o-", color="tab:blue", label=_label(scan["noise"]).rsplit(" [", 1)[0])
    ax.loglog(res, scan["sensitivity"].values, "s--", color="tab:green",
              label=_label(scan["sensitivity"]).rsplit(" [", 1)[0])
    inside = scan["plateau"].values
    if inside.any():
        ax.axvspan(res[inside].min(), res[inside].max(), color="0.9", zorder=0,
                   label=f"plateau (sensitivity <= {scan.attrs['tolerance']})")
    ax.set_xlabel(_label(scan["resolution"]))
    ax.set_ylabel("relative noise, sensitivity [-]")
    twin = ax.twinx()
    twin.plot(res, scan["cpu_seconds"].values, "^:", color="tab:red", label=_label(scan["cpu_seconds"]).rsplit(" [", 1)[0])
    twin.set_ylabel(_label(scan["cpu_seconds"]))
    lines = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], fontsize="small")
    ax.set_title(title if title is not None else "coarse-graining width: resolution against noise and cost")
    return ax
