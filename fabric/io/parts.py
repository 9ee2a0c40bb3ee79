"""A parts archive: one contact history as a directory of time-partitioned archives.

Independent writers (parallel ``fabric convert`` workers, dask workers, appends) each write
a complete single-file archive for their range of snapshots and commit it as a part;
nothing is copied, and readers see one history (:func:`open_parts`, reached through
:func:`fabric.open_archive`).

Format (a contract: other tools read it)
----------------------------------------
``DIR/fabric-parts.json``
    The manifest, JSON: ``{"fabric_parts_format": 1, "parts": [...], "layout": {...}}``.
    It alone says which parts exist. Each entry of ``parts`` has ``file`` (a name in DIR),
    ``time`` (its snapshot times [s], a list) and ``step`` (its integer steps, or null);
    ``layout`` (written with the first part) holds what every part must share: the
    variables (``{name: [dims, dtype]}``, dtype ``"bool"``, ``"str"`` or numpy's code),
    the sizes of every dim but ``time`` and ``contact``, the codec (``"zstd 1"``), the
    :data:`~fabric.io.archive.SERIES_ATTRS` global attributes, the series attributes of
    variables (``contact_point``, ``units``) and a SHA-256 of each static variable's values.
``DIR/part-NNNNNN.nc``
    A part: a complete archive exactly as :func:`fabric.io.to_archive` writes it (format 2),
    openable on its own. Parts' times, and steps where they have steps, do not overlap;
    their order in the history is their first time (the manifest lists them in commit
    order). A ``part-*.nc`` that the manifest does not list is not part of the archive (a
    commit killed between moving the file in and rewriting the manifest); dot-files are the
    writers' lock and temporaries.

The history they make (what :func:`open_parts` returns, identical to a single-file archive
of the same snapshots written by one writer): the parts' snapshots in time order; contacts
matched by ``(p, q)`` across parts, numbered in order of first appearance over time (the
pairs new in a part after all pairs of earlier parts, in that part's own column order);
where a part does not hold a contact, that variable's fill value (NaN for floats, False
for bool, netCDF's default fill for integers); per-contact static variables (``p``, ``q``,
...) from the first part holding the contact; global attributes of the first part, plus
those of later parts it lacks (an append's rule), and ``history`` every part's lines in
time order.

Committing (:func:`commit_part`) holds the directory's lock (:mod:`fabric.io.locking`),
checks the part against the manifest's layout and the other parts' ranges, renames the
file into the directory and then atomically replaces the manifest (temporary, fsync,
rename, fsync of the directory): a part is visible once the manifest lists it, whole.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from dask.base import tokenize
from dask.highlevelgraph import HighLevelGraph
import xarray as xr

from . import archive as _archive
from .archive import (SERIES_ATTRS, SERIES_VAR_ATTRS, ArchiveError, ArchiveLayout, Codec, ContactIndex, archived_steps,
                      check_series, codec_of, fill_value, open_netcdf, refuse_input_as_output, resolve_codec)
from .locking import LOCK_TIMEOUT, archive_lock

__all__ = ["MANIFEST", "PARTS_FORMAT", "create", "is_parts_archive", "PartDescription", "describe_part",
           "commit_part", "append_part", "open_parts", "pack"]

#: The manifest's file name, and the format version it declares.
MANIFEST = "fabric-parts.json"
PARTS_FORMAT = 1
_PART = "part-{:06d}.nc"


# ---------------------------------------------------------------------------------------
# The directory and its manifest
# ---------------------------------------------------------------------------------------


def is_parts_archive(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a directory holding a parts manifest."""
    return (Path(path) / MANIFEST).is_file()


def part_count(directory: str | os.PathLike) -> int:
    """How many parts the parts archive ``directory`` lists (0: created, nothing committed yet)."""
    return len(_read_manifest(Path(directory))["parts"])


