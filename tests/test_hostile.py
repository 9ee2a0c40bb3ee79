"""Hostile input (issue 12): every damaged, corrupt, impossible or misshapen input gives a
clear error or warning that names what happened, and nothing already saved changes.

Built from the real fixtures in tests/data, copied to a temporary directory and damaged
there. Each case asserts the exact message (``match``), the input files' bytes after the
read and, where an archive exists, its bytes. The policy (``fabric/io/damage.py``): an
incomplete *last* snapshot is dropped with a warning (``strict``: an error); a damaged
snapshot *before the end* is an error (``skip_bad``: skipped with a warning).
"""

from __future__ import annotations

import bz2
import gzip
import hashlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import fabric
from fabric.cli import main
from fabric.io import read_lammps, read_liggghts, read_yade, to_archive
from fabric.io.dump import DumpError, DumpWarning, read_dump
from fabric.io.yade import iter_yade
from fabric.synthetic import random_contacts

from . import raise_if_dask_computes

DATA = Path(__file__).parent / "data"
LMP, LIG, YADE = DATA / "lammps" / "series", DATA / "liggghts" / "series", DATA / "yade" / "dense"
TIME = {"dt": 2e-6, "time_origin": 0.08}
STEPS = (0, 160, 320, 480)  # the first four snapshots of the LAMMPS and LIGGGHTS series
SKIP = re.escape("skip_bad=True (fabric convert --skip-bad) skips a damaged snapshot with a warning")
#: the same, as the command says it (its flags, not the library's keywords)
SKIP_CLI = re.escape("--skip-bad skips a damaged snapshot with a warning")


# ----------------------------------------------------------------------------- helpers


def _series(src: Path, dest: Path, steps=STEPS) -> Path:
    """The atoms and pairs dumps of ``steps``, copied to ``dest``."""
    dest.mkdir(exist_ok=True)
    for step in steps:
        for kind in ("atoms", "pairs"):
            shutil.copy(src / f"{kind}_{step}.dump.gz", dest / f"{kind}_{step}.dump.gz")
    return dest


def _text(path: Path) -> bytes:
    return gzip.decompress(path.read_bytes())


def _regzip(path: Path, text: bytes) -> None:
    path.write_bytes(gzip.compress(text, mtime=0))


def _digest(*paths: Path) -> dict[str, str]:
    """sha256 of every file under ``paths``: what "nothing changed" is checked against."""
    files = [f for p in paths for f in (sorted(p.rglob("*")) if p.is_dir() else [p]) if f.is_file()]
    return {str(f): hashlib.sha256(f.read_bytes()).hexdigest() for f in files}


def _cli_lammps(folder: Path, out: Path, *extra) -> list[str]:
    return ["convert", "lammps", "--atoms", str(folder / "atoms_*.dump.gz"), "--contacts",
            str(folder / "pairs_*.dump.gz"), "--dt", "2e-6", "--time-origin", "0.08", "-o", str(out),
            "--no-progress", *extra]


def _one_file(src: Path, dest: Path, kind: str, steps=STEPS) -> Path:
    """The snapshots of ``steps`` in one plain file, as ``dump ... all.dump`` writes them."""
    dest.write_bytes(b"".join(_text(src / f"{kind}_{s}.dump.gz") for s in steps))
    return dest


def _steps_of(out: Path) -> list[int]:
    with fabric.open_archive(out) as ds:
        return ds["step"].values.tolist()


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    """An archive of the first four LAMMPS snapshots (the one that appends must not harm)."""
    folder = _series(LMP, tmp_path_factory.mktemp("archived"))
    out = folder / "history.nc"
    assert main(_cli_lammps(folder, out)) == 0
    return out


# ----------------------------------------------------------------------------- truncations


