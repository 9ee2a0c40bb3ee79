"""Exact periodic images of LIGGGHTS contacts from ``compute pair/gran/local``'s own numbers.

LIGGGHTS 3.8 writes ``ITEM: BOX BOUNDS`` with 6 significant digits, in atom dumps too, and
the box is not the one its ghosts were placed with: ``fix deform`` changes the box at the
end of a step, after the forces, so the images of a step's contacts sit at
``x_j + H(n-1) k`` (at a run's setup snapshot, ``H(n)``). The pair dump holds the exact
numbers (LIGGGHTS-PUBLIC ``compute_pair_gran_local.cpp``, ``add_pair``; checked on
``tests/data/liggghts/servo``):

* ``contactPoint`` = ``(x_i r_j + x_j,img r_i) / (r_i + r_j)`` and ``delta`` =
  ``r_i + r_j - |x_j,img - x_i|`` use the ghost's own position, so every boundary pair fixes
  ``x_j,img - x_j = H k`` to the printed digits: :func:`fit_cells` fits ``H`` per snapshot
  over all of them (the ``contactPoint`` equations are linear; ``delta`` alone is solved by
  Gauss-Newton).
* ``vel`` of j is the ghost's velocity, which ``fix deform ... remap v`` shifts by the
  box rate (``AtomVecSphere::pack_comm_vel``: ``v_j + h_rate k``). It was communicated after
  the first half kick of the step: ``v_j(t + dt/2) + h_rate k``, except at a run's setup
  snapshot (``v_j(t) + h_rate k``). With the dumped forces and masses (atom column ``mass``,
  or ``density=``) and ``dt``, :func:`fit_cell_rates` removes the half kick and fits
  ``h_rate`` per snapshot; each snapshot is tested for both cases and the one that fits
  to the printed digits is taken.
* The pair dump's ``x_j`` is the ghost wrapped back with the NEW box (``domain->remap``):
  ``x_j + (H(n-1) - H(n)) k``, neither the owned position nor the image; the atoms dump's
  ``x y z`` are what the engine integrated and are used here.

Tolerances are half a unit in the last printed digit of every number used
(:func:`half_unit`), the digits read from the data (:func:`printed_digits`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .dump import AXES, DumpWarning
from .dump_checks import half_unit, printed_digits, warn_beyond_digits
from .dump_tables import Lookup, has_axes

#: Significant digits of LIGGGHTS's ``ITEM: BOX BOUNDS`` (also in custom atom dumps).
BOX_DIGITS = 6


def dump_digits(dump) -> int:
    """Significant digits of a dump's numbers: the most any column shows (``%g`` drops trailing
    zeros, so a column of round values, e.g. radii, shows fewer than it was printed with)."""
    cols = [c for c in dump.rows.columns if c != "step"]
    return max(printed_digits(dump.rows[c].to_numpy(), sample=200, least=1) for c in cols)


@dataclass
class CellFit:
    """Per-snapshot cell matrices (or rates) fitted over a snapshot's boundary pairs.

    Attributes
    ----------
    value : ndarray (n_snapshots, 3, 3)
        The fitted matrix; entries not fitted keep the fallback (NaN where there is none).
    fitted : ndarray of bool (n_snapshots, 3, 3)
        Which entries the boundary pairs fixed.
    bound : ndarray (n_snapshots, 3, 3)
        Worst-case error of each fitted entry from the printed digits (NaN: not fitted).
    residual : ndarray (n_rows, 3)
        Each row's misfit (0 for interior rows).
    limit : ndarray (n_rows, 3)
        What the printed digits allow each row's misfit to be.
    """

    value: np.ndarray
    fitted: np.ndarray
    bound: np.ndarray
    residual: np.ndarray
    limit: np.ndarray


def _free_entries(image: np.ndarray, periodic: np.ndarray, triclinic: bool) -> list[tuple[int, int]]:
    """Entries (r, c) of H that rows with these images fix: c crossed, r == c (and r < c if triclinic)."""
    crossed = [c for c in range(3) if periodic[c] and np.any(image[:, c] != 0)]
    return [(r, c) for c in crossed for r in range(3) if r == c or (triclinic and r < c)]


def _solve(image, target, limit, fallback, periodic, triclinic):
    """Least squares of ``target = M @ image`` (rows weighted by 1/limit) over the free entries of M."""
    value, fitted, bound = fallback.copy(), np.zeros((3, 3), bool), np.full((3, 3), np.nan)
    free = _free_entries(image, periodic, triclinic)
    for r in range(3):
        cols = [c for (rr, c) in free if rr == r]
        known = [c for c in range(3) if c not in cols]
        rhs = target[:, r] - image[:, known] @ np.nan_to_num(fallback[r, known])
        if not cols:
            continue
        w = 1.0 / np.maximum(limit[:, r], np.finfo(float).tiny)
        use = np.any(image[:, cols] != 0, axis=1)
        a = image[use][:, cols] * w[use, None]
        sol = np.linalg.lstsq(a, rhs[use] * w[use], rcond=None)[0]
        value[r, cols], fitted[r, cols] = sol, True
        for j, c in enumerate(cols):  # worst case of a weighted mean: the largest limit / |k|
            k = np.abs(image[use, c])
            bound[r, c] = np.max(limit[use, r][k > 0] / k[k > 0])
    return value, fitted, bound


def fit_linear(snapshot: np.ndarray, image: np.ndarray, target: np.ndarray, limit: np.ndarray,
               fallback: np.ndarray, periodic: np.ndarray, triclinic: bool) -> CellFit:
    """Fit ``target[n] = M[s] @ image[n]`` per snapshot ``s`` over its rows with ``image != 0``.

    Parameters
    ----------
    snapshot : ndarray of int (n_rows,)
        Index of each row's snapshot.
    image : ndarray of int (n_rows, 3)
        Periodic shift k of each row (0: interior).
    target : ndarray (n_rows, 3)
        The measured ``M k`` of each row (e.g. ``x_j,img - x_j`` [m]).
    limit : ndarray (n_rows, 3)
        Worst-case error of each measured component, from the printed digits.
    fallback : ndarray (n_snapshots, 3, 3)
        Values of entries that no row fixes.
    periodic : ndarray of bool (3,)
    triclinic : bool
        Fit the tilt entries too.

    Returns
    -------
    CellFit
    """
    n = fallback.shape[0]
    value, fitted, bound = fallback.copy(), np.zeros((n, 3, 3), bool), np.full((n, 3, 3), np.nan)
    crossing = np.any(image != 0, axis=1)
    residual = np.zeros_like(target)
    for s in np.unique(snapshot[crossing]):
        rows = np.flatnonzero((snapshot == s) & crossing)
        value[s], fitted[s], bound[s] = _solve(image[rows], target[rows], limit[rows], fallback[s], periodic,
                                               triclinic)
        residual[rows] = target[rows] - image[rows] @ value[s].T
    return CellFit(value, fitted, bound, residual, residual_limit(snapshot, image, limit, bound))


def residual_limit(snapshot, image, limit, bound):
    """What a row's misfit may be: its own limit plus the fitted entries' bounds times |k|."""
    b = np.nan_to_num(bound[snapshot])  # (rows, 3, 3)
    return limit + np.einsum("nrc,nc->nr", b, np.abs(image))


def fit_from_delta(snapshot, image, xi, xj, distance, limit, fallback, periodic, triclinic, iterations=4):
    """Fit H per snapshot from ``|x_j + H k - x_i| = distance`` (``r_i + r_j - delta``) by Gauss-Newton.

    Parameters as for :func:`fit_linear`, with ``xi``, ``xj`` (n_rows, 3) [m], ``distance``
    (n_rows,) [m] and ``limit`` (n_rows,) its worst-case error. Starts from ``fallback``
    (the rounded box), which is within ~1e-7 of the answer: the equations are then linear
    to far below the printed digits after two steps.
    """
    n = fallback.shape[0]
    value, fitted, bound = fallback.copy(), np.zeros((n, 3, 3), bool), np.full((n, 3, 3), np.nan)
    crossing = np.any(image != 0, axis=1)
    residual = np.zeros(len(xi))
    for s in np.unique(snapshot[crossing]):
        rows = np.flatnonzero((snapshot == s) & crossing)
        k = image[rows]
        free = _free_entries(k, periodic, triclinic)
        h = fallback[s].copy()
        for _ in range(iterations):
            b = xj[rows] + k @ h.T - xi[rows]
            length = np.linalg.norm(b, axis=1)
            jac = np.stack([b[:, r] / length * k[:, c] for r, c in free], axis=1)
            w = 1.0 / np.maximum(limit[rows], np.finfo(float).tiny)
            step = np.linalg.lstsq(jac * w[:, None], (distance[rows] - length) * w, rcond=None)[0]
            for (r, c), d in zip(free, step):
                h[r, c] += d
        b = xj[rows] + k @ h.T - xi[rows]
        residual[rows] = distance[rows] - np.linalg.norm(b, axis=1)
        value[s] = h
        for r, c in free:
            fitted[s, r, c] = True
            kc = np.abs(k[:, c]) * np.abs(b[:, r]) / np.linalg.norm(b, axis=1)
            ok = kc > 0.1 * kc.max()  # rows whose distance is sensitive to this entry
            bound[s, r, c] = np.max(limit[rows][ok] / kc[ok])
    lim = np.stack([limit] * 3, axis=1)
    res = np.stack([residual, np.zeros_like(residual), np.zeros_like(residual)], axis=1)
    return CellFit(value, fitted, bound, res, residual_limit(snapshot, image, lim, bound))


def warn_outliers(what: str, fit: CellFit, rows_where, steps, id1, id2, stacklevel=4) -> np.ndarray:
    """Warn (DumpWarning) about rows whose misfit exceeds what the digits allow; their mask."""
    bad = np.any(np.abs(fit.residual) > fit.limit, axis=1)
    excess = np.max(np.abs(fit.residual) / np.maximum(fit.limit, 1e-300), axis=1)
    warn_beyond_digits(bad, excess, rows_where, steps, id1, id2, stacklevel=stacklevel, say=lambda n, w: (
        f"{what}: {n} boundary rows miss the fit by more than their printed digits allow",
        f"misfit {np.abs(fit.residual[w]).max():.3g} against {fit.limit[w].max():.3g} allowed (refitted without them)"))
    return bad


def rounded_box_bound(cell: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Worst error [m] of each cell length that a 6-digit ``BOX BOUNDS`` gives (lo and hi rounded)."""
    lo = origin
    hi = origin + np.diagonal(cell, axis1=1, axis2=2)
    return half_unit(lo, BOX_DIGITS) + half_unit(hi, BOX_DIGITS)