def require_parts_archive(path: Path) -> None:
    """ArchiveError unless ``path`` is a parts archive (a directory with its manifest)."""
    if not path.exists():
        raise FileNotFoundError(f"no parts archive at {path}: no such directory")
    if not is_parts_archive(path):
        raise ArchiveError(f"{path} is a directory but not a parts archive (it has no {MANIFEST}): give an "
                           "archive file, or make the directory a parts archive with fabric.io.parts.create")


def create(directory: str | os.PathLike) -> Path:
    """Make ``directory`` an empty parts archive (it may exist, empty); nothing if it is one.

    Raises
    ------
    ArchiveError
        If ``directory`` exists, is not empty and is not a parts archive.
    """
    directory = Path(directory)
    if not directory.parent.is_dir():
        raise FileNotFoundError(f"cannot create parts archive {directory}: directory {directory.parent} "
                                "does not exist")
    directory.mkdir(exist_ok=True)
    with archive_lock(directory):
        if is_parts_archive(directory):
            return directory
        others = [p.name for p in directory.iterdir() if not p.name.startswith(".")]
        if others:
            raise ArchiveError(f"{directory} is not empty ({', '.join(sorted(others)[:3])}, ...) and not a parts "
                               "archive: choose a new or empty directory")
        _write_manifest(directory, {"fabric_parts_format": PARTS_FORMAT, "parts": [], "layout": None})
    return directory


def _read_manifest(directory: Path) -> dict:
    path = directory / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise ArchiveError(f"{directory} is not a parts archive: it has no {MANIFEST}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ArchiveError(f"{path} is not a parts manifest: {err}") from None
    version = manifest.get("fabric_parts_format") if isinstance(manifest, dict) else None
    if version is None:
        raise ArchiveError(f"{path} is not a parts manifest: no 'fabric_parts_format'")
    if int(version) > PARTS_FORMAT:
        raise ArchiveError(f"{path} has parts format {version}; this fabric reads format {PARTS_FORMAT}")
    return manifest


def _write_manifest(directory: Path, manifest: dict) -> None:
    tmp = directory / f".{MANIFEST}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w") as f:
            # compact, in one string: json's C encoder (with indent= it runs in Python, ~3x slower,
            # and a conversion rewrites the manifest, which lists every snapshot, at each commit)
            f.write(json.dumps(manifest))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, directory / MANIFEST)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(directory)


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------------------
# Committing a part
# ---------------------------------------------------------------------------------------


def _jsonable(value) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _describe_part(file: Path) -> tuple[dict, dict]:
    """The manifest entry of the archive ``file`` and the layout it brings (netCDF4 metadata,
    its times and steps, and its static values' digests)."""
    with open_netcdf(file, "r", shown_as=file) as nc:
        nc.set_auto_maskandscale(False)
        layout = ArchiveLayout.from_netcdf(nc)
        variables = {}
        for name, var in layout.variables.items():
            kind = "bool" if var.dtype == bool else "str" if var.dtype.kind == "U" else var.dtype.str
            variables[name] = [list(var.dims), kind]
        static = {}
        for name, var in layout.variables.items():
            if not var.timed and not var.per_contact:
                values = np.asarray(nc[name][:])
                values = values.astype(str) if var.dtype.kind == "U" else values
                static[name] = hashlib.sha256(repr((values.shape, values.tolist())).encode()).hexdigest()
        attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
        var_attrs = {}
        for name in nc.variables:
            found = {k: _jsonable(nc[name].getncattr(k)) for k in SERIES_VAR_ATTRS if k in nc[name].ncattrs()}
            if found:
                var_attrs[name] = found
        codec = codec_of(nc)
        times = np.asarray(nc["time"][:]) if "time" in nc.variables else np.empty(0)
        steps = archived_steps(nc)
        sizes = {d: len(v) for d, v in nc.dimensions.items() if d not in ("time", "contact")}
    if not len(times):
        raise ArchiveError(f"{file} holds no snapshots: a part needs at least one")
    entry = {"file": None, "time": times.tolist(), "step": None if steps is None else steps.tolist()}
    shared = {"variables": variables, "sizes": sizes, "codec": None if codec is None else str(codec),
              "attrs": {k: _jsonable(attrs[k]) for k in SERIES_ATTRS if k in attrs}, "variable_attrs": var_attrs,
              "static": static}
    return entry, shared


