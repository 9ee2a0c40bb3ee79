"""LAMMPS boundary contacts as the engine saw them (issue 11), on the servo fixture.

``tests/data/lammps/servo`` (``fixtures/lammps/in.servo``): fix deform ... erate re-issued
every 200 steps from a pressure feedback, dumps every 150 steps at ``%.10g``. Its
``servo.txt`` gives the engine's rate independently of the log: the box at each run start
at ``%.17g`` and the erates given to fix deform (h_rate = erate L0, FixDeform::init).

Tolerances follow from the printed digits: ``%.10g`` leaves half a unit in the tenth
significant digit of each value (:func:`fabric.io.dump_checks.half_unit`); the rate from
%.17g boxes and exact erates is float-exact (1e-9 is the issue's bound).
"""

from __future__ import annotations

import gzip
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from fabric import analyses
from fabric.cli import main
from fabric.io import iter_lammps, open_archive, read_lammps
from fabric.io.dump import DumpError, DumpWarning
from fabric.io.dump_checks import half_unit
from fabric.io.lammps_log import LogError, read_log

SERVO = Path(__file__).parent / "data" / "lammps" / "servo"
COLUMNS = ["patom1", "patom2", "dist", "force", "fx", "fy", "fz", "p1", "p2", "p3", "p10", "p11", "p12"]
DIGITS = 10  # dump_modify ... format float %.10g


def _read(**kw):
    # dt as the old reader needed it (the log also gives it: see the tests of impossible input)
    return read_lammps(str(SERVO / "atoms_*.dump.gz"), str(SERVO / "pairs_*.dump.gz"), keywords=COLUMNS,
                       log=SERVO / "log.lammps.gz", dt=2e-6, **kw)


@pytest.fixture(scope="module")
def servo():
    return _read()


def _dump(path):
    with gzip.open(path, "rt") as f:
        lines = f.read().splitlines()
    box = np.array([[float(v) for v in lines[5 + k].split()[:2]] for k in range(3)])
    return int(lines[1]), box, np.loadtxt(lines[9:], ndmin=2)


@pytest.fixture(scope="module")
def engine():
    """Per step: the pair rows (i, j, dist, p10-p12, image k of j with x_i - x_j - p10 = H k) and radii."""
    out = {}
    for af in sorted(SERVO.glob("atoms_*.dump.gz")):
        step, box, atoms = _dump(af)
        _, _, pairs = _dump(SERVO / af.name.replace("atoms_", "pairs_"))
        at = {int(a): k for k, a in enumerate(atoms[:, 0])}
        i = np.array([at[int(a)] for a in pairs[:, 0]])
        j = np.array([at[int(a)] for a in pairs[:, 1]])
        length = box[:, 1] - box[:, 0]
        k = np.round((atoms[i, 2:5] - atoms[j, 2:5] - pairs[:, 10:13]) / length)
        out[step] = dict(id1=pairs[:, 0].astype(int), id2=pairs[:, 1].astype(int), dist=pairs[:, 2],
                         p10=pairs[:, 10:13], k=k, r1=atoms[i, 11], r2=atoms[j, 11])
    return out


def _true_rate(steps):
    """h_rate of the run (begin, begin + 200] writing each step (a run's set-up: the first)."""
    servo = np.loadtxt(SERVO / "servo.txt")  # step lx0 ly0 lz0 erate_x erate_y erate_z
    run = np.maximum(np.searchsorted(servo[:, 0], steps, side="left") - 1, 0)
    return servo[run, 1:4] * servo[run, 4:7]


def _rows(ds, eng, step):
    """Dataset contact index of each engine row at ``step``, and whether id1 is p."""
    t = int(np.flatnonzero(ds["step"].values == step)[0])
    p, q = ds["p"].values, ds["q"].values
    index = {(int(a), int(b)): c for c, (a, b) in enumerate(zip(p, q))}
    e = eng[step]
    lo, hi = np.minimum(e["id1"], e["id2"]), np.maximum(e["id1"], e["id2"])
    return t, np.array([index[(int(a), int(b))] for a, b in zip(lo, hi)]), e["id1"] == lo


