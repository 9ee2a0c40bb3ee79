"""The streaming netCDF archive: ``to_archive`` writes, ``open_archive`` reads lazily.

An archive is one netCDF4 (HDF5) file holding a contact history in the data contract
(DESIGN.md): contact variables on ``(time, contact[, i[, j]])``,
particle variables on ``(time, particle[, i])``, per-snapshot variables on ``(time, ...)``,
the contact identity ``p``, ``q`` on ``contact``, and static variables.

Layout
------
* ``time`` and ``contact`` are unlimited netCDF dimensions: snapshots are appended along
  ``time``; a pair first seen in a later snapshot gets a new column at the end of
  ``contact``. Incoming contacts are matched to columns by ``(p, q)``, so a pair that
  separates and touches again keeps its column. Columns are never reordered or removed.
  Where a column did not exist yet, or the pair is absent from a snapshot, the file's fill
  value reads back: NaN for floats, False for ``active`` (and any bool), the netCDF default
  fill (e.g. -2147483647 for int32) for integer contact variables.
* Every other dimension (``particle``, ``i``, ``j``, ...) is fixed by the first snapshot;
  an append must bring the same sizes, and the same values for static variables such as
  the ``particle`` and ``i`` coordinates.
* Numeric variables are compressed with zstd level 1, no shuffle, by default (zlib, any
  level, with or without shuffle, or none on request: :class:`Codec`), chunked ``(T, C,
  whole trailing dims)`` (``(T, P, ...)`` for particles): see :data:`DEFAULT_CHUNKS` for
  the choice and its reasons. One file holds one codec: an append keeps the archive's.
* bool is stored as int8 with the attribute ``dtype = "bool"`` (xarray's convention).
* Strings (static only: component labels) are fixed-width UTF-8 characters with a
  ``string<N>`` dim and ``_Encoding = "utf-8"`` (xarray's convention), not netCDF
  strings: HDF5 2.2 crashed reopening a file with a variable-length string variable
  while another handle held it. That is archive format 2; format 1 archives (netCDF
  strings) are read and appended as they are.

Crash safety
------------
A new archive is written to a temporary file in the target directory, flushed, fsynced
and atomically renamed over ``path``. An append copies the archive to a temporary file,
appends there, and renames the copy over the original (copy-on-write). HDF5 has no
journal: a process killed while the library holds dirty metadata (B-trees, heaps, the
superblock) can leave a file that no longer opens, and an in-file commit marker lives in
that same metadata, so it cannot protect the file. Copy-on-write costs one file copy per
``to_archive(mode="a")`` call (not per snapshot; the kernel's ``copy_file_range`` does it,
a reflink on XFS/btrfs); stream many snapshots per call. A killed writer leaves a
``.<name>.fabric-tmp-<pid>`` file beside the archive; the next ``to_archive`` on that path
removes those whose process is gone.

Concurrency and series
----------------------
Every ``to_archive`` call holds the archive's writer lock (:mod:`fabric.io.locking`): a
second writer waits for the first to commit, then appends to what it committed, instead of
both appending to copies of the same file. An append must continue the same series:
snapshots are matched by ``step`` where the archive has steps (a step archived at another
time is an error: another dt or time origin), and the :data:`SERIES_ATTRS` must agree
(:func:`check_series`). A directory is a parts archive (:mod:`fabric.io.parts`): appends
add parts, and :func:`open_archive` joins them.
"""

from __future__ import annotations

import concurrent.futures
import datetime as _dt
import os
import re
import shutil
import sys
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import dask
import dask.threaded
import netCDF4
import numpy as np
import xarray as xr
from dask.base import get_scheduler

from ..errors import ArchiveError
from ..schema import VARIABLES
from .locking import LOCK_TIMEOUT, ArchiveBusy, archive_lock

__all__ = ["to_archive", "open_archive", "ArchiveError", "ArchiveBusy", "Codec", "resolve_codec", "codec_of", "CODECS",
           "DEFAULT_CODEC", "DEFAULT_CHUNKS", "FORMAT_VERSION", "SERIES_ATTRS", "check_series"]

#: Global attribute marking a fabric archive, and its format version.
FORMAT_ATTR = "fabric_archive_format"
FORMAT_VERSION = 2
CONVENTIONS = "CF-1.10"

#: Default chunk lengths along ``time``, ``contact`` and ``particle``.
#:
#: A chunk of a 3-vector float64 variable is 16 x 256 x 3 x 8 B = 96 KiB uncompressed.
#: Reading one snapshot decompresses 16 snapshots' worth of data; reading the series of
#: one contact decompresses 256 contacts' worth. ``benchmarks/archive.py`` (400 snapshots
#: x 5000 contacts, 370 MB; ``benchmarks/results/archive.md``) measured this against
#: (32, 512), (64, 128), (8, 1024), snapshot-shaped (1, all contacts), series-shaped
#: (all times, 32) and contiguous layouts: a snapshot reads in 87-89 ms and one contact's
#: whole history in 100-101 ms, where every other compressed layout is 3-20x slower on one
#: of the two (snapshot-shaped 22 ms and 1.9 s, series-shaped 1.6 s and 23 ms; (32, 512)
#: about 2x slower on both); 100 consecutive contacts 188-198 ms, 100 scattered 1.8 s
#: (they touch every contact chunk, in any compressed layout). ``time`` is also
#: the write buffer: the writer holds 16 snapshots in memory and writes each chunk once,
#: whole, so no chunk is recompressed.
DEFAULT_CHUNKS: dict[str, int] = {"time": 16, "contact": 256, "particle": 256}

_INTERNAL_ATTRS = (FORMAT_ATTR,)
_TMP = re.compile(r"^\.(?P<name>.+)\.fabric-tmp-(?P<pid>\d+)$")


# ---------------------------------------------------------------------------------------
# The codec
# ---------------------------------------------------------------------------------------

#: Codecs the writer knows: name -> (default level, allowed levels).
CODECS: dict[str, tuple[int | None, range | None]] = {
    "zstd": (1, range(1, 23)),
    "zlib": (4, range(1, 10)),
    "none": (None, None),
}


@dataclass(frozen=True)
class Codec:
    """The HDF5 filters of an archive's variables: a compressor, its level, shuffle or not.

    Attributes
    ----------
    name : {"zstd", "zlib", "none"}
        The compressor (netCDF-C's built-in zstd and deflate filters), or none.
    level : int or None
        zstd 1-22, zlib 1-9; None for ``"none"``.
    shuffle : bool
        The byte-shuffle filter before zlib (netCDF4 sets it with zlib only). It slows
        writing and reading (zlib 4 on the LAMMPS series: 18 against 21 MB/s written, 112
        against 142 MB/s read) and moves the ratio by a few per cent either way; zstd 1
        without it beats both, so the default is off (``benchmarks/results/codec.md``).
    """

    name: str
    level: int | None = None
    shuffle: bool = False

    def __str__(self) -> str:
        if self.name == "none":
            return "none"
        return f"{self.name} {self.level}{' + shuffle' if self.shuffle else ''}"

    def netcdf4_kwargs(self) -> dict[str, Any]:
        """Keywords of ``netCDF4.Dataset.createVariable`` that set these filters."""
        if self.name == "none":
            return {"compression": None, "shuffle": False}
        return {"compression": self.name, "complevel": self.level, "shuffle": self.shuffle}


