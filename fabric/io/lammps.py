"""LAMMPS output: ``read_lammps`` and ``iter_lammps``.

Both read a ``dump custom`` of the particles and a ``dump local`` of the contacts
(parsed by :mod:`fabric.io.dump`) and build the dataset with
:func:`fabric.io.frames.from_frames` (:mod:`fabric.io.dump_assembly`). LIGGGHTS, whose
dumps have the same format, is read by :mod:`fabric.io.liggghts`; its names are
importable from here too (``fabric.io.lammps.read_liggghts``, ...), where they were.

Particle columns are taken by their header names: ``id``; positions ``x y z`` (or
``xu yu zu``, or scaled ``xs ys zs`` / ``xsu ysu zsu``); ``vx vy vz``;
``omegax omegay omegaz``; ``radius`` (or ``diameter``).

Contact columns. A ``dump local`` header names only the compute's columns
(``c_pl[1] c_pl[2] ...``); their meaning is what the input script asked for: the
keywords of ``compute pair/local`` (``dist eng force fx fy fz p1 ... pN``) and of
``compute property/local`` (``patom1 patom2``), one per dumped column in the dump's
order (``keywords=`` a list), or a mapping from header names to keywords. The meaning of
``p1 ... pN`` depends on the pair style (``pair_extra=``); the default,
:data:`GRANULAR_EXTRA`, is ``pair_style granular`` in LAMMPS 20220106: ``p1-p3``
tangential force on i, ``p4`` its magnitude, ``p5-p7`` rolling "force", ``p8`` its
magnitude, ``p9`` twisting torque, ``p10-p12`` = x_i - x_j with the right periodic
image. ``fx fy fz`` are the normal force on i.

Signs. LAMMPS reports forces on the first particle (i = id1); ``from_frames`` wants the
force on id2, so they are negated. The branch vector from id1 to id2's touching image is
``-(p10, p11, p12)``.

Rolling and twisting resistance (``force_rolling``, ``torque_rolling``,
``torque_twisting`` of :mod:`fabric.schema`), where the columns are dumped
(``pair_style granular``, ``pair_granular.cpp``): ``p5-p7`` are the rolling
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
LAMMPS's ``compute pair/local`` never lists wall contacts.

Box rate. The dumps do not carry it. With ``log=``: LAMMPS's own ``h_rate`` from the
log's fix deform history (:mod:`fabric.io.lammps_log`); else ``cell_rate=`` (dH/dt) or
``erate=`` (the ``fix deform ... erate`` rates, :mod:`fabric.io.dump_time`); else
``from_frames`` derives it from the box history (warning where it was not constant);
``attrs["cell_rate_source"]`` says which.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping, Sequence

import pandas as pd
import xarray as xr

from .._deprecation import renamed_arguments
from .dump import AXES, Dump, DumpError, read_dump
from .dump_assembly import assemble, iter_dumps
from .dump_checks import check_engine_geometry
from .dump_series import DumpSeries, Listing, listing, local_header
from .dump_time import log_timestep
from .dump_tables import (USED_STEMS, check_finite, has_axes, header_names, particle_frame, stated_keywords,
                          with_columns_source)
from .frames import check_wall_policy
from .input_script import lammps_columns
from .lammps_rigid import RIGID_COLUMNS, BlockBodies, as_bodies, drop_internal, membership, placed_cells, read_bodies
from .liggghts import (LIGGGHTS_GROUPS, LIGGGHTS_KEYWORDS, LIGGGHTS_NO_KEYWORDS, LIGGGHTS_WALL_GROUPS, iter_liggghts,
                       read_liggghts)
from .rigid_members import is_members, member_weights, rebuild
from .sources import Source

__all__ = [
    "read_lammps", "iter_lammps", "LAMMPS_COLUMNS", "GRANULAR_EXTRA", "RIGID_COLUMNS",
    # defined in fabric.io.liggghts and fabric.io.dump_series, importable from here as before
    "read_liggghts", "iter_liggghts", "LIGGGHTS_GROUPS", "LIGGGHTS_WALL_GROUPS", "LIGGGHTS_KEYWORDS",
    "LIGGGHTS_NO_KEYWORDS", "DumpSeries", "Listing", "listing", "Source",
]

#: Default ``keywords=`` of :func:`read_lammps`: ``compute property/local patom1 patom2``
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


# columns= was the name of keywords= until session 6 (read_liggghts and fabric convert say keywords)
@renamed_arguments(columns="keywords")
def read_lammps(
    atoms: Source,
    contacts: Source,
    *,
    keywords: Sequence[str] | Mapping[str, str] | None = None,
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
    bodies: Source | None = None,
    body_keywords: Sequence[str] | None = None,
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
    keywords : sequence of str, or mapping, optional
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
    bodies : str, path or list, optional
        ``dump local`` file(s) of ``compute rigid/local`` (``fix rigid/small`` bodies), one
        row per body at every step of the atoms dump, which then needs the column ``mol``:
        the members of each body are read as parts of one rigid body
        (:mod:`fabric.io.lammps_rigid`). Or ``"members"``: each ``mol``'s body rebuilt from
        its member atoms (plain ``fix rigid``, which has no ``compute rigid/local``; the atoms
        dump then needs ``mol`` and, unless the members of a body share one density,
        ``mass``): :mod:`fabric.io.rigid_members`, whose body frame is the lab frame at the
        series' first snapshot.
    body_keywords : sequence of str, optional
        The ``compute rigid/local`` input of every column of ``bodies``, in the dump's order
        (default :data:`RIGID_COLUMNS`; ``"skip"`` for a column not used).

    Returns
    -------
    xarray.Dataset
        Per :func:`fabric.io.from_frames`, with ``force_normal`` and ``force_tangential``
        (on q) where the dump has them, ``force_rolling`` and ``torque_rolling`` [N, N m]
        where the column map gives ``p5-p7``, ``torque_twisting`` [N m] where it gives ``p9``
        (signs: module docstring); ``attrs``: ``engine``, ``engine_version``,
        ``source_atoms``, ``source_contacts``, ``units_style``, ``time_source``,
        ``cell_rate_source``, ``contact_columns``. With ``bodies``: the coordinates
        ``body_p``, ``body_q`` (and ``body`` on ``particle``), arms and velocities at the
        bodies' centres of mass, the bodies' ``clump_position``, ``clump_velocity``,
        ``clump_spin``, ``clump_orientation`` (dim ``clump``, coordinate ``clump_mol``) and,
        where every atom is in a body, ``orientation`` (each atom's body's).

    Raises
    ------
    DumpError
        Unreadable or inconsistent input, naming the file and the line or column.
    """
    atom_dump = read_dump(atoms, strict=strict, skip_bad=skip_bad, kind="ATOMS")
    local = read_dump(contacts, strict=strict, skip_bad=skip_bad, kind="ENTRIES")
    check_wall_policy(walls)
    keywords, stated = _stated_keywords(header_names(local), local.files[0], keywords, log, input_script)
    table, particles, described = _lammps_frames(atom_dump, local, keywords, pair_extra, planar, bodies is not None)
    ds = assemble(atom_dump, local, table, particles, engine="LAMMPS", version=version, log=log, dt=dt,
                   time_origin=time_origin, time=time, cell_rate=cell_rate, erate=erate,
                   erate_start=erate_start, planar=planar, arms=arms, strict=strict,
                   described=described)
    if bodies is not None:
        step, set_up, members = _timestep(ds, dt, log), _set_up(ds, log), table.attrs["rigid_members"]
        if is_members(bodies):
            frame = rebuild(ds, members, member_weights(atom_dump), placed_cells(ds, step, set_up))[0]
        else:
            frame = read_bodies(bodies, body_keywords)
        ds = as_bodies(ds, frame, members, step, set_up)
    return with_columns_source(ds, stated)


