"""Checks shared by the rigid-body readers' tests: YADE clumps (``test_io_yade_clumps``),
LAMMPS ``fix rigid/small`` (``test_io_lammps_rigid``), LIGGGHTS ``fix multisphere``
(``test_io_liggghts_multisphere``)."""

from __future__ import annotations

import numpy as np
import xarray as xr

import fabric
from fabric.kinematics import move_reference

EPS = np.finfo(float).eps
#: Kuhn and Bagi (2005), Table 1: the motions independent of the reference points, and those not.
INDEPENDENT = ("deformation", "normal_deformation", "sliding", "rolling_1", "twisting", "rolling_3")
DEPENDENT = ("rolling_2", "rigid_velocity", "rigid_spin")


def norm(v):
    return np.linalg.norm(v, axis=-1)


def relative_velocity(ds) -> np.ndarray:
    """(time, contact, i): q's material velocity at the contact point less p's, from the
    dataset's reference points, ``v^q + w^q x r^q - v^p - w^p x r^p``."""
    v = {k: ds[k].values for k in ("velocity_p", "spin_p", "arm_p", "velocity_q", "spin_q", "arm_q")}
    return v["velocity_q"] + np.cross(v["spin_q"], v["arm_q"]) - v["velocity_p"] - np.cross(v["spin_p"], v["arm_p"])


def assert_numba_equals_numpy(ds) -> xr.Dataset:
    """Every motion of the numba engine within 1e-13 of the largest of the numpy kernels'
    (which are not all zero); returns the numpy kernels' decomposition."""
    ref = fabric.decompose(ds, backend="numpy")
    fast = fabric.decompose(ds, backend="numba")
    for name in fabric.ALL_MOTIONS:
        scale = float(np.abs(ref[name]).max())
        assert scale > 0, name
        np.testing.assert_allclose(fast[name], ref[name], rtol=0, atol=1e-13 * scale, err_msg=name)
    return ref


def assert_only_table_1_dependent_motions_move(ds, seed: int, size: float) -> None:
    """Every body's reference point moved by a random offset up to ``size`` [m] (rigid-body
    kinematics for the arms and velocities, :func:`fabric.kinematics.move_reference`): the
    motions independent of x^p, x^q in Kuhn and Bagi's Table 1 do not change (rounding: the
    moved velocities carry eps |w| |x + offset|, the arms eps |x + offset|), Type 2 rolling
    and the rigid motion change far beyond rounding (the rigid spin only weakly: l.l + 4 in
    eq. 24 mixes m^2 and 1)."""
    rng = np.random.default_rng(seed)
    bodies = np.unique(np.r_[ds["body_p"].values, ds["body_q"].values])
    offset = xr.DataArray(rng.uniform(-size, size, (ds.sizes["time"], len(bodies), 3)),
                          dims=("time", "body", "i"), coords={"body": bodies})
    moved = ds.copy()
    for s in ("p", "q"):
        d = offset.sel(body=ds[f"body_{s}"]).transpose(*ds[f"arm_{s}"].dims).values
        arm, velocity = move_reference(ds[f"velocity_{s}"].values, ds[f"spin_{s}"].values, ds[f"arm_{s}"].values, d)
        moved[f"arm_{s}"] = ds[f"arm_{s}"].copy(data=arm)
        moved[f"velocity_{s}"] = ds[f"velocity_{s}"].copy(data=velocity)
    a = fabric.decompose(ds, backend="numpy")
    b = fabric.decompose(moved, backend="numpy")
    reach = float(np.abs(ds["position"]).max()) + size
    for name in INDEPENDENT + DEPENDENT:
        bound = 64 * EPS * (float(np.abs(a[name]).max()) + float(np.abs(ds["spin"]).max()) * reach)
        change = float(np.abs(b[name] - a[name]).max())
        if name in INDEPENDENT:
            assert change <= bound, (name, change / bound)
        else:
            assert change > 1e3 * bound, (name, change / bound)


def lammps_member_offsets(ds, set_up: int, dt: float) -> np.ndarray:
    """(time, particle, i): x_cm - x_member in the image LAMMPS placed the member in, with the
    box of the step before (fix deform changes it at the end of a step, after the members moved),
    at the run's set-up snapshot (step ``set_up``) with the dumped box; ``dt`` the time step [s]."""
    centre = ds["clump_position"].sel(clump=ds["body"]).transpose("time", "particle", "i").values
    raw = centre - ds["position"].transpose("time", "particle", "i").values
    cell = ds["cell"].transpose("time", "i", "j").values
    k = np.round(np.einsum("tij,tpj->tpi", np.linalg.inv(cell), raw))
    lag = (ds["step"].values != set_up)[:, None, None] * dt
    before = cell - lag * ds["cell_rate"].transpose("time", "i", "j").values
    return raw - np.einsum("tij,tpj->tpi", before, k)
