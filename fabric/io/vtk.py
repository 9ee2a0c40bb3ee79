"""ParaView (VTK) export: particles as points, contacts as lines, ``.pvd`` time series.

``to_vtk(ds, outdir)`` writes, per snapshot, two VTK XML unstructured grids (``.vtu``,
through meshio):

- ``particles_NNNNNN.vtu``: one point (and one vertex cell) per particle at its
  ``position``, with every particle variable as point data (``radius``, ``velocity``,
  ``spin``, ...) and the particle ``id``;
- ``contacts_NNNNNN.vtu``: one line cell per active contact, from p's centre to q's
  touching periodic image, ``x^p + (arm_p - arm_q)``: the dataset's own branch vector
  (``fabric.contacts.gather``), so a contact across the boundary ends at q's image, not at
  q on the other side of the cell. A wall contact (``q_is_wall``) ends at its contact
  point, ``x^p + arm_p``. With clumps (YADE: arms from the bodies' centres of mass) the
  line still joins the two spheres' centres (:func:`fabric.contacts.reference_offset`). Every contact variable is cell data: the geometry and
  velocities, forces and torques, the motions of ``fabric.decompose`` and the class of
  ``fabric.analyses.rolling_sliding.classify`` (``motion_class``: 0 rolling, 1 sliding,
  2 quiescent, -1 undefined), with ``p``, ``q`` and ``q_is_wall``;

and ``particles.pvd``, ``contacts.pvd``: ParaView collections whose ``timestep`` is the
snapshot's ``time`` [s]. NNNNNN is the snapshot's index in ``ds`` (``time`` dim).

VTK points are 3D: a planar dataset (``i = x, y``) is written at z = 0, its vectors
padded with a zero z component (so that ParaView glyphs them) and its scalar spins and
rotation rates (z rates) left scalar. Tensors (``i, j``) are 9 components, row-major.
Booleans are written as uint8 (VTK has no boolean arrays).

Lazy input (``fabric.open_archive``) is streamed: one dask time chunk is computed at a
time, so memory stays at a chunk whatever the history's length, provided HDF5's chunk cache
does not fill up as the history is read (``fabric export-vtk`` opens the archive without
one; from Python, ``netCDF4.set_chunk_cache(0)`` before ``open_archive``).
"""

from __future__ import annotations

import base64
import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from ..contacts import gather, particle_index, reference_offset
from ..errors import ExportError
from ..schema import MOTIONS


__all__ = ["to_vtk", "ExportError"]

#: the decomposition inputs without which ``motions="auto"`` computes no motions
_MOTION_INPUTS = ("normal", "arm_p", "arm_q", "velocity_p", "velocity_q", "spin_p", "spin_q")
_ROLLING = ("rolling_3", "rolling_1", "rolling_2")
_SERIES = ("particles", "contacts", "ovito_particles")


def _entity_variables(ds: xr.Dataset, entity: str) -> list[str]:
    """Numeric variables (and non-index coordinates) over ``entity`` and at most time, i, j."""
    allowed = {"time", entity, "i", "j"}
    return [n for n, v in ds.variables.items()
            if entity in v.dims and set(v.dims) <= allowed and n not in ds.indexes and v.dtype.kind in "biuf"]


def _choose(option: str, requested, known: list[str], always: Sequence[str]) -> list[str]:
    if requested is None:
        return [n for n in known if n not in always]
    requested = [requested] if isinstance(requested, str) else list(requested)
    unknown = [n for n in requested if n not in known]
    if unknown:
        raise ExportError(option, f"{unknown} not in the dataset as "
                                  f"{'particle' if option.startswith('particle') else 'contact'} "
                                  f"variables; known: {sorted(set(known) - set(always))}")
    return [n for n in dict.fromkeys(requested) if n not in always]


