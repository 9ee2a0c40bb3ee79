"""An output that is its own input is refused before anything is touched (issue 12):
``fabric decompose A -o A`` used to replace the raw inputs with the motions alone."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from fabric import pipeline
from fabric.cli import main
from fabric.data import load_sample
from fabric.io import to_archive
from fabric.io.archive import ArchiveError
from fabric.io.convert import convert

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    return to_archive(load_sample().isel(time=slice(0, 3)), tmp_path_factory.mktemp("raw") / "raw.nc")


def _spellings(raw: Path, tmp_path: Path) -> dict[str, Path]:
    """The same file under other names: a relative path with '..', a symlink, a hard link."""
    link = tmp_path / "link.nc"
    link.symlink_to(raw)
    hard = raw.parent / "hard.nc"
    if not hard.exists():
        os.link(raw, hard)
    return {"same": raw, "dotted": raw.parent / ".." / raw.parent.name / raw.name, "symlink": link, "hardlink": hard}


@pytest.mark.parametrize("spelling", ["same", "dotted", "symlink", "hardlink"])
@pytest.mark.parametrize("func", [pipeline.decompose_archive, pipeline.summarize])
def test_the_pipeline_refuses_its_input_as_output(raw, tmp_path, spelling, func):
    out = _spellings(raw, tmp_path)[spelling]
    before = raw.read_bytes()
    with pytest.raises(ArchiveError, match=re.escape(f"the output {out} is the input {raw} (the same file): ") + ".*another "):
        func(raw, out, progress=False)
    assert raw.read_bytes() == before
    assert not list(raw.parent.glob(".*fabric-tmp*"))


@pytest.mark.parametrize("command", ["decompose", "summarize"])
def test_the_cli_refuses_it_with_a_message(raw, command, capsys):
    before = raw.read_bytes()
    assert main([command, str(raw), "-o", str(raw), "--no-progress"]) == 1
    assert f"fabric {command}: error: the output {raw} is the input {raw}" in capsys.readouterr().err
    assert raw.read_bytes() == before


def test_convert_refuses_to_write_over_a_dump(tmp_path):
    atoms = tmp_path / "atoms_0.dump"
    atoms.write_bytes(b"not read: refused first\n")
    with pytest.raises(ArchiveError, match="the output .*atoms_0.dump is the input"):
        convert("lammps", str(atoms), str(DATA / "lammps" / "series" / "pairs_0.dump.gz"), out=atoms, dt=2e-6,
                progress=False)
    assert atoms.read_bytes() == b"not read: refused first\n"
