"""A LAMMPS/LIGGGHTS dump series read in blocks: its files listed once, parsed a few at a time.

:class:`DumpSeries` orders a series' files by their first ``TIMESTEP`` (read from each
file's first bytes: :func:`first_header`) and yields windows of snapshots in bounded
memory for :func:`fabric.io.iter_lammps` and :func:`fabric.io.iter_liggghts`;
:class:`Listing` is such a listing made once and shared by the ranges of one conversion
(:mod:`fabric.io.onepass`); :func:`local_header` reads the column names of a series'
first ``dump local`` header.
"""

from __future__ import annotations

import bz2
import dataclasses
import functools
import lzma
import os
import zlib
from collections.abc import Mapping

import numpy as np
import pandas as pd

from .damage import Damage, natural_key, settle
from .dump import Dump, DumpError, DumpWarning, read_files, unique_names
from .dump_text import COMPRESSION_MAGIC, CorruptStream, check_text, is_blank, open_stream
from .sources import Listed, describe, expand_names


def first_header(path: str, limit: int = 1 << 20, stat: os.stat_result | None = None) -> tuple[int, bool] | None:
    """``(first TIMESTEP, has ITEM: TIME)`` of a dump, from its first bytes only; None
    where the file ends before its first step (empty, or cut inside its first header).

    Remembered per (path, size, modification time): the workers of a parallel conversion
    each open the series once per range (:mod:`fabric.io.onepass`), not once per file.
    ``stat``: the file's ``os.stat`` result, where the caller listed it just before.
    """
    st = os.stat(path) if stat is None else stat
    return _first_header_of(str(path), st.st_size, st.st_mtime_ns, limit)


@functools.lru_cache(maxsize=1 << 16)
def _first_header_of(path: str, size: int, mtime_ns: int, limit: int) -> tuple[int, bool] | None:
    with open(path, "rb") as f:
        head = f.read(4)
        kind = next((name for magic, name in COMPRESSION_MAGIC if head.startswith(magic[:4])), "plain")
        f.seek(0)
        ended = True  # the text read is all there is
        if kind == "plain":
            # The header is the first lines: a small read holds it (a series of thousands of files
            # is listed by its parent process before any worker starts: this is serial time).
            # Where it may not (a blank start, no whole step line yet), the text read is 64 KiB
            # (then up to ``limit``), as before the small read.
            text = f.read(min(limit, _FIRST_READ))
            ended = len(text) < min(limit, _FIRST_READ)
            if not ended and not _step_decided(text):
                text += f.read(min(limit, 1 << 16) - len(text))
                ended = len(text) < min(limit, 1 << 16)
                at = text.find(b"ITEM: TIMESTEP")
                if not ended and (at < 0 or not _two_lines_after(text, at)):
                    text += f.read(limit - len(text))
                    ended = len(text) < limit
        else:
            d = {"gzip": lambda: zlib.decompressobj(wbits=31), "bz2": bz2.BZ2Decompressor,
                 "xz": lzma.LZMADecompressor}[kind]()
            text = b""
            while len(text) < 4096:
                raw = f.read(1 << 16)
                if not raw:
                    break
                try:
                    text += d.decompress(raw)
                except (OSError, EOFError, lzma.LZMAError, zlib.error) as err:
                    if not text:
                        raise CorruptStream(f"{path}: corrupt {kind} {'member' if kind == 'gzip' else 'stream'} "
                                            f"at byte 0 ({err})", b"", kind) from None
                    break
            else:
                ended = False
    if is_blank(text) and ended:
        return None
    check_text(text, path)
    at = text.find(b"ITEM: TIMESTEP")
    line = text[at:].split(b"\n", 2)[1:2] if at >= 0 else []
    try:
        step = int(line[0])
    except (IndexError, ValueError):
        if ended and (at < 0 or len(text[at:].split(b"\n", 2)) < 3):  # the text ends before the step's line does
            return None
        raise DumpError(f"{path}: no 'ITEM: TIMESTEP' with a step in its first {len(text)} bytes") from None
    return step, b"ITEM: TIME\n" in text[:at]


#: Bytes of a plain dump read first by :func:`first_header` (its header is ~300 bytes).
_FIRST_READ = 4096


