"""``fabric export-vtk ARCHIVE OUTDIR``: VTK files for ParaView (:func:`fabric.io.to_vtk`)."""

from __future__ import annotations

import sys

from ..io import open_archive, to_vtk
from ..io.vtk import ExportError


def _names(words: list[str] | None) -> list[str] | str | None:
    """Space- or comma-separated names (as ``fabric decompose --motions``); ``none``: no name."""
    if words is None:
        return None
    names = [n.strip() for w in words for n in w.split(",") if n.strip()]
    return [] if names == ["none"] else "auto" if names == ["auto"] else names


def _run(args) -> int:
    from ..io.memory import small_chunk_cache

    motions = _names(args.motions)
    # No HDF5 chunk cache: each file chunk is read once, so a cache only grows with the history
    # (4 MiB a variable: +80 MiB over 320 snapshots of the demo, benchmarks/results/export_vtk.md)
    with small_chunk_cache(0):
        ds = open_archive(args.archive)
    try:
        targets = to_vtk(
            ds, args.outdir,
            particle_variables=_names(args.particle_variables),
            contact_variables=_names(args.contact_variables),
            motions=motions or None,
            classify=None if args.classify == "none" else args.classify,
            time=None if args.time is None else slice(*args.time),
            stride=args.stride, ovito=args.ovito, overwrite=args.overwrite,
        )
    except ExportError as err:
        flag = "ARCHIVE" if err.option == "ds" else "--" + err.option.replace("_", "-")
        print(f"fabric export-vtk: {flag}: {err.message}", file=sys.stderr)
        return 2
    except FileExistsError as err:
        print(f"fabric export-vtk: {err}", file=sys.stderr)
        return 2
    finally:
        ds.close()
    print(f"wrote {targets['particles']} and {targets['contacts']}: open them in ParaView"
          + (f"; {targets['ovito_particles']} in OVITO" if "ovito_particles" in targets else ""), file=sys.stderr)
    return 0


def register(subparsers) -> None:
    """Add ``fabric export-vtk`` to the ``fabric`` command."""
    p = subparsers.add_parser(
        "export-vtk", help="write an archive as VTK files for ParaView (particles, contact lines, .pvd)",
        description="Write every snapshot of an archive as VTK XML files: particles as points, contacts "
                    "as lines from p to q's periodic image with every contact variable (motions, the "
                    "rolling/sliding class, forces), and particles.pvd, contacts.pvd time series. "
                    "Streams the archive one chunk of snapshots at a time.",
    )
    p.add_argument("archive", metavar="ARCHIVE", help="a fabric archive (fabric convert, fabric decompose)")
    p.add_argument("outdir", metavar="OUTDIR", help="folder for the .vtu and .pvd files")
    p.add_argument("--particle-variables", nargs="+", metavar="NAME",
                   help="point data to write (space- or comma-separated; default: all; none: only id)")
    p.add_argument("--contact-variables", nargs="+", metavar="NAME",
                   help="cell data to write (space- or comma-separated; default: all; none: only p, q, q_is_wall)")
    p.add_argument("--motions", nargs="+", default=["auto"], metavar="MOTION",
                   help="motions to compute where missing (space- or comma-separated; default auto: all, "
                        "if the archive has none; none: no motion)")
    p.add_argument("--classify", default="auto", choices=("auto", "rolling_3", "rolling_1", "rolling_2", "none"),
                   help="rolling measure of motion_class (default auto: rolling_3 where present)")
    p.add_argument("--time", nargs=2, type=float, metavar=("START", "STOP"),
                   help="only snapshots with START <= time <= STOP [s]")
    p.add_argument("--stride", type=int, default=1, metavar="N", help="every N-th snapshot (default 1)")
    p.add_argument("--ovito", action="store_true",
                   help="also write the particles as .vtp with ovito_particles.pvd, which OVITO reads")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier export in OUTDIR")
    p.set_defaults(func=_run)