def _set_up(ds, log):
    """(time,) bool: the snapshots written in a run's set-up, from the log (None without one)."""
    if log is None:
        return None
    from .lammps_log import read_log_cached

    return read_log_cached(log).set_up(ds["step"].values)


def _timestep(ds, dt, log):
    """The timestep [s]: ``dt`` where given, else the log's, else from the snapshots' times and
    steps (None for one snapshot)."""
    if dt is None:
        dt = log_timestep(log)
    if dt is not None:
        return dt
    steps, times = ds["step"].values, ds["time"].values
    return float((times[-1] - times[0]) / (steps[-1] - steps[0])) if len(steps) > 1 else None


def _stated_keywords(header, file, keywords, log, input_script):
    """``(keywords, source)`` of a LAMMPS dump local (:func:`fabric.io.dump_tables.stated_keywords`;
    default :data:`LAMMPS_COLUMNS`)."""
    return stated_keywords(keywords, log, input_script, header, lambda stated: lammps_columns(stated, header, file),
                           LAMMPS_COLUMNS)


def _lammps_frames(atom_dump: Dump, local: Dump, keywords, pair_extra, planar, rigid=False):
    """The contact table, the particle frame and the column description of a LAMMPS run
    (``rigid``: contacts inside one body dropped, ``table.attrs["rigid_members"]`` the bodies' members)."""
    mapping = _lammps_mapping(local, keywords, pair_extra)
    table = pd.DataFrame({name: local.rows[col].to_numpy() for col, name in mapping.items()})
    table["step"] = local.rows["step"].to_numpy()
    _require_contact(table, local, ("id1", "id2"), "compute property/local patom1 patom2", mapping)
    members = None
    if rigid:
        members = membership(atom_dump)
        table = drop_internal(table, local, members)
    check_finite(table, local, {n: f"{c} ({n})" for c, n in mapping.items() if n.startswith(USED_STEMS)})
    if has_axes(table, "xij_"):
        check_engine_geometry(local, table, "xij_", "dist" if "dist" in table else None,
                              "fn_i_" if has_axes(table, "fn_i_") else None)
        table = table.assign(**{f"branch_{a}": -table[f"xij_{a}"] for a in AXES})  # id1 -> id2
    if has_axes(table, "fn_i_"):
        table = table.assign(**{f"force_normal_{a}": -table[f"fn_i_{a}"] for a in AXES})  # on id2
    if has_axes(table, "ft_i_"):
        table = table.assign(**{f"force_tangential_{a}": -table[f"ft_i_{a}"] for a in AXES})
    if has_axes(table, "froll_i_"):
        # p5-p7 are F_r with torque R_eff n_ij x F_r on i and the opposite on j (n_ij from j to i):
        # the same couple whichever atom LAMMPS calls i, equal to the force -F_r on either particle
        # at the contact point with lever R_eff. Stored so, and never flipped (module docstring).
        table = table.assign(**{f"force_rolling_{a}": -table[f"froll_i_{a}"] for a in AXES})
    if "twist_magnitude" in table:
        # p9 is signed (magtortwist): torque p9 n_ij on i, the opposite on j, i.e. p9 n on q either way
        table = table.assign(torque_twisting=table["twist_magnitude"])
    described = ", ".join(f"{c}={n}" for c, n in mapping.items())
    table.attrs.update(_lammps_time_level(has_axes(table, "branch_")))
    if members is not None:
        table.attrs["rigid_members"] = members
    return table, particle_frame(atom_dump, planar), described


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


