"""Dump local columns from the run's own log or input script (``fabric.io.input_script``).

On the committed fixtures (fixtures/README.md): the LIGGGHTS servo run dumps 28 columns
(``compute pgl ... pair/gran/local pos vel id force force_normal torque delta
contactPoint``), the LAMMPS servo run 13 (``patom1 patom2`` then ``dist force fx fy fz p1 p2
p3 p10 p11 p12``), neither the readers' default; both logs are in ``tests/data``, the input
scripts in ``fixtures/``.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest
import xarray as xr

from fabric.checks import FabricWarning
from fabric.cli import main
from fabric.io import open_archive, read_lammps, read_liggghts
from fabric.io.dump import DumpError
from fabric.io.input_script import lammps_columns, liggghts_keywords, read_computes
from fabric.io.lammps import iter_liggghts

ROOT = Path(__file__).parent.parent
DATA = ROOT / "tests" / "data"
LIG = DATA / "liggghts" / "servo"
LIG_KEYWORDS = ("pos", "vel", "id", "force", "force_normal", "torque", "delta", "contactPoint")
LMP = DATA / "lammps" / "servo"
LMP_COLUMNS = ["patom1", "patom2", "dist", "force", "fx", "fy", "fz", "p1", "p2", "p3", "p10", "p11", "p12"]
WALLS = DATA / "liggghts" / "walls"
STEPS = (0, 150, 300)  # three snapshots of each servo run are enough here (time)


def _files(where: Path, kind: str, steps=STEPS) -> list[str]:
    return [str(where / f"{kind}_{s}.dump.gz") for s in steps]


def _liggghts(**kw):
    return read_liggghts(_files(LIG, "atoms"), _files(LIG, "pairs"), dt=2e-6, **kw)


def _lammps(**kw):
    return read_lammps(_files(LMP, "atoms"), _files(LMP, "pairs"), **kw)


def _same_but_source(a: xr.Dataset, b: xr.Dataset):
    xr.testing.assert_identical(a.drop_attrs(deep=False), b.drop_attrs(deep=False))
    assert {k: v for k, v in a.attrs.items() if k != "contact_columns_source"} == b.attrs


@pytest.fixture(scope="module")
def liggghts_given():
    return _liggghts(keywords=LIG_KEYWORDS, log=LIG / "log.liggghts.gz")  # the keywords given win


def test_liggghts_keywords_from_the_log_alone(liggghts_given):
    # the old reader took the default keywords (25 columns) and refused the 28-column dump
    ds = _liggghts(log=LIG / "log.liggghts.gz")
    _same_but_source(ds, liggghts_given)
    assert ds.attrs["contact_columns_source"] == f"compute pgl ({LIG / 'log.liggghts.gz'}:165)"


def test_liggghts_keywords_from_the_input_script():
    # the generating script (fixtures/liggghts/in.servo) states the same compute as its log echoes
    stated = read_computes(ROOT / "fixtures" / "liggghts" / "in.servo")
    header = [f"c_pgl[{k}]" for k in range(1, 29)]
    assert liggghts_keywords(stated, header, "pairs") == LIG_KEYWORDS
    assert stated.definitions("pgl")[0].where.endswith("in.servo:66")


def test_liggghts_blocks_take_the_log_too(liggghts_given):
    blocks = list(iter_liggghts(_files(LIG, "atoms"), _files(LIG, "pairs"), dt=2e-6, block=2,
                                log=LIG / "log.liggghts.gz"))
    assert blocks[0].attrs["contact_columns"] == liggghts_given.attrs["contact_columns"]
    assert sum(b.sizes["time"] for b in blocks) == liggghts_given.sizes["time"]


def test_liggghts_width_error_lists_the_matching_keyword_sets():
    with pytest.raises(DumpError) as err:
        _liggghts()  # the default keywords: 25 columns of 28
    message = str(err.value)
    assert "pairs_0.dump.gz: the dump has 28 columns" in message
    # the run's own keywords are the closest set that writes 28 columns, listed first
    assert "keyword sets that write 28 columns (closest 4 of 381): " + " ".join(LIG_KEYWORDS) + ";" in message
    assert "log=" in message and "input_script=" in message


def test_liggghts_wall_keywords_from_the_log():
    kw = dict(dt=2e-6, density=2650.0)
    atoms, pairs, walls = (_files(WALLS, n, (0, 500, 1000)) for n in ("atoms", "pairs", "walls"))
    keywords = ["pos", "vel", "id", "force", "torque", "delta", "contactPoint"]  # in.walls, both computes
    given = read_liggghts(atoms, pairs, wall_contacts=walls, keywords=keywords, wall_keywords=keywords,
                          log=WALLS / "log.liggghts.gz", **kw)
    ds = read_liggghts(atoms, pairs, wall_contacts=walls, log=WALLS / "log.liggghts.gz", **kw)
    _same_but_source(ds, given)
    assert "compute pgl" in ds.attrs["contact_columns_source"]
    assert "compute wgl" in ds.attrs["contact_columns_source"]


def test_lammps_columns_from_the_log_alone():
    # the old reader took the default 19 columns and refused the 13-column dump
    given = _lammps(keywords=LMP_COLUMNS, log=LMP / "log.lammps.gz")
    ds = _lammps(log=LMP / "log.lammps.gz")
    _same_but_source(ds, given)
    with pytest.warns(FabricWarning, match="cell_rate estimated from differences"):  # no log: no engine rate
        script = _lammps(input_script=ROOT / "fixtures" / "lammps" / "in.servo", dt=2e-6)
    assert script.attrs["contact_columns"] == given.attrs["contact_columns"]


def test_lammps_width_error_says_what_the_header_needs():
    with pytest.raises(DumpError, match=r"keywords= needs 2 values of compute prl, then 11 values of compute pl"):
        _lammps(dt=2e-6)


def test_header_mapping_follows_the_compute_commands(tmp_path):
    script = tmp_path / "in.run"
    script.write_text("compute pl all pair/local dist &\n  force p10 p11 p12 cutoff radius  # comment\n"
                      "compute prl all property/local patom2 patom1\n")
    stated = read_computes(script)
    header = ["c_prl[1]", "c_prl[2]", "c_pl[1]", "c_pl[2]", "c_pl[5]", "index"]
    assert lammps_columns(stated, header, "d") == {"c_prl[1]": "patom2", "c_prl[2]": "patom1",
                                                   "c_pl[1]": "dist", "c_pl[2]": "force", "c_pl[5]": "p12"}
    with pytest.raises(DumpError, match=r"column c_pl\[6\] is not a value of compute pl"):
        lammps_columns(stated, ["c_prl[1]", "c_pl[6]"], "d")
    with pytest.raises(DumpError, match="compute other, which .* does not define"):
        lammps_columns(stated, ["c_prl[1]", "c_other[1]"], "d")
    assert lammps_columns(stated, ["c_x[1]"], "d") is None  # nothing stated: the caller's default


def test_unresolved_and_ambiguous_computes_are_named(tmp_path):
    script = tmp_path / "in.run"
    script.write_text("variable k string force\ncompute pgl all pair/gran/local pos vel id ${k}\n")
    with pytest.raises(DumpError, match=r"defined with variables at .*in.run:2: the log echoes them"):
        liggghts_keywords(read_computes(script), [f"c_pgl[{k}]" for k in range(1, 19)], "d")
    script.write_text("compute pgl all pair/gran/local pos vel id force\ncompute pgl all pair/gran/local pos vel id\n")
    stated = read_computes(script)
    width = lambda kw: 6 * ("pos" in kw) + 6 * ("vel" in kw) + 3 * ("id" in kw) + 3 * ("force" in kw)
    # the dump's width picks the definition; where it cannot, an error names both
    assert liggghts_keywords(stated, [f"c_pgl[{k}]" for k in range(1, 16)], "d", width=width) == ("pos", "vel", "id")
    with pytest.raises(DumpError, match="compute pgl is defined 2 ways"):
        liggghts_keywords(stated, [f"c_pgl[{k}]" for k in range(1, 16)], "d")


def test_cli_converts_the_liggghts_servo_run_from_its_log(tmp_path, liggghts_given):
    out = tmp_path / "servo.nc"
    rc = main(["convert", "liggghts", "--atoms", *_files(LIG, "atoms"), "--contacts", *_files(LIG, "pairs"),
               "--dt", "2e-6", "--log", str(LIG / "log.liggghts.gz"), "-o", str(out)])
    assert rc == 0
    with open_archive(out) as ds:
        assert ds.attrs["contact_columns"] == liggghts_given.attrs["contact_columns"]
        assert ds.sizes["time"] == liggghts_given.sizes["time"]


def test_cli_takes_an_input_script(tmp_path):
    out = tmp_path / "servo.nc"
    rc = main(["convert", "lammps", "--atoms", *_files(LMP, "atoms"), "--contacts", *_files(LMP, "pairs"),
               "--dt", "2e-6", "--input", str(ROOT / "fixtures" / "lammps" / "in.servo"), "-o", str(out)])
    assert rc == 0
    with open_archive(out) as ds:
        assert "c_pl[11]=xij_z" in ds.attrs["contact_columns"]


def test_the_logs_are_committed():
    # what the tests above read: the engines' own logs, gzip as fixtures/README.md lists them
    for log in (LIG / "log.liggghts.gz", LMP / "log.lammps.gz", WALLS / "log.liggghts.gz"):
        assert b"compute" in gzip.open(log).read()
