"""One pass from dumps to archive and summary (issue 13), and cuts that do not matter (issue 12).

On the servo fixtures (``fixtures/README.md``: a box whose rate changes every few
snapshots) the LAMMPS cell rate without the log comes from box differences, so every cut
of the series (a block, a worker's range, an append) is a place where a one-sided
difference would show. Every comparison is bit for bit (``assert_identical``), after
ordering contacts by ``(p, q)`` where two conversions met the pairs in another order
(a one-shot read sorts them; blocks append them as they first appear).
"""

from __future__ import annotations

import gzip
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from fabric.cli import main
from fabric.io import iter_lammps, open_archive, read_lammps, read_yade, to_archive
from fabric.io.archive import ArchiveError
from fabric.io.convert import archived_snapshots, convert
from fabric.errors import CellRateWarning, DumpError, DumpWarning
from fabric.io.onepass import Job, Range, convert_range, listed, plan, write_range
from fabric.pipeline import summarize
from fabric.testing import assert_summaries_agree

DATA = Path(__file__).parent / "data"
SERVO = DATA / "lammps" / "servo"
COLUMNS = ["patom1", "patom2", "dist", "force", "fx", "fy", "fz", "p1", "p2", "p3", "p10", "p11", "p12"]
#: no log: the cell rate from box differences, which the servo makes change (warned: FabricWarning)
LAMMPS = {"keywords": COLUMNS, "dt": 2e-6}
ATOMS, PAIRS = str(SERVO / "atoms_*.dump.gz"), str(SERVO / "pairs_*.dump.gz")
YADE = str(DATA / "yade" / "servo" / "*.npz")
SUMMARY = {"threshold": 0.1}

pytestmark = pytest.mark.filterwarnings("ignore::fabric.checks.FabricWarning")


def _load(path, sort=True) -> xr.Dataset:
    """The file in memory without its history line (and the summary's name of its archive);
    contacts ordered by (p, q)."""
    with open_archive(path) as ds:
        ds = ds.load()
    ds.attrs.pop("history")
    ds.attrs.pop("fabric_pipeline", None)
    if sort and "contact" in ds.dims:
        ds = ds.isel(contact=np.lexsort((ds["q"].values, ds["p"].values)))
    return ds


def _by_step(pattern):
    files = Path(pattern).parent.glob(Path(pattern).name)
    return sorted(map(str, files), key=lambda f: int(Path(f).name.split("_")[1].split(".")[0]))


def _lammps(out, **kw):
    return convert("lammps", kw.pop("atoms", ATOMS), PAIRS, out, progress=False, **{**LAMMPS, **kw})


@pytest.fixture(scope="module")
def one_shot(tmp_path_factory):
    """The servo series read whole, then archived: the reference of every cut."""
    path = tmp_path_factory.mktemp("one-shot") / "one.nc"
    return _load(to_archive(read_lammps(ATOMS, PAIRS, **LAMMPS), path))


#: summary options beyond the defaults: a third motion, the ratio histogram
OPTIONS = {**SUMMARY, "motions": ["sliding", "rolling_3", "twisting"], "histograms": True}


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """One conversion of the whole series in blocks of 4, with its summary."""
    d = tmp_path_factory.mktemp("whole")
    _lammps(d / "a.nc", summary=d / "s.nc", summary_options=OPTIONS, block=4, workers=1)
    return d / "a.nc", d / "s.nc"


def test_the_rate_differs_at_a_cut_on_this_fixture(one_shot):
    """The premise: a one-sided difference at step 750 is not the central one (percents)."""
    rate = one_shot["cell_rate"].values[:, 0, 0]
    k = int(np.flatnonzero(one_shot["step"].values == 750)[0])
    box = read_lammps(_by_step(ATOMS)[:k + 1], PAIRS, **LAMMPS)["cell_rate"].values[-1, 0, 0]
    assert abs(box - rate[k]) > 1e-3 * abs(rate).max()


_summaries_agree = assert_summaries_agree


