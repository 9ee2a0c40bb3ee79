"""LAMMPS rigid bodies rebuilt from their member atoms (``bodies="members"``: plain ``fix rigid``).

``fix rigid`` (not ``/small``) has no ``compute rigid/local``; its global array gives
``xcm``, ``vcm``, forces, torques and image flags, no spin and no quaternion. But it sets
every member sphere's ``v`` to ``vcm + omega x (x - xcm)`` and its ``omega`` to the body's
(``FixRigid::set_v``, LAMMPS 20220106), and places the members at ``xcm + R d`` with the box
of the step before (``FixRigid::set_xv``), so the per-atom dump holds the bodies' state:

- the centre of mass is the mass-weighted mean of the members' unwrapped positions (each
  member in its nearest periodic image to the body's first member, with the box the
  members were placed with, :func:`fabric.io.lammps_rigid.placed_cells`);
- its velocity is the mass-weighted mean of the members' velocities (the ``omega x r``
  terms cancel about the centre of mass);
- the spin is the members' common ``omega`` (a :class:`~fabric.io.dump.DumpError` where the
  members of one ``mol`` do not share it: they are not one rigid body);
- the orientation is the rotation taking the members' offsets to the centre at the first
  snapshot to the current ones (weighted Kabsch: exact for a rigid body up to the printed
  digits). **The body frame is the lab frame at the first snapshot**, not LAMMPS's
  principal axes: ``clump_orientation`` is the identity there. A body whose members lie on
  one line (a dimer) has no rotation about that line in its positions: its orientation is
  NaN (its spin is known).

The weights are the atoms' ``mass`` where the dump has it (``dump custom ... mass``: the
per-atom mass LAMMPS sums into the body), else ``radius**3``: the same centre for members
of one density, which is what the reader then assumes (said in the attributes).
The same reading works for ``fix rigid/small`` atoms (without ``compute rigid/local``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import xarray as xr

from .dump import AXES, Dump, DumpError

#: ``bodies=`` of :func:`fabric.io.read_lammps` (and ``iter_lammps``, ``fabric convert lammps
#: --bodies members``): rebuild each ``mol``'s rigid body from its member atoms.
MEMBERS = "members"

#: members whose offsets' second principal moment is below this fraction of the first lie on one line
COLLINEAR = 1e-6


def is_members(bodies) -> bool:
    """Whether ``bodies=`` asks for the bodies rebuilt from the member atoms."""
    return isinstance(bodies, str) and bodies == MEMBERS


def member_weights(atom_dump: Dump) -> tuple[dict, str]:
    """``({atom id: weight}, what the weight is)``: the atoms' ``mass``, else ``radius**3``.

    Raises
    ------
    DumpError
        Where an atom's mass changes between snapshots, or is not positive.
    """
    rows = atom_dump.rows
    if "mass" in rows:
        column, what = "mass", "the atoms' mass (dump custom mass)"
        values = rows["mass"]
    else:
        column = "radius" if "radius" in rows else "diameter"
        what = f"{column}**3 (no mass column in the atoms dump: members of one body assumed of one density)"
        values = rows[column] ** 3
    pairs = pd.DataFrame({"id": rows["id"].to_numpy(), "w": values.to_numpy()}).drop_duplicates()
    if pairs["id"].duplicated().any() or not (pairs["w"] > 0).all():
        atom = int(pairs["id"][pairs["id"].duplicated(keep=False) | ~(pairs["w"] > 0)].iloc[0])
        raise DumpError(f"{atom_dump.files[0]}: atom {atom}'s {column} changes between snapshots or is not "
                        f"positive; bodies='members' weighs each member by its {column}")
    return dict(zip(pairs["id"].tolist(), pairs["w"].tolist())), what


def in_placed_image(ds: xr.Dataset, relative: np.ndarray, placed: np.ndarray) -> np.ndarray:
    """(time, n, i) [m]: ``relative`` (vectors between atoms as dumped, each atom wrapped into
    the dumped box) less the whole cells that wrapped them, those cells taken of ``placed``,
    the box LAMMPS placed the members with (:func:`fabric.io.lammps_rigid.placed_cells`):
    the vectors in the image the engine placed the members in."""
    if "cell" in ds and "periodic" in ds and ds["periodic"].values.any():
        cell = ds["cell"].transpose("time", "i", "j").values
        shift = np.round(np.einsum("tij,tpj->tpi", np.linalg.inv(cell), relative)) * ds["periodic"].values
        relative = relative - np.einsum("tij,tpj->tpi", placed, shift)
    return relative


def rebuild(ds: xr.Dataset, mol_of: dict, weights: tuple[dict, str], placed: np.ndarray,
            reference: np.ndarray | None = None) -> tuple[pd.DataFrame, np.ndarray]:
    """The bodies' state at every step of ``ds``, as :func:`fabric.io.lammps_rigid.read_bodies` gives it.

    Parameters
    ----------
    ds : xarray.Dataset
        The atoms (``position``, ``velocity``, ``spin``, ``cell``, ``periodic``, ``step``).
    mol_of : dict
        ``{atom id: mol}`` of the member atoms (:func:`fabric.io.lammps_rigid.membership`).
    weights : (dict, str)
        :func:`member_weights`.
    placed : (time, 3, 3) array [m]
        The box each snapshot's members were placed with
        (:func:`fabric.io.lammps_rigid.placed_cells`).
    reference : (member, 3) array [m], optional
        The members' offsets to their centre in the body frame (a previous block's
        returned value); default: those of ``ds``'s first snapshot (body frame = lab frame).

    Returns
    -------
    (pandas.DataFrame, (member, 3) array)
        One row per step and body (``step``, ``mol``, ``x y z`` the centre, ``vx vy vz``,
        ``omegax omegay omegaz``, ``quatw quati quatj quatk``; ``attrs`` ``files`` and
        ``source``) and the body-frame offsets used (members in atom id order).
    """
    ids = ds["particle"].values
    member = np.isin(ids, np.fromiter(mol_of, dtype=np.int64, count=len(mol_of)))
    at = np.flatnonzero(member)
    mols, body = np.unique([mol_of[int(i)] for i in ids[at]], return_inverse=True)
    heads = at[np.unique(body, return_index=True)[1]]  # each body's first member (particle index)
    first = heads[body]  # each member's body's first member
    w = np.array([weights[0][int(i)] for i in ids[at]])
    mass = np.bincount(body, weights=w)
    x = ds["position"].transpose("time", "particle", "i").values
    unwrapped = x[:, first] + in_placed_image(ds, x[:, at] - x[:, first], placed)

    def mean(values):  # (time, member, i) -> (time, body, i), mass-weighted
        sums = np.zeros((len(mols), values.shape[0], 3))
        np.add.at(sums, body, (w[None, :, None] * values).transpose(1, 0, 2))
        return (sums / mass[:, None, None]).transpose(1, 0, 2)

    centre = mean(unwrapped)
    velocity = mean(ds["velocity"].transpose("time", "particle", "i").values[:, at])
    omega = ds["spin"].transpose("time", "particle", "i").values
    spin = omega[:, heads]
    apart = np.abs(omega[:, at] - spin[:, body]).max(axis=-1)
    scale = np.abs(omega).max(axis=(1, 2), keepdims=True)[..., 0]
    if (apart > 1e-9 * scale).any():  # printed from one double: the same digits
        t, m = np.unravel_index(int(np.argmax(apart / np.maximum(scale, 1e-300))), apart.shape)
        raise DumpError(f"{ds.attrs.get('source_atoms', 'atoms dump')}: at step {int(ds['step'][t])} atom "
                        f"{int(ids[at][m])} (mol {int(mols[body[m]])}) spins at {omega[t, at[m]].tolist()} rad/s, its "
                        f"body's first member at {spin[t, body[m]].tolist()}: bodies='members' needs the members of "
                        "one mol to move as one rigid body (fix rigid / rigid/small molecule)")
    offset = unwrapped - centre[:, body]
    if reference is None:
        reference = offset[0]
    orientation = _orientation(offset, reference, w, body, len(mols))
    steps = ds["step"].values
    columns = {"step": np.repeat(steps, len(mols)), "mol": np.tile(mols, len(steps))}
    for names, values in ((AXES, centre), (("vx", "vy", "vz"), velocity), (("omegax", "omegay", "omegaz"), spin),
                          (("quatw", "quati", "quatj", "quatk"), orientation)):
        columns.update({n: values[..., k].ravel() for k, n in enumerate(names)})
    frame = pd.DataFrame(columns)
    collinear = int(np.isnan(orientation[0, :, 0]).sum())
    frame.attrs["files"] = [ds.attrs.get("source_atoms", "atoms dump")]
    frame.attrs["source"] = (
        f"rebuilt from the member atoms (bodies='members'): centre and velocity the means of the members' "
        f"unwrapped positions and velocities weighted by {weights[1]}, spin the members' common omega, "
        f"orientation the rotation of the members' offsets from their configuration at step {int(steps[0])} "
        f"(body frame = lab frame there: the identity; {collinear} bodies on one line have NaN)")
    return frame, reference


def _orientation(offset, reference, w, body, n_bodies):
    """(time, body, 4) quaternions (w, x, y, z) of the rotations R minimising sum w |offset - R reference|^2
    (Kabsch); NaN for bodies whose reference offsets lie on one line."""
    covariance = np.zeros((n_bodies, offset.shape[0], 3, 3))
    np.add.at(covariance, body, (w[None, :, None, None] * offset[..., :, None] * reference[None, :, None, :])
              .transpose(1, 0, 2, 3))
    u, _, vt = np.linalg.svd(covariance)
    sign = np.sign(np.linalg.det(u @ vt))
    rotation = u @ (np.eye(3) * np.stack([np.ones_like(sign), np.ones_like(sign), sign], -1)[..., None, :]) @ vt
    moments = np.zeros((n_bodies, 3, 3))
    np.add.at(moments, body, w[:, None, None] * reference[:, :, None] * reference[:, None, :])
    spread = np.linalg.eigvalsh(moments)  # ascending
    line = spread[:, 1] < COLLINEAR * spread[:, 2]
    from scipy.spatial.transform import Rotation  # here: a plain conversion never needs scipy (0.5 s to import)

    quaternion = Rotation.from_matrix(rotation.reshape(-1, 3, 3)).as_quat(scalar_first=True)
    quaternion = quaternion.reshape(n_bodies, offset.shape[0], 4).transpose(1, 0, 2)
    quaternion[:, line] = np.nan
    return quaternion
