"""Archives reopened while another handle holds them (issue 13: a segfault), and the two
ways strings have been stored.

``fabric.open_archive`` kept open while ``decompose_archive`` and ``summarize`` reopened
the same file crashed the process inside HDF5 2.2 (``H5T__conv_vlen`` reading the fill
value of a variable-length string variable). Archive format 2 stores strings as
fixed-width UTF-8 characters; format 1 archives (netCDF strings) stay readable and
appendable. ``tests/data/archive/format1.nc`` was written by the format 1 writer (commit
1684526) from ``load_sample().isel(time=slice(0, 2), contact=slice(0, 40))``.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import netCDF4
import numpy as np
import xarray as xr

from fabric.data import load_sample
from fabric.io import open_archive, to_archive

DATA = Path(__file__).parent / "data" / "archive"


def test_reopening_a_held_archive_through_the_pipeline_does_not_crash(tmp_path):
    """The cycle that segfaulted every time (once is enough), in a child process (a crash
    would kill pytest)."""
    to_archive(load_sample().isel(time=slice(0, 6)), tmp_path / "raw.nc")
    script = textwrap.dedent("""
        import fabric, fabric.pipeline as pipeline
        held = fabric.open_archive("raw.nc")
        pipeline.decompose_archive("raw.nc", "motions0.nc", progress=False)
        pipeline.summarize("raw.nc", "summary0.nc", progress=False)
        pipeline.decompose_archive("raw.nc", "motions.nc", progress=False)
        print("sums", float(held["normal"].sum()), float(fabric.open_archive("motions.nc")["sliding"].sum()))
    """)
    run = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, f"rc {run.returncode}: {run.stderr[-2000:]}"
    held, sliding = map(float, run.stdout.split()[1:3])
    a = open_archive(tmp_path / "motions0.nc").load()
    b = open_archive(tmp_path / "motions.nc").load()
    xr.testing.assert_identical(a.drop_attrs(), b.drop_attrs())
    # what the child read through the held handle and wrote at the end are the real values
    assert held == float(load_sample().isel(time=slice(0, 6))["normal"].sum())
    assert sliding == float(b["sliding"].sum())


def test_strings_are_characters_and_come_back_as_strings(tmp_path):
    ds = load_sample().isel(time=slice(0, 2))
    path = to_archive(ds, tmp_path / "new.nc")
    with netCDF4.Dataset(path) as nc:
        assert nc.fabric_archive_format == 2
        strings = [n for n, v in nc.variables.items() if v.dtype is str]
        assert strings == []  # no variable-length strings at all
        assert nc["i"].dimensions == ("i", "string1") and nc["i"].getncattr("_Encoding") == "utf-8"
    back = open_archive(path)
    assert back["i"].values.tolist() == ["x", "y", "z"] and "string1" not in back.dims
    assert back["j"].values.tolist() == ["x", "y", "z"]
    # an append checks the labels against the characters
    to_archive(load_sample().isel(time=slice(2, 3)), path, mode="a")
    assert open_archive(path).sizes["time"] == 3


def test_a_format_1_archive_reads_and_appends(tmp_path):
    path = tmp_path / "old.nc"
    shutil.copyfile(DATA / "format1.nc", path)
    with netCDF4.Dataset(path) as nc:
        assert nc.fabric_archive_format == 1 and nc["i"].dtype is str
    old = open_archive(path)
    assert old["i"].values.tolist() == ["x", "y", "z"] and old.sizes["time"] == 2
    # format1.nc was written from the sample of recorder v1, which had no orientations
    more = load_sample().isel(time=slice(2, 4), contact=slice(0, 40)).drop_vars(["orientation", "quaternion"])
    to_archive(more, path, mode="a")
    grown = open_archive(path).load()
    assert grown.sizes["time"] == 4
    np.testing.assert_array_equal(grown["normal"].isel(time=slice(2, 4)).values, more["normal"].values)
    with netCDF4.Dataset(path) as nc:
        assert nc["i"].dtype is str  # left as it was written


def test_close_closes_the_file(tmp_path):
    """`open_archive(...).close()` (and leaving `with`) closes the netCDF file: before, the
    dataset's `.chunk()` dropped xarray's close and the file stayed open until garbage
    collection (seen as the file still in the process's open files)."""
    import os

    import fabric
    from fabric.synthetic import random_contacts

    path = fabric.io.to_archive(random_contacts(n_time=2, n_contact=5, seed=1), tmp_path / "a.nc")

    def open_files():
        return {os.path.realpath(f"/proc/self/fd/{fd}") for fd in os.listdir("/proc/self/fd")
                if os.path.exists(f"/proc/self/fd/{fd}")}

    ds = fabric.open_archive(path)
    assert str(path.resolve()) in open_files()
    ds.close()
    assert str(path.resolve()) not in open_files()
    with fabric.open_archive(path) as ds:
        ds["normal"].load()  # reads it: the file is open meanwhile
    assert str(path.resolve()) not in open_files()