def _two_lines_after(text: bytes, at: int) -> bool:
    """At least two newlines in ``text`` from ``at`` on (found, not counted to the end)."""
    first = text.find(b"\n", at)
    return first >= 0 and text.find(b"\n", first + 1) >= 0


def _step_decided(text: bytes) -> bool:
    """What :func:`first_header` returns is decided by ``text`` alone, as by any longer
    prefix of the file: it holds ``ITEM: TIMESTEP`` (so it is not blank) with the whole
    next line, an integer step."""
    at = text.find(b"ITEM: TIMESTEP")
    if at < 0 or not _two_lines_after(text, at):
        return False
    try:
        int(text[at:].split(b"\n", 2)[1])
    except ValueError:
        return False
    return True


@dataclasses.dataclass(frozen=True)
class Listing:
    """A dump series' files, listed once: each file and its ``(first TIMESTEP, has ITEM: TIME)``.

    A source like a pattern or a list (the readers take it where they take those), that
    skips the listing: the ranges of one conversion (:mod:`fabric.io.onepass`) each read a
    few files of the series, and listing all of them (a glob and a ``stat`` a file) for
    every range made a conversion quadratic in the series' length. Picklable (sent to
    the workers). Made by :func:`listing`.
    """

    files: tuple[str, ...]
    heads: tuple[tuple[int, bool], ...]


def listing(source, kind: str, what: str, strict: bool = False, skip_bad: bool = False) -> Listing:
    """The :class:`Listing` of a dump series (damaged files left out, or an error raised, as
    the readers do with ``strict`` and ``skip_bad``)."""
    if isinstance(source, Listing):
        return source
    series = DumpSeries(source, kind, what, strict, None, skip_bad)
    return Listing(tuple(series.files), tuple(series.heads))


