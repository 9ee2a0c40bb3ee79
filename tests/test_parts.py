"""Parts archives (``fabric.io.parts``): a directory of single-file parts opened as one history.

Every joined history is compared with the single-file archive one writer makes of the same
snapshots, on the real LAMMPS and LIGGGHTS fixtures, bit for bit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import dask.array as da
import numpy as np
import pytest
import xarray as xr

from fabric import pipeline
from fabric.cli import main
from fabric.io import open_archive, read_lammps, read_liggghts, to_archive
from fabric.io.archive import ArchiveError
from fabric.io.parts import MANIFEST, commit_part, create, describe_part, pack

from . import raise_if_dask_computes

DATA = Path(__file__).parent / "data"
LMP, LIG = DATA / "lammps", DATA / "liggghts"
TIME = {"dt": 2e-6, "time_origin": 0.08}  # fixtures/README.md


N = 12  # snapshots of each series in these tests


def snapshots(ds):
    """Snapshot by snapshot, each with only its active contacts, in reverse (p, q) order: the
    order of first appearance then differs from the sorted one, and pairs come and go."""
    out = []
    for k in range(min(N, ds.sizes["time"])):
        snap = ds.isel(time=[k])
        out.append(snap.isel(contact=np.flatnonzero(snap["active"].values[0])[::-1]).load())
    return out


@pytest.fixture(scope="module")
def lammps():
    """The first 12 snapshots of the LAMMPS series, one dataset each."""
    files = [str(LMP / f"series/atoms_{160 * k}.dump.gz") for k in range(N)]
    return snapshots(read_lammps(files, [f.replace("atoms_", "pairs_") for f in files], **TIME))


@pytest.fixture(scope="module")
def walls():
    """LIGGGHTS with wall contacts: negative q, a static per-contact bool (q_is_wall)."""
    return snapshots(read_liggghts(str(LIG / "walls/atoms_*.dump.gz"), str(LIG / "walls/pairs_*.dump.gz"),
                                   dt=2e-6, wall_contacts=str(LIG / "walls/walls_*.dump.gz")))


@pytest.fixture(scope="module")
def single(lammps, tmp_path_factory):
    """The one-writer archive of the LAMMPS snapshots, loaded."""
    return loaded(to_archive(lammps, tmp_path_factory.mktemp("single") / "single.nc"))


def parts_archive(snaps, directory: Path, cuts, order=None) -> Path:
    """Parts cut at ``cuts``, each written by its own to_archive call and committed in ``order``."""
    ranges = list(zip(cuts[:-1], cuts[1:]))
    for k in order or range(len(ranges)):
        finished = to_archive(snaps[slice(*ranges[k])], directory.parent / f"worker-{k}.nc")
        commit_part(directory, finished)
        assert not finished.exists()  # moved in
    return directory


def loaded(path) -> xr.Dataset:
    with open_archive(path) as ds:
        ds = ds.load()
    ds.attrs.pop("history")
    return ds


def assert_bitwise(got: xr.Dataset, expected: xr.Dataset) -> None:
    xr.testing.assert_identical(got, expected)
    for name, var in expected.variables.items():
        assert got[name].dtype == var.dtype, name
        assert np.array_equal(got[name].values, var.values, equal_nan=var.dtype.kind == "f"), name


# ----------------------------------------------------------------------------- the joined history


@pytest.mark.parametrize(("fixture", "cuts", "order"), [
    ("lammps", [0, N], None),
    ("lammps", [0, 3, 4, 9, N], [2, 0, 3, 1]),  # a one-snapshot part; committed out of order
    ("walls", [0, 3, 4, N], [1, 2, 0]),
])
def test_open_equals_one_writer(fixture, cuts, order, request, tmp_path):
    snaps = request.getfixturevalue(fixture)
    expected = loaded(to_archive(snaps, tmp_path / "single.nc"))
    directory = parts_archive(snaps, tmp_path / "parts", cuts, order)
    got = loaded(directory)
    assert_bitwise(got, expected)
    # the test is not vacuous: contacts missing from parts were filled, columns were moved
    first = open_archive(directory / "part-000001.nc")
    assert first.sizes["contact"] < got.sizes["contact"] or len(cuts) == 2
    assert not np.array_equal(np.sort(got["p"].values), got["p"].values)
    first.close()


def test_open_is_lazy(lammps, single, tmp_path):
    directory = parts_archive(lammps, tmp_path / "parts", [0, 4, 8, N], [2, 0, 1])
    with raise_if_dask_computes():
        ds = open_archive(directory)
        selected = ds["force_normal"].isel(time=slice(2, 10), contact=slice(100, None)) * 2
    for name, var in ds.data_vars.items():
        assert isinstance(var.data, da.Array), name
    assert isinstance(selected.data, da.Array)
    np.testing.assert_array_equal(selected.values,
                                  single["force_normal"].isel(time=slice(2, 10), contact=slice(100, None)) * 2)
    assert ds.encoding["fabric_parts_format"] == 1 and len(ds.encoding["parts"]) == 3
    ds.close()


def test_chunks_argument_and_part_boundaries(lammps, single, tmp_path):
    directory = parts_archive(lammps, tmp_path / "parts", [0, 5, N])
    ds = open_archive(directory, chunks={"time": 4, "contact": 100})
    assert ds["normal"].chunks[0] == (4, 1, 4, 3)  # within each part
    assert set(ds["normal"].chunks[1][:-1]) == {100}
    assert_bitwise(ds.load().drop_attrs(deep=False).assign_attrs(
        {k: v for k, v in ds.attrs.items() if k != "history"}), single)


# ----------------------------------------------------------------------------- committing


def _state(directory: Path):
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def test_commit_refuses_what_does_not_fit(lammps, tmp_path):
    directory = parts_archive(lammps, tmp_path / "parts", [0, 4, 8], [1, 0])
    before = _state(directory)
    rest = lammps[8:]
    cases = {
        "overlap": (to_archive(lammps[6:10], tmp_path / "o.nc"),
                    r"o\.nc overlaps part .*part-000001\.nc: its times 0\.08192-0\.08288 s and that part's "
                    r"0\.08128-0\.08224\d* s intersect"),
        "codec": (to_archive(rest, tmp_path / "c.nc", compression="zlib"),
                  r"c\.nc does not fit the parts archive: it is compressed with zlib 4, .* with zstd 1"),
        "dt": (to_archive([s.assign_attrs(time_source="time_origin + step * dt (dt = 4e-06 s)") for s in rest],
                          tmp_path / "d.nc"), r"attribute 'time_source' \(the times \(dt and time origin\)\) differs"),
        "engine": (to_archive([s.assign_attrs(engine="LIGGGHTS") for s in rest], tmp_path / "e.nc"),
                   r"e\.nc does not fit .*'engine' \(the engine\) differs: .*part-00000\d\.nc has 'LAMMPS'"),
        "layout": (to_archive([s.drop_vars("torque_twisting") for s in rest], tmp_path / "l.nc"),
                   r"l\.nc does not fit .*variable 'torque_twisting' of .*part-00000\d\.nc is missing from it"),
        "static": (to_archive([s.assign_coords(i=["a", "b", "c"]) for s in rest], tmp_path / "s.nc"),
                   r"s\.nc does not fit .*static variable 'i' differ"),
    }
    for name, (file, message) in cases.items():
        with pytest.raises(ArchiveError, match=message):
            commit_part(directory, file)
        assert file.exists(), name  # not moved
        assert _state(directory) == before, name
    assert loaded(directory).sizes["time"] == 8


def test_a_writer_s_description_commits_as_reading_the_part_does(lammps, tmp_path):
    """commit_part(description=describe_part(file)) (what a conversion's worker returns, so that
    the committing process does not open each part) writes the manifest a read of the file
    writes; a description of the file before it was replaced is not used; a described misfit
    or overlap is refused as a read one is."""
    read, given = tmp_path / "read", tmp_path / "given"
    for directory, describe in ((read, False), (given, True)):
        for k, (a, b) in enumerate([(0, 4), (4, 8)]):
            file = to_archive(lammps[a:b], tmp_path / f"{directory.name}-{k}.nc")
            commit_part(directory, file, description=describe_part(file) if describe else None)
    assert (given / MANIFEST).read_text() == (read / MANIFEST).read_text()

    file = to_archive(lammps[8:10], tmp_path / "replaced.nc")
    stale = describe_part(file)
    to_archive(lammps[10:12], file)  # replaced (atomically: another file at that path)
    assert not stale.describes(file)
    commit_part(given, file, description=stale)
    expected = np.concatenate([s["time"].values for s in lammps[10:12]]).tolist()
    assert json.loads((given / MANIFEST).read_text())["parts"][-1]["time"] == expected  # the file's, not the stale

    before = _state(given)
    for file, message in ((to_archive([s.assign_attrs(engine="LIGGGHTS") for s in lammps[8:10]], tmp_path / "e.nc"),
                           r"e\.nc does not fit .*'engine' \(the engine\) differs"),
                          (to_archive(lammps[2:3], tmp_path / "o.nc"), r"o\.nc overlaps part .*part-000001\.nc")):
        description = describe_part(file)
        assert description.describes(file)
        with pytest.raises(ArchiveError, match=message):
            commit_part(given, file, description=description)
        assert file.exists()
    assert _state(given) == before


def test_a_killed_commit_or_worker_is_never_visible(lammps, tmp_path):
    directory = parts_archive(lammps, tmp_path / "parts", [0, 4])
    expected = loaded(directory)
    # a commit killed between moving the file in and rewriting the manifest
    stray = to_archive(lammps[4:8], tmp_path / "stray.nc")
    stray_bytes = stray.read_bytes()
    os.replace(stray, directory / "part-000002.nc")
    # a worker killed while writing its part in the directory: what it leaves, a partial file
    partial = directory / ".part-tmp-4242-0.nc"
    partial.write_bytes(stray_bytes[: len(stray_bytes) // 2])
    assert_bitwise(loaded(directory), expected)
    # the next commit numbers around the stray file and the history grows by its part only
    commit_part(directory, to_archive(lammps[4:8], tmp_path / "w.nc"))
    assert [p["file"] for p in json.loads((directory / MANIFEST).read_text())["parts"]] == [
        "part-000001.nc", "part-000003.nc"]
    assert loaded(directory).sizes["time"] == 8


def test_two_processes_commit_at_once(tmp_path):
    """Two real writers, each writing its range of a history and committing it as a part."""
    directory = create(tmp_path / "parts")
    script = textwrap.dedent("""
        import sys
        from fabric.io import to_archive
        from fabric.io.parts import commit_part
        from fabric.synthetic import random_contacts
        start, out, directory = int(sys.argv[1]), sys.argv[2], sys.argv[3]
        ds = random_contacts(8, 50, seed=3).isel(time=slice(start, start + 4))
        commit_part(directory, to_archive(ds, out))
    """)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    procs = [subprocess.Popen([sys.executable, "-c", script, str(start), str(tmp_path / f"w{start}.nc"),
                               str(directory)], env=env, stderr=subprocess.PIPE, text=True) for start in (4, 0)]
    for proc in procs:
        assert proc.wait(timeout=300) == 0, proc.stderr.read()
    from fabric.synthetic import random_contacts

    expected = loaded(to_archive(random_contacts(8, 50, seed=3), tmp_path / "single.nc"))
    assert_bitwise(loaded(directory), expected)


# ----------------------------------------------------------------------------- appending and packing


def test_to_archive_appends_a_part_without_copying(lammps, single, tmp_path):
    directory = parts_archive(lammps, tmp_path / "parts", [0, 4, 8, 10])
    before = {p.name: (p.stat().st_ino, p.read_bytes()) for p in directory.glob("part-*.nc")}
    # the whole series again: what parts 1-3 hold is skipped (by step), 10-11 is new
    to_archive(lammps, directory, mode="a")
    after = {p.name: (p.stat().st_ino, p.read_bytes()) for p in directory.glob("part-*.nc")}
    assert {k: after[k] for k in before} == before  # untouched, not copied
    assert len(after) == 4
    assert_bitwise(loaded(directory), single)
    with pytest.raises(ArchiveError, match="mode='w' would replace all its parts"):
        to_archive(lammps, directory)
    shifted = [s.assign_coords(time=s["time"] + 1e-3) for s in lammps]
    with pytest.raises(ArchiveError, match=r"step 0 is archived in .*part-000001\.nc at time 0\.08 s, but the "
                                           r"appended data put it at 0\.081 s: another dt or time origin"):
        to_archive(shifted, directory, mode="a")


def test_append_fills_gaps_between_parts(lammps, single, tmp_path):
    directory = parts_archive(lammps, tmp_path / "parts", [2, 5, 8, 10])
    to_archive(lammps, directory, mode="a")  # 0-1 and 10-11: two new parts
    assert len(json.loads((directory / MANIFEST).read_text())["parts"]) == 5
    assert_bitwise(loaded(directory), single)


def test_pack_is_identical_when_opened(lammps, tmp_path, capsys):
    directory = parts_archive(lammps, tmp_path / "parts", [0, 5, N], [1, 0])
    packed = pack(directory, tmp_path / "packed.nc")
    with open_archive(directory) as a, open_archive(packed) as b:
        xr.testing.assert_identical(a.load(), b.load())  # history included
    assert main(["pack", str(directory), "-o", str(tmp_path / "cli.nc")]) == 0
    with open_archive(directory) as a, open_archive(tmp_path / "cli.nc") as b:
        xr.testing.assert_identical(a.load(), b.load())
    assert main(["pack", str(directory), "-o", str(directory / "inside.nc")]) == 1
    assert "would be inside the parts archive" in capsys.readouterr().err
    assert main(["pack", str(tmp_path / "nothing"), "-o", str(tmp_path / "x.nc")]) == 1
    assert "no parts archive at " in capsys.readouterr().err


def test_pipeline_reads_a_parts_archive(lammps, tmp_path):
    directory = parts_archive(lammps, tmp_path / "parts", [0, 5, N], [1, 0])
    single = to_archive(lammps, tmp_path / "single.nc")
    # summarize decomposes on the fly: pipeline._layout, choose_chunks and open_archive on a directory
    # (decompose_archive takes the same path)
    a = loaded(pipeline.summarize(directory, tmp_path / "from-parts.nc", progress=False, memory_budget="8MiB"))
    b = loaded(pipeline.summarize(single, tmp_path / "from-single.nc", progress=False, memory_budget="8MiB"))
    assert a.attrs.pop("fabric_pipeline") == "summarize of parts"
    b.attrs.pop("fabric_pipeline")
    assert_bitwise(a, b)


def test_not_a_parts_archive(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "x.txt").write_text("mine")
    with pytest.raises(ArchiveError, match=r"d is a directory but not a parts archive \(it has no fabric-parts.json\)"):
        open_archive(tmp_path / "d")
    with pytest.raises(ArchiveError, match="is not empty .*x.txt.* and not a parts archive"):
        create(tmp_path / "d")
    create(tmp_path / "e")
    with pytest.raises(ArchiveError, match="a parts archive without parts yet"):
        open_archive(tmp_path / "e")