# ----------------------------------------------------------------------------- the reader's hook


@dataclass
class ExactImages:
    """What :func:`exact_images` found for the rows of one pair/gran/local table.

    Attributes
    ----------
    steps : ndarray of int (n_snapshots,)
        The atoms dump's steps (the order of ``cell`` and ``cell_rate``).
    branch : ndarray (n_rows, 3)
        ``x_j + H k - x_i`` [m] with the fitted H (NaN for rows of unknown particles).
    image_velocity : ndarray (n_rows, 3) or None
        ``h_rate @ k`` [m s-1] of each row (0 inside; NaN where the rate is unknown).
    cell : ndarray (n_snapshots, 3, 3)
        The box the images were placed with [m]; the rounded box where no pair fixed it.
    cell_rate : ndarray (n_snapshots, 3, 3) or None
        ``h_rate`` [m s-1] the ghosts carried; NaN where no pair fixed it.
    setup : ndarray of bool (n_snapshots,) or None
        Snapshots whose ghost velocities were current (a run's setup), not half a step old.
    attrs : dict
        ``geometry_source``, ``cell_source``, ``image_velocity_source``, ``cell_rate_source``
        (only where the ghosts gave every entry), ``time_level``.
    stale : str or None
        Where the half kick could not be removed: the warning (with its bound) to give if
        the rate is used; ``cell_rate`` is then an estimate, below a user's rate.
    rate_used : bool
        Whether the reader took ``cell_rate`` (set by it: a user's rate may win over a
        ``stale`` one).
    """

    steps: np.ndarray
    branch: np.ndarray
    image_velocity: np.ndarray | None
    cell: np.ndarray
    cell_rate: np.ndarray | None
    setup: np.ndarray | None
    attrs: dict
    stale: str | None = None
    rate_used: bool = False

    def __deepcopy__(self, memo):
        # It rides on the contact table's DataFrame.attrs (the reader's hook), which pandas
        # deep-copies at every operation on the table: its (rows, 3) arrays each time. One
        # object, shared: the reader sets rate_used on it once, and no copy is changed.
        return self

    def cell_rate_at(self, steps) -> np.ndarray | None:
        """``cell_rate`` at these steps, or None if any entry is unknown there."""
        if self.cell_rate is None:
            return None
        rate = self.cell_rate[np.searchsorted(self.steps, np.asarray(steps))]
        return None if np.isnan(rate).any() else rate

    def cell_at(self, steps) -> np.ndarray:
        return self.cell[np.searchsorted(self.steps, np.asarray(steps))]