def _add_motions(ds: xr.Dataset, motions) -> xr.Dataset:
    from ..decompose import decompose

    present = [m for m in MOTIONS if m in ds]
    if motions is None:
        return ds
    if isinstance(motions, str) and motions == "auto":
        if present or not all(n in ds for n in _MOTION_INPUTS):
            return ds
        return decompose(ds)
    motions = [motions] if isinstance(motions, str) else list(motions)
    unknown = [m for m in motions if m not in MOTIONS]
    if unknown:
        raise ExportError("motions", f"{unknown} are not motions of fabric.decompose; known: {list(MOTIONS)}")
    missing = [m for m in motions if m not in ds]
    if not missing:
        return ds
    lacking = [n for n in _MOTION_INPUTS if n not in ds]
    if lacking:
        raise ExportError("motions", f"computing {missing} needs the contact variables {lacking}, "
                                     f"which the dataset does not have")
    computed = decompose(ds, motions=missing)
    return ds.assign({m: computed[m] for m in missing})


def _add_class(ds: xr.Dataset, classify) -> xr.Dataset:
    from ..analyses import rolling_sliding

    if classify is None:
        return ds
    if classify == "auto":
        classify = next((r for r in _ROLLING if r in ds), None) if "sliding" in ds else None
        if classify is None:
            return ds
    if classify not in _ROLLING:
        raise ExportError("classify", f"{classify!r} is not a rolling measure; expected one of {list(_ROLLING)} or None")
    lacking = [n for n in ("sliding", classify) if n not in ds]
    if lacking:
        raise ExportError("classify", f"classifying by {classify!r} needs the motions {lacking}, "
                                      f"which the dataset does not have (pass motions=[...] to compute them)")
    return ds.assign(motion_class=rolling_sliding.classify(ds, rolling=classify))


def _time_indices(ds: xr.Dataset, time, stride: int) -> np.ndarray:
    if not (isinstance(stride, (int, np.integer)) and stride >= 1):
        raise ExportError("stride", f"expected a positive integer, not {stride!r}")
    index = np.arange(ds.sizes["time"])
    if time is not None:
        if isinstance(time, slice):
            if time.step is not None:
                raise ExportError("time", "give the stride as stride=, not as the slice's step")
            index = index[ds.indexes["time"].slice_indexer(time.start, time.stop)]
        else:
            raise ExportError("time", f"expected a slice of times in s (slice(start, stop)), not {time!r}")
    index = index[::stride]
    if not len(index):
        t = ds["time"].values
        raise ExportError("time", f"{time} selects no snapshot; the dataset's times run from "
                                  f"{float(t[0])!r} to {float(t[-1])!r} s" if len(t) else "the dataset has no snapshot")
    return index


def _vtk_array(values: np.ndarray, n_components: int) -> np.ndarray:
    """One entity's values as a VTK array: vectors padded to 3, tensors to 3 x 3 row-major."""
    if values.dtype == bool:
        values = values.astype(np.uint8)
    if values.ndim == 1:
        return np.ascontiguousarray(values)
    if values.ndim == 2:
        return np.ascontiguousarray(np.pad(values, ((0, 0), (0, 3 - n_components))))
    padded = np.pad(values, ((0, 0), (0, 3 - n_components), (0, 3 - n_components)))
    return np.ascontiguousarray(padded.reshape(len(values), 9))


def _points(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.pad(values, ((0, 0), (0, 3 - values.shape[1]))), dtype=np.float64)


def _write_vtu(path: Path, points: np.ndarray, cell_type: str, connectivity: np.ndarray,
               point_data: dict, cell_data: dict) -> None:
    import meshio

    mesh = meshio.Mesh(points, [(cell_type, connectivity)], point_data=point_data,
                       cell_data={k: [v] for k, v in cell_data.items()})
    meshio.write(path, mesh, file_format="vtu", binary=True, compression="zlib")


_VTK_TYPES = {"f8": "Float64", "f4": "Float32", "i8": "Int64", "i4": "Int32", "i2": "Int16", "i1": "Int8",
              "u8": "UInt64", "u4": "UInt32", "u2": "UInt16", "u1": "UInt8"}