def test_a_truncated_last_file_of_a_one_snapshot_a_file_series_is_dropped_with_a_warning(tmp_path, capsys):
    """The run still writes its last file: the conversion goes on (it used to exit 1)."""
    folder = _series(LMP, tmp_path / "s")
    last = folder / "atoms_480.dump.gz"
    text = _text(last)
    _regzip(last, text[: len(text) // 2])
    lines = text[: len(text) // 2].count(b"\n") + 1
    before = _digest(folder)
    assert main(_cli_lammps(folder, tmp_path / "o.nc")) == 0
    err = capsys.readouterr().err
    assert (f"fabric convert: warning: {last}:1: the last snapshot (step 480) is incomplete; dropped {lines} lines "
            "from line 1 on and kept the complete snapshots") in err
    assert _steps_of(tmp_path / "o.nc") == [0, 160, 320]
    assert _digest(folder) == before


def test_strict_makes_the_truncated_last_file_an_error(tmp_path, capsys):
    folder = _series(LMP, tmp_path / "s")
    last = folder / "pairs_480.dump.gz"
    _regzip(last, _text(last)[:5000])
    assert main(_cli_lammps(folder, tmp_path / "o.nc", "--strict")) == 1
    err = capsys.readouterr().err
    assert re.search(rf"{re.escape(str(last))}:1: the last snapshot \(step 480\) is incomplete: \d+ lines from line 1 "
                     r"on \(--strict: an incomplete last snapshot is an error, else a "
                     r"warning\)", err)
    assert "dropped" not in err  # an error does not say it dropped anything (it used to)
    assert not (tmp_path / "o.nc").exists()


def test_a_truncated_file_before_the_end_is_an_error(tmp_path, capsys, archive):
    """Appending a series damaged in the middle: refused, the archive untouched."""
    folder = _series(LMP, tmp_path / "s", STEPS + (640,))
    middle = folder / "atoms_320.dump.gz"
    _regzip(middle, _text(middle)[:3000])
    out = tmp_path / "history.nc"
    shutil.copy(archive, out)
    before = _digest(folder, out)
    assert main(_cli_lammps(folder, out, "--append")) == 1
    err = capsys.readouterr().err
    assert re.search(rf"{re.escape(str(middle))}:1: the snapshot \(step 320\) is incomplete: \d+ lines from line 1 on: "
                     rf"a damaged snapshot before the end of the series; {SKIP_CLI}", err)
    assert _digest(folder, out) == before


def test_skip_bad_skips_a_truncated_file_before_the_end(tmp_path, capsys):
    folder = _series(LMP, tmp_path / "s")
    middle = folder / "pairs_160.dump.gz"
    _regzip(middle, _text(middle)[:3000])
    before = _digest(folder)
    assert main(_cli_lammps(folder, tmp_path / "o.nc", "--skip-bad")) == 0
    err = capsys.readouterr().err
    assert re.search(rf"warning: skipped 1 damaged snapshot\(s\) \(--skip-bad\): {re.escape(str(middle))}:1: the "
                     r"snapshot \(step 160\) is incomplete \(\d+ lines from line 1 on\)", err)
    assert _steps_of(tmp_path / "o.nc") == [0, 320, 480]
    assert _digest(folder) == before


def test_the_same_cut_inside_a_many_snapshot_file_gives_the_same_warning(tmp_path):
    """One policy whatever the layout: the message of the one-snapshot-a-file case."""
    atoms = _one_file(LMP, tmp_path / "atoms.dump", "atoms")
    pairs = _one_file(LMP, tmp_path / "pairs.dump", "pairs")
    text = atoms.read_bytes()
    cut = text[: len(text) - 4000]
    atoms.write_bytes(cut)
    line = text[: text.rfind(b"ITEM: TIMESTEP")].count(b"\n") + 1
    lines = cut.count(b"\n") - line + 2
    before = _digest(tmp_path)
    with pytest.warns(DumpWarning, match=re.escape(f"atoms.dump:{line}: the last snapshot (step 480) is incomplete; "
                                                   f"dropped {lines} lines from line {line} on")), \
            pytest.warns(DumpWarning, match=r"steps \[480\] are only in the contacts"):
        ds = read_lammps(atoms, pairs, **TIME)
    assert ds["step"].values.tolist() == [0, 160, 320]
    with pytest.raises(DumpError, match=re.escape(f"atoms.dump:{line}: the last snapshot (step 480) is incomplete: ")):
        read_lammps(atoms, pairs, strict=True, **TIME)
    assert _digest(tmp_path) == before


def test_a_cut_inside_a_many_snapshot_file_followed_by_another_file_is_an_error(tmp_path):
    """A restart: the first file was cut at step 480, the next goes on from 480 on."""
    _one_file(LMP, tmp_path / "atoms_0.dump", "atoms")
    text = (tmp_path / "atoms_0.dump").read_bytes()
    (tmp_path / "atoms_0.dump").write_bytes(text[:-4000])
    _one_file(LMP, tmp_path / "atoms_480.dump", "atoms", (480, 640))
    with pytest.raises(DumpError, match=r"atoms_0\.dump:\d+: the snapshot \(step 480\) is incomplete: \d+ lines .*"
                                        rf"before the end of the series; {SKIP}"):
        read_dump(str(tmp_path / "atoms_*.dump"))
    with pytest.warns(DumpWarning, match=r"skipped 1 damaged snapshot\(s\)"):
        dump = read_dump(str(tmp_path / "atoms_*.dump"), skip_bad=True)
    assert dump.snapshots["step"].tolist() == [0, 160, 320, 480, 640]  # 480 from the restart's file


def test_an_empty_last_file_is_a_snapshot_not_written_yet(tmp_path, capsys):
    folder = _series(LMP, tmp_path / "s")
    (folder / "atoms_640.dump.gz").write_bytes(b"")  # LAMMPS opened it, wrote nothing yet
    (folder / "pairs_640.dump.gz").write_bytes(b"")
    assert main(_cli_lammps(folder, tmp_path / "o.nc")) == 0
    err = capsys.readouterr().err
    assert (f"warning: {folder / 'atoms_640.dump.gz'}: the file ends before its first step (a snapshot not written "
            "yet?); dropped the file and kept the complete snapshots") in err
    assert _steps_of(tmp_path / "o.nc") == list(STEPS)
    with pytest.warns(DumpWarning, match=re.escape(f"{folder / 'atoms_640.dump.gz'}: the file is empty (a snapshot "
                                                   "not written yet?); dropped the file")):
        assert read_dump(str(folder / "atoms_*.dump.gz")).snapshots["step"].tolist() == list(STEPS)


def test_without_a_step_the_last_file_is_the_last_by_number_not_by_text(tmp_path):
    """``atoms_10`` comes after ``atoms_9`` (LAMMPS writes ``atoms_*.dump`` unpadded)."""
    for k, step in ((8, 0), (9, 160)):
        (tmp_path / f"atoms_{k}.dump").write_bytes(_text(LMP / f"atoms_{step}.dump.gz"))
    (tmp_path / "atoms_10.dump").write_bytes(b"")
    with pytest.warns(DumpWarning, match=r"atoms_10\.dump: the file is empty .*; dropped the file"):
        assert read_dump(str(tmp_path / "atoms_*.dump")).snapshots["step"].tolist() == [0, 160]


def test_an_empty_file_before_the_end_is_an_error(tmp_path):
    folder = _series(LMP, tmp_path / "s")
    (folder / "atoms_160.dump.gz").write_bytes(b"")
    with pytest.raises(DumpError, match=re.escape(f"{folder / 'atoms_160.dump.gz'}: the file is empty (a snapshot not "
                                                  "written yet?): the file: a damaged snapshot before the end")):
        read_dump(str(folder / "atoms_*.dump.gz"))
    with pytest.raises(DumpError, match=r"atoms_160\.dump\.gz: the file ends before its first step .*before the end"):
        next(fabric.io.iter_lammps(str(folder / "atoms_*.dump.gz"), str(folder / "pairs_*.dump.gz"), **TIME))


def test_a_gzip_stream_cut_inside_the_last_snapshot_says_so(tmp_path):
    folder = _series(LMP, tmp_path / "s")
    last = folder / "atoms_480.dump.gz"
    packed = last.read_bytes()
    last.write_bytes(packed[: len(packed) // 2])  # the compressed stream itself is cut
    with pytest.warns(DumpWarning, match=re.escape(f"{last}:1: the last snapshot (step 480) is incomplete (the gzip "
                                                   "stream is truncated); dropped")):
        assert read_dump(str(folder / "atoms_*.dump.gz")).snapshots["step"].tolist() == [0, 160, 320]


def test_a_file_cut_inside_its_first_header_line(tmp_path):
    folder = _series(LMP, tmp_path / "s")
    _regzip(folder / "atoms_640.dump.gz", b"ITEM: TIMES")
    with pytest.warns(DumpWarning, match=re.escape(f"{folder / 'atoms_640.dump.gz'}:1: the last snapshot (an unnamed "
                                                   "step) is incomplete; dropped 1 lines from line 1 on")):
        assert read_dump(str(folder / "atoms_*.dump.gz")).snapshots["step"].tolist() == list(STEPS)


def test_a_header_cut_after_its_step_in_the_streaming_reader(tmp_path, capsys):
    folder = _series(LMP, tmp_path / "s")
    _regzip(folder / "atoms_640.dump.gz", b"ITEM: TIMESTEP\n640\nITEM: NUMBER OF ATOMS\n150\nITEM: BOX BOUNDS pp pp pp\n")
    _regzip(folder / "pairs_640.dump.gz", _text(folder / "pairs_480.dump.gz").replace(b"\n480\n", b"\n640\n", 1))
    assert main(_cli_lammps(folder, tmp_path / "o.nc", "--block", "2")) == 0
    err = capsys.readouterr().err
    assert f"{folder / 'atoms_640.dump.gz'}:1: the last snapshot (step 640) is incomplete; dropped 5 lines" in err
    assert _steps_of(tmp_path / "o.nc") == list(STEPS)


def test_liggghts_a_truncated_last_file_too(tmp_path):
    folder = _series(LIG, tmp_path / "s")
    last = folder / "pairs_480.dump.gz"
    _regzip(last, _text(last)[:2000])
    with pytest.warns(DumpWarning, match=re.escape(f"{last}:1: the last snapshot (step 480) is incomplete; dropped")), \
            pytest.warns(DumpWarning, match=r"steps \[480\] are only in the atoms"):
        ds = read_liggghts(str(folder / "atoms_*.dump.gz"), str(folder / "pairs_*.dump.gz"), density=2650.0, **TIME)
    assert ds["step"].values.tolist() == [0, 160, 320]


# ----------------------------------------------------------------------------- corruption


def _flip(path: Path, at: int) -> None:
    data = bytearray(path.read_bytes())
    data[at] ^= 0xFF
    path.write_bytes(bytes(data))


def test_a_corrupt_gzip_is_named_as_such_not_as_an_empty_file(tmp_path, capsys, archive):
    folder = _series(LMP, tmp_path / "s")
    bad = folder / "atoms_160.dump.gz"
    _flip(bad, 100)
    out = tmp_path / "history.nc"
    shutil.copy(archive, out)
    before = _digest(folder, out)
    assert main(_cli_lammps(folder, out, "--append")) == 1
    err = capsys.readouterr().err
    assert f"{bad}: corrupt gzip member at byte 0 (Error -3 while decompressing data: " in err
    assert "empty" not in err and SKIP_CLI.replace("\\", "") in err
    assert _digest(folder, out) == before


def test_a_bad_crc_is_corrupt_even_in_the_last_file(tmp_path):
    folder = _series(LMP, tmp_path / "s")
    bad = folder / "atoms_480.dump.gz"
    packed = bytearray(bad.read_bytes())
    packed[-8] ^= 0x01  # the CRC-32 of the gzip trailer
    bad.write_bytes(bytes(packed))
    with pytest.raises(DumpError, match=re.escape(f"{bad}: corrupt gzip member at byte 0 (Error -3 while decompressing "
                                                  "data: incorrect data check)")):
        read_dump(str(folder / "atoms_*.dump.gz"))


def test_skip_bad_skips_a_corrupt_gzip(tmp_path):
    folder = _series(LMP, tmp_path / "s")
    bad = folder / "atoms_320.dump.gz"
    _flip(bad, 200)
    with pytest.warns(DumpWarning, match=re.escape(f"skipped 1 damaged snapshot(s) (skip_bad=True): {bad}: corrupt "
                                                   "gzip member at byte 0")):
        dump = read_dump(str(folder / "atoms_*.dump.gz"), skip_bad=True)
    assert dump.snapshots["step"].tolist() == [0, 160, 480]


def test_the_corrupt_member_of_a_many_member_gzip_is_located(tmp_path):
    """gzip files may be concatenated members (``cat a.gz b.gz``): the second one is bad."""
    first, second = (LMP / "atoms_0.dump.gz").read_bytes(), bytearray((LMP / "atoms_160.dump.gz").read_bytes())
    second[150] ^= 0xFF
    path = tmp_path / "all.dump.gz"
    path.write_bytes(first + bytes(second))
    with pytest.raises(DumpError, match=rf"all\.dump\.gz: corrupt gzip member at byte {len(first)} "):
        read_dump(path)
    with pytest.warns(DumpWarning, match=rf"corrupt gzip member at byte {len(first)} .*the rest of the file is not read"):
        assert read_dump(path, skip_bad=True).snapshots["step"].tolist() == [0]


def test_a_corrupt_bzip2_stream(tmp_path):
    path = tmp_path / "atoms.dump.bz2"
    data = bytearray(bz2.compress(_text(LMP / "atoms_0.dump.gz")))
    data[500] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(DumpError, match=r"atoms\.dump\.bz2: corrupt bz2 stream at byte 0 \(Invalid data stream\)"):
        read_dump(path)


def test_a_count_that_lies_before_the_end(tmp_path):
    path = _one_file(LMP, tmp_path / "atoms.dump", "atoms")
    text = path.read_bytes()
    second = text.find(b"ITEM: TIMESTEP\n160")
    path.write_bytes(text[:second] + text[second:].replace(b"ATOMS\n150\n", b"ATOMS\n151\n", 1))
    line = text[:second].count(b"\n") + 9
    with pytest.raises(DumpError, match=re.escape(f"atoms.dump:{line}: snapshot at step 160 declares 151 atoms but "
                                                  f"has 150 lines before the next ITEM; ") + SKIP):
        read_dump(path)
    with pytest.warns(DumpWarning, match=re.escape(f"skipped 1 damaged snapshot(s) (skip_bad=True): {path}:{line}: "
                                                   "snapshot at step 160 declares 151")):
        dump = read_dump(path, skip_bad=True)
    assert dump.snapshots["step"].tolist() == [0, 320, 480]
    assert np.array_equal(dump.rows[dump.rows["step"] == 320]["x"], read_dump(LMP / "atoms_320.dump.gz").rows["x"])


def test_a_row_that_is_not_numbers_before_the_end(tmp_path):
    path = _one_file(LMP, tmp_path / "atoms.dump", "atoms")
    lines = path.read_bytes().split(b"\n")
    row = 2 * 159 + 9 + 5  # the 5th atom of the third snapshot (159 lines a snapshot)
    lines[row] = b"garbage " + lines[row]
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(DumpError, match=re.escape(f"atoms.dump:{row + 1}: 20 values where the header names 19 "
                                                  "columns")):
        read_dump(path)
    with pytest.warns(DumpWarning, match=r"skipped 1 damaged snapshot\(s\) .*\(snapshot at step 320, "):
        assert read_dump(path, skip_bad=True).snapshots["step"].tolist() == [0, 160, 480]


def test_a_garbage_line_between_snapshots(tmp_path):
    path = _one_file(LMP, tmp_path / "atoms.dump", "atoms")
    text = path.read_bytes()
    at = text.find(b"ITEM: TIMESTEP\n320")
    path.write_bytes(text[:at] + b"#$%&\n" + text[at:])
    line = text[:at].count(b"\n") + 1
    with pytest.raises(DumpError, match=re.escape(f"atoms.dump:{line}: expected an 'ITEM:' line, found '#$%&'; ")):
        read_dump(path)
    with pytest.warns(DumpWarning, match="skipped 1 damaged"):
        assert read_dump(path, skip_bad=True).snapshots["step"].tolist() == list(STEPS)  # nothing lost but the line


def test_a_corrupt_time_skips_its_whole_snapshot(tmp_path):
    """The snapshot is skipped, not kept without its time."""
    path = tmp_path / "atoms.dump"
    path.write_bytes(b"".join(b"ITEM: TIME\n" + (b"0.0x" if s == 160 else f"{0.08 + 2e-6 * s!r}".encode()) + b"\n"
                              + _text(LMP / f"atoms_{s}.dump.gz") for s in STEPS))
    with pytest.raises(DumpError, match=r"atoms\.dump:\d+: expected float value, found '0\.0x'"):
        read_dump(path)
    with pytest.warns(DumpWarning, match="skipped 1 damaged"):
        dump = read_dump(path, skip_bad=True)
    assert dump.snapshots["step"].tolist() == [0, 320, 480] and np.isfinite(dump.snapshots["time"]).all()


def test_an_empty_value_line_inside_the_file_is_corrupt_not_a_truncation(tmp_path):
    path = _one_file(LMP, tmp_path / "atoms.dump", "atoms")
    text = path.read_bytes()
    path.write_bytes(text.replace(b"ITEM: TIMESTEP\n160\n", b"ITEM: TIMESTEP\n\n", 1))
    with pytest.raises(DumpError, match=r"atoms\.dump:\d+: expected int value, found an empty line"):
        read_dump(path)


# ----------------------------------------------------------------------------- YADE


def _yade(tmp_path, n=4) -> list[Path]:
    files = sorted(YADE.glob("*.npz"))[:n]
    for f in files:
        shutil.copy(f, tmp_path / f.name)
    return [tmp_path / f.name for f in files]


def test_yade_a_half_written_last_snapshot_is_dropped_with_a_warning(tmp_path):
    files = _yade(tmp_path)
    files[-1].write_bytes(files[-1].read_bytes()[:7000])
    before = _digest(tmp_path)
    with pytest.warns(fabric.FabricWarning, match=re.escape(f"{files[-1]}: the last snapshot is incomplete (7000 "
                                                            "bytes, no zip end record); dropped the file")):
        ds = read_yade(str(tmp_path / "*.npz"))
    assert ds.sizes["time"] == 3
    with pytest.raises(ValueError, match=re.escape(f"{files[-1]}: the last snapshot is incomplete (7000 bytes, no zip "
                                                   "end record): the file (strict=True")):
        read_yade(str(tmp_path / "*.npz"), strict=True)
    assert _digest(tmp_path) == before


def test_yade_a_half_written_snapshot_before_the_end_is_an_error(tmp_path):
    """YADE used to skip any unreadable snapshot; now the policy of the dump readers."""
    files = _yade(tmp_path)
    files[1].write_bytes(files[1].read_bytes()[:7000])
    with pytest.raises(ValueError, match=re.escape(f"{files[1]}: the snapshot is incomplete (7000 bytes, no zip end "
                                                   "record): the file: a damaged snapshot before the end of the "
                                                   "series; ") + SKIP):
        read_yade(str(tmp_path / "*.npz"))
    with pytest.warns(fabric.FabricWarning, match=re.escape(f"skipped 1 damaged snapshot(s) (skip_bad=True): "
                                                            f"{files[1]}: the snapshot is incomplete")):
        assert read_yade(str(tmp_path / "*.npz"), skip_bad=True).sizes["time"] == 3


def test_yade_a_corrupt_snapshot_is_an_error_streaming_too(tmp_path):
    files = _yade(tmp_path)
    data = bytearray(files[2].read_bytes())
    start = data.find(b"pos.npy") + 200  # inside the compressed positions, not read by the up-front scan
    data[start:start + 8] = b"\x00" * 8
    files[2].write_bytes(bytes(data))
    with pytest.raises(ValueError, match=re.escape(f"{files[2]}: corrupt snapshot (") + r".*a damaged snapshot; "):
        list(iter_yade(str(tmp_path / "*.npz"), block=2))
    with pytest.warns(fabric.FabricWarning, match=r"skipped 1 damaged snapshot\(s\).*corrupt snapshot"):
        blocks = list(iter_yade(str(tmp_path / "*.npz"), block=2, skip_bad=True))
    assert sum(b.sizes["time"] for b in blocks) == 3


def test_yade_a_file_that_is_no_snapshot_is_always_an_error(tmp_path):
    _yade(tmp_path, 3)
    (tmp_path / "dense_99999999.npz").write_text("not a zip")
    with pytest.raises(ValueError, match=r"dense_99999999\.npz: not a YADE snapshot written by fabric's recorder"):
        read_yade(str(tmp_path / "*.npz"), skip_bad=True)
    np.savez(tmp_path / "dense_99999999.npz", pos=np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"dense_99999999\.npz: not a complete YADE recorder snapshot; missing keys"):
        read_yade(str(tmp_path / "*.npz"), skip_bad=True)


def test_yade_convert_a_half_written_last_snapshot(tmp_path, capsys):
    files = _yade(tmp_path, 6)
    files[-1].write_bytes(b"")
    argv = ["convert", "yade", "--snapshots", str(tmp_path / "*.npz"), "-o", str(tmp_path / "y.nc"), "--no-progress"]
    assert main(argv) == 0
    assert f"fabric convert: warning: {files[-1]}: the last snapshot is incomplete (0 bytes" in capsys.readouterr().err
    with fabric.open_archive(tmp_path / "y.nc") as ds:
        assert ds.sizes["time"] == 5


# ----------------------------------------------------------------------------- layouts


def test_a_contact_snapshot_missing_its_last_columns(tmp_path):
    """Reported as missing columns (it used to say "holds nan")."""
    folder = _series(LMP, tmp_path / "s")
    bad = folder / "pairs_320.dump.gz"
    cut = [b" ".join(line.split()[:-3]) if len(line.split()) > 5 else line for line in _text(bad).split(b"\n")]
    _regzip(bad, b"\n".join(cut))
    with pytest.raises(DumpError, match=re.escape(f"{bad}:1: the snapshot at step 320 lacks the columns ['c_pl[15]', "
                                                  "'c_pl[16]', 'c_pl[17]'] that the other snapshots have (its header "
                                                  "names 16 columns")):
        read_lammps(str(folder / "atoms_*.dump.gz"), str(folder / "pairs_*.dump.gz"), **TIME)


def test_rows_shorter_than_their_header(tmp_path):
    path = tmp_path / "pairs.dump"
    lines = _text(LMP / "pairs_0.dump.gz").split(b"\n")
    lines[12] = b" ".join(lines[12].split()[:-2])
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(DumpError, match=r"pairs\.dump:13: 17 values where the header names 19 columns"):
        read_dump(path)


def test_an_atoms_dump_given_as_contacts(tmp_path):
    folder = _series(LMP, tmp_path / "s", STEPS[:2])
    with pytest.raises(DumpError, match=r"expected dump local \(ITEM: ENTRIES\) files: .*atoms_0\.dump\.gz is dump "
                                        r"custom/atom"):
        read_lammps(str(folder / "atoms_*.dump.gz"), str(folder / "atoms_*.dump.gz"), **TIME)


# ----------------------------------------------------------------------------- the contract


@pytest.fixture(scope="module")
def contacts():
    return random_contacts(3, 12, seed=8, overlap_fraction=0.05)


def _same_error_on_both_engines(ds, match, **kw):
    """Both engines, numpy and dask input: the same ContractError; dask only at compute."""
    messages = set()
    for engine in ("numba", "numpy"):
        with pytest.raises(fabric.ContractError, match=match) as err:
            fabric.decompose(ds, backend=engine, **kw)
        messages.add(str(err.value))
        with raise_if_dask_computes():
            lazy = fabric.decompose(ds.chunk({"time": 3}), backend=engine, **kw)
        with pytest.raises(fabric.ContractError, match=match) as err:
            lazy.compute()
        messages.add(str(err.value))
    assert len(messages) == 1, messages


def test_an_overlap_beyond_the_radii(contacts):
    """numba gave a finite rolling_3 and numpy NaN; now both refuse it."""
    bad = contacts.assign(overlap=contacts["overlap"].where(contacts["contact"] != 4, 3.0))
    _same_error_on_both_engines(bad, r"variable 'overlap': 3 contacts overlap by radius_p \+ radius_q or more")
    with pytest.raises(fabric.ContractError, match="variable 'overlap': 3 contacts"):
        fabric.validate(bad)
    assert "rolling_3" in fabric.decompose(bad, effective_radii=False)  # the overlap is then not used


def test_a_zero_radius_on_dask_input(contacts):
    """The radius check ran only on numpy input; now in every chunk."""
    bad = contacts.assign(radius_p=contacts["radius_p"].where(contacts["contact"] != 2, 0.0))
    _same_error_on_both_engines(bad, r"variable 'radius_p': 3 radii are not positive \(use inf for a flat wall\)")


def test_a_negative_infinite_radius(contacts):
    bad = contacts.assign(radius_q=contacts["radius_q"].where(contacts["contact"] != 2, -np.inf))
    _same_error_on_both_engines(bad, r"variable 'radius_q': 3 radii are not positive")


def test_pairs_not_ordered_p_less_than_q(contacts):
    q = contacts["q"].values.copy()
    q[3], q[5] = contacts["p"].values[3], 0  # p == q, p > q
    bad = contacts.assign_coords(q=("contact", q))
    match = r"coordinates p, q: 2 of 12 contacts have p >= q \(first: contact 3, p=3, q=3\)"
    with pytest.raises(fabric.ContractError, match=match):
        fabric.validate(bad)
    with pytest.raises(fabric.ContractError, match=match):
        fabric.decompose(bad)


def test_inf_in_a_normal(contacts):
    """validate passed, numba raised ``ContractError: None``, numpy returned inf."""
    n = contacts["normal"].values.copy()
    n[1, 6, 2] = np.inf
    bad = contacts.assign(normal=(contacts["normal"].dims, n))
    match = r"variable 'normal': 1 of \d+ entries hold inf \(only finite values are valid"
    with pytest.raises(fabric.ContractError, match=match):
        fabric.validate(bad)
    _same_error_on_both_engines(bad, match)
    _same_error_on_both_engines(bad, match, normalize=True)


def test_float16_is_refused_up_front_by_name(contacts):
    bad = contacts.assign(normal=contacts["normal"].astype("float16"))
    match = r"variable 'normal' has dtype float16; supported dtypes: float32, float64"
    with pytest.raises(fabric.ContractError, match=match):
        fabric.validate(bad)
    with pytest.raises(fabric.ContractError, match=match):
        fabric.decompose(bad)
    with pytest.raises(fabric.ContractError, match="dtype= has dtype float16; supported dtypes: float32, float64"):
        fabric.decompose(contacts, dtype="float16")


def test_validate_sums_the_vector_dim_by_name(contacts):
    """``i`` first: no false "not unit length", and the count of bad normals is exact."""
    fabric.validate(contacts.transpose("i", ...))
    bad = contacts.assign(normal=contacts["normal"].where(contacts["contact"] != 0, 2 * contacts["normal"]))
    with pytest.raises(fabric.ContractError, match=r"'normal': 3 of 36 vectors are not unit length"):
        fabric.validate(bad.transpose("i", ...))


def test_one_nan_in_a_particle_variable_is_counted_once():
    """It was counted once per active contact (335)."""
    ds = read_yade(str(YADE / "dense_0003295[34].npz"))
    position = ds["position"].values.copy()
    position[1, 7, 0] = np.nan
    bad = ds.assign(position=(ds["position"].dims, position))
    with pytest.warns(fabric.FabricWarning, match=r"^NaN in particle variables \(time, particle entries\): "
                                                  r"position: 1$"):
        fabric.validate(bad)


def test_nan_in_active_contacts_is_counted_alike_by_both_engines(contacts):
    v = contacts["spin_q"].values.copy()
    v[0, 1] = [np.nan, 0.0, 0.0]
    v[2, 9, 1] = np.nan
    bad = contacts.assign(spin_q=(contacts["spin_q"].dims, v))
    outs = []
    for engine in ("numba", "numpy"):
        with pytest.warns(fabric.FabricWarning, match=r"NaN in active contacts .*: spin_q: 2$"):
            outs.append(fabric.decompose(bad, backend=engine))
    for m in fabric.ALL_MOTIONS:
        np.testing.assert_array_equal(np.isnan(outs[0][m].values), np.isnan(outs[1][m].values), err_msg=m)


# ----------------------------------------------------------------------------- the command


def _in_full_filesystem(script: str, tmp_path: Path, size: str = "1200k") -> subprocess.CompletedProcess:
    """``script`` (Python) run with ``tmp_path / "full"`` a file system of ``size``: a real
    tmpfs in a mount namespace of its own (unshare), so that writes there fail with ENOSPC."""
    if shutil.which("unshare") is None:
        pytest.skip("unshare is not installed")
    full = tmp_path / "full"
    full.mkdir()
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    probe = subprocess.run(["unshare", "-r", "-m", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"no mount namespace here: {probe.stderr.decode().strip()}")
    return subprocess.run(["unshare", "-r", "-m", "sh", "-c", f"mount -t tmpfs -o size={size} none {full} && "
                           f"{sys.executable} -c \"$0\"", script], capture_output=True, text=True, env=env,
                          timeout=300)


@pytest.mark.slow
def test_a_full_disk_is_named_with_the_last_checkpoint(tmp_path, archive):
    """It ended in ``RuntimeError: NetCDF: HDF error`` (or ``[Errno 13] Permission denied``)."""
    folder = _series(LMP, tmp_path / "s", tuple(range(0, 12 * 160, 160)))
    before = _digest(archive)
    script = f"""
from fabric.cli import main
full = {str(tmp_path / 'full')!r}
rc = main({_cli_lammps(folder, tmp_path / 'full' / 'o.nc', '--checkpoint', '4', '--block', '4')!r})
rc2 = main(["decompose", {str(archive)!r}, "-o", full + "/motions.nc", "--no-progress"])
print("rc", rc, rc2)
"""
    done = _in_full_filesystem(script, tmp_path)
    assert "Traceback" not in done.stderr, done.stderr
    assert "rc 1 1" in done.stdout, (done.stdout, done.stderr)
    convert_line = next(line for line in done.stderr.splitlines() if line.startswith("fabric convert:"))
    assert re.match(rf"fabric convert: no space left on the device writing {re.escape(str(tmp_path / 'full' / 'o.nc'))} "
                    r"\(\d+ bytes free in .*\); .*o\.nc holds \d+ snapshots \(committed before: the last checkpoint\)",
                    convert_line), convert_line
    assert re.search(r"fabric decompose: no space left on the device writing .*motions\.nc .*; .*motions\.nc was not "
                     "written", done.stderr), done.stderr
    assert _digest(archive) == before


@pytest.fixture(scope="module")
def long_archive(tmp_path_factory):
    """An archive long enough that a decompose takes a while after it has begun writing."""
    ds = random_contacts(150, 600, seed=3)
    return to_archive(ds, tmp_path_factory.mktemp("long") / "long.nc")


def _interrupted_decompose(archive: Path, out: Path) -> subprocess.CompletedProcess:
    """Run ``fabric decompose archive -o out`` in a new process and send it SIGINT as soon as
    its temporary output exists."""
    command = [sys.executable, "-m", "fabric", "decompose", str(archive), "-o", str(out),
               "--chunks", "time=2,contact=600", "--no-progress"]
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 900  # a hang guard, not a timer
    while not list(out.parent.glob(f".{out.name}.fabric-tmp-*")) and process.poll() is None:
        assert time.monotonic() < deadline, "fabric decompose never began writing"
        time.sleep(0.001)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=900)
    return subprocess.CompletedProcess(command, process.returncode, "", err)


def test_ctrl_c_during_decompose_leaves_the_output_unchanged(tmp_path, long_archive):
    # A user's Ctrl-C ends their `fabric decompose` process, so the test interrupts a real one.
    # (Sent to this process instead, the SIGINT could land inside netCDF4's or xarray's
    # bookkeeping and leave state that crashes a later test: seen once as an HDF5 abort at a
    # later close.) Python loses a SIGINT whose KeyboardInterrupt is raised inside a __del__ or a
    # gc callback (reported as unraisable): the command then finishes, and must have written a
    # whole result; the user presses Ctrl-C again, and so does this test, up to 3 times.
    out = tmp_path / "motions.nc"
    for attempt in range(3):
        shutil.copy(long_archive, out)  # a previous result, to be kept
        before = _digest(out, long_archive)
        done = _interrupted_decompose(long_archive, out)
        assert not list(tmp_path.glob(".motions.nc.fabric-tmp-*"))
        if done.returncode == 0:  # the interrupt was lost: a complete result, then try again
            with fabric.open_archive(out) as result:
                assert "sliding" in result and result.sizes["time"] == 150
            continue
        assert done.returncode == 130, done.stderr
        assert done.stderr.strip().endswith(f"fabric decompose: interrupted; {out} unchanged")
        assert _digest(out, long_archive) == before
        break
    else:
        pytest.fail("three SIGINTs in a row were lost: fabric decompose never stopped")
