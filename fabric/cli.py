"""The ``fabric`` command: ``fabric demo``, ``fabric convert``, ...

Each subcommand lives in its own module with ``register(subparsers)``, which adds its
parser and sets ``func`` to the function that runs it.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand -> module holding its ``register``
COMMANDS = {
    "demo": "fabric.demo",
    "convert": "fabric.io.convert",
    "decompose": "fabric.pipeline",  # registers "decompose" and "summarize"
    "yade-recorder": "fabric.io.yade_setup",
    "export-vtk": "fabric.io.vtk",
}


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
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