def test_cell_rate_from_the_log_is_the_engines(servo):
    truth = _true_rate(servo["step"].values)
    got = np.diagonal(servo["cell_rate"].values, axis1=1, axis2=2)
    assert np.abs(got / truth - 1).max() <= 1e-9
    off = servo["cell_rate"].values.copy()
    off[:, [0, 1, 2], [0, 1, 2]] = 0
    assert not off.any()
    assert "fix deform history" in servo.attrs["cell_rate_source"]
    assert "log.lammps.gz" in servo.attrs["cell_rate_source"]


def test_boundary_image_velocity_is_the_engines(servo, engine):
    worst, crossing = 0.0, 0
    for step in engine:
        t, c, id1_is_p = _rows(servo, engine, step)
        k = np.where(id1_is_p[:, None], engine[step]["k"], -engine[step]["k"])  # image of q
        cross = (k != 0).any(axis=1)
        crossing += int(cross.sum())
        q = servo["q"].values[c]
        own = servo["velocity"].isel(time=t).sel(particle=q).values
        image_velocity = servo["velocity_q"].values[t, c] - own
        truth = np.einsum("j,nj->nj", _true_rate(np.array([step]))[0], k)
        rel = np.linalg.norm(image_velocity - truth, axis=1)[cross] / np.linalg.norm(truth, axis=1)[cross]
        worst = max(worst, rel.max())
        assert not image_velocity[~cross].any()
    assert crossing > 1000
    assert worst <= 1e-9


def test_normals_and_overlaps_are_the_pair_dumps(servo, engine):
    for step in engine:
        t, c, id1_is_p = _rows(servo, engine, step)
        e = engine[step]
        b = np.where(id1_is_p[:, None], -e["p10"], e["p10"])  # from p to q's touching image
        length = np.linalg.norm(b, axis=1)
        tol = 2 * half_unit(b, DIGITS).sum(axis=1) / length  # direction, from the printed components
        err = np.linalg.norm(servo["normal"].values[t, c] - b / length[:, None], axis=1)
        assert (err <= tol).all(), (step, err.max(), tol[np.argmax(err / tol)])
        overlap = e["r1"] + e["r2"] - e["dist"]
        tol = 2 * (half_unit(e["dist"], DIGITS) + half_unit(e["r1"], DIGITS) + half_unit(e["r2"], DIGITS))
        assert (np.abs(servo["overlap"].values[t, c] - overlap) <= tol).all(), step


def test_contact_fabric_equals_compute_fabric(servo):
    lammps = np.loadtxt(SERVO / "fabric.txt")  # step, n contacts, xx yy zz xy xz yz
    F = analyses.normalize_fabric(analyses.fabric_tensor(servo, kind="normal"), "lammps").values
    ours = np.stack([F[:, 0, 0], F[:, 1, 1], F[:, 2, 2], F[:, 0, 1], F[:, 0, 2], F[:, 1, 2]], axis=1)
    rows = np.array([np.flatnonzero(lammps[:, 0] == s)[0] for s in servo["step"].values])
    assert np.abs(ours - lammps[rows, 2:8]).max() <= 1e-9


def test_time_level_and_sources_are_stated(servo):
    assert "box of step n-1" in servo.attrs["time_level"]
    assert "p10-p12" in servo.attrs["geometry_source"]


def test_iter_lammps_equals_read_lammps(servo):
    blocks = list(iter_lammps(str(SERVO / "atoms_*.dump.gz"), str(SERVO / "pairs_*.dump.gz"), keywords=COLUMNS,
                              log=SERVO / "log.lammps.gz", dt=2e-6, block=4))
    assert sum(b.sizes["time"] for b in blocks) == servo.sizes["time"]
    for b in blocks:
        whole = servo.isel(time=np.flatnonzero(np.isin(servo["step"].values, b["step"].values)))
        np.testing.assert_array_equal(b["cell_rate"].values, whole["cell_rate"].values)
        assert b.attrs["cell_rate_source"] == servo.attrs["cell_rate_source"]
        assert "fix deform history" in b.attrs["cell_rate_source"]


def test_timestep_from_the_log(tmp_path):
    d = _two_snapshots(tmp_path)  # the dumps have no ITEM: TIME; the log's timestep is 2e-6 s
    ds = read_lammps(str(d / "atoms_*.dump.gz"), str(d / "pairs_*.dump.gz"), keywords=COLUMNS,
                     log=SERVO / "log.lammps.gz")
    np.testing.assert_array_equal(ds["time"].values, [0.0, 150 * 2e-6])


