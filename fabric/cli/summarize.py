"""``fabric summarize ARCHIVE -o OUT``: fractions, fabric tensor and motion magnitudes over
time (:func:`fabric.pipeline.summarize`)."""

from __future__ import annotations

import sys

from ..pipeline import summarize
from .flags import classify_options, codec_arguments, codec_options
from .outofcore import pipeline_options, run_pipeline
from .words import flag_names


def register(subparsers) -> None:
    """Add ``fabric summarize`` to the ``fabric`` command."""
    s = subparsers.add_parser(
        "summarize", help="fractions, fabric tensor and motion magnitudes over time (out of core)",
        description="Classify every contact (rolling, sliding, quiescent) and reduce over the contacts "
                    "per snapshot: fractions, the contact-normal fabric tensor, mean motion magnitudes "
                    "and optionally the rolling/sliding ratio histogram, streamed to a netCDF file.",
    )
    pipeline_options(s)
    classify_options(s, increments=True)
    codec_options(s, legacy=False)
    s.set_defaults(func=_run, flags=flag_names(s, out="-o"))


def _run(args) -> int:
    kwargs = {"rolling": args.rolling, "histograms": args.histograms, "threshold": args.threshold}
    if args.relative_to is not None:
        kwargs["relative_to"] = None if args.relative_to == "none" else args.relative_to
    if args.increments:
        kwargs["increments"] = True
    kwargs.update({k: v for k, v in codec_arguments(args).items() if k != "complevel"})
    rc = run_pipeline(summarize, args, **kwargs)
    if rc == 0 and args.increments and args.progress is not False:
        _say_increment_kind(args.out)
    return rc


def _say_increment_kind(path) -> None:
    """Which increments the summary classified (its ``increment_kind`` attribute), on stderr:
    configuration increments where the archive has orientations, integrated rates otherwise."""
    import netCDF4

    with netCDF4.Dataset(path) as nc:
        kind = getattr(nc, "increment_kind", None)
    if kind is not None:
        print(f"fabric summarize: increments: {kind}", file=sys.stderr)
