"""LAMMPS and LIGGGHTS output: ``read_lammps`` and ``read_liggghts``.

Both read a ``dump custom`` of the particles and a ``dump local`` of the contacts
(parsed by :mod:`fabric.io.dump`) and build the dataset with
:func:`fabric.io.frames.from_frames`.

Particle columns are taken by their header names: ``id``; positions ``x y z`` (or
``xu yu zu``, or scaled ``xs ys zs`` / ``xsu ysu zsu``); ``vx vy vz``;
``omegax omegay omegaz``; ``radius`` (or ``diameter``).

Contact columns. A ``dump local`` header names only the compute's columns
(``c_pl[1] c_pl[2] ...``); their meaning is what the input script asked for:

* LAMMPS: the keywords of ``compute pair/local`` (``dist eng force fx fy fz p1 ... pN``)
  and of ``compute property/local`` (``patom1 patom2``), one per dumped column in
  the dump's order (``columns=`` a list), or a mapping from header names to keywords.
  The meaning of ``p1 ... pN`` depends on the pair style (``pair_extra=``); the default,
  :data:`GRANULAR_EXTRA`, is ``pair_style granular`` in LAMMPS 20220106: ``p1-p3``
  tangential force on i, ``p4`` its magnitude, ``p5-p7`` rolling "force", ``p8`` its
  magnitude, ``p9`` twisting torque, ``p10-p12`` = x_i - x_j with the right periodic
  image. ``fx fy fz`` are the normal force on i.
* LIGGGHTS: ``compute pair/gran/local`` writes its groups in a FIXED order whatever the
  order of the keywords (LIGGGHTS-PUBLIC 3.x ``src/compute_pair_gran_local.cpp``,
  ``post_force_pp``; widths in ``init_cpgl``); see :data:`LIGGGHTS_GROUPS`. Positions
  are wrapped into the box; ``v_j`` is the velocity of j's touching image; forces and
  torques act on i; ``delta`` and ``contactPoint`` use j's image. The images, the box
  they were placed with and its rate come from these per-contact numbers
  (:mod:`fabric.io.liggghts_exact`), not from the 6-digit ``BOX BOUNDS``: see there.

Signs. Both engines report forces on the first particle (i = id1); ``from_frames``
wants the force on id2, so they are negated. The branch vector from id1 to id2's
touching image is ``-(p10, p11, p12)`` (LAMMPS) or the minimum image of the dumped
``x_j - x_i`` (LIGGGHTS).

Rolling and twisting resistance (``force_rolling``, ``torque_rolling``,
``torque_twisting`` of :mod:`fabric.schema`), where the columns are dumped:

* LAMMPS ``pair_style granular`` (``pair_granular.cpp``): ``p5-p7`` are the rolling
  "force" F_r = -k_r xi_r - gamma_r v_rl (capped at mu_r F_n); the pair style applies the
  torque R_eff n_ij x F_r to i and the opposite to j, n_ij = (x_i - x_j)/|.|. Both F_r and
  v_rl are unchanged when i and j are relabelled, so this is one couple whichever atom
  LAMMPS calls i, NOT a force on i with its reaction on j: ``force_rolling = -F_r`` for
  every row (the force that, applied to q at the contact point with lever R_eff, gives
  q its torque; p feels the same force), never flipped; ``torque_rolling = -R_eff n x
  force_rolling`` on q. ``p9`` is signed (the manual's "magnitude" is magtortwist):
  torque p9 n_ij on i, i.e. ``torque_twisting = p9`` about n on q either way. Checked
  against the atoms' ``tqx tqy tqz`` (``tests/test_io_lammps.py``). In LAMMPS 20220106
  ``single()`` (which compute pair/local calls) zeroes p9 unless the twisting torque is at
  its Coulomb limit (``else magtortwist = 0.0``), while the force loop applies it always:
  ``torque_twisting`` is then 0 on most contacts although the twisting torque is not.
* LIGGGHTS ``torque`` of pair/gran/local is the contact's whole torque on i
  (``i_forces.delta_torque``; the manual's "divided by the diameter" is not what 3.8
  writes): the tangential force's moment ``-(R_i - delta/2) e_n x F_t,i`` (e_n from j to
  i) plus the rolling friction torque, which is the opposite on j. ``torque_rolling`` is
  that remainder, on q. Verified: without rolling friction (``tests/data/liggghts/walls``,
  pairs and mesh walls alike, with lever ``R - delta/2``) it is 2e-16 N m; with epsd2
  (``tests/data/liggghts/series``) it stays within rmu |F_n| R_eff, mostly on it. It is
  stored as LIGGGHTS applies it, not projected: mostly perpendicular to n there (median
  |t . n| / |t| 0.2 %), but not on every row.

Walls (LIGGGHTS). ``compute wall/gran/local`` (mesh walls only in LIGGGHTS 3.8: a
primitive ``fix wall/gran ... plane`` is not reported) writes the same groups in the
same fixed order with other meanings (LIGGGHTS-PUBLIC ``compute_pair_gran_local.cpp``,
``add_wall_1``/``add_wall_2``; verified on ``tests/data/liggghts/walls``): ``pos`` =
contact point then particle position, ``vel`` = the wall's velocity at the contact
point then the particle's, ``id`` = mesh index (in ``fix wall/gran ... meshes``),
triangle id, particle id; ``force``/``torque`` act on the particle; ``delta`` =
radius - distance to the mesh; ``contactPoint`` is written as zeros. ``read_liggghts
(..., wall_contacts=...)`` keeps these contacts (``walls="keep"``) with the wall id
= mesh index, the wall's reference point = the contact point, its normal from the
contact point to the particle, its velocity the dumped one and its spin 0 (LIGGGHTS
does not dump a mesh's rotation: exact for translating meshes). :func:`iter_liggghts`
(and ``fabric convert liggghts --wall-contacts``) streams them too. LAMMPS's
``compute pair/local`` never lists wall contacts.

Box rate. The dumps do not carry it. LAMMPS with ``log=``: LAMMPS's own ``h_rate`` from
the log's fix deform history (:mod:`fabric.io.lammps_log`); else ``cell_rate=`` (dH/dt)
or ``erate=`` (the ``fix deform ... erate`` rates); else ``from_frames`` derives it from
the box history (warning where it was not constant); ``attrs["cell_rate_source"]`` says
which. LAMMPS's ``erate`` is an engineering
rate: L(t) = L0 (1 + erate (t - t0)), so dL/dt = erate L0 with L0 the box at the start
of the run that defined the fix (``erate_start``), not erate L(t).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence

import numpy as np
import pandas as pd
import xarray as xr

from ..kinematics.engines import effective_radius
from ..kinematics.vectors import cross, cross_z
from .damage import Damage, natural_key, settle
from .dump import AXES, Dump, DumpError, DumpWarning, cells, read_dump, read_files, unique_names
from .dump_checks import check_engine_geometry, check_inside_cell, check_planar
from .frames import check_wall_policy, from_frames, with_wall_layout
from .input_script import lammps_columns, liggghts_keywords, read_computes
from .liggghts_exact import exact_images
from .sources import expand

Source = "str | os.PathLike | Iterable[str | os.PathLike]"

#: Default ``columns=`` of :func:`read_lammps`: ``compute property/local patom1 patom2``
#: then ``compute pair/local dist force fx fy fz p1 ... p12`` (the fixture's dump).
LAMMPS_COLUMNS = ("patom1", "patom2", "dist", "force", "fx", "fy", "fz", *(f"p{k}" for k in range(1, 13)))

#: ``p1 ... p12`` of ``compute pair/local`` for ``pair_style granular`` (LAMMPS 20220106,
#: verified on the fixture): meaning -> internal name.
GRANULAR_EXTRA = {
    "p1": "ft_i_x", "p2": "ft_i_y", "p3": "ft_i_z", "p4": "ft_magnitude",
    "p5": "froll_i_x", "p6": "froll_i_y", "p7": "froll_i_z", "p8": "froll_magnitude",
    "p9": "twist_magnitude", "p10": "xij_x", "p11": "xij_y", "p12": "xij_z",
}

_PAIR_LOCAL = {"dist": "dist", "eng": "energy", "force": "fn_magnitude",
               "fx": "fn_i_x", "fy": "fn_i_y", "fz": "fn_i_z"}
_PROPERTY_LOCAL = {"patom1": "id1", "patom2": "id2", "ptype1": "type1", "ptype2": "type2"}

#: ``compute pair/gran/local`` groups in the order LIGGGHTS writes them, with their widths
#: and the names given here to their columns (``history``: the pair style's width).
LIGGGHTS_GROUPS = (
    ("pos", ("xi_x", "xi_y", "xi_z", "xj_x", "xj_y", "xj_z")),
    ("vel", ("vi_x", "vi_y", "vi_z", "vj_x", "vj_y", "vj_z")),
    ("id", ("id1", "id2", "periodic_flag")),
    ("force", ("f_i_x", "f_i_y", "f_i_z")),
    ("force_normal", ("fn_i_x", "fn_i_y", "fn_i_z")),
    ("force_tangential", ("ft_i_x", "ft_i_y", "ft_i_z")),
    ("torque", ("tq_i_x", "tq_i_y", "tq_i_z")),
    ("torque_normal", ("tqn_i_x", "tqn_i_y", "tqn_i_z")),
    ("torque_tangential", ("tqt_i_x", "tqt_i_y", "tqt_i_z")),
    ("history", None),
    ("contactArea", ("contact_area",)),
    ("delta", ("delta",)),
    ("contactPoint", ("cp_x", "cp_y", "cp_z")),
    ("ms_id", ("ms_id1", "ms_id2")),
    ("heatFlux", ("heat_flux",)),  # LIGGGHTS writes it into the last column
)

#: Names of the ``compute wall/gran/local`` columns whose meaning differs from
#: :data:`LIGGGHTS_GROUPS` (the other groups: same names, same meaning on the particle).
LIGGGHTS_WALL_GROUPS = {
    "pos": ("wcp_x", "wcp_y", "wcp_z", "xi_x", "xi_y", "xi_z"),
    "vel": ("vw_x", "vw_y", "vw_z", "vi_x", "vi_y", "vi_z"),
    "id": ("wall_id", "triangle_id", "id1"),
    "contactPoint": (None, None, None),  # written as zeros for walls
}

#: Default ``keywords=`` of :func:`read_liggghts` (the fixture's compute).
LIGGGHTS_KEYWORDS = ("pos", "vel", "id", "force", "torque", "delta", "contactPoint")
#: What ``compute pair/gran/local`` stores when given no keywords.
LIGGGHTS_NO_KEYWORDS = ("pos", "vel", "id", "force", "torque", "history", "contactArea")


# ----------------------------------------------------------------------------- public


def read_lammps(
    atoms: Source,
    contacts: Source,
    *,
    columns: Sequence[str] | Mapping[str, str] | None = None,
    pair_extra: Mapping[str, str] | None = None,
    dt: float | None = None,
    time_origin: float = 0.0,
    time: Sequence[float] | Callable | None = None,
    cell_rate=None,
    erate: Mapping[str, float] | Sequence[float] | None = None,
    erate_start: int | None = None,
    planar: bool = False,
    arms: str = "spheres",
    strict: bool = False,
    skip_bad: bool = False,
    version: str | None = None,
    log: str | os.PathLike | None = None,
    input_script: str | os.PathLike | None = None,
    walls: str = "keep",
) -> xr.Dataset:
    """Load a LAMMPS granular run from a ``dump custom`` and a ``dump local``.

    Parameters
    ----------
    atoms : str, path or list
        ``dump custom`` file(s): a path, a glob pattern or a list; plain or compressed;
        one or many snapshots per file. Needs ``id``, positions, ``vx vy vz``,
        ``omegax omegay omegaz`` and ``radius`` or ``diameter``, in any order.
    contacts : str, path or list
        ``dump local`` file(s) of ``compute property/local patom1 patom2`` and
        ``compute pair/local`` (same rows; use ``cutoff radius`` for touching pairs).
    columns : sequence of str, or mapping, optional
        The keyword of every dumped column, in the dump's order (e.g.
        ``["patom1", "patom2", "dist", "force", "fx", "fy", "fz", "p1", ..., "p12"]``,
        the default :data:`LAMMPS_COLUMNS`), or a mapping from header names to keywords
        (``{"c_prl[1]": "patom1", "c_prl[2]": "patom2", "c_pl[15]": "p10", ...}``).
        Unmapped columns are ignored; ``patom1`` and ``patom2`` are required. Without
        it, the ``compute pair/local`` and ``property/local`` commands of ``log`` or
        ``input_script`` that the dump's header names (``c_pl[3]``: compute ``pl``'s 3rd
        value) give the mapping (:mod:`fabric.io.input_script`); else the default.
    pair_extra : mapping, optional
        Meaning of ``p1 ... pN`` for the pair style (default :data:`GRANULAR_EXTRA`).
        Names understood: ``ft_i_x/y/z`` (tangential force on i [N]), ``xij_x/y/z``
        (x_i - x_j with the right image [m]), ``froll_i_x/y/z`` (``pair_style granular``'s
        rolling "force" F_r [N], see the module docstring) and ``twist_magnitude`` (its
        signed twisting torque [N m]).
    dt : float, optional
        Timestep [s]: ``time = time_origin + step * dt``. Without it, ``ITEM: TIME``
        (``dump_modify time yes``) is used.
    time_origin : float
        Time at step 0 [s] (e.g. after ``reset_timestep 0``).
    time : sequence of float or callable, optional
        Explicit times [s], one per snapshot in step order, or ``f(step) -> time``.
    cell_rate : array_like, optional
        dH/dt [m s-1], (3, 3) constant or (n_snapshots, 3, 3).
    erate : mapping or sequence, optional
        ``fix deform`` engineering rates [s-1]: ``{"x": 2.5, "y": 2.5, "z": -5.0}`` (or
        ``(ex, ey, ez)``); tilts ``"xy"``, ``"xz"``, ``"yz"`` are rates relative to the
        perpendicular length, as LAMMPS defines them.
    erate_start : int, optional
        The step at which the run of that ``fix deform`` started (its L0); default the
        first snapshot.
    planar : bool
        A 2D run (``dimension 2``): keep x, y and the z spin only.
    arms : {"spheres", "contact_point"}
        Passed to :func:`fabric.contacts.gather`.
    strict : bool
        Errors instead of warnings on incomplete last snapshots and on steps present in
        only one of the two dumps.
    skip_bad : bool
        Warnings instead of errors on damaged snapshots before the end of a series (cut
        short, corrupt gzip, rows that do not parse): they are skipped. The policy for
        every engine: :mod:`fabric.io.damage`.
    version, log : optional
        The LAMMPS version for ``attrs``, or a ``log.lammps`` (plain or gzip) whose first
        line names it; the log also gives the box rate (below) and, echoed, the computes
        behind the dump local's columns.
    input_script : str or path, optional
        The run's input script, for those computes where there is no log (lines with
        ``$`` variables are not substituted: the log's echo is).
    walls : {"keep", "drop"}
        For the readers' common signature: ``compute pair/local`` lists particle pairs
        only (``fix wall/gran`` contacts are not in it), so there is nothing to keep or drop.

    Returns
    -------
    xarray.Dataset
        Per :func:`fabric.io.from_frames`, with ``force_normal`` and ``force_tangential``
        (on q) where the dump has them, ``force_rolling`` and ``torque_rolling`` [N, N m]
        where the column map gives ``p5-p7``, ``torque_twisting`` [N m] where it gives ``p9``
        (signs: module docstring); ``attrs``: ``engine``, ``engine_version``,
        ``source_atoms``, ``source_contacts``, ``units_style``, ``time_source``,
        ``cell_rate_source``, ``contact_columns``.

    Raises
    ------
    DumpError
        Unreadable or inconsistent input, naming the file and the line or column.
    """
    atom_dump = read_dump(atoms, strict=strict, skip_bad=skip_bad, kind="ATOMS")
    local = read_dump(contacts, strict=strict, skip_bad=skip_bad, kind="ENTRIES")
    check_wall_policy(walls)
    columns, stated = _stated_columns(_header(local), local.files[0], columns, log, input_script)
    table, particles, described = _lammps_frames(atom_dump, local, columns, pair_extra, planar)
    ds = _assemble(atom_dump, local, table, particles, engine="LAMMPS", version=version, log=log, dt=dt,
                   time_origin=time_origin, time=time, cell_rate=cell_rate, erate=erate,
                   erate_start=erate_start, planar=planar, arms=arms, strict=strict,
                   described=described)
    return _columns_source(ds, stated)


def _header(local: Dump) -> list[str]:
    return [c for c in local.rows.columns if c != "step"]


def _stated_columns(header, file, columns, log, input_script):
    """``(columns, source)``: the user's ``columns=``, else the computes the log or input
    script state for the dump's header (``source`` says where), else the default."""
    if columns is not None:
        return columns, None
    stated = read_computes(log, input_script)
    found = None if stated is None else lammps_columns(stated, header, file)
    if found is None:
        return LAMMPS_COLUMNS, None
    return found, _where(stated, header)


