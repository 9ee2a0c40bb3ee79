"""``fabric.io.read_lammps`` / ``read_liggghts`` and the dump parser on the real fixtures.

The fixtures (``fixtures/lammps``, ``fixtures/liggghts``, column meanings verified in
``fixtures/README.md``) are read here; the engines are never run. Raw values are read
back from the text with plain Python to check the parser independently.
"""

from __future__ import annotations

import gzip
import hashlib
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import fabric
from fabric.contacts import gather
from fabric.io.dump import DumpError, DumpWarning, box_from_bounds, read_dump
from fabric.io.frames import DIFFERENCED
from fabric.io.lammps import iter_liggghts, read_lammps, read_liggghts


DATA = Path(__file__).parent / "data"
LMP, LIG = DATA / "lammps", DATA / "liggghts"
STEPS = list(range(0, 4641, 160))
TIME = {"dt": 2e-6, "time_origin": 0.08}  # fixtures/README.md: time = 0.08 s + step * 2e-6 s
#: and the particle density of in.triax: the masses that take the half kick off the ghosts' velocities
LIG_TIME = {**TIME, "density": 2650.0}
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
def plain(tmp_path_factory):
    """Step 0 of both series, uncompressed: ``plain.lammps / "atoms_0.dump"`` etc.

    ``gunzip`` of ``series/{atoms,pairs}_0.dump.gz``, byte for byte: the fixtures were
    written by the engines as text and gzipped after (``fixtures/*/make.sh``), so these
    are the files the engines wrote.
    """
    root = tmp_path_factory.mktemp("plain")
    for engine in ("lammps", "liggghts"):
        (root / engine).mkdir()
        for kind in ("atoms", "pairs"):
            packed = (DATA / engine / f"series/{kind}_0.dump.gz").read_bytes()
            (root / engine / f"{kind}_0.dump").write_bytes(gzip.decompress(packed))
    return SimpleNamespace(lammps=root / "lammps", liggghts=root / "liggghts")


#: SHA-256 of the text LIGGGHTS wrote to one file per series (``dump ... atoms_all.dump``
#: every 640 steps in ``fixtures/liggghts/in.triax``, 8 snapshots), before the copies were
#: removed from tests/data: the per-step files of the same steps, concatenated in step
#: order, were checked byte-identical to it (LIGGGHTS appends the same snapshot blocks).
ONE_FILE_SHA256 = {"atoms": "67f31e0345c1c94c87336d956758d5a8ea845f92f949e0d72c6f31c88960618c",
                   "pairs": "7fea4ddc495c5c2c20ee8468040ca1cc4c2d613c83695f1d9d673c51c50955cf"}


def liggghts_one_file(dest, steps=range(0, 4641, 640)):
    """The LIGGGHTS series as one atoms and one pairs file of many snapshots (gzip), in ``dest``.

    Made by concatenating ``series/{kind}_<step>.dump.gz`` in step order: a dump writing
    every snapshot to one file appends exactly these blocks (checked against the engine's
    own one-file output: :data:`ONE_FILE_SHA256`).
    """
    out = []
    for kind in ("atoms", "pairs"):
        text = b"".join(gzip.decompress((LIG / f"series/{kind}_{s}.dump.gz").read_bytes()) for s in steps)
        if list(steps) == list(range(0, 4641, 640)):
            assert hashlib.sha256(text).hexdigest() == ONE_FILE_SHA256[kind]
        path = Path(dest) / f"{kind}_all.dump.gz"
        path.write_bytes(gzip.compress(text, mtime=0))
        out.append(path)
    return tuple(out)


@pytest.fixture(scope="module")
def lammps():
    return read_lammps(LMP / "series/atoms_*.dump.gz", LMP / "series/pairs_*.dump.gz", **TIME)


@pytest.fixture(scope="module")
def liggghts():
    return read_liggghts(LIG / "series/atoms_*.dump.gz", LIG / "series/pairs_*.dump.gz", **LIG_TIME)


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


def _half_unit(values, digits=10):
    """Half a unit in the last of ``digits`` significant digits (what ``%.10g`` leaves)."""
    a = np.abs(values)
    return np.where(a > 0, 0.5 * 10.0 ** (np.floor(np.log10(np.where(a > 0, a, 1.0))) - digits + 1), 0.0)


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
    # LIGGGHTS's contact point is next to id1 (i); ours next to p: equal up to a cell. Both are
    # (x_i r_j + x_j,img r_i)/(r_i + r_j): positions ~1e-2 m at %.10g carry 5e-12 m, the point
    # thrice that (two positions and its own digits), the fitted box < 2e-11 m per cell crossed
    gap = _minimum_image(point - engine, liggghts, t)
    crossing = (np.abs(liggghts["image"].values[t, c]) > 0).any(axis=1)
    assert crossing.sum() > 2000
    assert np.abs(gap).max() < 2e-11 + 2e-11
    # overlap r_i + r_j - |branch|: the two positions' digits (sqrt(3) x 1e-11 m) and the box
    np.testing.assert_allclose(liggghts["overlap"].values[t, c], raw["c_pgl[22]"].to_numpy(), rtol=0,
                               atol=np.sqrt(3) * 1e-11 + 2e-11)
    # and the force: 'force' on i split along the branch, stored on q
    total = liggghts["force_normal"] + liggghts["force_tangential"]
    np.testing.assert_allclose(total.values[t, c], s[:, None] * -raw[["c_pgl[16]", "c_pgl[17]", "c_pgl[18]"]].to_numpy(),
                               rtol=1e-12, atol=1e-15)
    assert np.abs((liggghts["force_tangential"] * liggghts["normal"]).sum("i")).max() < 1e-12


