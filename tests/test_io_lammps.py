"""``fabric.io.read_lammps`` / ``read_liggghts`` and the dump parser on the real fixtures.

The fixtures (``fixtures/lammps``, ``fixtures/liggghts``, column meanings verified in
``fixtures/README.md``) are read here; the engines are never run. Raw values are read
back from the text with plain Python to check the parser independently.
"""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import fabric
from fabric.contacts import gather
from fabric.io.dump import DumpError, DumpWarning, box_from_bounds, read_dump
from fabric.io.lammps import read_lammps, read_liggghts

DATA = Path(__file__).parent / "data"
LMP, LIG = DATA / "lammps", DATA / "liggghts"
STEPS = list(range(0, 4641, 160))
TIME = {"dt": 2e-6, "time_origin": 0.08}  # fixtures/README.md: time = 0.08 s + step * 2e-6 s
ERATE = {"x": 2.5, "y": 2.5, "z": -5.0}  # fix deform ... erate of both in.triax


def _text(path) -> str:
    path = Path(path)
    return gzip.open(path, "rt").read() if path.suffix == ".gz" else path.read_text()


def _raw(path):
    """(step, count, box lines, header, rows as lists of str) per snapshot, by plain Python."""
    lines, out, k = _text(path).splitlines(), [], 0
    while k < len(lines):
        step, count = int(lines[k + 1]), int(lines[k + 3])
        out.append((step, count, lines[k + 5:k + 8], lines[k + 8].split()[2:],
                    [r.split() for r in lines[k + 9:k + 9 + count]]))
        k += 9 + count
    return out


@pytest.fixture(scope="module")
def lammps():
    return read_lammps(LMP / "series/atoms_*.dump.gz", LMP / "series/pairs_*.dump.gz", **TIME)


@pytest.fixture(scope="module")
def liggghts():
    return read_liggghts(LIG / "series/atoms_*.dump.gz", LIG / "series/pairs_*.dump.gz", **TIME)


def _locate(ds, steps, a, b):
    """(time index, contact index, +1 where id1 = p else -1) of raw contact rows."""
    t = np.searchsorted(ds["step"].values, steps)
    pairs = pd.MultiIndex.from_arrays([ds["p"].values, ds["q"].values])
    c = pairs.get_indexer(pd.MultiIndex.from_arrays([np.minimum(a, b), np.maximum(a, b)]))
    assert (c >= 0).all()
    return t, c, np.where(a < b, 1.0, -1.0)


def _rows(pattern):
    dump = read_dump(pattern)
    return dump.rows


def _minimum_image(d, ds, t):
    cell = ds["cell"].values[t]
    frac = np.linalg.solve(cell, d[..., None])[..., 0]
    return d - np.einsum("nij,nj->ni", cell, np.round(frac))


# ----------------------------------------------------------------------------- real fixtures


@pytest.mark.parametrize("engine", ["lammps", "liggghts"])
def test_counts_per_snapshot_equal_the_raw_files(engine, request):
    ds = request.getfixturevalue(engine)
    root = LMP if engine == "lammps" else LIG
    assert ds["step"].values.tolist() == STEPS  # sorted by TIMESTEP, not by file name
    np.testing.assert_allclose(ds["time"].values, 0.08 + np.array(STEPS) * 2e-6)
    for k, step in enumerate(STEPS[::7]):
        t = STEPS.index(step)
        (_, atoms, *_), = _raw(root / f"series/atoms_{step}.dump.gz")
        (_, entries, *_), = _raw(root / f"series/pairs_{step}.dump.gz")
        assert int(ds["position"][t].notnull().all("i").sum()) == atoms == 150
        assert int(ds["active"][t].sum()) == entries
    fabric.validate(ds)