def _stated_keywords(header, file, keywords, log, input_script, style="pair/gran/local"):
    """``(keywords, source)`` of a LIGGGHTS dump local, as :func:`_stated_columns`."""
    if keywords is not None:
        return keywords, None
    stated = read_computes(log, input_script)
    found = None if stated is None else liggghts_keywords(stated, header, file, style=style, width=_liggghts_width)
    if found is None:
        return LIGGGHTS_KEYWORDS if style == "pair/gran/local" else None, None
    return found, _where(stated, header)


def _where(stated, header) -> str:
    """Where the header's computes are defined, e.g. ``compute pl (log.lammps:172)``."""
    ids = dict.fromkeys(c.split("[")[0][2:] for c in header if c.startswith("c_"))
    return ", ".join(f"compute {i} ({d.where})" for i in ids for d in stated.definitions(i)[:1])


def _columns_source(ds, *sources):
    """``ds`` with ``attrs["contact_columns_source"]`` where the columns came from a log or script."""
    said = "; ".join(s for s in sources if s)
    if said:
        ds.attrs["contact_columns_source"] = said
    return ds


def _lammps_frames(atom_dump: Dump, local: Dump, columns, pair_extra, planar):
    """The contact table, the particle frame and the column description of a LAMMPS run."""
    mapping = _lammps_mapping(local, columns, pair_extra)
    table = pd.DataFrame({name: local.rows[col].to_numpy() for col, name in mapping.items()})
    table["step"] = local.rows["step"].to_numpy()
    _require_contact(table, local, ("id1", "id2"), "compute property/local patom1 patom2", mapping)
    _check_finite(table, local, {n: f"{c} ({n})" for c, n in mapping.items() if n.startswith(_USED)})
    if _has(table, "xij_"):
        check_engine_geometry(local, table, "xij_", "dist" if "dist" in table else None,
                              "fn_i_" if _has(table, "fn_i_") else None)
        table = table.assign(**{f"branch_{a}": -table[f"xij_{a}"] for a in AXES})  # id1 -> id2
    if _has(table, "fn_i_"):
        table = table.assign(**{f"force_normal_{a}": -table[f"fn_i_{a}"] for a in AXES})  # on id2
    if _has(table, "ft_i_"):
        table = table.assign(**{f"force_tangential_{a}": -table[f"ft_i_{a}"] for a in AXES})
    if _has(table, "froll_i_"):
        # p5-p7 are F_r with torque R_eff n_ij x F_r on i and the opposite on j (n_ij from j to i):
        # the same couple whichever atom LAMMPS calls i, equal to the force -F_r on either particle
        # at the contact point with lever R_eff. Stored so, and never flipped (module docstring).
        table = table.assign(**{f"force_rolling_{a}": -table[f"froll_i_{a}"] for a in AXES})
    if "twist_magnitude" in table:
        # p9 is signed (magtortwist): torque p9 n_ij on i, the opposite on j, i.e. p9 n on q either way
        table = table.assign(torque_twisting=table["twist_magnitude"])
    described = ", ".join(f"{c}={n}" for c, n in mapping.items())
    table.attrs.update(_lammps_time_level(_has(table, "branch_")))
    return table, _particle_frame(atom_dump, planar), described


def _lammps_time_level(engine_branch: bool) -> dict:
    """``time_level`` (and ``geometry_source``) of a LAMMPS dataset."""
    if not engine_branch:
        return {"time_level": "step n as dumped: positions, velocities and box after the step's integration and "
                              "box update; geometry rebuilt from those positions and that box"}
    return {
        "geometry_source": "compute pair/local p10-p12 (x_i - x_j as the pair style used it): branch, normal, "
                           "centre distance and overlap",
        "time_level": "positions, velocities, forces and the box: step n as dumped (after the step's integration "
                      "and fix deform's box update at its end); branch vectors, normals and overlaps: as the "
                      "pair style used them in step n, ghosts placed with the box of step n-1 (fix deform "
                      "changes the box at the end of a step; at a run's set-up snapshot the box of step n), "
                      "i.e. they differ from positions + box of step n by dH/dt dt k on boundary contacts; "
                      "cell_rate: the h_rate of step n",
    }