#: The default codec: zstd 1 without shuffle. On the LAMMPS fixture series it compresses
#: better than the old default, zlib 4 + shuffle (1.86 against 1.79), and writes 3x and
#: reads 2.3x faster; zstd 3-9 gain under 1 % of ratio (benchmarks/results/codec.md).
DEFAULT_CODEC = Codec("zstd", 1, False)


def resolve_codec(
    compression: str | Codec | None = None,
    level: int | None = None,
    shuffle: bool | None = None,
    complevel: int | None = None,
) -> Codec | None:
    """The codec asked for, checked; None where nothing was asked.

    Parameters
    ----------
    compression : {"zstd", "zlib", "none"} or Codec, optional
        The compressor.
    level : int, optional
        Its level (default: zstd 1, zlib 4).
    shuffle : bool, optional
        The shuffle filter (default off; zlib only).
    complevel : int, optional
        Legacy (the option before ``compression=``), meaning what it always meant: zlib
        at that level with shuffle, 0 for none. Not together with the others.

    Returns
    -------
    Codec or None
        None when all four are None: a new archive then gets :data:`DEFAULT_CODEC`, an
        append the archive's own codec.

    Raises
    ------
    ValueError
        An unknown codec name, a level out of the codec's range, a level with ``"none"``,
        shuffle with another codec than zlib, or ``complevel`` together with the others.
    """
    if complevel is not None:
        if compression is not None or level is not None or shuffle is not None:
            raise ValueError("complevel= is the legacy spelling of compression='zlib', level=N, shuffle=True: "
                             "give either complevel= or compression=/level=/shuffle=, not both")
        if isinstance(complevel, bool) or not isinstance(complevel, (int, np.integer)) or not 0 <= complevel <= 9:
            raise ValueError(f"complevel must be 0-9 (zlib level with shuffle; 0: no compression), not {complevel!r}")
        return Codec("none") if complevel == 0 else Codec("zlib", int(complevel), True)
    if isinstance(compression, Codec):
        if level is not None or shuffle is not None:
            raise ValueError("a Codec carries its own level and shuffle: do not give level= or shuffle= with it")
        compression, level, shuffle = compression.name, compression.level, compression.shuffle
    if compression is None and level is None and shuffle is None:
        return None
    name = DEFAULT_CODEC.name if compression is None else str(compression).lower()
    if name not in CODECS:
        raise ValueError(f"unknown compression {compression!r}; expected one of {', '.join(CODECS)}")
    default, allowed = CODECS[name]
    if name == "none":
        if level is not None or shuffle:
            raise ValueError(f"compression 'none' takes no level and no shuffle (got level={level!r}, "
                             f"shuffle={shuffle!r})")
        return Codec("none")
    if shuffle and name != "zlib":
        raise ValueError(f"shuffle is available with zlib only (compression='zlib'): netCDF4 {netCDF4.__version__} "
                         f"sets the HDF5 shuffle filter only together with zlib, not with {name}")
    level = default if level is None else level
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or level not in allowed:
        raise ValueError(f"{name} level must be an integer {allowed.start}-{allowed.stop - 1}, not {level!r}")
    return Codec(name, int(level), bool(shuffle))


def refuse_other_codec(own: Codec | None, asked: Codec | None, path) -> None:
    """ArchiveError where an append to the archive at ``path`` (codec ``own``) asks for another."""
    if asked is not None and own is not None and asked != own:
        raise ArchiveError(
            f"{path} is compressed with {own}; an append keeps the archive's codec (one codec per file), so "
            f"{asked} cannot be appended: omit the compression options, or write a new archive"
        )


def codec_of(nc: netCDF4.Dataset) -> Codec | None:
    """The codec of an open archive's chunked variables (None if it has none).

    Raises
    ------
    ArchiveError
        If its variables use different codecs (fabric never writes such a file) or a
        filter fabric does not write (szip, bzip2, blosc).
    """
    found = {}
    for name, v in nc.variables.items():
        if not v.dimensions or v.dtype is str or v.dtype == np.dtype("S1") or v.chunking() == "contiguous":
            continue  # scalars and strings are stored uncompressed
        f = v.filters() or {}
        other = [k for k in ("szip", "bzip2", "blosc") if f.get(k)]
        if other:
            raise ArchiveError(f"variable {name!r} of {nc.filepath()} uses the {other[0]} filter, which "
                               "fabric does not write")
        if f.get("zstd"):
            codec = Codec("zstd", int(f["complevel"]), bool(f.get("shuffle")))
        elif f.get("zlib"):
            codec = Codec("zlib", int(f["complevel"]), bool(f.get("shuffle")))
        else:
            codec = Codec("none")
        found.setdefault(codec, name)
    if len(found) > 1:
        listed = "; ".join(f"{c} ({n!r}, ...)" for c, n in found.items())
        raise ArchiveError(f"{nc.filepath()} mixes codecs: {listed}")
    return next(iter(found), None)


# ---------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------


