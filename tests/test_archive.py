"""The streaming netCDF archive: round trips, contact growth, appends, crash safety, laziness."""

from __future__ import annotations

import signal
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import dask
import dask.array as da
import netCDF4
import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fabric.io.archive import DEFAULT_CHUNKS, FORMAT_VERSION, ArchiveError, open_archive, to_archive
from fabric.schema import VARIABLES
from fabric.synthetic import random_contacts

from . import raise_if_dask_computes

SMALL = {"time": 2, "contact": 4}  # several chunks along both dims in small tests


def history(n_time=5, n_contact=7, **kw) -> xr.Dataset:
    """A contract dataset whose every variable already carries its schema attrs."""
    ds = random_contacts(n_time, n_contact, **kw)
    ds["active"].attrs.update(VARIABLES["active"].attrs())
    return ds


def without_global(ds: xr.Dataset) -> xr.Dataset:
    """The archive adds Conventions and history; drop them to compare with the source."""
    return ds.drop_attrs(deep=False).assign_attrs(
        {k: v for k, v in ds.attrs.items() if k not in ("Conventions", "history")}
    )


def assert_same(actual: xr.Dataset, expected: xr.Dataset) -> None:
    """assert_identical, plus dtypes (assert_identical compares values only)."""
    xr.testing.assert_identical(without_global(actual), expected)
    for name, var in expected.variables.items():
        assert actual[name].dtype == var.dtype, name


def roundtrip(source, path, **kw) -> xr.Dataset:
    return open_archive(to_archive(source, path, **kw)).load()


# --------------------------------------------------------------------------------------
# Round trips and the file's layout
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("chunked", [False, True], ids=["numpy", "dask"])
@pytest.mark.parametrize("planar", [False, True], ids=["3d", "2d"])
def test_roundtrip_identical(tmp_path, chunked, planar):
    ds = history(planar=planar, overlap_fraction=0.01)
    ds["active"][1, 2] = False
    for name in ds.data_vars:
        if name != "active":
            ds[name][1, 2] = np.nan
    ds = ds.assign_coords(step=("time", np.arange(5) * 100))
    ds.attrs.update(engine="LIGGGHTS", engine_version="3.8.0", note="kept")
    source = ds.chunk({"time": 3, "contact": 4}) if chunked else ds
    out = roundtrip(source, tmp_path / "a.nc", chunks=SMALL)
    expected = ds.assign_attrs(source="LIGGGHTS 3.8.0")
    assert_same(out, expected)
    assert bool(out["active"][1, 2]) is False and np.isnan(out["normal"][1, 2]).all()


def test_roundtrip_float32_and_ints(tmp_path):
    ds = history(dtype="float32")
    ds["flag"] = (("time", "contact"), np.arange(35, dtype="int32").reshape(5, 7), {"units": "1"})
    ds["stress"] = (("time", "i", "j"), np.ones((5, 3, 3)), {"units": "Pa"})
    ds = ds.assign_coords(j=["x", "y", "z"], box=(("i", "j"), np.eye(3)))
    assert_same(roundtrip(ds, tmp_path / "a.nc"), ds)


def test_particle_variables_roundtrip(tmp_path):
    ds = history()
    rng = np.random.default_rng(0)
    ds = ds.assign_coords(particle=np.arange(20, 40))
    ds["position"] = (("time", "particle", "i"), rng.normal(size=(5, 20, 3)), VARIABLES["position"].attrs())
    ds["radius"] = (("time", "particle"), rng.uniform(size=(5, 20)), VARIABLES["radius"].attrs())
    out = roundtrip(ds, tmp_path / "a.nc", chunks={"time": 2, "particle": 8})
    assert_same(out, ds)