def _lammps_mapping(local: Dump, keywords, pair_extra) -> dict[str, str]:
    """Header name -> internal name for a LAMMPS dump local."""
    header = [c for c in local.rows.columns if c != "step"]
    extra = GRANULAR_EXTRA if pair_extra is None else dict(pair_extra)
    if keywords is None:
        keywords = LAMMPS_COLUMNS
    if isinstance(keywords, Mapping):
        unknown = [c for c in keywords if c not in header]
        if unknown:
            raise DumpError(f"{local.files[0]}: keywords= names header columns {unknown} that the dump "
                            f"does not have; its columns are {header}")
        pairs = list(keywords.items())
    else:
        keywords = list(keywords)
        if len(keywords) != len(header):
            raise DumpError(
                f"{local.files[0]}: the dump has {len(header)} columns ({' '.join(header)}) but keywords= "
                f"gives {len(keywords)} keywords ({' '.join(map(str, keywords))}); {_header_widths(header)}. "
                "The compute pair/local and property/local commands in the run's log or input script state "
                "them: give log= or input_script= (fabric convert lammps --log, --input), or one keyword per "
                "dumped column, or a mapping {header name: keyword}"
            )
        pairs = list(zip(header, keywords))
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
    """What a LAMMPS dump local header asks for, e.g. "keywords= needs 2 values of compute prl,
    then 11 of compute pl, in its command's order"."""
    per: dict[str, int] = {}
    for c in header:
        cid = c.split("[")[0][2:] if c.startswith("c_") else c
        per[cid] = per.get(cid, 0) + 1
    parts = [f"{n} value{'s' if n > 1 else ''} of compute {cid}" if cid != "index" else "index" for cid, n in per.items()]
    return "keywords= needs " + ", then ".join(parts) + ", each in its command's order"


