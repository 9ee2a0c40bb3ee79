"""Boundary contacts of ``read_liggghts`` equal LIGGGHTS's own, on the servo-controlled fixture.

``tests/data/liggghts/servo`` (``fixtures/liggghts/in.servo``, fixtures/README.md): 150
spheres in a periodic box whose lateral erate is re-issued every 200 steps from a pressure
feedback; dumps every 150 steps (13 snapshots, steps 0..1800; step 0 is a run's setup).
The engine's box and rate are in its log: thermo ``lx ly lz`` at ``%.17g`` at every dump
step and run start, and every fix deform erate echoed (``SERVO step b erate_x e``). For a
run from step b, LIGGGHTS's ``h_rate = e L(b)`` (``FixDeform::init``); the images of a
step's contacts sit at ``x_j + L k`` with the box at the start of the step,
``L(n) - h_rate dt`` (at the setup snapshot ``L(n)``).

Tolerances are the printed digits: ``%.10g`` leaves half a unit in the 10th digit,
``half_unit``; positions ~1e-2 m carry up to 5e-12 m, velocities ~3e-2 m/s 5e-12 m/s.
"""

import gzip
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fabric.io.dump import DumpWarning
from fabric.io.dump import read_dump
from fabric.io.lammps import iter_liggghts, read_liggghts

DATA = Path(__file__).parent / "data" / "liggghts"
SERVO = DATA / "servo"
DT = 2e-6
RUN = 200  # steps between fix deform re-issues (in.servo)
ATOMS, PAIRS = SERVO / "atoms_*.dump.gz", SERVO / "pairs_*.dump.gz"
#: in.servo's compute pair/gran/local (28 columns, in LIGGGHTS's fixed group order)
KEYWORDS = ("pos", "vel", "id", "force", "force_normal", "torque", "delta", "contactPoint")
#: header names of its groups' columns
ID1, ID2, DELTA, CP, FN = "c_pgl[13]", "c_pgl[14]", "c_pgl[25]", ["c_pgl[26]", "c_pgl[27]", "c_pgl[28]"], \
    ["c_pgl[19]", "c_pgl[20]", "c_pgl[21]"]


def half_unit(values, digits):
    """Half a unit in the last of ``digits`` significant digits (0 for 0)."""
    a = np.abs(np.asarray(values, dtype=float))
    exponent = np.floor(np.log10(np.where(a > 0, a, 1.0)))
    return np.where(a > 0, 0.5 * 10.0 ** (exponent - digits + 1), 0.0)