def test_lammps_values_equal_the_raw_text(lammps):
    (step, _, box, header, rows), = _raw(LMP / "series/atoms_2400.dump.gz")
    t = STEPS.index(step)
    col = {name: k for k, name in enumerate(header)}
    for row in (rows[0], rows[77], rows[-1]):
        p = lammps.sel(particle=int(row[col["id"]])).isel(time=t)
        np.testing.assert_array_equal(p["position"].values, [float(row[col[a]]) for a in "xyz"])
        np.testing.assert_array_equal(p["velocity"].values, [float(row[col[f"v{a}"]]) for a in "xyz"])
        np.testing.assert_array_equal(p["spin"].values, [float(row[col[f"omega{a}"]]) for a in "xyz"])
        assert float(p["radius"]) == float(row[col["radius"]])
    lo_hi = np.array([[float(v) for v in line.split()] for line in box])
    np.testing.assert_array_equal(np.diag(lammps["cell"][t].values), lo_hi[:, 1] - lo_hi[:, 0])
    np.testing.assert_array_equal(lammps["origin"][t].values, lo_hi[:, 0])
    # a contact row: fx fy fz (normal force on i) and p1-p3 (tangential on i), stored on q
    (_, _, _, _, pairs), = _raw(LMP / "series/pairs_2400.dump.gz")
    for row in (pairs[0], pairs[200]):
        a, b = int(float(row[0])), int(float(row[1]))
        t_, c, s = _locate(lammps, np.array([step]), np.array([a]), np.array([b]))
        on_i_normal = np.array([float(v) for v in row[4:7]])
        on_i_tangential = np.array([float(v) for v in row[7:10]])
        # force on q = -(force on i) if q = j (s > 0), else the force on i itself
        np.testing.assert_allclose(lammps["force_normal"].values[t_[0], c[0]], -s[0] * on_i_normal, rtol=1e-15)
        np.testing.assert_allclose(lammps["force_tangential"].values[t_[0], c[0]], -s[0] * on_i_tangential,
                                   rtol=1e-15)


def test_lammps_branch_vectors_agree_with_p10_p12(lammps):
    raw = _rows(LMP / "series/pairs_*.dump.gz")
    a, b = raw["c_prl[1]"].to_numpy().astype(int), raw["c_prl[2]"].to_numpy().astype(int)
    t, c, s = _locate(lammps, raw["step"].to_numpy(), a, b)
    length = lammps["radius_p"] + lammps["radius_q"] - lammps["overlap"]
    branch = (lammps["normal"] * length).values[t, c]  # from p to q's touching image
    x_i_minus_x_j = raw[["c_pl[15]", "c_pl[16]", "c_pl[17]"]].to_numpy()
    # to |v| dt ~ 1e-7 m: LAMMPS computes p10-p12 a fraction of a step apart from the dumped x
    np.testing.assert_allclose(branch, -s[:, None] * x_i_minus_x_j, atol=2e-7)
    np.testing.assert_allclose(length.values[t, c], raw["c_pl[1]"].to_numpy(), atol=2e-7)
    crossing = (np.abs(lammps["image"].values[t, c]) > 0).any(axis=1)
    assert crossing.sum() > 500  # the test covers many contacts across the boundary


def test_liggghts_sphere_arms_agree_with_its_contact_point_and_delta(liggghts):
    raw = _rows(LIG / "series/pairs_*.dump.gz")
    a, b = raw["c_pgl[13]"].to_numpy().astype(int), raw["c_pgl[14]"].to_numpy().astype(int)
    t, c, s = _locate(liggghts, raw["step"].to_numpy(), a, b)
    index_p = np.searchsorted(liggghts["particle"].values, liggghts["p"].values[c])
    point = liggghts["position"].values[t, index_p] + liggghts["arm_p"].values[t, c]
    engine = raw[["c_pgl[23]", "c_pgl[24]", "c_pgl[25]"]].to_numpy()
    # LIGGGHTS's contact point is next to id1 (i); ours next to p: equal up to a cell
    gap = _minimum_image(point - engine, liggghts, t)
    assert np.abs(gap).max() < 2e-7  # dump precision (%.10g of positions ~ 1e-2 m)
    np.testing.assert_allclose(liggghts["overlap"].values[t, c], raw["c_pgl[22]"].to_numpy(), atol=2e-7)
    # and the force: 'force' on i split along the branch, stored on q
    total = liggghts["force_normal"] + liggghts["force_tangential"]
    np.testing.assert_allclose(total.values[t, c], s[:, None] * -raw[["c_pgl[16]", "c_pgl[17]", "c_pgl[18]"]].to_numpy(),
                               rtol=1e-12, atol=1e-15)
    assert np.abs((liggghts["force_tangential"] * liggghts["normal"]).sum("i")).max() < 1e-12