def _require_contact(table, local, names, what, mapping):
    missing = [n for n in names if n not in table]
    if missing:
        raise DumpError(f"{local.files[0]}: no column is mapped to {missing} ({what}); the mapping is "
                        f"{mapping}, the dump's columns {[c for c in local.rows.columns if c != 'step']}")


@renamed_arguments(columns="keywords")
def iter_lammps(
    atoms: Source,
    contacts: Source,
    *,
    block: int = 64,
    start_step: int | None = None,
    stop_step: int | None = None,
    on_file: Callable[[str, int], None] | None = None,
    keywords: Sequence[str] | Mapping[str, str] | None = None,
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
    bodies: Source | None = None,
    body_keywords: Sequence[str] | None = None,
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
    keywords, pair_extra, dt, time_origin, cell_rate, erate, erate_start, planar, arms, strict, skip_bad, version, log, input_script, columns, bodies, body_keywords
        As for :func:`read_lammps` (``keywords`` from the first contacts file's header), except that ``cell_rate`` must be one constant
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
    if keywords is None and (log is not None or input_script is not None):
        file, header = local_header(contacts)
        keywords, stated = _stated_keywords(header, file, keywords, log, input_script)
    options = {"keywords": keywords, "pair_extra": pair_extra, "planar": planar, "rigid": bodies is not None}
    first = None
    if is_members(bodies) and start_step is not None:  # the body frame is the series' first snapshot's
        def first(mol_of, weights, step):
            head = next(iter_lammps(atoms, contacts, block=1, stop_step=start_step, keywords=keywords,
                                    pair_extra=pair_extra, dt=dt, time_origin=time_origin, time=time,
                                    cell_rate=cell_rate, erate=erate, erate_start=erate_start, planar=planar,
                                    arms=arms, strict=strict, skip_bad=skip_bad, version=version, log=log), None)
            if head is None:
                return None
            head = head.isel(time=[0])
            return rebuild(head, mol_of, weights, placed_cells(head, step, _set_up(head, log)))[1]
    rigid = None if bodies is None else BlockBodies(bodies, body_keywords, RIGID_COLUMNS, strict, on_file, skip_bad,
                                                    first, is_members(bodies))
    frames = _lammps_frames if rigid is None else rigid.frames(_lammps_frames)
    for ds in iter_dumps("LAMMPS", frames, options, atoms, contacts, block=block, start_step=start_step,
                          stop_step=stop_step, on_file=on_file, dt=dt, time_origin=time_origin, time=time,
                          cell_rate=cell_rate, erate=erate, erate_start=erate_start, planar=planar, arms=arms,
                          strict=strict, skip_bad=skip_bad, version=version, log=log):
        if rigid is not None:
            ds = rigid.attach(ds, _timestep(ds, dt, log), _set_up(ds, log))
        yield with_columns_source(ds, stated)