def _engine():
    """{step: (h_rate (3,), box the images used (3,))} from the log alone."""
    text = gzip.open(SERVO / "log.liggghts.gz", "rt").read()
    lengths = {int(m[0]): np.array([float(m[4]), float(m[5]), float(m[6])]) for m in
               re.findall(r"^\s*(\d+) (\S+) +150 (\S+) (\S+) (\S+) (\S+) (\S+)\s*$", text, re.M)}
    erates = {int(a): float(b) for a, b in re.findall(r"^SERVO step (\d+) erate_x (\S+)", text, re.M)}
    out = {}
    for step in range(0, 1801, 150):
        start = 0 if step == 0 else RUN * ((step - 1) // RUN)
        rate = np.array([erates[start], erates[start], -4.0]) * lengths[start]
        out[step] = rate, lengths[step] - (0.0 if step == start else rate * DT)
    return out


ENGINE = _engine()


@pytest.fixture(scope="module")
def servo():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # read as a user would: nothing to warn about
        return read_liggghts(ATOMS, PAIRS, dt=DT, keywords=KEYWORDS)


def _rows(ds, pairs=PAIRS, atoms=ATOMS):
    """The raw pair rows, their (time, contact) in ``ds`` and the sign (+1: i = p), and atoms columns."""
    raw = read_dump(pairs).rows
    a, b = raw[ID1].to_numpy().astype(int), raw[ID2].to_numpy().astype(int)
    step = raw["step"].to_numpy()
    t = np.searchsorted(ds["step"].values, step)
    index = pd.MultiIndex.from_arrays([ds["p"].values, ds["q"].values])
    c = index.get_indexer(pd.MultiIndex.from_arrays([np.minimum(a, b), np.maximum(a, b)]))
    assert (c >= 0).all()
    atom = read_dump(atoms).rows.set_index(["step", "id"])
    at = {name: atom.loc[list(zip(step, ids))] for name, ids in (("i", a), ("j", b))}
    return raw, t, c, np.where(a < b, 1.0, -1.0)[:, None], at


def _xyz(frame, stem=""):
    return frame[[f"{stem}{a}" for a in "xyz"]].to_numpy()


def test_every_contact_has_the_engines_overlap_and_normal(servo):
    raw, t, c, s, at = _rows(servo)
    xi, xj = _xyz(at["i"]), _xyz(at["j"])
    cp, delta = raw[CP].to_numpy(), raw[DELTA].to_numpy()
    image = servo["image"].values[t, c] * s
    boundary = np.any(image != 0, axis=1)
    assert boundary.sum() > 1000 and (~boundary).sum() > 3000
    # overlap: |branch| from the two positions (5e-12 m each at %.10g) and the fitted box
    # (below 2e-11 m, next test); delta itself to 5e-15 m
    u_x = np.linalg.norm(half_unit(xi, 10) + half_unit(xj, 10), axis=1)
    overlap = servo["overlap"].values[t, c]
    for where, box in ((boundary, 2e-11 * np.linalg.norm(image, axis=1)), (~boundary, 0.0)):
        err = np.abs(overlap - delta)[where]
        assert (err <= (u_x + box + half_unit(delta, 10))[where]).all(), err.max()
    # normal: along contactPoint - x_i, printed to 5e-12 m over ~1e-3 m
    arm = cp - xi
    engine = arm / np.linalg.norm(arm, axis=1, keepdims=True)
    err = np.linalg.norm(servo["normal"].values[t, c] * s - engine, axis=1)
    length = np.linalg.norm(arm, axis=1)
    bound = (np.linalg.norm(half_unit(cp, 10) + half_unit(xi, 10), axis=1) / length
             + (u_x + 2e-11 * np.linalg.norm(image, axis=1)) / (servo["radius_p"] + servo["radius_q"]
                                                               - servo["overlap"]).values[t, c])
    for where in (boundary, ~boundary):
        assert (err[where] <= 2 * bound[where]).all(), (err[where] / bound[where]).max()
    # the geometry claims <= 2e-8 of the branch length at %.10g: it is far below
    assert err.max() < 2e-8
    # and along the normal force (force_normal on i: from j's image to i), to its digits
    fn = -raw[FN].to_numpy()
    sin = np.linalg.norm(np.cross(servo["normal"].values[t, c] * s, fn), axis=1) / np.linalg.norm(fn, axis=1)
    assert (sin <= np.linalg.norm(half_unit(fn, 10), axis=1) / np.linalg.norm(fn, axis=1) + bound).all()


def test_the_fitted_box_is_the_one_the_engine_placed_the_images_with(servo):
    cells = servo["cell"].values
    for k, step in enumerate(servo["step"].values):
        _, box = ENGINE[int(step)]
        # each boundary pair fixes L k to (r_i + r_j)/r_i u(cp) + r_j/r_i u(x_i) + u(x_j) < 2e-11 m (cp ~ 1e-2 m)
        np.testing.assert_allclose(np.diagonal(cells[k]), box, rtol=0, atol=2e-11)
        assert (cells[k][~np.eye(3, dtype=bool)] == 0).all()
    assert "contactPoint" in servo.attrs["cell_source"] and "start of step n" in servo.attrs["time_level"]


def test_image_velocities_are_the_engines_box_rate(servo):
    raw, t, c, s, at = _rows(servo)
    rate = np.array([ENGINE[int(k)][0] for k in raw["step"].to_numpy()])
    image = servo["image"].values[t, c] * s
    boundary = np.any(image != 0, axis=1)
    ours = (servo["velocity_q"] - servo["velocity_p"]).values[t, c] * s
    engine = _xyz(at["j"], "v") + rate * image - _xyz(at["i"], "v")
    err = np.linalg.norm(ours - engine, axis=1)
    # the fitted rate carries the ghost and atom velocity digits (each < 5e-12 m/s at |v| < 0.1 m/s)
    assert err[boundary].max() < 2e-11
    assert err[~boundary].max() < 1e-15  # same dumped velocities, no image
    assert (err[boundary] / np.linalg.norm(engine[boundary], axis=1)).max() < 1e-8
    np.testing.assert_allclose(servo["cell_rate"].values,
                               [np.diag(ENGINE[int(k)][0]) for k in servo["step"].values], rtol=0, atol=1e-11)
    assert "half kick removed" in servo.attrs["cell_rate_source"]
    assert servo.attrs["image_velocity_source"].startswith("h_rate @ k")


def test_iter_liggghts_equals_read_liggghts(servo):
    blocks = list(iter_liggghts(ATOMS, PAIRS, dt=DT, keywords=KEYWORDS, block=5))
    assert [b.sizes["time"] for b in blocks] == [5, 5, 3]
    for b in blocks:
        whole = servo.sel(time=b["time"]).isel(contact=np.flatnonzero(np.isin(
            pd.MultiIndex.from_arrays([servo["p"].values, servo["q"].values]),
            pd.MultiIndex.from_arrays([b["p"].values, b["q"].values]))))
        for name in ("cell", "cell_rate", "normal", "overlap", "velocity_q", "image"):
            np.testing.assert_array_equal(b[name].values, whole[name].values, err_msg=name)
        truth = np.array([ENGINE[int(k)][1] for k in b["step"].values])  # and each block has the engine's box
        np.testing.assert_allclose(np.diagonal(b["cell"].values, axis1=1, axis2=2), truth, rtol=0, atol=2e-11)
        assert b.attrs["cell_rate_source"] == servo.attrs["cell_rate_source"]


#: 0-based columns of in.servo's groups
GROUPS = {"pos": range(0, 6), "vel": range(6, 12), "id": range(12, 15), "force": range(15, 18),
          "force_normal": range(18, 21), "torque": range(21, 24), "delta": range(24, 25),
          "contactPoint": range(25, 28)}


def _keep_groups(dest, keywords):
    """Copy of the servo pair series with only these groups' columns: as if the compute had only
    these keywords (LIGGGHTS writes the groups in the same fixed order whichever are asked for)."""
    dest.mkdir()
    keep = [k for g in KEYWORDS if g in keywords for k in GROUPS[g]]
    for path in sorted(SERVO.glob("pairs_*.dump.gz")):
        lines = gzip.open(path, "rt").read().splitlines()
        out, k = [], 0
        while k < len(lines):
            count = int(lines[k + 3])
            head = lines[k + 8].split()
            out += lines[k:k + 8] + [" ".join(head[:2] + [f"c_pgl[{j + 1}]" for j in range(len(keep))])]
            out += [" ".join(r.split()[j] for j in keep) for r in lines[k + 9:k + 9 + count]]
            k += 9 + count
        (dest / path.name.replace(".gz", "")).write_text("\n".join(out) + "\n")
    return dest / "pairs_*.dump"


def test_delta_alone_fixes_the_box_too(tmp_path, servo):
    keywords = ("pos", "vel", "id", "force", "torque", "delta")
    pairs = _keep_groups(tmp_path / "pairs", keywords)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = read_liggghts(ATOMS, pairs, dt=DT, keywords=keywords)
    # distances fix the box along each boundary pair's normal: ~5e-12 m over the pairs
    truth = np.array([ENGINE[int(k)][1] for k in ds["step"].values])
    np.testing.assert_allclose(np.diagonal(ds["cell"].values, axis1=1, axis2=2), truth, rtol=0, atol=3e-11)
    np.testing.assert_allclose(ds["overlap"].values, servo["overlap"].values, rtol=0, atol=3e-11)
    assert "delta" in ds.attrs["geometry_source"]


def test_only_the_rounded_box_warns_with_its_bound(tmp_path, servo):
    keywords = ("pos", "vel", "id", "force", "torque")
    pairs = _keep_groups(tmp_path / "pairs", keywords)
    with pytest.warns(DumpWarning, match=r"6-digit BOX BOUNDS, off by up to (\S+) m") as record:
        ds = read_liggghts(ATOMS, pairs, dt=DT, keywords=keywords)
    bound = float(re.search(r"off by up to (\S+) m", str(record[0].message)).group(1))
    truth = np.array([ENGINE[int(k)][1] for k in ds["step"].values])
    actual = np.abs(np.diagonal(ds["cell"].values, axis1=1, axis2=2) - truth).max()
    assert 5e-8 < actual <= bound < 3 * actual  # the bound holds, and is not vacuous
    assert "BOX BOUNDS" in ds.attrs["geometry_source"]


def test_without_masses_the_half_kick_stays_and_is_warned_about(tmp_path):
    atoms = tmp_path / "atoms"
    atoms.mkdir()
    for path in sorted(SERVO.glob("atoms_*.dump.gz")):  # the same dump without the mass column (13)
        lines = gzip.open(path, "rt").read().splitlines()
        head = lines[8].split()
        keep = [k for k in range(len(head) - 2) if head[2 + k] != "mass"]
        lines = lines[:8] + [" ".join(head[:2] + [head[2 + k] for k in keep])] + [
            " ".join(r.split()[k] for k in keep) for r in lines[9:]]
        (atoms / path.name.replace(".gz", "")).write_text("\n".join(lines) + "\n")
    with pytest.warns(DumpWarning, match=r"half kick cannot be removed.*missing it by up to (\S+) m/s") as record:
        ds = read_liggghts(atoms / "atoms_*.dump", PAIRS, dt=DT, keywords=KEYWORDS)
    bound = float(re.search(r"up to (\S+) m/s", str(record[0].message)).group(1))
    err = np.abs(ds["cell_rate"].values - [np.diag(ENGINE[int(k)][0]) for k in ds["step"].values]).max()
    assert 1e-9 < err <= bound
    # density= gives the masses back: exact again
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        exact = read_liggghts(atoms / "atoms_*.dump", PAIRS, dt=DT, keywords=KEYWORDS, density=2650.0)
    np.testing.assert_allclose(exact["cell_rate"].values, [np.diag(ENGINE[int(k)][0]) for k in ds["step"].values],
                               rtol=0, atol=1e-11)


def _servo_pairs_copy(dest):
    """A copy of the servo pair series in ``dest``: the path of its step-300 file and that
    file's lines (to edit, then write back with :func:`_write_gz`)."""
    dest.mkdir()
    for path in SERVO.glob("pairs_*.dump.gz"):
        shutil.copy(path, dest / path.name)
    path = dest / "pairs_300.dump.gz"
    return path, gzip.open(path, "rt").read().splitlines()


def _write_gz(path, lines):
    path.write_bytes(gzip.compress(("\n".join(lines) + "\n").encode()))


def test_an_overlap_off_delta_and_a_normal_off_the_normal_force_are_reported(tmp_path):
    path, lines = _servo_pairs_copy(tmp_path / "pairs")
    first, second = lines[9 + 40].split(), lines[9 + 41].split()
    first[24] = repr(float(first[24]) * (1 + 1e-6))  # delta 1e-6 off: far beyond its 10 digits
    second[18] = repr(float(second[18]) + 1e-6 * abs(float(second[19])))  # force_normal turned by ~1e-6 rad
    lines[9 + 40], lines[9 + 41] = " ".join(first), " ".join(second)
    _write_gz(path, lines)
    with pytest.warns(DumpWarning) as record:
        read_liggghts(ATOMS, tmp_path / "pairs" / "pairs_*.dump.gz", dt=DT, keywords=KEYWORDS)
    messages = [str(w.message) for w in record]
    for row, what in ((first, "overlap"), (second, "normal against the direction of the normal force")):
        line = lines.index(" ".join(row)) + 1
        pair = f"({int(float(row[12]))}, {int(float(row[13]))})"
        expected = f"pairs_300.dump.gz:{line}: {what}"
        assert any(m.count(expected) and "1 rows" in m and f"step 300, pair {pair}" in m for m in messages), messages
    assert len(messages) == 2


def test_the_older_series_is_exact_too():
    """tests/data/liggghts/series (in.triax: one fix deform erate 2.5 2.5 -5 from L0 =
    0.009525, 0.009525, 0.01143 m; no mass column, density 2650)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = read_liggghts(DATA / "series/atoms_*.dump.gz", DATA / "series/pairs_*.dump.gz", dt=DT,
                           time_origin=0.08, density=2650.0)
    atoms, pairs = DATA / "series/atoms_*.dump.gz", DATA / "series/pairs_*.dump.gz"
    raw, t, c, s, at = _rows(ds, pairs, atoms)
    image = ds["image"].values[t, c] * s
    boundary = np.any(image != 0, axis=1)
    delta = raw["c_pgl[22]"].to_numpy()
    u_x = np.linalg.norm(half_unit(_xyz(at["i"]), 10) + half_unit(_xyz(at["j"]), 10), axis=1)
    err = np.abs(ds["overlap"].values[t, c] - delta)
    assert boundary.sum() > 2000
    assert (err[boundary] <= (u_x + 2e-11 * np.linalg.norm(image, axis=1) + half_unit(delta, 10))[boundary]).all()
    rate = np.array([2.5, 2.5, -5.0]) * np.array([0.009525, 0.009525, 0.01143])
    np.testing.assert_allclose(np.diagonal(ds["cell_rate"].values, axis1=1, axis2=2), np.broadcast_to(rate, (30, 3)),
                               rtol=0, atol=1e-11)
    # the box the images used: L(n) - h_rate dt but at the setup snapshot (step 0)
    lengths = np.diagonal(ds["cell"].values, axis1=1, axis2=2)
    np.testing.assert_allclose(lengths[0], [0.009525, 0.009525, 0.01143], rtol=0, atol=2e-11)
    np.testing.assert_allclose(lengths[1:] - lengths[:1], (ds["step"].values[1:, None] - 1) * DT * rate,
                               rtol=0, atol=4e-11)


def test_a_pair_dump_of_another_box_is_still_refused(tmp_path):
    """The fitted box replaces the atoms dump's only: the pair dump's own written box is still
    compared with the atoms dump's (a pair dump of another run, 1 % larger in x, is an error)."""
    path, lines = _servo_pairs_copy(tmp_path / "pairs")
    assert lines[4].startswith("ITEM: BOX BOUNDS")
    lo, hi = map(float, lines[5].split())
    lines[5] = f"{lo!r} {lo + 1.01 * (hi - lo)!r}"
    _write_gz(path, lines)
    with pytest.raises(Exception, match=r"the boxes disagree at step 300: cell_xx"):
        read_liggghts(ATOMS, tmp_path / "pairs" / "pairs_*.dump.gz", dt=DT, keywords=KEYWORDS)
