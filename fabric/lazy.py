"""Lazy public names of a package (PEP 562): a submodule is imported when one of its
names is first used, so that ``import fabric`` does not import dask.array, netCDF4,
numba or scipy before anything needs them.

A lazy name must not be its submodule's own name (``fabric.decompose`` is both a
function and a module): importing that submodule from anywhere binds the module to the
package attribute, which the lazy hook then never sees. Such names stay eager.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from collections.abc import Iterable, Mapping


def submodules_of(path: Iterable[str]) -> list[str]:
    """The public submodules (modules and packages) in a package's ``__path__``."""
    return [m.name for m in pkgutil.iter_modules(path) if not m.name.startswith("_")]


def attach(package: str, attributes: Mapping[str, str], submodules: Iterable[str] = ()):
    """``__getattr__`` and ``__dir__`` for the module ``package``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    attributes : mapping of str to str
        Each lazy name, to the submodule (relative to ``package``, dotted) defining it.
    submodules : iterable of str
        Submodules imported on first use of their name (:func:`submodules_of`: all of them,
        so that ``fabric.io.archive`` is there after ``import fabric``, as when every
        submodule was imported with it).

    Returns
    -------
    __getattr__, __dir__ : callables
        To assign at the package's top level.
    """
    submodules = frozenset(submodules)
    clashes = sorted(name for name, module in attributes.items() if module.rpartition(".")[2] == name)
    if clashes:
        raise ValueError(f"{package}: {clashes} are names of their own submodules: import them eagerly")

    def __getattr__(name: str):
        if name in submodules:
            value = importlib.import_module(f"{package}.{name}")
        elif name in attributes:
            value = getattr(importlib.import_module(f"{package}.{attributes[name]}"), name)
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        setattr(sys.modules[package], name, value)  # found directly from now on
        return value

    def __dir__():
        return sorted(set(vars(sys.modules[package])) | submodules | set(attributes))

    return __getattr__, __dir__
