"""LAMMPS ``fix rigid`` bodies rebuilt from their member atoms (``bodies="members"``).

``tests/data/lammps/rigid_molecule`` (``fixtures/lammps/in.rigid_molecule``, LAMMPS 20220106):
the scene of ``tests/data/lammps/rigid`` with plain ``fix rigid molecule``: 48 bodies of 2, 3
or 4 overlapping spheres in a sheared triclinic periodic box, 12 snapshots 400 steps apart
and 3 consecutive ones; atoms with ``mol`` and ``mass``, and fix rigid's own ``xcm``, ``vcm``
(its global array, ``fix ave/time``) at the 12 spaced steps in ``bodies.txt.gz``. Every number
has 10 significant digits (``%.10g``): one unit of the last digit of a position is 1e-12 m
below 0.01 m and 1e-11 m up to the box's 0.0105 m (``POSITION_UNIT``, the largest), a velocity
or spin is rounded by half a unit of its 10th digit (5e-10 relative).
"""

import gzip
import os

import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import fabric
from fabric.cli import main
from fabric.checks import FabricWarning
from fabric.io import iter_lammps, read_lammps
from fabric.io.dump import DumpError

from .rigid_body_checks import EPS, assert_only_table_1_dependent_motions_move, lammps_member_offsets, relative_velocity

HERE = os.path.join(os.path.dirname(__file__), "data", "lammps")
DATA = os.path.join(HERE, "rigid_molecule")
SMALL = os.path.join(HERE, "rigid")
DT = 2e-6
SET_UP = 10000  # the recorded run's first step: its snapshot is written in the run's set-up
POSITION_DIGIT = 1e-12  # m, below 0.01 m
POSITION_UNIT = 1e-11  # m, the last digit of a position in [0.01 m, 0.011 m)
PRINTED = 5e-10


def _read(folder, **kw):
    return read_lammps(atoms=os.path.join(folder, "atoms_*.dump.gz"), contacts=os.path.join(folder, "pairs_*.dump.gz"),
                       log=os.path.join(folder, "log.lammps.gz"), **kw)


@pytest.fixture(scope="module")
def rigid():
    return _read(DATA, bodies="members")


@pytest.fixture(scope="module")
def plain():
    return _read(DATA)


def _fix_rigid_array():
    """{step: (48, 6) xcm (wrapped), vcm} of fix rigid's global array (bodies.txt.gz, rows = mol 1..48)."""
    out, lines = {}, [x for x in gzip.open(os.path.join(DATA, "bodies.txt.gz"), "rt") if not x.startswith("#")]
    while lines:
        step, n = map(int, lines[0].split())
        out[step] = np.array([[float(v) for v in x.split()[1:]] for x in lines[1:n + 1]])
        lines = lines[n + 1:]
    return out


def _member_offsets(ds):
    return lammps_member_offsets(ds, SET_UP, DT)


def _turned(ds):
    """(time, clump) bool: bodies with an orientation (not on one line)."""
    return np.isfinite(ds["clump_orientation"].values[..., 0])


def test_bodies_are_rebuilt_with_a_first_snapshot_body_frame(rigid):
    sizes = np.unique(rigid["body"].values, return_counts=True)[1]
    assert rigid.sizes["clump"] == 48 and sorted(np.unique(sizes, return_counts=True)[1]) == [16, 16, 16]
    # the dimers (two spheres on a line) have no rotation about their axis in the positions: NaN
    line = ~_turned(rigid)
    dimers = rigid["clump"].values[np.isin(rigid["clump"].values, rigid["body"].values[
        np.isin(rigid["body"].values, rigid["clump"].values[sizes == 2])])]
    assert line.all(axis=0).sum() == 16 and set(rigid["clump"].values[line[0]]) == set(dimers)
    # the identity up to the SVD's rounding (a few eps)
    np.testing.assert_allclose(rigid["clump_orientation"].values[0][~line[0]], np.tile([1.0, 0, 0, 0], (32, 1)),
                               rtol=0, atol=8 * EPS)
    turned = Rotation.from_quat(rigid["clump_orientation"].values[-1][~line[-1]], scalar_first=True).magnitude()
    assert turned.max() > 0.05  # rad
    with pytest.warns(FabricWarning, match=r"NaN in particle variables.*orientation: 480"):  # 16 x 2 atoms x 15
        fabric.validate(rigid)


def test_body_frame_member_offsets_are_constant(rigid):
    offset = _member_offsets(rigid)
    q = rigid["orientation"].values
    known = np.isfinite(q[..., 0]).all(axis=0)
    frame = Rotation.from_quat(q[:, known].reshape(-1, 4), scalar_first=True).inv().apply(
        offset[:, known].reshape(-1, 3)).reshape(offset[:, known].shape)
    # the fit is exact for a rigid body up to the printed digits of the members' positions
    assert np.abs(frame - frame[0]).max() < 10 * POSITION_DIGIT
    # Kabsch as scipy does it
    at = int(np.flatnonzero(known)[0])
    members = rigid["body"].values == rigid["body"].values[at]
    weights = rigid["radius"].values[0, members] ** 3  # one density: the masses' ratios (to 3.9e-9)
    expected = Rotation.align_vectors(offset[-1, members], offset[0, members], weights=weights)[0]
    got = Rotation.from_quat(q[-1, at], scalar_first=True)
    assert (expected.inv() * got).magnitude() < 1e-12  # the same fit of the same numbers