def _vec(table, stem):
    return table[[f"{stem}{a}" for a in AXES]].to_numpy(dtype=np.float64)


def exact_images(table, particles, atom_dump, local, *, dt=None, density=None, lookup=None) -> ExactImages:
    """The engine's periodic images, box and box rate of every snapshot of a pair/gran/local table.

    Parameters
    ----------
    table : pandas.DataFrame
        Contact rows with ``step``, ``id1``, ``id2`` and, where dumped, ``cp_*``
        (``contactPoint``), ``delta``, ``vj_*`` (``vel`` of j), ``fn_i_*``.
    particles : pandas.DataFrame
        The atoms (``step id x y z vx vy vz radius``), row for row the atoms dump's rows.
    atom_dump, local : fabric.io.dump.Dump
        The two dumps (the atoms dump's box, forces ``fx fy fz`` and ``mass``; the files and
        lines for the warnings).
    dt : float, optional
        Timestep [s]: with the masses, removes the half kick from the ghost velocities.
    density : float, optional
        Particle density [kg m-3] where the atoms dump has no ``mass`` column
        (m = 4/3 pi r^3 density, as LIGGGHTS's ``set density``).
    lookup : fabric.io.dump_tables.Lookup, optional
        The particles' lookup, wide enough for ``id1`` and ``id2``, if built already.

    Returns
    -------
    ExactImages
        Its ``stale`` holds the warning for ghost velocities whose half kick could not be
        removed: the reader gives it if it uses that rate.

    Warns
    -----
    DumpWarning
        Rows that miss a fit by more than their printed digits (file, line, step, pair);
        snapshots whose contacts cross the boundary with only the rounded box; overlaps
        that miss ``delta`` and normals that miss ``force_normal``, beyond the printed digits.
    """
    rows = _Rows.of(table, particles, atom_dump, local, lookup)
    fit, how = _fit_box(rows, table) if rows.periodic.any() else (None, "not periodic")
    cell = rows.rounded if fit is None else fit.value
    branch = rows.xj + np.einsum("nij,nj->ni", cell[rows.snap], rows.image) - rows.xi
    branch[~rows.ok] = np.nan
    rate = setup = velocity = note = stale = None
    if has_axes(table, "vj_") and rows.periodic.any():
        rate, setup, note, stale = _fit_rate(rows, table, atom_dump, dt, density)
        velocity = np.einsum("nij,nj->ni", np.nan_to_num(rate[rows.snap]), rows.image)
        unknown = np.einsum("nij,nj->ni", np.isnan(rate[rows.snap]).astype(float), np.abs(rows.image)) > 0
        velocity[unknown | ~rows.ok[:, None]] = np.nan
    _warn_rounded_box(rows, fit, rate, setup, dt)
    _check_overlaps(rows, table, branch, fit)
    _check_normals(rows, table, branch, fit)
    return ExactImages(rows.steps, branch, velocity, cell, rate, setup, _sources(how, rate, note), stale)