def test_convert_cli_takes_the_rate_from_the_log(servo, tmp_path):
    out = tmp_path / "servo.nc"
    argv = ["convert", "lammps", "--atoms", str(SERVO / "atoms_*.dump.gz"), "--contacts",
            str(SERVO / "pairs_*.dump.gz"), "--keywords", ",".join(COLUMNS), "--log", str(SERVO / "log.lammps.gz"),
            "--dt", "2e-6", "-o", str(out), "--no-progress"]
    assert main(argv) == 0
    with open_archive(out) as ds:
        np.testing.assert_array_equal(ds["cell_rate"].values, servo["cell_rate"].values)
        assert "fix deform history" in ds.attrs["cell_rate_source"]


# ----------------------------------------------------------------------------- impossible input


def _two_snapshots(tmp_path):
    for name in ("atoms_0.dump.gz", "pairs_0.dump.gz", "atoms_150.dump.gz", "pairs_150.dump.gz"):
        shutil.copy(SERVO / name, tmp_path / name)
    return tmp_path


def _edit(path, line, edit):
    with gzip.open(path, "rt") as f:
        lines = f.read().splitlines()
    lines[line - 1] = edit(lines[line - 1])
    with gzip.open(path, "wt") as f:
        f.write("\n".join(lines) + "\n")


def test_planar_on_a_3d_run_is_an_error():
    with pytest.raises(DumpError, match=r"atoms_0\.dump\.gz:\d+: planar=True but the atoms move in 3D: z spans \S+ m \(z = "):
        _read(planar=True)


def test_an_atom_far_outside_the_cell_is_an_error(tmp_path):
    d = _two_snapshots(tmp_path)
    _, box, _ = _dump(d / "atoms_150.dump.gz")
    lx = box[0, 1] - box[0, 0]

    def away(row):  # atom 5 (line 14), 58 box lengths along x
        v = row.split()
        v[2] = f"{float(v[2]) + 58 * lx:.10g}"
        return " ".join(v)

    _edit(d / "atoms_150.dump.gz", 14, away)
    with pytest.raises(DumpError, match=r"atoms_150\.dump\.gz:14: atom 5 at step 150 is 57\.\d* box lengths outside"):
        read_lammps(str(d / "atoms_*.dump.gz"), str(d / "pairs_*.dump.gz"), keywords=COLUMNS,
                    log=SERVO / "log.lammps.gz", dt=2e-6)


def test_a_branch_vector_off_the_engines_dist_is_reported(tmp_path):
    d = _two_snapshots(tmp_path)

    def stretch(row):  # line 20: the 11th pair row; p10 (column 11) one part in 1e4 longer
        v = row.split()
        v[10] = f"{float(v[10]) * 1.0001:.10g}"
        return " ".join(v)

    _edit(d / "pairs_150.dump.gz", 20, stretch)
    pair = tuple(int(x) for x in gzip.open(d / "pairs_150.dump.gz", "rt").read().splitlines()[19].split()[:2])
    with pytest.warns(DumpWarning) as record:
        read_lammps(str(d / "atoms_*.dump.gz"), str(d / "pairs_*.dump.gz"), keywords=COLUMNS,
                    log=SERVO / "log.lammps.gz", dt=2e-6)
    where = r"pairs_150\.dump\.gz:20: 1 contact rows disagree with the engine beyond the printed digits on "
    pair = rf"; worst at step 150, pair \({pair[0]}, {pair[1]}\)"
    messages = [str(w.message) for w in record]
    assert any(re.search(where + r"\|branch\| against dist" + pair, m) for m in messages), messages
    # the direction moved too: by ~1e-4 / 3 against a tolerance of ~1e-9
    assert any(re.search(where + "the normal against the normal force's direction" + pair, m) for m in messages)


# ----------------------------------------------------------------------------- the log parser

HEAD = """LAMMPS (29 Sep 2021 - Update 2)
units           si
timestep        0.001
variable        r equal 0.5
dump            d all custom 10 a_*.dump id x y z
"""