def test_liggghts_image_velocity_matches_its_own_v_j(liggghts):
    """Cols 10-12 are v of j's image next to i: our v_q + (dH/dt) k, not v_q alone."""
    raw = _rows(LIG / "series/pairs_*.dump.gz")
    a, b = raw["c_pgl[13]"].to_numpy().astype(int), raw["c_pgl[14]"].to_numpy().astype(int)
    t, c, s = _locate(liggghts, raw["step"].to_numpy(), a, b)
    engine = raw[[f"c_pgl[{k}]" for k in (10, 11, 12)]].to_numpy() - raw[[f"c_pgl[{k}]" for k in (7, 8, 9)]].to_numpy()
    errors = {}
    for with_rate in (True, False):
        ds = liggghts if with_rate else gather(liggghts.assign(cell_rate=0 * liggghts["cell_rate"]))
        ours = (ds["velocity_q"] - ds["velocity_p"]).values[t, c] * s[:, None]
        errors[with_rate] = np.abs(ours - engine).max()
    assert errors[True] < 3e-3 < 4e-2 < errors[False]  # fixtures/README.md: 1.4e-3 vs 5.8e-2 m/s


@pytest.mark.parametrize("engine", ["lammps", "liggghts"])
def test_boundary_contacts_move_like_interior_ones_once_the_box_rate_is_in(engine, request):
    ds = request.getfixturevalue(engine)
    crossing = (np.abs(ds["image"].fillna(0)) > 0).any("i").values
    active = ds["active"].values
    assert ds.attrs["cell_rate_source"].startswith("differences of the box history")
    medians = {}
    for with_rate in (True, False):
        g = ds if with_rate else gather(ds.assign(cell_rate=0 * ds["cell_rate"]))
        rate = np.abs(((g["velocity_q"] - g["velocity_p"]) * g["normal"]).sum("i").values)
        medians[with_rate] = np.median(rate[active & crossing]) / np.median(rate[active & ~crossing])
    assert 0.7 < medians[True] < 1.4  # same size as interior contacts
    assert medians[False] > 5  # spurious relative motion of the order of box rate x box size


def test_erate_gives_the_box_history_rate_and_l0_matters():
    ds = read_lammps(LMP / "series/atoms_*.dump.gz", LMP / "series/pairs_*.dump.gz", erate=ERATE, **TIME)
    assert "fix deform erate" in ds.attrs["cell_rate_source"]
    history = np.gradient(ds["cell"].values, ds["time"].values, axis=0)
    rate = ds["cell_rate"].values
    np.testing.assert_allclose(np.diagonal(rate, axis1=1, axis2=2), np.diagonal(history, axis1=1, axis2=2),
                               rtol=1e-6)
    # the trap: dL/dt = erate L0, not erate L(t) (4.6 % off in z at the end of this run)
    wrong = np.array([2.5, 2.5, -5.0]) * np.diagonal(ds["cell"].values, axis1=1, axis2=2)
    assert np.abs(wrong[-1, 2] / history[-1, 2, 2] - 1) > 0.04
    given = read_lammps(LMP / "series/atoms_*.dump.gz", LMP / "series/pairs_*.dump.gz",
                        cell_rate=rate[0], **TIME)
    np.testing.assert_allclose(given["velocity_q"].values, ds["velocity_q"].values, rtol=1e-12)
    assert "cell_rate=" in given.attrs["cell_rate_source"]


def test_decompose_runs_on_the_lammps_result(lammps):
    subset = lammps.isel(time=slice(0, 4))
    out = fabric.decompose(subset, motions=["sliding", "rolling_3", "twisting"])
    active = subset["active"].values
    assert np.isfinite(out["sliding"].values[active]).all()
    assert np.isfinite(out["rolling_3"].values[active]).all()


def _same(a: xr.Dataset, b: xr.Dataset):
    xr.testing.assert_identical(a.drop_attrs(deep=False), b.drop_attrs(deep=False))


