"""The API reference's pages, written from the package itself at each documentation build.

One page per public module (every module whose dotted name has no part starting with ``_``,
walked with :mod:`pkgutil`: modules that move or appear need no edit here). Each page holds
the module's docstring and the objects *defined* in that module (in ``__all__`` order where
it has one), each documented once; a package's page lists what the package exports, linked
to where it is defined (an export defined in a private module is documented on the
package's page itself), and its modules. Plain :mod:`inspect`, no Sphinx: the test
``tests/test_docs_api.py`` runs it without the docs tools.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
import shutil
import sys
from pathlib import Path

import fabric


def _public_modules() -> list[str]:
    """Every importable module of the package whose dotted name has no private part."""
    names = ["fabric"]
    for info in pkgutil.walk_packages(fabric.__path__, "fabric."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


def _defines(module, name: str) -> bool:
    """Whether ``module`` itself defines ``name`` (not imports it)."""
    obj = getattr(module, name)
    if inspect.ismodule(obj):
        return False
    if inspect.isclass(obj) or inspect.isroutine(obj):
        return getattr(obj, "__module__", None) == module.__name__
    source = inspect.getsource(module)
    return re.search(rf"^{re.escape(name)}\s*(:[^=\n]*)?=", source, re.M) is not None


def _own_names(module) -> list[str]:
    """The public objects defined in ``module``, in ``__all__`` order when it has one."""
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n in vars(module) if not n.startswith("_")]
    return [n for n in names if hasattr(module, n) and _defines(module, n)]


def _directive(module, name: str) -> str:
    obj = getattr(module, name)
    full = f"{module.__name__}.{name}"
    if inspect.isclass(obj):
        kind = "autoexception" if issubclass(obj, BaseException) else "autoclass"
        return f".. {kind}:: {full}\n   :members:\n   :show-inheritance:\n"
    if inspect.isroutine(obj):
        return f".. autofunction:: {full}\n"
    return f".. autodata:: {full}\n   :no-value:\n"


def _canonical(package, name: str, documented: set[str]) -> str | None:
    """The dotted name under which a module's page documents what ``package`` exports as ``name``."""
    obj = getattr(package, name)
    if inspect.ismodule(obj):
        return obj.__name__ if obj.__name__ in documented else None
    for modname in sorted(documented):
        module = sys.modules[modname]
        if getattr(module, name, None) is obj and name in _own_names(module):
            return f"{modname}.{name}"
    return None


def _title(text: str) -> str:
    return f"{text}\n{'=' * len(text)}\n"


def write_api_pages(out: Path) -> list[Path]:
    """Write one page per public module into ``out`` (emptied first); return the pages."""
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    modules = _public_modules()
    for modname in modules:
        importlib.import_module(modname)
    documented = set(modules)
    for modname in modules:
        module = importlib.import_module(modname)
        lines = [_title(f"``{modname}``"), f".. automodule:: {modname}\n   :no-members:\n"]
        children = [m for m in modules if m.rpartition(".")[0] == modname]
        if hasattr(module, "__path__"):  # a package: what it exports, linked to where it is defined
            exported = getattr(module, "__all__", [])
            linked = [(n, _canonical(module, n, documented)) for n in exported]
            objects = [c for n, c in linked if c and c not in children and c not in documented]
            if objects:
                lines += ["Exported names\n--------------\n", ".. currentmodule:: None\n",
                          ".. autosummary::\n   :nosignatures:\n\n"
                          + "".join(f"   ~{c}\n" for c in objects)]
            if children:
                lines += ["Modules\n-------\n", ".. toctree::\n   :maxdepth: 1\n\n"
                          + "".join(f"   {c}\n" for c in children)]
            undocumented = [n for n, c in linked if c is None and not inspect.ismodule(getattr(module, n))]
            own = _own_names(module) + [n for n in undocumented if n not in _own_names(module)]
        else:
            own = _own_names(module)
        if own:
            lines += ["Reference\n---------\n"] + [_directive(module, n) for n in own]
        (out / f"{modname}.rst").write_text("\n".join(lines))
    return sorted(out.glob("*.rst"))
