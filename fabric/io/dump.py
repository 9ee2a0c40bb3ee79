"""A fast parser of LAMMPS-style text dumps (``dump custom`` and ``dump local``).

LAMMPS, LIGGGHTS and their forks write snapshots as text blocks::

    ITEM: UNITS                      (optional, first snapshot only: dump_modify units yes)
    si
    ITEM: TIME                       (optional: dump_modify time yes)
    0.08
    ITEM: TIMESTEP
    160
    ITEM: NUMBER OF ATOMS            (dump local: NUMBER OF ENTRIES)
    150
    ITEM: BOX BOUNDS pp pp pp        (triclinic: "xy xz yz pp pp pp"; general: "abc origin pp pp pp")
    xlo xhi                          (triclinic: xlo_bound xhi_bound xy)
    ylo yhi                          (triclinic: ylo_bound yhi_bound xz)
    zlo zhi                          (triclinic: zlo_bound zhi_bound yz)
    ITEM: ATOMS id type x y z ...    (dump local: ENTRIES c_1[1] c_1[2] ...)
    <one line per atom or entry>

:func:`read_dump` reads one file or many (a path, a glob pattern or a list; plain,
gzip, bzip2 or xz, told apart by their first bytes, not by the name), one or many
snapshots per file, and returns a :class:`Dump`: one table of every row with the
header's column names, and one table of snapshots (step, time, box), sorted by
TIMESTEP whatever the file names. The headers are found with ``bytes.find``; the
numeric bodies of all snapshots with the same columns are joined and parsed in one
pass of a numba kernel (exact, as Python's ``float``, for up to 15 significant
digits; ``pyarrow.csv`` or ``pandas.read_csv``'s C engine otherwise), never line by
line in Python.

Triclinic boxes. A restricted triclinic box has edge vectors a = (lx, 0, 0),
b = (xy, ly, 0), c = (xz, yz, lz) from the origin (xlo, ylo, zlo); the dump writes the
bounding box of that parallelepiped (LAMMPS manual, "Triclinic (non-orthogonal)
simulation boxes")::

    xlo_bound = xlo + min(0, xy, xz, xy + xz)      xhi_bound = xhi + max(0, xy, xz, xy + xz)
    ylo_bound = ylo + min(0, yz)                   yhi_bound = yhi + max(0, yz)

which :func:`box_from_bounds` inverts into the cell matrix ``H`` (columns a, b, c) and
the origin.
"""

from __future__ import annotations

import bz2
import io
import lzma
import mmap
import os
import warnings
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field

import numba as _numba
import numpy as np
import pandas as pd
from llvmlite import ir as _ir
from numba import types as _types
from numba.extending import intrinsic as _intrinsic

from ..errors import DumpError, DumpWarning
from .damage import SKIP_HINT, Damage, natural_key, settle
from .sources import expand

try:  # optional fallback for numbers the numba kernel leaves to others (e.g. %.17g)
    import pyarrow as _pa
    import pyarrow.csv as _pacsv
except ImportError:  # pragma: no cover - exercised where pyarrow is absent
    _pa = _pacsv = None

AXES = ("x", "y", "z")


@dataclass
class Snapshot:
    """Header of one snapshot: where it is and what it says."""

    file: int  # index into Dump.files
    line: int  # 1-based line of its ITEM: TIMESTEP
    step: int
    count: int  # NUMBER OF ATOMS / ENTRIES
    kind: str  # "ATOMS" or "ENTRIES"
    columns: tuple[str, ...]
    box: tuple | None  # (origin (3,), H (3, 3), periodic (3,), flags str)
    time: float = np.nan
    units: str | None = None
    body: tuple[int, int] = (0, 0)  # byte range of the numeric body in its file's text
    body_line: int = 0  # 1-based line of the first body row


@dataclass
class Dump:
    """The rows and snapshot headers of one or many dump files.

    Attributes
    ----------
    rows : pandas.DataFrame
        One row per atom (``dump custom``) or entry (``dump local``) and snapshot, in
        snapshot order; the header's column names (float64) plus ``step`` (int64).
    snapshots : pandas.DataFrame
        One row per snapshot, sorted by step: ``step``, ``time`` (``ITEM: TIME`` or NaN),
        ``count``, ``file``, ``line``, ``origin_x..z`` [length units of the run],
        ``cell_ab`` (component a of edge vector b), ``periodic_x..z``, ``boundary``
        (the flags as written, e.g. ``"pp pp fs"``), ``triclinic``.
    files : list of str
        The files read, in the order given (``snapshots.file`` indexes it).
    kind : {"ATOMS", "ENTRIES"}
        ``dump custom`` (atoms) or ``dump local`` (entries).
    units : str or None
        The ``ITEM: UNITS`` style (e.g. ``"si"``) where written.
    headers : list of Snapshot
        Each snapshot's header, in snapshot order (where its rows came from).
    offsets : ndarray of int
        Row index of each snapshot's first row in ``rows``, and the row count at the end.
    """

    rows: pd.DataFrame
    snapshots: pd.DataFrame
    files: list[str]
    kind: str
    units: str | None = None
    headers: list[Snapshot] = field(default_factory=list, repr=False)
    offsets: np.ndarray | None = field(default=None, repr=False)

    def where(self, row: int) -> str:
        """``"file:line"`` of the row with position ``row`` in :attr:`rows`."""
        k = int(np.searchsorted(self.offsets, row, side="right") - 1)
        head = self.headers[k]
        return f"{self.files[head.file]}:{head.body_line + row - self.offsets[k]}"

    def snapshot_index(self) -> np.ndarray:
        """For every row, the position of its snapshot in :attr:`snapshots`."""
        return np.repeat(np.arange(len(self.headers)), np.diff(self.offsets))


# ----------------------------------------------------------------------------- files


COMPRESSION_MAGIC = ((b"\x1f\x8b", "gzip"), (b"BZh", "bz2"), (b"\xfd7zXZ\x00", "xz"))