def test_liggghts_image_velocity_matches_its_own_v_j(liggghts):
    """Cols 10-12 are v of j's image next to i, as the ghost was communicated: v_j + (dH/dt) k
    half a step old (v_j(t + dt/2), but at the setup snapshot, step 0). With the half kick
    dt/2 f_j/m_j taken off (m = 4/3 pi r^3 2650), ours equals it to the velocities' digits."""
    raw = _rows(LIG / "series/pairs_*.dump.gz")
    a, b = raw["c_pgl[13]"].to_numpy().astype(int), raw["c_pgl[14]"].to_numpy().astype(int)
    step = raw["step"].to_numpy()
    t, c, s = _locate(liggghts, step, a, b)
    atoms = _rows(LIG / "series/atoms_*.dump.gz").set_index(["step", "id"]).loc[list(zip(step, b))]
    mass = 4 / 3 * np.pi * atoms["radius"].to_numpy() ** 3 * 2650.0
    kick = 0.5 * TIME["dt"] * atoms[["fx", "fy", "fz"]].to_numpy() / mass[:, None]
    crossing = (np.abs(liggghts["image"].values[t, c]) > 0).any(axis=1)
    stale = crossing & (step > 0)  # ghosts (not an owned j), not at the setup snapshot
    ghost = raw[[f"c_pgl[{k}]" for k in (10, 11, 12)]].to_numpy()
    engine = ghost + np.where(stale[:, None], kick, 0.0) - raw[[f"c_pgl[{k}]" for k in (7, 8, 9)]].to_numpy()
    errors = {}
    for with_rate in (True, False):
        ds = liggghts if with_rate else gather(liggghts.assign(cell_rate=0 * liggghts["cell_rate"]))
        ours = (ds["velocity_q"] - ds["velocity_p"]).values[t, c] * s[:, None]
        errors[with_rate] = np.abs(ours - engine).max()
    # the ghost's and j's velocities at %.10g (half a unit in the 10th digit each), in the row and
    # in the fitted rate (at most the worst row's); without the box rate: 5.8e-2 m/s
    digits = _half_unit(ghost) + _half_unit(atoms[["vx", "vy", "vz"]].to_numpy())
    assert errors[True] <= 2 * digits.max() and errors[False] > 4e-2


@pytest.mark.parametrize("engine", ["lammps", "liggghts"])
def test_boundary_contacts_move_like_interior_ones_once_the_box_rate_is_in(engine, request):
    ds = request.getfixturevalue(engine)
    crossing = (np.abs(ds["image"].fillna(0)) > 0).any("i").values
    active = ds["active"].values
    if engine == "lammps":
        assert ds.attrs["cell_rate_source"] == DIFFERENCED
    else:
        assert ds.attrs["cell_rate_source"].startswith("h_rate from the ghosts' velocities")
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


def test_gzip_and_plain_give_identical_datasets(tmp_path, plain):
    for engine, reader in (("lammps", read_lammps), ("liggghts", read_liggghts)):
        root, text = DATA / engine, getattr(plain, engine)
        unpacked = reader(text / "atoms_0.dump", text / "pairs_0.dump", **TIME)
        packed = reader(root / "series/atoms_0.dump.gz", root / "series/pairs_0.dump.gz", **TIME)
        _same(unpacked, packed)
    # compression is told by the magic bytes, not the name
    shutil.copy(LMP / "series/atoms_0.dump.gz", tmp_path / "atoms.txt")
    shutil.copy(plain.lammps / "pairs_0.dump", tmp_path / "pairs.dump.gz")
    swapped = read_lammps(tmp_path / "atoms.txt", tmp_path / "pairs.dump.gz", **TIME)
    _same(swapped, read_lammps(plain.lammps / "atoms_0.dump", plain.lammps / "pairs_0.dump", **TIME))


def test_many_snapshots_per_file_equal_one_per_file(tmp_path):
    steps = list(range(0, 4641, 640))
    atoms, pairs = liggghts_one_file(tmp_path)
    together = read_liggghts(atoms, pairs, erate=ERATE, erate_start=0, **TIME)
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


def test_triclinic_units_time_and_scaled_coordinates_are_read(tmp_path, plain):
    step, count, _, header, rows = _raw(plain.lammps / "atoms_0.dump")[0]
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
    pairs = _text(plain.lammps / "pairs_0.dump").splitlines(keepends=True)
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