@dataclass(frozen=True)
class PartDescription:
    """What the manifest records of a finished part (:func:`describe_part`), read by the
    process that wrote it, and the identity of the file it was read from.

    A parallel conversion's workers describe the parts they write, so that the committing
    process does not open each part again (~15-30 ms a part of netCDF4/HDF5 metadata, in the
    one serial process): :func:`commit_part` takes the description where the file at hand is
    still that file (same size, modification time [ns] and inode), and checks it against the
    archive's layout and parts as it checks one it reads itself.
    """

    entry: dict
    shared: dict
    size: int
    mtime_ns: int
    inode: int

    def describes(self, file: str | os.PathLike) -> bool:
        """Whether ``file`` is the very file described (unchanged since)."""
        try:
            st = os.stat(file)
        except OSError:
            return False
        return (st.st_size, st.st_mtime_ns, st.st_ino) == (self.size, self.mtime_ns, self.inode)


def describe_part(file: str | os.PathLike) -> PartDescription:
    """The manifest entry and layout of the finished archive ``file`` (closed, complete), for
    :func:`commit_part` ``description=``.

    Raises
    ------
    ArchiveError
        If ``file`` is not a fabric archive or holds no snapshots (what :func:`commit_part`
        raises for it).
    """
    file = Path(file)
    before = os.stat(file)
    entry, shared = _describe_part(file)
    st = os.stat(file)
    if (st.st_size, st.st_mtime_ns, st.st_ino) != (before.st_size, before.st_mtime_ns, before.st_ino):
        raise ArchiveError(f"{file} changed while it was described: a finished part is written once, then committed")
    return PartDescription(entry, shared, st.st_size, st.st_mtime_ns, st.st_ino)


def _refuse_misfit(shared: dict, layout: dict, file, first) -> None:
    """ArchiveError where the part at ``file`` does not fit the archive's layout (that of
    its first part, ``first``), naming both."""
    def fail(what):
        raise ArchiveError(f"{file} does not fit the parts archive: {what} (the archive's layout is that of {first})")

    mine, theirs = shared["variables"], layout["variables"]
    for name in sorted(set(mine) | set(theirs)):
        if name not in mine:
            fail(f"variable {name!r} of {first} is missing from it")
        if name not in theirs:
            fail(f"variable {name!r} is not in {first}")
        if mine[name] != theirs[name]:
            fail(f"variable {name!r} has dims {tuple(mine[name][0])} and dtype {mine[name][1]}, "
                 f"{first} dims {tuple(theirs[name][0])} and dtype {theirs[name][1]}")
    for dim in sorted(set(shared["sizes"]) | set(layout["sizes"])):
        if shared["sizes"].get(dim) != layout["sizes"].get(dim):
            fail(f"dim {dim!r} has size {shared['sizes'].get(dim)}, in {first} {layout['sizes'].get(dim)}")
    if shared["codec"] != layout["codec"]:
        fail(f"it is compressed with {shared['codec']}, {first} with {layout['codec']} (one codec per archive)")
    try:
        check_series(layout["attrs"], shared["attrs"], first, file)
        for name, attrs in shared["variable_attrs"].items():
            check_series(layout["variable_attrs"].get(name, {}), attrs, first, file, variable=name)
    except ArchiveError as err:
        fail(str(err))
    for name, digest in shared["static"].items():
        if layout["static"].get(name) != digest:
            fail(f"the values of static variable {name!r} differ from those of {first}")