def test_file_layout_and_cf_attributes(tmp_path):
    ds = history(n_time=40, n_contact=600)
    ds.attrs["history"] = "made by hand"
    path = to_archive(ds, tmp_path / "a.nc")
    with netCDF4.Dataset(path) as nc:
        assert nc.dimensions["time"].isunlimited() and nc.dimensions["contact"].isunlimited()
        assert nc.Conventions == "CF-1.10" and nc.fabric_archive_format == FORMAT_VERSION == 2
        lines = nc.history.splitlines()
        assert lines[0] == "made by hand"
        assert "fabric.io.to_archive(mode='w') wrote 40 snapshots" in lines[1]
        assert lines[1][:4].isdigit() and "granular-fabric" in lines[1]
        for name in ds.data_vars:  # the default codec: zstd 1, no shuffle (benchmarks/results/codec.md)
            filters = nc[name].filters()
            assert filters["zstd"] and not filters["zlib"] and not filters["shuffle"], name
            assert filters["complevel"] == 1, name
        assert nc["normal"].chunking() == [DEFAULT_CHUNKS["time"], DEFAULT_CHUNKS["contact"], 3]
        assert nc["radius_p"].chunking() == [DEFAULT_CHUNKS["time"], DEFAULT_CHUNKS["contact"]]
        assert nc["normal"].coordinates == "p q"


def test_few_contacts_get_narrow_chunks(tmp_path):
    path = to_archive(history(n_contact=20), tmp_path / "a.nc")
    with netCDF4.Dataset(path) as nc:
        assert nc["normal"].chunking() == [DEFAULT_CHUNKS["time"], 32, 3]


def test_missing_units_come_from_the_schema(tmp_path):
    ds = random_contacts(3, 4)
    ds["normal"].attrs = {}
    ds["velocity_p"].attrs = {"units": "mm s-1"}  # the data's own units win
    out = open_archive(to_archive(ds, tmp_path / "a.nc"))
    assert out["normal"].attrs == {"units": "1", "long_name": VARIABLES["normal"].long_name}
    assert out["active"].attrs["long_name"] == VARIABLES["active"].long_name
    assert out["velocity_p"].attrs["units"] == "mm s-1"


def test_write_replaces_an_existing_archive(tmp_path):
    path = tmp_path / "a.nc"
    to_archive(history(n_contact=3), path)
    ds = history(n_contact=9, seed=4)
    assert_same(roundtrip(ds, path), ds)
    assert [p.name for p in tmp_path.iterdir()] == ["a.nc"]  # no temporaries left


# --------------------------------------------------------------------------------------
# Snapshots: contacts appear, separate and touch again
# --------------------------------------------------------------------------------------


def growing_snapshots():
    """Snapshots with changing contact sets, and the dataset they make (by (p, q))."""
    ds = history(n_time=5, n_contact=6)
    members = [[0, 1], [1, 2], [2, 0, 3], [4, 1], [5, 0, 2]]  # 0 separates, touches again
    snaps = [ds.isel(time=[t] if t % 2 else t, contact=c) for t, c in enumerate(members)]
    order = [0, 1, 2, 3, 4, 5]  # columns in order of first appearance
    expected = ds.isel(contact=order).copy(deep=True)
    for t, c in enumerate(members):
        absent = [k for k in order if k not in c]
        for name in expected.data_vars:
            fill = False if name == "active" else np.nan
            expected[name][dict(time=t, contact=absent)] = fill
    return snaps, expected


def test_snapshots_with_growing_contacts(tmp_path):
    snaps, expected = growing_snapshots()
    out = roundtrip(iter(snaps), tmp_path / "a.nc", chunks=SMALL)
    assert_same(out, expected)


def test_snapshots_reordered_contacts_find_their_columns(tmp_path):
    ds = history(n_time=2, n_contact=5)
    snaps = [ds.isel(time=[0]), ds.isel(time=[1], contact=[4, 3, 2, 1, 0])]
    assert_same(roundtrip(snaps, tmp_path / "a.nc"), ds)


def test_dataset_without_time_dim_is_one_snapshot(tmp_path):
    ds = history(n_time=1)
    out = roundtrip(ds.isel(time=0), tmp_path / "a.nc")
    assert_same(out, ds)