def test_missing_columns_are_named_with_the_columns_found(tmp_path, plain):
    bad = _edit(plain.lammps / "atoms_0.dump", tmp_path / "atoms.dump", [(" omegax ", " wx ")])
    with pytest.raises(DumpError, match=r"atoms\.dump: the atoms dump lacks the columns \['omegax'\]; found \['id', 'type'"):
        read_lammps(bad, plain.lammps / "pairs_0.dump", **TIME)
    with pytest.raises(DumpError, match=r"has 19 columns .* keywords= gives 17 keywords"):
        read_lammps(plain.lammps / "atoms_0.dump", plain.lammps / "pairs_0.dump", keywords=LMP_COLUMNS[:17], **TIME)
    with pytest.raises(DumpError, match=r"the dump has 25 columns but compute pair/gran/local force id vel pos writes 18 \(in its fixed order: pos 6, vel 6, id 3, force 3\)"):
        read_liggghts(plain.liggghts / "atoms_0.dump", plain.liggghts / "pairs_0.dump", keywords=("force", "id", "vel", "pos"), **TIME)
    with pytest.raises(DumpError, match=r"unknown compute pair/gran/local keywords \['contact_point'\]"):
        read_liggghts(plain.liggghts / "atoms_0.dump", plain.liggghts / "pairs_0.dump",
                      keywords=("pos", "vel", "id", "force", "torque", "delta", "contact_point"), **TIME)


LMP_COLUMNS = ("patom1", "patom2", "dist", "force", "fx", "fy", "fz", *(f"p{k}" for k in range(1, 13)))


def test_the_old_columns_name_still_reads_and_says_it_goes(plain):
    """``columns=`` is the old name of ``keywords=`` (one release): the same dataset, a
    DeprecationWarning, and an error when both are given."""
    files = (plain.lammps / "atoms_0.dump", plain.lammps / "pairs_0.dump")
    new = read_lammps(*files, keywords=LMP_COLUMNS, **TIME)
    with pytest.warns(DeprecationWarning, match=r"read_lammps\(columns=\.\.\.\) is deprecated: use keywords="):
        old = read_lammps(*files, columns=LMP_COLUMNS, **TIME)
    xr.testing.assert_identical(old, new)
    with pytest.warns(DeprecationWarning, match=r"iter_lammps\(columns=\.\.\.\) is deprecated: use keywords="):
        (block,) = fabric.io.iter_lammps(*files, columns=LMP_COLUMNS, **TIME)
    assert block.attrs["contact_columns"] == new.attrs["contact_columns"]
    with pytest.raises(TypeError, match="got both columns= .deprecated. and keywords="):
        read_lammps(*files, keywords=LMP_COLUMNS, columns=LMP_COLUMNS, **TIME)


def test_keywords_in_another_order_give_the_same_liggghts_dataset(plain):
    a = read_liggghts(plain.liggghts / "atoms_0.dump", plain.liggghts / "pairs_0.dump", **TIME)
    b = read_liggghts(plain.liggghts / "atoms_0.dump", plain.liggghts / "pairs_0.dump",
                      keywords=("contactPoint", "delta", "torque", "force", "id", "vel", "pos"), **TIME)
    _same(a, b)


def test_contacts_with_unknown_particle_ids_name_them_and_the_file(tmp_path, plain):
    (_, _, _, _, rows), = _raw(plain.lammps / "pairs_0.dump")
    line = " ".join(rows[3])
    bad = _edit(plain.lammps / "pairs_0.dump", tmp_path / "pairs.dump", [(line, "999 " + " ".join(rows[3][1:]))])
    with pytest.raises(DumpError, match=r"pairs\.dump:13: contacts name particle ids that the atoms dump does not have at their step: \[999\]"):
        read_lammps(plain.lammps / "atoms_0.dump", bad, **TIME)


def test_liggghts_contacts_with_unknown_particle_ids_name_them_and_the_file(tmp_path, plain):
    """The LIGGGHTS read builds its particle lookup once (images, radii, this check): an id2
    the atoms lack at the step is still the reader's error, naming the file and line."""
    (_, _, _, _, rows), = _raw(plain.liggghts / "pairs_0.dump")
    line = " ".join(rows[3])
    bad = _edit(plain.liggghts / "pairs_0.dump", tmp_path / "pairs.dump",
                [(line, " ".join([*rows[3][:13], "999", *rows[3][14:]]))])
    with pytest.raises(DumpError, match=r"pairs\.dump:13: contacts name particle ids that the atoms dump does not have at their step: \[999\]"):
        read_liggghts(plain.liggghts / "atoms_0.dump", bad, **LIG_TIME)


def test_duplicate_contact_rows_are_an_error(tmp_path, plain):
    (_, count, _, _, rows), = _raw(plain.lammps / "pairs_0.dump")
    line = " ".join(rows[5])
    swapped = " ".join([rows[5][1], rows[5][0]] + rows[5][2:])  # the same pair, the other way round
    bad = _edit(plain.lammps / "pairs_0.dump", tmp_path / "pairs.dump",
                [(f"ENTRIES\n{count}\n", f"ENTRIES\n{count + 1}\n"), (line, line + "\n" + swapped)])
    with pytest.raises(DumpError, match=r"duplicate contact rows for the pair \(\d+, \d+\) at step 0: .*pairs\.dump:15 and .*pairs\.dump:16"):
        read_lammps(plain.lammps / "atoms_0.dump", bad, **TIME)


