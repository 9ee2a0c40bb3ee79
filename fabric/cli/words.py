"""The library's words in the command's terms: keyword arguments named as flags, and
deprecated flag spellings.

The library's messages name its keyword arguments (``keywords=``, ``dt=``,
``skip_bad=True``); a command's user typed flags. :func:`in_flags` rewrites the first into
the second with the map :func:`flag_names` reads off the command's own parser, so a new
flag needs no entry anywhere.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Mapping

#: ``name=`` and its value, if any: ``True``/``False``, a quoted string or a bare word
_KEYWORD = re.compile(r"\b([a-z][a-z0-9_]*)=(True\b|False\b|'[^']*'|\"[^\"]*\"|[^\s,;:)'\"/]+)?")
#: a flag followed by the same flag in parentheses (messages that named both): one is enough
_TWICE = re.compile(r"(--[a-z][a-z-]*|-o)((?: [^\s(),]+)?) ?[(,] ?(?:or )?(?:fabric [a-z-]+ )?\1\)?")


def flag_names(parser: argparse.ArgumentParser, **extra: str) -> dict[str, str]:
    """``{dest: flag}`` of every optional argument of ``parser`` (its first long option),
    plus ``extra`` (library keywords under another name, e.g. ``out="-o"``)."""
    names = {}
    for action in parser._actions:  # argparse has no public list of a parser's actions
        longs = [o for o in action.option_strings if o.startswith("--")]
        if longs and action.dest not in names and action.help != argparse.SUPPRESS:
            names[action.dest] = longs[0]
    names.update(extra)
    return names


def in_flags(text: str, names: Mapping[str, str]) -> str:
    """``text`` with every ``keyword=value`` that ``names`` knows written as its flag."""

    def flag(m: re.Match) -> str:
        key, value = m.group(1), m.group(2)
        if key not in names:
            return m.group(0)
        if value is None or value == "True":
            return names[key]
        if value == "False":
            return f"no {names[key]}"
        return f"{names[key]} {value.strip(chr(39) + chr(34))}"

    return _TWICE.sub(r"\1\2", _KEYWORD.sub(flag, text))


class Deprecated(argparse.Action):
    """An old spelling of a flag: stores into the new one's ``dest`` and warns on stderr."""

    def __init__(self, option_strings, dest, new: str, **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: warning: {option_string} is deprecated and goes in the next release: "
              f"use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)
