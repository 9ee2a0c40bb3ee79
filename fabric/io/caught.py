"""Warnings caught where a piece of a read runs and raised again where the pieces meet.

A conversion reads its series in ranges (in worker processes or on dask workers), each in
blocks; every block warns on its own. :func:`recorded` turns what a worker caught into
picklable :class:`Caught` entries; :func:`raised_again` raises them again in the consumer,
in order, except the :class:`~fabric.errors.MergeableWarning` ones: those of the same class,
origin and key are held and raised once, merged, when the conversion ends (or stops), in
the order their first one came. The ranges come back in series order whatever the number
of workers, so what is shown does not depend on it.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from ..errors import MergeableWarning

__all__ = ["Caught", "recorded", "raised_again"]


@dataclass(frozen=True)
class Caught:
    """One warning caught in a worker: its text, class and origin, and the warning itself
    where it is a :class:`~fabric.errors.MergeableWarning` (which pickles with its numbers)."""

    message: str
    category: type[Warning]
    filename: str
    lineno: int
    warning: MergeableWarning | None = None


def recorded(caught: Iterable[warnings.WarningMessage]) -> list[Caught]:
    """``catch_warnings(record=True)``'s list as picklable entries."""
    return [Caught(str(w.message), w.category, w.filename, w.lineno,
                   w.message if isinstance(w.message, MergeableWarning) else None) for w in caught]


@contextlib.contextmanager
def raised_again() -> Iterator[Callable[[Iterable[Caught]], None]]:
    """A function raising :class:`Caught` entries again; the mergeable ones at the exit, merged.

    Leaving on an error, the held warnings are still raised, unless the warning filters
    turn them into errors (the error in flight is the one to see).
    """
    held: dict[tuple, list[Caught]] = {}

    def again(caught: Iterable[Caught]) -> None:
        for c in caught:
            if c.warning is None:
                warnings.warn_explicit(c.message, c.category, c.filename, c.lineno)
            else:
                held.setdefault((c.category, c.filename, c.lineno, c.warning.key()), []).append(c)

    def flush() -> None:
        for (category, filename, lineno, _), entries in held.items():
            warnings.warn_explicit(category.merge([c.warning for c in entries]), category, filename, lineno)
        held.clear()

    try:
        yield again
    except BaseException:
        with contextlib.suppress(Warning):
            flush()
        raise
    flush()