def _write_vtp_points(path: Path, points: np.ndarray, point_data: dict) -> None:
    """Points with one vertex each as VTK XML PolyData, binary and uncompressed.

    For OVITO, whose VTP particle reader (``ovito`` 3.17) takes PolyData points with
    their point data as particle properties but refuses compressed arrays and ``.vtu``.
    Each array is base64 of a UInt32 byte count followed by the little-endian values.
    """

    def add(parent, name, values):
        values = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder("<"))
        array = ET.SubElement(parent, "DataArray", type=_VTK_TYPES[values.dtype.str[1:]], Name=name,
                              format="binary")
        if values.ndim == 2:
            array.set("NumberOfComponents", str(values.shape[1]))
        array.text = base64.b64encode(np.uint32(values.nbytes).tobytes() + values.tobytes()).decode()

    n = len(points)
    root = ET.Element("VTKFile", type="PolyData", version="0.1", byte_order="LittleEndian", header_type="UInt32")
    piece = ET.SubElement(ET.SubElement(root, "PolyData"), "Piece", NumberOfPoints=str(n), NumberOfVerts=str(n),
                          NumberOfLines="0", NumberOfStrips="0", NumberOfPolys="0")
    data = ET.SubElement(piece, "PointData")
    for name, values in point_data.items():
        add(data, name, values)
    add(ET.SubElement(piece, "Points"), "Points", points)
    verts = ET.SubElement(piece, "Verts")
    add(verts, "connectivity", np.arange(n, dtype=np.int64))
    add(verts, "offsets", np.arange(1, n + 1, dtype=np.int64))
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


def _write_pvd(path: Path, entries: list[tuple[float, str]]) -> None:
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    collection = ET.SubElement(root, "Collection")
    for time, name in entries:
        ET.SubElement(collection, "DataSet", timestep=repr(float(time)), group="", part="0", file=name)
    ET.indent(root)
    # written last and renamed into place: a .pvd only ever names complete snapshots
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    os.close(fd)
    try:
        ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _derived(ds: xr.Dataset, motions, classify) -> xr.Dataset:
    """``ds`` with contact arms (``gather``), the requested motions and ``motion_class``."""
    if not all(n in ds for n in ("arm_p", "arm_q")):
        ds = gather(ds)
    return _add_class(_add_motions(ds, motions), classify)


def _export(ds: xr.Dataset, particle_names: list[str], contact_names: list[str]) -> xr.Dataset:
    """What the files hold, over (time, particle | contact, i): the chosen variables and each
    contact's line, from p's centre to q's touching image (walls: to the contact point)."""
    wall = ds["q_is_wall"] if "q_is_wall" in ds.coords else xr.zeros_like(ds["p"], dtype=bool)
    start = ds["position"].isel(particle=particle_index(ds, ds["p"])).drop_vars(["particle", "body"], errors="ignore")
    offset = reference_offset(ds)  # clumps: the arms start at the bodies' centres of mass, not at the spheres'
    if offset is None:
        end = start + xr.where(wall, ds["arm_p"], ds["arm_p"] - ds["arm_q"])
    else:
        at_q = particle_index(ds, ds["q"].where(~wall, ds["p"]))
        off_p = offset.isel(particle=particle_index(ds, ds["p"])).drop_vars("particle", errors="ignore")
        off_q = offset.isel(particle=at_q).drop_vars("particle", errors="ignore")
        end = start + off_p + xr.where(wall, ds["arm_p"], ds["arm_p"] - ds["arm_q"] - off_q)
    active = ds["active"] if "active" in ds else xr.ones_like(ds["p"], dtype=bool).expand_dims(time=ds["time"])
    return xr.Dataset({
        "position": ds["position"],
        **{f"particle/{n}": ds[n] for n in particle_names},
        **{f"contact/{n}": ds[n] for n in contact_names},
        "line_start": start,
        "line_end": end,
        "active": active,
    }).transpose("time", "particle", "contact", "i", "j", missing_dims="ignore")


def _blocks(ds: xr.Dataset, index: np.ndarray) -> list[tuple[slice | None, np.ndarray]]:
    """The selected snapshots by dask time chunk: (the chunk's slice, the snapshots in it).

    numpy input: one group with no slice (the data are read in place). A chunk is computed
    through a slice, not a list of indices: dask culls a slice's graph to that chunk's tasks.
    """
    var = next((v for v in ds.variables.values() if v.chunks and "time" in v.dims), None)
    if var is None:
        return [(None, index)]
    bounds = np.cumsum((0,) + tuple(var.chunks[var.dims.index("time")]))
    which = np.searchsorted(bounds, index, side="right") - 1
    return [(slice(bounds[k], bounds[k + 1]), index[which == k]) for k in np.unique(which)]