def test_centres_and_velocities_are_fix_rigid_own(rigid):
    """clump_position, clump_velocity = fix rigid's xcm (wrapped: up to a box vector), vcm."""
    array = _fix_rigid_array()
    assert len(array) == 12
    order = np.argsort(rigid["clump_mol"].values)
    spin = float(np.abs(rigid["spin"]).max())
    for step, values in array.items():
        t = int(np.flatnonzero(rigid["step"].values == step)[0])
        centre = rigid["clump_position"].values[t][order]
        cell = rigid["cell"].values[t]
        d = values[:, :3] - centre
        d = d - np.round(d @ np.linalg.inv(cell).T) @ cell.T
        # half a unit of fix ave/time's printed xcm, half a unit of the members' positions
        assert np.abs(d).max() <= POSITION_UNIT, step
        vcm = rigid["clump_velocity"].values[t][order]
        bound = 2 * POSITION_DIGIT * spin + PRINTED * (float(np.abs(rigid["velocity"]).max()) + spin * 2e-3)
        assert np.abs(vcm - values[:, 3:]).max() < bound, step
        assert np.abs(values[:, 3:]).max() > 1e-3


def test_relative_velocity_at_the_contact_is_the_one_lammps_computes(rigid, plain):
    """At the bodies' centres the relative velocity at the contact point is the member atoms'
    (their dumped v + omega x r, as the pair style sees them), and members move as v_cm + w x r."""
    active = rigid["active"].values
    lammps = relative_velocity(plain)
    assert float(np.median(np.linalg.norm(lammps, axis=-1)[active])) > 1e-3
    spin = float(np.abs(rigid["spin"]).max())
    bound = 2 * (2 * POSITION_DIGIT * spin + PRINTED * (float(np.abs(rigid["velocity"]).max()) + spin * 2e-3))
    assert np.linalg.norm(relative_velocity(rigid) - lammps, axis=-1)[active].max() < bound
    # every member: v = v_cm + omega x (x_member - x_cm)
    offset = _member_offsets(rigid)
    vcm = rigid["clump_velocity"].sel(clump=rigid["body"]).transpose("time", "particle", "i").values
    omega = rigid["clump_spin"].sel(clump=rigid["body"]).transpose("time", "particle", "i").values
    v = rigid["velocity"].transpose("time", "particle", "i").values
    assert np.abs(vcm - np.cross(omega, offset) - v).max() < bound / 2


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), size=st.floats(1e-4, 1e-2))
def test_only_type_2_rolling_and_the_rigid_motion_depend_on_the_reference_point(rigid, seed, size):
    assert_only_table_1_dependent_motions_move(rigid, seed, size)


def test_configuration_increments_run_where_the_bodies_have_orientations(rigid):
    part = rigid.isel(time=slice(11, 15))
    inc = fabric.analyses.configuration_increments(part)
    turned = xr.DataArray(_turned(part), dims=("time", "clump"), coords={"clump": part["clump"].values})
    known = (turned.sel(clump=part["body_p"]) & turned.sel(clump=part["body_q"])).values[1:]
    both = part["active"].values[:-1] & part["active"].values[1:] & known
    assert both.sum() > 50
    for name in ("rolling_1_increment", "twisting_increment", "rolling_3_increment", "sliding_increment"):
        values = inc[name].values
        assert np.isfinite(values[both]).all() and np.abs(values[both]).max() > 0, name
    # a dimer's unknown rotation about its axis is not made up: NaN where one touches
    dimer = part["active"].values[:-1] & part["active"].values[1:] & ~known
    assert dimer.sum() > 50 and np.isnan(inc["rolling_1_increment"].values[dimer]).all()


def _density_spread():
    """Largest relative deviation of the molecule templates' masses from one density (mass / r^3):
    the templates print masses with 8-9 digits, LAMMPS weighs the members by them."""
    ratios = []
    for name in ("dimer", "trimer", "tetramer"):
        text = open(os.path.join(os.path.dirname(__file__), "..", "fixtures", "lammps", f"rigid_{name}.mol")).read()
        sections = {}
        for part in text.split("\n\n"):
            lines = part.strip().splitlines()
            if lines and lines[0] in ("Diameters", "Masses"):
                sections[lines[0]] = {}
            elif sections and lines and len(lines[0].split()) == 2 and not sections[list(sections)[-1]]:
                sections[list(sections)[-1]] = dict(x.split() for x in lines)
        d, m = sections["Diameters"], sections["Masses"]
        ratios += [float(m[k]) / float(d[k]) ** 3 for k in d]
    ratios = np.array(ratios)
    return float(np.abs(ratios / np.median(ratios) - 1).max())