def test_gzip_and_plain_give_identical_datasets(tmp_path):
    for engine, reader in (("lammps", read_lammps), ("liggghts", read_liggghts)):
        root = DATA / engine
        plain = reader(root / "plain/atoms_0.dump", root / "plain/pairs_0.dump", **TIME)
        packed = reader(root / "series/atoms_0.dump.gz", root / "series/pairs_0.dump.gz", **TIME)
        _same(plain, packed)
    # compression is told by the magic bytes, not the name
    shutil.copy(LMP / "series/atoms_0.dump.gz", tmp_path / "atoms.txt")
    shutil.copy(LMP / "plain/pairs_0.dump", tmp_path / "pairs.dump.gz")
    swapped = read_lammps(tmp_path / "atoms.txt", tmp_path / "pairs.dump.gz", **TIME)
    _same(swapped, read_lammps(LMP / "plain/atoms_0.dump", LMP / "plain/pairs_0.dump", **TIME))


def test_many_snapshots_per_file_equal_one_per_file():
    steps = list(range(0, 4641, 640))
    together = read_liggghts(LIG / "atoms_all.dump.gz", LIG / "pairs_all.dump.gz", erate=ERATE, erate_start=0, **TIME)
    apart = read_liggghts([LIG / f"series/atoms_{s}.dump.gz" for s in steps[::-1]],
                          [LIG / f"series/pairs_{s}.dump.gz" for s in steps], erate=ERATE, erate_start=0, **TIME)
    assert together["step"].values.tolist() == steps
    _same(together, apart)


def test_triclinic_bounds_invert_to_the_cell():
    lo, hi, (xy, xz, yz) = np.array([-1.0, 2.0, 0.5]), np.array([9.0, 10.0, 7.5]), (1.5, -2.0, 0.75)
    bounds = [
        [lo[0] + min(0, xy, xz, xy + xz), hi[0] + max(0, xy, xz, xy + xz), xy],
        [lo[1] + min(0, yz), hi[1] + max(0, yz), xz],
        [lo[2], hi[2], yz],
    ]
    origin, cell, periodic, flags = box_from_bounds(" xy xz yz pp pp fs", bounds)
    np.testing.assert_array_equal(origin, lo)
    np.testing.assert_allclose(cell, [[10.0, xy, xz], [0, 8.0, yz], [0, 0, 7.0]])
    assert periodic.tolist() == [True, True, False] and flags == "pp pp fs"
    origin, cell, _, _ = box_from_bounds(" abc origin pp pp pp", [[10, 0, 0, -1], [1.5, 8, 0, 2], [-2, 0.75, 7, 0.5]])
    np.testing.assert_allclose(cell, [[10.0, xy, xz], [0, 8.0, yz], [0, 0, 7.0]])
    np.testing.assert_array_equal(origin, lo)


def _edit(src, dest, old_new=(), cut=None):
    text = _text(src)
    for old, new in old_new:
        assert old in text, old
        text = text.replace(old, new, 1)
    if cut is not None:
        text = text[:cut]
    Path(dest).write_text(text)
    return dest


def test_triclinic_units_time_and_scaled_coordinates_are_read(tmp_path):
    step, count, box, header, rows = _raw(LMP / "plain/atoms_0.dump")[0]
    cell = np.diag([0.009525, 0.009525, 0.01143])
    cell[0, 1] = 0.001  # xy tilt
    x = np.array([[float(r[header.index(a)]) for a in "xyz"] for r in rows])
    s = np.linalg.solve(cell, x.T).T
    names = [n if n not in "xyz" else f"{n}s" for n in header]
    body = "\n".join(" ".join(f"{s[k, 'xyz'.index(n[0])]:.17g}" if n in ("xs", "ys", "zs") else v
                              for n, v in zip(names, r)) for k, r in enumerate(rows))
    dump = (f"ITEM: UNITS\nsi\nITEM: TIME\n0.5\nITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{count}\n"
            f"ITEM: BOX BOUNDS xy xz yz pp pp pp\n0 {0.009525 + 0.001!r} 0.001\n0 0.009525 0\n0 0.01143 0\n"
            f"ITEM: ATOMS {' '.join(names)}\n{body}\n")
    (tmp_path / "atoms.dump").write_text(dump)
    pairs = _text(LMP / "plain/pairs_0.dump").splitlines(keepends=True)
    pairs[4:8] = dump.splitlines(keepends=True)[8:12]  # the same triclinic box
    (tmp_path / "pairs.dump").write_text("".join(pairs))
    ds = read_lammps(tmp_path / "atoms.dump", tmp_path / "pairs.dump")
    assert float(ds["time"][0]) == 0.5 and ds.attrs["time_source"].startswith("ITEM: TIME")
    assert ds.attrs["units_style"] == "si"
    np.testing.assert_allclose(ds["cell"][0].values, cell)
    np.testing.assert_allclose(ds["position"][0].values, x, atol=1e-15)


