"""What ``fabric decompose`` and ``fabric summarize`` share: their arguments, and the run of
an out-of-core pipeline (:mod:`fabric.pipeline`) with its errors as one line."""

from __future__ import annotations

import argparse
import sys
import time

from ..decompose import ALL_MOTIONS
from ..pipeline import DEFAULT_BUDGET
from .failures import disk_full
from .flags import chunk_lengths, motion_list


def pipeline_options(p: argparse.ArgumentParser) -> None:
    """The input, output, motions, scheduler, memory and progress flags of both commands."""
    p.add_argument("archive", metavar="ARCHIVE", help="a fabric archive (fabric convert, fabric.io.to_archive)")
    p.add_argument("-o", "--out", required=True, metavar="OUT.nc", help="output file (replaced atomically when complete)")
    p.add_argument("--motions", nargs="+", metavar="MOTION",
                   help=f"motions (space- or comma-separated) out of {', '.join(ALL_MOTIONS)}")
    p.add_argument("--scheduler", default="threads", metavar="ADDRESS|threads|processes",
                   help="dask scheduler: threads (default), processes, synchronous, or a dask.distributed "
                        "scheduler address such as tcp://10.0.0.5:8786")
    p.add_argument("--memory-budget", default=DEFAULT_BUDGET, metavar="BYTES",
                   help=f"memory of one dask task, e.g. 256MiB, 2GB (default {DEFAULT_BUDGET})")
    p.add_argument("--chunks", type=chunk_lengths, metavar="time=N,contact=N", help="override the dask chunks")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress output")


def run_pipeline(func, args: argparse.Namespace, **kwargs) -> int:
    """Run ``func(archive, out, motions, ...)``; a failure is one line on stderr and exit 1."""
    start = time.perf_counter()
    try:
        path = func(args.archive, args.out, motion_list(args.motions), memory_budget=args.memory_budget,
                    chunks=args.chunks, scheduler=args.scheduler, progress=args.progress, **kwargs)
    except (OSError, ValueError, KeyError) as err:
        if isinstance(err, OSError) and disk_full(err, args.out):
            raise  # fabric.cli.main says so, with what was kept
        print(f"fabric {args.command}: error: {err}", file=sys.stderr)
        return 1
    except Exception as err:  # a lost worker, a failed task: the output is left as it was
        if isinstance(err, RuntimeError) and disk_full(err, args.out):
            raise
        print(f"fabric {args.command}: failed ({type(err).__name__}: {err}); {args.out} was not written",
              file=sys.stderr)
        return 1
    if args.progress:
        print(f"fabric {args.command}: wrote {path} in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0
