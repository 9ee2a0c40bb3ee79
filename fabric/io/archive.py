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

import os
import re
import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import netCDF4
import numpy as np
import xarray as xr

from ..errors import ArchiveError
# The archive's pieces, each in its module; every name importable from here as before.
from .archive_format import CONVENTIONS as CONVENTIONS
from .archive_format import DEFAULT_CHUNKS as DEFAULT_CHUNKS
from .archive_format import EXPECTED, INTERNAL_ATTRS, require_format
from .archive_format import FORMAT_ATTR as FORMAT_ATTR
from .archive_format import FORMAT_VERSION as FORMAT_VERSION
from .archive_format import SERIES_ATTRS as SERIES_ATTRS
from .archive_format import SERIES_VAR_ATTRS as SERIES_VAR_ATTRS
from .archive_format import ArchiveLayout as ArchiveLayout
from .archive_format import archived_steps as archived_steps
from .archive_format import check_series as check_series
from .archive_format import fill_value as fill_value
from .archive_format import open_netcdf as open_netcdf
from .archive_writer import ArchiveWriter
from .archive_writer import ContactIndex as ContactIndex
from .archive_writer import as_time_block as as_time_block
from .archive_writer import compute_waiting as compute_waiting
from .codec import CODECS as CODECS
from .codec import DEFAULT_CODEC as DEFAULT_CODEC
from .codec import Codec as Codec
from .codec import codec_of as codec_of
from .codec import refuse_other_codec as refuse_other_codec
from .codec import resolve_codec as resolve_codec
from .locking import LOCK_TIMEOUT, ArchiveBusy, archive_lock

__all__ = ["to_archive", "open_archive", "ArchiveError", "ArchiveBusy", "Codec", "resolve_codec", "codec_of", "CODECS",
           "DEFAULT_CODEC", "DEFAULT_CHUNKS", "FORMAT_VERSION", "SERIES_ATTRS", "check_series"]


_TMP = re.compile(r"^\.(?P<name>.+)\.fabric-tmp-(?P<pid>\d+)$")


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
    Memory: one time block (``chunks["time"]`` snapshots) of every variable, or an incoming
    block of snapshots as given, plus one variable of it placed in the archive's columns (a
    copy, made only where its contacts are not the archive's columns in order), plus HDF5's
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
            writer = ArchiveWriter(nc, appending, chunks, codec, attrs, progress, shown_as=path)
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
        raise ArchiveError(f"{path} is not a fabric archive: {EXPECTED}; netCDF4 says: {err}") from None
    try:
        require_format(ds.attrs, path)
    except ArchiveError:
        ds.close()
        raise
    for var in ds.variables.values():
        if "_FillValue" in var.attrs:
            var.encoding["_FillValue"] = var.attrs.pop("_FillValue")
    for key in INTERNAL_ATTRS:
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


def _file_chunks(ds: xr.Dataset) -> dict[str, int]:
    """Each dim's chunk length in the file (from the data variables); -1 (whole) otherwise."""
    chunks = {dim: -1 for dim in ds.dims}
    for var in sorted(ds.variables.values(), key=lambda v: -v.ndim):  # multi-dim vars first
        for dim, length in zip(var.dims, var.encoding.get("chunksizes") or ()):
            if chunks[dim] == -1 and dim in ("time", "contact", "particle"):
                chunks[dim] = length
    return chunks
