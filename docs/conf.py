"""Sphinx configuration of the granular-fabric documentation site.

Build (offline, warnings as errors; `.ci/run` runs the same)::

    pip install ".[docs]"
    python -m sphinx -W --keep-going -b html docs docs/_build/html

The API pages are generated at each build into ``docs/_generated/api`` (not committed) by
``docs/apipages.py``. The notebooks are
copied from ``notebooks/`` into ``docs/_generated/notebooks`` (see "Notebooks" below for where
their outputs come from).
"""

from __future__ import annotations

import inspect
import json
import os
import re
import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
GENERATED = DOCS / "_generated"
sys.path[:0] = [str(ROOT), str(DOCS)]  # document this checkout, not an installed copy

import apipages  # noqa: E402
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

# Notebooks: committed without outputs (tests/test_notebooks.py checks it), rendered with them.
# FABRIC_NOTEBOOK_OUTPUTS=DIR: the notebooks tests/test_notebooks.py executed into DIR (.ci/run:
# the test run of the same checkout) are rendered as they are, not run again; each must be there,
# with the committed notebook's cells. Otherwise myst-nb runs them here, in a temporary working
# directory, with this interpreter (FABRIC_DOCS_EXECUTE=0: rendered without outputs).
EXECUTED = os.environ.get("FABRIC_NOTEBOOK_OUTPUTS")
EXECUTE = not EXECUTED and os.environ.get("FABRIC_DOCS_EXECUTE", "1") != "0"
KERNEL = "granular-fabric-docs"
nb_execution_mode = "force" if EXECUTE else "off"
nb_execution_timeout = 300
nb_execution_raise_on_error = True
nb_execution_in_temp = True
nb_kernel_rgx_aliases = {".*": KERNEL}
nb_merge_streams = True
os.environ.setdefault("FABRIC_REPO", str(ROOT))
os.environ.setdefault("MPLBACKEND", "module://matplotlib_inline.backend_inline")


# -- Notebooks and API pages, written at each build -------------------------------------------

def _cells(path: Path) -> list[tuple[str, str]]:
    cells = json.loads(path.read_text())["cells"]
    return [(c["cell_type"], "".join(c["source"])) for c in cells]


def copy_notebooks() -> None:
    """The notebooks into the source tree: the executed copies where given, else as committed."""
    out = GENERATED / "notebooks"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        source = path
        if EXECUTED:
            source = Path(EXECUTED) / path.name
            if not source.is_file():
                raise RuntimeError(f"FABRIC_NOTEBOOK_OUTPUTS={EXECUTED}: no executed {path.name} there "
                                   "(tests/test_notebooks.py writes it when that variable is set)")
            if _cells(source) != _cells(path):
                raise RuntimeError(f"{source}: its cells differ from notebooks/{path.name}: executed "
                                   "from another version of the notebook")
        shutil.copy2(source, out / path.name)


def write_kernelspec() -> None:
    """A kernel of this very interpreter, so that no ``python3`` of another environment runs them."""
    spec = GENERATED / "jupyter" / "kernels" / KERNEL
    spec.mkdir(parents=True, exist_ok=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "granular-fabric docs", "language": "python"}))
    os.environ["JUPYTER_PATH"] = os.pathsep.join(
        [str(GENERATED / "jupyter"), *filter(None, [os.environ.get("JUPYTER_PATH")])])


# -- Docstrings written as plain text ---------------------------------------------------------

#: Docstrings kept as plain text, read where they are (``yade_recorder.py`` is read by YADE
#: users in the file itself): shown verbatim after their summary line.
VERBATIM_DOCSTRINGS = {"fabric.io.yade_recorder"}
_INLINE = re.compile(r"(``.+?``|`[^`]+`)")
_STAR = re.compile(r"(?<![\w*\\])\*(?=[A-Za-z_])")  # a star opening a word: (..., *core), *args


def verbatim_docstring(app, what, name, obj, options, lines):
    if name in VERBATIM_DOCSTRINGS and len(lines) > 1:
        body = lines[1:]
        lines[1:] = ["", "::", ""] + [f"    {line}" if line else "" for line in body]


def _plain(text: str) -> str:
    """``|x|`` as the norm it means, not a substitution; a star with no closing one, as a star."""
    text = text.replace("|", r"\|")
    for match in reversed(list(_STAR.finditer(text))):
        if "*" not in text[match.end():]:
            text = text[:match.start()] + "\\" + text[match.start():]
    return text


def escape_plain_text(app, what, name, obj, options, lines):
    """Docstrings use ``|v|`` for norms and ``(..., *core)`` for shapes: keep them as written."""
    block = None  # the indentation of the line that opened a literal block
    for k, line in enumerate(lines):
        text = line.lstrip()
        indent = len(line) - len(text)
        if block is not None:
            if text and indent <= block:
                block = None
            else:
                continue
        if ("|" in line or "*" in line) and not text.startswith((">>>", "...")):
            lines[k] = "".join(part if part.startswith("`") else _plain(part) for part in _INLINE.split(line))
        if line.rstrip().endswith("::") or (text.startswith(".. ") and "::" in text):
            block = indent  # a literal block or a directive's content follows


def no_type_docstring(app, what, name, obj, options, lines):
    """A constant without a ``#:`` comment: autodoc offers its type's docstring (str, dict)."""
    if what in ("data", "attribute") and lines:
        inherited = inspect.getdoc(type(obj)) or ""
        if " ".join("\n".join(lines).split()) == " ".join(inherited.split()):
            lines.clear()


def setup(app):
    app.connect("autodoc-process-docstring", no_type_docstring, priority=50)  # before numpydoc
    app.connect("autodoc-process-docstring", verbatim_docstring, priority=100)  # before numpydoc
    app.connect("autodoc-process-docstring", escape_plain_text, priority=900)  # after numpydoc


apipages.write_api_pages(GENERATED / "api")
copy_notebooks()
write_kernelspec()
