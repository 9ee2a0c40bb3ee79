"""LAMMPS ``fix rigid/small`` bodies as rigid bodies (``tests/data/lammps/rigid``).

The fixture (``fixtures/lammps/in.rigid``, LAMMPS 20220106): 48 bodies of 2, 3 or 4
overlapping spheres (16 each) in a periodic triclinic box, compressed and then sheared at
dvx/dy = 2 /s; 12 snapshots 400 steps apart and 3 consecutive ones. Every number is
printed with 10 significant digits (``%.10g``): the tolerances below are the resulting
rounding (one unit of the last digit of a position up to 0.0105 m is 1e-12 m), carried
through the few operations the reader does.
"""

import glob
import gzip
import os
import shutil
import warnings

import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import fabric
from fabric.checks import FabricWarning
from fabric.io import iter_lammps, read_lammps
from fabric.io.convert import convert
from fabric.io.dump import DumpError

from .rigid_body_checks import (EPS, assert_numba_equals_numpy, assert_only_table_1_dependent_motions_move, lammps_member_offsets,
                                norm, relative_velocity)

DATA = os.path.join(os.path.dirname(__file__), "data", "lammps", "rigid")
FILES = {k: os.path.join(DATA, f"{k}_*.dump.gz") for k in ("atoms", "pairs", "bodies")}
LOG = os.path.join(DATA, "log.lammps.gz")
DT = 2e-6
#: the recorded run's first step: its snapshot is written in the run's set-up
SET_UP = 10000
#: one unit of the last printed digit of a position [m] (10 significant digits, |x| < 0.0105 m)
POSITION_DIGIT = 1e-12
#: relative rounding of a printed velocity or spin (half a unit of the 10th digit)
PRINTED = 5e-10


def _read(**kw):
    return read_lammps(atoms=FILES["atoms"], contacts=FILES["pairs"], log=LOG, **kw)


@pytest.fixture(scope="module")
def rigid():
    return _read(bodies=FILES["bodies"])


@pytest.fixture(scope="module")
def plain():
    return _read()


def _member_offsets(ds):
    return lammps_member_offsets(ds, SET_UP, DT)


def _member_frame(ds):
    """R(q)^T (x_cm - x_member) of every atom (time, particle, i), R read scalar first."""
    offset = _member_offsets(ds)
    q = ds["orientation"].values.reshape(-1, 4)
    return offset, Rotation.from_quat(q, scalar_first=True).inv().apply(offset.reshape(-1, 3)).reshape(offset.shape)


def test_fixture_has_bodies_of_2_to_4_spheres_crossing_the_boundary(rigid):
    sizes = np.unique(np.unique(rigid["body"].values, return_counts=True)[1], return_counts=True)
    assert dict(zip(*sizes)) == {2: 16, 3: 16, 4: 16}
    assert rigid.sizes["clump"] == 48 and (rigid["body_p"] != rigid["body_q"]).all()
    assert rigid.sizes["time"] == 15 and rigid["active"].sum("contact").min() > 150
    crossing = (np.abs(rigid["image"].fillna(0)) > 0).any("i") & rigid["active"]
    assert int(crossing.sum()) > 300
    fabric.validate(rigid)


def test_quaternions_are_scalar_first_and_rotate_body_to_lab(rigid):
    """The member's body-frame offset is constant while the bodies turn; the other readings are not.

    Members in another periodic image than their centre were placed with the box of the step
    before, at the set-up snapshot with the dumped box (``_member_offsets``): either way else
    they drift by one step's box change |dH/dt| dt k (4.04e-8 m here)."""
    offset, frame = _member_frame(rigid)
    assert np.abs(frame - frame[-1]).max() < 10 * POSITION_DIGIT
    step_change = float(np.abs(rigid["cell_rate"]).max()) * DT
    lagged = rigid.assign_coords(step=rigid["step"] + 1)  # every snapshot read as lagging
    assert np.abs(_member_frame(lagged)[1] - frame[-1]).max() > 0.5 * step_change
    turned = (Rotation.from_quat(rigid["clump_orientation"].values[-1], scalar_first=True)
              * Rotation.from_quat(rigid["clump_orientation"].values[0], scalar_first=True).inv()).magnitude()
    assert turned.max() > 0.05  # rad
    q = rigid["orientation"].values.reshape(-1, 4)
    for wrong in (Rotation.from_quat(q, scalar_first=False), Rotation.from_quat(q, scalar_first=True).inv()):
        other = wrong.inv().apply(offset.reshape(-1, 3)).reshape(offset.shape)
        assert np.abs(other - other[-1]).max() > 1e-5