def _refuse_overlap(entry: dict, parts: list[dict], file, directory: Path) -> None:
    for key, unit in (("time", " s"), ("step", "")):
        mine = entry[key]
        if mine is None:
            continue
        for other in parts:
            theirs = other[key]
            if theirs is None:
                continue
            if mine[0] <= theirs[-1] and theirs[0] <= mine[-1]:
                raise ArchiveError(
                    f"{file} overlaps part {directory / other['file']}: its {key}s {mine[0]!r}-{mine[-1]!r}{unit} "
                    f"and that part's {theirs[0]!r}-{theirs[-1]!r}{unit} intersect; a part holds a range of "
                    "snapshots no other part holds"
                )


def commit_part(directory: str | os.PathLike, finished_file: str | os.PathLike, *,
                description: PartDescription | None = None, lock_timeout: float | None = LOCK_TIMEOUT) -> Path:
    """Move a finished single-file archive into a parts archive as one more part.

    Parameters
    ----------
    directory : path-like
        The parts archive; created (:func:`create`) if it does not exist.
    finished_file : path-like
        A complete archive written by :func:`fabric.io.to_archive` (closed), holding a
        range of snapshots no part holds. It is moved (renamed where it is on the same
        file system, else copied and then removed): on success it is gone from where it was.
    description : PartDescription, optional
        The file's :func:`describe_part`, taken by the process that wrote it: used (not
        read again from the file) where the file is unchanged since (size, modification
        time, inode), else the file is read. The checks below are the same either way.
    lock_timeout : float or None
        Seconds to wait for another committer (:func:`~fabric.io.locking.archive_lock`).

    Returns
    -------
    pathlib.Path
        The part's path in ``directory``.

    Raises
    ------
    ArchiveError
        If the file is not a fabric archive, holds no snapshots, overlaps a part in time
        or steps, or does not fit the archive's layout, codec or series (engine, dt and
        time origin, columns, conventions): the message names the file and the part. The
        directory and the file are then unchanged.
    ArchiveBusy
        If another committer holds the lock for longer than ``lock_timeout``.

    Notes
    -----
    The file becomes visible in one step, the atomic rename of the manifest: a process
    killed before it leaves the archive as it was (at most an unlisted ``part-*.nc``).
    """
    directory, file = Path(directory), Path(finished_file)
    if not file.is_file():
        raise FileNotFoundError(f"no finished part at {file}")
    if not directory.exists():
        create(directory)
    require_parts_archive(directory)
    with archive_lock(directory, lock_timeout):
        manifest = _read_manifest(directory)
        if description is not None and description.describes(file):
            entry, shared = dict(description.entry), description.shared
        else:
            entry, shared = _describe_part(file)
        if manifest["layout"] is None:
            manifest["layout"] = shared
        else:
            _refuse_misfit(shared, manifest["layout"], file, directory / _first(manifest)["file"])
        _refuse_overlap(entry, manifest["parts"], file, directory)
        taken = {p["file"] for p in manifest["parts"]} | {p.name for p in directory.glob("part-*.nc")}
        number = len(manifest["parts"]) + 1
        while _PART.format(number) in taken:
            number += 1
        entry["file"] = _PART.format(number)
        target = directory / entry["file"]
        _move_in(file, target)
        manifest["parts"].append(entry)
        _write_manifest(directory, manifest)
    return target


def _first(manifest: dict) -> dict:
    return min(manifest["parts"], key=lambda p: p["time"][0])


def _move_in(file: Path, target: Path) -> None:
    """``file`` durable at ``target`` (rename, or copy across file systems), then gone."""
    with open(file, "rb") as f:
        os.fsync(f.fileno())
    try:
        os.replace(file, target)
    except OSError as err:
        if err.errno != errno.EXDEV:
            raise
        tmp = target.parent / f".{target.name}.fabric-tmp-{os.getpid()}"
        try:
            shutil.copyfile(file, tmp)
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        file.unlink()
    _fsync_dir(target.parent)


# ---------------------------------------------------------------------------------------
# Appending: to_archive(source, DIR, mode="a")
# ---------------------------------------------------------------------------------------