@dataclass
class _Rows:
    """The contact rows with their particles' numbers and the printed digits of both dumps."""

    steps: np.ndarray  # the atoms dump's steps
    snap: np.ndarray  # each row's snapshot index
    ok: np.ndarray  # both particles known at the row's step
    ai: np.ndarray  # atom rows of i and j
    aj: np.ndarray
    xi: np.ndarray
    xj: np.ndarray
    ri: np.ndarray
    rj: np.ndarray
    u_x: np.ndarray  # half units of the atoms' positions and radii [m]
    u_r: np.ndarray
    image: np.ndarray  # k of j seen from i (0 inside)
    crossing: np.ndarray
    rounded: np.ndarray  # the dumped (6-digit) cells
    origin: np.ndarray
    periodic: np.ndarray
    triclinic: bool
    digits_atoms: int
    digits_pairs: int
    snapshots: object  # the atoms dump's snapshot table
    where: object  # local.where: row -> "file:line"
    id1: np.ndarray
    id2: np.ndarray
    rstep: np.ndarray
    local_file: str

    @classmethod
    def of(cls, table, particles, atom_dump, local, lookup=None):
        from .dump import cells

        snaps = atom_dump.snapshots
        steps = snaps["step"].to_numpy()
        rounded = cells(snaps)
        periodic = snaps[[f"periodic_{a}" for a in AXES]].to_numpy(bool).all(axis=0)
        id1, id2, rstep = (table[c].to_numpy().astype(np.int64) for c in ("id1", "id2", "step"))
        if lookup is None:
            lookup = Lookup.of_particles(particles, id1, id2)
        at_i, at_j = lookup.at(rstep, id1), lookup.at(rstep, id2)
        snap = np.clip(np.searchsorted(steps, rstep), 0, len(steps) - 1)
        ok = (at_i >= 0) & (at_j >= 0) & (steps[snap] == rstep)  # others: reported by the reader
        ai, aj = np.where(ok, at_i, 0), np.where(ok, at_j, 0)
        xyz, radius = particles[list(AXES)].to_numpy(), particles["radius"].to_numpy()
        digits_atoms = dump_digits(atom_dump)
        frac = np.linalg.solve(rounded[snap], (xyz[aj] - xyz[ai])[..., None])[..., 0]
        image = np.where(periodic & ok[:, None], -np.round(frac), 0.0)
        return cls(steps, snap, ok, ai, aj, xyz[ai], xyz[aj], radius[ai], radius[aj],
                   half_unit(xyz, digits_atoms), half_unit(radius, digits_atoms), image, np.any(image != 0, axis=1),
                   rounded, snaps[[f"origin_{a}" for a in AXES]].to_numpy(), periodic,
                   bool(np.any(rounded[:, [0, 0, 1], [1, 2, 2]] != 0)), digits_atoms, dump_digits(local), snaps,
                   local.where, id1, id2, rstep, local.files[0])

    def fit_linear(self, target, limit, fallback, without=None):
        image = self.image if without is None else np.where(without[:, None], 0.0, self.image)
        return fit_linear(self.snap, image, target, limit, fallback, self.periodic, self.triclinic)

    def outliers(self, what, fit):
        # the user's call of read_liggghts: warn_outliers < here < _fit_* < exact_images < _liggghts_frames < reader
        return warn_outliers(what, fit, self.where, self.rstep, self.id1, self.id2, stacklevel=7)

    def branch_bound(self, fit):
        """Worst error [m] of each row's branch components: the positions' digits and the fitted box."""
        b = self.u_x[self.ai] + self.u_x[self.aj]
        if fit is not None:
            b = b + np.einsum("nrc,nc->nr", np.nan_to_num(fit.bound[self.snap]), np.abs(self.image))
        return b


