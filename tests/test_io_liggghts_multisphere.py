"""LIGGGHTS ``fix multisphere`` bodies as rigid bodies (``tests/data/liggghts/multisphere``).

The fixture (``fixtures/liggghts/in.multisphere``, LIGGGHTS-PUBLIC 3.8): 34 bodies of 2 or 3
overlapping spheres poured onto a wall in a box periodic in x and y (the box does not move:
fix deform refuses fix multisphere); 12 snapshots 400 steps apart and 3 consecutive ones,
every number printed with 10 significant digits (one unit of the last digit of a position
below 0.03 m: 1e-11 m at most).
"""

import gzip
import os

import numpy as np
import pytest
import xarray as xr
from scipy.spatial.transform import Rotation

import fabric
from fabric.checks import FabricWarning
from fabric.io import read_liggghts

from .rigid_body_checks import EPS, assert_numba_equals_numpy, norm, relative_velocity

DATA = os.path.join(os.path.dirname(__file__), "data", "liggghts", "multisphere")
FILES = {k: os.path.join(DATA, f"{k}_*.dump.gz") for k in ("atoms", "pairs", "bodies")}
LOG = os.path.join(DATA, "log.liggghts.gz")
POSITION_DIGIT = 1e-11
PRINTED = 5e-10


def _read(**kw):
    return read_liggghts(FILES["atoms"], FILES["pairs"], log=LOG, dt=2e-6, cell_rate=np.zeros((3, 3)), **kw)


@pytest.fixture(scope="module")
def bodies():
    return _read(bodies=FILES["bodies"])


@pytest.fixture(scope="module")
def plain():
    return _read()


def test_fixture_bodies_and_no_contact_inside_one(bodies):
    sizes = np.unique(np.unique(bodies["body"].values, return_counts=True)[1])
    assert set(sizes) == {2, 3} and bodies.sizes["clump"] == 34
    # LIGGGHTS makes no contact between members of one body (the raw pair dump)
    mol = dict(zip(bodies["particle"].values.tolist(), bodies["body"].values.tolist()))
    with gzip.open(os.path.join(DATA, "pairs_25200.dump.gz"), "rt") as f:
        rows = [line.split() for line in f.read().splitlines()[9:]]
    ids = np.array([[float(r[6]), float(r[7])] for r in rows], dtype=int)  # pos (6 columns), then id
    assert len(ids) > 10 and not any(mol[a] == mol[b] for a, b in ids)
    assert int(((np.abs(bodies["image"].fillna(0)) > 0).any("i") & bodies["active"]).sum()) > 100
    fabric.validate(bodies)


def test_quaternions_are_scalar_first_and_rotate_body_to_lab(bodies):
    offset = fabric.io.rigid_bodies.reference_offset(bodies).transpose("time", "particle", "i").values
    q = bodies["orientation"].values.reshape(-1, 4)
    frame = Rotation.from_quat(q, scalar_first=True).inv().apply(offset.reshape(-1, 3)).reshape(offset.shape)
    assert np.abs(frame - frame[-1]).max() < 4 * POSITION_DIGIT
    turned = (Rotation.from_quat(bodies["clump_orientation"].values[-1], scalar_first=True)
              * Rotation.from_quat(bodies["clump_orientation"].values[0], scalar_first=True).inv()).magnitude()
    assert turned.max() > 0.05
    other = Rotation.from_quat(q, scalar_first=True).apply(offset.reshape(-1, 3)).reshape(offset.shape)
    assert np.abs(other - other[-1]).max() > 1e-5


