"""``fabric demo``: the whole pipeline on the embedded sample (:func:`fabric.demo.run`)."""

from __future__ import annotations


def register(subparsers) -> None:
    """Add ``fabric demo`` to the ``fabric`` command."""
    parser = subparsers.add_parser("demo", help="run the whole pipeline on the embedded sample")
    parser.add_argument("--out", default="fabric-demo", help="output folder (default: ./fabric-demo)")
    parser.set_defaults(func=_run)


def _run(args) -> int:
    from ..demo import run

    run(args.out)
    return 0