def blocks_across_chunks(sizes, seed=0):
    """Blocks of ``sizes`` snapshots holding, in turn, half the pairs in a random order, all
    in a random order, all in the archive's column order (written without a scatter) and
    none; and the history they make: columns in order of first appearance, the file's fill
    (NaN, False, netCDF's int fill) where a pair is absent from its block."""
    rng = np.random.default_rng(seed)
    n_time, n_contact = sum(sizes), 9
    ds = history(n_time=n_time, n_contact=n_contact, seed=seed)
    ds = ds.assign_coords(step=("time", 10 * np.arange(n_time) + 5))
    ds["n_hits"] = (("time", "contact"), rng.integers(0, 50, (n_time, n_contact)).astype("i4"))
    ds["pressure"] = ("time", rng.normal(size=n_time))
    starts = np.cumsum([0, *sizes])
    members, order = [], []  # order: the archive's columns so far
    for k in range(len(sizes)):
        shuffled = rng.permutation(n_contact).tolist()
        m = [shuffled[: 1 + n_contact // 2], shuffled, list(dict.fromkeys(order + shuffled)), []][k % 4]
        members.append(np.array(m, int))
        order = list(dict.fromkeys(order + m))
    blocks = [ds.isel(time=slice(a, b), contact=m) for a, b, m in zip(starts[:-1], starts[1:], members)]
    expected = ds.isel(contact=order).copy(deep=True)
    fills = {"active": False, "n_hits": netCDF4.default_fillvals["i4"]}
    for a, b, m in zip(starts[:-1], starts[1:], members):
        absent = [k for k, c in enumerate(order) if c not in set(m.tolist())]
        for name, var in expected.data_vars.items():
            if "contact" in var.dims:
                var[dict(time=slice(a, b), contact=absent)] = fills.get(name, np.nan)
    return blocks, expected


@pytest.mark.parametrize("sizes", [(5, 7, 16, 33, 3), (1, 3, 8, 2, 13)], ids=str)
@pytest.mark.parametrize("calls", [1, 2], ids=["one_call", "appended"])
def test_blocks_misaligned_with_the_time_chunks(tmp_path, sizes, calls):
    """Blocks that start and end inside time chunks, span several, carry other contacts in
    another order, and come in one call or in appends: the file holds what a write of the
    whole history at once holds, value for value (bits: NaN and fill placement) and dtype."""
    blocks, expected = blocks_across_chunks(sizes)
    chunks = {"time": 4, "contact": 4}
    path = tmp_path / "blocks.nc"
    for k, run in enumerate(np.array_split(np.arange(len(blocks)), calls)):
        to_archive(iter([blocks[i] for i in run]), path, mode="a" if k else "w", chunks=chunks)
    whole = to_archive(expected, tmp_path / "whole.nc", chunks=chunks)
    with open_archive(path) as got, open_archive(whole) as want:
        got, want = got.load(), want.load()
    assert len(got.attrs["history"].splitlines()) == calls
    assert_same(got, expected)
    for name, var in want.variables.items():
        assert got[name].dtype == var.dtype and got[name].dims == var.dims, name
        if var.dtype.kind != "U":
            assert got[name].values.tobytes() == var.values.tobytes(), name
    assert (expected["n_hits"] == netCDF4.default_fillvals["i4"]).any()  # absent pairs exercised
    assert np.isnan(expected["normal"]).any() and not expected["active"].all()


# --------------------------------------------------------------------------------------
# Appending and resuming
# --------------------------------------------------------------------------------------


def test_append_equals_one_write(tmp_path):
    snaps, expected = growing_snapshots()
    path = to_archive(snaps[:2], tmp_path / "a.nc", chunks=SMALL)
    to_archive(snaps[2:3], path, mode="a")
    to_archive(iter(snaps[3:]), path, mode="a")
    out = open_archive(path).load()
    assert_same(out, expected)
    assert len(out.attrs["history"].splitlines()) == 3
    assert out["normal"].encoding["chunksizes"] == (2, 4, 3)  # the archive keeps its chunking


def test_append_a_dask_dataset(tmp_path):
    ds = history(n_time=9)
    path = to_archive(ds.isel(time=slice(0, 3)), tmp_path / "a.nc", chunks=SMALL)
    to_archive(ds.isel(time=slice(3, None)).chunk({"time": 2}), path, mode="a")
    assert_same(open_archive(path).load(), ds)


def test_append_creates_a_missing_archive(tmp_path):
    ds = history()
    assert_same(roundtrip(ds, tmp_path / "a.nc", mode="a"), ds)


def test_resume_skips_times_already_archived(tmp_path):
    ds = history(n_time=6)
    path = to_archive(ds.isel(time=slice(0, 4)), tmp_path / "a.nc", chunks=SMALL)
    to_archive((ds.isel(time=[k]) for k in range(2, 6)), path, mode="a")
    assert_same(open_archive(path).load(), ds)
    before = path.stat().st_mtime_ns
    to_archive(ds, path, mode="a")  # nothing new: the file is left alone
    assert path.stat().st_mtime_ns == before


def test_append_global_attrs(tmp_path):
    ds = history()
    path = to_archive(ds.isel(time=[0]), tmp_path / "a.nc", attrs={"title": "shear"})
    later = ds.isel(time=[1]).assign_attrs(engine="YADE")
    to_archive(later, path, mode="a", attrs={"comment": "second run"})
    attrs = open_archive(path).attrs
    assert attrs["title"] == "shear" and attrs["comment"] == "second run"
    assert attrs["engine"] == "YADE"


# --------------------------------------------------------------------------------------
# Clear errors
# --------------------------------------------------------------------------------------


def test_missing_directory(tmp_path):
    missing = tmp_path / "nope"
    with pytest.raises(FileNotFoundError, match=f"directory {missing} does not exist"):
        to_archive(history(), missing / "a.nc")


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda d: d.drop_vars("spin_p"), "'spin_p' is in the archive but missing"),
        (lambda d: d.assign(extra=d.radius_p * 2), "'extra' of the appended data is not in the archive"),
        (lambda d: d.assign(normal=d.normal.astype("float32")), "'normal': expected dtype float64, found float32"),
        (lambda d: d.assign(radius_p=d.radius_p.expand_dims(i=["x"], axis=-1)),
         r"'radius_p': expected dims \('time', 'contact'\), found \('time', 'contact', 'i'\)"),
        (lambda d: d.isel(i=[0, 1]), "dim 'i': expected size 3, found 2"),
        (lambda d: d.assign_coords(i=["a", "b", "c"]), "static variable 'i' differs"),
        (lambda d: d.assign_coords(p=d.p.astype("int32")), "'p': expected dtype int64, found int32"),
        (lambda d: d.drop_vars(["p", "q"]), "coordinates 'p' and 'q'"),
    ],
    ids=["missing", "extra", "dtype", "dims", "size", "static", "coord-dtype", "identity"],
)
def test_append_mismatch(tmp_path, change, match):
    ds = history(n_time=4)
    path = to_archive(ds.isel(time=slice(0, 2)), tmp_path / "a.nc")
    before = open_archive(path).load()
    with pytest.raises(ArchiveError, match=match):
        to_archive(change(ds.isel(time=slice(2, 4))), path, mode="a")
    assert_same(open_archive(path).load(), without_global(before))
    assert [p.name for p in tmp_path.iterdir()] == ["a.nc"]