# ----------------------------------------------------------------------------- bad input


@pytest.fixture()
def three(tmp_path):
    """LAMMPS steps 0, 160, 320 in one atoms and one pairs file (plain)."""
    for kind in ("atoms", "pairs"):
        text = "".join(_text(LMP / f"series/{kind}_{s}.dump.gz") for s in (0, 160, 320))
        (tmp_path / f"{kind}.dump").write_text(text)
    return tmp_path


def test_truncated_last_snapshot_is_dropped_with_a_warning(three):
    text = (three / "atoms.dump").read_text()
    cut = len(text) - 5000
    (three / "cut.dump").write_text(text[:cut])
    lost = text[:cut].count("\n") - text[: text.rfind("ITEM: TIMESTEP")].count("\n") + 1
    with pytest.warns(DumpWarning, match=r"steps \[320\] are only in the contacts"), \
            pytest.warns(DumpWarning, match=rf"cut\.dump:\d+: the last snapshot \(step 320\) is incomplete; dropped {lost} lines"):
        ds = read_lammps(three / "cut.dump", three / "pairs.dump", **TIME)
    assert ds["step"].values.tolist() == [0, 160]
    with pytest.raises(DumpError, match=r"cut\.dump:\d+: the last snapshot \(step 320\) is incomplete"):
        read_lammps(three / "cut.dump", three / "pairs.dump", strict=True, **TIME)
    # a truncated gzip stream: the same, and says so
    packed = gzip.compress(text.encode())
    (three / "cut.gz").write_bytes(packed[: len(packed) - 3000])
    with pytest.warns(DumpWarning, match=r"incomplete \(the gzip stream is truncated\)"):
        dump = read_dump(three / "cut.gz")
    assert dump.snapshots["step"].tolist() == [0, 160]


def test_missing_columns_are_named_with_the_columns_found(tmp_path):
    bad = _edit(LMP / "plain/atoms_0.dump", tmp_path / "atoms.dump", [(" omegax ", " wx ")])
    with pytest.raises(DumpError, match=r"atoms\.dump: the atoms dump lacks the columns \['omegax'\]; found \['id', 'type'"):
        read_lammps(bad, LMP / "plain/pairs_0.dump", **TIME)
    with pytest.raises(DumpError, match=r"has 19 columns .* columns= gives 17 keywords"):
        read_lammps(LMP / "plain/atoms_0.dump", LMP / "plain/pairs_0.dump", columns=LMP_COLUMNS[:17], **TIME)
    with pytest.raises(DumpError, match=r"the dump has 25 columns but compute pair/gran/local force id vel pos writes 18 \(in its fixed order: pos 6, vel 6, id 3, force 3\)"):
        read_liggghts(LIG / "plain/atoms_0.dump", LIG / "plain/pairs_0.dump", keywords=("force", "id", "vel", "pos"), **TIME)
    with pytest.raises(DumpError, match=r"unknown compute pair/gran/local keywords \['contact_point'\]"):
        read_liggghts(LIG / "plain/atoms_0.dump", LIG / "plain/pairs_0.dump",
                      keywords=("pos", "vel", "id", "force", "torque", "delta", "contact_point"), **TIME)


LMP_COLUMNS = ("patom1", "patom2", "dist", "force", "fx", "fy", "fz", *(f"p{k}" for k in range(1, 13)))


