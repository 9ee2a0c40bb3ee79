"""The archive's codec: zstd by default, zlib or none on request, one codec per file.

Round trips are bit for bit (every codec is lossless); the filters are read back from the
file with netCDF4 (``Variable.filters()``), not from what the writer was asked.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import netCDF4
import numpy as np
import pytest
import xarray as xr

from fabric.cli import main
from fabric.data import load_sample
from fabric.io.archive import DEFAULT_CODEC, ArchiveError, Codec, codec_of, open_archive, resolve_codec, to_archive
from fabric.pipeline import decompose_archive, summarize

DATA = Path(__file__).parent / "data"
YADE = DATA / "yade" / "dense"

#: to_archive keywords -> the filters netCDF4 must find on every chunked numeric variable
CODECS = {
    "default": ({}, {"zstd": True, "zlib": False, "shuffle": False, "complevel": 1}),
    "zstd-9": ({"compression": "zstd", "level": 9}, {"zstd": True, "zlib": False, "shuffle": False, "complevel": 9}),
    "zlib": ({"compression": "zlib"}, {"zstd": False, "zlib": True, "shuffle": False, "complevel": 4}),
    "zlib-1-shuffle": ({"compression": "zlib", "level": 1, "shuffle": True},
                       {"zstd": False, "zlib": True, "shuffle": True, "complevel": 1}),
    "none": ({"compression": "none"}, {"zstd": False, "zlib": False, "shuffle": False, "complevel": 0}),
    "legacy-complevel-4": ({"complevel": 4}, {"zstd": False, "zlib": True, "shuffle": True, "complevel": 4}),
}


def chunked_filters(path) -> dict[str, dict]:
    """filters() of every chunked numeric variable of the file (what HDF5 will apply)."""
    with netCDF4.Dataset(path) as nc:
        return {name: {k: v.filters()[k] for k in ("zstd", "zlib", "shuffle", "complevel")}
                for name, v in nc.variables.items()
                if v.dimensions and v.dtype not in (str, np.dtype("S1")) and v.chunking() != "contiguous"}


def assert_bits(actual: xr.Dataset, expected: xr.Dataset) -> None:
    """Every variable of ``expected`` in ``actual``, the same dtype and the same bytes."""
    for name, var in expected.variables.items():
        got = actual[name]
        assert got.dims == var.dims, name
        if var.dtype.kind in "UO":
            assert got.values.tolist() == var.values.tolist(), name
            continue
        assert got.dtype == var.dtype, name
        assert np.asarray(got.values).tobytes() == np.asarray(var.values).tobytes(), name


@pytest.fixture(scope="module")
def sample() -> xr.Dataset:
    return load_sample()  # the embedded YADE run: real floats, NaN where inactive, bools, strings


@pytest.fixture(scope="module")
def few(tmp_path_factory) -> Path:
    """The first 12 snapshots of the YADE fixture ``dense`` (symbolic links): quick to convert."""
    folder = tmp_path_factory.mktemp("few")
    for f in sorted(YADE.glob("*.npz"))[:12]:
        (folder / f.name).symlink_to(f)
    return folder


@pytest.mark.parametrize("case", list(CODECS))
def test_roundtrip_bit_identical_and_the_filters_in_the_file(case, sample, tmp_path):
    kwargs, filters = CODECS[case]
    path = to_archive(sample, tmp_path / "a.nc", chunks={"time": 8, "contact": 128}, **kwargs)
    found = chunked_filters(path)
    assert {"normal", "active", "velocity_p", "position", "p"} <= set(found)
    assert all(f == filters for f in found.values()), found
    back = open_archive(path)
    assert_bits(back.load(), sample)
    back.close()
    # xarray's own netCDF4 backend reads it too (the filters are netCDF-C's, built in)
    with xr.open_dataset(path, engine="netcdf4") as plain:
        np.testing.assert_array_equal(plain["normal"].values, sample["normal"].values)


def test_the_default_is_zstd_1_without_shuffle(tmp_path, sample):
    assert netCDF4.__has_zstandard_support__  # the installed wheel has the filter built in
    assert DEFAULT_CODEC == Codec("zstd", 1, False)
    path = to_archive(sample.isel(time=slice(0, 3)), tmp_path / "a.nc")
    with netCDF4.Dataset(path) as nc:
        assert codec_of(nc) == DEFAULT_CODEC
        assert str(codec_of(nc)) == "zstd 1"


def test_dask_source_and_snapshots_roundtrip_under_zlib(tmp_path, sample):
    path = tmp_path / "a.nc"
    to_archive(sample.chunk({"time": 5, "contact": 100}), path, compression="zlib", level=2)
    assert_bits(open_archive(path).load(), sample)
    snapshots = (sample.isel(time=[k]) for k in range(sample.sizes["time"]))
    to_archive(snapshots, path, compression="none", chunks={"time": 4})
    assert_bits(open_archive(path).load(), sample)
    assert {f["complevel"] for f in chunked_filters(path).values()} == {0}


# ----------------------------------------------------------------------------- appends


@pytest.mark.parametrize("case", ["zlib-1-shuffle", "none", "default"])
def test_an_append_keeps_the_archive_codec(case, sample, tmp_path):
    kwargs, filters = CODECS[case]
    path = to_archive(sample.isel(time=slice(0, 7)), tmp_path / "a.nc", chunks={"time": 4}, **kwargs)
    to_archive(sample.isel(time=slice(7, 13)), path, mode="a")  # no codec asked: the archive's own
    to_archive(sample.isel(time=slice(13, 20)), path, mode="a", **kwargs)  # the same codec, asked
    assert all(f == filters for f in chunked_filters(path).values())
    assert_bits(open_archive(path).load(), sample)


def test_an_append_with_another_codec_is_refused_and_the_archive_kept(sample, tmp_path):
    path = to_archive(sample.isel(time=slice(0, 5)), tmp_path / "a.nc", compression="zlib", shuffle=True)
    before = path.read_bytes()
    with pytest.raises(ArchiveError, match=r"a\.nc is compressed with zlib 4 \+ shuffle; an append keeps .*zstd 1 "
                                           r"cannot be appended"):
        to_archive(sample.isel(time=slice(5, 10)), path, mode="a", compression="zstd")
    with pytest.raises(ArchiveError, match="zlib 4 cannot be appended"):
        to_archive(sample.isel(time=slice(5, 10)), path, mode="a", compression="zlib")  # shuffle differs
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["a.nc"]


def test_a_format_1_archive_appends_with_its_own_codec(sample, tmp_path):
    path = tmp_path / "old.nc"
    shutil.copyfile(DATA / "archive" / "format1.nc", path)
    before = chunked_filters(path)
    assert {f["zlib"] and f["shuffle"] for f in before.values()} == {True}  # written by the old default
    # format1.nc was written from the sample of recorder v1, which had no orientations
    more = sample.isel(time=slice(2, 4), contact=slice(0, 40)).drop_vars(["orientation", "quaternion"])
    to_archive(more, path, mode="a")
    assert chunked_filters(path) == before


# ----------------------------------------------------------------------------- bad options


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"compression": "lz4"}, "unknown compression 'lz4'; expected one of zstd, zlib, none"),
    ({"compression": "zstd", "level": 0}, "zstd level must be an integer 1-22, not 0"),
    ({"compression": "zlib", "level": 10}, "zlib level must be an integer 1-9, not 10"),
    ({"compression": "zlib", "level": 2.5}, "zlib level must be an integer 1-9, not 2.5"),
    ({"compression": "none", "level": 3}, "compression 'none' takes no level and no shuffle"),
    ({"compression": "zstd", "shuffle": True}, "shuffle is available with zlib only"),
    ({"shuffle": True}, "shuffle is available with zlib only"),
    ({"complevel": 4, "compression": "zstd"}, "complevel= is the legacy spelling"),
    ({"complevel": 12}, "complevel must be 0-9"),
])
def test_a_bad_codec_is_a_clear_error_before_anything_is_written(kwargs, message, sample, tmp_path):
    with pytest.raises(ValueError, match=re.escape(message)):
        to_archive(sample, tmp_path / "a.nc", **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_resolve_codec():
    assert resolve_codec() is None  # nothing asked: the default, or the archive's own on append
    assert resolve_codec("ZLIB") == Codec("zlib", 4, False)
    assert resolve_codec(level=5) == Codec("zstd", 5, False)
    assert resolve_codec(complevel=6) == Codec("zlib", 6, True)
    assert resolve_codec(Codec("zlib", 2, True)) == Codec("zlib", 2, True)


# ----------------------------------------------------------------------------- Python API and command line


def test_convert_decompose_and_summarize_take_the_codec(tmp_path, few):
    from fabric.io.convert import convert

    raw = convert("yade", str(few / "*.npz"), out=tmp_path / "raw.nc", compression="zlib", level=2,
                  progress=False, checkpoint=4, block=2)  # several commits: the appends keep zlib 2
    assert {(f["zlib"], f["complevel"]) for f in chunked_filters(raw).values()} == {(True, 2)}
    motions = decompose_archive(raw, tmp_path / "motions.nc", ["sliding", "rolling_3"], compression="none",
                                progress=False)
    assert {f["complevel"] for f in chunked_filters(motions).values()} == {0}
    summary = summarize(motions, tmp_path / "summary.nc", compression="zlib", progress=False)
    assert {(f["zlib"], f["complevel"], f["shuffle"]) for f in chunked_filters(summary).values()} == {(True, 4, False)}
    with pytest.raises(ValueError, match="unknown compression 'gzip'"):
        decompose_archive(raw, tmp_path / "m2.nc", ["sliding"], compression="gzip", progress=False)
    with pytest.raises(ValueError, match="unknown compression 'gzip'"):
        convert("yade", str(few / "*.npz"), out=tmp_path / "r2.nc", compression="gzip", progress=False)
    assert not (tmp_path / "m2.nc").exists() and not (tmp_path / "r2.nc").exists()


def test_cli_codec_flags(tmp_path, capsys, few):
    raw, zstd, motions, summary = (tmp_path / n for n in ("raw.nc", "zstd.nc", "motions.nc", "summary.nc"))
    snapshots = ["convert", "yade", "--snapshots", str(few / "*.npz"), "--no-progress"]
    assert main([*snapshots, "-o", str(raw), "--compression", "zlib", "--level", "3", "--shuffle"]) == 0
    assert {(f["zlib"], f["complevel"], f["shuffle"]) for f in chunked_filters(raw).values()} == {(True, 3, True)}
    assert main([*snapshots, "-o", str(zstd)]) == 0
    assert {(f["zstd"], f["complevel"]) for f in chunked_filters(zstd).values()} == {(True, 1)}
    assert_bits(open_archive(zstd).load(), open_archive(raw).load())
    # the legacy flag means what it meant: zlib N + shuffle
    assert main([*snapshots, "-o", str(zstd), "--complevel", "4"]) == 0
    assert {(f["zlib"], f["complevel"], f["shuffle"]) for f in chunked_filters(zstd).values()} == {(True, 4, True)}
    assert main(["decompose", str(raw), "-o", str(motions), "--motions", "sliding,rolling_3", "--no-progress",
                 "--compression", "zstd", "--level", "3"]) == 0
    assert {(f["zstd"], f["complevel"]) for f in chunked_filters(motions).values()} == {(True, 3)}
    assert main(["decompose", str(raw), "-o", str(motions), "--motions", "sliding,rolling_3", "--no-progress",
                 "--complevel", "0"]) == 0
    assert {f["complevel"] for f in chunked_filters(motions).values()} == {0}
    assert main(["summarize", str(motions), "-o", str(summary), "--no-progress", "--compression", "none"]) == 0
    assert {f["complevel"] for f in chunked_filters(summary).values()} == {0}
    capsys.readouterr()
    # errors: a clear message and no output file
    assert main([*snapshots, "-o", str(tmp_path / "x.nc"), "--compression", "zstd", "--shuffle"]) == 1
    assert "shuffle is available with zlib only" in capsys.readouterr().err
    assert main([*snapshots, "-o", str(tmp_path / "x.nc"), "--complevel", "4", "--compression", "zlib"]) == 1
    err = capsys.readouterr().err  # the library's keywords named as the command's flags
    assert "--complevel is the legacy spelling of --compression zlib, --level N, --shuffle" in err
    assert "complevel=" not in err
    assert main(["decompose", str(raw), "-o", str(tmp_path / "x.nc"), "--level", "30", "--no-progress"]) == 1
    assert "zstd level must be an integer 1-22, not 30" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*snapshots, "-o", str(tmp_path / "x.nc"), "--compression", "lz4"])
    assert "invalid choice: 'lz4'" in capsys.readouterr().err
    assert not (tmp_path / "x.nc").exists()


def test_cli_append_keeps_the_archive_codec(tmp_path, capsys, few):
    out = tmp_path / "raw.nc"
    files = sorted(few.glob("*.npz"))
    first = tmp_path / "first"
    first.mkdir()
    for f in files[:5]:
        (first / f.name).symlink_to(f)
    assert main(["convert", "yade", "--snapshots", str(first / "*.npz"), "-o", str(out), "--no-progress",
                 "--compression", "zlib"]) == 0
    assert main(["convert", "yade", "--snapshots", str(few / "*.npz"), "-o", str(out), "--no-progress",
                 "--append"]) == 0
    assert open_archive(out).sizes["time"] == len(files)
    assert {(f["zlib"], f["complevel"]) for f in chunked_filters(out).values()} == {(True, 4)}
    capsys.readouterr()
    before = out.read_bytes()
    # refused before parsing, also when every snapshot is archived already (nothing to append)
    assert main(["convert", "yade", "--snapshots", str(few / "*.npz"), "-o", str(out), "--no-progress",
                 "--append", "--compression", "zstd"]) == 1
    assert "is compressed with zlib 4; an append keeps the archive's codec" in capsys.readouterr().err
    assert out.read_bytes() == before
