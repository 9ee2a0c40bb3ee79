"""Read-time checks of LAMMPS/LIGGGHTS dumps against themselves and the engine's own values.

* :func:`printed_digits`: the significant digits a column was printed with (``%g`` is 6,
  ``%.10g`` 10), and :func:`half_unit` the rounding of each value printed so;
  :func:`warn_beyond_digits` the one warning for rows beyond them (here and in
  :mod:`fabric.io.liggghts_exact`).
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


def printed_digits(values: np.ndarray, sample: int = 2000, least: int = 6) -> int:
    """Significant digits the values were printed with: the most that a (sampled) value's
    shortest repr shows, at least ``least`` (LAMMPS's ``%g`` writes 6: a value printed
    ``0.5`` was rounded to 6 digits), at most 17 (float64 printed in full).

    Parameters
    ----------
    values : array_like
        Numbers parsed from a text dump (float64).
    sample : int
        How many nonzero finite values to look at (evenly spaced).
    least : int
        The fewest digits the format is known to print (1: trust the values alone).

    Returns
    -------
    int
        17 where there is no nonzero finite value.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v) & (v != 0)]
    if v.size == 0:
        return 17
    v = v[np.linspace(0, v.size - 1, min(sample, v.size)).astype(np.int64)]
    # Python's repr is the shortest string that reads back as the value (as numpy's
    # format_float_scientific(unique=True), ~6x slower a value): its significant digits are
    # those of the mantissa without sign, point, and the zeros either side
    digits = max(len(repr(x).split("e")[0].replace("-", "").replace(".", "").strip("0")) for x in v.tolist())
    return min(max(digits, least), 17)


def half_unit(values: np.ndarray, digits: int) -> np.ndarray:
    """Half a unit in the last of ``digits`` significant digits of each value (same units).

    A value printed as 0 is exact (0 is returned for it); float64 values (17 digits) get
    their own rounding, ~1.1e-16 relative.
    """
    a = np.abs(np.asarray(values, dtype=np.float64))
    if digits >= 17:
        return a * np.finfo(np.float64).eps / 2
    exponent = np.floor(np.log10(np.where(a > 0, a, 1.0))) - digits + 1
    if np.isfinite(exponent).all() and exponent.size and _POWERS_FROM <= exponent.min() and exponent.max() < -_POWERS_FROM:
        # the powers of ten looked up, not raised (whole exponents: numpy's own 10.0 ** k, the same bits)
        power = _POWERS[exponent.astype(np.intp) - _POWERS_FROM]
    else:
        power = 10.0 ** exponent
    return np.where(a > 0, 0.5 * power, 0.0)


#: ``10.0 ** k`` for the whole exponents ``k`` from ``_POWERS_FROM`` to ``-_POWERS_FROM - 1``, computed by
#: the same numpy power as on an array of exponents (beyond 1e308: inf, never looked up).
_POWERS_FROM = -400
with np.errstate(over="ignore"):
    _POWERS = 10.0 ** np.arange(float(_POWERS_FROM), float(-_POWERS_FROM))


def warn_beyond_digits(bad: np.ndarray, excess: np.ndarray, where, steps, id1, id2, say, stacklevel: int) -> None:
    """One :class:`~fabric.errors.DumpWarning` for the contact rows ``bad`` (a mask) whose values
    miss what their printed digits allow: the file and line, step and pair of the worst (largest
    ``excess``, error over allowance), ``say(n_rows, worst) -> (what, how much)`` the words."""
    if not bad.any():
        return
    r = np.flatnonzero(bad)
    worst = int(r[np.argmax(excess[r])])
    what, much = say(len(r), worst)
    warnings.warn(f"{where(worst)}: {what}; worst at step {int(steps[worst])}, pair ({int(id1[worst])}, "
                  f"{int(id2[worst])}): {much}", DumpWarning, stacklevel=stacklevel + 1)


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
    steps, id1, id2 = (table[c].to_numpy() for c in ("step", "id1", "id2"))
    for what, excess in problems:
        warn_beyond_digits(excess > 1.0, excess, local.where, steps, id1, id2, stacklevel=4, say=lambda n, w: (
            f"{n} contact rows disagree with the engine beyond the printed digits on {what}",
            f"{excess[w]:.3g} times the tolerance"))
    return worst
