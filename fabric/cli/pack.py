"""``fabric pack DIR -o FILE``: one archive file of a parts archive (:func:`fabric.io.parts.pack`)."""

from __future__ import annotations

import argparse
import sys

from ..io.parts import pack
from .flags import codec_arguments, codec_options


def register(subparsers) -> None:
    """Add ``fabric pack DIR -o FILE`` to the ``fabric`` command."""
    p = subparsers.add_parser("pack", help="pack a parts archive (a directory) into one archive file",
                              description="Write one single-file archive of a parts archive, for sharing: "
                                          "fabric.open_archive gives the same history from either.")
    p.add_argument("directory", metavar="DIR", help="the parts archive")
    p.add_argument("-o", "--out", required=True, metavar="FILE.nc", help="the archive file to write")
    codec_options(p, legacy=False)
    p.add_argument("--progress", action="store_true", help="a line on stderr per written time block")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    codec = {k: v for k, v in codec_arguments(args).items() if k != "complevel"}
    try:
        out = pack(args.directory, args.out, progress=args.progress, **codec)
    except (ValueError, FileNotFoundError, OSError) as err:
        print(f"fabric pack: error: {err}", file=sys.stderr)
        return 1
    print(f"fabric pack: {args.directory} -> {out}", file=sys.stderr)
    return 0