def to_archive(
    source: xr.Dataset | Iterable[xr.Dataset],
    path: str | os.PathLike,
    *,
    mode: str = "w",
    chunks: Mapping[str, int] | None = None,
    compression: str | Codec | None = None,
    level: int | None = None,
    shuffle: bool | None = None,
    complevel: int | None = None,
    attrs: Mapping[str, Any] | None = None,
    progress: bool = False,
    lock_timeout: float | None = LOCK_TIMEOUT,
) -> Path:
    """Write (or append) a contact history to a chunked, compressed netCDF4 archive.

    Parameters
    ----------
    source : xarray.Dataset or iterable of xarray.Dataset
        A history following the data contract (numpy- or dask-backed; written one time
        block of ``chunks["time"]`` snapshots at a time, so a dask history is never loaded
        whole), or snapshots, each with a length-1 ``time`` dim or a scalar ``time``
        coordinate, consumed one at a time. Snapshots may carry different contacts: they
        are matched to the archive's columns by ``(p, q)``.
    path : str or path-like
        The archive file. Its directory must exist. A parts archive (a directory,
        :mod:`fabric.io.parts`) takes ``mode="a"`` only: the snapshots become a new part.
    mode : {"w", "a"}
        ``"w"`` writes a new archive (replacing an existing file atomically). ``"a"``
        appends snapshots (creating the archive if ``path`` does not exist). Appended
        snapshots must be later than the archive's last one, except that snapshots already
        in the archive are skipped (matched by ``step`` where both have steps, else by
        time): after an interruption, append again from any snapshot up to the first one
        not yet archived. The appended data must be of the same series: the same
        :data:`SERIES_ATTRS` (dt and time origin, engine, columns, conventions) and, for a
        step already archived, the same time (:func:`check_series`).
    chunks : mapping, optional
        Chunk lengths for ``time``, ``contact``, ``particle`` (defaults
        :data:`DEFAULT_CHUNKS`; other dims are one chunk). Ignored on append: the
        archive keeps its own.
    compression : {"zstd", "zlib", "none"} or Codec, optional
        The compressor of every chunked variable (default zstd, :data:`DEFAULT_CODEC`).
        On append the archive keeps its own codec: one given here must be the same.
    level : int, optional
        Its level: zstd 1-22 (default 1), zlib 1-9 (default 4).
    shuffle : bool, optional
        The HDF5 shuffle filter before zlib (default off: slower, for a ratio a few per
        cent better or worse; netCDF4 sets it with zlib only).
    complevel : int, optional
        Legacy, as before ``compression=``: zlib at this level with shuffle, 0 for no
        compression (same as ``compression="zlib", level=complevel, shuffle=True``).
    attrs : mapping, optional
        Global attributes to add (or override) on top of the dataset's own.
    progress : bool
        Print a line to stderr after each written time block.
    lock_timeout : float or None
        Seconds to wait while another writer holds the archive's lock
        (:mod:`fabric.io.locking`; default 600), None without limit.

    Returns
    -------
    pathlib.Path
        The archive's path.

    Raises
    ------
    ArchiveBusy
        If another writer holds the archive's lock for longer than ``lock_timeout``.
    FileNotFoundError
        If the directory of ``path`` does not exist.
    ArchiveError
        If appended data do not match the archive (variables, dims, dtypes, static values,
        :data:`SERIES_ATTRS`, the time of a step already archived), if snapshots are not
        increasing, if ``path`` (on append) is not a fabric archive, or if a codec other
        than the archive's is asked for on append. The archive is then unchanged.
    ValueError
        An unknown codec or a level out of its range (:func:`resolve_codec`).

    Notes
    -----
    Global attributes: all the dataset's attrs, ``Conventions = "CF-1.10"``, a ``history``
    line per call (UTC timestamp, what wrote it), and ``source`` from the attrs ``engine``
    and ``engine_version`` when the dataset has no ``source``. Variables get ``units`` and
    ``long_name`` from :mod:`fabric.schema` where they lack them.
    Memory: one time block (``chunks["time"]`` snapshots) of every variable, plus HDF5's
    chunk cache of 1 MiB a variable while writing.
    Crash safety: write to a temporary file, then atomic rename; appends are copy-on-write
    (see the module docstring for why not an in-file commit marker).
    Concurrency: the whole call holds the archive's writer lock (:func:`~fabric.io.locking.archive_lock`),
    so a second writer waits for the first to commit, then appends to what it committed.

    Examples
    --------
    >>> import tempfile, fabric.synthetic, fabric.io.archive as archive
    >>> ds = fabric.synthetic.random_contacts(n_time=3, n_contact=5)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = archive.to_archive(ds, f"{d}/history.nc")
    ...     archive.open_archive(path).sizes["contact"]
    5
    """
    if mode not in ("w", "a"):
        raise ValueError(f"mode must be 'w' or 'a', not {mode!r}")
    codec = resolve_codec(compression, level, shuffle, complevel)
    path = Path(path)
    if path.is_dir():
        from . import parts  # a directory of parts: each append writes one more part

        parts.require_parts_archive(path)
        if mode == "w":
            raise ArchiveError(f"{path} is a parts archive (a directory): mode='w' would replace all its parts; "
                               "append a part with mode='a', or remove the directory first")
        return parts.append_part(source, path, chunks=chunks, compression=codec, attrs=attrs, progress=progress,
                                 lock_timeout=lock_timeout)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"cannot write archive {path}: directory {path.parent} does not exist")
    with archive_lock(path, lock_timeout):
        return write_archive_locked(source, path, mode, chunks, codec, attrs, progress)


def write_archive_locked(source, path: Path, mode: str, chunks, codec, attrs, progress, history_line: bool = True) -> Path:
    """to_archive's body, under the archive's lock; ``history_line=False`` adds no line to
    ``history`` (:func:`fabric.io.parts.pack` copies a history as it is)."""
    _remove_stale_temporaries(path)
    tmp = path.parent / f".{path.name}.fabric-tmp-{os.getpid()}"
    appending = mode == "a" and path.exists()
    try:
        if appending:
            # Only the copy is opened with netCDF4 directly: opening and closing a file that
            # xarray also holds open (a live open_archive) crashes netCDF-C 4.10/HDF5 2.2.
            shutil.copyfile(path, tmp)
            nc = open_netcdf(tmp, "a", shown_as=path)
        else:
            nc = netCDF4.Dataset(tmp, "w", format="NETCDF4")
        with nc:
            nc.set_auto_maskandscale(False)  # we write raw values and our own fill
            writer = _Writer(nc, appending, chunks, codec, attrs, progress, shown_as=path)
            writer.history_line = history_line
            writer.consume(source)
            written = writer.finish(mode)
        if written == 0 and appending:
            tmp.unlink()  # nothing new: leave the archive untouched
            return path
        replace_atomically(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def refuse_input_as_output(out: str | os.PathLike, inputs) -> None:
    """ArchiveError, before anything is written, where ``out`` is one of ``inputs``.

    Writing an archive replaces the file at ``out`` whole (a temporary renamed over
    it), so an output that is its own input would silently lose the input: the same
    path, another spelling of it, a symbolic or hard link to it all count.

    Parameters
    ----------
    out : path-like
        The file about to be written.
    inputs : iterable of path-like
        The files it is computed from.
    """
    out = Path(out)
    try:
        out_file = os.stat(out)
    except OSError:
        out_file = None
    out_resolved = None
    for source in inputs:
        source = Path(source)
        try:
            source_file = os.stat(source)
        except OSError:
            source_file = None
        if source_file is not None:  # an existing input is the output iff it is the same file (a missing
            # output resolves to a path that does not exist, never to an existing input's)
            same = out_file is not None and os.path.samestat(out_file, source_file)
        else:
            out_resolved = out.resolve() if out_resolved is None else out_resolved
            same = out_resolved == source.resolve()
        if same:
            raise ArchiveError(f"the output {out} is the input {source} (the same file): writing it would replace "
                               "the input; choose another output path")


def replace_atomically(tmp: Path, path: Path) -> None:
    """Make ``tmp`` durable, then atomically replace ``path`` with it."""
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)  # the rename itself survives a power cut
    finally:
        os.close(dir_fd)


def _remove_stale_temporaries(path: Path) -> None:
    """Delete temporaries of ``path`` left by writers that no longer run."""
    for tmp in path.parent.glob(f".{path.name}.fabric-tmp-*"):
        match = _TMP.match(tmp.name)
        if match and match["name"] == path.name and not _pid_alive(int(match["pid"])):
            tmp.unlink(missing_ok=True)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _version() -> str:
    try:
        return metadata.version("granular-fabric")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "unknown"


