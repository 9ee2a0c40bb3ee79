"""The snapshot headers of a LAMMPS-style text dump, found without parsing the bodies.

:func:`scan` finds every snapshot's header (``ITEM: TIMESTEP``, ``NUMBER OF ...``, ``BOX BOUNDS``,
the columns) with ``bytes.find``, a run of like headers in one numba pass, the bodies
stepped over line by line (:func:`skip_lines`), and returns :class:`Snapshot` records;
the bodies are parsed by :mod:`fabric.io.dump_parse`.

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

from dataclasses import dataclass

import numpy as np

from ..errors import DumpError
from ..kinematics.compiled import lazy as _lazy  # (numba's njit, cached versions read without the registries)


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
                    end, lines = skip_lines(array, start, head["count"])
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


@_lazy(nogil=True)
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
        end, lines = skip_lines(buf, p, count)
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


@_lazy(nogil=True)
def skip_lines(buf, start, count):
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