def append_part(source: xr.Dataset | Iterable[xr.Dataset], directory: str | os.PathLike, *,
                chunks: Mapping[str, int] | None = None, compression: str | Codec | None = None,
                attrs: Mapping[str, Any] | None = None, progress: bool = False,
                lock_timeout: float | None = LOCK_TIMEOUT) -> Path:
    """Add snapshots to a parts archive as new parts (what ``to_archive(..., DIR, mode="a")`` does).

    Snapshots the archive holds already (by step where it has steps, else by time) are
    skipped, as an append to a single file skips them; the others become one part per run
    of them between existing parts (so that no part overlaps another). Each part is written
    to a temporary beside the parts, then committed (:func:`commit_part`).

    Parameters are those of :func:`fabric.io.to_archive`; ``compression`` must be the
    archive's codec (or None).

    Returns
    -------
    pathlib.Path
        ``directory``.

    Raises
    ------
    ArchiveError
        A snapshot whose step is archived at another time, one inside a part's range that
        the part does not hold, another codec, or (from the commit) another layout or series.
    """
    directory = Path(directory)
    require_parts_archive(directory)
    manifest = _read_manifest(directory)
    codec = resolve_codec(compression)
    if manifest["layout"] is not None and codec is not None and str(codec) != manifest["layout"]["codec"]:
        raise ArchiveError(f"{directory} is compressed with {manifest['layout']['codec']}; an append keeps the "
                           f"archive's codec, so {codec} cannot be appended: omit the compression options")
    if codec is None and manifest["layout"] is not None and manifest["layout"]["codec"] is not None:
        codec = _codec_from_text(manifest["layout"]["codec"])
    parts = sorted(manifest["parts"], key=lambda p: p["time"][0])
    runs = _runs(_snapshot_blocks(source), parts, directory, manifest)
    n = 0
    for run in runs:
        tmp = directory / f".part-tmp-{os.getpid()}-{n}.nc"
        try:
            _archive.to_archive(run, tmp, mode="w", chunks=chunks, compression=codec, attrs=attrs,
                                progress=progress, lock_timeout=lock_timeout)
            commit_part(directory, tmp, lock_timeout=lock_timeout)
        finally:
            tmp.unlink(missing_ok=True)  # gone already where the commit moved it
        n += 1
    return directory


def replace_snapshot(directory: str | os.PathLike, snapshot: xr.Dataset) -> bool:
    """:func:`fabric.io.join.replace_snapshot` in the part that holds ``snapshot``'s time,
    under the archive's lock (an append's join: the archive's last snapshot read again
    with its successor). The part is rewritten copy-on-write, its manifest entry (times,
    steps, static values) stays true. False if no part holds that time or nothing changed."""
    from .join import replace_snapshot as replace_in_file

    directory = Path(directory)
    require_parts_archive(directory)
    t = float(snapshot["time"].values[0])
    with archive_lock(directory):
        for entry in _read_manifest(directory)["parts"]:
            if t in entry["time"]:
                return replace_in_file(directory / entry["file"], snapshot)
    return False


def codec(directory: str | os.PathLike) -> Codec | None:
    """The codec every part of the parts archive shares (None while it has no part)."""
    directory = Path(directory)
    require_parts_archive(directory)
    layout = _read_manifest(directory)["layout"]
    return None if layout is None or layout["codec"] is None else _codec_from_text(layout["codec"])


def _codec_from_text(text: str) -> Codec:
    words = text.replace("+", " ").split()
    if words[0] == "none":
        return Codec("none")
    return Codec(words[0], int(words[1]), "shuffle" in words)


def _snapshot_blocks(source) -> Iterator[xr.Dataset]:
    """Blocks of the source with a ``time`` dim (a dask history in blocks of 64 snapshots)."""
    if isinstance(source, xr.Dataset):
        if "time" not in source.dims:
            yield _archive.as_time_block(source, None)
            return
        for start in range(0, source.sizes["time"], 64):
            yield source.isel(time=slice(start, start + 64))
        return
    for snapshot in source:
        yield _archive.as_time_block(snapshot, None)