def _fit_box(rows: _Rows, table):
    """``(CellFit or None, "contactPoint" | "delta" | None)``: the box the images were placed with."""
    ri, rj, xi, xj = rows.ri, rows.rj, rows.xi, rows.xj
    if has_axes(table, "cp_"):
        cp = _vec(table, "cp_")
        # x_j,img = ((r_i + r_j) cp - r_j x_i) / r_i, with the digits of cp, x_i, x_j and the radii
        target = ((ri + rj)[:, None] * cp - rj[:, None] * xi) / ri[:, None] - xj
        radii = (rows.u_r[rows.aj] + rows.u_r[rows.ai] * rj / ri)[:, None] * np.abs(cp - xi)
        limit = ((ri + rj)[:, None] * half_unit(cp, rows.digits_pairs) + rj[:, None] * rows.u_x[rows.ai]
                 + radii) / ri[:, None] + rows.u_x[rows.aj]
        fit = rows.fit_linear(target, limit, rows.rounded)
        bad = rows.outliers("contactPoint against the box fit", fit)
        return (rows.fit_linear(target, limit, rows.rounded, without=bad) if bad.any() else fit), "contactPoint"
    if "delta" in table:
        delta = table["delta"].to_numpy(dtype=np.float64)
        limit = (np.sqrt(3) * (rows.u_x[rows.ai].max(axis=1) + rows.u_x[rows.aj].max(axis=1))
                 + half_unit(delta, rows.digits_pairs) + rows.u_r[rows.ai] + rows.u_r[rows.aj])

        def fit(image):
            return fit_from_delta(rows.snap, image, xi, xj, ri + rj - delta, limit, rows.rounded, rows.periodic,
                                  rows.triclinic)

        first = fit(rows.image)
        bad = rows.outliers("delta against the box fit", first)
        return (fit(np.where(bad[:, None], 0.0, rows.image)) if bad.any() else first), "delta"
    return None, None


