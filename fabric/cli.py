"""The ``fabric`` command: ``fabric demo``, ``fabric convert``, ...

Each subcommand lives in its own module with ``register(subparsers)``, which adds its
parser and sets ``func`` to the function that runs it. :func:`main` runs it and reports
what ends it without a message of its own: Ctrl-C (exit 130) and a full disk (exit 1),
each with what the output holds, and prints the library's warnings as one line each.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import shutil
import sys
import warnings
from pathlib import Path

#: subcommand -> module holding its ``register``
COMMANDS = {
    "demo": "fabric.demo",
    "convert": "fabric.io.convert",
    "decompose": "fabric.pipeline",  # registers "decompose" and "summarize"
    "yade-recorder": "fabric.io.yade_setup",
    "export-vtk": "fabric.io.vtk",
    "pack": "fabric.io.parts",
}

#: Free bytes below which a failed write is put down to a full disk.
FULL_DISK_BYTES = 1 << 20


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="fabric",
        description="Kinematics and fabric of granular materials (Kuhn & Bagi 2005 contact motions).",
    )
    parser.add_argument("--version", action="version", version=f"granular-fabric {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in dict.fromkeys(COMMANDS.values()):
        try:
            importlib.import_module(module).register(sub)
        except ModuleNotFoundError as err:
            if err.name != module:  # a module not written yet is skipped; a broken one is not
                raise
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    name = f"fabric {args.command}"
    out = getattr(args, "out", None)
    before = _state(out)
    from .checks import FabricWarning

    with warnings.catch_warnings():  # the library's warnings are the command's output: one line each
        warnings.simplefilter("default", FabricWarning)
        warnings.showwarning = lambda message, category, *rest, **kw: print(
            f"{name}: warning: {message}", file=sys.stderr)
        try:
            return int(args.func(args) or 0)
        except KeyboardInterrupt:
            print(f"{name}: interrupted; {_kept(out, before)}", file=sys.stderr)
            return 130
        except (OSError, RuntimeError) as err:
            full = disk_full(err, out)
            if full is None:
                raise
            print(f"{name}: {full}; {_kept(out, before)}", file=sys.stderr)
            return 1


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


def _state(out) -> tuple | None:
    """What identifies the file at ``out`` (None if there is none)."""
    try:
        st = os.stat(out) if out is not None else None
    except OSError:
        return None
    return None if st is None else (st.st_ino, st.st_size, st.st_mtime_ns)


def _kept(out, before) -> str:
    """``"OUT unchanged"``, or what it holds now (the snapshots of a committed archive)."""
    if out is None:
        return "nothing was written"
    if _state(out) == before:
        return f"{out} unchanged" if before is not None else f"{out} was not written"
    try:
        import netCDF4

        with netCDF4.Dataset(out) as nc:
            n = len(nc.dimensions["time"]) if "time" in nc.dimensions else 0
    except (OSError, RuntimeError):
        return f"{out} changed and does not open"
    return f"{out} holds {n} snapshots (committed before: the last checkpoint)"


if __name__ == "__main__":
    sys.exit(main())