def read_text(path: str | os.PathLike) -> tuple[bytes, str, bool]:
    """The (decompressed) bytes of a file, its compression, and whether the stream ended early.

    Compression is told by the magic bytes (gzip ``1f 8b``, bzip2 ``BZh``, xz
    ``fd 37 7a 58 5a 00``), not by the name. A truncated compressed stream yields what
    could be decompressed and ``True``; corrupt compressed data (a flipped byte, a bad
    CRC) raise :class:`CorruptStream` naming the byte where the corrupt member starts.

    Plain files of ``_MAP_BYTES`` or more are memory-mapped (read-only) rather than
    read: the parser then reads the page cache in place, without a copy into fresh,
    page-faulting memory (about 0.5 s per GB here). The map supports what the parser
    needs of ``bytes`` (``find``, slicing, the buffer protocol); it closes when the last
    reference goes.
    """
    with open(path, "rb") as f:
        head = f.read(8)
        kind = next((name for magic, name in COMPRESSION_MAGIC if head.startswith(magic)), "plain")
        size = os.fstat(f.fileno()).st_size
        if kind == "plain" and size >= max(_MAP_BYTES, 1):  # (an empty file cannot be mapped)
            return mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ), kind, False
        raw = head + f.read()
    if kind == "plain":
        return raw, kind, False
    if kind == "gzip":
        return _gunzip(raw, path)
    opener = bz2.BZ2Decompressor if kind == "bz2" else lzma.LZMADecompressor
    parts, rest = [], raw
    while rest:  # concatenated streams, as gzip allows
        d = opener()
        try:
            parts.append(d.decompress(rest))
        except (OSError, EOFError, lzma.LZMAError) as err:
            raise CorruptStream(f"{path}: corrupt {kind} stream at byte {len(raw) - len(rest)} ({err})",
                                b"".join(parts), kind) from None
        if not d.eof:
            return b"".join(parts), kind, True
        rest = d.unused_data
    return b"".join(parts), kind, False


_MAP_BYTES = 1 << 24  # plain files from 16 MB on are mapped, not read


class CorruptStream(DumpError):
    """Compressed data that fail their own checks (a flipped byte, a bad CRC); ``intact``
    holds what the members before the corrupt one decompressed to."""

    def __init__(self, message: str, intact: bytes, compression: str):
        super().__init__(message)
        self.intact, self.compression = intact, compression


def _gunzip(raw: bytes, path="") -> tuple[bytes, str, bool]:
    parts, rest = [], raw
    while rest[:2] == b"\x1f\x8b":  # members of a concatenated gzip file
        d = zlib.decompressobj(wbits=31)
        try:
            parts.append(d.decompress(rest))
        except zlib.error as err:  # a truncation is not an error of zlib's: only corrupt data are
            raise CorruptStream(f"{path}: corrupt gzip member at byte {len(raw) - len(rest)} ({err})",
                                b"".join(parts), "gzip") from None
        if not d.eof:
            return b"".join(parts), "gzip", True
        rest = d.unused_data
    return b"".join(parts), "gzip", False


def is_blank(data: bytes) -> bool:
    return not data[:4096].strip() and not bytes(data).strip()


def check_text(data: bytes, path: str) -> None:
    """Clear errors for files that are not text dumps at all."""
    if is_blank(data):
        raise DumpError(f"{path}: the file is empty")
    if b"ITEM: TIMESTEP".startswith(bytes(data[:14]).lstrip()):  # cut inside its first header line
        return
    if data[:4] == b"PK\x03\x04":
        raise DumpError(
            f"{path}: a zip archive (a NumPy .npz such as YADE recorder output? read those with "
            "fabric.io.read_yade), not a LAMMPS-style text dump"
        )
    if b"\x00" in data[:4096]:
        raise DumpError(
            f"{path}: a binary file, not a LAMMPS-style text dump (LAMMPS binary dumps can be "
            "converted with its tools/binary2txt)"
        )
    newline = data.find(b"\n")
    first = data[: newline if newline >= 0 else 80].decode("ascii", "replace").strip()
    if not first.startswith("ITEM:"):
        raise DumpError(
            f"{path}:1: not a LAMMPS-style text dump: expected 'ITEM: TIMESTEP' "
            f"(or 'ITEM: UNITS' / 'ITEM: TIME'), found {first[:80]!r}"
        )


# ----------------------------------------------------------------------------- headers


