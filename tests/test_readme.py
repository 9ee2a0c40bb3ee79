"""The README's "API at a glance" names only what exists: every dotted name in its code
block resolves (``fabric.io.read_yade``, ``analyses.fractions``, ``plot.lambert``, ...), so
a function that moves or is renamed fails here until the README (or its changelog) says so."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
#: what the block's bare names stand for (its own imports)
ROOTS = {"fabric": "fabric", "analyses": "fabric.analyses", "plot": "fabric.plot",
         "matrices": "fabric.kinematics.matrices"}


def _glance_block() -> str:
    text = README.read_text()
    start = text.index("## The API at a glance")
    return re.search(r"```python\n(.*?)```", text[start:], re.S).group(1)


def _resolve(dotted: str):
    root, *rest = dotted.split(".")
    obj = importlib.import_module(ROOTS[root])
    for k, part in enumerate(rest):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            obj = importlib.import_module(".".join([ROOTS[root], *rest[: k + 1]]))
    return obj


def test_every_name_in_the_api_at_a_glance_exists():
    code = _glance_block()
    names = sorted(set(re.findall(r"\b(?:fabric|analyses|plot|matrices)(?:\.[A-Za-z_]\w*)+", code)))
    assert len(names) >= 15, names  # the block is read (not an empty match)
    missing = []
    for name in names:
        try:
            _resolve(name)
        except (AttributeError, ImportError):
            missing.append(name)
    assert not missing, f"README's API at a glance names what does not exist: {missing}"
    import fabric  # noqa: F401  (the accessor registers on import)
    import xarray as xr

    assert hasattr(xr.Dataset(), "fabric") and callable(xr.Dataset().fabric.decompose)
