"""The ``fabric`` command: ``fabric demo``, ``fabric convert``, ...

Each subcommand lives in its own module of this package with ``register(subparsers)``,
which adds its parser and sets ``func`` to the function that runs it (calling the
library's public functions). :func:`main` runs it and reports
what ends it without a message of its own: Ctrl-C (exit 130) and a full disk (exit 1),
each with what the output holds, and prints the library's warnings as one line each.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from .failures import disk_full, file_state, kept
from .words import in_flags

#: subcommand -> module holding its ``register``
COMMANDS = {
    "demo": "fabric.cli.demo",
    "convert": "fabric.cli.convert",
    "decompose": "fabric.cli.decompose",
    "summarize": "fabric.cli.summarize",
    "yade-recorder": "fabric.cli.yade_recorder",
    "export-vtk": "fabric.cli.export_vtk",
    "pack": "fabric.cli.pack",
}


def _command_in(argv: list[str] | None) -> str | None:
    """The command ``argv`` names (its first word not an option), or None."""
    word = next((a for a in argv or () if not a.startswith("-")), None)
    return word if word in COMMANDS else None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``fabric`` parser. Where ``argv`` names a command, only that command is
    registered: its module alone is imported (``fabric summarize`` does not import the
    dump readers of ``fabric convert``); otherwise every command."""
    from .. import __version__

    parser = argparse.ArgumentParser(
        prog="fabric",
        description="Kinematics and fabric of granular materials (Kuhn & Bagi 2005 contact motions).",
    )
    parser.add_argument("--version", action="version", version=f"granular-fabric {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = _command_in(argv)
    for module in dict.fromkeys(COMMANDS.values()) if chosen is None else [COMMANDS[chosen]]:
        try:
            importlib.import_module(module).register(sub)
        except ModuleNotFoundError as err:
            if err.name != module:  # a module not written yet is skipped; a broken one is not
                raise
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):  # a short usage on stderr, as for any other usage error
        parser.print_usage(sys.stderr)
        print(f"fabric: a COMMAND is required: {', '.join(COMMANDS)}; fabric --help says what each does, "
              "fabric COMMAND --help how to call it", file=sys.stderr)
        return 2
    name = f"fabric {args.command}"
    out = getattr(args, "out", None)
    before = file_state(out)
    from ..checks import FabricWarning

    with warnings.catch_warnings():  # the library's warnings are the command's output: one line each
        warnings.simplefilter("default", FabricWarning)
        flags = getattr(args, "flags", {})
        warnings.showwarning = lambda message, category, *rest, **kw: print(
            f"{name}: warning: {in_flags(str(message), flags)}", file=sys.stderr)
        try:
            return int(args.func(args) or 0)
        except KeyboardInterrupt:
            print(f"{name}: interrupted; {kept(out, before)}", file=sys.stderr)
            return 130
        except (OSError, RuntimeError) as err:
            full = disk_full(err, out)
            if full is None:
                raise
            print(f"{name}: {full}; {kept(out, before)}", file=sys.stderr)
            return 1