def test_two_parts_equal_one_conversion(tmp_path, one_shot, whole):
    """Issue 12: the first 6 snapshots, then --append of all 13: every variable of the
    archive bit-identical to one conversion (on main, cell_rate and velocity_q differed at
    the join's snapshot, by percents); the summary's join is replaced too."""
    out, summary = tmp_path / "parts.nc", tmp_path / "s.nc"
    _lammps(out, atoms=_by_step(ATOMS)[:6], block=4, summary=summary, summary_options=OPTIONS)
    _lammps(out, mode="a", block=4, summary=summary, summary_options=OPTIONS)
    expected = one_shot.copy()
    expected.attrs["source_atoms"] = _load(out).attrs["source_atoms"]  # the first call's files
    xr.testing.assert_identical(_load(out), expected)
    # blocks cut elsewhere sum other columns (NaN where inactive): the means round differently
    _summaries_agree(_load(summary), _load(whole[1]))


def test_a_summary_begun_on_append_covers_the_archive(tmp_path, one_shot, whole):
    """An archive without a summary, then --append with --summary: the series is read from
    its start for the summary (the archive skips what it holds), and the archive's join,
    reached on the way, is replaced before anything is appended to it."""
    out, summary = tmp_path / "a.nc", tmp_path / "s.nc"
    _lammps(out, atoms=_by_step(ATOMS)[:6], block=4)
    _lammps(out, mode="a", block=4, summary=summary, summary_options=OPTIONS)
    expected = one_shot.copy()
    expected.attrs["source_atoms"] = _load(out).attrs["source_atoms"]
    xr.testing.assert_identical(_load(out), expected)
    xr.testing.assert_identical(_load(summary), _load(whole[1]))


def test_blocks_and_workers_equal_one_shot(tmp_path, one_shot, whole):
    """Blocks of 4 (ranges cut between snapshots) in one process and in 2 worker processes:
    the same archive and summary, column order included, and the one-shot read's values."""
    two = _lammps(tmp_path / "two.nc", block=4, workers=2, summary=tmp_path / "s2.nc", summary_options=OPTIONS)
    xr.testing.assert_identical(_load(two, sort=False), _load(whole[0], sort=False))
    xr.testing.assert_identical(_load(tmp_path / "s2.nc"), _load(whole[1]))
    xr.testing.assert_identical(_load(whole[0]), one_shot)


def test_summary_equals_fabric_summarize_of_the_archive(tmp_path, whole):
    archive, summary = whole
    summarize(archive, tmp_path / "ref.nc", progress=False, **OPTIONS)
    _summaries_agree(_load(summary), _load(tmp_path / "ref.nc"))
    assert _load(summary)["mean_twisting"].notnull().any() and "ratio_fraction" in _load(summary)


def test_yade_ranges_on_a_dask_cluster(tmp_path, dask_client):
    """YADE (every value per snapshot): ranges of 3 on a dask.distributed LocalCluster (the
    session's, tests/conftest.py: two worker processes) equal the one-shot read; the
    summary has a row per snapshot."""
    out = convert("yade", YADE, out=tmp_path / "y.nc", summary=tmp_path / "s.nc", summary_options=SUMMARY,
                  block=3, scheduler=dask_client, progress=False)
    expected = _load(to_archive(read_yade(YADE), tmp_path / "one.nc"))
    xr.testing.assert_identical(_load(out), expected)
    summary = _load(tmp_path / "s.nc")
    np.testing.assert_array_equal(summary["time"].values, expected["time"].values)
    np.testing.assert_allclose(summary["fraction"].sum("motion").values, 1.0, rtol=1e-15)