def test_append_fixed_dim_size_mismatch(tmp_path):
    ds = history().assign_coords(particle=np.arange(4))
    ds["radius"] = (("time", "particle"), np.ones((5, 4)))
    path = to_archive(ds.isel(time=[0]), tmp_path / "a.nc")
    with pytest.raises(ArchiveError, match="dim 'particle': expected size 4, found 2"):
        to_archive(ds.isel(time=[1], particle=[0, 1]), path, mode="a")


def test_non_monotonic_time(tmp_path):
    ds = history(n_time=5)
    path = to_archive(ds.isel(time=slice(0, 3)), tmp_path / "a.nc")
    earlier = ds.isel(time=[3]).assign_coords(time=[1.5])
    with pytest.raises(ArchiveError, match="1.5 is earlier than the archive's last time 2.0"):
        to_archive(earlier, path, mode="a")
    with pytest.raises(ArchiveError, match="times must increase"):
        to_archive([ds.isel(time=[4]), ds.isel(time=[3])], path, mode="a")
    with pytest.raises(ArchiveError, match="times must increase"):
        to_archive(ds.isel(time=[1, 0]), tmp_path / "b.nc")
    assert open_archive(path).sizes["time"] == 3


def test_not_an_archive(tmp_path):
    plain = tmp_path / "plain.nc"
    history().to_netcdf(plain, engine="netcdf4")
    text = tmp_path / "notes.nc"
    text.write_text("not netCDF")
    expected = "expected a netCDF4 file written by fabric.io.to_archive"
    for path in (plain, text):
        with pytest.raises(ArchiveError, match=f"{path} is not a fabric archive: {expected}"):
            open_archive(path)
    with pytest.raises(ArchiveError, match="found global attributes"):
        open_archive(plain)
    with pytest.raises(ArchiveError, match=f"{plain} is not a fabric archive"):
        to_archive(history(), plain, mode="a")
    with pytest.raises(FileNotFoundError, match="no archive at"):
        open_archive(tmp_path / "missing.nc")