def test_nan_and_inf_name_the_file_line_and_column(tmp_path, plain):
    (_, _, _, header, rows), = _raw(plain.lammps / "atoms_0.dump")
    row = rows[10]
    changed = row.copy()
    changed[header.index("y")] = "nan"
    bad = _edit(plain.lammps / "atoms_0.dump", tmp_path / "atoms.dump", [(" ".join(row) + "\n", " ".join(changed) + "\n")])
    with pytest.raises(DumpError, match=r"atoms\.dump:20: column 'y' holds nan"):
        read_lammps(bad, plain.lammps / "pairs_0.dump", **TIME)
    (_, _, _, _, pairs), = _raw(plain.lammps / "pairs_0.dump")
    changed = pairs[0].copy()
    changed[16] = "-inf"
    bad = _edit(plain.lammps / "pairs_0.dump", tmp_path / "pairs.dump", [(" ".join(pairs[0]), " ".join(changed))])
    with pytest.raises(DumpError, match=r"pairs\.dump:10: column 'c_pl\[15\] \(xij_x\)' holds -inf"):
        read_lammps(plain.lammps / "atoms_0.dump", bad, **TIME)


def test_inconsistent_boxes_between_the_dumps_are_an_error(tmp_path, plain):
    bad = _edit(plain.lammps / "pairs_0.dump", tmp_path / "pairs.dump", [("9.5250000000000005e-03", "9.6250000000000005e-03")])
    with pytest.raises(DumpError, match=r"the boxes disagree at step 0: cell_xx = .* in .*atoms_0\.dump:1 but .* in .*pairs\.dump:1"):
        read_lammps(plain.lammps / "atoms_0.dump", bad, **TIME)


def test_steps_in_only_one_dump_are_dropped_with_a_warning(three, plain):
    with pytest.warns(DumpWarning, match=r"steps \[160, 320\] are only in the atoms"):
        ds = read_lammps(three / "atoms.dump", plain.lammps / "pairs_0.dump", **TIME)
    assert ds["step"].values.tolist() == [0]


@pytest.mark.parametrize("content, message", [
    (b"", r"the file is empty"),
    (b"\n  \n", r"the file is empty"),
    (bytes(range(256)) * 8, r"a binary file, not a LAMMPS-style text dump"),
    (b"id,x,y,z\n1,0.1,0.2,0.3\n", r":1: not a LAMMPS-style text dump: expected 'ITEM: TIMESTEP'.*found 'id,x,y,z'"),
])
def test_wrong_file_types_are_named(tmp_path, content, message, plain):
    (tmp_path / "bad.dump").write_bytes(content)
    with pytest.raises(DumpError, match=message):
        read_lammps(tmp_path / "bad.dump", plain.lammps / "pairs_0.dump", **TIME)


def test_a_yade_npz_is_recognised(tmp_path, plain):
    np.savez(tmp_path / "snap.npz", pos=np.zeros((2, 3)))
    with pytest.raises(DumpError, match=r"snap\.npz: a zip archive .*fabric\.io\.read_yade"):
        read_lammps(tmp_path / "snap.npz", plain.lammps / "pairs_0.dump", **TIME)


def test_wrong_kind_time_and_corrupt_rows(tmp_path, plain):
    with pytest.raises(DumpError, match=r"expected dump custom/atom \(ITEM: ATOMS\) files: .*pairs_0\.dump is dump local"):
        read_lammps(plain.lammps / "pairs_0.dump", plain.lammps / "pairs_0.dump", **TIME)
    with pytest.raises(DumpError, match=r"no ITEM: TIME .*give the timestep dt="):
        read_lammps(plain.lammps / "atoms_0.dump", plain.lammps / "pairs_0.dump")
    (_, _, _, _, rows), = _raw(plain.lammps / "atoms_0.dump")
    bad = _edit(plain.lammps / "atoms_0.dump", tmp_path / "atoms.dump", [(" ".join(rows[40]) + "\n", " ".join(rows[40][:-1]) + "\n")])
    with pytest.raises(DumpError, match=r"atoms\.dump:50: 18 values where the header names 19 columns"):
        read_dump(bad)
    bad = _edit(plain.lammps / "atoms_0.dump", tmp_path / "atoms2.dump", [(" ".join(rows[41]) + "\n", "x" + " ".join(rows[41]) + "\n")])
    with pytest.raises(DumpError, match=r"atoms2\.dump:51: column 'id' holds 'x42', not a number"):
        read_dump(bad)
    bad = _edit(plain.lammps / "atoms_0.dump", tmp_path / "atoms3.dump", [("ATOMS\n150\n", "ATOMS\n151\n")])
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
    from fabric.io import dump_parse

    files = sorted((Path(__file__).parent / "data" / "lammps" / "series").glob("atoms_*.dump.gz"))
    one = read_dump(files, threads=1)
    monkeypatch.setattr(dump_parse, "_MIN_TASK_ROWS", 7)  # many small stretches, cut mid-snapshot
    for threads in (2, 3, 8):
        many = read_dump(files, threads=threads)
        assert list(many.rows.columns) == list(one.rows.columns)
        for c in one.rows:
            assert many.rows[c].to_numpy().tobytes() == one.rows[c].to_numpy().tobytes()
        pd.testing.assert_frame_equal(many.snapshots, one.snapshots)