def read_liggghts(
    atoms: Source,
    contacts: Source,
    *,
    keywords: Sequence[str] | None = None,
    dt: float | None = None,
    time_origin: float = 0.0,
    time: Sequence[float] | Callable | None = None,
    cell_rate=None,
    erate: Mapping[str, float] | Sequence[float] | None = None,
    erate_start: int | None = None,
    arms: str = "spheres",
    strict: bool = False,
    skip_bad: bool = False,
    version: str | None = None,
    log: str | os.PathLike | None = None,
    input_script: str | os.PathLike | None = None,
    wall_contacts: Source | None = None,
    wall_keywords: Sequence[str] | None = None,
    walls: str = "keep",
    density: float | None = None,
) -> xr.Dataset:
    """Load a LIGGGHTS run from a ``dump custom`` and a ``dump local`` of ``pair/gran/local``.

    Parameters
    ----------
    atoms : str, path or list
        ``dump custom`` file(s), as for :func:`read_lammps`.
    contacts : str, path or list
        ``dump local`` file(s) of ``compute pair/gran/local``.
    keywords : sequence of str, optional
        The compute's keywords, in any order (LIGGGHTS writes its groups in the fixed
        order of :data:`LIGGGHTS_GROUPS`). Default: those of the ``compute
        pair/gran/local`` command the dump's header names (``c_pgl[1] ...``) in ``log``
        or ``input_script`` (:mod:`fabric.io.input_script`), else
        :data:`LIGGGHTS_KEYWORDS` (``pos vel id force torque delta contactPoint``: 25
        columns); an empty sequence means the compute's own default
        :data:`LIGGGHTS_NO_KEYWORDS`. ``id`` is required. The width of ``history`` is
        what the other groups leave.
    dt, time_origin, time, cell_rate, erate, erate_start, arms, strict, skip_bad, version, log, input_script
        As for :func:`read_lammps` (the log gives the version and the computes here, not
        the box rate: the ghosts' velocities give it).
    wall_contacts : str, path or list, optional
        ``dump local`` file(s) of ``compute wall/gran/local`` (particle-mesh contacts,
        same steps as ``contacts``); see the module docstring.
    wall_keywords : sequence of str, optional
        That compute's keywords (default: the ``compute wall/gran/local`` of ``log`` or
        ``input_script`` that the wall dump's header names, else ``keywords``); ``pos``
        and ``id`` required.
    walls : {"keep", "drop"}
        Keep the wall contacts as contacts with a flat wall (default: ``q = -1 - mesh
        index``, coordinate ``q_is_wall``, ``radius_q = inf``) or drop them.
    density : float, optional
        Particle density [kg m-3], for the masses where the atoms dump has no ``mass``
        column (they remove the half kick from the ghosts' velocities, with ``dt``).

    Returns
    -------
    xarray.Dataset
        Per :func:`fabric.io.from_frames`, with the engine's periodic images
        (:mod:`fabric.io.liggghts_exact`): the box each snapshot's images were placed with,
        fitted to the boundary pairs' ``contactPoint`` (or ``delta``), as ``cell``, and the
        box rate their ghosts carried (``vel``) as ``cell_rate``; ``attrs``
        ``geometry_source``, ``cell_source``, ``image_velocity_source``,
        ``cell_rate_source``, ``time_level`` say which. ``contact_point`` from ``contactPoint``;
        ``force_normal`` and ``force_tangential`` on q (from ``force_normal`` and
        ``force_tangential``, or ``force`` split along the branch vector);
        ``torque_rolling`` [N m] on q from ``torque`` and the tangential force (module
        docstring), on wall contacts too when the wall compute has ``force`` and ``torque``.
    """
    local = read_dump(contacts, strict=strict, skip_bad=skip_bad, kind="ENTRIES")
    atom_dump = read_dump(atoms, strict=strict, skip_bad=skip_bad, kind="ATOMS")
    keywords, stated = _stated_keywords(_header(local), local.files[0], keywords, log, input_script)
    table, particles, described = _liggghts_frames(atom_dump, local, keywords, dt=dt, density=density)
    rate_source = None
    if erate is not None:  # L0 from the dumped box, as iter_liggghts takes it (the fit may replace the box)
        cell_rate, rate_source = _erate_constant(atom_dump.snapshots, erate, erate_start, dt, time_origin, time)
        erate = None
    atom_dump, local, cell_rate, erate = _engine_box(table, atom_dump, local, cell_rate, erate)
    check_wall_policy(walls)
    wall_table = wall_files = wall_stated = None
    if wall_contacts is not None:
        wall_local = read_dump(wall_contacts, strict=strict, skip_bad=skip_bad, kind="ENTRIES")
        wall_keywords, wall_stated = _stated_keywords(_header(wall_local), wall_local.files[0], wall_keywords, log,
                                                      input_script, style="wall/gran/local")
        wall_table = _liggghts_wall_frames(wall_local, keywords if wall_keywords is None else wall_keywords)
        wall_files = wall_local.files
    ds = _assemble(atom_dump, local, table, particles, engine="LIGGGHTS", version=version, log=log, dt=dt,
                   time_origin=time_origin, time=time, cell_rate=cell_rate, erate=erate,
                   erate_start=erate_start, planar=False, arms=arms, strict=strict,
                   described=described, wall_table=wall_table, walls=walls, wall_files=wall_files,
                   wall_torque=_wall_torque(keywords if wall_keywords is None else wall_keywords))
    if rate_source is not None and not table.attrs["liggghts_exact"].rate_used:
        ds.attrs["cell_rate_source"] = rate_source
    return _columns_source(_engine_attrs(ds, table), stated, wall_stated)


def _erate_constant(snapshots, erate, erate_start, dt, time_origin, time):
    """``(dH/dt (3, 3), source)`` of ``fix deform ... erate`` with L0 from the first dumped snapshot."""
    first = snapshots.iloc[:1].reset_index(drop=True)
    times, _ = _times(first, dt, time_origin, time if callable(time) or time is None else time[:1], None)
    start = int(first["step"].iloc[0]) if erate_start is None else int(erate_start)
    rate, source = _erate_rate(erate, start, first, cells(first), times, dt, time_origin,
                               dict(zip(first["step"].tolist(), times.tolist())))
    return rate[0], source


def _wall_torque(keywords) -> bool:
    """Whether wall/gran/local with these keywords gives ``torque_rolling`` (torque and force)."""
    return {"torque", "force"} <= set(list(keywords) or LIGGGHTS_NO_KEYWORDS)


def _liggghts_frames(atom_dump: Dump, local: Dump, keywords, dt=None, density=None):
    """The contact table, the particle frame and the column description of a LIGGGHTS run.

    The engine's images (:func:`fabric.io.liggghts_exact.exact_images`) give the branch
    vectors and, with ``vel``, each row's image velocity; they ride on ``table.attrs``
    for :func:`_engine_box` and :func:`_engine_attrs`.
    """
    names = _liggghts_names(local, keywords)
    table = pd.DataFrame({name: local.rows[col].to_numpy() for col, name in zip(local.rows.columns, names) if name})
    table["step"] = local.rows["step"].to_numpy()
    _check_finite(table, local, {n: f"{c} ({n})" for c, n in zip(local.rows.columns, names) if n and n.startswith(_USED)})
    particles = _particle_frame(atom_dump, planar=False)
    _check_ids(table, local, ("id1", "id2"))
    exact = exact_images(table, particles, atom_dump, local, dt=dt, density=density)
    table = table.assign(**_branch_from_atoms(table, particles, atom_dump, exact))
    if exact.image_velocity is not None and exact.stale is None:
        table = table.assign(**{f"image_velocity_{a}": exact.image_velocity[:, k] for k, a in enumerate(AXES)})
    if _has(table, "cp_"):
        table = table.assign(**{f"contact_point_{a}": table[f"cp_{a}"] for a in AXES})
    table = table.assign(**_liggghts_forces(table))
    if _has(table, "tq_i_") and _has(table, "force_tangential_"):
        table = table.assign(**_liggghts_rolling_torque(table, particles))
    described = f"compute pair/gran/local {' '.join(keywords)}: " + " ".join(n for n in names if n)
    table.attrs["liggghts_exact"] = exact
    return table, particles, described


def _engine_box(table, atom_dump: Dump, local: Dump, cell_rate, erate):
    """The dumps with the box the images were placed with, and the box rate their ghosts carried.

    Returns ``(atom_dump, local, cell_rate, erate)``: unchanged without the engine's images
    (LAMMPS, or LIGGGHTS without ``contactPoint``/``delta``/``vel``); the ghosts' rate
    replaces the user's ``cell_rate=``/``erate=`` where it is known for every snapshot,
    unless their half kick could not be removed (then it is used only without a user's
    rate, with a warning).
    """
    import dataclasses

    exact = table.attrs.get("liggghts_exact")
    if exact is None:
        return atom_dump, local, cell_rate, erate
    common = np.intersect1d(atom_dump.snapshots["step"].to_numpy(), local.snapshots["step"].to_numpy())
    _check_boxes(atom_dump, local, common)  # the boxes as written: both dumps get the fitted one below
    cols = [f"cell_{a}{b}" for a in AXES for b in AXES]
    dumps = []
    for dump in (atom_dump, local):
        snaps = dump.snapshots.copy()
        known = np.isin(snaps["step"].to_numpy(), exact.steps)
        if known.any() and all(c in snaps for c in cols):
            cell = exact.cell_at(snaps["step"].to_numpy()[known])
            snaps.loc[known, cols] = cell.reshape(-1, 9)
        dumps.append(dataclasses.replace(dump, snapshots=snaps))
    rate = exact.cell_rate_at(common)
    user = cell_rate is not None or erate is not None
    exact.rate_used = rate is not None and not (user and exact.stale)
    if exact.rate_used:
        if exact.stale:
            warnings.warn(exact.stale, DumpWarning, stacklevel=3)
        elif user:
            warnings.warn("the ghosts' velocities give the box rate of every snapshot: cell_rate=/erate= not used",
                          DumpWarning, stacklevel=3)
        cell_rate, erate = rate, None
    return dumps[0], dumps[1], cell_rate, erate


def _engine_attrs(ds, table):
    """``ds`` with the sources of the engine's images (:func:`_liggghts_frames`) in ``attrs``."""
    exact = table.attrs.get("liggghts_exact")
    if exact is not None:
        rate = ("cell_rate_source", "image_velocity_source")
        ds.attrs.update({k: v for k, v in exact.attrs.items() if k not in rate or exact.rate_used})
    return ds


def _liggghts_wall_frames(wall_local: Dump, keywords):
    """Contact rows (``id2_is_wall``) of a ``compute wall/gran/local`` dump."""
    keywords = list(keywords) or list(LIGGGHTS_NO_KEYWORDS)
    if "pos" not in keywords or "id" not in keywords:
        raise DumpError(f"{wall_local.files[0]}: reading wall contacts needs the 'pos' and 'id' keywords of "
                        "compute wall/gran/local (contact point, particle position, mesh and particle ids)")
    names = _liggghts_names(wall_local, keywords)
    renamed, k = [], 0
    for group, widths in LIGGGHTS_GROUPS:
        if group not in keywords:
            continue
        width = len(widths) if widths else len(names) - sum(
            len(w) for g, w in LIGGGHTS_GROUPS if g in keywords and w is not None)
        renamed += list(LIGGGHTS_WALL_GROUPS.get(group, names[k:k + width]))
        k += width
    cols = [c for c in wall_local.rows.columns if c != "step"]
    table = pd.DataFrame({n: wall_local.rows[c].to_numpy() for c, n in zip(cols, renamed) if n})
    table["step"] = wall_local.rows["step"].to_numpy()
    _check_finite(table, wall_local, {n: f"{c} ({n})" for c, n in zip(cols, renamed) if n})
    _check_ids(table, wall_local, ("id1", "wall_id"))
    dup = table.duplicated(["step", "id1", "wall_id"], keep=False).to_numpy()
    if dup.any():
        r = np.flatnonzero(dup)
        raise DumpError(f"{wall_local.where(int(r[0]))}: particle {int(table['id1'].iloc[r[0]])} touches mesh "
                        f"{int(table['wall_id'].iloc[r[0]])} twice at step {int(table['step'].iloc[r[0]])} "
                        f"(triangles {table['triangle_id'].iloc[r[:2]].astype(int).tolist()}): one contact per "
                        "particle and mesh is expected")
    cp = table[[f"wcp_{a}" for a in AXES]].to_numpy()
    xi = table[[f"xi_{a}" for a in AXES]].to_numpy()
    n = xi - cp
    n = n / np.linalg.norm(n, axis=1, keepdims=True)  # the wall's normal at the contact, toward the particle
    out = {"step": table["step"].to_numpy(), "id1": table["id1"].to_numpy(), "id2": table["wall_id"].to_numpy(),
           "id2_is_wall": True, "liggghts_triangle": table["triangle_id"].to_numpy()}
    out.update({f"wall_point_{a}": cp[:, j] for j, a in enumerate(AXES)})
    out.update({f"contact_point_{a}": cp[:, j] for j, a in enumerate(AXES)})
    out.update({f"wall_normal_{a}": n[:, j] for j, a in enumerate(AXES)})
    if _has(table, "vw_"):
        out.update({f"wall_v{a}": table[f"vw_{a}"].to_numpy() for a in AXES})
    out.update({f"wall_w{a}": 0.0 for a in AXES})
    if _has(table, "f_i_"):
        f = -table[[f"f_i_{a}" for a in AXES]].to_numpy()  # on the wall (id2)
        fn = np.sum(f * -n, axis=1, keepdims=True) * -n
        out.update({f"force_normal_{a}": fn[:, j] for j, a in enumerate(AXES)})
        out.update({f"force_tangential_{a}": (f - fn)[:, j] for j, a in enumerate(AXES)})
    if "delta" in table:
        out["liggghts_delta"] = table["delta"].to_numpy()
    if _has(table, "tq_i_") and _has(table, "f_i_"):  # torque_rolling needs the radius: in _wall_rows
        out.update({f"liggghts_torque_i_{a}": table[f"tq_i_{a}"].to_numpy() for a in AXES})
        out["liggghts_wall_distance"] = np.linalg.norm(xi - cp, axis=1)
    frame = pd.DataFrame(out)
    frame.attrs["dump"] = wall_local
    return frame