def test_write_range_writes_one_complete_part(tmp_path, one_shot):
    """The seam of an archive of parts: one range, one single-file archive (and summary),
    holding exactly the range's snapshots with the values of the whole series' read."""
    job = Job("lammps", (ATOMS, PAIRS), LAMMPS, block=4, summary=SUMMARY)
    ranges = plan(job)
    assert [r.start for r in ranges] == [0, 600, 1200, 1800] and ranges[-1].stop is None
    part, part_summary = write_range(job, ranges[1], tmp_path / "part1.nc", tmp_path / "part1-summary.nc")
    got = _load(part)
    steps = got["step"].values
    assert steps.tolist() == [600, 750, 900, 1050]
    expected = one_shot.isel(time=np.isin(one_shot["step"].values, steps))
    expected = expected.isel(contact=np.flatnonzero(expected["active"].values.any(axis=0)))
    xr.testing.assert_identical(got, expected)
    assert _load(part_summary)["step"].values.tolist() == steps.tolist()
    # the range's first and last snapshots have central differences: not those of a read of the range alone
    alone = read_lammps([f for f in _by_step(ATOMS) if int(Path(f).name.split("_")[1].split(".")[0]) in steps],
                        PAIRS, **LAMMPS)
    assert not np.array_equal(alone["cell_rate"].values[[0, -1]], got["cell_rate"].values[[0, -1]])


def test_a_range_returns_its_warnings():
    result = convert_range(Job("lammps", (ATOMS, PAIRS), LAMMPS, block=13), Range(None, None))
    assert any("rate was not constant" in c.message for c in result.caught)
    assert [b.sizes["time"] for b in result.blocks] == [13]