# ----------------------------------------------------------------------------- rolling and twisting resistance


#: ``rolling sds 1e3 0.1 0.1`` (LAMMPS) and ``coefficientRollingFriction 0.1`` (LIGGGHTS epsd2).
MU_ROLL = 0.1


def _lever_torque_on_id1(ds, t, c, s):
    """Moment of the tangential force about id1's centre with the engines' lever R - delta/2.

    LAMMPS (``dist_to_contact = radi - 0.5*delta``) and LIGGGHTS (``cri``) both use it;
    ``s`` is +1 where id1 = p. ``force_tangential`` acts on q, so on id1 it is ``-s`` times
    that, at ``(R - delta/2) s n`` from id1's centre.
    """
    n, ft, overlap = ds["normal"].values[t, c], ds["force_tangential"].values[t, c], ds["overlap"].values[t, c]
    radius = np.where(s > 0, ds["radius_p"].values[t, c], ds["radius_q"].values[t, c])
    return (radius - overlap / 2)[:, None] * np.cross(s[:, None] * n, -s[:, None] * ft)


def test_lammps_rolling_force_and_twisting_torque_equal_the_raw_text(lammps):
    """p5-p7 (the rolling "force" F_r of pair_style granular) and p9 (its signed twisting torque).

    LAMMPS applies R_eff n_ij x F_r to i and the opposite to j (n_ij = (x_i - x_j)/|.|), and
    F_r = -k_r xi - gamma_r v_rl does not change when i and j are relabelled: the same couple
    whichever atom is i. So ``force_rolling`` = -F_r on every row (the force at the contact
    point, lever R_eff, that gives q that torque) and never flips; p9 n_ij on i is p9 n on q.
    """
    for step in (2400, 4640):
        (_, _, _, _, rows), = _raw(LMP / f"series/pairs_{step}.dump.gz")
        swapped = [r for r in rows if int(float(r[0])) > int(float(r[1]))]
        twisted = [r for r in rows if float(r[15]) != 0.0]
        assert len(swapped) > 100 and len(twisted) > 5
        for row in rows[:3] + swapped[:3] + twisted[:3]:
            a, b = int(float(row[0])), int(float(row[1]))
            (t,), (c,), (s,) = _locate(lammps, np.array([step]), np.array([a]), np.array([b]))
            f_r = np.array([float(v) for v in row[11:14]])
            np.testing.assert_array_equal(lammps["force_rolling"].values[t, c], -f_r)
            assert float(lammps["torque_twisting"][t, c]) == float(row[15])
            rp, rq = float(lammps["radius_p"][t, c]), float(lammps["radius_q"][t, c])
            x_ij = np.array([float(v) for v in row[16:19]])
            on_i = rp * rq / (rp + rq) * np.cross(x_ij / np.linalg.norm(x_ij), f_r)
            on_q = on_i if s < 0 else -on_i  # i = q when id1 > id2
            np.testing.assert_allclose(lammps["torque_rolling"].values[t, c], on_q, rtol=0,
                                       atol=1e-3 * np.abs(on_q).max())  # p10-p12 vs the dumped x: ~1e-4
    # every row at once: no sign follows the p < q ordering
    raw = _rows(LMP / "series/pairs_*.dump.gz")
    a, b = raw["c_prl[1]"].to_numpy().astype(int), raw["c_prl[2]"].to_numpy().astype(int)
    t, c, s = _locate(lammps, raw["step"].to_numpy(), a, b)
    assert 0.3 < np.mean(s < 0) < 0.7
    np.testing.assert_array_equal(lammps["force_rolling"].values[t, c], -raw[["c_pl[10]", "c_pl[11]", "c_pl[12]"]].to_numpy())
    np.testing.assert_array_equal(lammps["torque_twisting"].values[t, c], raw["c_pl[14]"].to_numpy())
    assert lammps["force_rolling"].attrs["units"] == "N" and lammps["torque_twisting"].attrs["units"] == "N m"
    fabric.validate(lammps)


