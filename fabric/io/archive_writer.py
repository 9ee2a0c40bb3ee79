"""The archive's streaming writer: snapshots in, whole chunk rows of the netCDF file out.

:class:`ArchiveWriter` buffers incoming time blocks (:func:`time_blocks`, each computed
on its own, so a dask history is never loaded whole), matches their contacts to the
archive's columns by ``(p, q)`` (:class:`ContactIndex`) and writes each chunk once. It runs
under :func:`fabric.io.archive.to_archive`, which owns the file, its lock and its atomic
replacement.
"""

from __future__ import annotations

import concurrent.futures
import datetime as _dt
import os
import sys
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import dask
import dask.threaded
import netCDF4
import numpy as np
import xarray as xr
from dask.base import get_scheduler

from ..errors import ArchiveError
from .archive_format import (CHAR_DIM, CONVENTIONS, DEFAULT_CHUNKS, FORMAT_ATTR, FORMAT_VERSION, ArchiveLayout,
                             ArchiveVariable, archived_steps, check_contact_identity, check_matches, check_series,
                             chunk_of, fill_value, has_steps, package_version, put_values, schema_attrs, set_attrs)
from .codec import DEFAULT_CODEC, Codec, codec_of, refuse_other_codec

__all__ = ["ArchiveWriter", "ContactIndex", "as_time_block", "compute_waiting", "time_blocks"]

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


def time_blocks(source: xr.Dataset | Iterable[xr.Dataset], writer: ArchiveWriter) -> Iterator[xr.Dataset]:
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


