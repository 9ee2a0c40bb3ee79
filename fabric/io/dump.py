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

The module's parts: :mod:`fabric.io.dump_text` (a file's text: plain or compressed),
:mod:`fabric.io.dump_scan` (the snapshot headers, and the box of each),
:mod:`fabric.io.dump_parse` (the numeric bodies). Their public names are importable from
here too, where they were.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..errors import DumpError, DumpWarning
from .damage import SKIP_HINT, Damage, natural_key, settle
from .sources import expand
from .dump_parse import parse_numbers, thread_count
from .dump_scan import Snapshot, box_from_bounds, scan
from .dump_text import COMPRESSION_MAGIC, CorruptStream, check_text, is_blank, read_text

__all__ = [
    "AXES", "Dump", "read_dump", "read_files", "unique_names", "cells",
    # defined in fabric.io.dump_text, dump_scan, dump_parse and fabric.errors, importable from here as before
    "Snapshot", "box_from_bounds", "scan", "parse_numbers", "COMPRESSION_MAGIC", "CorruptStream", "check_text",
    "is_blank", "read_text", "DumpError", "DumpWarning",
]


AXES = ("x", "y", "z")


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
    workers = thread_count(threads)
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
