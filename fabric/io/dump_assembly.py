"""One LAMMPS/LIGGGHTS run, or one block of it, assembled into a dataset.

:func:`assemble` joins the particle and contact tables of the engine readers
(:mod:`fabric.io.lammps`, :mod:`fabric.io.liggghts`) at the steps both dumps hold, with
the times and box (:mod:`fabric.io.dump_time`), through
:func:`fabric.io.frames.from_frames`; :func:`iter_dumps` does it block by block over
dump series (:mod:`fabric.io.dump_series`) for the streaming readers.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pandas as pd
import xarray as xr

from ..kinematics.engines import effective_radius
from ..kinematics.vectors import cross, cross_z
from .dump import AXES, Dump, DumpError, DumpWarning
from .dump_series import DumpSeries
from .dump_tables import (Lookup, check_boxes, check_contact_ids, check_duplicates, check_ids, common_steps,
                          has_axes, radius_of)
from .dump_time import box_frame, engine_version, erate_constant, log_timestep, snapshot_times
from .frames import from_frames, with_wall_layout
from .sources import describe


def assemble(atom_dump, local, table, particles, *, engine, version, log, dt, time_origin, time, cell_rate,
              erate, erate_start, planar, arms, strict, described, wall_table=None, walls="keep", wall_files=None,
              wall_torque=False):
    """The dataset of one run, or of one block of it.

    ``wall_files`` (the whole wall series, also for a block without wall snapshots) and
    ``wall_torque`` (its keywords give ``torque_rolling``: :func:`_wall_torque`) decide the
    wall variables, so that every block of a series has the same ones.
    """
    check_ids(table, local, ("id1", "id2"))
    steps = common_steps(atom_dump, local, strict)
    keep_a = np.isin(particles["step"].to_numpy(), steps)
    keep_c = np.isin(table["step"].to_numpy(), steps)
    # the LIGGGHTS reader's table brings the particles' lookup, and engine_box checked the boxes
    check_contact_ids(particles[keep_a], table, keep_c, local, table.attrs.get("particle_lookup"))
    check_duplicates(table, keep_c, local)
    if table.attrs.get("liggghts_exact") is None:
        check_boxes(atom_dump, local, steps)
    snaps = atom_dump.snapshots.set_index("step").loc[steps].reset_index()
    if dt is None and time is None and engine == "LAMMPS" and not np.isfinite(snaps["time"].to_numpy()).all():
        dt = log_timestep(log)
    times, time_source = snapshot_times(snaps, dt, time_origin, time, atom_dump)
    to_time = dict(zip(steps.tolist(), times.tolist()))
    particles = particles[keep_a].assign(time=lambda f: f["step"].map(to_time))
    contacts = table[keep_c].assign(time=lambda f: f["step"].map(to_time))
    resistance = [n for n, stem in _RESISTANCE.items() if has_axes(table, stem) or stem in table]
    if wall_files is not None and walls == "keep":  # a variable only if the wall contacts have it too
        resistance = [n for n in resistance if n == "torque_rolling" and wall_torque]
    if wall_table is not None:
        contacts = pd.concat([contacts, _wall_rows(wall_table, particles, steps, to_time, strict)],
                             ignore_index=True)
    if wall_files is not None:
        described += f"; walls: compute wall/gran/local from {describe(wall_files)}"
    box, rate_source = box_frame(snaps, times, cell_rate=cell_rate, erate=erate, erate_start=erate_start,
                                  dt=dt, time_origin=time_origin, to_time=to_time,
                                  # LIGGGHTS: its 6-digit dumped boxes cannot give the start boxes
                                  log=log if engine == "LAMMPS" else None)
    units = atom_dump.units or local.units
    attrs = {
        "engine": engine,
        "engine_version": version or engine_version(log) or "unknown",
        "source_atoms": describe(atom_dump.files),
        "source_contacts": describe(local.files),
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
                     source=f"{describe(atom_dump.files)} + {describe(local.files)}", wall_policy=walls)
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
        msg = (f"wall contacts ({describe(dump.files)}): steps {np.unique(s[~keep])[:10].tolist()} are not in both "
               f"other dumps" if (~keep).any() else "")
        if strict and msg:
            raise DumpError(msg)
        if msg:
            warnings.warn(msg + "; dropped them", DumpWarning, stacklevel=5)
    rows = wall_table[keep]
    lookup = Lookup.of_particles(particles, rows["id1"])  # once: for the radii below too
    bad = np.flatnonzero(lookup.at(rows["step"].to_numpy(), rows["id1"].to_numpy()) < 0)
    if bad.size:
        r = int(np.flatnonzero(keep)[bad[0]])
        raise DumpError(f"{dump.where(r)}: wall contacts name particle ids that the atoms dump does not have at "
                        f"their step: {sorted({int(rows['id1'].iloc[k]) for k in bad})[:20]}")
    if has_axes(rows, "liggghts_torque_i_") and has_axes(rows, "force_tangential_"):
        # as for pairs (_liggghts_rolling_torque): LIGGGHTS's lever is R - delta/2 = (R + distance)/2,
        # e_n the wall normal toward the particle, F_t,i = -(tangential force on the wall)
        lever = 0.5 * (radius_of(rows, particles, "id1", lookup) + rows["liggghts_wall_distance"].to_numpy())
        n = rows[[f"wall_normal_{a}" for a in AXES]].to_numpy()
        ft_wall = rows[[f"force_tangential_{a}" for a in AXES]].to_numpy()
        rolling_i = rows[[f"liggghts_torque_i_{a}" for a in AXES]].to_numpy() - lever[:, None] * np.cross(n, ft_wall)
        rows = rows.assign(**{f"torque_rolling_{a}": -rolling_i[:, k] for k, a in enumerate(AXES)})  # on the wall
    return rows.assign(time=lambda f: f["step"].map(to_time))


def engine_box(table, atom_dump: Dump, local: Dump, cell_rate):
    """The dumps with the box the images were placed with, and the box rate their ghosts carried.

    Returns ``(atom_dump, local, cell_rate)``: unchanged without the engine's images
    (LAMMPS, or LIGGGHTS without ``contactPoint``/``delta``/``vel``); the ghosts' rate
    replaces the user's ``cell_rate=`` (an ``erate=`` is one by now: :func:`erate_constant`)
    where it is known for every snapshot,
    unless their half kick could not be removed (then it is used only without a user's
    rate, with a warning).
    """

    exact = table.attrs.get("liggghts_exact")
    if exact is None:
        return atom_dump, local, cell_rate
    common = np.intersect1d(atom_dump.snapshots["step"].to_numpy(), local.snapshots["step"].to_numpy())
    check_boxes(atom_dump, local, common)  # the boxes as written: both dumps get the fitted one below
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
    user = cell_rate is not None
    exact.rate_used = rate is not None and not (user and exact.stale)
    if exact.rate_used:
        if exact.stale:
            warnings.warn(exact.stale, DumpWarning, stacklevel=3)
        elif user:
            warnings.warn("the ghosts' velocities give the box rate of every snapshot: cell_rate=/erate= not used",
                          DumpWarning, stacklevel=3)
        cell_rate = rate
    return dumps[0], dumps[1], cell_rate


def engine_attrs(ds, table):
    """``ds`` with the sources of the engine's images (:func:`_liggghts_frames`) in ``attrs``."""
    exact = table.attrs.get("liggghts_exact")
    if exact is not None:
        rate = ("cell_rate_source", "image_velocity_source")
        ds.attrs.update({k: v for k, v in exact.attrs.items() if k not in rate or exact.rate_used})
    return ds