def test_bad_inputs(tmp_path):
    with pytest.raises(ArchiveError, match="the source is empty"):
        to_archive([], tmp_path / "a.nc")
    with pytest.raises(ValueError, match="mode must be"):
        to_archive(history(), tmp_path / "a.nc", mode="r")
    ds = history()
    with pytest.raises(ArchiveError, match="'time' has dtype datetime64"):
        to_archive(ds.assign_coords(time=np.arange(5).astype("datetime64[s]")), tmp_path / "a.nc")
    with pytest.raises(ArchiveError, match="attribute 'periodic' of the dataset is True"):
        to_archive(ds.assign_attrs(periodic=True), tmp_path / "a.nc")
    with pytest.raises(ArchiveError, match="same \\(p, q\\) pair twice"):
        to_archive(ds.isel(contact=[0, 0]), tmp_path / "a.nc")
    with pytest.raises(ArchiveError, match="time first, then contact"):
        to_archive(ds.transpose("contact", "time", "i"), tmp_path / "a.nc")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------
# Laziness and bounded memory
# --------------------------------------------------------------------------------------


def test_open_archive_is_lazy(tmp_path):
    path = to_archive(history(n_time=6, n_contact=10), tmp_path / "a.nc", chunks=SMALL)
    with raise_if_dask_computes():
        out = open_archive(path)
        sel = out.isel(time=slice(1, 4)).where(out.active)
    for name, var in out.variables.items():
        if name not in out.indexes:
            assert isinstance(var.data, da.Array), name
    assert out.chunks["time"] == (6,) and out.chunks["contact"] == (10,)  # 4 x 4 file chunks a task
    wide = open_archive(to_archive(history(n_time=20, n_contact=40), tmp_path / "b.nc", chunks=SMALL))
    assert wide.chunks["time"] == (8, 8, 4) and wide.chunks["contact"] == (16, 16, 8)
    assert out.chunks["i"] == (3,)
    assert open_archive(path, chunks={"time": 6}).chunks["time"] == (6,)
    assert isinstance(sel["normal"].data, da.Array)


def test_dask_source_is_written_in_bounded_memory(tmp_path):
    n_time, n_contact = 256, 4096
    values = da.sin(da.arange(n_time * n_contact * 3, chunks=16 * n_contact * 3) * 1e-3)
    ds = xr.Dataset(
        {
            "normal": (("time", "contact", "i"), values.reshape(n_time, n_contact, 3).rechunk((16, -1, 3))),
            "radius_p": (("time", "contact"), da.ones((n_time, n_contact), chunks=(16, -1))),
        },
        coords={"time": np.arange(n_time, dtype=float), "i": ["x", "y", "z"],
                "p": ("contact", np.arange(n_contact)), "q": ("contact", np.arange(n_contact) + n_contact)},
    )
    block = 16 * n_contact * 4 * 8  # one dask chunk of both variables: 2 MiB; the whole: 34 MB
    kw = dict(chunks={"time": 8, "contact": 2048}, compression="zlib", level=1)
    with dask.config.set(scheduler="synchronous"):
        to_archive(ds.isel(time=[0]), tmp_path / "warm.nc", **kw)  # imports happen here
        tracemalloc.start()
        try:
            to_archive(ds, tmp_path / "a.nc", **kw)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    assert ds.nbytes > 16 * block
    assert peak < 4 * block, f"peak {peak / 1e6:.1f} MB for {ds.nbytes / 1e6:.0f} MB of data"
    out = open_archive(tmp_path / "a.nc")
    np.testing.assert_array_equal(out["normal"][-1].values, ds["normal"][-1].values)


# --------------------------------------------------------------------------------------
# Crash safety: SIGKILL a writer mid-write
# --------------------------------------------------------------------------------------

