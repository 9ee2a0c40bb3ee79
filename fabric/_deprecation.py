"""Renamed keyword arguments: the old spelling kept one release, with a ``DeprecationWarning``.

The package's rule (README, "Changelog"): a public name that moves keeps its old spelling for
one release, and the warning names the new one. :func:`renamed_arguments` does it for keyword
arguments, so that a renamed argument is declared once, beside the function. Its wrapper adds a
frame between a user's call and the function: warnings meant for the user's line take their
level from :func:`outside_stacklevel` rather than counting frames.
"""

from __future__ import annotations

import functools
import inspect
import warnings
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])


def renamed_arguments(**old_to_new: str) -> Callable[[F], F]:
    """Decorate a function so that each ``old=`` keyword still works as ``new=``, with a warning.

    Parameters
    ----------
    **old_to_new : str
        The old keyword names, each mapped to its new name.

    Returns
    -------
    callable
        The decorator. The decorated function has the new signature (``inspect.signature``
        follows ``__wrapped__``); passing both spellings is a ``TypeError``.
    """

    def decorate(func: F) -> F:
        @functools.wraps(func)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            for old, new in old_to_new.items():
                if old in kwargs:
                    if new in kwargs:
                        raise TypeError(f"{func.__name__}() got both {old}= (deprecated) and {new}=; pass {new}= only")
                    warnings.warn(f"{func.__module__}.{func.__qualname__}({old}=...) is deprecated: use {new}= "
                                  "(the old spelling goes in the next release)", DeprecationWarning, stacklevel=2)
                    kwargs[new] = kwargs.pop(old)
            return func(*args, **kwargs)

        return wrapper  # type: ignore[return-value]

    return decorate


def outside_stacklevel() -> int:
    """The ``stacklevel`` that points a ``warnings.warn`` in the calling function at the first
    frame outside the ``fabric`` package (the user's line), however many frames of the package
    (wrappers included) lie between."""
    frame = inspect.currentframe()
    frame = frame.f_back if frame is not None else None  # the function that will call warnings.warn
    level = 1
    while frame is not None and frame.f_globals.get("__name__", "").partition(".")[0] == "fabric":
        frame = frame.f_back
        level += 1
    return level
