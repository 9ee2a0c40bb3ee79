"""Issue 12: writers that cannot lose each other's work, and appends that check the series.

On the real LAMMPS and LIGGGHTS fixtures: two ``fabric convert --append`` at once lose
nothing; an append with another dt, time origin, engine, columns or contact convention is
refused with a message saying what differs, and leaves the archive as it was (bytes).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fabric.io import open_archive, read_lammps, to_archive
from fabric.io.archive import ArchiveError
from fabric.io.dump import DumpWarning
from fabric.io.convert import convert
from fabric.io.locking import ArchiveBusy, archive_lock, lock_path

DATA = Path(__file__).parent / "data"
LMP, LIG = DATA / "lammps" / "series", DATA / "liggghts" / "series"
TIME = {"dt": 2e-6, "time_origin": 0.08}  # fixtures/README.md
STEPS = list(range(0, 4641, 160))  # the LAMMPS series' 30 steps


def lammps_files(steps):
    atoms = [str(LMP / f"atoms_{s}.dump.gz") for s in steps]
    return atoms, [a.replace("atoms_", "pairs_") for a in atoms]


@pytest.fixture(scope="module")
def first_ten(tmp_path_factory):
    """An archive of the LAMMPS series' first 10 snapshots, and its bytes."""
    out = tmp_path_factory.mktemp("series") / "first.nc"
    convert("lammps", *lammps_files(STEPS[:10]), out, progress=False, **TIME)
    return out, out.read_bytes()


def _copy(first_ten, tmp_path) -> Path:
    out = tmp_path / "a.nc"
    out.write_bytes(first_ten[1])
    return out


def _unchanged(out: Path, before: bytes) -> None:
    assert out.read_bytes() == before
    assert sorted(p.name for p in out.parent.iterdir()) == [out.name]  # no temporary, no lock file left


# ----------------------------------------------------------------------------- the series


@pytest.mark.parametrize(("options", "message"), [
    ({"dt": 4e-6, "time_origin": 0.08},
     r"attribute 'time_source' \(the times \(dt and time origin\)\) differs: .*a\.nc has 'time_origin \+ step \* dt "
     r"\(dt = 2e-06 s, time_origin = 0\.08 s\)', the appended data 'time_origin \+ step \* dt \(dt = 4e-06 s"),
    ({"dt": 2e-6, "time_origin": 0.0}, r"'time_source' .* differs: .*time_origin = 0\.08 s\)', the appended data "
                                       r"'time_origin \+ step \* dt \(dt = 2e-06 s, time_origin = 0\.0 s\)'"),
    ({**TIME, "keywords": "patom1,patom2,dist,force,fy,fx,fz,p1,p2,p3,p4,p5,p6,p7,p8,p9,p10,p11,p12".split(",")},
     r"attribute 'contact_columns' \(the contact dump's columns\) differs: .*c_pl\[3\]=fn_i_x, c_pl\[4\]=fn_i_y.*, "
     r"the appended data '.*c_pl\[3\]=fn_i_y, c_pl\[4\]=fn_i_x"),
], ids=["dt", "time_origin", "columns"])
def test_append_of_another_series_is_refused(first_ten, tmp_path, options, message):
    out = _copy(first_ten, tmp_path)
    # fx and fy swapped: the reader's own check warns that the normals disagree with the forces
    warned = pytest.warns(DumpWarning, match="disagree") if "keywords" in options else contextlib.nullcontext()
    with warned, pytest.raises(ArchiveError, match=message):
        convert("lammps", *lammps_files(STEPS[8:14]), out, mode="a", progress=False, **options)
    _unchanged(out, first_ten[1])


def test_append_of_another_engine_is_refused(first_ten, tmp_path):
    out = _copy(first_ten, tmp_path)
    with pytest.raises(ArchiveError, match=r"cannot append yade snapshots to the archive .*a\.nc: it holds LAMMPS data"):
        convert("yade", str(DATA / "yade/dense/dense_0003300[0-5].npz"), None, out, mode="a", progress=False)
    _unchanged(out, first_ten[1])


def test_append_of_another_contact_convention_is_refused(tmp_path):
    atoms = [str(LIG / f"atoms_{s}.dump.gz") for s in (0, 640, 1280)]
    pairs = [a.replace("atoms_", "pairs_") for a in atoms]
    out = convert("liggghts", atoms[:2], pairs[:2], tmp_path / "l.nc", progress=False, density=2650.0, **TIME)
    before = out.read_bytes()
    with pytest.raises(ArchiveError, match=r"attribute 'contact_point' of variable 'arm_p' differs: .*l\.nc has "
                                           r"'point dividing the centre distance in the ratio R\^p : R\^q', the "
                                           r"appended data \"the engine's contact point\""):
        convert("liggghts", atoms, pairs, out, mode="a", progress=False, arms="contact_point", density=2650.0,
                **TIME)
    _unchanged(out, before)


def test_to_archive_refuses_another_engine(first_ten, tmp_path):
    out = _copy(first_ten, tmp_path)
    ds = read_lammps(*lammps_files(STEPS[10:12]), **TIME).assign_attrs(engine="LIGGGHTS")
    with pytest.raises(ArchiveError, match=r"attribute 'engine' \(the engine\) differs: .*a\.nc has 'LAMMPS', the "
                                           r"appended data 'LIGGGHTS'"):
        to_archive(ds, out, mode="a")
    _unchanged(out, first_ten[1])