def test_keywords_in_another_order_give_the_same_liggghts_dataset():
    a = read_liggghts(LIG / "plain/atoms_0.dump", LIG / "plain/pairs_0.dump", **TIME)
    b = read_liggghts(LIG / "plain/atoms_0.dump", LIG / "plain/pairs_0.dump",
                      keywords=("contactPoint", "delta", "torque", "force", "id", "vel", "pos"), **TIME)
    _same(a, b)


def test_contacts_with_unknown_particle_ids_name_them_and_the_file(tmp_path):
    (_, _, _, _, rows), = _raw(LMP / "plain/pairs_0.dump")
    line = " ".join(rows[3])
    bad = _edit(LMP / "plain/pairs_0.dump", tmp_path / "pairs.dump", [(line, "999 " + " ".join(rows[3][1:]))])
    with pytest.raises(DumpError, match=r"pairs\.dump:13: contacts name particle ids that the atoms dump does not have at their step: \[999\]"):
        read_lammps(LMP / "plain/atoms_0.dump", bad, **TIME)


def test_duplicate_contact_rows_are_an_error(tmp_path):
    (_, count, _, _, rows), = _raw(LMP / "plain/pairs_0.dump")
    line = " ".join(rows[5])
    swapped = " ".join([rows[5][1], rows[5][0]] + rows[5][2:])  # the same pair, the other way round
    bad = _edit(LMP / "plain/pairs_0.dump", tmp_path / "pairs.dump",
                [(f"ENTRIES\n{count}\n", f"ENTRIES\n{count + 1}\n"), (line, line + "\n" + swapped)])
    with pytest.raises(DumpError, match=r"duplicate contact rows for the pair \(\d+, \d+\) at step 0: .*pairs\.dump:15 and .*pairs\.dump:16"):
        read_lammps(LMP / "plain/atoms_0.dump", bad, **TIME)


def test_nan_and_inf_name_the_file_line_and_column(tmp_path):
    (_, _, _, header, rows), = _raw(LMP / "plain/atoms_0.dump")
    row = rows[10]
    changed = row.copy()
    changed[header.index("y")] = "nan"
    bad = _edit(LMP / "plain/atoms_0.dump", tmp_path / "atoms.dump", [(" ".join(row) + "\n", " ".join(changed) + "\n")])
    with pytest.raises(DumpError, match=r"atoms\.dump:20: column 'y' holds nan"):
        read_lammps(bad, LMP / "plain/pairs_0.dump", **TIME)
    (_, _, _, _, pairs), = _raw(LMP / "plain/pairs_0.dump")
    changed = pairs[0].copy()
    changed[16] = "-inf"
    bad = _edit(LMP / "plain/pairs_0.dump", tmp_path / "pairs.dump", [(" ".join(pairs[0]), " ".join(changed))])
    with pytest.raises(DumpError, match=r"pairs\.dump:10: column 'c_pl\[15\] \(xij_x\)' holds -inf"):
        read_lammps(LMP / "plain/atoms_0.dump", bad, **TIME)


def test_inconsistent_boxes_between_the_dumps_are_an_error(tmp_path):
    bad = _edit(LMP / "plain/pairs_0.dump", tmp_path / "pairs.dump", [("9.5250000000000005e-03", "9.6250000000000005e-03")])
    with pytest.raises(DumpError, match=r"the boxes disagree at step 0: cell_xx = .* in .*atoms_0\.dump:1 but .* in .*pairs\.dump:1"):
        read_lammps(LMP / "plain/atoms_0.dump", bad, **TIME)


def test_steps_in_only_one_dump_are_dropped_with_a_warning(three):
    with pytest.warns(DumpWarning, match=r"steps \[160, 320\] are only in the atoms"):
        ds = read_lammps(three / "atoms.dump", LMP / "plain/pairs_0.dump", **TIME)
    assert ds["step"].values.tolist() == [0]


@pytest.mark.parametrize("content, message", [
    (b"", r"the file is empty"),
    (b"\n  \n", r"the file is empty"),
    (bytes(range(256)) * 8, r"a binary file, not a LAMMPS-style text dump"),
    (b"id,x,y,z\n1,0.1,0.2,0.3\n", r":1: not a LAMMPS-style text dump: expected 'ITEM: TIMESTEP'.*found 'id,x,y,z'"),
])
def test_wrong_file_types_are_named(tmp_path, content, message):
    (tmp_path / "bad.dump").write_bytes(content)
    with pytest.raises(DumpError, match=message):
        read_lammps(tmp_path / "bad.dump", LMP / "plain/pairs_0.dump", **TIME)