def test_lammps_rolling_torque_sign_balances_the_atoms_torques(lammps):
    """The atoms dump's tqx tqy tqz against the contacts' torques in fabric's convention.

    Per particle: the tangential force's moment (lever R - delta/2) + torque_rolling on q
    (minus on p) + torque_twisting n on q (minus on p). What is left is the twisting torque
    that this LAMMPS version does not report (its single() zeroes p9 below the Coulomb
    limit); the conventions a force on i would suggest, flipping on swapped pairs, or the
    opposite sign, leave three to six times more.
    """
    atoms = _rows(LMP / "series/atoms_*.dump.gz")
    shape = (lammps.sizes["time"], lammps.sizes["particle"], 3)
    assert (atoms["id"].to_numpy().reshape(shape[:2]) == lammps["particle"].values).all()
    engine = atoms[["tqx", "tqy", "tqz"]].to_numpy().reshape(shape)
    raw = _rows(LMP / "series/pairs_*.dump.gz")
    a, b = raw["c_prl[1]"].to_numpy().astype(int), raw["c_prl[2]"].to_numpy().astype(int)
    t, c, s = _locate(lammps, raw["step"].to_numpy(), a, b)
    n = lammps["normal"].values[t, c]
    tangential_i = _lever_torque_on_id1(lammps, t, c, s)  # the same moment on both (lever R - delta/2 each)
    radius_j = np.where(s > 0, lammps["radius_q"].values[t, c], lammps["radius_p"].values[t, c])
    radius_i = np.where(s > 0, lammps["radius_p"].values[t, c], lammps["radius_q"].values[t, c])
    tangential_j = tangential_i * ((radius_j - lammps["overlap"].values[t, c] / 2)
                                   / (radius_i - lammps["overlap"].values[t, c] / 2))[:, None]
    twist_q = lammps["torque_twisting"].values[t, c][:, None] * n
    ids = lammps["particle"].values
    i_index, j_index = np.searchsorted(ids, a), np.searchsorted(ids, b)

    def residual(rolling_q):
        on_i = tangential_i - s[:, None] * (rolling_q + twist_q)  # id1 = p (s > 0): p gets minus
        on_j = tangential_j + s[:, None] * (rolling_q + twist_q)
        total = np.zeros(shape)
        np.add.at(total, (t, i_index), on_i)
        np.add.at(total, (t, j_index), on_j)
        return float(np.sqrt(np.mean((total - engine) ** 2)))

    rolling = lammps["torque_rolling"].values[t, c]
    ours = residual(rolling)
    others = {"flipped on swapped pairs": residual(s[:, None] * rolling), "opposite": residual(-rolling),
              "none": residual(0 * rolling)}
    assert all(ours < 0.4 * other for other in others.values()), (ours, others)


def test_only_the_mapped_columns_give_rolling_and_twisting(plain):
    """Without p5-p9 in the column map, no rolling or twisting variable; p9 alone gives its own."""
    header = ["c_prl[1]", "c_prl[2]"] + [f"c_pl[{k}]" for k in range(1, 18)]
    full = dict(zip(header, LMP_COLUMNS))
    without = {h: k for h, k in full.items() if k not in ("p5", "p6", "p7", "p8", "p9")}
    names = ("force_rolling", "torque_rolling", "torque_twisting")
    ds = read_lammps(plain.lammps / "atoms_0.dump", plain.lammps / "pairs_0.dump", keywords=without, **TIME)
    assert not any(n in ds for n in names) and "force_tangential" in ds
    only_twist = read_lammps(plain.lammps / "atoms_0.dump", plain.lammps / "pairs_0.dump",
                             keywords={**without, "c_pl[14]": "p9"}, **TIME)
    assert "torque_twisting" in only_twist and "force_rolling" not in only_twist
    everything = read_lammps(plain.lammps / "atoms_0.dump", plain.lammps / "pairs_0.dump", keywords=full, **TIME)
    assert all(n in everything for n in names)
    _same(everything.drop_vars(list(names)), ds)


def _flattened(atoms, out):
    """The atoms dump with z, vz, omegax, omegay set to 0 (what a 2D run writes): planar=True
    on the 3D original is an error now; the planar reader never used these columns."""
    opener = gzip.open if str(atoms).endswith(".gz") else open
    with opener(atoms, "rt") as f:
        lines = f.read().splitlines()
    names = next(line for line in lines if line.startswith("ITEM: ATOMS")).split()[2:]
    flat = [names.index(c) for c in ("z", "vz", "omegax", "omegay")]
    body = False
    for k, line in enumerate(lines):
        if body and not line.startswith("ITEM:"):
            v = line.split()
            for c in flat:
                v[c] = "0"
            lines[k] = " ".join(v)
        body = line.startswith("ITEM: ATOMS") or (body and not line.startswith("ITEM:"))
    Path(out).write_text("\n".join(lines) + "\n")
    return out


def test_planar_lammps_keeps_rolling_in_the_plane(plain, tmp_path):
    """dimension 2: force_rolling has x, y; torque_rolling is the z torque; no twisting."""
    atoms = _flattened(plain.lammps / "atoms_0.dump", tmp_path / "atoms_0.dump")
    ds = read_lammps(atoms, plain.lammps / "pairs_0.dump", planar=True, **TIME)
    assert ds["force_rolling"].dims == ("time", "contact", "i") and ds.sizes["i"] == 2
    assert ds["torque_rolling"].dims == ("time", "contact") and "torque_twisting" not in ds
    raw = _rows(plain.lammps / "pairs_0.dump")
    a, b = raw["c_prl[1]"].to_numpy().astype(int), raw["c_prl[2]"].to_numpy().astype(int)
    t, c, _ = _locate(ds, raw["step"].to_numpy(), a, b)
    np.testing.assert_array_equal(ds["force_rolling"].values[t, c], -raw[["c_pl[10]", "c_pl[11]"]].to_numpy())

    def pad(v):  # (..., 2) -> (..., 3), z = 0
        return np.concatenate([v, np.zeros(v.shape[:-1] + (1,))], axis=-1)

    reff = (ds["radius_p"] * ds["radius_q"] / (ds["radius_p"] + ds["radius_q"])).values
    expected = -reff * np.cross(pad(ds["normal"].values), pad(ds["force_rolling"].values))[..., 2]
    np.testing.assert_allclose(ds["torque_rolling"].values, expected, rtol=1e-14, atol=0)
    fabric.validate(ds)