def iter_dumps(engine, frames, frame_options, atoms, contacts, *, block, start_step, stop_step=None, on_file, dt,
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
        dt = log_timestep(log)
    if dt is None and time is None and not atom_series.has_time:
        raise DumpError(f"{atom_series.files[0]}: the dump has no ITEM: TIME (dump_modify time yes); give the "
                        "timestep dt= (fabric convert --dt) and time_origin= (--time-origin) for the time at step 0")
    attrs = {"source_atoms": describe(atom_series.files), "source_contacts": describe(local_series.files)}
    if erate is not None:
        # L0 from the series' first snapshot, as the one-shot reader does; then the (constant)
        # rate is passed as cell_rate: a later block's box (LIGGGHTS: 6 digits) would shift it.
        cell_rate, attrs["cell_rate_source"] = erate_constant(atom_series.first_snapshot(), erate, erate_start, dt,
                                                              time_origin, time)
        erate = None
    halo = 1 if cell_rate is None else 0  # central differences of the box need the neighbours
    found = False
    for atom_dump, core in atom_series.windows(block, halo, start_step, stop_step):
        lo, hi = int(atom_dump.snapshots["step"].iloc[0]), int(atom_dump.snapshots["step"].iloc[-1])
        local = local_series.read(lo, hi)
        if local is None:
            msg = f"steps {core[:10].tolist()} are only in the atoms ({describe(atom_series.files)}); dropped them"
            if strict:
                raise DumpError(msg)
            warnings.warn(msg, DumpWarning, stacklevel=3)
            continue
        found = True
        table, particles, described = frames(atom_dump, local, **frame_options)
        atom_dump, local, block_rate = engine_box(table, atom_dump, local, cell_rate)
        walled = {}
        if wall_series is not None:
            wall_local = wall_series.read(lo, hi)
            walled = {"wall_files": wall_series.files, "walls": wall_options["walls"],
                      "wall_torque": wall_options["torque"],
                      "wall_table": None if wall_local is None else wall_options["frames"](wall_local)}
        ds = assemble(atom_dump, local, table, particles, engine=engine, version=version, log=log, dt=dt,
                       time_origin=time_origin, time=time, cell_rate=block_rate, erate=None,
                       erate_start=erate_start, planar=planar, arms=arms, strict=strict, described=described,
                       **walled)
        kept = np.flatnonzero(np.isin(ds["step"].values, core))
        if kept.size == 0:
            continue
        # one isel of both dims, by slices where the rows kept are consecutive (the core
        # snapshots always are: numpy views, no copy; the pairs seen only in the neighbour
        # snapshots belong to other blocks): each isel copied every variable of the block
        index = {"time": _as_slice(kept, ds.sizes["time"])}
        if "contact" in ds.dims:
            index["contact"] = _as_slice(np.flatnonzero(ds["active"].values[kept].any(axis=0)), ds.sizes["contact"])
        ds = ds.isel(index)
        ds.attrs.update(attrs)
        yield engine_attrs(ds, table)
    if not found and start_step is None and stop_step is None:  # a range may hold nothing
        raise DumpError(f"no step is in both the atoms ({describe(atom_series.files)}) and the contacts "
                        f"({describe(local_series.files)})")


def _as_slice(index: np.ndarray, length: int) -> slice | np.ndarray:
    """``index`` (sorted, distinct positions along a dim of ``length``) as a slice where they
    are consecutive and at least half of the dim (a view keeps the whole array alive: a block
    of one snapshot read with its two neighbours is copied), else itself."""
    if index.size and index[-1] - index[0] == index.size - 1 and 2 * index.size >= length:
        return slice(int(index[0]), int(index[-1]) + 1)
    return index