def to_vtk(
    ds: xr.Dataset,
    outdir: str | os.PathLike,
    *,
    particle_variables: Sequence[str] | None = None,
    contact_variables: Sequence[str] | None = None,
    motions: str | Sequence[str] | None = "auto",
    classify: str | None = "auto",
    time: slice | None = None,
    stride: int = 1,
    ovito: bool = False,
    overwrite: bool = False,
) -> dict[str, Path]:
    """Write a history as VTK files for ParaView: particles, contact lines, ``.pvd`` series.

    Parameters
    ----------
    ds : xarray.Dataset
        A dataset of the data contract with its particles (``position`` (time, particle, i)
        [m] and contact coordinates ``p``, ``q``), numpy- or dask-backed
        (``fabric.open_archive``: streamed one time chunk at a time); 3D or planar.
        Contacts need ``arm_p``, ``arm_q`` (else they are derived with
        ``fabric.contacts.gather`` from the particle variables).
    outdir : str or path-like
        Folder to write to (created if missing).
    particle_variables, contact_variables : list of str, optional
        The variables to write as point data (over ``particle``) and cell data (over
        ``contact``, including ``motion_class`` and computed motions); default: all.
        ``id`` (particles) and ``p``, ``q``, ``q_is_wall`` (contacts) are always written.
    motions : "auto", list of str or None
        ``"auto"``: the motions in ``ds``, or, when it has none but has the decomposition
        inputs, all motions of ``fabric.decompose``. A list: these motions (computed where
        ``ds`` lacks them). None: no motion is computed.
    classify : "auto", {"rolling_3", "rolling_1", "rolling_2"} or None
        Add ``motion_class`` (``rolling_sliding.classify`` of instantaneous rates, default
        thresholds) comparing this rolling measure with sliding; ``"auto"``: the first of
        rolling_3, rolling_1, rolling_2 present, if ``sliding`` is; None: no class.
    time : slice, optional
        Snapshots with times in ``slice(start, stop)`` [s], ends included (as ``ds.sel``).
    stride : int
        Every ``stride``-th of the selected snapshots.
    ovito : bool
        Also write the particles as ``particles_NNNNNN.vtp`` (VTK PolyData, uncompressed)
        with ``ovito_particles.pvd``: OVITO reads these (``id`` becomes its Particle
        Identifier, ``radius`` its Radius) but neither ``.vtu`` nor compressed arrays.
    overwrite : bool
        Replace an earlier export in ``outdir`` (default: an error if its ``.pvd`` exist).

    Returns
    -------
    dict
        ``{"particles": path of particles.pvd, "contacts": path of contacts.pvd}``, and
        ``"ovito_particles"`` with ``ovito=True``.

    Raises
    ------
    ExportError
        (a ValueError) naming the argument or variable at fault and what was expected.
    FileExistsError
        If ``outdir`` holds an export and ``overwrite`` is False.
    """
    from .memory import release_memory

    outdir = Path(outdir)
    try:
        import meshio  # noqa: F401
    except ImportError:
        raise ImportError("to_vtk writes through meshio: pip install 'granular-fabric[vtk]' "
                          "(or pip install meshio)") from None
    if "position" not in ds or ds["position"].dims != ("time", "particle", "i"):
        raise ExportError("ds", "needs the particle variable 'position' with dims (time, particle, i)"
                          + (f", not {ds['position'].dims}" if "position" in ds else ""))
    missing = [c for c in ("p", "q") if c not in ds.coords]
    if missing:
        raise ExportError("ds", f"needs the contact coordinates {missing} (particle ids of each contact)")
    components = tuple(str(c) for c in ds["i"].values)
    if components not in (("x", "y", "z"), ("x", "y")):
        raise ExportError("ds", f"expected components i = ('x', 'y', 'z') or ('x', 'y'), not {components}")
    dim = len(components)
    if not all(n in ds for n in ("arm_p", "arm_q")):
        lacking = [n for n in ("velocity", "spin", "radius") if n not in ds]
        if lacking:
            raise ExportError("ds", "contact lines need 'arm_p' and 'arm_q', or the particle variables "
                                    f"position, velocity, spin, radius to derive them (missing: {lacking})")
    index = _time_indices(ds, time, stride)
    full = _derived(ds, motions, classify)  # lazy: names and errors before anything is written
    particle_names = _choose("particle_variables", particle_variables,
                             _entity_variables(full, "particle"), ("position",))
    always = ("p", "q", "q_is_wall", "active")
    contact_names = _choose("contact_variables", contact_variables,
                            _entity_variables(full, "contact"), always)

    targets = {s: outdir / f"{s}.pvd" for s in _SERIES if ovito or s != "ovito_particles"}
    existing = [str(p) for p in targets.values() if p.exists()]
    if existing and not overwrite:
        raise FileExistsError(f"{existing} exist: an earlier export; pass overwrite=True (--overwrite) to replace it")
    outdir.mkdir(parents=True, exist_ok=True)

    ids = ds["particle"].values
    p, q = ds["p"].values, ds["q"].values
    wall = (ds["q_is_wall"].values if "q_is_wall" in ds.coords else np.zeros(p.shape, bool)).astype(np.uint8)

    written = {s: [] for s in _SERIES}
    blocks = _blocks(ds, index)
    if not blocks or blocks[0][0] is None:
        export = _export(full, particle_names, contact_names)
    for chunk, block in blocks:
        # lazy: one dask time chunk in memory at a time, derived from the input's slice (deriving
        # from the whole history and slicing after left, in ~1 of 8 runs, every chunk of a
        # variable in the graph: dask 2026.11 did not always cull it); numpy: the data as they are
        values = None if chunk is None else _export(_derived(ds.isel(time=chunk), motions, classify),
                                                    particle_names, contact_names).compute()
        for t in block:
            snap = export.isel(time=t) if values is None else values.isel(time=t - chunk.start)
            moment = float(snap["time"])
            position = snap.variables["position"].values
            here = np.isfinite(position).all(axis=1)
            point_data = {"id": ids[here]}
            for n in particle_names:
                point_data[n] = _vtk_array(snap.variables[f"particle/{n}"].values[here], dim)
            name = f"particles_{t:06d}.vtu"
            _write_vtu(outdir / name, _points(position[here]), "vertex",
                       np.arange(int(here.sum()))[:, None], point_data, {})
            written["particles"].append((moment, name))
            if ovito:
                name = f"particles_{t:06d}.vtp"
                _write_vtp_points(outdir / name, _points(position[here]), point_data)
                written["ovito_particles"].append((moment, name))

            on = snap.variables["active"].values.astype(bool)
            a, b = snap.variables["line_start"].values[on], snap.variables["line_end"].values[on]
            bad = ~(np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1))
            if bad.any():
                c = np.flatnonzero(on)[np.argmax(bad)]
                raise ExportError("ds", f"{int(bad.sum())} active contacts at time {moment!r} s have no finite "
                                        f"line (first: pair ({int(p[c])}, {int(q[c])})): check 'position', "
                                        f"'arm_p' and 'arm_q' there")
            m = int(on.sum())
            cell_data = {"p": p[on], "q": q[on], "q_is_wall": wall[on]}
            for n in contact_names:
                cell_data[n] = _vtk_array(snap.variables[f"contact/{n}"].values[on], dim)
            name = f"contacts_{t:06d}.vtu"
            _write_vtu(outdir / name, _points(np.concatenate([a, b])), "line",
                       np.stack([np.arange(m), np.arange(m, 2 * m)], axis=1), {}, cell_data)
            written["contacts"].append((moment, name))
        del values
        release_memory()  # glibc keeps a block's freed heap otherwise: the resident size creeps up
    for series, path in targets.items():
        _write_pvd(path, written[series])
    return targets
