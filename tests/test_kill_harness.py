"""Issue 12's kill harness, short: one SIGKILL per command kind on the YADE servo fixture
(a new archive, ``--append``, ``fabric summarize``, a parts archive with its summary; decompose
writes its output as summarize does)
(``benchmarks/_kill.py``; ``benchmarks/kill_harness.py`` runs 50 on the LAMMPS and YADE
fixtures, benchmarks/results/kill_harness.md). After each kill the outputs open and hold
unique steps, a prefix of the series with what was archived before kept; the resume (the
same command with ``--append``, or decompose/summarize again) equals a clean run bit for bit."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from fabric.cli import main
from fabric.io.parts import create

pytestmark = pytest.mark.filterwarnings("ignore::fabric.checks.FabricWarning")

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("kill_checks", ROOT / "benchmarks" / "_kill.py")
kill = sys.modules.setdefault("kill_checks", importlib.util.module_from_spec(_spec))  # dataclasses look it up
_spec.loader.exec_module(kill)


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    """Every kind run clean in this process, the YADE archive the input of decompose and summarize."""
    root = tmp_path_factory.mktemp("clean")
    kinds = kill.kinds(yade_only=True)
    source = root / "convert" / "a.nc"
    for name in ("convert", "append", "summarize", "parts_summary"):
        kill.clean(kinds[name], root / name, source, here=True)
    return root, source


@pytest.mark.parametrize("name, delay", [("convert", 0.6), ("append", 0.4), ("summarize", 0.2), ("parts_summary", 1.0)])
def test_a_kill_loses_nothing_and_the_resume_equals_a_clean_run(tmp_path, references, name, delay):
    """Killed ``delay`` seconds after the command's first write (its start-up is seconds of
    imports: a kill then tests nothing)."""
    root, source = references
    kind = kill.kinds(yade_only=True)[name]
    outcome = kill.kill_and_check(kind, tmp_path / "kill", root / name, source, delay, after_first_write=True)
    assert outcome.problems == [], outcome
    assert outcome.state in {"before-commit", "mid-run", "complete", "finished"}
    assert outcome.leftovers == []


def test_a_parts_archive_killed_before_its_first_part_resumes(tmp_path):
    """A --parts conversion killed after creating its directory, before its first commit,
    with a worker's staged part and temporary left: --append on it converts everything and
    clears what was staged (on main: "a parts archive without parts yet"; staged files of a
    killed conversion stayed in the archive for ever)."""
    kind = kill.kinds(yade_only=True)["parts"]
    create(tmp_path / "a.d")
    (tmp_path / "a.d" / ".staging").mkdir()
    left = [tmp_path / "a.d" / ".staging" / name for name in ("range-999999-0f.nc", ".range-999999-0f.nc.fabric-tmp-999999")]
    for path in left:
        path.write_bytes(b"a killed worker's part")
    argv = kill._resume_argv(kind, tmp_path, tmp_path / "unused.nc")
    argv[argv.index("--workers") + 1] = "1"
    i = argv.index("--snapshots")
    argv[i + 1:i + 2] = sorted(map(str, (kill.DATA / "yade" / "servo").glob("*.npz")))[:3]  # 3 are enough
    assert main(argv) == 0
    np.testing.assert_array_equal(kill.load(tmp_path / "a.d")["step"].values, kill.YADE_STEPS[:3])
    assert kill.leftovers(kind, tmp_path) == []
