"""LIGGGHTS output: ``read_liggghts`` and ``iter_liggghts``.

Both read a ``dump custom`` of the particles and a ``dump local`` of ``compute
pair/gran/local`` (parsed by :mod:`fabric.io.dump`; the particle columns as for LAMMPS,
:mod:`fabric.io.lammps`) and build the dataset with :func:`fabric.io.frames.from_frames`
(:mod:`fabric.io.dump_assembly`).

Contact columns. ``compute pair/gran/local`` writes its groups in a FIXED order whatever
the order of the keywords (LIGGGHTS-PUBLIC 3.x ``src/compute_pair_gran_local.cpp``,
``post_force_pp``; widths in ``init_cpgl``); see :data:`LIGGGHTS_GROUPS`. Positions
are wrapped into the box; ``v_j`` is the velocity of j's touching image; forces and
torques act on i; ``delta`` and ``contactPoint`` use j's image. The images, the box
they were placed with and its rate come from these per-contact numbers
(:mod:`fabric.io.liggghts_exact`), not from the 6-digit ``BOX BOUNDS``: see there.

Signs. LIGGGHTS reports forces on the first particle (i = id1); ``from_frames`` wants the
force on id2, so they are negated. The branch vector from id1 to id2's touching image is
the engine's own (:func:`fabric.io.liggghts_exact.exact_images`).

Rolling resistance (``torque_rolling`` of :mod:`fabric.schema`). ``torque`` of
pair/gran/local is the contact's whole torque on i (``i_forces.delta_torque``; the
manual's "divided by the diameter" is not what 3.8 writes): the tangential force's moment
``-(R_i - delta/2) e_n x F_t,i`` (e_n from j to i) plus the rolling friction torque, which
is the opposite on j. ``torque_rolling`` is that remainder, on q. Verified: without
rolling friction (``tests/data/liggghts/walls``, pairs and mesh walls alike, with lever
``R - delta/2``) it is 2e-16 N m; with epsd2 (``tests/data/liggghts/series``) it stays
within rmu |F_n| R_eff, mostly on it. It is stored as LIGGGHTS applies it, not
projected: mostly perpendicular to n there (median |t . n| / |t| 0.2 %), but not on
every row.

Walls. ``compute wall/gran/local`` (mesh walls only in LIGGGHTS 3.8: a primitive ``fix
wall/gran ... plane`` is not reported) writes the same groups in the same fixed order
with other meanings (LIGGGHTS-PUBLIC ``compute_pair_gran_local.cpp``,
``add_wall_1``/``add_wall_2``; verified on ``tests/data/liggghts/walls``): ``pos`` =
contact point then particle position, ``vel`` = the wall's velocity at the contact
point then the particle's, ``id`` = mesh index (in ``fix wall/gran ... meshes``),
triangle id, particle id; ``force``/``torque`` act on the particle; ``delta`` =
radius - distance to the mesh; ``contactPoint`` is written as zeros. ``read_liggghts
(..., wall_contacts=...)`` keeps these contacts (``walls="keep"``) with the wall id
= mesh index, the wall's reference point = the contact point, its normal from the
contact point to the particle, its velocity the dumped one and its spin 0 (LIGGGHTS
does not dump a mesh's rotation: exact for translating meshes). :func:`iter_liggghts`
(and ``fabric convert liggghts --wall-contacts``) streams them too.

Box rate. The ghosts' velocities give it (:mod:`fabric.io.liggghts_exact`); else
``cell_rate=`` or ``erate=`` (:mod:`fabric.io.dump_time`); else ``from_frames`` derives
it from the box history.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Iterator, Sequence, Mapping

import numpy as np
import pandas as pd
import xarray as xr

from .dump import AXES, Dump, DumpError, read_dump
from .dump_assembly import assemble, engine_attrs, engine_box, iter_dumps
from .dump_series import local_header
from .dump_tables import (USED_STEMS, Lookup, check_finite, check_ids, has_axes, header_names,
                          particle_frame, radius_of, stated_keywords, with_columns_source)
from .dump_time import erate_constant
from .frames import check_wall_policy
from .input_script import liggghts_keywords
from .liggghts_exact import exact_images
from .lammps_rigid import LIGGGHTS_BODY_COLUMNS, BlockBodies, as_bodies, drop_internal, membership, read_bodies
from .sources import Source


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
    bodies: Source | None = None,
    body_keywords: Sequence[str] | None = None,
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
    bodies : str, path or list, optional
        ``dump local`` file(s) of ``compute multisphere property ...`` (``fix multisphere``
        bodies; one row per body at every step of the atoms dump, which then needs ``mol``):
        the members of each body are read as parts of one rigid body, as
        :func:`fabric.io.read_lammps` does (:mod:`fabric.io.lammps_rigid`).
    body_keywords : sequence of str, optional
        What each column of ``bodies`` is, in the dump's order (default
        :data:`fabric.io.lammps_rigid.LIGGGHTS_BODY_COLUMNS`: ``mol`` for ``id_multisphere``,
        ``x y z`` for ``xcm``, ``vx vy vz``, ``omegax omegay omegaz``, ``quatw quati quatj
        quatk`` for ``quat``; ``"skip"`` for a column not used).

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
    keywords, stated = _stated_keywords(header_names(local), local.files[0], keywords, log, input_script)
    table, particles, described = _liggghts_frames(atom_dump, local, keywords, dt=dt, density=density,
                                                   rigid=bodies is not None)
    rate_source = None
    if erate is not None:  # L0 from the dumped box, as iter_liggghts takes it (the fit may replace the box)
        cell_rate, rate_source = erate_constant(atom_dump.snapshots, erate, erate_start, dt, time_origin, time)
        erate = None
    atom_dump, local, cell_rate = engine_box(table, atom_dump, local, cell_rate)
    check_wall_policy(walls)
    wall_table = wall_files = wall_stated = None
    if wall_contacts is not None:
        wall_local = read_dump(wall_contacts, strict=strict, skip_bad=skip_bad, kind="ENTRIES")
        wall_keywords, wall_stated = _stated_keywords(header_names(wall_local), wall_local.files[0], wall_keywords, log,
                                                      input_script, style="wall/gran/local")
        wall_table = _liggghts_wall_frames(wall_local, keywords if wall_keywords is None else wall_keywords)
        wall_files = wall_local.files
    ds = assemble(atom_dump, local, table, particles, engine="LIGGGHTS", version=version, log=log, dt=dt,
                   time_origin=time_origin, time=time, cell_rate=cell_rate, erate=erate,
                   erate_start=erate_start, planar=False, arms=arms, strict=strict,
                   described=described, wall_table=wall_table, walls=walls, wall_files=wall_files,
                   wall_torque=_wall_torque(keywords if wall_keywords is None else wall_keywords))
    if rate_source is not None and not table.attrs["liggghts_exact"].rate_used:
        ds.attrs["cell_rate_source"] = rate_source
    if bodies is not None:  # no box moves with fix multisphere (fix deform refuses it): the dumped box
        ds = as_bodies(ds, read_bodies(bodies, body_keywords, LIGGGHTS_BODY_COLUMNS), table.attrs["rigid_members"],
                       None)
    return with_columns_source(engine_attrs(ds, table), stated, wall_stated)


def _stated_keywords(header, file, keywords, log, input_script, style="pair/gran/local"):
    """``(keywords, source)`` of a LIGGGHTS dump local of ``compute <style>``
    (:func:`fabric.io.dump_tables.stated_keywords`; default :data:`LIGGGHTS_KEYWORDS` for pairs)."""
    return stated_keywords(keywords, log, input_script, header,
                           lambda stated: liggghts_keywords(stated, header, file, style=style, width=_liggghts_width),
                           LIGGGHTS_KEYWORDS if style == "pair/gran/local" else None)


def _wall_torque(keywords) -> bool:
    """Whether wall/gran/local with these keywords gives ``torque_rolling`` (torque and force)."""
    return {"torque", "force"} <= set(list(keywords) or LIGGGHTS_NO_KEYWORDS)


def _liggghts_frames(atom_dump: Dump, local: Dump, keywords, dt=None, density=None, rigid=False):
    """The contact table, the particle frame and the column description of a LIGGGHTS run.

    The engine's images (:func:`fabric.io.liggghts_exact.exact_images`) give the branch
    vectors and, with ``vel``, each row's image velocity; they ride on ``table.attrs``
    for :func:`engine_box` and :func:`engine_attrs`.
    """
    names = _liggghts_names(local, keywords)
    table = pd.DataFrame({name: local.rows[col].to_numpy() for col, name in zip(local.rows.columns, names) if name})
    table["step"] = local.rows["step"].to_numpy()
    check_finite(table, local, {n: f"{c} ({n})" for c, n in zip(local.rows.columns, names) if n and n.startswith(USED_STEMS)})
    particles = particle_frame(atom_dump, planar=False)
    check_ids(table, local, ("id1", "id2"))
    members = None
    if rigid:  # fix multisphere bodies: the atoms' mol (fabric.io.lammps_rigid)
        members = membership(atom_dump)
        table = drop_internal(table, local, members, "LIGGGHTS")
    # the particles' lookup, built once: for the images, the radii and assemble's id check
    lookup = Lookup.of_particles(particles, table["id1"], table["id2"])
    exact = exact_images(table, particles, atom_dump, local, dt=dt, density=density, lookup=lookup)
    # the branch to id2's touching image: the images with the box fitted to the pair dump's
    # own numbers (not the 6-digit BOX BOUNDS, one step late)
    table = table.assign(**{f"branch_{a}": exact.branch[:, k] for k, a in enumerate(AXES)})
    if exact.image_velocity is not None and exact.stale is None:
        table = table.assign(**{f"image_velocity_{a}": exact.image_velocity[:, k] for k, a in enumerate(AXES)})
    if has_axes(table, "cp_"):
        table = table.assign(**{f"contact_point_{a}": table[f"cp_{a}"] for a in AXES})
    table = table.assign(**_liggghts_forces(table))
    if has_axes(table, "tq_i_") and has_axes(table, "force_tangential_"):
        table = table.assign(**_liggghts_rolling_torque(table, particles, lookup))
    described = f"compute pair/gran/local {' '.join(keywords)}: " + " ".join(n for n in names if n)
    table.attrs["liggghts_exact"] = exact
    table.attrs["particle_lookup"] = lookup
    if members is not None:
        table.attrs["rigid_members"] = members
    return table, particles, described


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
    check_finite(table, wall_local, {n: f"{c} ({n})" for c, n in zip(cols, renamed) if n})
    check_ids(table, wall_local, ("id1", "wall_id"))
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
    if has_axes(table, "vw_"):
        out.update({f"wall_v{a}": table[f"vw_{a}"].to_numpy() for a in AXES})
    out.update({f"wall_w{a}": 0.0 for a in AXES})
    if has_axes(table, "f_i_"):
        f = -table[[f"f_i_{a}" for a in AXES]].to_numpy()  # on the wall (id2)
        fn = np.sum(f * -n, axis=1, keepdims=True) * -n
        out.update({f"force_normal_{a}": fn[:, j] for j, a in enumerate(AXES)})
        out.update({f"force_tangential_{a}": (f - fn)[:, j] for j, a in enumerate(AXES)})
    if "delta" in table:
        out["liggghts_delta"] = table["delta"].to_numpy()
    if has_axes(table, "tq_i_") and has_axes(table, "f_i_"):  # torque_rolling needs the radius: in _wall_rows
        out.update({f"liggghts_torque_i_{a}": table[f"tq_i_{a}"].to_numpy() for a in AXES})
        out["liggghts_wall_distance"] = np.linalg.norm(xi - cp, axis=1)
    frame = pd.DataFrame(out)
    frame.attrs["dump"] = wall_local
    return frame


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


def _liggghts_forces(table):
    """Forces on id2 (LIGGGHTS writes them on id1); ``force`` alone is split along the branch,
    ``force`` with ``force_normal`` gives the tangential part as their difference."""
    out = {}
    if has_axes(table, "fn_i_"):
        out.update({f"force_normal_{a}": -table[f"fn_i_{a}"] for a in AXES})
    if has_axes(table, "ft_i_"):
        out.update({f"force_tangential_{a}": -table[f"ft_i_{a}"] for a in AXES})
    if has_axes(table, "f_i_") and "force_normal_x" in out and "force_tangential_x" not in out:
        out.update({f"force_tangential_{a}": -table[f"f_i_{a}"] - out[f"force_normal_{a}"] for a in AXES})
    if has_axes(table, "f_i_") and has_axes(table, "branch_") and not out:
        f = -table[[f"f_i_{a}" for a in AXES]].to_numpy()
        n = table[[f"branch_{a}" for a in AXES]].to_numpy()
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        fn = np.sum(f * n, axis=1, keepdims=True) * n
        out.update({f"force_normal_{a}": fn[:, k] for k, a in enumerate(AXES)})
        out.update({f"force_tangential_{a}": (f - fn)[:, k] for k, a in enumerate(AXES)})
    return out


def _liggghts_rolling_torque(table, particles, lookup=None):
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
    r1, r2 = radius_of(table, particles, "id1", lookup), radius_of(table, particles, "id2", lookup)
    lever = r1 - 0.5 * (r1 + r2 - length)  # R_i - delta/2
    ft2 = table[[f"force_tangential_{a}" for a in AXES]].to_numpy()  # on id2: F_t,i = -ft2, e_n = -b/|b|
    rolling_i = table[[f"tq_i_{a}" for a in AXES]].to_numpy() + lever[:, None] * np.cross(b / length[:, None], ft2)
    return {f"torque_rolling_{a}": -rolling_i[:, k] for k, a in enumerate(AXES)}  # on id2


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
    bodies: Source | None = None,
    body_keywords: Sequence[str] | None = None,
) -> Iterator[xr.Dataset]:
    """Read a LIGGGHTS run block by block: :func:`read_liggghts` in bounded memory.

    Parameters
    ----------
    atoms, contacts, block, start_step, stop_step, on_file, dt, time_origin, time, cell_rate, erate, erate_start, arms, strict, skip_bad, version, log
        As for :func:`iter_lammps`.
    keywords, wall_keywords, walls, density, input_script, bodies, body_keywords
        As for :func:`read_liggghts` (from the first file's header of each series; each block
        reads the bodies of its own steps).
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
        file, header = local_header(contacts)
        keywords, stated = _stated_keywords(header, file, keywords, log, input_script)
    keywords = LIGGGHTS_KEYWORDS if keywords is None else keywords
    options = {"keywords": keywords, "dt": dt, "density": density, "rigid": bodies is not None}
    rigid = None if bodies is None else BlockBodies(bodies, body_keywords, LIGGGHTS_BODY_COLUMNS, strict, on_file,
                                                    skip_bad)
    frames = _liggghts_frames if rigid is None else rigid.frames(_liggghts_frames)
    wall_options = None
    if wall_contacts is not None:
        if wall_keywords is None and (log is not None or input_script is not None):
            file, header = local_header(wall_contacts, "wall contacts")
            wall_keywords, wall_stated = _stated_keywords(header, file, wall_keywords, log, input_script,
                                                          style="wall/gran/local")
        wall_keywords = keywords if wall_keywords is None else wall_keywords
        wall_options = {"source": wall_contacts, "walls": walls, "torque": _wall_torque(wall_keywords),
                        "frames": functools.partial(_liggghts_wall_frames, keywords=wall_keywords)}
    for ds in iter_dumps("LIGGGHTS", frames, options, atoms, contacts, block=block,
                          start_step=start_step, stop_step=stop_step, on_file=on_file, dt=dt, time_origin=time_origin,
                          time=time, cell_rate=cell_rate, erate=erate, erate_start=erate_start, planar=False,
                          arms=arms, strict=strict, skip_bad=skip_bad, version=version, log=log,
                          wall_options=wall_options):
        if rigid is not None:
            ds = rigid.attach(ds, None)
        yield with_columns_source(ds, stated, wall_stated)