# ----------------------------------------------------------------------------- columns


def _has(table, stem):
    return all(f"{stem}{a}" in table for a in AXES)


def _lammps_mapping(local: Dump, columns, pair_extra) -> dict[str, str]:
    """Header name -> internal name for a LAMMPS dump local."""
    header = [c for c in local.rows.columns if c != "step"]
    extra = GRANULAR_EXTRA if pair_extra is None else dict(pair_extra)
    if columns is None:
        columns = LAMMPS_COLUMNS
    if isinstance(columns, Mapping):
        unknown = [c for c in columns if c not in header]
        if unknown:
            raise DumpError(f"{local.files[0]}: columns= names header columns {unknown} that the dump "
                            f"does not have; its columns are {header}")
        pairs = list(columns.items())
    else:
        columns = list(columns)
        if len(columns) != len(header):
            raise DumpError(
                f"{local.files[0]}: the dump has {len(header)} columns ({' '.join(header)}) but columns= "
                f"gives {len(columns)} keywords ({' '.join(map(str, columns))}); {_header_widths(header)}. "
                "The compute pair/local and property/local commands in the run's log or input script state "
                "them: give log= or input_script= (fabric convert lammps --log, --input), or one keyword per "
                "dumped column, or a mapping {header name: keyword}"
            )
        pairs = list(zip(header, columns))
    out = {}
    for col, key in pairs:
        if key is None or key == "skip":
            continue
        if key in _PROPERTY_LOCAL:
            out[col] = _PROPERTY_LOCAL[key]
        elif key in _PAIR_LOCAL:
            out[col] = _PAIR_LOCAL[key]
        elif key.startswith("p") and key[1:].isdigit():
            if key in extra:
                out[col] = extra[key]
        else:
            raise DumpError(
                f"unknown contact keyword {key!r} for column {col!r}; expected compute pair/local "
                f"keywords {sorted(_PAIR_LOCAL)} or p1..pN, or compute property/local {sorted(_PROPERTY_LOCAL)}"
            )
    return out


def _header_widths(header) -> str:
    """What a LAMMPS dump local header asks for, e.g. "columns= needs 2 values of compute prl,
    then 11 of compute pl, in its command's order"."""
    per: dict[str, int] = {}
    for c in header:
        cid = c.split("[")[0][2:] if c.startswith("c_") else c
        per[cid] = per.get(cid, 0) + 1
    parts = [f"{n} value{'s' if n > 1 else ''} of compute {cid}" if cid != "index" else "index" for cid, n in per.items()]
    return "columns= needs " + ", then ".join(parts) + ", each in its command's order"


def _liggghts_names(local: Dump, keywords) -> list[str | None]:
    """Internal name of every column of a pair/gran/local dump (None: not used)."""
    keywords = list(keywords) or list(LIGGGHTS_NO_KEYWORDS)
    known = [g for g, _ in LIGGGHTS_GROUPS]
    unknown = [k for k in keywords if k not in known]
    if unknown:
        raise DumpError(f"unknown compute pair/gran/local keywords {unknown}; LIGGGHTS knows {known}")
    if "id" not in keywords:
        raise DumpError("read_liggghts needs the 'id' keyword of compute pair/gran/local (the particle ids)")
    header = [c for c in local.rows.columns if c != "step"]
    fixed = sum(len(w) for g, w in LIGGGHTS_GROUPS if g in keywords and w is not None)
    history = len(header) - fixed if "history" in keywords else 0
    if history < 0 or (history == 0 and "history" not in keywords and fixed != len(header)) or (
            "history" in keywords and history == 0):
        widths = ", ".join(f"{g} {len(w) if w else 'n'}" for g, w in LIGGGHTS_GROUPS if g in keywords)
        raise DumpError(
            f"{local.files[0]}: the dump has {len(header)} columns but compute pair/gran/local "
            f"{' '.join(keywords)} writes {fixed}{' + history' if 'history' in keywords else ''} (in its fixed "
            f"order: {widths}); {_matching_keywords(len(header), keywords)}. The compute's command in the run's "
            "log or input script states them: give log= or input_script= (fabric convert liggghts --log, "
            "--input), or keywords="
        )
    names: list[str | None] = []
    for group, widths in LIGGGHTS_GROUPS:
        if group in keywords:
            names += list(widths) if widths else [f"history_{k + 1}" for k in range(history)]
    return names


def _liggghts_width(keywords) -> int | None:
    """Columns ``compute pair/gran/local`` writes with these keywords (None: any, with ``history``)."""
    keywords = list(keywords) or list(LIGGGHTS_NO_KEYWORDS)
    if "history" in keywords:
        return None
    return sum(len(w) for g, w in LIGGGHTS_GROUPS if g in keywords)


def _matching_keywords(n_columns: int, given, shown: int = 4) -> str:
    """A sentence listing the keyword sets (with ``id``, without ``history``) that write
    ``n_columns`` columns, those closest to ``given`` first."""
    import itertools

    groups = [(g, len(w)) for g, w in LIGGGHTS_GROUPS if w is not None and g != "id"]
    given = set(given)
    sets = []
    for k in range(len(groups) + 1):
        for combo in itertools.combinations(groups, k):
            if 3 + sum(w for _, w in combo) == n_columns:
                chosen = {"id", *(g for g, _ in combo)}
                sets.append((len(chosen ^ given), [g for g, _ in LIGGGHTS_GROUPS if g in chosen]))
    if not sets:
        return f"no keyword set without history writes {n_columns} columns"
    sets.sort(key=lambda s: s[0])
    listed = "; ".join(" ".join(s) for _, s in sets[:shown])
    more = f" (closest {shown} of {len(sets)})" if len(sets) > shown else ""
    return f"keyword sets that write {n_columns} columns{more}: {listed}"


