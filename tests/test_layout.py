"""The package's layout: no module uses another module's private name.

A name with a leading underscore is its module's own (PEP 8): another module that imports
it, or reads it as an attribute (``module._name``, ``obj._field``), depends on an
implementation that may change without notice. What two modules share is public in the
module that owns the concept. A private *module* (``fabric/analyses/_summary.py``) is its
package's own: modules of that package may import it, others may not. Benchmarks and the
package never import the tests. Found by reading the source (``ast``), so it stays true as
modules are added.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("fabric", "benchmarks")
#: Another library's private attributes with no public equivalent, each said where it is read.
FOREIGN = {
    "parser._actions",  # argparse: no public list of a parser's actions (fabric/cli/words.py)
    "dispatcher._compile_for_args",  # numba: no public hook where a dispatcher meets new argument types
}                                    # (fabric/kinematics/compiled.py, ``lazy``)


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _module_of(path: Path, root: Path) -> list[str]:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def _is_module(parts: list[str], root: Path) -> bool:
    base = root.joinpath(*parts)
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def _imported(node: ast.ImportFrom, path: Path, root: Path) -> list[str]:
    """The absolute module path of a ``from ... import`` (relative imports resolved)."""
    if not node.level:
        return (node.module or "").split(".")
    package = _module_of(path, root) if path.name == "__init__.py" else _module_of(path, root)[:-1]
    base = package[: len(package) - (node.level - 1)]
    return base + (node.module.split(".") if node.module else [])


def _outside(importer: list[str], module: list[str]) -> str | None:
    """The first private component of ``module`` whose package ``importer`` is not in."""
    for k, part in enumerate(module):
        if _private(part) and importer[:k] != module[:k]:
            return part
    return None


def private_uses(path: Path, root: Path = ROOT) -> list[str]:
    """Every use in ``path`` (a file under ``root``) of another module's private name, as
    ``file:line: what``."""
    tree = ast.parse(path.read_text(), str(path))
    me = _module_of(path, root)
    found = []

    def report(node, what):
        found.append(f"{path.relative_to(root)}:{node.lineno}: {what}")

    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            module = _imported(node, path, root)
            if module and module[0] == "tests" and me[0] != "tests":
                report(node, f"imports the tests ({'.'.join(module)})")
            part = _outside(me, module)
            if part:
                report(node, f"imports from the private module {'.'.join(module)}")
            for alias in node.names:
                if _private(alias.name) and not _is_module(module + [alias.name], root):
                    report(node, f"imports {'.'.join(module)}.{alias.name}")
                elif _private(alias.name) and _outside(me, module + [alias.name]):
                    report(node, f"imports the private module {'.'.join(module + [alias.name])}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                module = alias.name.split(".")
                if module[0] == "tests" and me[0] != "tests":
                    report(node, f"imports the tests ({alias.name})")
                if _outside(me, module):
                    report(node, f"imports the private module {alias.name}")
        elif isinstance(node, ast.Attribute) and _private(node.attr):
            owner = node.value
            if isinstance(owner, ast.Name) and owner.id in ("self", "cls"):
                continue  # its own
            if isinstance(owner, ast.Call) and isinstance(owner.func, ast.Name) and owner.func.id == "super":
                continue  # its own, inherited
            if ast.unparse(node) in FOREIGN:
                continue
            report(node, f"reads {ast.unparse(node)}")
    return found


def test_no_module_uses_another_modules_private_name():
    uses = [u for folder in SCANNED for path in sorted((ROOT / folder).rglob("*.py")) for u in private_uses(path)]
    assert not uses, "private names used across modules:\n  " + "\n  ".join(uses)


def test_the_check_sees_each_kind_of_use(tmp_path):
    """The scan finds what it is for: a private name imported or read, a private module
    imported from outside its package (not from inside), the tests imported."""
    for package in ("fabric", "fabric/io", "fabric/kinematics"):
        (tmp_path / package).mkdir(exist_ok=True)
        (tmp_path / package / "__init__.py").write_text("")
    (tmp_path / "fabric" / "io" / "_layout_probe_module.py").write_text("thing = 1\n")
    probe = tmp_path / "fabric" / "kinematics" / "probe.py"
    probe.write_text("from ..io.archive import _open_netcdf\nfrom ..io import _layout_probe_module\n"
                     "from ..io._layout_probe_module import thing\nfrom .. import pipeline\n"
                     "import tests.test_layout\n"
                     "def f(d):\n    return pipeline._release_memory, d._offsets, self_._x, self._y, super()._z\n")
    sibling = tmp_path / "fabric" / "io" / "sibling.py"
    sibling.write_text("from . import _layout_probe_module\nfrom ._layout_probe_module import thing\n")
    assert [u.split(": ", 1)[1] for u in private_uses(probe, tmp_path)] == [
        "imports fabric.io.archive._open_netcdf",
        "imports the private module fabric.io._layout_probe_module",
        "imports from the private module fabric.io._layout_probe_module",
        "imports the tests (tests.test_layout)",
        "reads pipeline._release_memory",
        "reads d._offsets",
        "reads self_._x",
    ]
    assert private_uses(sibling, tmp_path) == []