def _run(n, first, thermo):
    header = "Step " + " ".join(thermo)
    row = f"{first:8d} " + " ".join(f"{v:12.8g}" for v in thermo.values())
    return f"run {n}\nPer MPI rank memory allocation (min/avg/max) = 1 | 1 | 1 Mbytes\n{header}\n{row}\n" \
           f"Loop time of 0.01 on 1 procs for {n} steps with 10 atoms\n\n"


def _cell(lx, ly, lz, xy=0.0, xz=0.0, yz=0.0):
    return np.array([[lx, xy, xz], [0.0, ly, yz], [0.0, 0.0, lz]])


def _rate(xx=0.0, yy=0.0, zz=0.0, xy=0.0, xz=0.0, yz=0.0):
    return _cell(xx, yy, zz, xy, xz, yz)


def test_log_lengths_tilts_and_two_runs_of_one_fix(tmp_path):
    """erate, vel, final, delta; tilts erate (on the y length), delta, vel; the second run
    re-inits the fix: erate on the box at ITS start (2.1, not 2), final from 3 to 3 (0)."""
    log = tmp_path / "log.lammps"
    start = dict(Lx=2.0, Ly=2.0, Lz=2.0, Xy=0.0, Xz=0.0, Yz=0.0)
    second = dict(Lx=2.1, Ly=2.02, Lz=3.0, Xy=0.02, Xz=0.3, Yz=0.005)
    log.write_text(HEAD
                   + "fix f all deform 1 x erate ${r} y vel 0.2 z final 0.0 3.0 xy erate 0.1 xz delta 0.3 yz vel 0.05 "
                     "remap v units box\n"
                   + "fix f all deform 1 x erate 0.5 y vel 0.2 z final 0.0 3.0 xy erate 0.1 xz delta 0.3 yz vel 0.05 "
                     "remap v units box\n"
                   + _run(100, 0, start) + _run(100, 100, second))
    history = read_log(log)
    steps = [0, 50, 100, 150]
    cells = [_cell(2, 2, 2), _cell(2.05, 2.01, 2.5, 0.01, 0.15, 0.0025), _cell(2.1, 2.02, 3.0, 0.02, 0.3, 0.005),
             _cell(2.1525, 2.03, 3.0, 0.0301, 0.45, 0.0075)]
    rate, source = history.cell_rate(steps, cells)
    first, then = _rate(1.0, 0.2, 10.0, 0.2, 3.0, 0.05), _rate(1.05, 0.2, 0.0, 0.202, 3.0, 0.05)
    np.testing.assert_allclose(rate, [first, first, first, then], rtol=1e-12, atol=1e-12)
    assert "x erate" in source and "xz delta" in source


def test_log_scale_trate_unfix_reset_timestep(tmp_path):
    """scale: (s - 1) L0 / delt; no fix: 0; after reset_timestep, trate every 2 steps:
    h_rate = rate L(box before the latest update), 0 at the set-up."""
    log = tmp_path / "log.lammps"
    one = dict(Lx=1.0, Ly=1.0, Lz=1.0)
    log.write_text(HEAD.replace("0.001", "0.002")
                   + "fix a all deform 1 x scale 1.2 remap v units box\n" + _run(50, 0, one)
                   + "unfix a\n" + _run(10, 50, dict(Lx=1.2, Ly=1.0, Lz=1.0))
                   + "reset_timestep  1000\nfix b all deform 2 y trate 0.5 remap v\n"
                   + _run(20, 1000, dict(Lx=1.2, Ly=1.0, Lz=1.0)))
    history = read_log(log)
    steps = [20, 50, 60, 1000, 1010, 1020]
    cells = [_cell(1.08, 1, 1), _cell(1.2, 1, 1), _cell(1.2, 1, 1), _cell(1.2, 1, 1),
             _cell(1.2, np.exp(0.5 * 10 * 0.002), 1), _cell(1.2, np.exp(0.5 * 20 * 0.002), 1)]
    rate, _ = history.cell_rate(steps, cells)
    expected = [_rate(xx=2.0), _rate(xx=2.0), _rate(), _rate(),
                _rate(yy=0.5 * np.exp(0.5 * 8 * 0.002)), _rate(yy=0.5 * np.exp(0.5 * 18 * 0.002))]
    np.testing.assert_allclose(rate, expected, rtol=1e-12, atol=1e-15)