def test_rigid_small_atoms_alone_give_the_compute_rigid_local_bodies():
    """The rigid/small fixture read from its atoms (no mass column: radius**3, one density) equals
    its compute rigid/local reading; orientations up to the constant first-snapshot body frame.

    Bounds: half a unit of the printed centres and members (POSITION_UNIT), plus the weights'
    error (the templates' masses are one density only to ``_density_spread``, 3.8e-9) times the
    members' offsets (< 1.5 mm) and, for velocities, times the spin."""
    own = _read(SMALL, bodies=os.path.join(SMALL, "bodies_*.dump.gz"))
    members = _read(SMALL, bodies="members")
    assert "radius**3" in members["clump_position"].attrs["source"]
    by_mol = {m: k for k, m in enumerate(own["clump_mol"].values)}
    at = [by_mol[m] for m in members["clump_mol"].values]
    spin = float(np.abs(own["spin"]).max())
    weights = 2 * _density_spread() * 1.5e-3  # m
    assert weights < 2e-11
    bound = 2 * POSITION_DIGIT * spin + PRINTED * (float(np.abs(own["velocity"]).max()) + spin * 2e-3) + weights * spin
    cell = own["cell"].values
    d = members["clump_position"].values - own["clump_position"].values[:, at]
    d = d - np.einsum("tij,tpj->tpi", cell, np.round(np.einsum("tij,tpj->tpi", np.linalg.inv(cell), d)))
    assert np.abs(d).max() <= POSITION_UNIT + weights
    assert np.abs(members["clump_velocity"].values - own["clump_velocity"].values[:, at]).max() < bound
    np.testing.assert_array_equal(members["clump_spin"].values, own["clump_spin"].values[:, at])
    q_own, q_mem = own["clump_orientation"].values[:, at], members["clump_orientation"].values
    known = np.isfinite(q_mem[0, :, 0])
    assert known.sum() == 32
    for t in range(1, own.sizes["time"]):
        ours = Rotation.from_quat(q_mem[t, known], scalar_first=True)
        theirs = (Rotation.from_quat(q_own[t, known], scalar_first=True)
                  * Rotation.from_quat(q_own[0, known], scalar_first=True).inv())
        # the positions' last digit (POSITION_UNIT) over the members' shortest offset (0.6 mm), in rad
        assert (ours.inv() * theirs).magnitude().max() < POSITION_UNIT / 0.6e-3
    # the contacts are measured at the same centres (body ids: the smallest member, not the owning atom)
    active = own["active"].values
    assert np.abs(members["arm_p"].values - own["arm_p"].values)[active].max() <= POSITION_UNIT + weights


def test_iter_lammps_and_a_range_keep_the_first_snapshot_body_frame(rigid):
    kw = dict(log=os.path.join(DATA, "log.lammps.gz"), bodies="members")
    atoms, pairs = os.path.join(DATA, "atoms_*.dump.gz"), os.path.join(DATA, "pairs_*.dump.gz")
    blocks = list(iter_lammps(atoms, pairs, block=4, **kw)) + list(iter_lammps(atoms, pairs, block=4,
                                                                             start_step=12000, **kw))
    assert len(blocks) == 4 + 3 and int(blocks[4]["step"][0]) == 12000
    for block in blocks:
        part = rigid.sel(time=block["time"])
        for name in ("clump_position", "clump_velocity", "clump_orientation", "orientation"):
            np.testing.assert_array_equal(block[name].values, part[name].values, err_msg=name)


def test_fabric_convert_lammps_bodies_members(tmp_path, rigid):
    """The command line, in ranges of 4 snapshots (each range but the first reads the series'
    first snapshot for the body frame): the archive holds what read_lammps gives."""
    out = tmp_path / "m.nc"
    assert main(["convert", "lammps", "--atoms", os.path.join(DATA, "atoms_*.dump.gz"), "--contacts",
                 os.path.join(DATA, "pairs_*.dump.gz"), "--bodies", "members", "--log",
                 os.path.join(DATA, "log.lammps.gz"), "-o", str(out), "--block", "4", "--workers", "1",
                 "--no-progress"]) == 0
    archive = fabric.open_archive(out).load()
    assert archive.sizes["time"] == 15
    for name in ("clump_position", "clump_velocity", "clump_orientation", "orientation"):
        np.testing.assert_array_equal(archive[name].values, rigid[name].values, err_msg=name)


def test_members_that_do_not_spin_together_are_an_error(tmp_path):
    src = gzip.open(os.path.join(DATA, "atoms_10000.dump.gz"), "rt").read().splitlines()
    row = src.index(next(x for x in src if x.startswith("ITEM: ATOMS"))) + 1
    fields = src[row].split()
    fields[9] = repr(float(fields[9]) + 1.0)  # atom 1's omegax
    src[row] = " ".join(fields)
    with gzip.open(tmp_path / "atoms_10000.dump.gz", "wt") as f:
        f.write("\n".join(src) + "\n")
    with pytest.raises(DumpError, match=r"atom 2 \(mol 1\) spins at .*bodies='members' needs the members of one mol"):
        read_lammps(str(tmp_path / "atoms_10000.dump.gz"), os.path.join(DATA, "pairs_10000.dump.gz"), dt=DT,
                    bodies="members")
