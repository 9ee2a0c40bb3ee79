"""The particle and contact tables of a LAMMPS/LIGGGHTS run, and their checks.

:func:`particle_frame` takes the particles out of a ``dump custom`` (any position
columns, radius or diameter); the engine readers (:mod:`fabric.io.lammps`,
:mod:`fabric.io.liggghts`) take the contacts out of a ``dump local``; the checks here
name the file and line of a bad value, id, duplicated pair or box. :class:`Lookup`
finds the particle row of each ``(step, id)``.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .dump import AXES, Dump, DumpError, DumpWarning, cells, unique_names
from .dump_checks import check_inside_cell, check_planar
from .input_script import read_computes
from .sources import describe


def has_axes(table, stem):
    return all(f"{stem}{a}" in table for a in AXES)


#: Internal contact names whose values the dataset uses (checked for NaN and inf).
USED_STEMS = ("id1", "id2", "xij_", "fn_i_", "ft_i_", "f_i_", "cp_", "froll_i_", "twist_magnitude", "tq_i_")


@dataclass
class Lookup:
    """Row of the atoms table of ``(step, id)`` pairs: ``at(steps, ids)`` -> indices (-1: unknown)."""

    keys: np.ndarray
    order: np.ndarray
    width: int

    def __deepcopy__(self, memo):
        # read-only, and it rides on the contact table's DataFrame.attrs, which pandas
        # deep-copies at every operation on the table: one object, shared
        return self

    @classmethod
    def of(cls, steps: np.ndarray, ids: np.ndarray, width: int) -> "Lookup":
        keys = steps.astype(np.int64) * width + ids.astype(np.int64)
        return cls(keys, np.argsort(keys, kind="stable"), width)

    @classmethod
    def of_particles(cls, particles: pd.DataFrame, *named) -> "Lookup":
        """The lookup of a particle frame (``step``, ``id``), wide enough for the ids ``named`` too."""
        ids = particles["id"].to_numpy()
        width = int(max([ids.max(initial=0), *(np.asarray(n).max(initial=0) for n in named)])) + 1
        return cls.of(particles["step"].to_numpy(), ids, width)

    def at(self, steps: np.ndarray, ids: np.ndarray) -> np.ndarray:
        k = steps.astype(np.int64) * self.width + ids.astype(np.int64)
        at = self.order[np.clip(np.searchsorted(self.keys, k, sorter=self.order), 0, len(self.order) - 1)]
        return np.where(self.keys[at] == k, at, -1)


def radius_of(table, particles, name, lookup: Lookup | None = None):
    """Radius of particle ``table[name]`` at each row's step (NaN for an unknown id); ``lookup``:
    the particles' (:meth:`Lookup.of_particles`, wide enough for these ids), if built already."""
    if lookup is None:
        lookup = Lookup.of_particles(particles, table[name])
    at = lookup.at(table["step"].to_numpy(), table[name].to_numpy())
    return np.where(at >= 0, particles["radius"].to_numpy()[at], np.nan)


_POSITIONS = (("x", "y", "z"), ("xu", "yu", "zu"), ("xs", "ys", "zs"), ("xsu", "ysu", "zsu"))


def particle_frame(dump: Dump, planar: bool) -> pd.DataFrame:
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
    check_finite(out, dump, {k: v for k, v in used.items() if k in out})
    check_ids(out, dump, ("id",))
    return out


def check_finite(frame, dump: Dump, columns: Mapping[str, str]):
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


def check_ids(frame, dump, names):
    """The id columns ``names`` of ``frame`` as int64 (in place); DumpError naming the line of a non-integer."""
    for name in names:
        v = frame[name].to_numpy()
        if v.dtype == np.int64:  # checked already (the LIGGGHTS reader's table reaches assemble so)
            continue
        bad = v != np.round(v)
        if bad.any():
            row = int(np.argmax(bad))
            raise DumpError(f"{dump.where(row)}: particle id column holds {v[row]}, not an integer")
        frame[name] = v.astype(np.int64)


def common_steps(atom_dump, local, strict):
    a = atom_dump.snapshots["step"].to_numpy()
    c = local.snapshots["step"].to_numpy()
    common = np.intersect1d(a, c)
    only_a, only_c = np.setdiff1d(a, c), np.setdiff1d(c, a)
    if len(common) == 0:
        raise DumpError(f"no step is in both the atoms ({describe(atom_dump.files)}: steps {a[:5].tolist()}...) "
                        f"and the contacts ({describe(local.files)}: steps {c[:5].tolist()}...)")
    if len(only_a) or len(only_c):
        msg = "; ".join(
            f"steps {s[:10].tolist()} are only in the {what} ({describe(files)})"
            for s, what, files in ((only_a, "atoms", atom_dump.files), (only_c, "contacts", local.files)) if len(s)
        )
        if strict:
            raise DumpError(msg)
        warnings.warn(msg + "; dropped them", DumpWarning, stacklevel=4)
    return common


def check_contact_ids(particles, table, keep, local, lookup: Lookup | None = None):
    """DumpError naming the first row of ``table[keep]`` whose id1 or id2 the atoms lack at its
    step; ``lookup``: the particles' (wide enough for both ids; it may hold more steps than
    ``particles``, those of the rows not kept), if built already."""
    if lookup is None:
        lookup = Lookup.of_particles(particles, table["id1"], table["id2"])
    for name in ("id1", "id2"):
        bad = keep & (lookup.at(table["step"].to_numpy(), table[name].to_numpy()) < 0)
        if bad.any():
            row = int(np.argmax(bad))
            ids = sorted(set(table[name].to_numpy()[bad].tolist()))
            raise DumpError(
                f"{local.where(row)}: contacts name particle ids that the atoms dump does not have at "
                f"their step: {ids[:20]}{' ...' if len(ids) > 20 else ''} ({int(bad.sum())} rows; first at step "
                f"{int(table['step'].iloc[row])})"
            )


def check_duplicates(table, keep, local):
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


def check_boxes(atom_dump, local, steps):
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


def header_names(local: Dump) -> list[str]:
    return [c for c in local.rows.columns if c != "step"]


def stated_keywords(keywords, log, input_script, header, find, default):
    """``(keywords, source)`` of a dump local: the user's ``keywords``, else what the computes
    of ``log`` or ``input_script`` state for the dump's ``header`` (``find(stated)``, None
    where they do not say; ``source`` says where they are), else ``default``."""
    if keywords is not None:
        return keywords, None
    stated = read_computes(log, input_script)
    found = None if stated is None else find(stated)
    if found is None:
        return default, None
    return found, computes_where(stated, header)


def computes_where(stated, header) -> str:
    """Where the header's computes are defined, e.g. ``compute pl (log.lammps:172)``."""
    ids = dict.fromkeys(c.split("[")[0][2:] for c in header if c.startswith("c_"))
    return ", ".join(f"compute {i} ({d.where})" for i in ids for d in stated.definitions(i)[:1])


def with_columns_source(ds, *sources):
    """``ds`` with ``attrs["contact_columns_source"]`` where the columns came from a log or script."""
    said = "; ".join(s for s in sources if s)
    if said:
        ds.attrs["contact_columns_source"] = said
    return ds