def test_a_yade_npz_is_recognised(tmp_path):
    np.savez(tmp_path / "snap.npz", pos=np.zeros((2, 3)))
    with pytest.raises(DumpError, match=r"snap\.npz: a zip archive .*fabric\.io\.read_yade"):
        read_lammps(tmp_path / "snap.npz", LMP / "plain/pairs_0.dump", **TIME)


def test_wrong_kind_time_and_corrupt_rows(tmp_path):
    with pytest.raises(DumpError, match=r"expected dump custom/atom \(ITEM: ATOMS\) files: .*pairs_0\.dump is dump local"):
        read_lammps(LMP / "plain/pairs_0.dump", LMP / "plain/pairs_0.dump", **TIME)
    with pytest.raises(DumpError, match=r"no ITEM: TIME .*give the timestep dt="):
        read_lammps(LMP / "plain/atoms_0.dump", LMP / "plain/pairs_0.dump")
    (_, _, _, _, rows), = _raw(LMP / "plain/atoms_0.dump")
    bad = _edit(LMP / "plain/atoms_0.dump", tmp_path / "atoms.dump", [(" ".join(rows[40]) + "\n", " ".join(rows[40][:-1]) + "\n")])
    with pytest.raises(DumpError, match=r"atoms\.dump:50: 18 values where the header names 19 columns"):
        read_dump(bad)
    bad = _edit(LMP / "plain/atoms_0.dump", tmp_path / "atoms2.dump", [(" ".join(rows[41]) + "\n", "x" + " ".join(rows[41]) + "\n")])
    with pytest.raises(DumpError, match=r"atoms2\.dump:51: column 'id' holds 'x42', not a number"):
        read_dump(bad)
    bad = _edit(LMP / "plain/atoms_0.dump", tmp_path / "atoms3.dump", [("ATOMS\n150\n", "ATOMS\n151\n")])
    text = Path(bad).read_text() + _text(LMP / "series/atoms_160.dump.gz")
    Path(bad).write_text(text)
    with pytest.raises(DumpError, match=r"atoms3\.dump:9: snapshot at step 0 declares 151 atoms but has 150 lines"):
        read_dump(bad)


def test_long_numbers_and_irregular_spacing_fall_back_exactly(tmp_path):
    """%.17g values (beyond the kernel's exact fast path) and padded columns."""
    rng = np.random.default_rng(1)
    values = rng.normal(size=(300, 3)) * 1e-3
    body = "".join(f"{k + 1}   {float(v[0])!r} {float(v[1])!r}  {float(v[2])!r}\n" for k, v in enumerate(values))
    text = ("ITEM: TIMESTEP\n5\nITEM: NUMBER OF ATOMS\n300\nITEM: BOX BOUNDS ff ff ff\n0 1\n0 1\n0 1\n"
            f"ITEM: ATOMS id x y z\n{body}")
    (tmp_path / "long.dump").write_text(text)
    dump = read_dump(tmp_path / "long.dump")
    np.testing.assert_array_equal(dump.rows[["x", "y", "z"]].to_numpy(), values)
    assert dump.snapshots["periodic_x"].tolist() == [False]


def test_threads_give_identical_rows(monkeypatch):
    """Bodies split across threads (also inside one snapshot) parse bit for bit as in one pass."""
    import fabric.io.dump as dump

    files = sorted((Path(__file__).parent / "data" / "lammps" / "series").glob("atoms_*.dump.gz"))
    one = read_dump(files, threads=1)
    monkeypatch.setattr(dump, "_MIN_TASK_ROWS", 7)  # many small stretches, cut mid-snapshot
    for threads in (2, 3, 8):
        many = read_dump(files, threads=threads)
        assert list(many.rows.columns) == list(one.rows.columns)
        for c in one.rows:
            assert many.rows[c].to_numpy().tobytes() == one.rows[c].to_numpy().tobytes()
        pd.testing.assert_frame_equal(many.snapshots, one.snapshots)