WRITER = """
import sys
from pathlib import Path
from fabric.synthetic import random_contacts
from fabric.io.archive import to_archive
path, mode, marker = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3])
ds = random_contacts(n_time=4000, n_contact=300, seed=3)
def snapshots():
    for k in range(4000):
        if k == 40:
            marker.touch()  # the writer is now deep inside the write
        yield ds.isel(time=[k], contact=slice(0, 150 + k % 150))
to_archive(snapshots(), path, mode=mode, chunks={"time": 4, "contact": 64})
"""


def kill_writer(path: Path, mode: str, delay: float) -> None:
    """Start a writer in a subprocess, SIGKILL it ``delay`` s after it is writing."""
    marker = path.parent / "started"
    marker.unlink(missing_ok=True)
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), mode, str(marker)])
    try:
        deadline = time.monotonic() + 60
        while not marker.exists():
            assert proc.poll() is None, "the writer ended before it started writing"
            assert time.monotonic() < deadline
            time.sleep(0.01)
        time.sleep(delay)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the writer finished before it was killed"
    marker.unlink()


def test_sigkill_during_append_keeps_the_committed_archive(tmp_path):
    ds = random_contacts(n_time=4000, n_contact=300, seed=3).isel(time=slice(0, 10), contact=slice(0, 150))
    path = to_archive(ds, tmp_path / "a.nc", chunks={"time": 4, "contact": 64})
    committed = open_archive(path).load()
    kill_writer(path, "a", 0.15)  # mid-append: one kill (benchmarks/kill_harness.py kills at random moments)
    assert any(p.name.startswith(".a.nc.fabric-tmp-") for p in tmp_path.iterdir())
    xr.testing.assert_identical(open_archive(path).load(), committed)
    # Resume: appending from the start again skips the 10 archived snapshots.
    full = random_contacts(n_time=4000, n_contact=300, seed=3).isel(time=slice(0, 14), contact=slice(0, 150))
    to_archive((full.isel(time=[k]) for k in range(14)), path, mode="a")
    full["active"].attrs.update(VARIABLES["active"].attrs())
    assert_same(open_archive(path).load(), full)
    assert [p.name for p in tmp_path.iterdir()] == ["a.nc"]  # stale temporaries removed


def test_sigkill_during_write_leaves_no_archive_or_the_old_one(tmp_path):
    path = tmp_path / "a.nc"
    kill_writer(path, "w", 0.1)
    assert not path.exists()
    old = history()
    to_archive(old, path)
    kill_writer(path, "w", 0.0)
    assert_same(open_archive(path).load(), old)


# --------------------------------------------------------------------------------------
# Property: any contract dataset round-trips exactly
# --------------------------------------------------------------------------------------


@st.composite
def datasets(draw):
    n_time, n_contact = draw(st.integers(1, 4)), draw(st.integers(1, 6))
    planar, dtype = draw(st.booleans()), np.dtype(draw(st.sampled_from(["float32", "float64"])))
    ds = random_contacts(n_time, n_contact, planar=planar, dtype=dtype)
    floats = st.floats(width=dtype.itemsize * 8, allow_nan=True, allow_infinity=True)
    for name in ds.data_vars:
        ds[name].values = draw(hnp.arrays(dtype, ds[name].shape, elements=floats))
    ds["active"] = (("time", "contact"), draw(hnp.arrays(bool, (n_time, n_contact))),
                    VARIABLES["active"].attrs())
    ids = draw(st.lists(st.integers(0, 10**12), min_size=2 * n_contact, max_size=2 * n_contact, unique=True))
    pairs = np.sort(np.reshape(ids, (n_contact, 2)), axis=1)
    steps = draw(hnp.arrays(np.float64, n_time, elements=st.floats(1e-3, 1e3)))
    return ds.assign_coords(p=("contact", pairs[:, 0]), q=("contact", pairs[:, 1]),
                            time=("time", np.cumsum(steps) - 1.0, {"units": "s"}))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ds=datasets(), as_snapshots=st.booleans(), chunk=st.integers(1, 3))
def test_property_roundtrip(ds, as_snapshots, chunk):
    source = [ds.isel(time=[k]) for k in range(ds.sizes["time"])] if as_snapshots else ds
    with tempfile.TemporaryDirectory() as tmp:
        out = roundtrip(source, Path(tmp) / "a.nc", chunks={"time": chunk, "contact": chunk + 1})
    assert_same(out, ds)