def test_contacts_are_measured_at_the_bodies_centres_of_mass(rigid, plain):
    ds = rigid
    active = ds["active"].values
    # the centre's velocity is the body's vcm that LAMMPS dumped (compute rigid/local)
    for s in ("p", "q"):
        vcm = ds["clump_velocity"].sel(clump=ds[f"body_{s}"]).transpose(*ds[f"velocity_{s}"].dims).values
        own = ds[f"velocity_{s}"].values
        if s == "q":  # less q's periodic image velocity dH/dt k
            own = own - xr.dot(ds["cell_rate"], ds["image"].rename(i="j"), dim="j").transpose(*ds["velocity_q"].dims).values
        spin = float(np.abs(ds["spin"]).max())
        bound = 2 * POSITION_DIGIT * spin + PRINTED * (float(np.abs(ds["velocity"]).max()) + spin * 2e-3)
        assert np.abs(own - vcm)[active].max() < bound, s
        np.testing.assert_array_equal(ds[f"spin_{s}"].values[active],
                                      ds["clump_spin"].sel(clump=ds[f"body_{s}"])
                                      .transpose(*ds[f"spin_{s}"].dims).values[active])
    # arms from the centres, no longer along the normal; the radii the member atoms'
    along = np.abs((ds["arm_p"] * ds["normal"]).sum("i")) / np.sqrt((ds["arm_p"] ** 2).sum("i"))
    assert float(along.where(ds["active"]).min()) < 0.5
    np.testing.assert_array_equal(ds["radius_p"].values[active], plain["radius_p"].values[active])
    np.testing.assert_array_equal(ds["body_p"].values, ds["body"].sel(particle=ds["p"]).values)
    # the arms moved by the member's offset to its centre
    offset = xr.DataArray(_member_offsets(ds), dims=("time", "particle", "i"))
    for s in ("p", "q"):
        at = xr.DataArray(np.searchsorted(ds["particle"].values, ds[s].values), dims="contact")
        moved = (plain[f"arm_{s}"] - offset.isel(particle=at)).transpose(*ds[f"arm_{s}"].dims).values
        assert np.abs(moved - ds[f"arm_{s}"].values)[active].max() < 4 * POSITION_DIGIT, s
    assert set(ds["clump_mol"].values) == set(range(1, 49))


def test_relative_velocity_at_the_contact_is_the_one_lammps_computes(rigid, plain):
    """The reader's relative velocity at the contact point (from the bodies' centres) equals
    the one LAMMPS's pair style computes from the member atoms (their dumped v + omega x r,
    q's ghost with the image velocity dH/dt k: the plain reading), and the one rebuilt from
    the bodies' own dumped numbers (compute rigid/local vcm, omega, x_cm)."""
    ds = rigid
    active = ds["active"].values
    spin = float(np.abs(ds["spin"]).max())
    lammps = relative_velocity(plain)
    assert float(np.median(norm(lammps)[active])) > 1e-3  # m/s
    # move_reference keeps the velocity at the point: rounding only
    assert (norm(relative_velocity(ds) - lammps)[active]).max() < 64 * EPS * float(np.nanmax(np.abs(lammps)))
    offset = xr.DataArray(_member_offsets(ds), dims=("time", "particle", "i"))
    at_body = {}
    for s in ("p", "q"):
        at = xr.DataArray(np.searchsorted(ds["particle"].values, ds[s].values), dims="contact")
        arm = (plain[f"arm_{s}"] - offset.isel(particle=at)).transpose(*ds[f"arm_{s}"].dims).values
        body = ds[f"body_{s}"]
        vcm = ds["clump_velocity"].sel(clump=body).transpose(*ds["velocity_p"].dims).values
        omega = ds["clump_spin"].sel(clump=body).transpose(*ds["velocity_p"].dims).values
        at_body[s] = vcm + np.cross(omega, arm)
    image_velocity = xr.dot(ds["cell_rate"], ds["image"].rename(i="j"), dim="j").transpose(*ds["velocity_q"].dims)
    rebuilt = at_body["q"] + image_velocity.values - at_body["p"]
    # printed digits: each centre-to-member offset (2 positions) times the spin, v and omega x r relatively
    bound = 2 * (2 * POSITION_DIGIT * spin + PRINTED * (float(np.abs(ds["velocity"]).max()) + spin * 2e-3))
    assert norm(rebuilt - lammps)[active].max() < bound


def test_numba_engine_agrees_with_the_numpy_reference(rigid):
    assert_numba_equals_numpy(rigid)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), size=st.floats(1e-4, 1e-2))
def test_only_type_2_rolling_and_the_rigid_motion_depend_on_the_reference_point(rigid, seed, size):
    """Kuhn and Bagi (2005), Table 1, as for YADE clumps (tests/rigid_body_checks.py)."""
    assert_only_table_1_dependent_motions_move(rigid, seed, size)