def test_snapshots_matched_by_step(first_ten, tmp_path):
    """Without attributes to tell, a step already archived at another time is refused; the
    old check (by time) appended it a second time."""
    out = _copy(first_ten, tmp_path)
    ds = read_lammps(*lammps_files(STEPS[9:12]), dt=4e-6, time_origin=0.08)
    ds.attrs.pop("time_source")
    with pytest.raises(ArchiveError, match=r"step 1440 is archived in .*a\.nc at time 0\.08288 s, but the appended "
                                           r"data put it at 0\.08576 s: another dt or time origin"):
        to_archive(ds, out, mode="a")
    _unchanged(out, first_ten[1])
    # the same steps at the same times: the archived one skipped, the others appended
    to_archive(read_lammps(*lammps_files(STEPS[9:12]), **TIME), out, mode="a")
    with open_archive(out) as got:
        assert got["step"].values.tolist() == STEPS[:12]


def test_cli_append_with_another_dt_stores_nothing(first_ten, tmp_path, capsys):
    """Issue 12: 16 snapshots, then --append of all with another --dt archived step 2400 twice."""
    from fabric.cli import main

    out = _copy(first_ten, tmp_path)
    argv = ["convert", "lammps", "--atoms", str(LMP / "atoms_*.dump.gz"), "--contacts", str(LMP / "pairs_*.dump.gz"),
            "--dt", "4e-6", "--time-origin", "0.08", "-o", str(out), "--append", "--no-progress"]
    assert main(argv) == 1
    assert "not one series: attribute 'time_source'" in capsys.readouterr().err
    _unchanged(out, first_ten[1])


# ----------------------------------------------------------------------------- the lock


def test_a_second_writer_waits_then_fails_clearly(tmp_path):
    out = tmp_path / "a.nc"
    held, release = threading.Event(), threading.Event()

    def holder():
        with archive_lock(out):
            held.set()
            release.wait(30)

    thread = threading.Thread(target=holder)
    thread.start()
    held.wait(30)
    try:
        started = time.monotonic()
        with pytest.raises(ArchiveBusy, match=rf"a\.nc is being written by another process \(pid {os.getpid()} "
                                              r"since .*\); waited 0\.3 s for it to finish"):
            to_archive(read_lammps(*lammps_files(STEPS[:1]), **TIME), out, lock_timeout=0.3)
        assert time.monotonic() - started >= 0.3
        assert not out.exists()
    finally:
        release.set()
        thread.join()
    assert not lock_path(out).exists()  # the holder removed it


def test_two_conversions_at_once_lose_nothing(first_ten, tmp_path):
    """Two real ``fabric convert --append`` processes, each its own range of the series: the
    second starts while the first is writing (its temporary exists) and waits for its
    commit. Without the lock both appended to a copy of the 10-snapshot archive and the
    last rename lost the other's snapshots."""
    out = _copy(first_ten, tmp_path)
    script = textwrap.dedent("""
        import pathlib, sys, time
        from fabric.cli import main
        go, argv = pathlib.Path(sys.argv[1]), sys.argv[2:]
        while not go.exists():
            time.sleep(0.01)
        sys.exit(main(argv))
    """)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    procs = []
    for k, steps in enumerate((STEPS[10:15], STEPS[15:20])):
        atoms, pairs = lammps_files(steps)
        argv = ["convert", "lammps", "--atoms", *atoms, "--contacts", *pairs, "--dt", "2e-6", "--time-origin", "0.08",
                "-o", str(out), "--append", "--block", "1", "--checkpoint", "0", "--no-progress"]
        procs.append(subprocess.Popen([sys.executable, "-c", script, str(tmp_path / f"go{k}"), *argv], env=env,
                                      stderr=subprocess.PIPE, text=True))
    (tmp_path / "go0").touch()
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".a.nc.fabric-tmp-*")) and time.monotonic() < deadline:
        time.sleep(0.01)
    (tmp_path / "go1").touch()
    for proc in procs:
        assert proc.wait(timeout=300) == 0, proc.stderr.read()
    with open_archive(out) as ds:
        assert ds["step"].values.tolist() == STEPS[:20]
        assert np.unique(ds["time"].values).size == 20


def test_convert_into_a_directory_that_is_no_parts_archive_is_refused_before_parsing(tmp_path):
    """A plain directory is neither archive kind: refused, untouched; an (empty) parts
    archive is appended to as parts."""
    from fabric.io.parts import create

    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "notes.txt").write_text("mine")
    with pytest.raises(ArchiveError, match="plain is a directory but not a parts archive: give a file name"):
        convert("lammps", *lammps_files(STEPS[:2]), plain, mode="a", progress=False, **TIME)
    assert sorted(p.name for p in plain.iterdir()) == ["notes.txt"]
    directory = create(tmp_path / "parts")
    convert("lammps", *lammps_files(STEPS[:2]), directory, mode="a", progress=False, **TIME)
    assert open_archive(directory).sizes["time"] == 2
