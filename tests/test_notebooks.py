"""Every notebook in ``notebooks/`` runs top to bottom on the shipped data.

Each notebook is executed with nbclient in a fresh kernel of *this* interpreter (a kernelspec
written to a temporary folder, so that a ``python3`` kernel of another environment can never be
picked up), with a temporary working directory; any cell error fails the test with the cell's
traceback. Nothing is skipped: without nbclient, nbformat or ipykernel the tests fail and say
what to install. The committed notebooks must also be stripped of outputs. With
``FABRIC_NOTEBOOK_OUTPUTS=DIR`` the executed notebooks are also written into DIR, for the
documentation build to render without running them again (``.ci/run``, ``docs/conf.py``).
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
OURS = ("01_quick_start", "02_rolling_vs_sliding", "03_fabric_evolution", "04_speed_vs_accuracy")
CELL_TIMEOUT = 120  # s per cell; a whole notebook should take well under 30 s
KERNEL = "granular-fabric-test"
MISSING = ("the notebook tests need nbclient, nbformat and ipykernel in this interpreter "
           f"({sys.executable}): pip install '.[test]'")


def _require(*modules):
    absent = [m for m in modules if importlib.util.find_spec(m) is None]
    if absent:
        pytest.fail(f"{MISSING}; missing: {', '.join(absent)}", pytrace=False)


@pytest.fixture(scope="module")
def kernel_dir(tmp_path_factory):
    """A kernelspec that starts ipykernel with this very interpreter."""
    _require("nbclient", "nbformat", "ipykernel", "jupyter_client")
    folder = tmp_path_factory.mktemp("kernels")
    spec = folder / KERNEL
    spec.mkdir()
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "granular-fabric tests", "language": "python",
    }))
    return folder


def test_the_notebooks_are_there():
    names = {p.stem for p in NOTEBOOKS}
    assert set(OURS) <= names, f"missing notebooks: {sorted(set(OURS) - names)}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_stripped(path):
    _require("nbformat")
    import nbformat

    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    dirty = [k for k, c in enumerate(nb.cells)
             if c.cell_type == "code" and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, f"{path.name}: cells {dirty} have outputs or execution counts; clear them before committing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, kernel_dir, tmp_path, monkeypatch, record_property):
    import nbformat
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import KernelManager
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError

    # The kernel inherits the environment: notebooks find the repository (benchmarks/, docs/)
    # through FABRIC_REPO while running in an empty working directory.
    monkeypatch.setenv("FABRIC_REPO", str(ROOT))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb = nbformat.read(path, as_version=4)
    km = KernelManager(kernel_name=KERNEL, kernel_spec_manager=KernelSpecManager(kernel_dirs=[str(kernel_dir)]))
    client = NotebookClient(nb, km=km, timeout=CELL_TIMEOUT, kernel_name=KERNEL, allow_errors=False,
                            resources={"metadata": {"path": str(tmp_path)}})
    start = time.perf_counter()
    try:
        client.execute()
    except CellExecutionError as err:
        plain = re.sub(r"\x1b\[[0-9;]*m", "", str(err))  # the traceback without terminal colours
        pytest.fail(f"{path.name}: a cell failed\n{plain}", pytrace=False)
    except RuntimeError as err:  # the kernel did not start or died
        pytest.fail(f"{path.name}: the kernel failed ({err}); {MISSING}", pytrace=False)
    elapsed = time.perf_counter() - start
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.get("output_type") == "error"]
    assert not errors, f"{path.name}: error outputs {[e.get('ename') for e in errors]}"
    # no bound on the time: a loaded machine would fail it (notebook run times are reported, not tested)
    record_property("seconds", round(elapsed, 1))
    if os.environ.get("FABRIC_NOTEBOOK_OUTPUTS"):  # kept for the docs build (docs/conf.py), which renders them
        nbformat.write(nb, Path(os.environ["FABRIC_NOTEBOOK_OUTPUTS"]) / path.name)