def test_configuration_increments_run_on_the_bodies(rigid):
    inc = fabric.analyses.configuration_increments(rigid.isel(time=slice(11, 15)))
    both = (rigid["active"].isel(time=slice(11, 14)).values & rigid["active"].isel(time=slice(12, 15)).values)
    for name in ("rolling_1_increment", "twisting_increment", "rolling_3_increment", "sliding_increment"):
        values = inc[name].values
        assert np.isfinite(values[both]).all() and np.abs(values[both]).max() > 0, name


def test_iter_lammps_blocks_equal_read_lammps(rigid):
    blocks = list(iter_lammps(FILES["atoms"], FILES["pairs"], log=LOG, bodies=FILES["bodies"], block=4))
    assert len(blocks) == 4
    for block in blocks:
        part = rigid.sel(time=block["time"]).sel(contact=rigid["active"].sel(time=block["time"]).any("time"))
        for name in ("arm_p", "velocity_q", "orientation", "clump_position", "clump_orientation"):
            np.testing.assert_array_equal(block[name].values, part[name].values, err_msg=name)
        np.testing.assert_array_equal(block["body_q"].values, part["body_q"].values)


def _first_snapshot_copy(tmp_path, pairs_edit=None, atoms_edit=None):
    """Step 10000's three dumps copied into ``tmp_path``, optionally edited (lines in, lines out)."""
    out = {}
    for kind, edit in (("atoms", atoms_edit), ("pairs", pairs_edit), ("bodies", None)):
        src = os.path.join(DATA, f"{kind}_10000.dump.gz")
        dst = tmp_path / f"{kind}_10000.dump.gz"
        if edit is None:
            shutil.copy(src, dst)
        else:
            lines = gzip.open(src, "rt").read().splitlines()
            with gzip.open(dst, "wt") as f:
                f.write("\n".join(edit(lines)) + "\n")
        out[kind] = str(dst)
    return out


def test_a_contact_inside_one_body_is_dropped_with_a_warning(tmp_path, rigid):
    def add_inside(lines):  # a pair of atoms 1 and 2 (both in mol 1) with the first row's numbers
        at = lines.index(next(x for x in lines if x.startswith("ITEM: ENTRIES")))
        lines[3] = str(int(lines[3]) + 1)
        return lines[:at + 1] + ["1 2 " + lines[at + 1].split(" ", 2)[2]] + lines[at + 1:]

    files = _first_snapshot_copy(tmp_path, pairs_edit=add_inside)
    with pytest.warns(FabricWarning, match=r"1 contact\(s\) between members of one body \(fix rigid/small molecule\) dropped"):
        ds = read_lammps(files["atoms"], files["pairs"], dt=DT, bodies=files["bodies"])
    assert not ((ds["p"] == 1) & (ds["q"] == 2)).any()
    assert ds.sizes["contact"] == int(rigid["active"].isel(time=0).sum())


def test_bodies_need_the_atoms_mol_column(tmp_path):
    def drop_mol(lines):
        return [" ".join(x.split()[:1] + x.split()[2:]) if not x.startswith("ITEM") and len(x.split()) == 12
                else x.replace(" mol", "") for x in lines]

    files = _first_snapshot_copy(tmp_path, atoms_edit=drop_mol)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(DumpError, match="atoms_10000.dump.gz: bodies= needs each atom's body.*mol"):
            read_lammps(files["atoms"], files["pairs"], dt=DT, bodies=files["bodies"])
    with pytest.raises(DumpError, match="bodies dump has 15 columns.*body_keywords= gives 3"):
        read_lammps(os.path.join(DATA, "atoms_10000.dump.gz"), files["pairs"], dt=DT, bodies=files["bodies"],
                    body_keywords=["id", "mol", "x"])


def test_without_bodies_the_atoms_read_as_spheres(plain):
    assert "body_p" not in plain.coords and "clump_position" not in plain
    assert len(glob.glob(FILES["bodies"])) == 15


def test_convert_keeps_the_bodies(tmp_path, rigid):
    """fabric convert lammps --bodies: the archive holds what read_lammps gives (blocks of 4)."""
    out = convert("lammps", atoms=FILES["atoms"], contacts=FILES["pairs"], bodies=FILES["bodies"], log=LOG,
                  out=tmp_path / "rigid.nc", block=4, workers=1, progress=False, report=False)
    archive = fabric.open_archive(out).load()
    pairs = list(zip(rigid["p"].values.tolist(), rigid["q"].values.tolist()))
    at = [pairs.index(k) for k in zip(archive["p"].values.tolist(), archive["q"].values.tolist())]
    read = rigid.isel(contact=at)
    for name in ("arm_p", "arm_q", "velocity_p", "velocity_q", "clump_position", "clump_orientation", "orientation"):
        np.testing.assert_array_equal(archive[name].values, read[name].values, err_msg=name)
    for name in ("body_p", "body_q", "body", "clump", "clump_mol"):
        np.testing.assert_array_equal(archive[name].values, read[name].values, err_msg=name)