def test_contacts_at_the_bodies_centres_agree_with_the_engines_numbers(bodies, plain):
    ds = bodies
    active = ds["active"].values
    spin = float(np.abs(ds["spin"]).max())
    bound = 2 * POSITION_DIGIT * spin + PRINTED * (float(np.abs(ds["velocity"]).max()) + spin * 2e-3)
    for s in ("p", "q"):
        vcm = ds["clump_velocity"].sel(clump=ds[f"body_{s}"]).transpose(*ds[f"velocity_{s}"].dims).values
        assert np.abs(ds[f"velocity_{s}"].values - vcm)[active].max() < bound, s
    lammps = relative_velocity(plain)  # the member atoms' own v + omega x r, as the pair style sees them
    assert (norm(relative_velocity(ds) - lammps)[active]).max() < 64 * EPS * float(np.nanmax(np.abs(lammps)))
    assert set(ds["clump_mol"].values) == set(range(1, 35))
    assert (ds["body_p"] != ds["body_q"]).all()


def test_numba_agrees_and_only_type_2_and_the_rigid_motion_depend_on_the_reference(bodies):
    ref = assert_numba_equals_numpy(bodies)
    spheres = fabric.decompose(_read(), backend="numpy")  # reference points at the member centres
    for name in ("deformation", "sliding", "rolling_1", "twisting", "rolling_3"):
        scale = float(np.abs(ref[name]).max())
        np.testing.assert_allclose(spheres[name], ref[name], rtol=0, atol=1e-9 * scale, err_msg=name)
    for name in ("rolling_2", "rigid_velocity"):
        assert float(np.abs(spheres[name] - ref[name]).max()) > 1e-3 * float(np.abs(ref[name]).max()), name


def test_configuration_increments_run(bodies):
    inc = fabric.analyses.configuration_increments(bodies.isel(time=slice(11, 15)))
    both = bodies["active"].isel(time=slice(11, 14)).values & bodies["active"].isel(time=slice(12, 15)).values
    assert np.isfinite(inc["rolling_3_increment"].values[both]).all()
    assert xr.apply_ufunc(np.isfinite, inc["sliding_increment"]).values[both].all()


def test_iter_liggghts_blocks_equal_read_liggghts(bodies):
    blocks = list(fabric.io.iter_liggghts(FILES["atoms"], FILES["pairs"], log=LOG, dt=2e-6,
                                          cell_rate=np.zeros((3, 3)), bodies=FILES["bodies"], block=4))
    assert len(blocks) == 4
    for block in blocks:
        part = bodies.sel(time=block["time"]).sel(contact=bodies["active"].sel(time=block["time"]).any("time"))
        for name in ("arm_p", "velocity_q", "orientation", "clump_position", "clump_orientation"):
            np.testing.assert_array_equal(block[name].values, part[name].values, err_msg=name)
        np.testing.assert_array_equal(block["body_q"].values, part["body_q"].values)


def test_a_contact_inside_one_body_is_dropped_with_a_warning_naming_fix_multisphere(tmp_path, bodies):
    """Atoms 1 and 2 (both in mol 1) given a pair row (the first row's numbers) at the first step."""
    for kind in ("atoms", "pairs", "bodies"):
        lines = gzip.open(os.path.join(DATA, f"{kind}_25200.dump.gz"), "rt").read().splitlines()
        if kind == "pairs":
            at = lines.index(next(x for x in lines if x.startswith("ITEM: ENTRIES")))
            lines[3] = str(int(lines[3]) + 1)
            row = lines[at + 1].split()
            lines.insert(at + 1, " ".join(row[:6] + ["1", "2"] + row[8:]))
        with gzip.open(tmp_path / f"{kind}_25200.dump.gz", "wt") as f:
            f.write("\n".join(lines) + "\n")
    with pytest.warns(FabricWarning, match=r"1 contact\(s\) between members of one body \(fix multisphere\) dropped"):
        ds = read_liggghts(str(tmp_path / "atoms_25200.dump.gz"), str(tmp_path / "pairs_25200.dump.gz"), log=LOG,
                           dt=2e-6, cell_rate=np.zeros((3, 3)), bodies=str(tmp_path / "bodies_25200.dump.gz"))
    assert not ((ds["p"] == 1) & (ds["q"] == 2)).any() and not ((ds["p"] == 2) & (ds["q"] == 1)).any()
    assert ds.sizes["contact"] == int(bodies["active"].isel(time=0).sum())
