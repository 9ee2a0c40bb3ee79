"""What ends a command without a message of its own: a full disk, and what the output holds then."""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

#: Free bytes below which a failed write is put down to a full disk.
FULL_DISK_BYTES = 1 << 20


def disk_full(err: BaseException, out) -> str | None:
    """What to say if ``err`` (a failed write of ``out``) comes from a full disk, else None.

    ENOSPC or EDQUOT anywhere in the exception's chain; or, as HDF5 hides the errno
    (netCDF4 raises ``RuntimeError: NetCDF: HDF error``, or ``[Errno 13] Permission
    denied`` creating a file on a disk with no block left), such an error where the
    output's file system has less than :data:`FULL_DISK_BYTES` free.
    """
    chain, e = [], err
    while e is not None and len(chain) < 8:
        chain.append(e)
        e = e.__cause__ or e.__context__
    where = Path(out).resolve().parent if out is not None else Path.cwd()
    try:
        free = shutil.disk_usage(where).free
    except OSError:
        free = None
    room = f"{free} bytes free in {where}" if free is not None else f"{where}"
    if any(getattr(e, "errno", None) in (errno.ENOSPC, errno.EDQUOT) for e in chain):
        return f"no space left on the device writing {out} ({room})"
    hdf = any(isinstance(e, RuntimeError) and "HDF error" in str(e) for e in chain)
    denied = any(getattr(e, "errno", None) in (errno.EACCES, errno.EIO) for e in chain)
    if (hdf or denied) and free is not None and free < FULL_DISK_BYTES:
        return f"no space left on the device writing {out} ({room}; the library said: {err})"
    return None


def file_state(out) -> tuple | None:
    """What identifies the file at ``out`` (None if there is none)."""
    try:
        st = os.stat(out) if out is not None else None
    except OSError:
        return None
    return None if st is None else (st.st_ino, st.st_size, st.st_mtime_ns)


def kept(out, before) -> str:
    """``"OUT unchanged"``, or what it holds now (the snapshots of a committed archive)."""
    if out is None:
        return "nothing was written"
    if file_state(out) == before:
        return f"{out} unchanged" if before is not None else f"{out} was not written"
    try:
        import netCDF4

        with netCDF4.Dataset(out) as nc:
            n = len(nc.dimensions["time"]) if "time" in nc.dimensions else 0
    except (OSError, RuntimeError):
        return f"{out} changed and does not open"
    return f"{out} holds {n} snapshots (committed before: the last checkpoint)"
