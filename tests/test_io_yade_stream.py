"""``fabric.io.iter_yade`` and ``fabric convert yade`` on the real YADE fixtures: every block
of a series carries the same variables and attributes as ``read_yade``, wall contacts or not.

Fixtures: ``tests/data/yade/walls`` (``fixtures/yade/make_walls.sh``: 30 spheres in a box
of two sliding floor facets, ids 0-1, and four side walls, ids 2-5; 15 snapshots, all with
wall contacts) and the embedded sample (``fabric/data/yade-shear``: rolling and twisting
moments). Series with snapshots WITHOUT wall contacts are made from the walls fixture by
writing copies of some of its snapshots with their wall interactions removed (every
per-interaction array cut to the sphere-sphere rows; nothing else changed): what the
recorder writes at an instant when no sphere touches a wall.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from fabric.cli import main
from fabric.data import sample_path
from fabric.io import iter_yade, open_archive, read_yade, to_archive
from fabric.io.convert import convert
from fabric.schema import WALLS

from .test_io_lammps import assert_blocks_are_slices

WALLS_DIR = Path(__file__).parent / "data" / "yade" / "walls"
WALL_FILES = sorted(WALLS_DIR.glob("walls_*.npz"))
PATTERN = str(WALLS_DIR / "walls_*.npz")
SHEAR = str(sample_path("yade-shear") / "*.npz")
#: the recorder's per-interaction keys (fabric/io/yade_recorder.py), "full" and "extra"
INTERACTION_KEYS = ("id1", "id2", "cellDist", "normal", "contactPoint", "penetrationDepth", "refR1", "refR2",
                    "normalForce", "shearForce", "momentTwist", "momentBending", "twist", "bending", "incidentVel",
                    "incidentVelRatchet", "relAngVel", "kn", "ks")


def without_wall_contacts(dest: Path, empty) -> str:
    """The walls series in ``dest``, the snapshots at the indices ``empty`` without their wall
    interactions; returns the glob pattern."""
    for k, f in enumerate(WALL_FILES):
        d = dict(np.load(f))
        if k in empty:
            walls = d["id"][d["kind"] != 0]
            keep = ~(np.isin(d["id1"], walls) | np.isin(d["id2"], walls))
            assert 0 < keep.sum() < len(keep)  # pairs stay, wall contacts go
            d.update({key: d[key][keep] for key in INTERACTION_KEYS if key in d})
        np.savez_compressed(dest / f.name, **d)
    return str(dest / "walls_*.npz")


def _load(path) -> xr.Dataset:
    """An archive in memory, contacts sorted by (p, q), without its history line."""
    with open_archive(path) as ds:
        ds = ds.load()
    ds.attrs.pop("history")
    return ds.isel(contact=np.lexsort((ds["q"].values, ds["p"].values)))


def _one_shot(pattern, out, **options) -> xr.Dataset:
    return _load(to_archive(read_yade(pattern, **options), out))


# ----------------------------------------------------------------------------- iter_yade


@pytest.mark.parametrize("block", [1, 4])
def test_blocks_of_the_walls_series_are_slices_of_read_yade(block):
    whole = read_yade(PATTERN)
    blocks = list(iter_yade(PATTERN, block=block))
    assert len(blocks) == -(-len(WALL_FILES) // block)
    assert_blocks_are_slices(blocks, whole)  # values, coordinates and attributes
    wall = whole["q_is_wall"].values
    assert (whole["q"].values[wall] < 0).all() and (whole["q"].values[~wall] > whole["p"].values[~wall]).all()
    # q = -1 - the wall's body id: the raw snapshots' wall-first interactions, one by one
    for t, f in enumerate(WALL_FILES):
        d = np.load(f)
        walls = set(d["id"][d["kind"] != 0].tolist())
        expected = {(int(b), -1 - int(a)) for a, b in zip(d["id1"], d["id2"]) if a in walls}
        active = whole["active"].values[t] & wall
        assert set(zip(whole["p"].values[active].tolist(), whole["q"].values[active].tolist())) == expected
    for ds in blocks:
        assert ds.attrs["wall_contacts"] == whole.attrs["wall_contacts"]
        assert ds.attrs["wall_kinds"] == whole.attrs["wall_kinds"] == "0-1: facet, 2-5: wall"
        assert not any(ch.isdigit() for ch in ds.attrs["wall_contacts"].replace("q = -1 - body id", ""))  # no count
        np.testing.assert_array_equal(ds["q"].values < 0, ds["q_is_wall"].values)


def test_blocks_without_wall_contacts_carry_the_wall_variables(tmp_path):
    """Snapshots 0-2 and 7 without wall contacts (walls come and go): those blocks still have
    ``q_is_wall`` (all False) and NaN wall state, as the one-shot dataset has on pairs."""
    empty = (0, 1, 2, 7)
    pattern = without_wall_contacts(tmp_path, empty)
    whole = read_yade(pattern)
    wall = whole["q_is_wall"].values
    assert not whole["active"].values[list(empty)][:, wall].any()
    assert whole["active"].values[[3, 6, 8]][:, wall].any(axis=1).all()
    blocks = list(iter_yade(pattern, block=1))
    for k in empty:
        assert not blocks[k]["q_is_wall"].values.any() and blocks[k].sizes["contact"] > 0
        for name in WALLS:
            assert blocks[k][name].dims == ("time", "contact", "i") and np.isnan(blocks[k][name].values).all()
    assert blocks[3]["q_is_wall"].values.any()
    assert_blocks_are_slices(blocks, whole)
    assert_blocks_are_slices(list(iter_yade(pattern, block=3)), whole)
    # the construction removed exactly the wall contacts: without walls, the same data
    original = read_yade(PATTERN, walls="drop")
    xr.testing.assert_identical(read_yade(pattern, walls="drop").drop_attrs(), original.drop_attrs())


def test_series_with_wall_bodies_and_no_wall_contact(tmp_path):
    """No snapshot touches a wall: the dataset still has the wall layout (a series with
    walls), so a later series that does can be appended to its archive."""
    pattern = without_wall_contacts(tmp_path, range(len(WALL_FILES)))
    ds = read_yade(pattern)
    assert "q_is_wall" in ds.coords and not ds["q_is_wall"].values.any()
    assert ds.attrs["wall_kinds"] == "0-1: facet, 2-5: wall"
    assert all(np.isnan(ds[name].values).all() for name in WALLS)
    assert_blocks_are_slices(list(iter_yade(pattern, block=5)), ds)


def test_drop_streams_the_same_as_read_yade():
    dropped = read_yade(PATTERN, walls="drop")
    assert "q_is_wall" not in dropped.coords and (dropped["q"].values > dropped["p"].values).all()
    assert "wall_kinds" not in dropped.attrs and "walls='drop'" in dropped.attrs["wall_contacts"]
    assert_blocks_are_slices(list(iter_yade(PATTERN, block=2, walls="drop")), dropped)
    with pytest.raises(ValueError, match="walls must be 'keep' or 'drop', not 'skip'"):
        next(iter_yade(PATTERN, walls="skip"))


def test_series_without_walls_has_no_wall_layout():
    ds = read_yade(SHEAR)
    assert "q_is_wall" not in ds.coords and "wall_contacts" not in ds.attrs and "wall_normal" not in ds


# ----------------------------------------------------------------------------- fabric convert yade


def test_convert_walls_in_blocks_of_one_equals_read_yade(tmp_path):
    out = convert("yade", PATTERN, out=tmp_path / "blocks.nc", block=1, checkpoint=4, progress=False)
    got, expected = _load(out), _one_shot(PATTERN, tmp_path / "one.nc")
    xr.testing.assert_identical(got, expected)
    wall = got["q_is_wall"].values
    assert wall.sum() >= 10 and set((-1 - got["q"].values[wall]).tolist()) <= set(range(6))
    assert got.attrs["wall_contacts"] == read_yade(PATTERN).attrs["wall_contacts"]


def test_convert_a_series_whose_first_blocks_have_no_wall_contact(tmp_path):
    (tmp_path / "series").mkdir()
    pattern = without_wall_contacts(tmp_path / "series", (0, 1, 2, 7))
    expected = _one_shot(pattern, tmp_path / "one.nc")
    for block in (1, 2):
        out = convert("yade", pattern, out=tmp_path / f"blocks-{block}.nc", block=block, checkpoint=2,
                      progress=False)
        xr.testing.assert_identical(_load(out), expected)
    assert not expected["active"].values[:3][:, expected["q_is_wall"].values].any()


def test_append_wall_contacts_to_an_archive_without_any(tmp_path):
    """The first 5 snapshots have no wall contact; the rest is appended with --append."""
    (tmp_path / "series").mkdir()
    pattern = without_wall_contacts(tmp_path / "series", range(5))
    files = sorted((tmp_path / "series").glob("walls_*.npz"))
    out = tmp_path / "grown.nc"
    convert("yade", [str(f) for f in files[:5]], out=out, block=2, progress=False)
    part = _load(out)
    assert not part["q_is_wall"].values.any() and part.sizes["time"] == 5
    convert("yade", pattern, out=out, block=2, progress=False, mode="a")
    expected = _one_shot(pattern, tmp_path / "one.nc")
    expected.attrs["files"] = part.attrs["files"]  # the first call's
    xr.testing.assert_identical(_load(out), expected)


def test_cli_walls_keep_and_drop(tmp_path, capsys):
    argv = ["convert", "yade", "--snapshots", PATTERN, "--block", "1", "--no-progress"]
    assert main(argv + ["-o", str(tmp_path / "kept.nc")]) == 0
    xr.testing.assert_identical(_load(tmp_path / "kept.nc"), _one_shot(PATTERN, tmp_path / "one-kept.nc"))
    assert main(argv + ["--walls", "keep", "-o", str(tmp_path / "kept-again.nc")]) == 0
    xr.testing.assert_identical(_load(tmp_path / "kept-again.nc"), _load(tmp_path / "kept.nc"))
    assert main(argv + ["--walls", "drop", "-o", str(tmp_path / "dropped.nc")]) == 0
    dropped = _load(tmp_path / "dropped.nc")
    xr.testing.assert_identical(dropped, _one_shot(PATTERN, tmp_path / "one-dropped.nc", walls="drop"))
    assert "q_is_wall" not in dropped.coords and (dropped["q"].values > 0).all()
    assert capsys.readouterr().err == ""
    with pytest.raises(SystemExit) as exit_:
        main(argv + ["--walls", "skip", "-o", str(tmp_path / "x.nc")])
    assert exit_.value.code == 2 and "invalid choice: 'skip'" in capsys.readouterr().err
    assert not (tmp_path / "x.nc").exists()


def test_cli_moments_in_blocks(tmp_path):
    """The sample's rolling and twisting torques through ``fabric convert yade``."""
    assert main(["convert", "yade", "--snapshots", SHEAR, "--block", "3", "--no-progress",
                 "-o", str(tmp_path / "shear.nc")]) == 0
    got = _load(tmp_path / "shear.nc")
    assert {"torque_rolling", "torque_twisting"} <= set(got.data_vars)
    xr.testing.assert_identical(got, _one_shot(SHEAR, tmp_path / "one.nc"))


def test_a_half_written_snapshot_is_skipped_in_its_block(tmp_path):
    """As for ``read_yade``: a warning (the rest of the series streams), an error with strict."""
    import shutil

    import fabric

    for f in WALL_FILES[:5]:
        shutil.copy(f, tmp_path / f.name)
    last = tmp_path / WALL_FILES[4].name
    last.write_bytes(last.read_bytes()[:5000])  # killed mid-write
    pattern = str(tmp_path / "walls_*.npz")
    with pytest.warns(fabric.FabricWarning, match=r"_\d+\.npz: the last snapshot is incomplete \(5000 bytes, no zip end record\); dropped the file"):
        blocks = list(iter_yade(pattern, block=2))
    with pytest.warns(fabric.FabricWarning, match=r"_\d+\.npz: the last snapshot is incomplete \(5000 bytes, no zip end record\); dropped the file"):
        whole = read_yade(pattern)
    assert [b.sizes["time"] for b in blocks] == [2, 2] and whole.sizes["time"] == 4
    assert_blocks_are_slices(blocks, whole)
    with pytest.raises(ValueError, match=r"the last snapshot is incomplete .*\(strict=True"):
        next(iter_yade(pattern, strict=True))