def _minimum_image(d: np.ndarray, cell: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """``d - H round(H^-1 d)`` in periodic directions; ``d (N, 3)``, ``cell (N, 3, 3)``."""
    frac = np.linalg.solve(cell, d[..., None])[..., 0]
    shift = np.where(periodic, np.round(frac), 0.0)
    return d - np.einsum("nij,nj->ni", cell, shift)


def _branch_from_atoms(table, particles, atom_dump: Dump, exact=None):
    """Branch from id1 to id2's touching image with the atoms dump's positions.

    With ``exact`` (:class:`fabric.io.liggghts_exact.ExactImages`) its vectors: the
    images with the box fitted to the pair dump's own numbers. Otherwise the minimum image
    with the dump's box, which LIGGGHTS writes to 6 digits (and one step after the images
    were placed): boundary contacts then carry its error. Unknown ids get NaN here and are
    reported, with their file and line, by ``_assemble``.
    """
    if exact is not None:
        return {f"branch_{a}": exact.branch[:, k] for k, a in enumerate(AXES)}
    steps, ids = particles["step"].to_numpy(), particles["id"].to_numpy()
    width = int(max(ids.max(), table["id1"].max(), table["id2"].max())) + 1
    key = steps * width + ids
    order = np.argsort(key)
    xyz = particles[list(AXES)].to_numpy()

    def position(name):
        k = table["step"].to_numpy() * width + table[name].to_numpy()
        at = order[np.clip(np.searchsorted(key, k, sorter=order), 0, len(order) - 1)]
        return np.where((key[at] == k)[:, None], xyz[at], np.nan)

    snaps = atom_dump.snapshots.set_index("step")
    where = np.clip(np.searchsorted(snaps.index.to_numpy(), table["step"].to_numpy()), 0, len(snaps) - 1)
    cell = cells(atom_dump.snapshots)[where]
    periodic = atom_dump.snapshots[[f"periodic_{a}" for a in AXES]].to_numpy(bool)[where]
    d = position("id2") - position("id1")
    d = _minimum_image(np.nan_to_num(d), cell, periodic) + 0 * d  # NaN stays NaN
    return {f"branch_{a}": d[:, k] for k, a in enumerate(AXES)}


def _liggghts_forces(table):
    """Forces on id2 (LIGGGHTS writes them on id1); ``force`` alone is split along the branch,
    ``force`` with ``force_normal`` gives the tangential part as their difference."""
    out = {}
    if _has(table, "fn_i_"):
        out.update({f"force_normal_{a}": -table[f"fn_i_{a}"] for a in AXES})
    if _has(table, "ft_i_"):
        out.update({f"force_tangential_{a}": -table[f"ft_i_{a}"] for a in AXES})
    if _has(table, "f_i_") and "force_normal_x" in out and "force_tangential_x" not in out:
        out.update({f"force_tangential_{a}": -table[f"f_i_{a}"] - out[f"force_normal_{a}"] for a in AXES})
    if _has(table, "f_i_") and _has(table, "branch_") and not out:
        f = -table[[f"f_i_{a}" for a in AXES]].to_numpy()
        n = table[[f"branch_{a}" for a in AXES]].to_numpy()
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        fn = np.sum(f * n, axis=1, keepdims=True) * n
        out.update({f"force_normal_{a}": fn[:, k] for k, a in enumerate(AXES)})
        out.update({f"force_tangential_{a}": (f - fn)[:, k] for k, a in enumerate(AXES)})
    return out


def _radius_of(table, particles, name):
    """Radius of particle ``table[name]`` at each row's step (NaN for an unknown id)."""
    steps, ids = particles["step"].to_numpy(), particles["id"].to_numpy()
    width = int(max(ids.max(), table[name].max())) + 1
    key = steps * width + ids
    order = np.argsort(key)
    k = table["step"].to_numpy() * width + table[name].to_numpy()
    at = order[np.clip(np.searchsorted(key, k, sorter=order), 0, len(order) - 1)]
    return np.where(key[at] == k, particles["radius"].to_numpy()[at], np.nan)


def _liggghts_rolling_torque(table, particles):
    """``torque_rolling`` on id2 from pair/gran/local ``torque``: the torque on i less its tangential part.

    LIGGGHTS 3.8 writes the contact's whole torque on i (``i_forces.delta_torque``, not the
    torque over the diameter that its manual says): ``-(R_i - delta/2) e_n x F_t,i`` with
    ``e_n = (x_i - x_j)/|.|``, plus the rolling friction torque (``rolling_friction epsd2``
    etc.), which is the opposite on j. Verified on the fixtures: without rolling friction
    (``tests/data/liggghts/walls``) the torque is that tangential part to 2e-16 N m; with
    epsd2 (``tests/data/liggghts/series``) the remainder stays within rmu |F_n| R_eff.
    """
    b = table[[f"branch_{a}" for a in AXES]].to_numpy()  # id1 -> id2
    length = np.linalg.norm(b, axis=1)
    r1, r2 = _radius_of(table, particles, "id1"), _radius_of(table, particles, "id2")
    lever = r1 - 0.5 * (r1 + r2 - length)  # R_i - delta/2
    ft2 = table[[f"force_tangential_{a}" for a in AXES]].to_numpy()  # on id2: F_t,i = -ft2, e_n = -b/|b|
    rolling_i = table[[f"tq_i_{a}" for a in AXES]].to_numpy() + lever[:, None] * np.cross(b / length[:, None], ft2)
    return {f"torque_rolling_{a}": -rolling_i[:, k] for k, a in enumerate(AXES)}  # on id2


#: Internal contact names whose values the dataset uses (checked for NaN and inf).
_USED = ("id1", "id2", "xij_", "fn_i_", "ft_i_", "f_i_", "cp_", "froll_i_", "twist_magnitude", "tq_i_")


def _require_contact(table, local, names, what, mapping):
    missing = [n for n in names if n not in table]
    if missing:
        raise DumpError(f"{local.files[0]}: no column is mapped to {missing} ({what}); the mapping is "
                        f"{mapping}, the dump's columns {[c for c in local.rows.columns if c != 'step']}")


# ----------------------------------------------------------------------------- particles


_POSITIONS = (("x", "y", "z"), ("xu", "yu", "zu"), ("xs", "ys", "zs"), ("xsu", "ysu", "zsu"))


def _particle_frame(dump: Dump, planar: bool) -> pd.DataFrame:
    rows = dump.rows
    found = [c for c in rows.columns if c != "step"]
    missing = []
    pos = next((p for p in _POSITIONS if all(c in rows for c in p)), None)
    if pos is None:
        missing.append("positions (x y z, xu yu zu, xs ys zs or xsu ysu zsu)")
    for group in (("id",), ("vx", "vy", "vz"), ("omegax", "omegay", "omegaz")):
        missing += [c for c in group if c not in rows]
    if "radius" not in rows and "diameter" not in rows:
        missing.append("radius (or diameter)")
    if missing:
        raise DumpError(f"{dump.files[0]}: the atoms dump lacks the columns {missing}; found {found}")
    xyz = rows[list(pos)].to_numpy()
    if pos[0].startswith("xs"):  # scaled: x = origin + H s
        snap = dump.snapshot_index()
        origin = dump.snapshots[[f"origin_{a}" for a in AXES]].to_numpy()[snap]
        xyz = origin + np.einsum("nij,nj->ni", cells(dump.snapshots)[snap], xyz)
    if planar:
        check_planar(dump, xyz, rows["vz"].to_numpy(), rows[["omegax", "omegay"]].to_numpy())
    if not pos[0].endswith("u"):  # wrapped positions (unwrapped ones may be anywhere)
        check_inside_cell(dump, xyz)
    radius = rows["radius"].to_numpy() if "radius" in rows else 0.5 * rows["diameter"].to_numpy()
    frame = {"step": rows["step"].to_numpy(), "id": rows["id"].to_numpy()}
    used = {"id": "id", **{a: c for a, c in zip(AXES, pos)}, "radius": "radius" if "radius" in rows else "diameter"}
    axes = AXES[:2] if planar else AXES
    frame.update({a: xyz[:, k] for k, a in enumerate(axes)})
    frame.update({f"v{a}": rows[f"v{a}"].to_numpy() for a in axes})
    for a in (("z",) if planar else AXES):
        frame[f"w{a}"] = rows[f"omega{a}"].to_numpy()
        used[f"w{a}"] = f"omega{a}"
    used.update({f"v{a}": f"v{a}" for a in axes})
    frame["radius"] = radius
    out = pd.DataFrame(frame)
    _check_finite(out, dump, {k: v for k, v in used.items() if k in out})
    _check_ids(out, dump, ("id",))
    return out


def _check_finite(frame, dump: Dump, columns: Mapping[str, str]):
    """NaN or inf in a used column: error naming file, line and header column."""
    values = frame[list(columns)].to_numpy(dtype=np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        _missing_columns(dump, int(row), [v.split(" (")[0] for v in columns.values()])
        name = list(columns.values())[col]
        raise DumpError(f"{dump.where(int(row))}: column {name!r} holds {values[row, col]} "
                        f"({int(bad.any(axis=1).sum())} rows with NaN or inf in the columns used)")


def _missing_columns(dump: Dump, row: int, used: Sequence[str]) -> None:
    """Raise if the snapshot of ``row`` lacks some of the ``used`` header columns (the
    union of a series' columns is NaN there): missing columns, not values."""
    head = dump.headers[int(np.searchsorted(dump.offsets, row, side="right") - 1)]
    own = set(unique_names(head.columns, len(head.columns)))
    missing = [c for c in dict.fromkeys(used) if c not in own]
    if missing:
        raise DumpError(f"{dump.files[head.file]}:{head.line}: the snapshot at step {head.step} lacks the columns "
                        f"{missing} that the other snapshots have (its header names {len(head.columns)} columns: "
                        f"{' '.join(head.columns[:6])}{' ...' if len(head.columns) > 6 else ''}); "
                        "was it written by another dump command, or cut?")


def _check_ids(frame, dump, names):
    for name in names:
        v = frame[name].to_numpy()
        bad = v != np.round(v)
        if bad.any():
            row = int(np.argmax(bad))
            raise DumpError(f"{dump.where(row)}: particle id column holds {v[row]}, not an integer")
        frame[name] = v.astype(np.int64)


# ----------------------------------------------------------------------------- assembly


def _assemble(atom_dump, local, table, particles, *, engine, version, log, dt, time_origin, time, cell_rate,
              erate, erate_start, planar, arms, strict, described, wall_table=None, walls="keep", wall_files=None,
              wall_torque=False):
    """The dataset of one run, or of one block of it.

    ``wall_files`` (the whole wall series, also for a block without wall snapshots) and
    ``wall_torque`` (its keywords give ``torque_rolling``: :func:`_wall_torque`) decide the
    wall variables, so that every block of a series has the same ones.
    """
    _check_ids(table, local, ("id1", "id2"))
    steps = _common_steps(atom_dump, local, strict)
    keep_a = np.isin(particles["step"].to_numpy(), steps)
    keep_c = np.isin(table["step"].to_numpy(), steps)
    _check_contact_ids(particles[keep_a], table, keep_c, local)
    _check_duplicates(table, keep_c, local)
    _check_boxes(atom_dump, local, steps)
    snaps = atom_dump.snapshots.set_index("step").loc[steps].reset_index()
    if dt is None and time is None and engine == "LAMMPS" and not np.isfinite(snaps["time"].to_numpy()).all():
        dt = _log_timestep(log)
    times, time_source = _times(snaps, dt, time_origin, time, atom_dump)
    to_time = dict(zip(steps.tolist(), times.tolist()))
    particles = particles[keep_a].assign(time=lambda f: f["step"].map(to_time))
    contacts = table[keep_c].assign(time=lambda f: f["step"].map(to_time))
    resistance = [n for n, stem in _RESISTANCE.items() if _has(table, stem) or stem in table]
    if wall_files is not None and walls == "keep":  # a variable only if the wall contacts have it too
        resistance = [n for n in resistance if n == "torque_rolling" and wall_torque]
    if wall_table is not None:
        contacts = pd.concat([contacts, _wall_rows(wall_table, particles, steps, to_time, strict)],
                             ignore_index=True)
    if wall_files is not None:
        described += f"; walls: compute wall/gran/local from {_describe(wall_files)}"
    box, rate_source = _box_frame(snaps, times, cell_rate=cell_rate, erate=erate, erate_start=erate_start,
                                  dt=dt, time_origin=time_origin, to_time=to_time,
                                  # LIGGGHTS: its 6-digit dumped boxes cannot give the start boxes
                                  log=log if engine == "LAMMPS" else None)
    units = atom_dump.units or local.units
    attrs = {
        "engine": engine,
        "engine_version": version or _version(log) or "unknown",
        "source_atoms": _describe(atom_dump.files),
        "source_contacts": _describe(local.files),
        "units_style": units or "not written (dump_modify units yes); SI assumed",
        "time_source": time_source,
        "contact_columns": described,
        "force_convention": f"{engine} writes forces on id1 (i); stored negated: the force on id2, then on q",
    }
    if rate_source:
        attrs["cell_rate_source"] = rate_source
    if units and units != "si":
        attrs["units"] = f"LAMMPS units style {units!r}, not SI"
    ds = from_frames(particles, contacts, box, planar=planar, arms=arms, attrs=attrs,
                     source=f"{_describe(atom_dump.files)} + {_describe(local.files)}", wall_policy=walls)
    ds.attrs.update({k: v for k, v in table.attrs.items() if k == "time_level" or k.endswith("_source")})
    ds = _add_resistance(ds, resistance)
    if wall_files is not None:
        ds = _wall_layout(ds, walls)
    return ds


#: Rolling and twisting resistance: dataset name -> column stem of the contact frame
#: (``from_frames`` places them: ``torque_rolling`` on id2, flipped onto q like the forces;
#: ``force_rolling`` and ``torque_twisting`` the same for p and q, never flipped).
_RESISTANCE = {"force_rolling": "force_rolling_", "torque_rolling": "torque_rolling_",
               "torque_twisting": "torque_twisting"}


def _add_resistance(ds, names):
    """Keep, of the rolling and twisting resistance (:mod:`fabric.schema`) that
    ``from_frames`` placed from the rows, only ``names`` (a variable goes in only where
    every block of the series has it: with walls, only a ``torque_rolling`` that the wall
    keywords give too); where the rows give ``force_rolling`` but not ``torque_rolling``
    (LAMMPS), the torque on q follows as ``-R_eff n x force_rolling``.
    """
    from ..schema import OPTIONAL

    ds = ds.drop_vars([n for n in _RESISTANCE if n in ds and n not in names])
    planar = ds.sizes.get("i") == 2
    if "force_rolling" in ds and "torque_rolling" not in ds:
        dims = OPTIONAL["torque_rolling"].dims_for(planar)
        torque = xr.apply_ufunc(_rolling_torque, ds["normal"], ds["force_rolling"], ds["radius_p"], ds["radius_q"],
                                input_core_dims=[["i"], ["i"], [], []], output_core_dims=[[d for d in dims if d == "i"]])
        ds["torque_rolling"] = torque.transpose(*dims).assign_attrs(OPTIONAL["torque_rolling"].attrs())
    return ds


def _rolling_torque(normal, force_rolling, radius_p, radius_q):
    """``-R_eff n x force_rolling`` [N m], the torque on q (2D: its z component)."""
    reff = effective_radius(radius_p, radius_q)
    if normal.shape[-1] == 2:
        return -reff * cross_z(normal, force_rolling)
    return -reff[..., None] * cross(normal, force_rolling)


def _wall_layout(ds, walls):
    """The same wall variables and attributes in every block of a series given a wall dump.

    ``from_frames`` adds ``q_is_wall`` and the ``wall_*`` state only where wall contacts
    exist: a block (or run) without any still gets them (False, NaN), so that blocks of
    one series can go into one archive; the attribute says what was done without counts.
    """
    if walls == "drop":
        ds.attrs["wall_contacts"] = "contacts with walls (compute wall/gran/local) dropped (walls='drop')"
        return ds
    ds.attrs["wall_contacts"] = ("contacts with walls (compute wall/gran/local) kept: q = -1 - mesh index "
                                 "(q_is_wall), flat surface radius_q = inf, the mesh's velocity at the contact point")
    return with_wall_layout(ds)


def _wall_rows(wall_table, particles, steps, to_time, strict):
    """Wall contact rows at the common steps, their particle ids checked against the atoms."""
    dump = wall_table.attrs["dump"]
    s = wall_table["step"].to_numpy()
    missing = np.setdiff1d(steps, s)
    keep = np.isin(s, steps)
    if (~keep).any() or len(missing):
        msg = (f"wall contacts ({_describe(dump.files)}): steps {np.unique(s[~keep])[:10].tolist()} are not in both "
               f"other dumps" if (~keep).any() else "")
        if strict and msg:
            raise DumpError(msg)
        if msg:
            warnings.warn(msg + "; dropped them", DumpWarning, stacklevel=5)
    rows = wall_table[keep]
    known = set(zip(particles["step"].tolist(), particles["id"].tolist()))
    bad = [k for k, key in enumerate(zip(rows["step"].tolist(), rows["id1"].tolist())) if key not in known]
    if bad:
        r = int(np.flatnonzero(keep)[bad[0]])
        raise DumpError(f"{dump.where(r)}: wall contacts name particle ids that the atoms dump does not have at "
                        f"their step: {sorted({int(rows['id1'].iloc[k]) for k in bad})[:20]}")
    if _has(rows, "liggghts_torque_i_") and _has(rows, "force_tangential_"):
        # as for pairs (_liggghts_rolling_torque): LIGGGHTS's lever is R - delta/2 = (R + distance)/2,
        # e_n the wall normal toward the particle, F_t,i = -(tangential force on the wall)
        lever = 0.5 * (_radius_of(rows, particles, "id1") + rows["liggghts_wall_distance"].to_numpy())
        n = rows[[f"wall_normal_{a}" for a in AXES]].to_numpy()
        ft_wall = rows[[f"force_tangential_{a}" for a in AXES]].to_numpy()
        rolling_i = rows[[f"liggghts_torque_i_{a}" for a in AXES]].to_numpy() - lever[:, None] * np.cross(n, ft_wall)
        rows = rows.assign(**{f"torque_rolling_{a}": -rolling_i[:, k] for k, a in enumerate(AXES)})  # on the wall
    return rows.assign(time=lambda f: f["step"].map(to_time))


def _describe(files):
    return ", ".join(files) if len(files) <= 4 else f"{files[0]} ... {files[-1]} ({len(files)} files)"


def _version(log):
    if log is None:
        return None
    from .dump import read_text

    data, _, _ = read_text(log)
    first = data[: data.find(b"\n")].decode("ascii", "replace").strip()
    # "LAMMPS (29 Sep 2021 - Update 2)": the version is what the parentheses hold (the
    # engine's name is attrs["engine"] already; "source" joins the two)
    for engine in ("LAMMPS", "LIGGGHTS"):
        if first.startswith(f"{engine} (") and first.endswith(")"):
            return first[len(engine) + 2:-1].strip() or None
    return first or None


def _common_steps(atom_dump, local, strict):
    a = atom_dump.snapshots["step"].to_numpy()
    c = local.snapshots["step"].to_numpy()
    common = np.intersect1d(a, c)
    only_a, only_c = np.setdiff1d(a, c), np.setdiff1d(c, a)
    if len(common) == 0:
        raise DumpError(f"no step is in both the atoms ({_describe(atom_dump.files)}: steps {a[:5].tolist()}...) "
                        f"and the contacts ({_describe(local.files)}: steps {c[:5].tolist()}...)")
    if len(only_a) or len(only_c):
        msg = "; ".join(
            f"steps {s[:10].tolist()} are only in the {what} ({_describe(files)})"
            for s, what, files in ((only_a, "atoms", atom_dump.files), (only_c, "contacts", local.files)) if len(s)
        )
        if strict:
            raise DumpError(msg)
        warnings.warn(msg + "; dropped them", DumpWarning, stacklevel=4)
    return common


def _check_contact_ids(particles, table, keep, local):
    steps = particles["step"].to_numpy()
    width = int(max(particles["id"].max(), table["id1"].max(), table["id2"].max())) + 1
    known = np.sort(steps * width + particles["id"].to_numpy())
    for name in ("id1", "id2"):
        key = table["step"].to_numpy() * width + table[name].to_numpy()
        at = np.clip(np.searchsorted(known, key), 0, len(known) - 1)
        bad = keep & (known[at] != key)
        if bad.any():
            row = int(np.argmax(bad))
            ids = sorted(set(table[name].to_numpy()[bad].tolist()))
            raise DumpError(
                f"{local.where(row)}: contacts name particle ids that the atoms dump does not have at "
                f"their step: {ids[:20]}{' ...' if len(ids) > 20 else ''} ({int(bad.sum())} rows; first at step "
                f"{int(table['step'].iloc[row])})"
            )


def _check_duplicates(table, keep, local):
    a, b = table["id1"].to_numpy(), table["id2"].to_numpy()
    key = pd.DataFrame({"s": table["step"].to_numpy(), "p": np.minimum(a, b), "q": np.maximum(a, b)})
    dup = key.duplicated(keep=False).to_numpy() & keep
    if dup.any():
        rows = np.flatnonzero(dup)
        first = key.iloc[rows[0]]
        same = rows[(key.iloc[rows] == first).all(axis=1).to_numpy()]
        raise DumpError(
            f"duplicate contact rows for the pair ({first.p}, {first.q}) at step {first.s}: "
            f"{' and '.join(local.where(int(r)) for r in same[:3])} ({len(rows)} duplicated rows in all)"
        )


def _check_boxes(atom_dump, local, steps):
    """The two dumps must agree on the box at each common step (to the dumps' precision)."""
    cols = [f"origin_{a}" for a in AXES] + [f"cell_{a}{b}" for a in AXES for b in AXES]
    if not all(c in local.snapshots for c in cols) or not all(c in atom_dump.snapshots for c in cols):
        return
    a = atom_dump.snapshots.set_index("step").loc[steps, cols].to_numpy()
    c = local.snapshots.set_index("step").loc[steps, cols].to_numpy()
    scale = np.abs(a[:, 3:]).max(axis=1, keepdims=True)
    bad = np.abs(a - c) > 1e-5 * scale  # LIGGGHTS writes 6 significant digits
    if bad.any():
        k, j = np.argwhere(bad)[0]
        s = int(steps[k])
        la = atom_dump.snapshots.set_index("step").loc[s]
        lc = local.snapshots.set_index("step").loc[s]
        raise DumpError(
            f"the boxes disagree at step {s}: {cols[j]} = {a[k, j]!r} in {la['file']}:{la['line']} but "
            f"{c[k, j]!r} in {lc['file']}:{lc['line']}: are these dumps of the same run?"
        )


def _times(snaps, dt, time_origin, time, dump):
    steps = snaps["step"].to_numpy()
    if time is not None:
        values = np.array([time(int(s)) for s in steps] if callable(time) else time, dtype=np.float64)
        if values.shape != steps.shape:
            raise ValueError(f"time= gives {values.size} times for {steps.size} snapshots (steps {steps[:5].tolist()}...)")
        return values, "given by the user (time=)"
    if dt is not None:
        return time_origin + steps * float(dt), f"time_origin + step * dt (dt = {dt!r} s, time_origin = {time_origin!r} s)"
    written = snaps["time"].to_numpy()
    if np.isfinite(written).all():
        return written, "ITEM: TIME of the atoms dump"
    raise DumpError(
        f"{dump.files[0]}: the dump has no ITEM: TIME (dump_modify time yes); give the timestep dt= "
        "(and time_origin= for the time at step 0) or time="
    )


def _box_frame(snaps, times, *, cell_rate, erate, erate_start, dt, time_origin, to_time, log=None):
    """The box rows for ``from_frames``, with ``cell_rate_*`` where the rate is known.

    Preference: the log's fix deform history (``log=``), then ``cell_rate=``/``erate=``,
    then nothing (``from_frames`` takes box differences and warns where they mislead).
    """
    cols = [f"cell_{a}{b}" for a in AXES for b in AXES]
    if not all(c in snaps for c in cols):
        return None, None
    box = snaps[[f"origin_{a}" for a in AXES] + cols + [f"periodic_{a}" for a in AXES]].copy()
    box.insert(0, "time", times)
    cell = cells(snaps)
    if cell_rate is not None and erate is not None:
        raise ValueError("give cell_rate= or erate=, not both")
    from_log = _log_rate(log, snaps, cell, dt, user=cell_rate is not None or erate is not None)
    if from_log is not None:
        rate, source = from_log
    elif cell_rate is not None:
        rate = np.broadcast_to(np.asarray(cell_rate, dtype=np.float64), cell.shape)
        source = "given by the user (cell_rate=)"
    elif erate is not None:
        rate, source = _erate_rate(erate, erate_start, snaps, cell, times, dt, time_origin, to_time)
    else:
        return box, None  # from_frames derives it from the box history and says so
    for r, a in enumerate(AXES):
        for c, b in enumerate(AXES):
            box[f"cell_rate_{a}{b}"] = rate[:, r, c]
    return box, source


def _log_timestep(log):
    """The timestep [s] of the log's runs with a dump, if it has one and only one (else None)."""
    if log is None:
        return None
    from .lammps_log import LogError, read_log_cached

    try:
        used = {r.dt for r in read_log_cached(log).runs if r.dumps}
    except LogError:
        return None
    return used.pop() if len(used) == 1 else None


def _log_rate(log, snaps, cell, dt, *, user: bool):
    """``(dH/dt (n, 3, 3), source)`` from the log's fix deform history, or None (no log, or
    one that does not give it: warned, and the next source is used)."""
    if log is None:
        return None
    from .lammps_log import LogError, read_log_cached

    try:
        history = read_log_cached(log)
        if dt is not None:
            history.check_timestep(float(dt))
        rate, source = history.cell_rate(snaps["step"].to_numpy(), cell, source="dumps' full-precision boxes")
    except LogError as err:
        fallback = "cell_rate=/erate=" if user else "box differences"
        warnings.warn(f"the log does not give the box rate ({err}); using {fallback}", DumpWarning, stacklevel=5)
        return None
    if user:
        warnings.warn(f"cell_rate=/erate= not used: the box rate comes from the log {os.fspath(log)}", DumpWarning,
                      stacklevel=5)
    return rate, source


_ERATE = {"x": (0, 0, 0), "y": (1, 1, 1), "z": (2, 2, 2), "xy": (0, 1, 1), "xz": (0, 2, 2), "yz": (1, 2, 2)}


def _erate_rate(erate, erate_start, snaps, cell, times, dt, time_origin, to_time):
    """dH/dt of ``fix deform ... erate``: entry (r, c) = erate * L0 of the reference length."""
    if not isinstance(erate, Mapping):
        erate = dict(zip(("x", "y", "z"), erate))
    unknown = [k for k in erate if k not in _ERATE]
    if unknown:
        raise ValueError(f"erate keys {unknown} are not fix deform dimensions {list(_ERATE)}")
    steps = snaps["step"].to_numpy()
    start = int(steps[0]) if erate_start is None else int(erate_start)
    if start in to_time:
        t0 = to_time[start]
    elif dt is not None:
        t0 = time_origin + start * dt
    else:
        raise DumpError(f"erate_start={start} is not a dumped step; give dt= to place it in time")
    # L0 from the first snapshot: L(t) = L0 (1 + e (t - t0)) for the stretched lengths
    lengths = np.diagonal(cell[0]).copy()
    for axis, k in (("x", 0), ("y", 1), ("z", 2)):
        if axis in erate:
            lengths[k] /= 1.0 + erate[axis] * (times[0] - t0)
    rate = np.zeros_like(cell)
    for key, value in erate.items():
        r, c, ref = _ERATE[key]
        rate[:, r, c] = value * lengths[ref]
    rates = ", ".join(f"{k} {v:g}" for k, v in erate.items())
    return rate, (f"fix deform erate ({rates} s-1, engineering: dL/dt = erate L0 with L0 the box at step "
                  f"{start}); given by the user (erate=)")


# ----------------------------------------------------------------------------- streaming


def iter_lammps(
    atoms: Source,
    contacts: Source,
    *,
    block: int = 64,
    start_step: int | None = None,
    stop_step: int | None = None,
    on_file: Callable[[str, int], None] | None = None,
    columns: Sequence[str] | Mapping[str, str] | None = None,
    pair_extra: Mapping[str, str] | None = None,
    dt: float | None = None,
    time_origin: float = 0.0,
    time: Callable | None = None,
    cell_rate=None,
    erate: Mapping[str, float] | Sequence[float] | None = None,
    erate_start: int | None = None,
    planar: bool = False,
    arms: str = "spheres",
    strict: bool = False,
    skip_bad: bool = False,
    version: str | None = None,
    log: str | os.PathLike | None = None,
    input_script: str | os.PathLike | None = None,
) -> Iterator[xr.Dataset]:
    """Read a LAMMPS run block by block: :func:`read_lammps` in bounded memory.

    Parameters
    ----------
    atoms, contacts : str, path or list
        As for :func:`read_lammps`. Each file must hold consecutive snapshots (one or
        many): files are ordered by their first ``TIMESTEP`` and read a few at a time.
    block : int
        Snapshots per yielded dataset (a file holding more is split after parsing).
    start_step, stop_step : int, optional
        Yield only the steps in ``[start_step, stop_step)`` (a range of the series: resuming
        a conversion, or one worker's share). Files that hold only steps outside it are not
        parsed, except the neighbour snapshot on either side where the cell rate comes from
        box differences: a range's rates are those of the whole series, wherever it is cut.
    on_file : callable, optional
        ``on_file(path, n_bytes)`` after each file is parsed (progress reporting).
    columns, pair_extra, dt, time_origin, cell_rate, erate, erate_start, planar, arms, strict, skip_bad, version, log, input_script
        As for :func:`read_lammps` (``columns`` from the first contacts file's header), except that ``cell_rate`` must be one constant
        (3, 3) matrix and ``erate=`` needs ``dt=``.
    time : callable, optional
        ``f(step) -> time`` [s] (a sequence cannot be split into blocks).

    Yields
    ------
    xarray.Dataset
        Consecutive time blocks of what :func:`read_lammps` returns, each holding the
        contacts active in it (``p``, ``q`` identify them across blocks), with the
        attributes of the whole series.

    Notes
    -----
    Memory is bounded by a block (and the largest file). Where the cell rate comes from
    differences of the box history, each block is read with one neighbour snapshot on
    either side, so the central differences equal those of the one-shot reader.
    """
    stated = None
    if columns is None and (log is not None or input_script is not None):
        file, header = _local_header(contacts)
        columns, stated = _stated_columns(header, file, columns, log, input_script)
    options = {"columns": columns, "pair_extra": pair_extra, "planar": planar}
    for ds in _iter_dumps("LAMMPS", _lammps_frames, options, atoms, contacts, block=block, start_step=start_step,
                          stop_step=stop_step, on_file=on_file, dt=dt, time_origin=time_origin, time=time,
                          cell_rate=cell_rate, erate=erate, erate_start=erate_start, planar=planar, arms=arms,
                          strict=strict, skip_bad=skip_bad, version=version, log=log):
        yield _columns_source(ds, stated)


def _local_header(source, what: str = "contacts") -> tuple[str, list[str]]:
    """``(file, column names)`` of the first ``ITEM: ENTRIES`` line of a dump series, read
    from a file's start only (a one-file series may be large); a file that cannot be read
    (damaged: the series' reader reports it by its policy) passes to the next, and no
    header at all gives no names."""
    import bz2
    import gzip
    import lzma
    import zlib

    from .dump import COMPRESSION_MAGIC

    files = (list(source.files) if isinstance(source, Listing)  # one conversion's ranges: listed once
             else [str(f) for f in expand(source, f"{what} dump files")])
    for file in files:
        with open(file, "rb") as f:
            head = f.read(8)
        kind = next((name for magic, name in COMPRESSION_MAGIC if head.startswith(magic)), "plain")
        opener = {"gzip": gzip.open, "bz2": bz2.open, "xz": lzma.open}.get(kind, open)
        try:
            with opener(file, "rb") as f:
                for _, line in zip(range(1 << 16), f):
                    if line.startswith(b"ITEM: ENTRIES"):
                        return file, unique_names(tuple(line.decode("utf-8", "replace").split()[2:]), 0)
        except (OSError, EOFError, lzma.LZMAError, zlib.error):
            continue
    return files[0], []  # no header to read: the defaults, and the series' reader says what is wrong


def iter_liggghts(
    atoms: Source,
    contacts: Source,
    *,
    block: int = 64,
    start_step: int | None = None,
    stop_step: int | None = None,
    on_file: Callable[[str, int], None] | None = None,
    keywords: Sequence[str] | None = None,
    dt: float | None = None,
    time_origin: float = 0.0,
    time: Callable | None = None,
    cell_rate=None,
    erate: Mapping[str, float] | Sequence[float] | None = None,
    erate_start: int | None = None,
    arms: str = "spheres",
    strict: bool = False,
    skip_bad: bool = False,
    version: str | None = None,
    log: str | os.PathLike | None = None,
    input_script: str | os.PathLike | None = None,
    wall_contacts: Source | None = None,
    wall_keywords: Sequence[str] | None = None,
    walls: str = "keep",
    density: float | None = None,
) -> Iterator[xr.Dataset]:
    """Read a LIGGGHTS run block by block: :func:`read_liggghts` in bounded memory.

    Parameters
    ----------
    atoms, contacts, block, start_step, stop_step, on_file, dt, time_origin, time, cell_rate, erate, erate_start, arms, strict, skip_bad, version, log
        As for :func:`iter_lammps`.
    keywords, wall_keywords, walls, density, input_script
        As for :func:`read_liggghts` (from the first file's header of each series).
    wall_contacts : str, path or list, optional
        The ``compute wall/gran/local`` dump files, as for :func:`read_liggghts`; like the
        other two series, each file must hold consecutive snapshots. Each block reads the
        wall snapshots of its own steps.

    Yields
    ------
    xarray.Dataset
        Consecutive time blocks of what :func:`read_liggghts` returns. With
        ``wall_contacts`` and ``walls="keep"`` every block has the coordinate
        ``q_is_wall`` and the ``wall_*`` variables, even one without any wall contact (all
        False, NaN), so that the blocks of a series fit one archive; wall contacts keep
        their identity ``(p, q = -1 - mesh index)`` across blocks.
    """
    check_wall_policy(walls)
    stated = wall_stated = None
    if keywords is None and (log is not None or input_script is not None):
        file, header = _local_header(contacts)
        keywords, stated = _stated_keywords(header, file, keywords, log, input_script)
    keywords = LIGGGHTS_KEYWORDS if keywords is None else keywords
    options = {"keywords": keywords, "dt": dt, "density": density}
    wall_options = None
    if wall_contacts is not None:
        if wall_keywords is None and (log is not None or input_script is not None):
            file, header = _local_header(wall_contacts, "wall contacts")
            wall_keywords, wall_stated = _stated_keywords(header, file, wall_keywords, log, input_script,
                                                          style="wall/gran/local")
        wall_options = {"source": wall_contacts, "keywords": keywords if wall_keywords is None else wall_keywords,
                        "walls": walls}
    for ds in _iter_dumps("LIGGGHTS", _liggghts_frames, options, atoms, contacts, block=block,
                          start_step=start_step, stop_step=stop_step, on_file=on_file, dt=dt, time_origin=time_origin,
                          time=time, cell_rate=cell_rate, erate=erate, erate_start=erate_start, planar=False,
                          arms=arms, strict=strict, skip_bad=skip_bad, version=version, log=log,
                          wall_options=wall_options):
        yield _columns_source(ds, stated, wall_stated)


def _iter_dumps(engine, frames, frame_options, atoms, contacts, *, block, start_step, stop_step=None, on_file, dt,
                time_origin, time, cell_rate, erate, erate_start, planar, arms, strict, version, log, skip_bad=False,
                wall_options=None):
    if block < 1:
        raise ValueError(f"block must be at least 1 snapshot, not {block}")
    if time is not None and not callable(time):
        raise ValueError("reading in blocks, time= must be a callable f(step) -> time, not a sequence")
    if cell_rate is not None and np.shape(cell_rate) != (3, 3):
        raise ValueError(f"reading in blocks, cell_rate= must be one constant (3, 3) matrix, not shape "
                         f"{np.shape(cell_rate)}")
    if erate is not None and dt is None:
        raise ValueError("reading in blocks, erate= needs dt= (to place erate_start in time)")
    atom_series = DumpSeries(atoms, "ATOMS", "atoms", strict, on_file, skip_bad)
    local_series = DumpSeries(contacts, "ENTRIES", "contacts", strict, on_file, skip_bad)
    wall_series = None
    if wall_options is not None:
        wall_series = DumpSeries(wall_options["source"], "ENTRIES", "wall contacts", strict, on_file, skip_bad)
    if dt is None and time is None and engine == "LAMMPS" and not atom_series.has_time:
        dt = _log_timestep(log)
    if dt is None and time is None and not atom_series.has_time:
        raise DumpError(f"{atom_series.files[0]}: the dump has no ITEM: TIME (dump_modify time yes); give the "
                        "timestep dt= (fabric convert --dt) and time_origin= (--time-origin) for the time at step 0")
    attrs = {"source_atoms": _describe(atom_series.files), "source_contacts": _describe(local_series.files)}
    if erate is not None:
        # L0 from the series' first snapshot, as the one-shot reader does; then the (constant)
        # rate is passed as cell_rate: a later block's box (LIGGGHTS: 6 digits) would shift it.
        snaps = atom_series.first_snapshot()
        times, _ = _times(snaps, dt, time_origin, time, None)
        start = int(snaps["step"].iloc[0]) if erate_start is None else int(erate_start)
        rate, attrs["cell_rate_source"] = _erate_rate(erate, start, snaps, cells(snaps), times, dt, time_origin,
                                                      dict(zip(snaps["step"].tolist(), times.tolist())))
        cell_rate, erate = rate[0], None
    halo = 1 if cell_rate is None else 0  # central differences of the box need the neighbours
    found = False
    for atom_dump, core in atom_series.windows(block, halo, start_step, stop_step):
        lo, hi = int(atom_dump.snapshots["step"].iloc[0]), int(atom_dump.snapshots["step"].iloc[-1])
        local = local_series.read(lo, hi)
        if local is None:
            msg = f"steps {core[:10].tolist()} are only in the atoms ({_describe(atom_series.files)}); dropped them"
            if strict:
                raise DumpError(msg)
            warnings.warn(msg, DumpWarning, stacklevel=3)
            continue
        found = True
        table, particles, described = frames(atom_dump, local, **frame_options)
        atom_dump, local, block_rate, block_erate = _engine_box(table, atom_dump, local, cell_rate, erate)
        walled = {}
        if wall_series is not None:
            wall_local = wall_series.read(lo, hi)
            walled = {"wall_files": wall_series.files, "walls": wall_options["walls"],
                      "wall_torque": _wall_torque(wall_options["keywords"]), "wall_table": None
                      if wall_local is None else _liggghts_wall_frames(wall_local, wall_options["keywords"])}
        ds = _assemble(atom_dump, local, table, particles, engine=engine, version=version, log=log, dt=dt,
                       time_origin=time_origin, time=time, cell_rate=block_rate, erate=block_erate,
                       erate_start=erate_start, planar=planar, arms=arms, strict=strict, described=described,
                       **walled)
        ds = ds.isel(time=np.flatnonzero(np.isin(ds["step"].values, core)))
        if ds.sizes["time"] == 0:
            continue
        if "contact" in ds.dims:  # pairs seen only in the neighbour snapshots belong to other blocks
            ds = ds.isel(contact=np.flatnonzero(ds["active"].values.any(axis=0)))
        ds.attrs.update(attrs)
        yield _engine_attrs(ds, table)
    if not found and start_step is None and stop_step is None:  # a range may hold nothing
        raise DumpError(f"no step is in both the atoms ({_describe(atom_series.files)}) and the contacts "
                        f"({_describe(local_series.files)})")


def _first_header(path: str, limit: int = 1 << 20) -> tuple[int, bool] | None:
    """``(first TIMESTEP, has ITEM: TIME)`` of a dump, from its first bytes only; None
    where the file ends before its first step (empty, or cut inside its first header).

    Remembered per (path, size, modification time): the workers of a parallel conversion
    each open the series once per range (:mod:`fabric.io.onepass`), not once per file.
    """
    st = os.stat(path)
    return _first_header_of(str(path), st.st_size, st.st_mtime_ns, limit)


@functools.lru_cache(maxsize=1 << 16)
def _first_header_of(path: str, size: int, mtime_ns: int, limit: int) -> tuple[int, bool] | None:
    from .dump import COMPRESSION_MAGIC, CorruptStream, check_text, is_blank

    with open(path, "rb") as f:
        head = f.read(4)
        kind = next((name for magic, name in COMPRESSION_MAGIC if head.startswith(magic[:4])), "plain")
        f.seek(0)
        ended = True  # the text read is all there is
        if kind == "plain":
            text = f.read(min(limit, 1 << 16))  # the header is the first lines: no need to read a whole file
            ended = len(text) < min(limit, 1 << 16)
            at = text.find(b"ITEM: TIMESTEP")
            if not ended and (at < 0 or text.count(b"\n", at) < 2):
                text += f.read(limit - len(text))
                ended = len(text) < limit
        else:
            import bz2
            import lzma
            import zlib

            d = {"gzip": lambda: zlib.decompressobj(wbits=31), "bz2": bz2.BZ2Decompressor,
                 "xz": lzma.LZMADecompressor}[kind]()
            text = b""
            while len(text) < 4096:
                raw = f.read(1 << 16)
                if not raw:
                    break
                try:
                    text += d.decompress(raw)
                except (OSError, EOFError, lzma.LZMAError, zlib.error) as err:
                    if not text:
                        raise CorruptStream(f"{path}: corrupt {kind} {'member' if kind == 'gzip' else 'stream'} "
                                            f"at byte 0 ({err})", b"", kind) from None
                    break
            else:
                ended = False
    if is_blank(text) and ended:
        return None
    check_text(text, path)
    at = text.find(b"ITEM: TIMESTEP")
    line = text[at:].split(b"\n", 2)[1:2] if at >= 0 else []
    try:
        step = int(line[0])
    except (IndexError, ValueError):
        if ended and (at < 0 or len(text[at:].split(b"\n", 2)) < 3):  # the text ends before the step's line does
            return None
        raise DumpError(f"{path}: no 'ITEM: TIMESTEP' with a step in its first {len(text)} bytes") from None
    return step, b"ITEM: TIME\n" in text[:at]


@dataclasses.dataclass(frozen=True)
class Listing:
    """A dump series' files, listed once: each file and its ``(first TIMESTEP, has ITEM: TIME)``.

    A source like a pattern or a list (the readers take it where they take those), that
    skips the listing: the ranges of one conversion (:mod:`fabric.io.onepass`) each read a
    few files of the series, and listing all of them (a glob and a ``stat`` a file) for
    every range made a conversion quadratic in the series' length. Picklable (sent to
    the workers). Made by :func:`listing`.
    """

    files: tuple[str, ...]
    heads: tuple[tuple[int, bool], ...]


def listing(source, kind: str, what: str, strict: bool = False, skip_bad: bool = False) -> Listing:
    """The :class:`Listing` of a dump series (damaged files left out, or an error raised, as
    the readers do with ``strict`` and ``skip_bad``)."""
    if isinstance(source, Listing):
        return source
    series = DumpSeries(source, kind, what, strict, None, skip_bad)
    return Listing(tuple(series.files), tuple(series.heads))


class DumpSeries:
    """The files of one dump series in step order, parsed unit by unit and cached briefly.

    A unit is the files sharing a first step (read together: ``read_dump`` resolves
    their repeated steps); unit ``u`` must hold steps in ``[firsts[u], firsts[u + 1])``.
    """

    def __init__(self, source, kind: str, what: str, strict: bool, on_file, skip_bad: bool = False):
        self.what, self.kind, self.strict, self.on_file, self.skip_bad = what, kind, strict, on_file, skip_bad
        if isinstance(source, Listing):  # listed once for the whole conversion (fabric.io.onepass)
            self.files, heads = list(source.files), list(source.heads)
        else:
            self.files = [str(p) for p in expand(source, f"{what} dump files")]
            heads = self._first_headers()
        self.heads = heads
        self.has_time = heads[0][1]
        units: dict[int, list[str]] = {}
        for f, (step, _) in sorted(zip(self.files, heads), key=lambda fh: fh[1][0]):  # stable: name order
            units.setdefault(step, []).append(f)
        self.firsts = np.array(sorted(units), dtype=np.int64)
        self.units = [units[s] for s in self.firsts.tolist()]
        self.cache: list[tuple[int, int, Dump]] = []  # (first unit, unit after, dump)

    def _first_headers(self) -> list[tuple[int, bool]]:
        """:func:`_first_header` of every file; files without a first step (empty, cut
        inside their first header) or corrupt from their first byte are left out per the
        damage policy (:mod:`fabric.io.damage`)."""
        from .dump import CorruptStream

        heads, damages, kept = [], [], []
        last = max(self.files, key=natural_key)
        for f in self.files:
            try:
                head = _first_header(f)
            except CorruptStream as err:
                damages.append(Damage(f"{err}; the file is not read", cut=False, last=False))
                continue
            if head is None:
                damages.append(Damage(f"{f}: the file ends before its first step (a snapshot not written yet?)",
                                      cut=True, last=f == last, lost="the file"))
                continue
            heads.append(head)
            kept.append(f)
        settle(damages, strict=self.strict, skip_bad=self.skip_bad, error=DumpError, warning=DumpWarning,
               stacklevel=4)
        if not kept:
            raise DumpError(f"no {self.what} dump with a complete snapshot in {_describe(self.files)}")
        self.files = kept
        return heads

    def first_snapshot(self):
        """The snapshot table row of the series' first step."""
        for u in range(len(self.units)):  # (a unit may have had all its snapshots dropped)
            dump = self._group(u, u + 1)[2]
            if dump is not None:
                return dump.snapshots.iloc[:1].reset_index(drop=True)
        raise DumpError(f"no complete snapshot in the {self.what} dumps {_describe(self.files)}")

    def _end(self, u):
        return int(self.firsts[u + 1]) if u + 1 < len(self.units) else None

    def _group(self, u0: int, u1: int) -> tuple[int, int, Dump]:
        """Units ``[u0, u1)`` parsed by one :func:`read_dump` call (one call a file costs
        milliseconds of tables and frames: most of the time of a one-snapshot-a-file
        series), their steps checked against their units' ranges, and cached."""
        files = [f for u in range(u0, u1) for f in self.units[u]]
        dump, _ = read_files(files, strict=self.strict, skip_bad=self.skip_bad, kind=self.kind, threads=None,
                             series_end=u1 == len(self.units))
        if dump is None:  # every snapshot of these files was damaged (and dropped or skipped)
            if self.on_file is not None:
                for f in files:
                    self.on_file(f, os.path.getsize(f))
            group = (u0, u1, None)
            self.cache.append(group)
            return group
        unit_of = {f: u for u in range(u0, u1) for f in self.units[u]}
        units = np.array([unit_of[f] for f in dump.snapshots["file"]], dtype=np.int64)
        steps = dump.snapshots["step"].to_numpy()
        ends = np.array([self._end(u) if self._end(u) is not None else np.iinfo(np.int64).max for u in units],
                        dtype=np.int64)
        bad = (steps < self.firsts[units]) | (steps >= ends)
        if bad.any():
            where = dump.snapshots[bad].iloc[0]
            u = int(units[np.flatnonzero(bad)[0]])
            raise DumpError(
                f"{where['file']}:{where['line']}: step {int(where['step'])} is outside the steps "
                f"[{int(self.firsts[u])}, {self._end(u)}) between this file's first step and the next file's: "
                "reading in blocks needs every file to hold consecutive steps; read such a series whole "
                "(read_lammps / read_liggghts, then to_archive)"
            )
        if self.on_file is not None:
            for f in files:
                self.on_file(f, os.path.getsize(f))
        group = (u0, u1, dump)
        self.cache.append(group)
        return group

    def _evict(self, before: int) -> None:
        """Forget groups holding only steps earlier than ``before``."""
        self.cache = [g for g in self.cache if self._end(g[1] - 1) is None or self._end(g[1] - 1) > before]

    def read(self, lo: int, hi: int) -> Dump | None:
        """The snapshots with steps in ``[lo, hi]``, or None if there is none."""
        u0 = max(int(np.searchsorted(self.firsts, lo, side="right")) - 1, 0)
        u1 = int(np.searchsorted(self.firsts, hi, side="right"))
        self._evict(lo)
        groups, u = [], u0
        while u < u1:  # cached groups where there are, one new group for each gap
            have = next((g for g in self.cache if g[0] <= u < g[1]), None)
            if have is None:
                stop = min([g[0] for g in self.cache if g[0] > u] + [u1])
                have = self._group(u, stop)
            groups.append(have)
            u = have[1]
        dumps = [g[2] for g in groups if g[2] is not None]
        return _subset(_concat(dumps), lo, hi) if dumps else None

    def windows(self, block: int, halo: int, start_step: int | None, stop_step: int | None = None):
        """``(dump, core steps)``: blocks of ``block`` steps in ``[start_step, stop_step)``, with
        ``halo`` neighbours each side (read across the range's ends too)."""
        u = 0 if start_step is None else max(int(np.searchsorted(self.firsts, start_step, side="right")) - 1, 0)
        last = len(self.units) if stop_step is None else int(np.searchsorted(self.firsts, stop_step, side="left"))
        per_unit = 1.0  # snapshots per unit, learnt as files are read
        while u < last:
            n = max(1, int(block // per_unit))
            stop = min(u + n, last)
            lo, hi = int(self.firsts[u]), self._end(stop - 1)
            if start_step is not None:
                lo = max(lo, int(start_step))
            if stop_step is not None:
                hi = int(stop_step) if hi is None else min(hi, int(stop_step))
            window = self.read(int(self.firsts[max(u - halo, 0)]),
                               np.iinfo(np.int64).max if stop + halo >= len(self.units)
                               else self._end(stop + halo - 1) - 1)
            u = stop
            if window is None:
                continue
            steps = window.snapshots["step"].to_numpy()
            in_core = (steps >= lo) & (steps < hi if hi is not None else True)
            core = np.flatnonzero(in_core)
            per_unit = max(1.0, len(core) / n) if len(core) else per_unit
            for k in range(0, len(core), block):
                part = core[k:k + block]
                first, last_row = max(part[0] - halo, 0), min(part[-1] + halo, len(steps) - 1)
                yield _subset(window, int(steps[first]), int(steps[last_row])), steps[part]


def _concat(dumps: list[Dump]) -> Dump:
    """One :class:`Dump` of several, in the given (step) order."""
    if len(dumps) == 1:
        return dumps[0]
    import dataclasses

    files, headers = [], []
    for d in dumps:
        headers += [dataclasses.replace(h, file=h.file + len(files)) for h in d.headers]
        files += d.files
    return Dump(
        rows=pd.concat([d.rows for d in dumps], ignore_index=True),
        snapshots=pd.concat([d.snapshots for d in dumps], ignore_index=True),
        files=files, kind=dumps[0].kind, units=next((d.units for d in dumps if d.units), None),
        headers=headers, offsets=np.concatenate([[0], np.cumsum([h.count for h in headers])]),
    )


def _subset(dump: Dump, lo: int, hi: int) -> Dump | None:
    """The snapshots of ``dump`` with steps in ``[lo, hi]`` (None if there is none)."""
    steps = dump.snapshots["step"].to_numpy()
    k0, k1 = int(np.searchsorted(steps, lo, side="left")), int(np.searchsorted(steps, hi, side="right"))
    if k0 == 0 and k1 == len(steps):
        return dump
    if k1 <= k0:
        return None
    r0, r1 = int(dump.offsets[k0]), int(dump.offsets[k1])
    return Dump(
        rows=dump.rows.iloc[r0:r1].reset_index(drop=True),
        snapshots=dump.snapshots.iloc[k0:k1].reset_index(drop=True),
        files=dump.files, kind=dump.kind, units=dump.units,
        headers=dump.headers[k0:k1], offsets=dump.offsets[k0:k1 + 1] - r0,
    )
