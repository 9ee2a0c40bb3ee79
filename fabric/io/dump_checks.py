"""Read-time checks of LAMMPS/LIGGGHTS dumps against themselves and the engine's own values.

* :func:`printed_digits`: the significant digits a column was printed with (``%g`` is 6,
  ``%.10g`` 10), and :func:`half_unit` the rounding of each value printed so.
* :func:`check_planar`: ``planar=True`` on data with a z extent or z motion is an error.
* :func:`check_inside_cell`: wrapped positions far outside the cell are an error.
* :func:`check_engine_geometry`: the branch vector against the engine's ``dist`` and the
  direction of its normal force; outliers beyond the printed digits are warned about.
"""

from __future__ import annotations

import warnings

import numpy as np

from .dump import AXES, Dump, DumpError, DumpWarning, cells
from .frames import planar_violation

#: How far (in box lengths, fractional coordinates) a wrapped atom may be outside its cell.
#: LAMMPS wraps atoms into the box only when it re-neighbours; in between an atom moves
#: less than half the neighbour skin (``neigh_modify check yes``), a fraction of a particle
#: diameter, and its periodic images beyond one box length are not built at all (one
#: processor: ghosts come from the neighbouring images only), so its contacts would be lost.
#: Half a box length is far above any real excursion and far below an impossible one.
OUTSIDE_CELL = 0.5


def printed_digits(values: np.ndarray, sample: int = 2000) -> int:
    """The fewest significant digits (6..17) that reproduce every (sampled) value exactly."""
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v) & (v != 0)]
    if v.size == 0:
        return 17
    if v.size > sample:
        v = v[np.linspace(0, v.size - 1, sample).astype(np.int64)]
    for d in range(6, 17):
        if all(float(f"{x:.{d}g}") == x for x in v.tolist()):
            return d
    return 17


def half_unit(values: np.ndarray, digits: int) -> np.ndarray:
    """Half a unit in the last printed place of each value [same units]."""
    a = np.abs(np.asarray(values, dtype=np.float64))
    exponent = np.floor(np.log10(np.where(a > 0, a, 1.0)))
    return np.where(a > 0, 0.5 * 10.0 ** (exponent - (digits - 1)), 0.0)


def check_planar(dump: Dump, xyz: np.ndarray, velocity_z: np.ndarray, spin_xy: np.ndarray) -> None:
    """``planar=True`` on atoms that leave the plane (:func:`fabric.io.frames.planar_violation`): an
    error naming the file and line."""
    found = planar_violation(xyz, velocity_z, spin_xy)
    if found is not None:
        r, what = found
        raise DumpError(f"{dump.where(r)}: planar=True but the atoms move in 3D: {what}: this is a 3D run; read it "
                        "without planar (--planar)")


def check_inside_cell(dump: Dump, xyz: np.ndarray, bound: float = OUTSIDE_CELL) -> None:
    """Wrapped positions more than ``bound`` box lengths outside their cell: error naming the atom."""
    snap = dump.snapshot_index()
    origin = dump.snapshots[[f"origin_{a}" for a in AXES]].to_numpy()[snap]
    cell = cells(dump.snapshots)
    frac = np.einsum("nij,nj->ni", np.linalg.inv(cell)[snap], xyz - origin)
    periodic = dump.snapshots[[f"periodic_{a}" for a in AXES]].to_numpy(bool)[snap]
    out = np.where(periodic, np.maximum(-frac, frac - 1.0), 0.0).max(axis=1)
    bad = np.flatnonzero(out > bound)
    if bad.size:
        r = int(bad[np.argmax(out[bad])])
        ids = dump.rows["id"].to_numpy() if "id" in dump.rows else np.full(len(xyz), -1)
        raise DumpError(f"{dump.where(r)}: atom {int(ids[r])} at step {int(dump.rows['step'].iloc[r])} is "
                        f"{out[r]:.3g} box lengths outside the periodic cell (x y z = {xyz[r].tolist()}); LAMMPS "
                        f"keeps wrapped atoms within a fraction of the skin of it (bound here {bound} box lengths): "
                        f"corrupt dump or wrong box ({bad.size} atom rows)")


def check_engine_geometry(local: Dump, table, branch: str, dist: str | None, force: str | None) -> dict:
    """Compare each row's branch vector with the engine's ``dist`` and normal-force direction.

    Tolerances are the printing's: twice the sum of the half units of the values
    compared (``dist`` and the three branch components; the force components over |f|
    for the direction). Rows beyond them are warned about (file, step, pair).

    Returns
    -------
    dict
        ``{"dist": worst relative excess, "normal": worst excess}`` (<= 1 is within the digits).
    """
    b = table[[f"{branch}{a}" for a in AXES]].to_numpy(dtype=np.float64)
    length = np.linalg.norm(b, axis=1)
    ub = half_unit(b, printed_digits(b)).sum(axis=1)
    worst = {}
    problems = []
    if dist is not None and dist in table:
        d = table[dist].to_numpy(dtype=np.float64)
        tol = 2.0 * (half_unit(d, printed_digits(d)) + ub)
        excess = np.abs(length - d) / np.maximum(tol, np.finfo(float).tiny)
        worst["dist"] = float(excess.max(initial=0.0))
        problems.append(("|branch| against dist", excess))
    if force is not None and all(f"{force}{a}" in table for a in AXES):
        f = table[[f"{force}{a}" for a in AXES]].to_numpy(dtype=np.float64)
        fl = np.linalg.norm(f, axis=1)
        ok = fl > 0
        n = b / np.where(length > 0, length, 1.0)[:, None]
        fh = f / np.where(ok, fl, 1.0)[:, None]
        off = np.minimum(np.linalg.norm(fh - n, axis=1), np.linalg.norm(fh + n, axis=1))  # repulsive or not
        tol = 2.0 * (half_unit(f, printed_digits(f[ok])).sum(axis=1) / np.where(ok, fl, 1.0)
                     + ub / np.where(length > 0, length, 1.0))
        excess = np.where(ok, off / np.maximum(tol, np.finfo(float).tiny), 0.0)
        worst["normal"] = float(excess.max(initial=0.0))
        problems.append(("the normal against the normal force's direction", excess))
    for what, excess in problems:
        bad = np.flatnonzero(excess > 1.0)
        if bad.size:
            r = int(bad[np.argmax(excess[bad])])
            warnings.warn(
                f"{local.where(r)}: {bad.size} contact rows disagree with the engine beyond the printed digits on "
                f"{what}; worst at step {int(table['step'].iloc[r])}, pair ({int(table['id1'].iloc[r])}, "
                f"{int(table['id2'].iloc[r])}): {excess[r]:.3g} times the tolerance", DumpWarning, stacklevel=4)
    return worst
