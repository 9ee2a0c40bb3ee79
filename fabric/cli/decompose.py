"""``fabric decompose ARCHIVE -o OUT``: every contact's motions into a new archive
(:func:`fabric.pipeline.decompose_archive`)."""

from __future__ import annotations

from ..pipeline import decompose_archive
from .flags import codec_arguments, codec_options
from .outofcore import pipeline_options, run_pipeline


def register(subparsers) -> None:
    """Add ``fabric decompose`` to the ``fabric`` command."""
    p = subparsers.add_parser(
        "decompose", help="decompose an archive's contact motions into a new archive (out of core)",
        description="Decompose every contact of an archived history (Kuhn & Bagi 2005) into a new "
                    "archive, chunk by chunk in bounded memory, locally or on a dask.distributed cluster.",
    )
    pipeline_options(p)
    codec_options(p)
    p.add_argument("--normalize", action="store_true", help="renormalize the contact normals")
    p.set_defaults(func=_run)


def _run(args) -> int:
    return run_pipeline(decompose_archive, args, **codec_arguments(args),
                        **({"normalize": True} if args.normalize else {}))