class ArchiveWriter:
    """Buffers incoming time blocks and writes whole chunk rows of the netCDF file."""

    def __init__(self, nc: netCDF4.Dataset, appending: bool, chunks: Mapping[str, int] | None, codec: Codec | None,
                 attrs: Mapping[str, Any] | None, progress: bool, shown_as: Path | None = None) -> None:
        self.nc, self.appending, self.shown_as = nc, appending, shown_as
        self.history_line = True
        self.codec = codec or DEFAULT_CODEC
        self.chunk = {**DEFAULT_CHUNKS, **(chunks or {})}
        self.attrs, self.progress = dict(attrs or {}), progress
        self.layout: ArchiveLayout | None = None
        #: pieces waiting for their chunk row: (snapshots, archive columns of their contacts,
        #: numpy values of each timed variable: views into their block)
        self.buffer: list[tuple[int, np.ndarray | None, dict[str, np.ndarray]]] = []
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
        # The times are read where they are needed (an archive without steps, a step
        # archived already): matching by step needs only the last (reading a long time
        # variable costs ~1 ms a 1000 snapshots, per append).
        self._times = None
        self.last_time = np.asarray(nc["time"][self.n_time - 1 :])[-1] if self.n_time else None
        self.steps = archived_steps(nc)
        self.chunk["time"] = chunk_of(nc, "time") or self.chunk["time"]
        self.contacts = None
        if "contact" in nc.dimensions:
            self.contacts = ContactIndex(np.asarray(nc["p"][:]), np.asarray(nc["q"][:]))

    @property
    def times(self) -> np.ndarray:
        """The times archived and written so far (read from the file once, on first use)."""
        if self._times is None:
            self._times = np.asarray(self.nc["time"][: self.n_time])
        return self._times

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
    def consume(self, source: xr.Dataset | Iterable[xr.Dataset]) -> None:
        """Buffer and write every snapshot of ``source``.

        Each block's variables are taken as numpy arrays once and its contacts matched to
        columns once; its pieces are slices of those arrays (views), not of the dataset. A
        piece ends at a time-chunk boundary; with nothing buffered, a block's whole chunk
        rows go out as one piece (one write a variable for all of them): every chunk is still
        written once, whole."""
        for k, block in enumerate(time_blocks(source, self)):
            if self.layout is None:
                self._create(block)
            elif k == 0:
                self._merge_attrs(block)
            block = self._new_times(block)
            n = block.sizes["time"]
            if not n:
                continue
            cols = self._columns(block)
            timed = {name: np.asarray(block.variables[name].values)
                     for name, var in self.layout.variables.items() if var.timed}
            start, step = 0, self.chunk["time"]
            while start < n:
                room = self.room()
                take = min(room, n - start)
                if not self.buffer and n - start > room:
                    take = room + (n - start - room) // step * step
                piece = slice(start, start + take)
                self._buffer(take, cols, {name: values[piece] for name, values in timed.items()})
                start += take
                if self.room() == step:
                    self._flush()

    def finish(self, mode: str) -> int:
        self._flush()
        if self.layout is None:
            raise ArchiveError("no snapshots to write: the source is empty")
        if self.written and self.history_line:
            line = (
                f"{_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}: "
                f"granular-fabric {package_version()} fabric.io.to_archive(mode={mode!r}) wrote "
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
        check_contact_identity(block)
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
                put_values(nc[name], (), block.variables[name].values, var.dtype)
        self.layout, self.n_time, self._times, self.last_time = layout, 0, np.empty(0), None
        self.steps = np.empty(0, np.int64) if has_steps(layout) else None
        self.contacts = ContactIndex(np.empty(0), np.empty(0)) if "contact" in block.dims else None

    def _create_variable(self, name: str, v: xr.Variable, layout: ArchiveLayout) -> set[str]:
        """Defines one netCDF variable; returns the coordinates its attributes name."""
        nc, dtype = self.nc, v.dtype
        if dtype.kind in "UO":
            # Fixed-width characters, not netCDF strings: HDF5 2.2 crashed reopening a file
            # with a variable-length string variable while another handle held it open
            # (tests/test_archive_reopen.py). Strings are static and short (component labels).
            width = max([1] + [len(str(x).encode("utf-8")) for x in np.asarray(v.values).ravel()])
            chars = f"{CHAR_DIM}{width}"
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
        attrs = {**schema_attrs(name), **v.attrs}
        if dtype == bool:
            attrs["dtype"] = "bool"
        coords = []
        if name not in layout.coords:  # CF: data variables list their auxiliary coordinates
            dims = set(v.dims)
            coords = sorted(c for c in layout.coords - dims if set(layout.variables[c].dims) <= dims)
            if coords:
                attrs["coordinates"] = " ".join(coords)
        set_attrs(out, attrs, name)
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
        set_attrs(self.nc, attrs, None)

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
        set_attrs(self.nc, {k: v for k, v in ds_attrs.items() if k not in have}, None)
        set_attrs(self.nc, self.attrs, None)

    # -- appending ------------------------------------------------------------------
    def _new_times(self, block: xr.Dataset) -> xr.Dataset:
        """Checks the block against the archive; drops snapshots already archived (by step
        where the archive has steps, else by time)."""
        check_matches(block, self.layout, self.nc, self.static)
        t = np.asarray(block["time"].values)
        seen = t if self.last_in is None else np.concatenate([[self.last_in], t])
        if np.any(np.diff(seen) <= 0):
            raise ArchiveError(f"snapshot times must increase; got {seen.tolist()}")
        self.last_in = t[-1] if len(t) else self.last_in
        if self.steps is not None:
            present = self._archived_steps(np.asarray(block["step"].values), t)
        else:
            present = np.isin(t, self.times)
        last = self.last_time
        if last is not None and np.any(~present & (t <= last)):
            first = t[~present & (t <= last)][0]
            raise ArchiveError(
                f"snapshot time {first} is earlier than the archive's last time {last} "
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

    def _columns(self, block: xr.Dataset) -> np.ndarray | None:
        """The archive columns of the block's contacts; new pairs get new columns (their
        static values written now). None without contacts."""
        if self.contacts is None:
            return None
        p, q = block["p"].values, block["q"].values
        cols, new = self.contacts.columns(p, q)
        if new.any():
            start = self.contacts.size
            self.contacts.add(p[new], q[new])
            for name, var in self.layout.variables.items():
                if var.per_contact and not var.timed:
                    values = block.variables[name].values[new]
                    put_values(self.nc[name], (slice(start, start + len(values)),), values, var.dtype)
        return cols

    def _buffer(self, size: int, cols: np.ndarray | None, timed: dict[str, np.ndarray]) -> None:
        """Hold ``size`` snapshots: the values of every timed variable, and the archive
        columns of their contacts."""
        self.buffer.append((size, cols, timed))
        self.n_buffered += size

    def _flush(self) -> None:
        if not self.buffer:
            return
        t0, t1 = self.n_time, self.n_time + self.n_buffered
        n_col = self.contacts.size if self.contacts is not None else 0
        for name, var in self.layout.variables.items():
            if not var.timed:
                continue
            parts = [timed[name] for _, _, timed in self.buffer]
            if var.per_contact:
                values = self._scatter(parts, [c for _, c, _ in self.buffer], var, n_col)
                region = (slice(t0, t1), slice(0, n_col))
            else:
                values = parts[0] if len(parts) == 1 else np.concatenate(parts)
                region = (slice(t0, t1),)
            put_values(self.nc[name], region, values, var.dtype)
        if self._times is not None:
            self._times = np.concatenate([self._times, *[timed["time"] for _, _, timed in self.buffer]])
        self.last_time = self.buffer[-1][2]["time"][-1]
        if self.steps is not None:
            self.steps = np.concatenate([self.steps, *[timed["step"] for _, _, timed in self.buffer]])
        self.n_time, self.written = t1, self.written + self.n_buffered
        self.buffer, self.n_buffered = [], 0
        if self.progress:
            print(f"fabric.to_archive: {self.n_time} snapshots, {n_col} contacts", file=sys.stderr)

    @staticmethod
    def _scatter(parts, cols, var: ArchiveVariable, n_col: int) -> np.ndarray:
        """Block values placed in their archive columns; fill where a pair is absent. One
        piece whose contacts are the archive's columns, in order, is its own placement."""
        if len(parts) == 1 and len(cols[0]) == n_col and _in_order(cols[0]):
            return parts[0]
        n_t = sum(len(p) for p in parts)
        out = np.full((n_t, n_col) + parts[0].shape[2:], fill_value(var.dtype, raw=True), var.dtype)
        row = 0
        for values, c in zip(parts, cols):
            out[row : row + len(values), c] = values
            row += len(values)
        return out


def _in_order(cols: np.ndarray) -> bool:
    """Columns ``0, 1, ..., n - 1``."""
    return bool(np.array_equal(cols, np.arange(len(cols))))


#: HDF5 chunk cache of each variable while writing. The writer hands over whole time
#: chunks, each chunk is written once, so a cache only holds written chunks until the file
#: closes: at HDF5's default (64 MiB a variable) a single long write grew by that much per
#: variable (1.5 GiB at 2 GB of dump text, benchmarks/results/convert.md); at 1 MiB it stays
#: flat, at the same speed.
_WRITE_CACHE_BYTES = 1 << 20


def _ordered(ds: xr.Dataset) -> list[str]:
    """Coordinates first, then data variables: a stable, readable file order."""
    return [n for n in ds.coords if n in ds.variables] + list(ds.data_vars)
