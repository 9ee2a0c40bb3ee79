"""Sphinx configuration of the granular-fabric documentation site.

Build (offline, warnings as errors; `.ci/run` runs the same)::

    pip install ".[docs]"
    python -m sphinx -W --keep-going -b html docs docs/_build/html

The API pages are generated at each build (``docs/_generated/api``, not committed) from the
package itself: one page per public module (walked with :mod:`pkgutil`, so modules that move
or appear need no edit here), each documenting the objects *defined* in that module once; a
package page lists what the package exports, linked to those definitions. The notebooks are
copied from ``notebooks/`` into ``docs/_generated/notebooks`` and executed by myst-nb (they
are committed without outputs); ``FABRIC_DOCS_EXECUTE=0`` renders them without running them.
"""

from __future__ import annotations

import importlib
import inspect
import os
import pkgutil
import re
import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
GENERATED = DOCS / "_generated"
sys.path.insert(0, str(ROOT))  # document this checkout, not an installed copy

import fabric  # noqa: E402

project = "granular-fabric"
author = "granular-fabric developers"
copyright = "2026, granular-fabric developers"
release = version = fabric.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_nb",  # Markdown pages (it includes myst-parser) and notebooks
]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = ["_build", "STATUS.md", "**/.ipynb_checkpoints"]
html_theme = "furo"
html_title = f"granular-fabric {release}"
html_static_path: list[str] = []
html_show_sourcelink = False

# Nothing is fetched at build time: no intersphinx, no remote images.
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the numpydoc Parameters sections say the types and units
autosummary_generate = False  # the API pages are written below, not by autosummary
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 3
# The README sections included as pages start below their own heading, under the page's
# title: "## Section" then "### Subsection" reads as a jump from H1 to H3.
suppress_warnings = ["myst.header"]

# Notebooks: committed stripped of outputs (tests/test_notebooks.py), so they are run here,
# in a temporary working directory, as the tests run them; a failing cell fails the build.
EXECUTE = os.environ.get("FABRIC_DOCS_EXECUTE", "1") != "0"
nb_execution_mode = "force" if EXECUTE else "off"
nb_execution_timeout = 300
nb_execution_raise_on_error = True
nb_execution_in_temp = True
nb_merge_streams = True
os.environ.setdefault("FABRIC_REPO", str(ROOT))
os.environ.setdefault("MPLBACKEND", "module://matplotlib_inline.backend_inline")


# -- API pages -------------------------------------------------------------------------------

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
    """The documented dotted name of what ``package`` exports as ``name``, if any."""
    obj = getattr(package, name)
    if inspect.ismodule(obj):
        return obj.__name__ if obj.__name__ in documented else None
    for modname in sorted(documented, key=len, reverse=True):
        if modname.startswith(package.__name__ + ".") or modname == package.__name__:
            module = sys.modules[modname]
            if getattr(module, name, None) is obj and _defines(module, name):
                return f"{modname}.{name}"
    return None


def _title(text: str) -> str:
    return f"{text}\n{'=' * len(text)}\n"


def write_api_pages() -> None:
    out = GENERATED / "api"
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
            undocumented = [n for n, c in linked if c is None]
            own = _own_names(module) + [n for n in undocumented if n not in _own_names(module)]
        else:
            own = _own_names(module)
        if own:
            lines += ["Reference\n---------\n"] + [_directive(module, n) for n in own]
        (out / f"{modname}.rst").write_text("\n".join(lines))


def copy_notebooks() -> None:
    out = GENERATED / "notebooks"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        shutil.copy2(path, out / path.name)


# -- Docstrings written as plain text ---------------------------------------------------------

#: Docstrings kept as plain text, read where they are (``yade_recorder.py`` is read by YADE
#: users in the file itself): shown verbatim after their summary line.
VERBATIM_DOCSTRINGS = {"fabric.io.yade_recorder"}
_INLINE = re.compile(r"(``.+?``|`[^`]+`)")


def verbatim_docstring(app, what, name, obj, options, lines):
    if name in VERBATIM_DOCSTRINGS and len(lines) > 1:
        body = lines[1:]
        lines[1:] = ["", "::", ""] + [f"    {line}" if line else "" for line in body]


def escape_bars(app, what, name, obj, options, lines):
    """Read ``|x|`` in docstrings as the norm it means, not a reST substitution."""
    block = None  # the indentation of the line that opened a literal block
    for k, line in enumerate(lines):
        text = line.lstrip()
        indent = len(line) - len(text)
        if block is not None:
            if text and indent <= block:
                block = None
            else:
                continue
        if "|" in line and not text.startswith((">>>", "...")):
            lines[k] = "".join(part if part.startswith("`") else part.replace("|", r"\|")
                               for part in _INLINE.split(line))
        if line.rstrip().endswith("::"):
            block = indent


def setup(app):
    app.connect("autodoc-process-docstring", verbatim_docstring, priority=100)  # before numpydoc
    app.connect("autodoc-process-docstring", escape_bars, priority=900)  # after numpydoc


write_api_pages()
copy_notebooks()
