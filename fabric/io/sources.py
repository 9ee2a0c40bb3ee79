"""Resolving a user's file argument (a path, a glob pattern or a list) into files."""

from __future__ import annotations

import glob
import os
import stat
from collections.abc import Iterable
from pathlib import Path

#: What the readers take as a file argument: a path, a glob pattern, or a list of either.
Source = "str | os.PathLike | Iterable[str | os.PathLike]"


def expand(paths: str | os.PathLike | Iterable[str | os.PathLike], what: str = "files") -> list[Path]:
    """Files named by a path, a glob pattern, or a list of either; sorted by name.

    Raises FileNotFoundError naming the pattern when nothing matches.
    """
    return [Path(name) for name in expand_names(paths, what)]


class Listed(tuple):
    """Files :func:`expand_names` listed, with their ``stat`` results (``stats``: name ->
    ``os.stat_result``): a source that is not globbed or ``stat``-ed again (a conversion lists
    its series once, :func:`fabric.io.convert.convert`)."""

    def __new__(cls, names: Iterable[str], stats: dict[str, os.stat_result]):
        listed = super().__new__(cls, names)
        listed.stats = stats
        return listed


def expand_names(paths: str | os.PathLike | Iterable[str | os.PathLike], what: str = "files",
                 stats: dict[str, os.stat_result] | None = None) -> list[str]:
    """:func:`expand`'s files as strings (a series of thousands of files is listed in the
    serial part of a conversion: no ``Path`` a file), each ``stat``-ed once; ``stats``, if
    given, receives each file's ``os.stat`` result (for its size, without a second call).
    A :class:`Listed` source is returned as it is.

    Raises FileNotFoundError naming the pattern when nothing matches.
    """
    if isinstance(paths, Listed):
        if stats is not None:
            stats.update((name, paths.stats[name]) for name in paths)
        return list(paths)
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out: list[str] = []
    for item in paths:
        text = os.fspath(item)
        matches = sorted(glob.glob(text)) if glob.has_magic(text) else [text]
        if not matches:
            raise FileNotFoundError(f"no {what} match {text!r}")
        for m in matches:
            try:
                st = os.stat(m)
            except (OSError, ValueError):  # (what os.path.isfile says False for)
                st = None
            if st is None or not stat.S_ISREG(st.st_mode):
                raise FileNotFoundError(f"{what}: {m!r} is not a file")
            m = path_text(m)
            if stats is not None:
                stats[m] = st
            out.append(m)
    if not out:
        raise FileNotFoundError(f"no {what} given")
    return out


def path_text(name: str) -> str:
    """``str(Path(name))`` (the spelling :func:`expand`'s paths have: no ``.`` components,
    repeated or trailing slashes), without making a ``Path`` where it would not change."""
    if "//" in name or "/./" in name or name.startswith("./") or name.endswith(("/", "/.")) or name in ("", "."):
        return str(Path(name))
    return name


def describe(files) -> str:
    """The files of a series for a message or an attribute: all of them up to four, else the
    first and last and their count."""
    return ", ".join(files) if len(files) <= 4 else f"{files[0]} ... {files[-1]} ({len(files)} files)"
