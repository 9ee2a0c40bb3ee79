"""The API reference covers the public API: every name a public package exports is documented.

``docs/apipages.py`` writes the reference's pages (one per public module) at each docs build;
here they are written into a temporary folder, without Sphinx, and read back: every name in
the ``__all__`` of every public package (``fabric``, ``fabric.io``, ``fabric.analyses``,
``fabric.kinematics``, ...) must be documented by an ``auto*`` directive whose target is that
very object, or be a module with a page of its own. The docs build itself (``.ci/run``,
warnings as errors) checks that the pages render.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DIRECTIVE = re.compile(r"^\.\. auto(?:function|class|exception|data):: (\S+)$", re.M)


def _apipages():
    spec = importlib.util.spec_from_file_location("apipages", ROOT / "docs" / "apipages.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _resolve(target: str):
    """The object a dotted name documents: the longest importable module, then attributes."""
    parts = target.split(".")
    for cut in range(len(parts) - 1, 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(target)


def test_every_exported_name_is_documented(tmp_path):
    pages = _apipages().write_api_pages(tmp_path)
    modules = {p.stem for p in pages}
    assert {"fabric", "fabric.io", "fabric.analyses", "fabric.kinematics"} <= modules
    targets = [t for p in pages for t in DIRECTIVE.findall(p.read_text())]
    assert len(targets) == len(set(targets)), "an object is documented twice"
    documented = {id(_resolve(t)) for t in targets}
    missing = []
    for modname in sorted(modules):
        module = importlib.import_module(modname)
        if not hasattr(module, "__path__"):
            continue
        for name in getattr(module, "__all__", []):
            obj = getattr(module, name)
            if inspect.ismodule(obj):
                ok = obj.__name__ in modules
            else:
                ok = id(obj) in documented
            if not ok:
                missing.append(f"{modname}.{name}")
    assert not missing, f"exported but not in the API reference: {missing}"