def _runs(blocks: Iterator[xr.Dataset], parts: list[dict], directory: Path, manifest: dict) -> Iterator[Iterator]:
    """The new snapshots, as one iterator of blocks per gap between existing parts."""
    by_step = manifest["layout"] is not None and all(p["step"] is not None for p in parts)
    blocks = iter(blocks)
    checked = False

    def classified() -> Iterator[tuple[int, xr.Dataset]]:
        nonlocal checked
        for block in blocks:
            if not checked and manifest["layout"] is not None:
                check_series(manifest["layout"]["attrs"], block.attrs, directory, "the appended data")
                checked = True
            t = np.asarray(block["time"].values)
            key = np.asarray(block["step"].values) if by_step and "step" in block.variables else t
            use_steps = by_step and "step" in block.variables
            gaps = np.zeros(len(t), np.int64)
            keep = np.ones(len(t), bool)
            for g, part in enumerate(parts):
                held = np.asarray(part["step" if use_steps else "time"])
                inside = (key >= held[0]) & (key <= held[-1])
                if inside.any():
                    found = np.isin(key[inside], held)
                    if not found.all():
                        k = key[inside][~found][0].item()
                        raise ArchiveError(f"snapshot {'step' if use_steps else 'time'} {k!r} falls inside part "
                                           f"{directory / part['file']} ({held[0].item()!r}-{held[-1].item()!r}) but that part "
                                           "does not hold it: parts cannot interleave")
                    if use_steps:
                        at = np.asarray(part["time"])[np.searchsorted(held, key[inside])]
                        if np.any(at != t[inside]):
                            i = int(np.flatnonzero(at != t[inside])[0])
                            raise ArchiveError(
                                f"step {key[inside][i]} is archived in {directory / part['file']} at time {float(at[i])!r} s, "
                                f"but the appended data put it at {float(t[inside][i])!r} s: another dt or time origin")
                    keep &= ~inside
                gaps += key > held[-1]
            for g in np.unique(gaps[keep]):
                yield int(g), block.isel(time=np.flatnonzero(keep & (gaps == g)))

    stream = classified()
    current = next(stream, None)
    def run(gap):
        nonlocal current
        while current is not None and current[0] == gap:
            yield current[1]
            current = next(stream, None)

    while current is not None:
        yield run(current[0])


# ---------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------


def open_parts(directory: str | os.PathLike, chunks: Mapping[str, int] | None = None) -> xr.Dataset:
    """Open a parts archive lazily as one history (what :func:`fabric.open_archive` does on a directory).

    Parameters
    ----------
    directory : path-like
        The parts archive.
    chunks : mapping, optional
        Dask chunk lengths, as for :func:`fabric.io.open_archive`; along ``time`` within
        each part (a part boundary is always a chunk boundary).

    Returns
    -------
    xarray.Dataset
        Dask-backed, nothing computed: identical (after ``.load()``) to the single-file
        archive one writer would make of the same snapshots (the module docstring says
        how parts are joined). The manifest, each part's header, times, steps and
        contact identities (``p``, ``q``) are read; no other variable is. ``.close()``
        closes every part.

    Raises
    ------
    ArchiveError
        If the directory is not a parts archive, holds no parts, or a part is missing or
        not an archive.
    """
    directory = Path(directory)
    manifest = _read_manifest(directory)
    if not manifest["parts"]:
        raise ArchiveError(f"{directory} is a parts archive without parts yet: commit one first")
    entries = sorted(manifest["parts"], key=lambda p: p["time"][0])
    opened = []
    try:
        for entry in entries:
            path = directory / entry["file"]
            if not path.is_file():
                raise ArchiveError(f"part {path} of the parts archive {directory} is missing")
            opened.append(_archive.open_archive_file(path, chunks, load=("p", "q")))  # the join needs them
        combined = _combine(opened, chunks)
    except BaseException:
        for ds in opened:
            ds.close()
        raise
    combined.encoding["fabric_parts_format"] = int(manifest["fabric_parts_format"])
    combined.encoding["parts"] = [str(directory / e["file"]) for e in entries]
    combined.set_close(lambda: [ds.close() for ds in opened])
    return combined


