"""The snapshot at a join: an archived snapshot replaced by the same snapshot read again.

A series converted in two parts (a conversion, then ``--append`` of a longer series)
must equal one conversion. Where the reader derives a snapshot from its neighbours (the
LAMMPS/LIGGGHTS cell rate from box differences, and the image velocities built on it),
the last snapshot of the first part was read without its successor: a one-sided
difference. The append reads that snapshot again, now with both neighbours, and
:func:`replace_snapshot` puts the new values in the archive (or summary) in place of the
old ones, before anything is appended.

Copy-on-write, as :func:`fabric.io.to_archive` appends: the file is copied to a temporary
beside it, the row rewritten there, and the copy renamed over the original. Nothing is
written where the values are already the same (every reader without box differences).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import xarray as xr

from .archive import ArchiveError, ArchiveLayout, open_netcdf, replace_atomically

__all__ = ["replace_snapshot"]


def replace_snapshot(path: str | os.PathLike, snapshot: xr.Dataset) -> bool:
    """Replace the archived snapshot at ``snapshot``'s time with ``snapshot``'s values.

    Parameters
    ----------
    path : path
        A fabric archive (or a summary: any file :func:`fabric.io.to_archive` wrote).
    snapshot : xarray.Dataset
        One snapshot (``time`` of length 1) of the same series, whose time is in the file.
        Contacts are matched to the file's columns by ``(p, q)``; a contact the file has no
        column for must be inactive (all fill) at that time.

    Returns
    -------
    bool
        True if the file was rewritten, False if every value was already the same.

    Raises
    ------
    ArchiveError
        The time is not in the file, a variable of the file is missing from ``snapshot``,
        or an active contact of ``snapshot`` has no column in the file.
    """
    path = Path(path)
    if snapshot.sizes.get("time") != 1:
        raise ValueError(f"replace_snapshot takes one snapshot, not {snapshot.sizes.get('time')}")
    t = float(snapshot["time"].values[0])
    with open_netcdf(path, "r", shown_as=path) as nc:
        nc.set_auto_maskandscale(False)
        row, changes = _changes(nc, snapshot, t, path)
    if not changes:
        return False
    tmp = path.parent / f".{path.name}.fabric-tmp-{os.getpid()}"
    try:
        shutil.copyfile(path, tmp)
        with open_netcdf(tmp, "a", shown_as=path) as nc:
            nc.set_auto_maskandscale(False)
            for name, values in changes.items():
                nc[name][row:row + 1] = values  # raw: int8 for bool, as the file stores it
        replace_atomically(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return True


def _changes(nc, snapshot: xr.Dataset, t: float, path: Path):
    """``(row, {name: the row's new raw values})`` of the variables that differ."""
    times = np.asarray(nc["time"][:])
    rows = np.flatnonzero(times == t)
    if len(rows) != 1:
        raise ArchiveError(f"{path}: time {t!r} s is not in the archive: nothing to replace")
    row = int(rows[0])
    layout = ArchiveLayout.from_netcdf(nc)
    columns = order = None
    if "contact" in nc.dimensions and "contact" in snapshot.dims:
        columns, order = _columns(nc, snapshot, path, t)
    changes = {}
    for name, var in layout.variables.items():
        if not var.timed or name == "time":
            continue
        if name not in snapshot.variables:
            raise ArchiveError(f"{path}: variable {name!r} is not in the snapshot read again at time {t!r} s")
        new = np.asarray(snapshot.variables[name].values)
        raw = new.astype("i1") if var.dtype == bool else new.astype(var.dtype, copy=False)
        old = np.asarray(nc[name][row:row + 1])  # the whole row: one contiguous read and write
        if var.per_contact:
            updated = old.copy()
            updated[:, columns] = raw[:, order]
        else:
            updated = raw.reshape(old.shape)
        if not np.array_equal(old.view(np.uint8), np.ascontiguousarray(updated).view(np.uint8)):  # NaN == NaN
            changes[name] = updated
    return row, changes


def _columns(nc, snapshot: xr.Dataset, path: Path, t: float):
    """The file's columns of the snapshot's contacts (sorted, for netCDF's increasing
    indices) and the snapshot's contacts in that order; inactive ones without a column dropped."""
    p, q = np.asarray(nc["p"][:]), np.asarray(nc["q"][:])
    key = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(p.tolist(), q.tolist()))}
    sp, sq = snapshot["p"].values.tolist(), snapshot["q"].values.tolist()
    found = np.array([key.get((int(a), int(b)), -1) for a, b in zip(sp, sq)], dtype=np.int64)
    active = snapshot["active"].values[0] if "active" in snapshot else np.ones(len(found), bool)
    if (active & (found < 0)).any():
        k = int(np.flatnonzero(active & (found < 0))[0])
        raise ArchiveError(f"{path}: contact ({sp[k]}, {sq[k]}) is active at time {t!r} s in the snapshot read "
                           "again but has no column in the archive: the dumps changed since it was written")
    keep = np.flatnonzero(found >= 0)
    order = keep[np.argsort(found[keep])]
    return found[order], order
