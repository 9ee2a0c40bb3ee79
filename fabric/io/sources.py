"""Resolving a user's file argument (a path, a glob pattern or a list) into files."""

from __future__ import annotations

import glob
import os
from collections.abc import Iterable
from pathlib import Path

#: What the readers take as a file argument: a path, a glob pattern, or a list of either.
Source = "str | os.PathLike | Iterable[str | os.PathLike]"


def expand(paths: str | os.PathLike | Iterable[str | os.PathLike], what: str = "files") -> list[Path]:
    """Files named by a path, a glob pattern, or a list of either; sorted by name.

    Raises FileNotFoundError naming the pattern when nothing matches.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out: list[Path] = []
    for item in paths:
        text = os.fspath(item)
        matches = sorted(glob.glob(text)) if glob.has_magic(text) else [text]
        if not matches:
            raise FileNotFoundError(f"no {what} match {text!r}")
        for m in matches:
            if not os.path.isfile(m):
                raise FileNotFoundError(f"{what}: {m!r} is not a file")
            out.append(Path(m))
    if not out:
        raise FileNotFoundError(f"no {what} given")
    return out


def describe(files) -> str:
    """The files of a series for a message or an attribute: all of them up to four, else the
    first and last and their count."""
    return ", ".join(files) if len(files) <= 4 else f"{files[0]} ... {files[-1]} ({len(files)} files)"