def _combine(opened: list[xr.Dataset], chunks: Mapping[str, int] | None) -> xr.Dataset:
    import dask.array as da  # here: committing parts (a conversion's parent) needs no dask.array

    first = opened[0]
    index = ContactIndex(np.empty(0), np.empty(0)) if "contact" in first.dims else None
    columns, new = [], []
    for ds in opened:
        if index is None:
            continue
        p, q = ds["p"].values, ds["q"].values
        cols, is_new = index.columns(p, q)
        index.add(p[is_new], q[is_new])
        columns.append(cols)
        new.append(np.flatnonzero(is_new))
    n_contact = index.size if index is not None else 0
    contact_chunk = None
    if index is not None:
        own = max(first.chunksizes["contact"]) if first.sizes["contact"] else 1
        contact_chunk = (chunks or {}).get("contact") or own
    variables = {}
    for name, var in first.variables.items():
        timed, per_contact = "time" in var.dims, "contact" in var.dims
        if name == "time":
            data = np.concatenate([ds["time"].values for ds in opened])
        elif timed and per_contact:
            data = da.concatenate([_aligned(ds.variables[name], cols, n_contact, contact_chunk)
                                   for ds, cols in zip(opened, columns)], axis=0)
        elif timed:
            data = da.concatenate([_dask(ds.variables[name]) for ds in opened], axis=var.dims.index("time"))
        elif per_contact:
            data = da.concatenate([_dask(ds.variables[name])[tuple(
                idx if d == "contact" else slice(None) for d in var.dims)] for ds, idx in zip(opened, new)],
                axis=var.dims.index("contact"))
            data = data.rechunk({var.dims.index("contact"): contact_chunk})
        else:
            data = var.data
        variables[name] = xr.Variable(var.dims, data, var.attrs, var.encoding)
    attrs = dict(first.attrs)
    for ds in opened[1:]:
        attrs.update({k: v for k, v in ds.attrs.items() if k not in attrs})
    lines = [ds.attrs["history"] for ds in opened if ds.attrs.get("history")]
    if lines:
        attrs["history"] = "\n".join(lines)
    out = xr.Dataset(variables, attrs=attrs).set_coords([c for c in first.coords if c in variables])
    out.encoding.update(first.encoding)
    return out


def _dask(var: xr.Variable):
    import dask.array as da

    return var.data if isinstance(var.data, da.Array) else da.from_array(var.values, chunks=-1)