def _fit_rate(rows: _Rows, table, atom_dump, dt, density):
    """``(h_rate (n_snapshots, 3, 3), setup (n_snapshots,), note, stale warning or None)``.

    Each snapshot is fitted twice, to the ghosts' velocities as dumped (a run's setup) and
    with the half kick removed (mid-run); the one that fits within the printed digits wins.
    """
    vel = atom_dump.rows[[f"v{a}" for a in AXES]].to_numpy()
    ghost = _vec(table, "vj_")
    now = ghost - vel[rows.aj]
    limit_now = half_unit(ghost, rows.digits_pairs) + half_unit(vel, rows.digits_atoms)[rows.aj]
    n_snap = len(rows.steps)
    fallback = np.where(np.eye(3, dtype=bool) | rows.triclinic, np.nan, 0.0) * np.ones((n_snap, 1, 1))
    cases = {"current": (now, limit_now)}
    mass = _masses(atom_dump, atom_dump.rows["radius"].to_numpy() if "radius" in atom_dump.rows
                   else 0.5 * atom_dump.rows["diameter"].to_numpy(), density, rows.digits_atoms)
    forces = all(f"f{a}" in atom_dump.rows for a in AXES)
    if dt is not None and mass is not None and forces:
        m, u_m = mass[0][rows.aj, None], mass[1][rows.aj, None]
        force = atom_dump.rows[[f"f{a}" for a in AXES]].to_numpy()
        f, u_f = force[rows.aj], half_unit(force, rows.digits_atoms)[rows.aj]
        kick = 0.5 * float(dt) * f / m
        cases["half"] = (now + kick, limit_now + 0.5 * float(dt) * (u_f / m + np.abs(f) * u_m / m ** 2))
    fits = {k: rows.fit_linear(*v, fallback) for k, v in cases.items()}
    score = {k: _snapshot_score(f, rows.snap, rows.crossing, n_snap) for k, f in fits.items()}
    setup = score["current"] <= (score["half"] if "half" in fits else 1.0)
    pick = np.where(setup[rows.snap], "current", "half")
    chosen = CellFit(None, None, None, *(sum(np.where((pick == k)[:, None], getattr(f, name), 0.0)
                                             for k, f in fits.items()) for name in ("residual", "limit")))
    if "half" in fits:
        bad = rows.outliers("ghost velocity (vel of j) against the box-rate fit", chosen)
        if bad.any():
            fits = {k: rows.fit_linear(*v, fallback, without=bad) for k, v in cases.items()}
        rate = np.where(setup[:, None, None], fits["current"].value, fits["half"].value)
        masses = "masses (mass)" if "mass" in atom_dump.rows else f"masses 4/3 pi r^3 density (density={density!r})"
        return rate, setup, (f"{_GHOSTS}, half a step old except at a run's setup: the half kick removed with the "
                             f"atoms dump's forces and {masses} and dt = {float(dt)!r} s; {_FITTED}"), None
    rate = fits["current"].value
    old = ~setup[rows.snap] & rows.crossing
    if not old.any():
        return rate, setup, f"{_GHOSTS}, current (a run's setup snapshot); {_FITTED}", None
    worst = np.abs(fits["current"].residual[old]).max()
    why = "dt=" if dt is None else ("the forces fx fy fz" if mass is not None else
                                    "the masses (atom column mass, or density=)")
    first = int(rows.steps[np.flatnonzero(~setup)[0]])
    stale = (f"{rows.local_file}: the ghosts' velocities (pair/gran/local vel) of {int((~setup).sum())} snapshots "
             f"(first step {first}) are half a step older than the atoms dump's, and without {why} the half kick "
             f"cannot be removed: the box rate is fitted to them as they are, boundary rows missing it by up to "
             f"{worst:.3g} m/s (each contact's image velocity can be off by as much); give dt= and dump the atom "
             "column mass (or give density=) for exact image velocities")
    note = (f"{_GHOSTS} as dumped, half a step old but at a run's setup (half kick not removed: no {why}); h_rate "
            f"fitted per snapshot over the boundary pairs, misfit up to {worst:.3g} m/s")
    return rate, setup, note, stale