def box_from_bounds(header: str, lines: list[list[float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Origin, cell matrix and periodicity from an ``ITEM: BOX BOUNDS`` block.

    Parameters
    ----------
    header : str
        What follows ``ITEM: BOX BOUNDS``: the boundary flags (``"pp pp pp"``), after
        ``"xy xz yz"`` for a restricted triclinic box or ``"abc origin"`` for a general one.
    lines : list of three lists of float
        The three lines below it.

    Returns
    -------
    origin : (3,) ndarray
        Lower corner (xlo, ylo, zlo).
    cell : (3, 3) ndarray
        ``H``: column b is edge vector b (a = (lx, 0, 0), b = (xy, ly, 0), c = (xz, yz, lz)).
    periodic : (3,) bool ndarray
        ``p`` flags (both faces periodic).
    flags : str
        The boundary flags as written.
    """
    origin, cell, periodic, flags = _boxes_from_bounds(header, np.asarray(lines, dtype=np.float64)[None])
    return origin[0], cell[0], periodic, flags


def _boxes_from_bounds(header: str, bounds: np.ndarray):
    """:func:`box_from_bounds` for many snapshots with the same flags: ``bounds``
    (snapshots, 3, 2 or 3 or 4). Returns origins (n, 3), cells (n, 3, 3), periodic (3,), flags."""
    tokens = header.split()
    general = tokens[:2] == ["abc", "origin"]
    triclinic = tokens[:3] == ["xy", "xz", "yz"]
    flags = tokens[2:] if general else tokens[3:] if triclinic else tokens
    periodic = np.array([f.startswith("p") for f in flags[:3]] + [False] * (3 - len(flags[:3])))
    b = np.asarray(bounds, dtype=np.float64)
    if general:
        return b[:, :, 3].copy(), b[:, :, :3].transpose(0, 2, 1).copy(), periodic, " ".join(flags)
    lo, hi = b[:, :, 0].copy(), b[:, :, 1].copy()
    zero = np.zeros(len(b))
    xy, xz, yz = (b[:, 0, 2], b[:, 1, 2], b[:, 2, 2]) if triclinic else (zero, zero, zero)
    if triclinic:
        lo[:, 0] -= np.minimum.reduce([zero, xy, xz, xy + xz])
        hi[:, 0] -= np.maximum.reduce([zero, xy, xz, xy + xz])
        lo[:, 1] -= np.minimum(zero, yz)
        hi[:, 1] -= np.maximum(zero, yz)
    length = hi - lo
    cell = np.zeros((len(b), 3, 3))
    cell[:, 0, 0], cell[:, 1, 1], cell[:, 2, 2] = length[:, 0], length[:, 1], length[:, 2]
    cell[:, 0, 1], cell[:, 0, 2], cell[:, 1, 2] = xy, xz, yz
    return lo, cell, periodic, " ".join(flags)


def _line(data: bytes, pos: int) -> tuple[str, int]:
    end = data.find(b"\n", pos)
    if end < 0:
        end = len(data)
    return data[pos:end].decode("ascii", "replace").strip(), end + 1


class _Truncated(Exception):
    """The text ends inside a snapshot."""


def scan(data: bytes, path: str, file_index: int = 0, skip_bad: bool = False
         ) -> tuple[list[Snapshot], dict | None, list[str]]:
    """Headers of every complete snapshot in one file's text.

    Returns the snapshots; if the text ends inside one, a dict describing the incomplete
    snapshot (``step``, ``line``, ``lines`` found beyond its last complete snapshot),
    else None; and, with ``skip_bad``, the messages of the corrupt snapshots skipped (the
    scan goes on at the next ``ITEM: TIME``/``ITEM: TIMESTEP``). Corruption in the middle
    of the file (a count that does not match its rows, a header that does not parse)
    raises :class:`DumpError` naming the line unless ``skip_bad``.
    """
    out: list[Snapshot] = []
    skipped: list[str] = []
    pos, line_no, n = 0, 1, len(data)
    array = np.frombuffer(data, dtype=np.uint8)
    units, time = None, np.nan
    head_start = 0
    last_good_pos, last_good_line = 0, 1
    head: dict = {}
    item = ""
    try:
        while pos < n:
            try:
                text, nxt = _line(data, pos)
                if nxt > n:  # a last line without its newline: cut short
                    raise _Truncated
                if not text:  # blank line between snapshots
                    pos, line_no = nxt, line_no + 1
                    continue
                if not text.startswith("ITEM:"):
                    raise DumpError(f"{path}:{line_no}: expected an 'ITEM:' line, found {text[:80]!r}")
                item = text[5:].strip()
                if item == "UNITS":
                    units, pos = _value(data, nxt, n, str, path, line_no + 1)
                    line_no += 2
                elif item == "TIME":
                    head_start = pos
                    time, pos = _value(data, nxt, n, float, path, line_no + 1)
                    line_no += 2
                elif item == "TIMESTEP":
                    if np.isnan(time):
                        head_start = pos
                    step, pos = _value(data, nxt, n, int, path, line_no + 1)
                    head = {"line": line_no, "step": step, "time": time, "units": units}
                    line_no += 2
                elif item.startswith("NUMBER OF "):
                    head["count"], pos = _value(data, nxt, n, int, path, line_no + 1)
                    line_no += 2
                elif item.startswith("BOX BOUNDS"):
                    rows, at = [], nxt
                    for k in range(3):
                        value, at = _line(data, at)
                        if at > n or (not value and not bytes(data[at:]).strip()):
                            raise _Truncated
                        try:
                            rows.append([float(v) for v in value.split()])
                        except ValueError:
                            raise DumpError(f"{path}:{line_no + 1 + k}: box bounds are not numbers: {value!r}") from None
                    try:
                        head["box"] = box_from_bounds(item[len("BOX BOUNDS"):], rows)
                    except (ValueError, IndexError):
                        raise DumpError(f"{path}:{line_no + 1}: box bounds are not three rows of 2-4 numbers: "
                                        f"{rows}") from None
                    pos = at
                    line_no += 4
                elif item.startswith(("ATOMS", "ENTRIES")):
                    kind = "ATOMS" if item.startswith("ATOMS") else "ENTRIES"
                    if "step" not in head or "count" not in head:
                        raise DumpError(f"{path}:{line_no}: 'ITEM: {kind}' before 'ITEM: TIMESTEP' and 'ITEM: NUMBER OF {kind}'")
                    names = tuple(item[len(kind):].split())
                    start = nxt
                    end, lines = _skip_lines(array, start, head["count"])
                    if lines != head["count"]:
                        if end < n:  # the next ITEM came early: corrupt inside the file, not cut short
                            raise DumpError(
                                f"{path}:{line_no}: snapshot at step {head['step']} declares {head['count']} "
                                f"{kind.lower()} but has {lines} lines before the next ITEM"
                            )
                        raise _Truncated
                    out.append(Snapshot(
                        file=file_index, line=head["line"], step=head["step"], count=head["count"], kind=kind,
                        columns=names, box=head.get("box"), time=head["time"], units=head["units"],
                        body=(start, end), body_line=line_no + 1,
                    ))
                    line_no += 1 + lines
                    pos = end
                    last_good_pos, last_good_line = pos, line_no
                    head, time = {}, np.nan
                    if _RUNS and pos < n:  # the snapshots that follow with like headers: one kernel call
                        more, pos, line_no = _scan_run(data, array, head_start, out[-1], pos, line_no)
                        out.extend(more)
                        last_good_pos, last_good_line = pos, line_no
                else:
                    raise DumpError(f"{path}:{line_no}: unknown header 'ITEM: {item[:60]}'")
            except DumpError as err:
                if not skip_bad:
                    raise
                skipped.append(str(err))
                pos, line_no = _resync(data, pos, line_no, past_step=item == "TIME")
                head, time, item = {}, np.nan, ""
                head_start = last_good_pos = pos
                last_good_line = line_no
    except _Truncated:
        tail = bytes(data[last_good_pos:]).count(b"\n") + (0 if data[-1:] == b"\n" else 1)
        return out, {"step": head.get("step"), "line": last_good_line, "lines": tail}, skipped
    if head:  # headers without a body at the end of the file
        return out, {"step": head.get("step"), "line": last_good_line,
                     "lines": bytes(data[last_good_pos:]).count(b"\n")}, skipped
    return out, None, skipped


def _resync(data, pos: int, line_no: int, past_step: bool) -> tuple[int, int]:
    """Position and line of the next snapshot's first header (``ITEM: TIME`` or ``ITEM:
    TIMESTEP``) after ``pos`` (past the next ``ITEM: TIMESTEP`` first where a TIME line
    failed: that TIMESTEP is its own snapshot's); the end of the text if there is none."""
    start = pos
    if past_step:
        at = data.find(b"\nITEM: TIMESTEP", pos)
        pos = len(data) if at < 0 else at + 1
    at = data.find(b"\nITEM: TIME", pos + 1)
    new = len(data) if at < 0 else at + 1
    return new, line_no + bytes(data[start:new]).count(b"\n")


_RUNS = True  # find runs of like headers with _run_kernel (False: line by line only)

# Header lines of a run: fixed text, or the value of TIMESTEP / NUMBER OF / TIME / BOX BOUNDS
_FIXED, _STEP, _COUNT, _TIME, _BOX = 0, 1, 2, 3, 4


def _scan_run(data, array, head_start, first: Snapshot, pos: int, line_no: int):
    """The snapshots after ``first`` whose header lines repeat its own but for the values
    (step, count, time, box): found by one call of :func:`_run_kernel` instead of a Python
    pass per snapshot (files of thousands of small snapshots spent most of their time
    there). Stops before the first snapshot that differs, is cut short or malformed: the
    line-by-line scan takes it from there, with its errors.

    Returns (snapshots, position, line number) after the last one found.
    """
    header = bytes(data[head_start:first.body[0]])
    lines = header.split(b"\n")[:-1]
    kinds, follow = [], None
    for text in lines:
        if follow:
            kinds.append(follow.pop(0))
            continue
        if not text.startswith(b"ITEM: "):
            return [], pos, line_no
        kinds.append(_FIXED)
        item = text[6:].strip()
        follow = ([_TIME] if item == b"TIME" else [_STEP] if item == b"TIMESTEP" else
                  [_COUNT] if item.startswith(b"NUMBER OF ") else [_BOX] * 3 if item.startswith(b"BOX BOUNDS") else [])
    if follow or kinds.count(_STEP) != 1 or kinds.count(_COUNT) != 1 or any(b"\r" in t for t in lines):
        return [], pos, line_no
    template = np.frombuffer(b"".join(lines) or b" ", np.uint8)
    lengths = np.array([len(t) for t in lines], np.int64)
    capacity = max(16, (len(data) - pos) // max(1, len(header) + first.count * 2))
    found, stop, values, spans = _run_kernel(array, pos, template, lengths, np.array(kinds, np.int64), capacity)
    if found == 0:
        return [], pos, line_no
    values, spans = values[:found], spans[:found]
    # floats of TIME and BOX BOUNDS lines: Python's float, all of the run at once
    where = [k for k, kind in enumerate(kinds) if kind in (_TIME, _BOX)]
    texts = b" ".join(bytes(data[a:b]) for row in spans[:, where] for a, b in row).split()
    try:
        numbers = np.array(texts, dtype=np.float64) if texts else np.empty(0)
    except ValueError:  # a TIME or box value that is no number: the line-by-line scan names it
        return [], pos, line_no
    time_at = kinds.index(_TIME) if _TIME in kinds else None
    box_rows = [k for k, kind in enumerate(kinds) if kind == _BOX]
    per = [len(bytes(data[a:b]).split()) for a, b in spans[0, where]]
    if numbers.size != found * sum(per):
        return [], pos, line_no
    numbers = numbers.reshape(found, sum(per))
    offsets = np.concatenate([[0], np.cumsum(per)])
    times = numbers[:, offsets[where.index(time_at)]] if time_at is not None else np.full(found, np.nan)
    if box_rows:
        flags = lines[box_rows[0] - 1][len(b"ITEM: BOX BOUNDS"):].decode("ascii")
        columns = [numbers[:, offsets[where.index(k)]:offsets[where.index(k) + 1]] for k in box_rows]
        if len({c.shape[1] for c in columns}) != 1:
            return [], pos, line_no
        origin, cell, periodic, flags = _boxes_from_bounds(flags, np.stack(columns, axis=1))
    step_line = kinds.index(_STEP) - 1  # the ITEM: TIMESTEP line
    out = []
    for j in range(found):
        step, count, body_start, body_end = values[j]
        out.append(Snapshot(
            file=first.file, line=line_no + step_line, step=int(step), count=int(count), kind=first.kind,
            columns=first.columns, box=(origin[j], cell[j], periodic, flags) if box_rows else None,
            time=float(times[j]), units=first.units, body=(int(body_start), int(body_end)),
            body_line=line_no + len(lines),
        ))
        line_no += len(lines) + int(count)
    return out, int(stop), line_no


@_numba.njit(cache=True, nogil=True)
def _run_kernel(buf, pos, template, lengths, kinds, capacity):
    """Snapshots from ``pos`` whose header lines are the template's (fixed lines equal
    byte for byte; STEP and COUNT lines non-negative integers; TIME and BOX lines any
    text, parsed later) and whose bodies hold COUNT lines. Returns (found, position
    after the last, (found, 4) int64: step, count, body start, body end, (found, lines, 2)
    int64 byte spans of every header line)."""
    n = buf.size
    values = np.empty((capacity, 4), np.int64)
    spans = np.empty((capacity, lengths.size, 2), np.int64)
    found = 0
    while found < capacity and pos < n:
        p = pos
        at = 0
        step = -1
        count = -1
        good = True
        for k in range(lengths.size):
            e = p
            while e < n and buf[e] != 10:
                e += 1
            if e >= n:
                good = False
                break
            spans[found, k, 0] = p
            spans[found, k, 1] = e
            kind = kinds[k]
            if kind == 0:
                if e - p != lengths[k]:
                    good = False
                    break
                for j in range(lengths[k]):
                    if buf[p + j] != template[at + j]:
                        good = False
                        break
                if not good:
                    break
            elif kind == 1 or kind == 2:
                value = 0
                digits = 0
                j = p
                while j < e and buf[j] == 32:
                    j += 1
                while j < e and 48 <= buf[j] <= 57 and digits < 18:
                    value = value * 10 + (buf[j] - 48)
                    digits += 1
                    j += 1
                while j < e and buf[j] == 32:
                    j += 1
                if digits == 0 or j != e:
                    good = False
                    break
                if kind == 1:
                    step = value
                else:
                    count = value
            at += lengths[k]
            p = e + 1
        if not good:
            break
        end, lines = _skip_lines(buf, p, count)
        if lines != count:
            break
        values[found, 0] = step
        values[found, 1] = count
        values[found, 2] = p
        values[found, 3] = end
        found += 1
        pos = end
    return found, pos, values, spans


def _value(data, pos, n, kind, path="", line_no=0):
    text, nxt = _line(data, pos)
    if nxt > n or (not text and not bytes(data[pos:]).strip()):  # the text ends here: cut short
        raise _Truncated
    if not text:
        raise DumpError(f"{path}:{line_no}: expected {kind.__name__} value, found an empty line")
    try:
        return kind(text.split()[0]) if kind is not str else text, nxt
    except ValueError:
        raise DumpError(f"{path}:{line_no}: expected {kind.__name__} value, found {text[:40]!r}") from None


# ----------------------------------------------------------------------------- bodies


def parse_numbers(buffers, names: list[str], nrows: int, where=None, threads: int | None = None,
                  counts=None) -> dict[str, np.ndarray]:
    """Parse whitespace-separated numeric rows into float64 columns.

    A numba kernel (:func:`_parse_block`) reads the bodies in place, in one pass, and
    exactly (as Python's ``float``) for the usual dump formats; where too many tokens
    fall outside its fast path (e.g. 17-digit ``%.17g`` output), ``pyarrow.csv`` or
    pandas's C engine parse the joined bodies instead.

    Parameters
    ----------
    buffers : list of (bytes, starts, ends)
        A file's text and the byte ranges of its bodies (rows separated by ``\\n``).
    names : list of str
        One name per column.
    nrows : int
        Rows in all (the snapshots' NUMBER OF ATOMS / ENTRIES).
    where : callable, optional
        ``where(row) -> "file:line"`` for error messages.
    threads : int, optional
        Threads parsing independent stretches of rows at once (the kernel releases the
        GIL); ``os.cpu_count()`` by default, 1 for one pass in this thread. The result
        is the same whatever the number; on any malformed row the serial path runs
        again so that errors are those of the one-thread pass.
    counts : list of lists of int, optional
        Rows of each body (NUMBER OF ATOMS / ENTRIES), per buffer: where to split them.

    Returns
    -------
    dict of str to (nrows,) float64 ndarray
    """
    out = np.empty((len(names), nrows))
    workers = _workers(threads)
    # threads only for large bodies: with many small files, the Python work around each
    # one (holding the GIL) costs more than a second thread gains
    if workers > 1 and counts is not None and nrows >= 2 * _MIN_TASK_ROWS * len(buffers):
        done = _parse_threaded(buffers, counts, names, nrows, where, out, workers)
        if done is not None:
            return done
    row = 0
    for text, starts, ends in buffers:
        data = np.frombuffer(text, dtype=np.uint8)
        slow = np.empty((max(64, nrows // 20), 4), dtype=np.int64)
        first = row
        row, nslow, bad = _parse_block(data, np.asarray(starts, np.int64), np.asarray(ends, np.int64), row,
                                       len(names), _POW10, out, slow)
        if bad >= 0:
            _locate(b"".join(text[s:e] for s, e in zip(starts, ends)), names,
                    where and (lambda r, first=first: where(first + r)))
        if nslow < 0:  # mostly tokens beyond the fast path: let a general parser have it all
            return _parse_other(b"".join(t[s:e] for t, ss, ee in buffers for s, e in zip(ss, ee)), names, where)
        for r, col, start, end in slow[:nslow]:
            token = text[start:end]
            try:
                out[col, r] = float(token)
            except ValueError:
                loc = where(int(r)) if where else f"row {r + 1}"
                raise DumpError(f"{loc}: column {names[col]!r} holds {token.decode('ascii', 'replace')!r}, "
                                "not a number") from None
    if row != nrows:
        raise DumpError(f"{where(0) if where else 'rows'}: parsed {row} rows where the headers declare {nrows}")
    return {name: out[k] for k, name in enumerate(names)}


_MIN_TASK_ROWS = 20000  # rows below which a stretch is not worth a thread of its own


def _split(array, starts, ends, counts, pieces):
    """Cut one buffer's bodies into ``pieces`` stretches of about equal rows at line
    starts: lists of (starts, ends, first row, rows)."""
    total = int(sum(counts))
    cum = np.concatenate([[0], np.cumsum(counts)])
    cuts = [total * j // pieces for j in range(pieces + 1)]
    where = []  # (body index, byte position) of each cut
    for r in cuts:
        k = min(int(np.searchsorted(cum, r, side="right") - 1), len(counts) - 1)
        if r >= total:
            where.append((len(counts) - 1, int(ends[-1])))
            continue
        pos, got = _skip_lines(array, int(starts[k]), r - int(cum[k]))
        if got != r - cum[k]:
            return None
        where.append((k, int(pos)))
    out = []
    for j in range(pieces):
        (k0, p0), (k1, p1) = where[j], where[j + 1]
        ss = [p0] + [int(starts[k]) for k in range(k0 + 1, k1 + 1)]
        ee = [int(ends[k]) for k in range(k0, k1)] + [p1]
        out.append((np.asarray(ss, np.int64), np.asarray(ee, np.int64), cuts[j], cuts[j + 1] - cuts[j]))
    return out


def _parse_threaded(buffers, counts_of, names, nrows, where, out, workers):
    """:func:`parse_numbers` over stretches of rows in a thread pool, or None where the
    one-thread pass must decide (a malformed row, too many slow tokens in a stretch,
    bodies whose rows are not their lines)."""
    from concurrent.futures import ThreadPoolExecutor

    tasks = []  # (buffer index, data, starts, ends, first row, rows)
    row = 0
    for b, ((text, starts, ends), counts) in enumerate(zip(buffers, counts_of)):
        data = np.frombuffer(text, dtype=np.uint8)
        total = int(sum(counts))
        pieces = max(1, min(workers, total // _MIN_TASK_ROWS))
        parts = _split(data, starts, ends, counts, pieces) if pieces > 1 else \
            [(np.asarray(starts, np.int64), np.asarray(ends, np.int64), 0, total)]
        if parts is None:
            return None
        tasks.extend((b, data, ss, ee, row + r0, rows) for ss, ee, r0, rows in parts)
        row += total
    if row != nrows:
        return None

    def run(task):
        b, data, ss, ee, r0, rows = task
        slow = np.empty((max(64, rows // 20), 4), dtype=np.int64)
        got, nslow, bad = _parse_block(data, ss, ee, 0, len(names), _POW10, out[:, r0:r0 + rows], slow)
        return got == rows and bad < 0 and nslow >= 0, slow[:max(nslow, 0)], r0

    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(run, tasks))
    if not all(ok for ok, _, _ in results):
        return None
    # the one-thread pass, file by file: too many slow tokens -> a general parser for all
    for b, (text, starts, ends) in enumerate(buffers):
        mine = [(slow, r0) for (ok, slow, r0), t in zip(results, tasks) if t[0] == b]
        if sum(len(slow) for slow, _ in mine) > max(64, nrows // 20):
            return _parse_other(b"".join(t[s:e] for t, ss, ee in buffers for s, e in zip(ss, ee)), names, where)
        for slow, r0 in mine:
            for r, col, start, end in slow:
                token = text[start:end]
                r = int(r) + r0
                try:
                    out[col, r] = float(token)
                except ValueError:
                    loc = where(r) if where else f"row {r + 1}"
                    raise DumpError(f"{loc}: column {names[col]!r} holds {token.decode('ascii', 'replace')!r}, "
                                    "not a number") from None
    return {name: out[k] for k, name in enumerate(names)}


@_numba.njit(cache=True, nogil=True)
def _skip_lines(buf, start, count):
    """Position after ``count`` lines from ``start``; stops early at EOF or at a line
    starting with ``I`` (an ``ITEM:``). Returns (position, lines skipped).

    Newlines are searched eight bytes at a time (a SWAR zero-byte test on 64-bit words,
    read through ``words``, a uint64 view of the 8-aligned prefix of ``buf``); only the
    word holding a newline is looked at byte by byte."""
    i = start
    n = buf.size
    nw = n // 8
    words = buf[: nw * 8].view(np.uint64)
    ones = np.uint64(0x0101010101010101)
    highs = np.uint64(0x8080808080808080)
    nl = np.uint64(0x0A0A0A0A0A0A0A0A)
    k = 0
    while k < count and i < n:
        if buf[i] == 73:  # 'I': the next header came early
            return i, k
        while i < n and (i & 7) != 0 and buf[i] != 10:
            i += 1
        if i < n and buf[i] != 10:
            w = i >> 3
            while w < nw:
                x = words[w] ^ nl
                if ((x - ones) & ~x & highs) != 0:
                    break
                w += 1
            i = w * 8
            while i < n and buf[i] != 10:
                i += 1
        if i < n:
            k += 1
            i += 1
    return i, k


def _parse_other(buf, names, where):
    first = bytes(buf[: bytes(buf[:65536]).find(b"\n") + 1 or len(buf)])
    trailing = first.endswith(b" \n") or first.endswith(b" ")
    regular = not (b"  " in first or first.startswith(b" ") or b"\t" in first or b"\r" in first)
    if _pacsv is not None and regular:
        try:
            return _parse_arrow(buf, names, trailing)
        except (_pa.ArrowInvalid, _pa.ArrowTypeError):
            pass  # irregular rows somewhere: find them or fall back to pandas
    return _parse_pandas(buf, names, where)


_POW10 = np.array([10.0**k for k in range(23)])



@_intrinsic
def _byte(typingctx, buf, i):
    """``buf[i]`` as int64 without numba's negative-index wraparound (``0 <= i <
    buf.size`` is the caller's duty): it costs three instructions a byte in the
    parser's inner loops (about 30 % of its time)."""
    sig = _types.int64(buf, _types.int64)

    def codegen(context, builder, signature, args):
        array = context.make_array(signature.args[0])(context, builder, args[0])
        pointer = builder.gep(array.data, [args[1]], inbounds=True)
        return builder.zext(builder.load(pointer), _ir.IntType(64))

    return sig, codegen


@_numba.njit(cache=True, nogil=True, error_model="numpy")
def _parse_block(buf, starts, ends, row, ncols, pow10, out, slow):
    """Parse rows of ncols whitespace-separated numbers into out[col, row] (float64).

    Exact (correctly rounded) for tokens of <= 15 significant digits and decimal
    exponents within +-22 (Clinger's fast path: an exact integer mantissa times or
    over an exact power of ten, one rounding); other tokens (nan, inf, long or odd
    ones) are listed in ``slow`` (row, col, start, end) for Python's float().
    ``buf[starts[k]:ends[k]]`` are the bodies; rows go to ``out[:, row:]``.
    Returns (next row, number of slow tokens or -1 if ``slow`` is full, first
    malformed row or -1).
    """
    nslow = 0
    col = 0
    nrows = out.shape[1]
    for k in range(starts.size):
        i = starts[k]
        n = ends[k]
        while i < n:
            c = _byte(buf, i)
            if c == 32 or c == 9 or c == 13:
                i += 1
                continue
            if c == 10:
                if col != 0:
                    if col != ncols:
                        return row, nslow, row
                    row += 1
                    col = 0
                i += 1
                continue
            # a token: sign, digits, '.', digits, exponent; d is the next byte - '0'
            start = i
            neg = c == 45
            signed = (c == 45) | (c == 43)
            i += signed
            mant = 0
            digits = 0  # significant digits: from the first non-zero one
            d = _byte(buf, i) - 48 if i < n else -1
            while 0 <= d <= 9:
                mant = mant * 10 + d
                digits += mant != 0
                i += 1
                d = _byte(buf, i) - 48 if i < n else -1
            seen = i > start + signed
            exp10 = 0
            if d == -2:  # '.'
                i += 1
                fraction = i
                d = _byte(buf, i) - 48 if i < n else -1
                while 0 <= d <= 9:
                    mant = mant * 10 + d
                    digits += mant != 0
                    i += 1
                    d = _byte(buf, i) - 48 if i < n else -1
                exp10 = fraction - i
                seen = seen or i > fraction
            ok = seen and digits <= 15
            if seen and (d == 53 or d == 21):  # 'e' or 'E'
                i += 1
                eneg = False
                if i < n:
                    s = _byte(buf, i)
                    eneg = s == 45
                    i += (s == 45) | (s == 43)
                e = 0
                first = i
                d = _byte(buf, i) - 48 if i < n else -1
                while 0 <= d <= 9:
                    e = e * 10 + d
                    i += 1
                    d = _byte(buf, i) - 48 if i < n else -1
                if i == first or i - first > 4:
                    ok = False
                exp10 += -e if eneg else e
            if i < n and not (d == -16 or d == -38 or d == -39 or d == -35):  # not ' ' '\n' '\t' '\r'
                ok = False
                while i < n:
                    c = _byte(buf, i)
                    if c == 32 or c == 10 or c == 9 or c == 13:
                        break
                    i += 1
            if col >= ncols or row >= nrows:
                return row, nslow, row
            if ok and -22 <= exp10 <= 22:
                v = float(mant)
                v = v * pow10[exp10] if exp10 >= 0 else v / pow10[-exp10]
            elif ok and mant == 0:
                v = 0.0
            else:
                ok = False
                v = np.nan
            if not ok:
                if nslow >= slow.shape[0]:
                    return row, -1, -1
                slow[nslow, 0] = row
                slow[nslow, 1] = col
                slow[nslow, 2] = start
                slow[nslow, 3] = i
                nslow += 1
            out[col, row] = -v if neg else v
            col += 1
    if col != 0:
        if col != ncols:
            return row, nslow, row
        row += 1
    return row, nslow, -1


def _parse_arrow(buf, names, trailing):
    cols = list(names) + (["_trailing_"] if trailing else [])
    table = _pacsv.read_csv(
        _pa.py_buffer(buf),
        read_options=_pacsv.ReadOptions(column_names=cols, block_size=1 << 24),
        parse_options=_pacsv.ParseOptions(delimiter=" ", quote_char=False, double_quote=False),
        convert_options=_pacsv.ConvertOptions(
            column_types={c: _pa.float64() for c in names},
            include_columns=list(names),
            strings_can_be_null=False,
            quoted_strings_can_be_null=False,
        ),
    )
    return {c: table.column(c).to_numpy() for c in names}


def _parse_pandas(buf, names, where):
    extra = ["_extra1_", "_extra2_"]
    try:
        frame = pd.read_csv(
            io.BytesIO(bytes(buf)), sep=r"\s+", header=None, names=list(names) + extra,
            dtype=np.float64, engine="c", na_filter=True, skip_blank_lines=True,
        )
    except ValueError:
        frame = None
    if frame is not None and len(frame) == bytes(buf).count(b"\n") + (not bytes(buf).endswith(b"\n")):
        ragged = frame[extra].notna().any(axis=1) | frame[list(names)].isna().any(axis=1)
        if not ragged.any():
            return {c: frame[c].to_numpy() for c in names}
    _locate(buf, names, where)  # raises with file:line where the rows are malformed
    if frame is None:
        raise DumpError(f"{where(0) if where else 'rows'}: the rows could not be parsed as numbers")
    return {c: frame[c].to_numpy() for c in names}  # only literal nan: kept


def _locate(buf, names, where):
    """Find the first malformed row (slow, Python: on the error path only) and raise."""
    for row, raw in enumerate(bytes(buf).split(b"\n")):
        if not raw.strip():
            continue
        tokens = raw.split()
        loc = where(row) if where else f"row {row + 1}"
        if len(tokens) != len(names):
            raise DumpError(
                f"{loc}: {len(tokens)} values where the header names {len(names)} columns "
                f"({' '.join(names[:8])}{' ...' if len(names) > 8 else ''})"
            )
        for name, tok in zip(names, tokens):
            try:
                float(tok)
            except ValueError:
                raise DumpError(f"{loc}: column {name!r} holds {tok.decode('ascii', 'replace')!r}, not a number") from None


# ----------------------------------------------------------------------------- read


def unique_names(names: tuple[str, ...], count: int) -> list[str]:
    if not names:  # very old dumps: no column names in the header
        names = tuple(f"col{k + 1}" for k in range(count))
    out, seen = [], {}
    for name in names:
        seen[name] = seen.get(name, 0) + 1
        out.append(name if seen[name] == 1 else f"{name}.{seen[name] - 1}")
    return out


def read_dump(
    source: str | os.PathLike | Iterable[str | os.PathLike],
    *,
    strict: bool = False,
    skip_bad: bool = False,
    kind: str | None = None,
    threads: int | None = None,
) -> Dump:
    """Read LAMMPS-style text dumps into one table of rows and one of snapshots.

    Parameters
    ----------
    source : str, path, or list of them
        A file, a glob pattern (``"post/atoms_*.dump*"``) or a list; plain or
        compressed (gzip, bzip2, xz: told by the magic bytes); one or many snapshots
        per file. Snapshots are sorted by TIMESTEP, not by file name.
    strict : bool
        Raise :class:`DumpError` on an incomplete last snapshot or a repeated step
        instead of dropping it with a :class:`DumpWarning`.
    skip_bad : bool
        Skip damaged snapshots before the end of the series (cut short, corrupt
        compressed data, headers or rows that do not parse) with a :class:`DumpWarning`
        instead of raising (:mod:`fabric.io.damage` has the policy).
    kind : {"ATOMS", "ENTRIES"}, optional
        Require ``dump custom`` (atoms) or ``dump local`` (entries) files.
    threads : int, optional
        Threads parsing the numeric bodies (``os.cpu_count()`` by default; 1: one
        pass in the calling thread). The result does not depend on it.

    Returns
    -------
    Dump

    Raises
    ------
    DumpError
        Empty, binary, zip (``.npz``) or CSV files; corrupt headers, rows or compressed
        data (naming file and line, or the byte of a corrupt gzip member); rows with the
        wrong number of values or non-numbers; mixed kinds; no complete snapshot.
    FileNotFoundError
        Nothing matches ``source``.
    """
    files = [str(p) for p in expand(source, "dump files")]
    dump, damages = read_files(files, strict=strict, skip_bad=skip_bad, kind=kind, threads=threads, series_end=True)
    if dump is None:
        found = f": {damages[0].what}" if damages else ""
        raise DumpError(f"{source}: no complete snapshot in {len(files)} file(s){found}")
    return dump


def read_files(files: list[str], *, strict: bool, skip_bad: bool, kind: str | None, threads: int | None,
               series_end: bool) -> tuple[Dump | None, list]:
    """:func:`read_dump` of ``files`` (None if no snapshot is complete), with the damage
    found; ``series_end``: the series ends with these files (its last snapshot is theirs)."""
    texts, headers, damages, tails = [], [], [], []
    for index, (path, (data, compression, cut, corrupt)) in enumerate(zip(files, _read_all(files, threads))):
        texts.append(data)
        if corrupt is not None:
            if not skip_bad:
                raise DumpError(f"{corrupt}: {SKIP_HINT}")
            damages.append(Damage(f"{corrupt}; the rest of the file is not read", cut=False, last=False))
        if is_blank(data):
            if corrupt is None:
                if len(files) == 1:
                    raise DumpError(f"{path}: the file is empty")
                tails.append((index, {"step": None, "line": 1, "lines": 0, "empty": True}, compression, cut))
            continue
        check_text(data, path)
        try:
            snaps, tail, skipped = scan(data, path, index, skip_bad=skip_bad)
        except DumpError as err:
            raise DumpError(f"{err}; {SKIP_HINT}") from None
        damages += [Damage(msg, cut=False, last=False) for msg in skipped]
        if corrupt is None and (tail is not None or cut):
            tails.append((index, tail, compression, cut))
        headers.extend(snaps)
    damages += _placed(tails, headers, files, series_end)
    if headers and skip_bad:
        headers, bad = _parsable(headers, texts, files, threads)
        damages += bad
    settle(damages, strict=strict, skip_bad=skip_bad, error=DumpError, warning=DumpWarning, stacklevel=4)
    if not headers:
        return None, damages
    kinds = sorted({h.kind for h in headers})
    if len(kinds) > 1 or (kind is not None and kinds != [kind]):
        what = {"ATOMS": "dump custom/atom (ITEM: ATOMS)", "ENTRIES": "dump local (ITEM: ENTRIES)"}
        found = [f"{files[h.file]} is {what[h.kind]}" for h in headers if kind is None or h.kind != kind][:2]
        need = f"{what[kind]} files" if kind else "files of one kind"
        raise DumpError(f"expected {need}: {'; '.join(found)}")
    headers = _sorted_unique(headers, files, strict)
    try:
        rows, offsets = _bodies(headers, texts, files, threads)
    except DumpError as err:
        raise DumpError(f"{err}; {SKIP_HINT}") from None
    units = next((h.units for h in headers if h.units), None)
    return Dump(rows=rows, snapshots=_snapshot_table(headers, files), files=files, kind=kinds[0],
                units=units, headers=headers, offsets=offsets), damages


def _placed(tails, headers, files, series_end: bool) -> list[Damage]:
    """The incomplete snapshots ``(file index, tail, compression, cut)`` as
    :class:`~fabric.io.damage.Damage`, each told whether it is the series' last: its step
    after every other step; without a step, after its own file's snapshots where those
    end the series, or in the last file by (natural) name where the file has none."""
    steps = [h.step for h in headers] + [t["step"] for _, t, _, _ in tails if t is not None and t["step"] is not None]
    top = max(steps, default=None)
    last_file = max(range(len(files)), key=lambda k: natural_key(files[k]))
    out = []
    for index, tail, compression, cut in tails:
        path = files[index]
        own = [h.step for h in headers if h.file == index]
        stream = f" (the {compression} stream is truncated)" if cut else ""
        if tail is None:  # the stream ends after a complete snapshot: nothing of it is dropped
            last = series_end and bool(own) and max(own) == top
            out.append(Damage(f"{path}: the {compression} stream is truncated after its last complete snapshot "
                              f"(step {max(own, default=None)})", cut=True, last=bool(last), lost="nothing"))
            continue
        if tail["step"] is not None:
            last = series_end and tail["step"] == top and steps.count(top) == 1
            at = f"step {tail['step']}"
        elif own:
            last = series_end and max(own) == top
            at = "an unnamed step"
        else:
            last = series_end and index == last_file
            at = "an unnamed step"
        if tail.get("empty"):
            out.append(Damage(f"{path}: the file is empty (a snapshot not written yet?)", cut=True, last=bool(last),
                              lost="the file"))
            continue
        out.append(Damage(f"{path}:{tail['line']}: the {'last ' if last else ''}snapshot ({at}) is incomplete{stream}",
                          cut=True, last=bool(last), lost=f"{tail['lines']} lines from line {tail['line']} on"))
    return out


def _parsable(headers, texts, files, threads):
    """``headers`` without the snapshots whose rows do not parse (found one by one on
    the error path only), and their :class:`~fabric.io.damage.Damage`."""
    try:
        _bodies(_sorted_unique(headers, files, strict=False, quiet=True), texts, files, threads)
        return headers, []
    except DumpError:
        pass
    good, bad = [], []
    for h in headers:
        try:
            _bodies([h], texts, files, 1)
            good.append(h)
        except DumpError as err:
            bad.append(Damage(f"{err} (snapshot at step {h.step}, {files[h.file]}:{h.line})", cut=False, last=False))
    return good, bad


def _read_all(files: list[str], threads: int | None):
    """:func:`read_text` of every file, in order; several files at once in a thread pool
    (zlib, bz2 and lzma release the GIL: a gzip series decompresses on every core)."""
    workers = _workers(threads)
    # only files of a megabyte or more: around small ones, the scan's Python work and the
    # pool's contend for the GIL (690 files of 37 kB: 1.6x slower on two threads)
    if workers == 1 or len(files) < 2 or np.median([os.path.getsize(f) for f in files]) < _MIN_TASK_BYTES:
        yield from map(_read_checked, files)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers) as pool:
        ahead = 2 * workers  # files decompressed ahead of the scan, not all at once
        pending = [pool.submit(_read_checked, f) for f in files[:ahead]]
        for k in range(len(files)):
            if k + ahead < len(files):
                pending.append(pool.submit(_read_checked, files[k + ahead]))
            yield pending[k].result()
            pending[k] = None


_MIN_TASK_BYTES = 1 << 20  # median file size from which files are read in a thread pool


def _read_checked(path):
    """:func:`read_text` and, for corrupt compressed data, the error (else None) with what
    the intact members before it hold."""
    try:
        return (*read_text(path), None)
    except CorruptStream as err:
        return err.intact, err.compression, False, err


def _workers(threads: int | None) -> int:
    """Threads to use: ``os.cpu_count()`` for None, else at least 1."""
    return (os.cpu_count() or 1) if threads is None else max(1, int(threads))


def _sorted_unique(headers, files, strict, quiet=False):
    headers = sorted(headers, key=lambda h: h.step)  # stable: file order breaks ties
    out = [headers[0]]
    for h in headers[1:]:
        if h.step == out[-1].step:
            msg = (f"step {h.step} appears twice: {files[out[-1].file]}:{out[-1].line} and "
                   f"{files[h.file]}:{h.line}")
            if strict:
                raise DumpError(msg)
            if not quiet:
                warnings.warn(msg + "; kept the first", DumpWarning, stacklevel=5)
            continue
        out.append(h)
    return out


def _bodies(headers, texts, files, threads=None):
    """Parse the bodies, one pyarrow call per set of column names; rows in snapshot order."""
    offsets = np.concatenate([[0], np.cumsum([h.count for h in headers])])
    groups: dict[tuple, list[int]] = {}
    for k, h in enumerate(headers):
        groups.setdefault(h.columns, []).append(k)
    frames = []
    for columns, members in groups.items():
        names = unique_names(columns, _count_tokens(texts[headers[members[0]].file], headers[members[0]].body))
        local = np.concatenate([[0], np.cumsum([headers[k].count for k in members])])
        by_file: dict[int, list[int]] = {}
        for j, k in enumerate(members):
            by_file.setdefault(headers[k].file, []).append(j)
        # rows in snapshot (step) order: parse file by file into their places
        order = [j for f in by_file.values() for j in f]

        def where(row, members=members, local=local, order=order):
            placed = np.concatenate([[0], np.cumsum([headers[members[j]].count for j in order])])
            i = int(np.searchsorted(placed, row, side="right") - 1)
            h = headers[members[order[i]]]
            return f"{files[h.file]}:{h.body_line + row - placed[i]}"

        buffers = [(texts[f], [headers[members[j]].body[0] for j in js], [headers[members[j]].body[1] for j in js])
                   for f, js in by_file.items()]
        counts = [[headers[members[j]].count for j in js] for js in by_file.values()]
        values = parse_numbers(buffers, names, int(local[-1]), where, threads=threads, counts=counts)
        if order != sorted(order):  # files named out of step order
            placed = np.concatenate([np.arange(local[j], local[j + 1]) for j in order])
            inverse = np.empty_like(placed)
            inverse[placed] = np.arange(len(placed))
            values = {k: v[inverse] for k, v in values.items()}
        frame = pd.DataFrame(values, copy=False)
        frame["step"] = np.repeat(np.array([headers[k].step for k in members], dtype=np.int64),
                                  [headers[k].count for k in members])
        frames.append((members, frame))
    if len(frames) == 1:
        return frames[0][1], offsets
    # Different columns in different snapshots: union of columns, rows back in snapshot order.
    order = np.concatenate([np.concatenate([np.arange(offsets[k], offsets[k + 1]) for k in m]) for m, _ in frames])
    rows = pd.concat([f for _, f in frames], ignore_index=True)
    return rows.iloc[np.argsort(order, kind="stable")].reset_index(drop=True), offsets


def _count_tokens(data: bytes, body: tuple[int, int]) -> int:
    end = data.find(b"\n", body[0], body[1])
    return len(data[body[0]: end if end >= 0 else body[1]].split())


def _snapshot_table(headers, files) -> pd.DataFrame:
    table = {
        "step": np.array([h.step for h in headers], dtype=np.int64),
        "time": np.array([h.time for h in headers], dtype=np.float64),
        "count": np.array([h.count for h in headers], dtype=np.int64),
        "file": [files[h.file] for h in headers],
        "line": np.array([h.line for h in headers], dtype=np.int64),
    }
    has_box = all(h.box is not None for h in headers)
    if has_box:
        origin = np.stack([h.box[0] for h in headers])
        cell = np.stack([h.box[1] for h in headers])
        periodic = np.stack([h.box[2] for h in headers])
        for r, a in enumerate(AXES):
            table[f"origin_{a}"] = origin[:, r]
        for r, a in enumerate(AXES):
            for c, b in enumerate(AXES):
                table[f"cell_{a}{b}"] = cell[:, r, c]
        for r, a in enumerate(AXES):
            table[f"periodic_{a}"] = periodic[:, r]
        table["boundary"] = [h.box[3] for h in headers]
        table["triclinic"] = np.abs(cell[:, [0, 0, 1], [1, 2, 2]]).max(axis=1) > 0
    return pd.DataFrame(table)


def cells(snapshots: pd.DataFrame) -> np.ndarray:
    """The cell matrices ``H`` (n_snapshots, 3, 3) of a :attr:`Dump.snapshots` table."""
    return np.stack([[snapshots[f"cell_{a}{b}"].to_numpy() for b in AXES] for a in AXES]).transpose(2, 0, 1)