# ---------------------------------------------------------------------------------------
# The layout: what the archive holds, from the first snapshot or from the file
# ---------------------------------------------------------------------------------------


@dataclass
class _Var:
    """One archived variable: dims and dtype (bool, not the int8 on disk)."""

    name: str
    dims: tuple[str, ...]
    dtype: np.dtype

    @property
    def timed(self) -> bool:
        return "time" in self.dims

    @property
    def per_contact(self) -> bool:
        return "contact" in self.dims


@dataclass
class ArchiveLayout:
    variables: dict[str, _Var] = field(default_factory=dict)
    coords: set[str] = field(default_factory=set)

    @classmethod
    def from_dataset(cls, ds: xr.Dataset) -> ArchiveLayout:
        layout = cls({n: _Var(n, v.dims, v.dtype) for n, v in ds.variables.items()}, set(ds.coords))
        for var in layout.variables.values():
            _check_storable(var)
        return layout

    @classmethod
    def from_netcdf(cls, nc: netCDF4.Dataset) -> ArchiveLayout:
        variables = {}
        for name, v in nc.variables.items():
            if _is_chars(v):
                variables[name] = _Var(name, v.dimensions[:-1], np.dtype("U"))
                continue
            dtype = np.dtype(bool) if _is_bool(v) else np.dtype("U" if v.dtype is str else v.dtype)
            variables[name] = _Var(name, v.dimensions, dtype)
        coords = set(nc.dimensions) & set(nc.variables)
        for v in nc.variables.values():
            coords.update(getattr(v, "coordinates", "").split())
        coords.update(getattr(nc, "coordinates", "").split())
        return cls(variables, coords)


def _has_steps(layout: ArchiveLayout) -> bool:
    """Snapshots numbered by an integer ``step`` on ``time`` (the engines' readers)."""
    var = layout.variables.get("step")
    return var is not None and var.dims == ("time",) and var.dtype.kind in "iu"


def archived_steps(nc: netCDF4.Dataset) -> np.ndarray | None:
    """The archive's steps, in its order (None where it has none)."""
    if "step" not in nc.variables or nc["step"].dimensions != ("time",) or nc["step"].dtype.kind not in "iu":
        return None
    return np.asarray(nc["step"][:])


def _is_bool(v: netCDF4.Variable) -> bool:
    return "dtype" in v.ncattrs() and v.getncattr("dtype") == "bool"


def _check_storable(var: _Var) -> None:
    kind = var.dtype.kind
    if kind in "mM":
        raise ArchiveError(
            f"variable {var.name!r} has dtype {var.dtype}; the archive stores time as numbers "
            "in seconds (the data contract): convert it first"
        )
    if kind not in "biufUO" or var.dtype.itemsize == 2 and kind == "f":
        raise ArchiveError(f"variable {var.name!r} has dtype {var.dtype}, which netCDF4 cannot store")
    if kind in "UO" and (var.timed or var.per_contact):
        raise ArchiveError(f"variable {var.name!r}: strings are only stored for static variables")
    order = [d for d in var.dims if d in ("time", "contact")]
    if tuple(order) != var.dims[: len(order)] or order == ["contact", "time"]:
        raise ArchiveError(
            f"variable {var.name!r} has dims {var.dims}; the archive stores time first, then "
            "contact (the data contract's order): transpose it first"
        )


# ---------------------------------------------------------------------------------------
# Snapshots and time blocks
# ---------------------------------------------------------------------------------------


def as_time_block(snapshot: xr.Dataset, layout: ArchiveLayout | None) -> xr.Dataset:
    """A snapshot with a ``time`` dim: given one, or built from a scalar ``time`` coord.

    Without a ``time`` dim, the variables that get one are those the archive holds on
    ``time`` or, for a new archive, the data variables and the 0-d coordinates.
    """
    if not isinstance(snapshot, xr.Dataset):
        raise TypeError(f"snapshots must be xarray Datasets, not {type(snapshot).__name__}")
    if "time" in snapshot.dims:
        return snapshot
    if "time" not in snapshot.variables or snapshot["time"].ndim != 0:
        raise ArchiveError("a snapshot without a 'time' dim needs a scalar 'time' coordinate")

    def timed(name: str, v: xr.Variable) -> bool:
        if layout is not None and name in layout.variables:
            return layout.variables[name].timed
        return name == "time" or name in snapshot.data_vars or v.ndim == 0

    variables = {
        n: v.set_dims(("time",) + v.dims) if timed(n, v) else v for n, v in snapshot.variables.items()
    }
    return xr.Dataset(variables, attrs=snapshot.attrs).set_coords(
        [c for c in snapshot.coords if c in variables]
    )


def compute_waiting(block: xr.Dataset) -> xr.Dataset:
    """``block.compute()``; on dask's threaded scheduler through a pool of our own that is
    shut down, waiting, before an error propagates. When a task fails, dask raises at once
    while other threads may still be reading netCDF files; closing our file under them
    would enter HDF5 from two threads at once, which crashes the process."""
    if not dask.is_dask_collection(block) or get_scheduler(collections=[block]) is not dask.threaded.get:
        return block.compute()  # (numpy-backed: nothing runs, no pool to start)
    pool = concurrent.futures.ThreadPoolExecutor(os.cpu_count() or 1)
    try:
        with dask.config.set(pool=pool):
            return block.compute()
    finally:
        pool.shutdown(wait=True)


def _blocks(source, writer: _Writer) -> Iterator[xr.Dataset]:
    """Time blocks of the source, each computed (numpy-backed), sized to fill a chunk."""
    if isinstance(source, xr.Dataset):
        if "time" not in source.dims:
            yield compute_waiting(as_time_block(source, writer.layout))
            return
        start, n = 0, source.sizes["time"]
        while start < n:
            stop = min(n, start + writer.room())
            yield compute_waiting(source.isel(time=slice(start, stop)))
            start = stop
    else:
        for snapshot in source:
            yield compute_waiting(as_time_block(snapshot, writer.layout))


