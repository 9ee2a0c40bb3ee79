"""``fabric yade-recorder``: the lines that make a YADE script record snapshots
(:mod:`fabric.io.yade_setup`)."""

from __future__ import annotations

import argparse

from ..io import yade_recorder, yade_setup


def register(subparsers) -> None:
    """Add ``fabric yade-recorder`` to the ``fabric`` command."""
    p = subparsers.add_parser(
        "yade-recorder",
        help="print the lines that make a YADE script record snapshots for fabric",
        description=yade_setup.__doc__.split("\n\n")[0] + " Paste the printed lines into the YADE script; "
        "--path prints only the recorder's file.",
    )
    p.add_argument("--path", action="store_true", help="print only the recorder module's path")
    p.add_argument("--outdir", default="out", help="directory of the snapshots (default: out)")
    p.add_argument("--prefix", default="snap", help="snapshot file prefix (default: snap)")
    p.add_argument("--every", type=int, default=100, metavar="STEPS",
                   help="record every STEPS iterations (PyRunner iterPeriod; default: 100)")
    p.add_argument("--fields", default="full", choices=yade_recorder.FIELD_SETS,
                   help="the recorder's field set (default: full)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.path:
        print(yade_setup.recorder_path())
        return 0
    try:
        print(yade_setup.snippet(args.outdir, args.prefix, args.every, args.fields), end="")
    except ValueError as err:
        raise SystemExit(f"fabric yade-recorder: {err}")
    return 0