class DumpSeries:
    """The files of one dump series in step order, parsed unit by unit and cached briefly.

    A unit is the files sharing a first step (read together: ``read_dump`` resolves
    their repeated steps); unit ``u`` must hold steps in ``[firsts[u], firsts[u + 1])``.
    """

    def __init__(self, source, kind: str, what: str, strict: bool, on_file, skip_bad: bool = False):
        self.what, self.kind, self.strict, self.on_file, self.skip_bad = what, kind, strict, on_file, skip_bad
        if isinstance(source, Listing):  # listed once for the whole conversion (fabric.io.onepass)
            self.files, heads = list(source.files), list(source.heads)
            # (the units too, once a process: every range of a conversion sorted the whole series)
            self.firsts, self.units = _listing_units(source)
        else:
            self.files = expand_names(source, f"{what} dump files")
            heads = self._first_headers(source.stats if isinstance(source, Listed) else {})
            self.firsts, self.units = _units(self.files, heads)
        self.heads = heads
        self.has_time = heads[0][1]
        self.cache: list[tuple[int, int, Dump]] = []  # (first unit, unit after, dump)

    def _first_headers(self, stats: Mapping[str, os.stat_result]) -> list[tuple[int, bool]]:
        """:func:`first_header` of every file (``stats``: those listed with their ``stat``);
        files without a first step (empty, cut inside their first header) or corrupt from
        their first byte are left out per the damage policy (:mod:`fabric.io.damage`)."""
        heads, damages, kept = [], [], []
        last = max(self.files, key=natural_key)
        for f in self.files:
            try:
                head = first_header(f, stat=stats.get(f))
            except CorruptStream as err:
                damages.append(Damage(f"{err}; the file is not read", cut=False, last=False))
                continue
            if head is None:
                damages.append(Damage(f"{f}: the file ends before its first step (a snapshot not written yet?)",
                                      cut=True, last=f == last, lost="the file"))
                continue
            heads.append(head)
            kept.append(f)
        settle(damages, strict=self.strict, skip_bad=self.skip_bad, error=DumpError, warning=DumpWarning,
               stacklevel=4)
        if not kept:
            raise DumpError(f"no {self.what} dump with a complete snapshot in {describe(self.files)}")
        self.files = kept
        return heads

    def first_snapshot(self):
        """The snapshot table row of the series' first step."""
        for u in range(len(self.units)):  # (a unit may have had all its snapshots dropped)
            dump = self._group(u, u + 1)[2]
            if dump is not None:
                return dump.snapshots.iloc[:1].reset_index(drop=True)
        raise DumpError(f"no complete snapshot in the {self.what} dumps {describe(self.files)}")

    def _end(self, u):
        return int(self.firsts[u + 1]) if u + 1 < len(self.units) else None

    def _group(self, u0: int, u1: int) -> tuple[int, int, Dump]:
        """Units ``[u0, u1)`` parsed by one :func:`read_dump` call (one call a file costs
        milliseconds of tables and frames: most of the time of a one-snapshot-a-file
        series), their steps checked against their units' ranges, and cached."""
        files = [f for u in range(u0, u1) for f in self.units[u]]
        dump, _ = read_files(files, strict=self.strict, skip_bad=self.skip_bad, kind=self.kind, threads=None,
                             series_end=u1 == len(self.units))
        if dump is None:  # every snapshot of these files was damaged (and dropped or skipped)
            return self._parsed(files, (u0, u1, None))
        unit_of = {f: u for u in range(u0, u1) for f in self.units[u]}
        units = np.array([unit_of[f] for f in dump.snapshots["file"]], dtype=np.int64)
        steps = dump.snapshots["step"].to_numpy()
        ends = np.array([self._end(u) if self._end(u) is not None else np.iinfo(np.int64).max for u in units],
                        dtype=np.int64)
        bad = (steps < self.firsts[units]) | (steps >= ends)
        if bad.any():
            where = dump.snapshots[bad].iloc[0]
            u = int(units[np.flatnonzero(bad)[0]])
            raise DumpError(
                f"{where['file']}:{where['line']}: step {int(where['step'])} is outside the steps "
                f"[{int(self.firsts[u])}, {self._end(u)}) between this file's first step and the next file's: "
                "reading in blocks needs every file to hold consecutive steps; read such a series whole "
                "(read_lammps / read_liggghts, then to_archive)"
            )
        return self._parsed(files, (u0, u1, dump))

    def _parsed(self, files: list[str], group: tuple[int, int, Dump | None]) -> tuple[int, int, Dump | None]:
        """``group`` cached, its files reported to ``on_file``."""
        if self.on_file is not None:
            for f in files:
                self.on_file(f, os.path.getsize(f))
        self.cache.append(group)
        return group

    def _evict(self, before: int) -> None:
        """Forget groups holding only steps earlier than ``before``."""
        self.cache = [g for g in self.cache if self._end(g[1] - 1) is None or self._end(g[1] - 1) > before]

    def read(self, lo: int, hi: int) -> Dump | None:
        """The snapshots with steps in ``[lo, hi]``, or None if there is none."""
        u0 = max(int(np.searchsorted(self.firsts, lo, side="right")) - 1, 0)
        u1 = int(np.searchsorted(self.firsts, hi, side="right"))
        self._evict(lo)
        groups, u = [], u0
        while u < u1:  # cached groups where there are, one new group for each gap
            have = next((g for g in self.cache if g[0] <= u < g[1]), None)
            if have is None:
                stop = min([g[0] for g in self.cache if g[0] > u] + [u1])
                have = self._group(u, stop)
            groups.append(have)
            u = have[1]
        dumps = [g[2] for g in groups if g[2] is not None]
        return _subset(_concat(dumps), lo, hi) if dumps else None

    def windows(self, block: int, halo: int, start_step: int | None, stop_step: int | None = None):
        """``(dump, core steps)``: blocks of ``block`` steps in ``[start_step, stop_step)``, with
        ``halo`` neighbours each side (read across the range's ends too)."""
        u = 0 if start_step is None else max(int(np.searchsorted(self.firsts, start_step, side="right")) - 1, 0)
        last = len(self.units) if stop_step is None else int(np.searchsorted(self.firsts, stop_step, side="left"))
        per_unit = 1.0  # snapshots per unit, learnt as files are read
        while u < last:
            n = max(1, int(block // per_unit))
            stop = min(u + n, last)
            lo, hi = int(self.firsts[u]), self._end(stop - 1)
            if start_step is not None:
                lo = max(lo, int(start_step))
            if stop_step is not None:
                hi = int(stop_step) if hi is None else min(hi, int(stop_step))
            window = self.read(int(self.firsts[max(u - halo, 0)]),
                               np.iinfo(np.int64).max if stop + halo >= len(self.units)
                               else self._end(stop + halo - 1) - 1)
            u = stop
            if window is None:
                continue
            steps = window.snapshots["step"].to_numpy()
            in_core = (steps >= lo) & (steps < hi if hi is not None else True)
            core = np.flatnonzero(in_core)
            per_unit = max(1.0, len(core) / n) if len(core) else per_unit
            for k in range(0, len(core), block):
                part = core[k:k + block]
                first, last_row = max(part[0] - halo, 0), min(part[-1] + halo, len(steps) - 1)
                yield _subset(window, int(steps[first]), int(steps[last_row])), steps[part]


def _units(files, heads) -> tuple[np.ndarray, list[list[str]]]:
    """The first steps of a series' units in order (read-only) and each unit's files (name order)."""
    units: dict[int, list[str]] = {}
    for f, (step, _) in sorted(zip(files, heads), key=lambda fh: fh[1][0]):  # stable: name order
        units.setdefault(step, []).append(f)
    firsts = np.array(sorted(units), dtype=np.int64)
    firsts.setflags(write=False)
    return firsts, [units[s] for s in firsts.tolist()]


@functools.lru_cache(maxsize=8)
def _listing_units(listing: Listing) -> tuple[np.ndarray, list[list[str]]]:
    """:func:`_units` of a :class:`Listing`, remembered (the series' units are never changed)."""
    return _units(listing.files, listing.heads)


def _concat(dumps: list[Dump]) -> Dump:
    """One :class:`Dump` of several, in the given (step) order."""
    if len(dumps) == 1:
        return dumps[0]

    files, headers = [], []
    for d in dumps:
        headers += [dataclasses.replace(h, file=h.file + len(files)) for h in d.headers]
        files += d.files
    return Dump(
        rows=pd.concat([d.rows for d in dumps], ignore_index=True),
        snapshots=pd.concat([d.snapshots for d in dumps], ignore_index=True),
        files=files, kind=dumps[0].kind, units=next((d.units for d in dumps if d.units), None),
        headers=headers, offsets=np.concatenate([[0], np.cumsum([h.count for h in headers])]),
    )


def _subset(dump: Dump, lo: int, hi: int) -> Dump | None:
    """The snapshots of ``dump`` with steps in ``[lo, hi]`` (None if there is none)."""
    steps = dump.snapshots["step"].to_numpy()
    k0, k1 = int(np.searchsorted(steps, lo, side="left")), int(np.searchsorted(steps, hi, side="right"))
    if k0 == 0 and k1 == len(steps):
        return dump
    if k1 <= k0:
        return None
    r0, r1 = int(dump.offsets[k0]), int(dump.offsets[k1])
    return Dump(
        rows=dump.rows.iloc[r0:r1].reset_index(drop=True),
        snapshots=dump.snapshots.iloc[k0:k1].reset_index(drop=True),
        files=dump.files, kind=dump.kind, units=dump.units,
        headers=dump.headers[k0:k1], offsets=dump.offsets[k0:k1 + 1] - r0,
    )


def local_header(source, what: str = "contacts") -> tuple[str, list[str]]:
    """``(file, column names)`` of the first ``ITEM: ENTRIES`` line of a dump series, read
    from a file's start only (a one-file series may be large); a file that cannot be read
    (damaged: the series' reader reports it by its policy) passes to the next, and no
    header at all gives no names."""
    files = (list(source.files) if isinstance(source, Listing)  # one conversion's ranges: listed once
             else expand_names(source, f"{what} dump files"))
    for file in files:
        try:
            with open_stream(file) as f:
                for _, line in zip(range(1 << 16), f):
                    if line.startswith(b"ITEM: ENTRIES"):
                        return file, unique_names(tuple(line.decode("utf-8", "replace").split()[2:]), 0)
        except (OSError, EOFError, lzma.LZMAError, zlib.error):
            continue
    return files[0], []  # no header to read: the defaults, and the series' reader says what is wrong