class ContactIndex:
    """Column of each archived pair, looked up by ``(p, q)`` without Python loops."""

    _dtype = np.dtype([("p", "i8"), ("q", "i8")])

    def __init__(self, p: np.ndarray, q: np.ndarray):
        keys = self._keys(p, q)
        self._order = np.argsort(keys, kind="stable")
        self._sorted = keys[self._order]
        self.size = len(keys)

    @classmethod
    def _keys(cls, p, q) -> np.ndarray:
        keys = np.empty(len(p), cls._dtype)
        keys["p"], keys["q"] = p, q
        return keys

    def columns(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Columns of the pairs, new pairs numbered after the existing ones; new-pair mask."""
        keys = self._keys(p, q)
        if len(np.unique(keys)) != len(keys):
            raise ArchiveError("a snapshot lists the same (p, q) pair twice")
        found = np.zeros(len(keys), bool)
        cols = np.empty(len(keys), np.int64)
        if self.size:
            pos_c = np.minimum(np.searchsorted(self._sorted, keys), self.size - 1)
            found = self._sorted[pos_c] == keys
        if found.any():
            cols[found] = self._order[pos_c[found]]
        new = ~found
        cols[new] = self.size + np.arange(new.sum())
        return cols, new

    def add(self, p: np.ndarray, q: np.ndarray) -> None:
        """Register new pairs (in column order, after the existing ones)."""
        keys = np.concatenate([self._sorted, self._keys(p, q)])
        order = np.concatenate([self._order, self.size + np.arange(len(p))])
        sort = np.argsort(keys, kind="stable")
        self._sorted, self._order, self.size = keys[sort], order[sort], len(keys)


# ---------------------------------------------------------------------------------------
# The writer
# ---------------------------------------------------------------------------------------


class _Writer:
    """Buffers incoming time blocks and writes whole chunk rows of the netCDF file."""

    def __init__(self, nc, appending, chunks, codec: Codec | None, attrs, progress, shown_as=None):
        self.nc, self.appending, self.shown_as = nc, appending, shown_as
        self.history_line = True
        self.codec = codec or DEFAULT_CODEC
        self.chunk = {**DEFAULT_CHUNKS, **(chunks or {})}
        self.attrs, self.progress = dict(attrs or {}), progress
        self.layout: ArchiveLayout | None = None
        self.buffer: list[tuple[np.ndarray, np.ndarray | None, xr.Dataset]] = []
        self.n_buffered = self.written = 0
        self.last_in = None  # last incoming time, skipped or not
        self.static: dict[str, np.ndarray] = {}  # archived static values, read once
        if appending:
            self._load_existing()
            self._keep_codec(codec, shown_as)

    # -- state ----------------------------------------------------------------------
    def _load_existing(self) -> None:
        nc = self.nc
        for var in nc.variables.values():
            if var.chunking() != "contiguous":
                var.set_var_chunk_cache(size=_WRITE_CACHE_BYTES)
        self.layout = ArchiveLayout.from_netcdf(nc)
        self.n_time = len(nc.dimensions["time"])
        self.times = np.asarray(nc["time"][:])
        self.steps = archived_steps(nc)
        self.chunk["time"] = _chunk_of(nc, "time") or self.chunk["time"]
        self.contacts = None
        if "contact" in nc.dimensions:
            self.contacts = ContactIndex(np.asarray(nc["p"][:]), np.asarray(nc["q"][:]))

    def _keep_codec(self, asked: Codec | None, shown_as) -> None:
        """On append: the archive's own codec; one asked for must be the same (no mixing)."""
        own = codec_of(self.nc)
        refuse_other_codec(own, asked, shown_as)
        self.codec = own or self.codec

    def room(self) -> int:
        """Snapshots that fit before the next time-chunk boundary."""
        if self.layout is None:
            return self.chunk["time"]
        return self.chunk["time"] - (self.n_time + self.n_buffered) % self.chunk["time"]

    # -- driving --------------------------------------------------------------------
    def consume(self, source) -> None:
        for k, block in enumerate(_blocks(source, self)):
            if self.layout is None:
                self._create(block)
            elif k == 0:
                self._merge_attrs(block)
            block = self._new_times(block)
            while block.sizes["time"]:
                take = min(self.room(), block.sizes["time"])
                self._buffer(block.isel(time=slice(0, take)))
                block = block.isel(time=slice(take, None))
                if self.room() == self.chunk["time"]:
                    self._flush()

    def finish(self, mode: str) -> int:
        self._flush()
        if self.layout is None:
            raise ArchiveError("no snapshots to write: the source is empty")
        if self.written and self.history_line:
            line = (
                f"{_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}: "
                f"granular-fabric {_version()} fabric.io.to_archive(mode={mode!r}) wrote "
                f"{self.written} snapshots"
            )
            old = getattr(self.nc, "history", "")
            self.nc.history = f"{old}\n{line}" if old else line
        return self.written

    # -- creating -------------------------------------------------------------------
    def _create(self, block: xr.Dataset) -> None:
        if "time" not in block.variables:
            raise ArchiveError("the source has a 'time' dim but no 'time' coordinate")
        layout = ArchiveLayout.from_dataset(block)
        _check_contact_identity(block)
        nc = self.nc
        for dim, size in block.sizes.items():
            nc.createDimension(dim, None if dim in ("time", "contact") else size)
        n_contact = block.sizes.get("contact", 0)
        # Few contacts: do not pad every chunk to 512 columns of fill.
        self.chunk["contact"] = min(self.chunk["contact"], max(16, 1 << max(n_contact - 1, 0).bit_length()))
        referenced = set()
        for name in _ordered(block):
            referenced |= self._create_variable(name, block.variables[name], layout)
        self._global_attrs(block.attrs, sorted(layout.coords - referenced - set(block.dims)))
        for name, var in layout.variables.items():
            if not var.timed and not var.per_contact:
                _put(nc[name], (), block.variables[name].values, var.dtype)
        self.layout, self.n_time, self.times = layout, 0, np.empty(0)
        self.steps = np.empty(0, np.int64) if _has_steps(layout) else None
        self.contacts = ContactIndex(np.empty(0), np.empty(0)) if "contact" in block.dims else None

    def _create_variable(self, name: str, v: xr.Variable, layout: ArchiveLayout) -> set[str]:
        """Defines one netCDF variable; returns the coordinates its attributes name."""
        nc, dtype = self.nc, v.dtype
        if dtype.kind in "UO":
            # Fixed-width characters, not netCDF strings: HDF5 2.2 crashed reopening a file
            # with a variable-length string variable while another handle held it open
            # (tests/test_archive_reopen.py). Strings are static and short (component labels).
            width = max([1] + [len(str(x).encode("utf-8")) for x in np.asarray(v.values).ravel()])
            chars = f"{_CHAR_DIM}{width}"
            if chars not in nc.dimensions:
                nc.createDimension(chars, width)
            out = nc.createVariable(name, "S1", v.dims + (chars,))
            out.setncattr("_Encoding", "utf-8")  # netCDF4 and xarray turn the characters back into str
        elif not v.dims:  # scalars cannot be chunked or compressed
            out = nc.createVariable(name, "i1" if dtype == bool else dtype, (), fill_value=fill_value(dtype))
        else:
            disk = np.dtype("i1") if dtype == bool else dtype
            chunks = tuple(self._chunk_len(d, v.sizes[d]) for d in v.dims) or None
            out = nc.createVariable(name, disk, v.dims, chunksizes=chunks, fill_value=fill_value(dtype),
                                    **self.codec.netcdf4_kwargs())
            out.set_var_chunk_cache(size=_WRITE_CACHE_BYTES)
        attrs = {**_schema_attrs(name), **v.attrs}
        if dtype == bool:
            attrs["dtype"] = "bool"
        coords = []
        if name not in layout.coords:  # CF: data variables list their auxiliary coordinates
            dims = set(v.dims)
            coords = sorted(c for c in layout.coords - dims if set(layout.variables[c].dims) <= dims)
            if coords:
                attrs["coordinates"] = " ".join(coords)
        _set_attrs(out, attrs, name)
        return set(coords)

    def _chunk_len(self, dim: str, size: int) -> int:
        if dim in ("time", "contact"):
            return self.chunk[dim]
        if dim in self.chunk:
            return max(1, min(self.chunk[dim], size))
        return max(size, 1)

    def _global_attrs(self, ds_attrs: Mapping, orphans: list[str]) -> None:
        attrs = {**ds_attrs, **self.attrs}
        if "source" not in attrs and "engine" in attrs:
            engine, version = str(attrs["engine"]), str(attrs.get("engine_version", ""))
            # a version that names the engine itself ("LAMMPS (29 Sep 2021)") is not repeated after it
            attrs["source"] = version if version.startswith(engine) else f"{engine} {version}".strip()
        attrs["Conventions"] = CONVENTIONS
        attrs[FORMAT_ATTR] = FORMAT_VERSION
        if orphans:  # coordinates no data variable names: xarray's global convention
            attrs["coordinates"] = " ".join(orphans)
        _set_attrs(self.nc, attrs, None)

    def _merge_attrs(self, block: xr.Dataset) -> None:
        """On append: the same series (:func:`check_series`); then the ``attrs`` argument
        overrides, the data only add missing keys."""
        ds_attrs = block.attrs
        archived = {k: self.nc.getncattr(k) for k in self.nc.ncattrs()}
        check_series(archived, {**ds_attrs, **self.attrs}, self.shown_as, "the appended data")
        for name, var in block.variables.items():
            if name in self.nc.variables:
                ncvar = self.nc[name]
                check_series({k: ncvar.getncattr(k) for k in ncvar.ncattrs()}, var.attrs, self.shown_as,
                             "the appended data", variable=name)
        have = set(self.nc.ncattrs())
        _set_attrs(self.nc, {k: v for k, v in ds_attrs.items() if k not in have}, None)
        _set_attrs(self.nc, self.attrs, None)

    # -- appending ------------------------------------------------------------------
    def _new_times(self, block: xr.Dataset) -> xr.Dataset:
        """Checks the block against the archive; drops snapshots already archived (by step
        where the archive has steps, else by time)."""
        _check_matches(block, self.layout, self.nc, self.static)
        t = np.asarray(block["time"].values)
        seen = t if self.last_in is None else np.concatenate([[self.last_in], t])
        if np.any(np.diff(seen) <= 0):
            raise ArchiveError(f"snapshot times must increase; got {seen.tolist()}")
        self.last_in = t[-1] if len(t) else self.last_in
        if self.steps is not None:
            present = self._archived_steps(np.asarray(block["step"].values), t)
        else:
            present = np.isin(t, self.times)
        if len(self.times) and np.any(~present & (t <= self.times[-1])):
            first = t[~present & (t <= self.times[-1])][0]
            raise ArchiveError(
                f"snapshot time {first} is earlier than the archive's last time {self.times[-1]} "
                "and not in the archive: appended times must be later"
            )
        return block.isel(time=np.flatnonzero(~present)) if present.any() else block

    def _archived_steps(self, steps: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Which incoming steps the archive holds; ArchiveError where one of them is
        archived at another time (another dt or time origin), or a new one is earlier
        than the archive's last step."""
        present = np.isin(steps, self.steps)
        if present.any():
            order = np.argsort(self.steps, kind="stable")
            at = self.times[order[np.searchsorted(self.steps, steps[present], sorter=order)]]
            moved = at != t[present]
            if moved.any():
                k = int(np.flatnonzero(moved)[0])
                raise ArchiveError(
                    f"step {steps[present][k]} is archived in {self.shown_as} at time {float(at[k])!r} s, but the appended "
                    f"data put it at {float(t[present][k])!r} s: another dt or time origin (the archive's time_source: "
                    f"{getattr(self.nc, 'time_source', 'not recorded')!r})"
                )
        last = self.steps.max() if len(self.steps) else None
        if last is not None and np.any(~present & (steps < last)):
            first = steps[~present & (steps < last)][0]
            raise ArchiveError(f"step {first} is earlier than the last step {last} of {self.shown_as} and "
                               "not in it: appended steps must be later")
        return present

    def _buffer(self, block: xr.Dataset) -> None:
        cols = None
        if self.contacts is not None:
            p, q = block["p"].values, block["q"].values
            cols, new = self.contacts.columns(p, q)
            if new.any():
                start = self.contacts.size
                self.contacts.add(p[new], q[new])
                for name, var in self.layout.variables.items():
                    if var.per_contact and not var.timed:
                        values = block.variables[name].values[new]
                        _put(self.nc[name], (slice(start, start + len(values)),), values, var.dtype)
        self.buffer.append((np.asarray(block["time"].values), cols, block))
        self.n_buffered += block.sizes["time"]

    def _flush(self) -> None:
        if not self.buffer:
            return
        t0, t1 = self.n_time, self.n_time + self.n_buffered
        n_col = self.contacts.size if self.contacts is not None else 0
        for name, var in self.layout.variables.items():
            if not var.timed:
                continue
            parts = [blk.variables[name].values for _, _, blk in self.buffer]
            if var.per_contact:
                values = self._scatter(parts, [c for _, c, _ in self.buffer], var, n_col)
                region = (slice(t0, t1), slice(0, n_col))
            else:
                values = np.concatenate(parts)
                region = (slice(t0, t1),)
            _put(self.nc[name], region, values, var.dtype)
        self.times = np.concatenate([self.times, *[t for t, _, _ in self.buffer]])
        if self.steps is not None:
            self.steps = np.concatenate([self.steps, *[blk["step"].values for _, _, blk in self.buffer]])
        self.n_time, self.written = t1, self.written + self.n_buffered
        self.buffer, self.n_buffered = [], 0
        if self.progress:
            print(f"fabric.to_archive: {self.n_time} snapshots, {n_col} contacts", file=sys.stderr)

    @staticmethod
    def _scatter(parts, cols, var: _Var, n_col: int) -> np.ndarray:
        """Block values placed in their archive columns; fill where a pair is absent."""
        n_t = sum(len(p) for p in parts)
        out = np.full((n_t, n_col) + parts[0].shape[2:], fill_value(var.dtype, raw=True), var.dtype)
        row = 0
        for values, c in zip(parts, cols):
            out[row : row + len(values), c] = values
            row += len(values)
        return out


#: HDF5 chunk cache of each variable while writing. The writer hands over whole time
#: chunks, each chunk is written once, so a cache only holds written chunks until the file
#: closes: at HDF5's default (64 MiB a variable) a single long write grew by that much per
#: variable (1.5 GiB at 2 GB of dump text, benchmarks/results/convert.md); at 1 MiB it stays
#: flat, at the same speed.
_WRITE_CACHE_BYTES = 1 << 20


def _ordered(ds: xr.Dataset) -> list[str]:
    """Coordinates first, then data variables: a stable, readable file order."""
    return [n for n in ds.coords if n in ds.variables] + list(ds.data_vars)


#: Name stem of the character dim of a string variable (``string1``: xarray's own convention).
_CHAR_DIM = "string"


def _is_chars(v: netCDF4.Variable) -> bool:
    """A string variable stored as fixed-width UTF-8 characters (archive format 2)."""
    return v.dtype == np.dtype("S1") and "_Encoding" in v.ncattrs() and bool(v.dimensions) and \
        v.dimensions[-1].startswith(_CHAR_DIM)


def _put(target: netCDF4.Variable, region: tuple, values: np.ndarray, dtype: np.dtype) -> None:
    if dtype == bool:
        values = values.astype("i1")
    elif dtype.kind in "UO" and target.dtype is str:  # a netCDF string variable (archive format 1)
        values = np.asarray(values, dtype=object)
    elif dtype.kind in "UO":  # characters: netCDF4 encodes a str array (its _Encoding)
        values = np.asarray(values, dtype=str)
    target[region if region else slice(None)] = values


def fill_value(dtype: np.dtype, raw: bool = False):
    """The fill value: NaN for floats, False (0) for bool, netCDF's default for ints."""
    if dtype.kind == "f":
        return dtype.type(np.nan)
    if dtype == bool:
        return False if raw else np.int8(0)
    if dtype.kind in "iu":
        return netCDF4.default_fillvals[dtype.str[1:]] if raw else None
    return None


def _schema_attrs(name: str) -> dict[str, str]:
    spec = VARIABLES.get(name)
    if spec is None:
        return {}
    return {"units": spec.units, "long_name": spec.long_name}


def _storable_attr(value) -> bool:
    """netCDF attributes: strings, numbers, 1-D numeric arrays (not bools: no such type)."""
    if isinstance(value, str):
        return True
    array = np.asarray(value) if isinstance(value, (int, float, np.number, list, tuple, np.ndarray)) else None
    return array is not None and array.ndim <= 1 and array.dtype.kind in "iuf" and array.size > 0


def _set_attrs(target, attrs: Mapping, name: str | None) -> None:
    for key, value in attrs.items():
        if not _storable_attr(value):
            where = f"variable {name!r}" if name else "the dataset"
            raise ArchiveError(
                f"attribute {key!r} of {where} is {value!r} ({type(value).__name__}); netCDF "
                "attributes hold strings, numbers and numeric arrays"
            )
        target.setncattr(key, value)


def _check_contact_identity(block: xr.Dataset) -> None:
    if "contact" in block.dims and not {"p", "q"} <= set(block.variables):
        raise ArchiveError("contacts need their identity: coordinates 'p' and 'q' on dim 'contact'")


def _check_matches(block: xr.Dataset, layout: ArchiveLayout, nc: netCDF4.Dataset, static: dict) -> None:
    """Clear error if a block's variables, dims, sizes, dtypes or static values differ."""
    _check_contact_identity(block)
    missing = sorted(set(layout.variables) - set(block.variables))
    extra = sorted(set(block.variables) - set(layout.variables))
    if missing:
        raise ArchiveError(f"variable {missing[0]!r} is in the archive but missing from the appended data")
    if extra:
        raise ArchiveError(
            f"variable {extra[0]!r} of the appended data is not in the archive "
            f"(the archive holds {sorted(layout.variables)})"
        )
    for name, var in layout.variables.items():
        found = block.variables[name]
        if found.dims != var.dims:
            raise ArchiveError(f"variable {name!r}: expected dims {var.dims}, found {found.dims}")
        if found.dtype != var.dtype and not (var.dtype.kind == found.dtype.kind == "U"):
            raise ArchiveError(f"variable {name!r}: expected dtype {var.dtype}, found {found.dtype}")
    for dim, size in block.sizes.items():
        if dim not in ("time", "contact") and len(nc.dimensions[dim]) != size:
            raise ArchiveError(f"dim {dim!r}: expected size {len(nc.dimensions[dim])}, found {size}")
    for name, var in layout.variables.items():
        if not var.timed and not var.per_contact:
            if name not in static:
                static[name] = np.asarray(nc[name][:])
            stored, found = static[name], np.asarray(block.variables[name].values)
            if var.dtype.kind == "U":
                stored, found = stored.astype(str), found.astype(str)
            if not np.array_equal(stored.astype(var.dtype), found, equal_nan=var.dtype.kind == "f"):
                raise ArchiveError(
                    f"static variable {name!r} differs from the archive's: expected "
                    f"{stored.tolist()}, found {found.tolist()}"
                )


#: Global attributes that define a series, not a piece of it: an append (or a part of a
#: parts archive) must bring the same value as the archive where both have the key. Values:
#: what each says, for the message.
SERIES_ATTRS: dict[str, str] = {
    "engine": "the engine",
    "time_source": "the times (dt and time origin)",
    "time_level": "the instant of a step each variable belongs to",
    "contact_columns": "the contact dump's columns",
    "force_convention": "the contact force convention",
    "units": "the units",
}

#: Variable attributes that define a series: the contact arm convention (``arms=``) and units.
SERIES_VAR_ATTRS = ("contact_point", "units")

#: The wall dump files named in ``contact_columns`` are provenance, not the columns.
_FROM_FILES = re.compile(r" from [^;]*")


def _series_value(key: str, value) -> Any:
    value = value.tolist() if isinstance(value, np.ndarray) else value
    if key == "contact_columns" and isinstance(value, str):
        return _FROM_FILES.sub("", value)
    return value


def check_series(archived: Mapping, incoming: Mapping, archive_name, incoming_name, *, variable: str | None = None
                 ) -> None:
    """ArchiveError where ``incoming`` attributes say another series than ``archived``'s.

    Parameters
    ----------
    archived, incoming : mapping
        Global attributes (or, with ``variable``, that variable's attributes) of the
        archive and of the data to add. Keys missing on either side are not compared.
    archive_name, incoming_name : str or path-like
        What to call each in the message (a path, or "the appended data").
    variable : str, optional
        Compare the attributes of this variable (:data:`SERIES_VAR_ATTRS`) instead of the
        global ones (:data:`SERIES_ATTRS`).

    Raises
    ------
    ArchiveError
        Naming the attribute, what it means, and both values.
    """
    keys = SERIES_VAR_ATTRS if variable else SERIES_ATTRS
    for key in keys:
        if key in archived and key in incoming and _series_value(key, archived[key]) != _series_value(
                key, incoming[key]):
            what = f"attribute {key!r} of variable {variable!r}" if variable else (
                f"attribute {key!r} ({SERIES_ATTRS[key]})")
            raise ArchiveError(
                f"{incoming_name} and {archive_name} are not one series: {what} differs: {archive_name} has "
                f"{archived[key]!r}, {incoming_name} {incoming[key]!r}; write them to separate archives"
            )


# ---------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------


def open_archive(path: str | os.PathLike, chunks: Mapping[str, int] | None = None) -> xr.Dataset:
    """Open a fabric archive lazily, as a dask-backed dataset in the data contract.

    Parameters
    ----------
    path : str or path-like
        An archive written by :func:`to_archive`.
    chunks : mapping, optional
        Dask chunk lengths per dim; dims not given take four times the file's own
        chunking along ``time``, ``contact`` and ``particle`` and are whole otherwise
        (``i``, ``j``).

    Returns
    -------
    xarray.Dataset
        The history, nothing computed: values, dtypes (bool ``active``, int ``p``, ``q``),
        coordinates and attributes as written, NaN where a contact is inactive. It keeps
        the file open until ``.close()``; ``encoding`` holds the file's chunking and fill
        values, and ``encoding["fabric_archive_format"]`` the format version.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ArchiveError
        If ``path`` is not a netCDF4 file written by :func:`to_archive`, or a directory
        that is not a parts archive.

    Notes
    -----
    A parts archive (a directory of parts, :mod:`fabric.io.parts`) opens as one history,
    identical to the single file one writer would make of the same snapshots
    (:func:`fabric.io.parts.open_parts`).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no archive at {path}")
    if path.is_dir():
        from . import parts

        parts.require_parts_archive(path)
        return parts.open_parts(path, chunks)
    return open_archive_file(path, chunks)


def open_archive_file(path: Path, chunks: Mapping[str, int] | None = None, load: tuple[str, ...] = ()) -> xr.Dataset:
    """open_archive of a single file; the variables ``load`` read into memory (numpy), not chunked."""
    try:
        # No masking: floats hold NaN already, and masking would turn bool and int
        # variables into floats. Times are plain seconds: no decoding either.
        ds = xr.open_dataset(
            path, engine="netcdf4", mask_and_scale=False, decode_times=False, decode_timedelta=False
        )
    except OSError as err:
        raise ArchiveError(f"{path} is not a fabric archive: {_EXPECTED}; netCDF4 says: {err}") from None
    try:
        _require_format(ds.attrs, path)
    except ArchiveError:
        ds.close()
        raise
    for var in ds.variables.values():
        if "_FillValue" in var.attrs:
            var.encoding["_FillValue"] = var.attrs.pop("_FillValue")
    for key in _INTERNAL_ATTRS:
        ds.encoding[key] = ds.attrs.pop(key)
    # strings (static, short: component labels) as the fixed-width str they were written
    # from; xarray decodes format 2's characters to object arrays
    kept = {}
    for name in [n for n, v in ds.variables.items() if v.dtype == object]:
        var = ds.variables[name]
        kept[name] = xr.Variable(var.dims, np.asarray(var.values).astype(str), var.attrs, var.encoding)
    kept.update({name: ds.variables[name].load() for name in load if name in ds.variables})  # from the file, no dask
    dask_chunks = {dim: n if n == -1 else n * _DASK_PER_FILE_CHUNK for dim, n in _file_chunks(ds).items()}
    # dask names from the file's identity, not from hashing every variable's lazy array
    # (xarray's own open_dataset(chunks=) does the same): 4x faster to open
    stat = path.stat()
    token = f"{path.resolve()}-{stat.st_ino}-{stat.st_size}-{stat.st_mtime_ns}"
    opened = ds
    ds = ds.chunk({**dask_chunks, **(chunks or {})}, token=token)
    # one assign each (an assign_coords costs ~20 ms: once per variable it dominated the open)
    coords = {n: v for n, v in kept.items() if n in ds.coords}
    data = {n: v for n, v in kept.items() if n not in ds.coords}
    ds = ds.assign_coords(coords) if coords else ds
    ds = ds.assign(data) if data else ds
    # .chunk() and .assign() drop the file's close: without it `.close()` (and `with`) left the
    # file open until garbage collection, and a later handle shared its HDF5 chunk cache
    ds.set_close(opened.close)
    return ds


#: Default dask chunk along ``time``, ``contact`` and ``particle``: this many of the file's
#: chunks (4 x 4 file chunks: 1.5 MiB of a 3-vector float64 with the default layout). One
#: task a file chunk (96 KiB) spends more on dask than on reading: a snapshot read 354 ms
#: against 152 ms, 100 scattered contacts 7.2 s against 2.2 s, one contact the same
#: (benchmarks/results/archive.md); multiples keep every file chunk in one task.
_DASK_PER_FILE_CHUNK = 4


_EXPECTED = (
    f"expected a netCDF4 file written by fabric.io.to_archive "
    f"(global attribute {FORMAT_ATTR} = {FORMAT_VERSION})"
)


def _require_format(attrs: Mapping, path: Path) -> None:
    """ArchiveError unless the global attributes mark a fabric archive this code reads."""
    version = attrs.get(FORMAT_ATTR)
    if version is None:
        raise ArchiveError(f"{path} is not a fabric archive: {_EXPECTED}; found global attributes {list(attrs)}")
    if int(version) > FORMAT_VERSION:
        raise ArchiveError(f"{path} has archive format {version}; this fabric reads format {FORMAT_VERSION}")


def open_netcdf(file: Path, mode: str, shown_as: Path) -> netCDF4.Dataset:
    """netCDF4 handle on a fabric archive; errors name ``shown_as`` (the user's path)."""
    try:
        nc = netCDF4.Dataset(file, mode)
    except OSError as err:
        raise ArchiveError(f"{shown_as} is not a fabric archive: {_EXPECTED}; netCDF4 says: {err}") from None
    try:
        _require_format({k: nc.getncattr(k) for k in nc.ncattrs()}, shown_as)
    except ArchiveError:
        nc.close()
        raise
    return nc


def _file_chunks(ds: xr.Dataset) -> dict[str, int]:
    """Each dim's chunk length in the file (from the data variables); -1 (whole) otherwise."""
    chunks = {dim: -1 for dim in ds.dims}
    for var in sorted(ds.variables.values(), key=lambda v: -v.ndim):  # multi-dim vars first
        for dim, length in zip(var.dims, var.encoding.get("chunksizes") or ()):
            if chunks[dim] == -1 and dim in ("time", "contact", "particle"):
                chunks[dim] = length
    return chunks


def _chunk_of(nc: netCDF4.Dataset, dim: str) -> int | None:
    """The chunk length along ``dim`` of the first chunked multi-dim variable using it."""
    fallback = None
    for v in nc.variables.values():
        if dim in v.dimensions and v.dtype is not str:
            chunking = v.chunking()
            if chunking == "contiguous":
                continue
            length = chunking[v.dimensions.index(dim)]
            if len(v.dimensions) > 1:
                return length
            fallback = fallback or length
    return fallback