def _aligned(var: xr.Variable, cols: np.ndarray, n_contact: int, chunk: int):
    """A part's (time, contact, ...) variable on the archive's contact columns, lazily:
    its columns moved to theirs, the fill value where the part lacks a contact.

    One task per output chunk, reading only the part's chunks that hold its columns (dask's
    fancy indexing plus a rechunk built graphs 10x slower, which dominated the open)."""
    import dask.array as da

    data = _dask(var)
    if any(len(c) > 1 for c in data.chunks[2:]):
        data = data.rechunk({axis: -1 for axis in range(2, data.ndim)})
    fill = var.dtype.type(fill_value(var.dtype, raw=True))
    n_own = data.shape[1]
    if np.array_equal(cols, np.arange(n_own)):  # the part's columns come first, in order: pad, no gather
        if n_contact > n_own:
            name = "fabric-parts-fill-" + tokenize(data.name, n_contact, chunk)
            pad = da.full((data.shape[0], n_contact - n_own) + data.shape[2:], fill, dtype=var.dtype,
                          chunks=(data.chunks[0], chunk) + data.chunks[2:], name=name)
            data = da.concatenate([data, pad], axis=1)
        return data if set(data.chunks[1][:-1]) <= {chunk} else data.rechunk({1: chunk})
    source = np.full(n_contact, -1, np.int64)
    source[cols] = np.arange(n_own)
    edges = np.cumsum((0,) + data.chunks[1])
    out_chunks = tuple(min(chunk, n_contact - start) for start in range(0, n_contact, chunk)) or (0,)
    name = "fabric-parts-align-" + tokenize(data.name, source, chunk)
    trailing = (0,) * (data.ndim - 2)
    graph = {}
    for j, start in enumerate(np.cumsum((0,) + out_chunks[:-1])):
        wanted = source[start:start + out_chunks[j]]
        held = wanted >= 0
        block_of = np.searchsorted(edges, wanted[held], side="right") - 1
        blocks = np.unique(block_of)
        # positions of the wanted columns in the concatenation of those blocks
        offsets = np.cumsum(np.concatenate([[0], np.diff(edges)[blocks]]))[:-1]
        local = wanted[held] - edges[block_of] + offsets[np.searchsorted(blocks, block_of)]
        for i in range(len(data.chunks[0])):
            inputs = [(data.name, i, int(b), *trailing) for b in blocks]
            graph[(name, i, j, *trailing)] = (_gather, inputs, held, local, fill, data.chunks[0][i],
                                             data.shape[2:], var.dtype)
    hlg = HighLevelGraph.from_collections(name, graph, dependencies=[data])
    return da.Array(hlg, name, chunks=(data.chunks[0], out_chunks) + data.chunks[2:], dtype=var.dtype,
                    meta=np.empty((0,) * data.ndim, var.dtype))


def _gather(inputs, held, local, fill, n_time, trailing, dtype):
    """One output chunk: the wanted columns of the input chunks, fill elsewhere."""
    out = np.full((n_time, len(held)) + tuple(trailing), fill, dtype)
    if inputs:
        out[:, held] = np.concatenate(inputs, axis=1)[:, local]
    return out


# ---------------------------------------------------------------------------------------
# Packing
# ---------------------------------------------------------------------------------------


def pack(directory: str | os.PathLike, out: str | os.PathLike, *, compression: str | Codec | None = None,
         level: int | None = None, shuffle: bool | None = None, progress: bool = False,
         lock_timeout: float | None = LOCK_TIMEOUT) -> Path:
    """One single-file archive of a parts archive, for sharing: identical when opened.

    Parameters
    ----------
    directory : path-like
        The parts archive.
    out : path-like
        The file to write (replaced atomically); not inside ``directory``.
    compression, level, shuffle
        The codec (default: the parts' own), as for :func:`fabric.io.to_archive`.
    progress : bool
        A line on stderr per written time block.
    lock_timeout : float or None
        Seconds to wait for another writer of ``out``.

    Returns
    -------
    pathlib.Path
        ``out``. ``open_archive(out)`` is identical to ``open_archive(directory)``,
        ``history`` included (the parts' lines; packing adds none).
    """
    directory, out = Path(directory), Path(out)
    require_parts_archive(directory)
    refuse_input_as_output(out, [directory])
    if out.resolve().parent == directory.resolve():
        raise ArchiveError(f"the packed file {out} would be inside the parts archive {directory}: write it elsewhere")
    codec = resolve_codec(compression, level, shuffle)
    # No lock on the directory: the manifest is read once (replaced atomically) and committed
    # parts never change, so commits may go on while this copies what was there.
    layout = _read_manifest(directory)["layout"]
    ds = open_parts(directory)
    try:
        codec = codec or (None if layout is None or layout["codec"] is None else _codec_from_text(layout["codec"]))
        with archive_lock(out, lock_timeout):
            return _archive.write_archive_locked(ds, out, "w", None, codec, None, progress, history_line=False)
    finally:
        ds.close()
