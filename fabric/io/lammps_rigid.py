"""LAMMPS ``fix rigid/small`` and LIGGGHTS ``fix multisphere`` bodies as rigid bodies.

For :func:`fabric.io.read_lammps` (and ``iter_lammps``) and :func:`fabric.io.read_liggghts`.

What the run dumps (``fixtures/lammps/in.rigid``): the atoms with their ``mol`` (the body,
``fix rigid/small molecule``), and the bodies from ``compute rigid/local`` (a ``dump
local``): by default the columns :data:`RIGID_COLUMNS`, i.e. ``id`` (the atom that stores
the body), ``mol``, ``x y z`` (the centre of mass, wrapped into the box; ``xu yu zu`` are
accepted, they are off by tilts in a triclinic box), ``vx vy vz`` (its velocity),
``omegax omegay omegaz`` and ``quatw quati quatj quatk``. The quaternion is scalar first
and rotates the body's principal-axes frame into the lab frame
(``x_member = x_cm + R(q) d_member``, ``MathExtra::quat_to_mat``): the package's
convention (:data:`fabric.schema.ORIENTATION_CONVENTION`), checked on the fixture.

Engine facts the reading relies on (LAMMPS 20220106, checked on the fixture): the members
move with their body (``v = v_cm + w x R d``, ``omega`` the body's), with no periodic image
velocity of their own whichever image they are placed in; members are placed in
``initial_integrate`` with the box of the step before (``fix deform`` changes it at the
end of the step), so a member in another image than its wrapped centre is off by
``dH/dt dt k`` from the dumped box's image: the member-to-centre offset is taken with that
box (``cell - dt cell_rate``), except at a snapshot written in a run's set-up (known from
the log), where the members are placed with the dumped box (seen on the fixture's one
member in another image at its set-up snapshot). Members of one body do not interact where the input says
``neigh_modify exclude molecule/intra``; a contact inside one body is dropped with a
FabricWarning.

LIGGGHTS-PUBLIC 3.8 (``fix particletemplate/multisphere`` + ``fix multisphere``): the atoms
dump's ``mol`` is each atom's body (``id_multisphere``); ``compute multisphere property P``
gives one property per compute (``id_multisphere``, ``xcm``, ``vcm``, ``omega``, ``quat``),
dumped side by side in one ``dump local`` (:data:`LIGGGHTS_BODY_COLUMNS`). The quaternion
has the same convention (checked on ``tests/data/liggghts/multisphere``); members move with
their body as in LAMMPS. ``fix deform`` refuses ``fix multisphere`` there, so no box moves.

The bodies are then measured as :mod:`fabric.io.rigid_bodies` does for YADE clumps: a
body's id is an atom id of one of its members (LAMMPS: the atom that stores it, ``compute
rigid/local id``; LIGGGHTS: its smallest member id), so that a free sphere's own id never
clashes with one; its ``mol`` is the coordinate ``clump_mol``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
import xarray as xr

from ..schema import ORIENTATION_CONVENTION, PARTICLES_OPTIONAL, QUATERNION
from . import rigid_bodies, rigid_members
from .dump import AXES, Dump, DumpError, read_dump
from .dump_series import DumpSeries
from .sources import Source, describe

#: Default ``body_keywords=`` of :func:`fabric.io.read_lammps`: ``compute rigid/local``'s
#: inputs in the dumped order (the fixture's dump).
RIGID_COLUMNS = ("id", "mol", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz",
                 "quatw", "quati", "quatj", "quatk")

#: Default ``body_keywords=`` of :func:`fabric.io.read_liggghts`: ``compute multisphere property``
#: ``id_multisphere`` (the body, = the atoms' ``mol``), ``xcm`` (3), ``vcm`` (3), ``omega`` (3),
#: ``quat`` (4), dumped in this order (the fixture's dump).
LIGGGHTS_BODY_COLUMNS = ("mol", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz",
                         "quatw", "quati", "quatj", "quatk")

_QUATERNION = ("quatw", "quati", "quatj", "quatk")


def membership(atom_dump: Dump) -> dict:
    """``{atom id: mol}`` of the atoms in a body (``mol`` > 0), the same at every step.

    Raises
    ------
    DumpError
        Without a ``mol`` column, or where an atom's ``mol`` changes (naming the file).
    """
    rows = atom_dump.rows
    if "mol" not in rows:
        raise DumpError(f"{atom_dump.files[0]}: bodies= needs each atom's body: dump the atoms with the column mol "
                        f"(dump custom ... id mol x y z ...); found {[c for c in rows.columns if c != 'step']}")
    pairs = rows[["id", "mol"]].drop_duplicates()
    changed = pairs["id"].duplicated(keep=False)
    if changed.any():
        atom = int(pairs["id"][changed].iloc[0])
        raise DumpError(f"{atom_dump.files[0]}: atom {atom} changes its mol between snapshots "
                        f"({sorted(pairs['mol'][pairs['id'] == atom].tolist())}); expected rigid bodies that keep "
                        "their members")
    member = pairs["mol"].to_numpy() > 0
    return dict(zip(pairs["id"].to_numpy()[member].tolist(), pairs["mol"].to_numpy()[member].astype(int).tolist()))


#: ``drop_internal``'s ``engine=``: why the engine makes no contact inside one body, and what makes the bodies
INTERNAL_NOTES = {
    "LAMMPS": ("neigh_modify exclude molecule/intra keeps LAMMPS from computing them", "body (fix rigid/small molecule)"),
    "LIGGGHTS": ("LIGGGHTS writes none for its bodies: checked on tests/data/liggghts/multisphere",
                 "body (fix multisphere)"),
}


def drop_internal(table: pd.DataFrame, local: Dump, mol_of: dict, engine: str = "LAMMPS") -> pd.DataFrame:
    """The contact rows without those between two members of one body (warned, in the words of
    ``engine``'s bodies: :data:`INTERNAL_NOTES`)."""
    inside = rigid_bodies.internal(table["id1"].to_numpy(), table["id2"].to_numpy(), mol_of)
    if inside.any():
        note, body = INTERNAL_NOTES[engine]
        rigid_bodies.warn_internal(describe(local.files), int(inside.sum()), note, "contact", body)
        table = table[~inside].reset_index(drop=True)
    return table


def read_bodies(bodies: Source | Dump, keywords: Sequence[str] | None = None,
                default: Sequence[str] = RIGID_COLUMNS) -> pd.DataFrame:
    """The bodies' ``dump local`` as a frame with the columns ``step`` and ``keywords`` (``id``, the
    atom storing the body, optional: LIGGGHTS has none)."""
    dump = bodies if isinstance(bodies, Dump) else read_dump(bodies, kind="ENTRIES")
    header = [c for c in dump.rows.columns if c != "step"]
    keywords = list(default if keywords is None else keywords)
    if len(keywords) != len(header):
        raise DumpError(f"{dump.files[0]}: the bodies dump has {len(header)} columns ({' '.join(header)}) but "
                        f"body_keywords= gives {len(keywords)} ({' '.join(keywords)}): one compute rigid/local "
                        "input per dumped column, in the dump's order")
    frame = pd.DataFrame({k: dump.rows[c].to_numpy() for c, k in zip(header, keywords) if k != "skip"})
    frame["step"] = dump.rows["step"].to_numpy()
    position = next((p for p in (("x", "y", "z"), ("xu", "yu", "zu")) if all(c in frame for c in p)), None)
    missing = [k for k in ("mol", "vx", "vy", "vz", "omegax", "omegay", "omegaz") if k not in frame]
    if position is None or missing:
        raise DumpError(f"{dump.files[0]}: the bodies dump needs each body's mol, x y z, vx vy vz, omegax omegay "
                        f"omegaz (quatw quati quatj quatk for orientations); body_keywords= lacks "
                        f"{missing + ([] if position else ['x y z'])}")
    frame = frame.rename(columns=dict(zip(position, AXES)))
    frame.attrs["files"] = dump.files
    return frame


def as_bodies(ds: xr.Dataset, bodies: pd.DataFrame, mol_of: dict, dt: float | None,
              set_up: np.ndarray | None = None) -> xr.Dataset:
    """``ds`` (atoms, contacts between atoms) with the members of rigid bodies measured at their bodies.

    Parameters
    ----------
    ds : xarray.Dataset
        What :func:`fabric.io.read_lammps` assembled of the atoms and contacts.
    bodies : pandas.DataFrame
        :func:`read_bodies`: one row per body and step, for every step of ``ds``.
    mol_of : dict
        :func:`membership`.
    dt : float or None
        The timestep [s], for the box the members were placed with (None: the dumped box).
    set_up : (time,) bool array, optional
        The snapshots written in a run's set-up (the log's
        :meth:`fabric.io.lammps_log.DeformationHistory.set_up`), whose members were placed
        with the dumped box; None: none known.

    Returns
    -------
    xarray.Dataset
        As :func:`fabric.io.rigid_bodies.attach`, the bodies on dim ``clump`` (their ids
        the atoms that store them, coordinate ``clump_mol``), and ``orientation`` of every
        atom (its body's) where every atom is in a body with a quaternion.
    """
    files = describe(bodies.attrs.get("files", []))
    source = bodies.attrs.get("source", f"compute rigid/local ({files})")
    origin = "from the member atoms" if "source" in bodies.attrs else f"fix rigid/small, compute rigid/local from {files}"
    steps = ds["step"].values
    if "id" not in bodies:  # LIGGGHTS: the body's smallest member atom
        smallest = {}
        for atom, mol in mol_of.items():
            smallest[mol] = min(atom, smallest.get(mol, atom))
        bodies = bodies.assign(id=bodies["mol"].astype(int).map(smallest).fillna(-1).astype(np.int64))
    owner_of_mol = dict(zip(bodies["mol"].astype(int), bodies["id"].astype(int)))
    ids = ds["particle"].values
    missing = sorted({m for m in mol_of.values() if m not in owner_of_mol})
    if missing:
        raise DumpError(f"{files}: no compute rigid/local row for the bodies (mol) {missing[:10]} of the atoms dump")
    body = np.array([owner_of_mol[mol_of[int(i)]] if int(i) in mol_of else int(i) for i in ids], dtype=np.int64)
    member = np.isin(ids, np.fromiter(mol_of, dtype=np.int64, count=len(mol_of)))
    owners = np.unique(body[member])
    by_step = bodies.set_index(["step", "id"]).sort_index()
    wanted = pd.MultiIndex.from_product([steps, owners], names=["step", "id"])
    absent = wanted.difference(by_step.index)
    if len(absent):
        raise DumpError(f"{files}: bodies missing at steps {sorted({int(s) for s, _ in absent})[:10]} (bodies "
                        f"{sorted({int(b) for _, b in absent})[:10]}); expected every body at every step of the atoms")
    rows = by_step.loc[wanted]
    shape = (len(steps), len(owners))

    def stack(names):
        return rows[list(names)].to_numpy().reshape(*shape, len(names))

    quaternion = all(c in rows for c in _QUATERNION)
    state = {"position": stack(AXES), "velocity": stack(("vx", "vy", "vz")),
             "spin": stack(("omegax", "omegay", "omegaz")),
             "orientation": stack(_QUATERNION) if quaternion else None}
    offset = _member_offsets(ds, body, member, owners, state["position"], dt, set_up)
    out = rigid_bodies.attach(
        ds, body, owners, state, offset,
        f"{len(owners)} LAMMPS rigid bodies ({origin}) as rigid bodies: "
        "arm_p, arm_q from the body's centre of mass (clump_position) to the contact point, velocity_p, "
        "velocity_q the centre's velocity, spins the body's; radius_p, radius_q the member atom's (its curvature "
        "at the contact); contacts labelled by the member atoms p, q and the bodies body_p, body_q (a body's id: "
        "the atom that stores it, compute rigid/local id; its mol: clump_mol)",
        {"source": source,
         "member_offsets": "each member's offset to its body's centre of mass in the periodic image LAMMPS placed "
                           "it in, with the box of the step before (cell - dt cell_rate)"
                           + (", at run set-up snapshots (from the log) the dumped box" if set_up is not None
                              else "; no log: set-up snapshots not known")
                           if dt is not None else "with the dumped box (no timestep known)"})
    mols = rows["mol"].to_numpy().reshape(shape)[0].astype(np.int64)
    out = out.assign_coords(clump_mol=("clump", mols))
    if quaternion and member.all():
        at = np.searchsorted(owners, body)
        spec = PARTICLES_OPTIONAL["orientation"]
        out["orientation"] = (spec.dims, state["orientation"][:, at],
                              {**spec.attrs(), "convention": ORIENTATION_CONVENTION,
                               "source": "each atom's body's quaternion (" + (
                                   source if "source" in bodies.attrs else
                                   "compute rigid/local quatw quati quatj quatk") + ")"})
        out = out.assign_coords(quaternion=list(QUATERNION))
    return out


def placed_cells(ds: xr.Dataset, dt: float | None, set_up: np.ndarray | None = None) -> np.ndarray:
    """(time, 3, 3) [m]: the box each snapshot's members were placed with: the box before the
    step's ``fix deform`` update (``cell - dt cell_rate``), the dumped box at run set-up snapshots
    (``set_up``) or without a timestep or box rate."""
    cell = ds["cell"].transpose("time", "i", "j").values
    if dt is None or "cell_rate" not in ds:
        return cell
    lag = np.ones(len(cell)) if set_up is None else ~np.asarray(set_up, dtype=bool)
    return cell - (lag * dt)[:, None, None] * ds["cell_rate"].transpose("time", "i", "j").values


def _member_offsets(ds, body, member, owners, centre, dt, set_up=None):
    """(time, particle, i) [m]: each member's body's centre minus the member, in the image the
    member was placed in (:func:`placed_cells`)."""
    return rigid_members.in_placed_image(ds, rigid_bodies.centre_offsets(ds, body, owners, member, centre),
                                         placed_cells(ds, dt, set_up))


class BlockBodies:
    """The bodies of each block of a streamed series (``iter_lammps``, ``iter_liggghts``).

    :meth:`frames` wraps the engine's frames function so that the members of the block
    being assembled are remembered; :meth:`attach` then reads the bodies dump at the
    block's steps (or, ``rebuilt`` for LAMMPS ``bodies="members"``, rebuilds them from the block's atoms,
    :mod:`fabric.io.rigid_members`, keeping the body frame of the first block or of
    ``first(mol_of, weights, dt)``: the series' first snapshot's, for a range starting later)
    and measures its contacts at the bodies (:func:`as_bodies`).
    """

    def __init__(self, bodies: Source, keywords, default, strict: bool, on_file, skip_bad: bool, first=None,
                 rebuilt: bool = False):
        self.rebuilt = rebuilt
        self.series = None if self.rebuilt else DumpSeries(bodies, "ENTRIES", "bodies", strict, on_file, skip_bad)
        self.keywords, self.default, self.members = keywords, default, None
        self.first, self.reference, self.weights = first, None, None

    def frames(self, frames):
        """``frames`` (the engine's ``_*_frames``), also keeping the block's ``rigid_members``."""
        def wrapped(atom_dump, local, **options):
            table, particles, described = frames(atom_dump, local, **options)
            self.members = table.attrs.get("rigid_members")
            if self.rebuilt:
                self.weights = rigid_members.member_weights(atom_dump)
            return table, particles, described
        return wrapped

    def attach(self, ds: xr.Dataset, dt: float | None, set_up=None) -> xr.Dataset:
        """The block ``ds`` measured at its bodies."""
        if self.rebuilt:
            if self.reference is None and self.first is not None:
                self.reference = self.first(self.members, self.weights, dt)
            frame, self.reference = rigid_members.rebuild(ds, self.members, self.weights,
                                                          placed_cells(ds, dt, set_up), self.reference)
            return as_bodies(ds, frame, self.members, dt, set_up)
        steps = ds["step"].values
        found = self.series.read(int(steps[0]), int(steps[-1]))
        if found is None:
            raise DumpError(f"bodies ({describe(self.series.files)}): no snapshot at steps "
                            f"{int(steps[0])}-{int(steps[-1])} of the atoms")
        return as_bodies(ds, read_bodies(found, self.keywords, self.default), self.members, dt, set_up)