def test_liggghts_rolling_torque_is_its_torque_less_the_tangential_moment(liggghts):
    """pair/gran/local ``torque``: the whole torque on i (epsd2 rolling friction included).

    Rebuilt from the dataset, row by row: the tangential force's moment about id1 (lever
    R - delta/2) plus torque_rolling on id1 (+ on q, - on p). And the rolling torque is
    the epsd2 spring torque, capped at full mobilisation rmu |F_n| R_eff.
    """
    raw = _rows(LIG / "series/pairs_*.dump.gz")
    a, b = raw["c_pgl[13]"].to_numpy().astype(int), raw["c_pgl[14]"].to_numpy().astype(int)
    t, c, s = _locate(liggghts, raw["step"].to_numpy(), a, b)
    engine = raw[["c_pgl[19]", "c_pgl[20]", "c_pgl[21]"]].to_numpy()
    rolling = liggghts["torque_rolling"].values[t, c]
    rebuilt = _lever_torque_on_id1(liggghts, t, c, s) - s[:, None] * rolling
    np.testing.assert_allclose(rebuilt, engine, rtol=0, atol=1e-12 * np.abs(engine).max())
    rp, rq = liggghts["radius_p"].values[t, c], liggghts["radius_q"].values[t, c]
    limit = MU_ROLL * np.linalg.norm(liggghts["force_normal"].values[t, c], axis=-1) * rp * rq / (rp + rq)
    ratio = np.linalg.norm(rolling, axis=-1) / limit
    assert ratio.max() < 1.005  # the dumps' 10 digits
    assert np.mean(ratio > 0.99) > 0.5  # most contacts roll at full mobilisation in this test
    assert liggghts["torque_rolling"].attrs["units"] == "N m"
    assert "force_rolling" not in liggghts and "torque_twisting" not in liggghts
    fabric.validate(liggghts)


def test_liggghts_without_rolling_friction_has_no_rolling_torque():
    """tests/data/liggghts/walls has no rolling friction: the dumped torque (pairs and mesh
    walls) is the tangential moment alone, so torque_rolling vanishes to rounding; the
    lever R instead of R - delta/2 would leave 1e-3 of the torque."""
    ds = read_liggghts(LIG / "walls/atoms_*.dump.gz", LIG / "walls/pairs_*.dump.gz",
                       wall_contacts=LIG / "walls/walls_*.dump.gz", dt=2e-6)
    wall = ds["q_is_wall"].values
    active = ds["active"].values
    scales = [np.abs(rows[[f"{name}[{k}]" for k in (19, 20, 21)]].to_numpy()).max() for rows, name in
              ((_rows(LIG / "walls/pairs_*.dump.gz"), "c_pgl"), (_rows(LIG / "walls/walls_*.dump.gz"), "c_wgl"))]
    assert min(scales) > 1e-7  # N m: the dumped torques on i are not zero
    scale = min(scales)
    rolling = np.linalg.norm(ds["torque_rolling"].values, axis=-1)
    for part in (wall, ~wall):
        assert (active[:, part]).sum() > 50
        assert np.nanmax(rolling[:, part]) < 1e-8 * scale
    assert np.isfinite(rolling[active]).all()
    shifted = ds["overlap"] / 2 * np.abs(ds["force_tangential"]).max("i")  # what lever R would add, order
    assert float(shifted.where(ds["active"]).max()) > 1e3 * np.nanmax(rolling)


def test_liggghts_keywords_without_torque_give_no_rolling_torque(tmp_path, plain):
    """The dump cut to ``pos vel id force delta contactPoint`` (columns 19-21 removed)."""
    lines = (plain.liggghts / "pairs_0.dump").read_text().splitlines()
    header = lines[8].split()
    kept = [k for k in range(len(header) - 2) if k not in (18, 19, 20)]
    body = [" ".join(r.split()[k] for k in kept) for r in lines[9:]]
    cut = lines[:8] + [" ".join(header[:2] + [f"c_pgl[{k + 1}]" for k in range(len(kept))])] + body
    (tmp_path / "pairs.dump").write_text("\n".join(cut) + "\n")
    ds = read_liggghts(plain.liggghts / "atoms_0.dump", tmp_path / "pairs.dump",
                       keywords=("pos", "vel", "id", "force", "delta", "contactPoint"), **TIME)
    full = read_liggghts(plain.liggghts / "atoms_0.dump", plain.liggghts / "pairs_0.dump", **TIME)
    assert "torque_rolling" not in ds and "torque_rolling" in full
    xr.testing.assert_identical(ds.drop_attrs(), full.drop_vars("torque_rolling").drop_attrs())


# ----------------------------------------------------------------------------- walls, block by block


WALLS = LIG / "walls"  # fixtures/liggghts/make_walls.sh: 18 spheres on a sliding mesh, 21 snapshots
WALL_STEPS = list(range(0, 10001, 500))