def test_log_thermo_box_must_match_the_dumps(tmp_path):
    log = tmp_path / "log.lammps"
    log.write_text(HEAD + "fix f all deform 1 x erate 0.5 remap v units box\n" + _run(100, 0, dict(Lx=2.0, Ly=2.0, Lz=2.0)))
    with pytest.raises(LogError, match=r"log\.lammps:\d+: the box at the start of this run \(step 0\) is 2\.0 in "
                                       r"the thermo"):
        read_log(log).cell_rate([50], [_cell(3.075, 2, 2)])  # L0 = 3, not the thermo's 2


def test_a_length_final_without_lo_and_hi_is_an_error(tmp_path):
    log = tmp_path / "log.lammps"
    log.write_text(HEAD + "fix f all deform 1 x final 0.0 remap v units box\n" + _run(10, 0, dict(Lx=1.0, Ly=1.0, Lz=1.0)))
    with pytest.raises(LogError, match=re.escape("log.lammps:6: fix deform 'x final' values ['0.0', 'remap'] are "
                                                 "not numbers")):
        read_log(log)


@pytest.mark.parametrize("setting", ["x volume", "x wiggle 0.1 1.0", "x variable v_a v_b"])
def test_log_styles_not_derived_are_errors(tmp_path, setting):
    log = tmp_path / "log.lammps"
    log.write_text(HEAD + f"fix f all deform 1 {setting} remap v units box\n" + _run(10, 0, dict(Lx=1.0, Ly=1.0, Lz=1.0)))
    with pytest.raises(LogError, match=rf"log\.lammps:6: fix deform style '{setting.split()[0]} "
                                       rf"{setting.split()[1]}' is not derived"):
        read_log(log)


def test_log_without_the_rate_falls_back_with_a_warning(tmp_path):
    log = tmp_path / "log.lammps"
    log.write_text(HEAD + "fix f all deform 1 x wiggle 0.1 1.0 remap v units box\n")
    with pytest.warns(DumpWarning, match="the log does not give the box rate .* wiggle"):
        ds = read_lammps(str(SERVO / "atoms_0.dump.gz"), str(SERVO / "pairs_0.dump.gz"), keywords=COLUMNS, log=log,
                         dt=2e-6, cell_rate=np.zeros((3, 3)))
    # the next source is used: the user's rate
    assert not ds["cell_rate"].values.any()
    assert ds.attrs["cell_rate_source"] == "given by the user (cell_rate=)"


def test_a_box_1_km_from_the_origin_keeps_the_engines_overlaps(tmp_path, engine):
    """%.10g positions 1 km from the origin carry ~5e-7 m: overlaps rebuilt from them are off
    by percent; from p10-p12 (and dist) they stay at the dump's digits."""
    d = _two_snapshots(tmp_path)
    for name in ("atoms_0.dump.gz", "atoms_150.dump.gz", "pairs_0.dump.gz", "pairs_150.dump.gz"):
        with gzip.open(d / name, "rt") as f:
            lines = f.read().splitlines()
        lo, hi = (float(v) for v in lines[5].split())
        lines[5] = f"{lo + 1000.0!r} {hi + 1000.0!r}"
        for k in range(9, len(lines) if name.startswith("atoms") else 9):
            v = lines[k].split()
            v[2] = f"{float(v[2]) + 1000.0:.10g}"
            lines[k] = " ".join(v)
        with gzip.open(d / name, "wt") as f:
            f.write("\n".join(lines) + "\n")
    ds = read_lammps(str(d / "atoms_*.dump.gz"), str(d / "pairs_*.dump.gz"), keywords=COLUMNS,
                     log=SERVO / "log.lammps.gz", dt=2e-6)
    for step in (0, 150):
        t, c, _ = _rows(ds, engine, step)
        e = engine[step]
        overlap = e["r1"] + e["r2"] - e["dist"]
        tol = 2 * (half_unit(e["dist"], DIGITS) + half_unit(e["r1"], DIGITS) + half_unit(e["r2"], DIGITS))
        assert (np.abs(ds["overlap"].values[t, c] - overlap) <= tol).all(), step
