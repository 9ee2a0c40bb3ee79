"""``fabric convert {lammps,liggghts,yade}``: a dump series into one archive (:func:`fabric.io.convert.convert`)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ..io.block_size import CONTACT_SNAPSHOTS, MOST, YADE_BLOCK
from ..io.convert import DEFAULT_CHECKPOINT, archived_snapshots, convert
from ..io.lammps_rigid import LIGGGHTS_BODY_COLUMNS, RIGID_COLUMNS
from .failures import disk_full
from .flags import classify_options, codec_arguments, codec_options, names, progress_option, rates, show_progress
from .words import Deprecated, flag_names, in_flags


def register(subparsers) -> None:
    """Add ``fabric convert {lammps,liggghts,yade}`` to the ``fabric`` command."""
    parser = subparsers.add_parser(
        "convert", help="convert a dump series into one netCDF archive (streaming, bounded memory)",
        description="Convert a series of LAMMPS/LIGGGHTS dumps or YADE recorder snapshots into one "
                    "chunked, compressed netCDF archive, block by block. Interrupted? Run the same "
                    "command with --append: snapshots already archived are skipped.",
    )
    engines = parser.add_subparsers(dest="engine", metavar="ENGINE", required=True)
    for name, what in (("lammps", "LAMMPS dump custom + dump local (compute pair/local)"),
                       ("liggghts", "LIGGGHTS dump custom + dump local (compute pair/gran/local)")):
        p = engines.add_parser(name, help=what, description=f"Convert a {what} series.")
        p.add_argument("--atoms", nargs="+", required=True, metavar="PATTERN",
                       help="particle dump files: paths or quoted glob patterns (plain, .gz, .bz2, .xz)")
        p.add_argument("--contacts", nargs="+", required=True, metavar="PATTERN", help="dump local files")
        _output_options(p)
        p.add_argument("--dt", type=float, help="timestep [s]: time = time_origin + step * dt (needed unless "
                                                "the dumps have ITEM: TIME)")
        p.add_argument("--time-origin", type=float, default=0.0, help="time at step 0 [s] (default 0)")
        p.add_argument("--erate", type=rates, metavar="x=RATE,y=RATE,...",
                       help="fix deform erate rates [s-1] (box rate; default: from the box history)")
        p.add_argument("--erate-start", type=int, metavar="STEP", help="step at which that fix deform started")
        p.add_argument("--engine-version", dest="version", help="engine version for the attributes")
        p.add_argument("--input", dest="input_script", metavar="SCRIPT",
                       help="the run's input script: the dump local's columns from its compute commands (as from "
                            "--log; default for --keywords)")
        body_compute = "compute rigid/local (fix rigid/small)" if name == "lammps" else \
            "compute multisphere property ... (fix multisphere)"
        p.add_argument("--bodies", nargs="+", metavar="PATTERN",
                       help=f"dump local files of {body_compute}, same steps; the atoms dump needs the column mol: "
                            "members of one body are read as one rigid body" + (
                                "; 'members': each mol's body rebuilt from its atoms (fix rigid; dump mass too)"
                                if name == "lammps" else ""))
        p.add_argument("--body-keywords", type=names, metavar="KEY,KEY,...",
                       help="what every column of --bodies is (default: " + ",".join(
                           RIGID_COLUMNS if name == "lammps" else LIGGGHTS_BODY_COLUMNS) + ")")
        if name == "lammps":
            p.add_argument("--log", help="log.lammps (plain or gzip): the engine version, the dump local's columns "
                                         "and the box rate from its fix deform history, preferred to --erate and "
                                         "the box history")
            p.add_argument("--keywords", type=names, metavar="KEY,KEY,...",
                           help="keyword of every dump local column, as in the compute property/local and pair/local "
                                "commands (default: from --log/--input, else patom1,patom2,dist,force,fx,fy,fz,p1..p12)")
            p.add_argument("--columns", dest="keywords", type=names, action=Deprecated, new="--keywords",
                           help=argparse.SUPPRESS)  # its name until 0.1: kept one release
            p.add_argument("--planar", action="store_true", help="a 2D run (dimension 2)")
        else:
            p.add_argument("--log", help="the LIGGGHTS log (log.liggghts, plain or gzip): the engine version and the "
                                         "dump local's columns")
            p.add_argument("--keywords", type=names, metavar="KEY,KEY,...",
                           help="compute pair/gran/local keywords (default: from --log/--input, else "
                                "pos,vel,id,force,torque,delta,contactPoint)")
            p.add_argument("--wall-contacts", nargs="+", metavar="PATTERN",
                           help="dump local files of compute wall/gran/local (particle-mesh contacts, same steps)")
            p.add_argument("--density", type=float, metavar="KG_M3",
                           help="particle density, for the masses where the atoms dump has no 'mass' column: with "
                                "--dt they take the half kick off the ghosts' velocities (exact box rate)")
            p.add_argument("--wall-keywords", type=names, metavar="KEY,KEY,...",
                           help="compute wall/gran/local keywords (default: from --log/--input, else those of --keywords)")
            p.add_argument("--walls", choices=("keep", "drop"), default="keep",
                           help="keep the wall contacts (q = -1 - mesh index, q_is_wall) or drop them (default keep)")
        p.set_defaults(func=_run, flags=flag_names(p, out="-o"))
    p = engines.add_parser("yade", help="YADE snapshots of fabric/io/yade_recorder.py (.npz)",
                           description="Convert a series of YADE recorder snapshots (.npz).")
    p.add_argument("--snapshots", "--atoms", dest="snapshots", nargs="+", required=True, metavar="PATTERN",
                   help="recorder snapshot files: paths or quoted glob patterns")
    _output_options(p)
    p.add_argument("--walls", choices=("keep", "drop"), default="keep",
                   help="keep the contacts with facets, walls and boxes (q = -1 - body id, q_is_wall) or drop "
                        "them (default keep)")
    p.set_defaults(func=_run, flags=flag_names(p, out="-o", atoms="--snapshots"))


def _output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--out", metavar="OUT.nc", help="the archive (its directory must exist)")
    p.add_argument("--summary", metavar="SUMMARY.nc",
                   help="also write the summary (fractions, fabric tensor, mean motions: what fabric summarize OUT.nc "
                        "gives) while parsing, in the same pass")
    p.add_argument("--no-archive", dest="archive", action="store_false",
                   help="write the --summary alone, no archive (then no -o)")
    p.add_argument("--parts", action="store_true",
                   help="write OUT as a parts archive (a directory; each worker compresses and writes its own parts: "
                        "fabric pack OUT -o FILE.nc makes one file); an existing parts archive is always written so")
    p.add_argument("--workers", type=int, metavar="N",
                   help="processes parsing and summarising ranges of the series while one writes (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the ranges on a dask.distributed cluster, e.g. tcp://10.0.0.5:8786 (instead of --workers)")
    s = p.add_argument_group("summary options (with --summary, as for fabric summarize)")
    s.add_argument("--motions", nargs="+", metavar="MOTION",
                   help="motions whose mean magnitude is reported (space- or comma-separated; default sliding and the "
                        "rolling measure)")
    classify_options(s)
    s.add_argument("--no-fabric", dest="fabric", action="store_false", help="no contact-normal fabric tensor")
    p.add_argument("--append", action="store_true",
                   help="append to OUT.nc, skipping snapshots already in it (resume an interrupted conversion)")
    p.add_argument("--block", type=int, default=None,
                   help=f"snapshots per block: the memory bound (default: about {CONTACT_SNAPSHOTS} contact-snapshots "
                        f"a block from the first snapshot's counts, at most {MOST} snapshots; {YADE_BLOCK} for YADE)")
    p.add_argument("--checkpoint", type=int, default=DEFAULT_CHECKPOINT, metavar="N",
                   help=f"commit the archive (with --parts: the summary; each range is a part) every N snapshots, 0: only "
                        f"at the end (default {DEFAULT_CHECKPOINT})")
    codec_options(p)
    p.add_argument("--arms", choices=("spheres", "contact_point"), default="spheres", help="see fabric.contacts.gather")
    p.add_argument("--strict", action="store_true", help="errors instead of warnings on incomplete or missing snapshots")
    p.add_argument("--skip-bad", action="store_true",
                   help="warnings instead of errors on damaged snapshots before the end of the series (skipped)")
    progress_option(p, "progress on stderr; --no-progress: neither progress nor the closing summary")


def _run(args: argparse.Namespace) -> int:
    options = {"arms": args.arms, "strict": args.strict, "skip_bad": args.skip_bad}
    one = lambda patterns: patterns[0] if len(patterns) == 1 else patterns  # one pattern: a str, as the API is called
    if args.engine == "yade":
        sources = {"atoms": one(args.snapshots)}
        options["walls"] = args.walls
    else:
        sources = {"atoms": one(args.atoms), "contacts": one(args.contacts)}
        options.update(dt=args.dt, time_origin=args.time_origin, erate=args.erate, erate_start=args.erate_start,
                       version=args.version, log=args.log, input_script=args.input_script)
        if args.keywords is not None:
            options["keywords"] = args.keywords
        if getattr(args, "planar", False):
            options["planar"] = True
        if args.bodies is not None:
            options["bodies"] = one(args.bodies)
        if args.body_keywords is not None:
            options["body_keywords"] = args.body_keywords
        if args.engine == "liggghts":
            options["walls"] = args.walls
            if args.density is not None:
                options["density"] = args.density
            if args.wall_contacts is not None:
                options["wall_contacts"] = one(args.wall_contacts)
            if args.wall_keywords is not None:
                options["wall_keywords"] = args.wall_keywords
    if args.archive and args.out is None:
        print(f"fabric convert {args.engine}: error: -o OUT.nc is required (or --summary SUMMARY.nc --no-archive)",
              file=sys.stderr)
        return 2
    if not args.archive and (args.summary is None or args.out is not None):
        print(f"fabric convert {args.engine}: error: --no-archive writes the --summary alone: give --summary and "
              "no -o", file=sys.stderr)
        return 2
    out = args.out if args.archive else None
    try:
        convert(args.engine, out=out, block=args.block, progress=show_progress(args), report=args.progress is not False,
                mode="a" if args.append else "w", checkpoint=args.checkpoint, **codec_arguments(args),
                summary=args.summary, summary_options=_summary_arguments(args) if args.summary else None,
                workers=args.workers, scheduler=args.scheduler, parts=args.parts, **sources, **options)
    except KeyboardInterrupt:
        for path in (p for p in (out, args.summary) if p is not None):
            kept = archived_snapshots(path)
            n = 0 if kept is None else len(kept["time"])
            print(f"fabric convert: interrupted; {path} holds {n} snapshots (the last checkpoint)", file=sys.stderr)
        print("fabric convert: run the same command with --append to resume", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, OSError) as err:  # DumpError, ArchiveError, FrameError are ValueErrors
        if isinstance(err, OSError) and disk_full(err, args.out):
            raise  # fabric.cli.main says so, with what the archive holds
        print(f"fabric convert {args.engine}: error: {in_flags(str(err), args.flags)}", file=sys.stderr)
        return 1
    return 0


def _summary_arguments(args: argparse.Namespace) -> dict[str, Any]:
    """``summary_options`` of :func:`convert` from the command's summary flags (as fabric summarize's)."""
    options = {"rolling": args.rolling, "fabric": args.fabric, "histograms": args.histograms,
               "threshold": args.threshold}
    if args.motions:
        options["motions"] = [m.strip() for v in args.motions for m in v.split(",") if m.strip()]
    if args.relative_to is not None:
        options["relative_to"] = None if args.relative_to == "none" else args.relative_to
    return options