_GHOSTS = "the ghosts' velocities (pair/gran/local vel of j, fix deform remap v)"
_FITTED = "h_rate fitted per snapshot over its boundary pairs to the printed digits"


def _warn_rounded_box(rows: _Rows, fit, rate, setup, dt):
    """Warn where contacts cross the boundary of a snapshot whose box no pair fixed, with the bound."""
    unfitted = np.zeros(len(rows.steps), bool)
    for s in np.unique(rows.snap[rows.crossing]):
        need = np.flatnonzero(np.any(rows.image[rows.crossing & (rows.snap == s)] != 0, axis=0))
        unfitted[s] = fit is None or not all(fit.fitted[s, c, c] for c in need)
    if not unfitted.any():
        return
    bound = rounded_box_bound(rows.rounded, rows.origin)
    if rate is not None and dt is not None:  # and the images used the previous step's box
        lag = np.abs(np.nan_to_num(np.diagonal(rate, axis1=1, axis2=2))) * float(dt) * ~setup[:, None]
        bound, later = bound + lag, "LIGGGHTS placed them with the previous step's box: |dH/dt| dt included"
    else:
        later = "plus |dH/dt| dt: LIGGGHTS placed them with the previous step's box"
    s = int(np.flatnonzero(unfitted)[0])
    warnings.warn(
        f"{rows.snapshots['file'].iloc[s]}:{int(rows.snapshots['line'].iloc[s])}: step {int(rows.steps[s])} (and "
        f"{int(unfitted.sum()) - 1} more snapshots): contacts cross the periodic boundary but the pair dump has no "
        f"contactPoint or delta to fix the box: their images are placed with the {BOX_DIGITS}-digit BOX BOUNDS, off by "
        f"up to {bound[unfitted].max():.2g} m per cell length ({later}); dump 'delta contactPoint' (compute "
        "pair/gran/local) for exact images", DumpWarning, stacklevel=5)