def walls_series(walls=None, **options):
    """``(atoms, contacts), options`` of the walls fixture for read_liggghts / iter_liggghts."""
    return ((str(WALLS / "atoms_*.dump.gz"), str(WALLS / "pairs_*.dump.gz")),
            {"wall_contacts": str(WALLS / "walls_*.dump.gz") if walls is None else walls, "dt": 2e-6, **options})


def walls_without_contacts(dest, empty):
    """The wall series with no wall contact at the steps ``empty`` (as LIGGGHTS writes a
    snapshot of ``dump local`` without entries: its header, ``NUMBER OF ENTRIES`` 0)."""
    for step in WALL_STEPS:
        text = gzip.decompress((WALLS / f"walls_{step}.dump.gz").read_bytes())
        if step in empty:
            lines = text.split(b"\n")
            assert lines[2] == b"ITEM: NUMBER OF ENTRIES" and lines[8].startswith(b"ITEM: ENTRIES")
            text = b"\n".join(lines[:3] + [b"0"] + lines[4:9]) + b"\n"
        (Path(dest) / f"walls_{step}.dump.gz").write_bytes(gzip.compress(text, mtime=0))
    return str(Path(dest) / "walls_*.dump.gz")


def assert_blocks_are_slices(blocks, whole):
    """Each block is ``whole`` at its times, on the contacts active in them (found by (p, q)).

    Returns the set of ``(p, q)`` seen in more than one block (contacts that cross blocks).
    """
    columns = pd.MultiIndex.from_arrays([whole["p"].values, whole["q"].values])
    start, seen, again = 0, set(), set()
    for ds in blocks:
        stop = start + ds.sizes["time"]
        part = whole.isel(time=slice(start, stop))
        c = columns.get_indexer(pd.MultiIndex.from_arrays([ds["p"].values, ds["q"].values]))
        assert (c >= 0).all()
        assert sorted(c.tolist()) == np.flatnonzero(part["active"].values.any(axis=0)).tolist()
        xr.testing.assert_identical(ds, part.isel(contact=c))  # attributes included
        keys = set(zip(ds["p"].values.tolist(), ds["q"].values.tolist()))
        again |= keys & seen
        seen |= keys
        start = stop
    assert start == whole.sizes["time"] and len(seen) == whole.sizes["contact"]
    return again


@pytest.mark.parametrize("block", [1, 3, 8])
def test_iter_liggghts_streams_the_wall_contacts_of_read_liggghts(block):
    sources, options = walls_series()
    whole = read_liggghts(*sources, **options)
    blocks = list(iter_liggghts(*sources, block=block, **options))
    assert [b.sizes["time"] for b in blocks[:-1]] == [block] * (len(blocks) - 1)
    crossing = assert_blocks_are_slices(blocks, whole)
    wall = whole["q_is_wall"].values
    assert wall.sum() >= 10 and (whole["q"].values[wall] == -1).all()  # mesh 0: q = -1 - 0
    assert (whole["q"].values[~wall] > whole["p"].values[~wall]).all()
    if block < len(WALL_STEPS):
        assert any(q < 0 for _, q in crossing)  # a wall contact spans blocks with one identity
    for ds in blocks:
        assert "q_is_wall" in ds.coords and "torque_rolling" in ds and "wall_velocity" in ds
        np.testing.assert_array_equal(ds["q"].values < 0, ds["q_is_wall"].values)
    assert "walls: compute wall/gran/local from" in blocks[0].attrs["contact_columns"]
    assert blocks[0].attrs["wall_contacts"] == whole.attrs["wall_contacts"]


def test_iter_liggghts_drops_the_walls_and_checks_the_option():
    sources, options = walls_series()
    dropped = read_liggghts(*sources, **options, walls="drop")
    assert "q_is_wall" not in dropped.coords and (dropped["q"].values > 0).all()
    assert_blocks_are_slices(list(iter_liggghts(*sources, block=4, walls="drop", **options)), dropped)
    pairs_only = read_liggghts(*sources, dt=2e-6)
    xr.testing.assert_identical(dropped.drop_attrs(), pairs_only.drop_attrs())
    with pytest.raises(ValueError, match="walls must be 'keep' or 'drop', not 'skip'"):
        next(iter_liggghts(*sources, walls="skip", **options))
    with pytest.raises(DumpError, match="reading wall contacts needs the 'pos' and 'id' keywords"):
        next(iter_liggghts(*sources, wall_keywords=("vel", "id", "force"), **options))


def test_blocks_without_wall_contacts_still_carry_the_wall_variables(tmp_path):
    """Steps 0-1500 with no wall contact: those blocks get q_is_wall False and NaN wall
    state, as the one-shot dataset has for its particle pairs, so all blocks fit one archive."""
    sources, options = walls_series(walls_without_contacts(tmp_path, WALL_STEPS[:4]))
    whole = read_liggghts(*sources, **options)
    assert not whole["active"].values[:4, whole["q_is_wall"].values].any()
    blocks = list(iter_liggghts(*sources, block=2, **options))
    assert not blocks[0]["q_is_wall"].values.any() and np.isnan(blocks[0]["wall_normal"].values).all()
    assert blocks[-1]["q_is_wall"].values.any()
    assert_blocks_are_slices(blocks, whole)
