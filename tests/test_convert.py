"""``fabric.io.convert`` and ``fabric convert``: block-by-block conversion into one archive.

Every archive written in blocks is compared with the one-shot path (``read_*`` then
``to_archive``) on the real fixtures (``fixtures/README.md``).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import fabric.io.convert as convert_module
from fabric.cli import main
from fabric.io import open_archive, read_lammps, read_liggghts, read_yade, to_archive
from fabric.io.convert import convert

from . import interrupt_reader
from .test_io_lammps import liggghts_one_file


DATA = Path(__file__).parent / "data"
LMP, LIG, YADE = DATA / "lammps", DATA / "liggghts", DATA / "yade" / "dense"
TIME = {"dt": 2e-6, "time_origin": 0.08}  # fixtures/README.md
ERATE = {"x": 2.5, "y": 2.5, "z": -5.0}

CASES = {
    "lammps": ("lammps", str(LMP / "series/atoms_*.dump.gz"), str(LMP / "series/pairs_*.dump.gz"), TIME),
    "liggghts-erate": ("liggghts", str(LIG / "series/atoms_*.dump.gz"), str(LIG / "series/pairs_*.dump.gz"),
                       {**TIME, "erate": ERATE}),
    "liggghts-one-file": None,  # built in a temporary directory by one_file_series (below)
    "liggghts-walls": ("liggghts", str(LIG / "walls/atoms_*.dump.gz"), str(LIG / "walls/pairs_*.dump.gz"),
                       {"dt": 2e-6, "wall_contacts": str(LIG / "walls/walls_*.dump.gz")}),
    "yade": ("yade", str(YADE / "*.npz"), None, {}),
}
READERS = {"lammps": read_lammps, "liggghts": read_liggghts, "yade": read_yade}


def _one_shot(case, tmp_path) -> Path:
    engine, atoms, contacts, options = CASES[case]
    ds = READERS[engine](atoms, **options) if engine == "yade" else READERS[engine](atoms, contacts, **options)
    return to_archive(ds, tmp_path / f"one-shot-{case}.nc")


@pytest.fixture(scope="module", autouse=True)
def one_file_series(tmp_path_factory):
    """The LIGGGHTS series in one atoms and one pairs file (8 snapshots each), as LIGGGHTS
    writes it: the per-step files concatenated in step order (``liggghts_one_file``)."""
    atoms, pairs = liggghts_one_file(tmp_path_factory.mktemp("one-file"))
    CASES["liggghts-one-file"] = ("liggghts", str(atoms), str(pairs), {**TIME, "density": 2650.0})  # in.triax
    return CASES["liggghts-one-file"]


@pytest.fixture(scope="module")
def one_shot(tmp_path_factory, one_file_series):
    d = tmp_path_factory.mktemp("one-shot")
    return {case: _load(_one_shot(case, d)) for case in CASES}


def _load(path) -> xr.Dataset:
    """The archive in memory, contacts sorted by (p, q), without the history line."""
    with open_archive(path) as ds:
        ds = ds.load()
    ds.attrs.pop("history")
    return ds.isel(contact=np.lexsort((ds["q"].values, ds["p"].values)))


def _assert_same(path, expected: xr.Dataset, gradient: bool = False) -> None:
    """Bit for bit, also where the cell rate comes from box differences (``gradient``): each
    block is read with its neighbours and every snapshot's difference uses its own three
    snapshots alone (``fabric.io.frames.three_point_rate``), so cuts do not round differently."""
    xr.testing.assert_identical(_load(path), expected)


def _convert(case, out, **kw):
    engine, atoms, contacts, options = CASES[case]
    return convert(engine, atoms, contacts, out, **{"progress": False, **options, **kw})


# ----------------------------------------------------------------------------- equality


@pytest.mark.parametrize(("case", "block"), [
    ("lammps", 1), ("lammps", 7), ("lammps", 64),
    ("liggghts-erate", 4),
    ("liggghts-one-file", 1), ("liggghts-one-file", 3),
    ("liggghts-walls", 2), ("liggghts-walls", 5),
    ("yade", 10),
])
def test_equals_one_shot(case, block, one_shot, tmp_path):
    out = _convert(case, tmp_path / "blocks.nc", block=block, checkpoint=5)
    _assert_same(out, one_shot[case], gradient=case == "lammps" or case == "liggghts-one-file")


def test_contacts_appear_and_disappear(tmp_path, one_shot):
    """Small blocks: pairs come and go, and keep their column when they return."""
    ds = _load(_convert("lammps", tmp_path / "a.nc", block=3))
    active = ds["active"].values
    assert (~active.all(axis=0)).sum() > 20  # pairs missing from some snapshots
    returning = (np.diff(active.astype(int), axis=0) == 1).any(axis=0) & active[0]
    assert returning.any()  # a pair that separates and touches again: one column
    assert ds.sizes["contact"] == one_shot["lammps"].sizes["contact"]


# ----------------------------------------------------------------------------- append and resume


def test_append_a_longer_series(tmp_path, one_shot):
    engine, atoms, contacts, options = CASES["lammps"]
    files = sorted((LMP / "series").glob("atoms_*.dump.gz"), key=lambda f: int(f.name.split("_")[1].split(".")[0]))
    out = tmp_path / "grow.nc"
    convert(engine, [str(f) for f in files[:11]], contacts, out, progress=False, block=4, **options)
    assert open_archive(out).sizes["time"] == 11
    convert(engine, atoms, contacts, out, mode="a", progress=False, block=4, **options)
    expected = one_shot["lammps"].copy()
    expected.attrs["source_atoms"] = open_archive(out).attrs["source_atoms"]  # the first call's files
    _assert_same(out, expected, gradient=True)


@pytest.mark.parametrize("case", ["lammps", "liggghts-walls", "yade"])
def test_resume_after_interruption(case, tmp_path, one_shot, monkeypatch):
    out = tmp_path / "resumed.nc"
    engine = CASES[case][0]
    reader = convert_module.ENGINES[engine]
    interrupt_reader(monkeypatch, engine, at_block=4)
    with pytest.raises(KeyboardInterrupt):
        _convert(case, out, block=3, checkpoint=6)
    assert open_archive(out).sizes["time"] == 6  # the checkpoint after 6 snapshots survives
    monkeypatch.setitem(convert_module.ENGINES, engine, reader)
    parsed = []
    real = convert_module._Progress.update
    monkeypatch.setattr(convert_module._Progress, "update", lambda self, n: (parsed.append(n), real(self, n)))
    _convert(case, out, block=3, checkpoint=6, mode="a")
    _assert_same(out, one_shot[case], gradient=case == "lammps")
    n_files = len(list(Path(CASES[case][1]).parent.glob(Path(CASES[case][1]).name)))
    series = {"lammps": 2, "liggghts-walls": 3, "yade": 1}[case]  # atoms, contacts (and walls) files
    assert len(parsed) < series * n_files  # archived files are not parsed again


def test_append_twice_changes_nothing(tmp_path):
    out = _convert("yade", tmp_path / "y.nc", block=16)
    before = out.read_bytes()
    _convert("yade", out, mode="a")
    assert out.read_bytes() == before


# ----------------------------------------------------------------------------- the command


def _cli(case, out, *extra):
    engine, atoms, contacts, options = CASES[case]
    argv = ["convert", engine]
    argv += ["--snapshots", atoms] if engine == "yade" else ["--atoms", atoms, "--contacts", contacts]
    if "dt" in options:
        argv += ["--dt", str(options["dt"]), "--time-origin", str(options.get("time_origin", 0.0))]
    if "erate" in options:
        argv += ["--erate", ",".join(f"{k}={v}" for k, v in options["erate"].items())]
    if "wall_contacts" in options:
        argv += ["--wall-contacts", options["wall_contacts"]]
    if "density" in options:
        argv += ["--density", str(options["density"])]
    return argv + ["-o", str(out), *extra]


@pytest.mark.parametrize("case", ["lammps", "liggghts-erate", "liggghts-one-file", "liggghts-walls", "yade"])
def test_cli_end_to_end(case, tmp_path, one_shot, capsys):
    assert main(_cli(case, tmp_path / "cli.nc", "--block", "5", "--progress")) == 0
    _assert_same(tmp_path / "cli.nc", one_shot[case], gradient=case == "lammps")
    err = capsys.readouterr().err
    assert "fabric convert" in err and "100%" in err  # the progress reached the end
    assert "\r" not in err  # stderr is no terminal here: plain lines, no redrawn bar
    assert f"{one_shot[case].sizes['time']} new snapshots" in err
    # where every input came from, as the archive records it
    expected = one_shot[case].attrs
    for name in ("geometry_source", "cell_rate_source"):
        assert f"fabric convert: {name.replace('_source', '')}: {expected[name]}" in err


def test_cli_plain_progress_without_tqdm(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(convert_module, "_tqdm", None)
    assert main(_cli("yade", tmp_path / "plain.nc", "--progress")) == 0
    err = capsys.readouterr().err
    assert "MB (100%), 65 snapshots" in err  # the dense YADE fixture


def test_cli_no_progress(tmp_path, capsys):
    assert main(_cli("yade", tmp_path / "quiet.nc", "--no-progress")) == 0
    assert capsys.readouterr().err == ""


def test_cli_append_resumes(tmp_path, capsys, one_shot):
    out = tmp_path / "again.nc"
    assert main(_cli("lammps", out, "--no-progress")) == 0
    assert main(_cli("lammps", out, "--append")) == 0
    assert "0 new snapshots" in capsys.readouterr().err
    _assert_same(out, one_shot["lammps"], gradient=True)


def _by_step(pattern):
    files = Path(pattern).parent.glob(Path(pattern).name)
    return sorted(map(str, files), key=lambda f: int(Path(f).name.split("_")[1].split(".")[0]))


def test_cli_append_resumes_a_walls_series(tmp_path, capsys, one_shot):
    """The first 8 snapshots, then the whole series with --append: the rest is appended,
    wall contacts matched to their columns by (p, q = -1 - mesh index)."""
    atoms = CASES["liggghts-walls"][1]
    out = tmp_path / "walls.nc"
    argv = _cli("liggghts-walls", out, "--block", "3", "--no-progress")
    first = argv[:argv.index("--atoms") + 1] + _by_step(atoms)[:8] + argv[argv.index("--contacts"):]
    assert main(first) == 0
    part = open_archive(out)
    assert part.sizes["time"] == 8 and bool(part["q_is_wall"].any())
    part.close()
    assert main(_cli("liggghts-walls", out, "--block", "3", "--append")) == 0
    assert f"{one_shot['liggghts-walls'].sizes['time'] - 8} new snapshots" in capsys.readouterr().err
    expected = one_shot["liggghts-walls"].copy()
    with open_archive(out) as ds:
        expected.attrs["source_atoms"] = ds.attrs["source_atoms"]  # the first call's files
    _assert_same(out, expected, gradient=True)  # step 3500 ended the first call: a one-sided difference
    wall = expected["q_is_wall"].values
    assert wall.sum() >= 10 and (expected["q"].values[wall] < 0).all()
    assert "torque_rolling" in expected and "wall_normal" in expected


def test_cli_drops_the_walls(tmp_path):
    _, atoms, contacts, options = CASES["liggghts-walls"]
    assert main(_cli("liggghts-walls", tmp_path / "dropped.nc", "--walls", "drop", "--no-progress")) == 0
    expected = _load(to_archive(read_liggghts(atoms, contacts, walls="drop", **options), tmp_path / "one.nc"))
    _assert_same(tmp_path / "dropped.nc", expected, gradient=False)
    assert "q_is_wall" not in expected.coords


def test_convert_blocks_without_wall_contacts(tmp_path):
    """A series whose first snapshots have no wall contact: every block still has the wall
    variables, so the archive takes them all and equals the one-shot one."""
    from .test_io_lammps import WALL_STEPS, walls_without_contacts

    (tmp_path / "walls").mkdir()
    engine, atoms, contacts, options = CASES["liggghts-walls"]
    options = {**options, "wall_contacts": walls_without_contacts(tmp_path / "walls", WALL_STEPS[:5])}
    out = convert(engine, atoms, contacts, tmp_path / "blocks.nc", block=2, checkpoint=4, progress=False, **options)
    expected = _load(to_archive(read_liggghts(atoms, contacts, **options), tmp_path / "one.nc"))
    assert not expected["active"].values[:5, expected["q_is_wall"].values].any()
    _assert_same(out, expected, gradient=False)


def test_console_script(tmp_path, one_shot):
    script = Path(sys.executable).parent / "fabric"
    argv = [str(script) if script.exists() else sys.executable, *([] if script.exists() else ["-m", "fabric.cli"])]
    run = subprocess.run(argv + _cli("yade", tmp_path / "script.nc", "--block", "16"),
                         capture_output=True, text=True, timeout=900, check=False)
    assert run.returncode == 0, run.stderr
    assert "65 new snapshots" in run.stderr
    _assert_same(tmp_path / "script.nc", one_shot["yade"], gradient=False)


# ----------------------------------------------------------------------------- errors


def test_error_no_files_match(tmp_path, capsys):
    argv = ["convert", "lammps", "--atoms", str(tmp_path / "nothing_*.dump"), "--contacts",
            CASES["lammps"][2], "--dt", "2e-6", "-o", str(tmp_path / "x.nc")]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "no atoms dump files match" in err and "nothing_*.dump" in err
    with pytest.raises(FileNotFoundError, match="no contacts dump files match .*nope"):
        convert("lammps", CASES["lammps"][1], str(tmp_path / "nope*"), tmp_path / "x.nc", dt=2e-6)
    with pytest.raises(FileNotFoundError, match="no YADE snapshots match"):
        convert("yade", str(tmp_path / "*.npz"), out=tmp_path / "x.nc")
    assert not (tmp_path / "x.nc").exists()


def test_error_unknown_engine(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["convert", "mercury", "--atoms", "a", "-o", str(tmp_path / "x.nc")])
    assert exit_.value.code == 2
    assert "invalid choice: 'mercury'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown engine 'mercury'; expected one of lammps, liggghts, yade"):
        convert("mercury", "a", "b", tmp_path / "x.nc")


def test_error_output_directory_missing(tmp_path, capsys):
    out = tmp_path / "no-such-dir" / "x.nc"
    assert main(_cli("yade", out)) == 1
    assert f"directory {out.parent} does not exist" in capsys.readouterr().err


def test_error_missing_dt(tmp_path, capsys):
    argv = _cli("lammps", tmp_path / "x.nc")
    k = argv.index("--dt")
    del argv[k:k + 4]  # no --dt, no --time-origin
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "no ITEM: TIME" in err and "--dt" in err and "dt=" not in err
    assert not (tmp_path / "x.nc").exists()


def test_error_arguments():
    with pytest.raises(ValueError, match="convert lammps needs contacts="):
        convert("lammps", CASES["lammps"][1], None, "x.nc", dt=2e-6)
    with pytest.raises(ValueError, match="YADE snapshots hold the contacts"):
        convert("yade", CASES["yade"][1], CASES["lammps"][2], "x.nc")
    with pytest.raises(ValueError, match="block must be at least 1"):
        convert("yade", CASES["yade"][1], out="x.nc", block=0)
    with pytest.raises(ValueError, match="time= must be a callable"):
        convert("lammps", CASES["lammps"][1], CASES["lammps"][2], "x.nc", time=[0.0, 1.0], progress=False)


def test_error_wall_options(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(_cli("liggghts-walls", tmp_path / "x.nc", "--walls", "skip"))
    assert exit_.value.code == 2 and "invalid choice: 'skip'" in capsys.readouterr().err
    engine, atoms, contacts, options = CASES["liggghts-walls"]
    with pytest.raises(ValueError, match="walls must be 'keep' or 'drop', not 'skip'"):
        convert(engine, atoms, contacts, tmp_path / "x.nc", walls="skip", progress=False, **options)
    with pytest.raises(ValueError, match="wall_contacts= is for LIGGGHTS"):
        convert("lammps", CASES["lammps"][1], CASES["lammps"][2], tmp_path / "x.nc", dt=2e-6,
                wall_contacts=options["wall_contacts"])
    with pytest.raises(FileNotFoundError, match="no wall contacts dump files match .*nothing"):
        convert(engine, atoms, contacts, tmp_path / "x.nc", dt=2e-6, wall_contacts=str(tmp_path / "nothing_*"))
    assert not (tmp_path / "x.nc").exists()


def test_error_append_other_engine(tmp_path):
    out = _convert("yade", tmp_path / "y.nc", block=64)
    with pytest.raises(ValueError, match="cannot append lammps snapshots to the archive .*y.nc: it holds YADE data"):
        _convert("lammps", out, mode="a")


def test_checkpoints_space_out_as_the_archive_grows(tmp_path, monkeypatch):
    """Commits every ``checkpoint`` snapshots, then every quarter of the archive: the
    copy-on-write copies of a long conversion stay within N / CHECKPOINT_GROWTH."""
    commits = []
    real = convert_module._write
    monkeypatch.setattr(convert_module, "_write", lambda *a, **k: commits.extend(real(*a, **k)))
    out = _convert("yade", tmp_path / "spaced.nc", block=1, checkpoint=2)
    n = open_archive(out).sizes["time"]
    assert sum(commits) == n and all(c >= 2 for c in commits[:-1])
    archived = np.cumsum([0, *commits])[:-1]
    assert commits[:-1] == [convert_module.checkpoint_after(a, 2) for a in archived[:-1]]
    for total in (10**3, 10**5, 10**7):  # the rule itself, far beyond the fixture
        done, copied, k = 0, 0, 0
        while done < total:
            copied += done if k else 0  # an append copies what is archived
            done += convert_module.checkpoint_after(done, 1024)
            k += 1
        assert copied <= done / convert_module.CHECKPOINT_GROWTH + 8 * 1024  # 4 archives (+ the first steps)
    assert convert_module.checkpoint_after(10**6, None) == np.inf


# ----------------------------------------------------------------------------- the default block


def test_first_counts_of_compressed_dumps(tmp_path):
    from fabric.io.block_size import first_count

    assert first_count(str(LMP / "series/atoms_0.dump.gz")) == 150
    assert first_count(str(LMP / "series/pairs_0.dump.gz")) == 410
    (tmp_path / "header.dump").write_text("ITEM: TIMESTEP\n0\n")
    assert first_count(str(tmp_path / "header.dump")) is None


def test_default_block_from_the_first_snapshot(tmp_path, monkeypatch):
    """About CONTACT_SNAPSHOTS contacts a block, counting at least 3 a particle (150 atoms,
    410 entries: 450), between 1 and MOST snapshots."""
    from fabric.io import block_size

    atoms, pairs = [str(LMP / "series/atoms_0.dump.gz")], [str(LMP / "series/pairs_0.dump.gz")]
    assert block_size.auto_block("lammps", atoms, pairs) == block_size.MOST
    monkeypatch.setattr(block_size, "CONTACT_SNAPSHOTS", 4500)
    assert block_size.auto_block("lammps", atoms, pairs) == 10
    monkeypatch.setattr(block_size, "CONTACT_SNAPSHOTS", 100)
    assert block_size.auto_block("lammps", atoms, pairs) == 1
    empty = tmp_path / "pairs_0.dump"  # no contact yet: the particles count
    empty.write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ENTRIES\n0\nITEM: BOX BOUNDS pp pp pp\n"
                     "0 1\n0 1\n0 1\nITEM: ENTRIES c_pair[1] c_pair[2]\n")
    monkeypatch.setattr(block_size, "CONTACT_SNAPSHOTS", 4500)
    assert block_size.auto_block("lammps", atoms, [str(empty)]) == 10
    assert block_size.auto_block("yade", None, None) == block_size.YADE_BLOCK


def test_convert_takes_the_default_block(tmp_path, one_shot, monkeypatch):
    """block=None cuts the series as the explicit block auto_block gives (the same archive,
    column order included), which equals the one-shot read."""
    from fabric.io import block_size

    monkeypatch.setattr(block_size, "CONTACT_SNAPSHOTS", 4500)  # 10 snapshots a block here
    default = _convert("lammps", tmp_path / "default.nc")
    explicit = _convert("lammps", tmp_path / "explicit.nc", block=10)
    with open_archive(default) as a, open_archive(explicit) as b:
        a, b = a.load(), b.load()
    a.attrs.pop("history"), b.attrs.pop("history")
    xr.testing.assert_identical(a, b)  # the column order differs at block=64: 404 of 463 columns
    _assert_same(default, one_shot["lammps"], gradient=True)