def _sources(how, rate, note) -> dict:
    """The dataset's ``*_source`` and ``time_level`` attributes."""
    attrs = {"time_level": (
        "step n of the dumps: positions, velocities and forces of the atoms dump (after step n); periodic "
        "images as LIGGGHTS placed them for step n's forces, with the box and box rate at the start of step n "
        "(fix deform changes the box at the end of a step: the dumped BOX BOUNDS are one step newer, except at "
        "a run's setup snapshot)")}
    if how == "not periodic":
        attrs["geometry_source"] = "atoms dump positions (x y z); the box is not periodic"
    elif how is not None:
        attrs["geometry_source"] = (
            f"atoms dump positions (x y z); periodic images x_j + H k with H fitted per snapshot to the boundary "
            f"pairs' pair/gran/local {how} (the {BOX_DIGITS}-digit BOX BOUNDS only choose k)")
        attrs["cell_source"] = (f"fitted per snapshot to the boundary pairs' {how} (the box the engine placed the "
                                f"images with); the {BOX_DIGITS}-digit BOX BOUNDS where no pair crosses an axis")
    else:
        attrs["geometry_source"] = (f"atoms dump positions; periodic images with the {BOX_DIGITS}-digit BOX BOUNDS "
                                    "(no contactPoint or delta dumped)")
    if rate is not None:
        attrs["image_velocity_source"] = f"h_rate @ k per contact, h_rate from {note}"
        if not np.isnan(rate).any():
            attrs["cell_rate_source"] = f"h_rate from {note}"
    return attrs


def _snapshot_score(fit: CellFit, snap, crossing, n_snap):
    """Per snapshot: the largest misfit of its boundary rows in units of what the digits allow."""
    ratio = np.max(np.abs(fit.residual) / np.maximum(fit.limit, np.finfo(float).tiny), axis=1)
    score = np.zeros(n_snap)
    np.maximum.at(score, snap[crossing], ratio[crossing])
    return score


def _masses(atom_dump, radius, density, digits):
    """``(mass, its printed half unit)`` [kg] per atom row, or None."""
    if "mass" in atom_dump.rows:
        m = atom_dump.rows["mass"].to_numpy(dtype=np.float64)
        return m, half_unit(m, digits)
    if density is not None:
        m = 4.0 * np.pi / 3.0 * radius ** 3 * float(density)
        return m, half_unit(m, 17) + 3 * m * half_unit(radius, digits) / radius
    return None


def _check_overlaps(rows: _Rows, table, branch, fit):
    """Warn where ``r_i + r_j - |branch|`` misses the dumped ``delta`` beyond the printed digits."""
    if "delta" not in table:
        return
    delta = table["delta"].to_numpy(dtype=np.float64)
    overlap = rows.ri + rows.rj - np.linalg.norm(branch, axis=1)
    limit = (np.linalg.norm(rows.branch_bound(fit), axis=1) + rows.u_r[rows.ai] + rows.u_r[rows.aj]
             + half_unit(delta, rows.digits_pairs))
    _warn_rows(rows, "overlap r_i + r_j - |x_j + H k - x_i| against pair/gran/local delta",
               np.abs(overlap - delta), limit, rows.ok, "m")


def _check_normals(rows: _Rows, table, branch, fit):
    """Warn where the normal (from id1 to id2) is not along minus the normal force on i."""
    if not has_axes(table, "fn_i_"):
        return
    fn = -_vec(table, "fn_i_")  # on j: along the normal from i to j
    size, length = np.linalg.norm(fn, axis=1), np.linalg.norm(branch, axis=1)
    use = rows.ok & (size > 0)
    sin = np.linalg.norm(np.cross(branch, fn), axis=1) / np.where(use, length * size, 1.0)
    limit = (np.linalg.norm(half_unit(fn, rows.digits_pairs), axis=1) / np.where(use, size, 1.0)
             + np.linalg.norm(rows.branch_bound(fit), axis=1) / np.where(use, length, 1.0))
    _warn_rows(rows, "normal against the direction of the normal force (pair/gran/local force_normal)", sin, limit,
               use, "rad")


def _warn_rows(rows: _Rows, what, error, limit, use, unit):
    warn_beyond_digits(use & (error > limit), error / np.maximum(limit, np.finfo(float).tiny), rows.where, rows.rstep,
                       rows.id1, rows.id2, stacklevel=6, say=lambda n, w: (
                           f"{what}: {n} rows beyond their printed digits",
                           f"{error[w]:.3g} {unit} against {limit[w]:.3g} {unit} allowed"))