@pytest.fixture(scope="module")
def truncated(tmp_path_factory):
    """The servo series without its log and with its last atoms file cut mid-snapshot: a
    DumpWarning beside the cell rate's warnings."""
    d = tmp_path_factory.mktemp("truncated")
    for f in [*SERVO.glob("atoms_*.dump.gz"), *SERVO.glob("pairs_*.dump.gz")]:
        shutil.copy(f, d / f.name)
    lines = gzip.open(SERVO / "atoms_1800.dump.gz", "rt").read().splitlines(keepends=True)
    with gzip.open(d / "atoms_1800.dump.gz", "wt") as out:
        out.writelines(lines[:len(lines) // 2])
    return str(d / "atoms_*.dump.gz"), str(d / "pairs_*.dump.gz")


def _caught(run):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        value = run()
    return value, [w.message for w in caught]


@pytest.fixture(scope="module")
def range_warnings(truncated):
    """What the conversion of ``truncated`` in blocks of 2 must show, found once (the same for
    every way of running it): each range's CellRateWarning (the range read alone, in one
    block), the other warnings of the listing and the ranges in order, and the whole read's
    CellRateWarning."""
    atoms, pairs = truncated
    job = Job("lammps", (atoms, pairs), LAMMPS, block=2)
    listed_job, listing_warnings = _caught(lambda: listed(job))
    ranges = plan(listed_job)
    assert len(ranges) == 7
    per_range, others = [], [(type(w), str(w)) for w in listing_warnings]
    for rng in ranges:
        _, got = _caught(lambda: list(iter_lammps(atoms, pairs, block=100, start_step=rng.start,
                                                  stop_step=rng.stop, **LAMMPS)))
        per_range += [w for w in got if isinstance(w, CellRateWarning)]  # one block: one warning at most
        others += [(c.category, c.message) for c in convert_range(listed_job, rng).caught if c.warning is None]
    _, whole_read = _caught(lambda: read_lammps(atoms, pairs, **LAMMPS))
    [whole_rate] = [w for w in whole_read if isinstance(w, CellRateWarning)]
    return per_range, others, whole_rate


@pytest.mark.parametrize("workers", [1, 2, "dask"])
def test_a_conversion_shows_the_cell_rate_warning_once(tmp_path, truncated, range_warnings, workers, request):
    """Seven ranges of blocks of 2, each warning of its own differenced rate: the conversion
    (in this process, 2 worker processes, the session's dask.distributed cluster) shows one
    CellRateWarning, whose bound is the largest of the ranges' (each range read alone, in
    one block, gives its own), which is the whole series' read's; the other warnings are
    those the listing and the ranges raise, in order, as before."""
    atoms, pairs = truncated
    per_range, others, whole_rate = range_warnings
    where = {"scheduler": request.getfixturevalue("dask_client")} if workers == "dask" else {"workers": workers}

    _, shown = _caught(lambda: convert("lammps", atoms, pairs, tmp_path / "a.nc", progress=False, block=2,
                                        **where, **LAMMPS))
    [rate] = [w for w in shown if isinstance(w, CellRateWarning)]
    assert len(per_range) == 6  # the last range (step 1800, truncated) holds no snapshot
    worst = max(per_range, key=lambda w: w.jump)
    assert rate.jump == worst.jump == whole_rate.jump  # bit for bit: the same three snapshots' differences
    assert (rate.time, rate.component) == (worst.time, worst.component) == (whole_rate.time, whole_rate.component)
    assert rate.count == 6  # the blocks that warned, one per range
    assert f"up to {worst.jump:.3g} m/s at time {worst.time!r} s" in str(rate)
    assert [(type(w), str(w)) for w in shown if not isinstance(w, CellRateWarning)] == others
    assert [t for t, _ in others] == [DumpWarning] * 2 and "step 1800" in others[0][1]


def test_a_cell_rate_warning_pickles_and_merges():
    """It crosses processes with its numbers; the merge keeps the first of the largest bounds."""
    import pickle

    a = CellRateWarning("a", (0, 0), 2.0, 0.1, 4.0)
    b = CellRateWarning("b", (1, 1), 3.0, 0.2, 5.0, count=2)
    c = CellRateWarning("c", (2, 2), 3.0, 0.3, 10.0)
    again = pickle.loads(pickle.dumps(b))
    assert type(again) is CellRateWarning and str(again) == str(b) and vars(again) == vars(b)
    merged = CellRateWarning.merge([a, b, c])
    assert (merged.source, merged.component, merged.jump, merged.time, merged.scale, merged.count) == \
        ("b", (1, 1), 3.0, 0.2, 10.0, 4)
    assert "the worst of 4 blocks" in str(merged) and "blocks" not in str(a)
    assert CellRateWarning.merge([a]) is a


def test_an_aligned_plan_resumes_on_the_whole_series_ranges():
    """``plan(job, start, aligned=True)`` (a --parts resume): the whole series' ranges from the
    one holding ``start``, not ranges counted from ``start`` (which cut the series elsewhere)."""
    job = listed(Job("lammps", (ATOMS, PAIRS), LAMMPS, block=4))
    whole = plan(job)
    assert [r.start for r in whole] == [0, 600, 1200, 1800]
    assert plan(job, 750, aligned=True) == whole[1:]
    assert plan(job, 600, aligned=True) == whole[1:]
    assert [r.start for r in plan(job, 750)] == [750, 1350]


def test_a_listed_series_reads_as_its_patterns():
    """``listed`` lists the dump series once for the whole conversion (each range globbed and
    stat-ed the whole series again: quadratic in its length); the listed job is picklable (it
    goes to the workers), plans the same ranges and reads the same blocks, bit for bit."""
    import pickle

    job = Job("lammps", (ATOMS, PAIRS), LAMMPS, block=4)
    once = listed(job)
    assert [list(s.files) for s in once.sources] == [sorted(_by_step(ATOMS)), sorted(_by_step(PAIRS))]
    assert pickle.loads(pickle.dumps(once)) == once and listed(once) == once
    ranges = plan(job)
    assert plan(once) == ranges
    for rng in ranges[1:3]:
        a, b = convert_range(job, rng), convert_range(once, rng)
        assert a.files == b.files and len(a.blocks) == len(b.blocks) > 0
        for x, y in zip(a.blocks, b.blocks):
            xr.testing.assert_identical(x, y)


def test_cli_one_pass_and_summary_alone(tmp_path, capsys, whole):
    argv = ["convert", "lammps", "--atoms", ATOMS, "--contacts", PAIRS, "--keywords", ",".join(COLUMNS),
            "--dt", "2e-6", "--block", "4", "--workers", "1", "--threshold", "0.1", "--histograms",
            "--motions", "sliding,rolling_3", "twisting"]
    assert main(argv + ["--summary", str(tmp_path / "alone.nc"), "--no-archive"]) == 0
    err = capsys.readouterr().err
    assert f"{tmp_path / 'alone.nc'}: 13 new snapshots; 13 snapshots summarised" in err
    assert "1 worker" not in err and "in one process" in err
    assert err.count("cell_rate estimated from differences") == 1  # 3 of the 4 blocks warned (the last holds step 1800 alone): one line
    assert "the worst of 3 blocks read that warned" in err
    expected = _load(whole[1])
    xr.testing.assert_identical(_load(tmp_path / "alone.nc"), expected)  # the Python call's, with an archive
    assert main(argv + ["--no-archive", "-o", str(tmp_path / "x.nc")]) == 2
    assert "--no-archive writes the --summary alone: give --summary and no -o" in capsys.readouterr().err
    assert main(argv) == 2
    assert "-o OUT.nc is required (or --summary SUMMARY.nc --no-archive)" in capsys.readouterr().err
    assert not (tmp_path / "x.nc").exists()


def test_errors_before_parsing(tmp_path):
    with pytest.raises(ValueError, match="out= is required: the archive to write \\(or summary="):
        convert("lammps", ATOMS, PAIRS, None, **LAMMPS)
    with pytest.raises(ValueError, match="the archive and the summary are one file"):
        convert("lammps", ATOMS, PAIRS, tmp_path / "a.nc", summary=tmp_path / "a.nc", **LAMMPS)
    with pytest.raises(ValueError, match="unknown motions \\['slipping'\\]"):
        convert("lammps", ATOMS, PAIRS, tmp_path / "a.nc", summary=tmp_path / "s.nc",
                summary_options={"motions": ["slipping"]}, **LAMMPS)
    with pytest.raises(ValueError, match="increments=True classifies differences between snapshots"):
        convert("lammps", ATOMS, PAIRS, tmp_path / "a.nc", summary=tmp_path / "s.nc",
                summary_options={"increments": True}, **LAMMPS)
    with pytest.raises(ValueError, match="time=<function .*> cannot be sent to the worker processes .*workers=1"):
        convert("lammps", ATOMS, PAIRS, tmp_path / "a.nc", workers=2, block=4, keywords=COLUMNS,
                time=lambda step: 2e-6 * step)
    with pytest.raises(ValueError, match="workers must be at least 1, not 0"):
        convert("lammps", ATOMS, PAIRS, tmp_path / "a.nc", workers=0, **LAMMPS)
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- parts archives


def test_workers_write_their_own_parts(tmp_path, whole, capsys):
    """--parts with 2 workers: each worker compresses and writes its ranges as parts
    (blocks of 4: 4 parts), committed in order; opened, the directory is the single-file
    archive of the same blocks bit for bit, column order included, and so is its pack;
    the summary is the same as the single file's; the report counts the bytes read."""
    out, summary = tmp_path / "history", tmp_path / "s.nc"
    _lammps(out, parts=True, block=4, workers=2, summary=summary, summary_options=OPTIONS, report=True)
    n_bytes = sum(f.stat().st_size for f in SERVO.glob("*_*.dump.gz"))
    assert f"fabric convert: {n_bytes / 1e6:.1f} MB read in " in capsys.readouterr().err  # (0.0 MB on main)
    assert sorted(p.name for p in out.glob("part-*.nc")) == [f"part-{k:06d}.nc" for k in (1, 2, 3, 4)]
    assert not list((out / ".staging").iterdir())  # every range committed, nothing left behind
    expected = _load(whole[0], sort=False)
    xr.testing.assert_identical(_load(out, sort=False), expected)
    assert main(["pack", str(out), "-o", str(tmp_path / "packed.nc")]) == 0
    xr.testing.assert_identical(_load(tmp_path / "packed.nc", sort=False), expected)
    xr.testing.assert_identical(_load(summary), _load(whole[1]))


def test_two_parts_into_a_parts_archive_equal_one_conversion(tmp_path, one_shot, whole):
    """The first 6 snapshots as parts, then --append of all 13 on 2 workers: the join's
    snapshot (the first call's last, one-sided rate) is replaced in its part, so the
    archive equals one conversion in every variable (without the replacement cell_rate
    and velocity_q differ there by 6.6e-5 of their scale), and so does the summary."""
    out, summary = tmp_path / "history", tmp_path / "s.nc"
    _lammps(out, atoms=_by_step(ATOMS)[:6], parts=True, block=4, summary=summary, summary_options=OPTIONS)
    _lammps(out, mode="a", block=4, workers=2, summary=summary, summary_options=OPTIONS)  # a parts archive stays one
    expected = one_shot.copy()
    expected.attrs["source_atoms"] = _load(out).attrs["source_atoms"]  # the first call's files
    xr.testing.assert_identical(_load(out), expected)
    _summaries_agree(_load(summary), _load(whole[1]))


def test_a_parts_archive_is_written_into_a_new_directory(tmp_path, whole):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "notes.txt").write_text("mine")
    with pytest.raises(ArchiveError, match=r"taken exists: a parts archive is written into a new or empty directory"):
        _lammps(tmp_path / "taken", parts=True)
    assert (tmp_path / "taken" / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in (tmp_path / "taken").iterdir()) == ["notes.txt"]


def test_a_parts_conversion_stopped_between_a_part_and_the_summary_resumes_bit_for_bit(tmp_path):
    """The summary of a parts conversion is appended on the checkpoint schedule, each range's
    part as it comes: a conversion stopped between them leaves the archive ahead of its summary
    (here a damaged file stops it, for real, in the range reading it). Repaired, --append reads
    from the summary's end in the uninterrupted run's ranges (parts already archived left out):
    archive and summary equal the uninterrupted run's bit for bit, column order included."""
    series = tmp_path / "series"
    series.mkdir()
    for f in SERVO.glob("*_*.dump.gz"):
        shutil.copy(f, series)
    damaged = series / "pairs_1200.dump.gz"  # the 9th snapshot: read by the 4th range (its halo) and the 5th
    good = damaged.read_bytes()
    lines = gzip.decompress(good).decode().split("\n")
    lines[10] = lines[10].replace(" ", " x", 1)
    damaged.write_bytes(gzip.compress("\n".join(lines).encode()))
    options = dict(parts=True, block=2, checkpoint=3, workers=1, summary_options=OPTIONS, progress=False, **LAMMPS)
    atoms, pairs = str(series / "atoms_*.dump.gz"), str(series / "pairs_*.dump.gz")
    out, summary = tmp_path / "a.d", tmp_path / "s.nc"
    with pytest.raises(DumpError, match=r"pairs_1200\.dump\.gz:11: column 'c_prl\[2\]' holds 'x121'"):
        convert("lammps", atoms, pairs, out, summary=summary, **options)
    steps = _by_step(ATOMS)
    held = [int(Path(f).name.split("_")[1].split(".")[0]) for f in steps]
    assert archived_snapshots(out)["step"].tolist() == held[:6]  # three ranges of 2 committed as parts
    assert archived_snapshots(summary)["step"].tolist() == held[:4]  # the summary at its checkpoint (4 >= 3)
    damaged.write_bytes(good)
    convert("lammps", atoms, pairs, out, summary=summary, mode="a", **options)
    clean = tmp_path / "clean"
    clean.mkdir()
    convert("lammps", atoms, pairs, clean / "a.d", summary=clean / "s.nc", **options)
    for got, expected in ((out, clean / "a.d"), (summary, clean / "s.nc")):
        got, expected = _load(got, sort=False), _load(expected, sort=False)
        xr.testing.assert_identical(got, expected)
        for name, var in expected.variables.items():
            if var.dtype.kind == "f":  # (assert_identical takes -0.0 for 0.0)
                np.testing.assert_array_equal(got[name].values.view(np.uint64), var.values.view(np.uint64), name)
