"""Snapshot recorder that runs *inside* YADE's own Python.

This module is deliberately self-contained: standard library and numpy only.
It imports nothing else from ``fabric`` (YADE's interpreter has no xarray,
netCDF4, ...), so a YADE script must load it by file path, not through the
``fabric`` package::

    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "yade_recorder", "/path/to/fabric/io/yade_recorder.py")
    yade_recorder = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(yade_recorder)
    rec = yade_recorder.Recorder("out/dir", prefix="snap")
    O.engines += [PyRunner(command="rec()", iterPeriod=100)]

(``exec(open(path).read())`` also works; then call ``Recorder`` directly.)
``PyRunner`` evaluates its command in ``__main__``, so ``rec`` must be a
global of the script. ``rec()`` may also be called by hand at any time.

Every call writes ONE file, ``<outdir>/<prefix>_<iter:08d>.npz``, with
``numpy.savez_compressed``; all floats are float64, ids int64, flags int8
or bool. Units are those of the YADE scene (SI in every fixture here:
m, s, kg, N, N m, rad).

Keys: scalars / cell
--------------------
``time``        O.time [s] (0-d float)
``iter``        O.iter (0-d int)
``dt``          O.dt [s]
``periodic``    O.periodic (0-d bool)
``hSize``       O.cell.hSize (3x3) [m]: columns are the cell's base vectors.
                Identity-based zeros if not periodic.
``prevHSize``   O.cell.prevHSize (3x3) [m]: hSize before the cell update that
                started this step (recorder version >= 2). YADE's step starts
                with Cell::integrateAndUpdate(dt): prevHSize = hSize, then
                hSize += dt velGrad hSize, so hSize = (I + dt velGrad) prevHSize
                and velGrad @ prevHSize = (hSize - prevHSize) / dt, the cell
                rate over the last step. Zeros if not periodic.
``velGrad``     O.cell.velGrad (3x3) [1/s]: velocity gradient L_ij = dv_i/dx_j
                imposed on the cell (simple shear in x driven by y: L[0,1]).
                Setting it from Python is deferred (Cell.nextVelGrad) until
                NewtonIntegrator: between InteractionLoop and NewtonIntegrator
                it is still the value the step's cell update used.
``trsf``        O.cell.trsf (3x3): cumulated deformation gradient since the
                cell's reference state (F = trsf).
``homoDeform``  O.cell.homoDeform (0-d int; 2, the default: NewtonIntegrator
                adds (velGrad change) @ pos to the velocities and, for values
                > 1, the convective term; 0: bodies do not follow the cell).
                The cell update, and so prevHSize and the image velocity,
                do not depend on it.
``stress``      utils.getStress() (3x3) [Pa], YADE sign: NEGATIVE in
                compression. NaN if not periodic.
``unbalancedForce`` utils.unbalancedForce() (0-d float).
``fabricTensor`` the FIRST (and, with splitTensor=False, only) element of the
                tuple returned by ``utils.fabricTensor()`` (3x3): the raw
                Satake tensor F_ij = (1/N_c) sum_c n_i n_j over the real
                interactions, trace 1 (no deviatoric normalisation).
                NaN if it could not be computed (e.g. no contacts).
``yadeVersion`` yade.config.version (0-d unicode string).
``recorderVersion`` version of this module's format (0-d int): 1 the first; 2 adds
                ``prevHSize``; 3 writes ``ori`` in "full" (before: "extra" only).
``bodyKindNames`` names of the codes in ``kind`` (1-d unicode array).

Keys: bodies (one row per body of O.bodies, in id order)
--------------------------------------------------------
``id``          body id (int64)
``kind``        int8 shape code, index into ``bodyKindNames``:
                0 sphere, 1 facet, 2 wall, 3 box, 4 clump (master body),
                5 other/unknown, 6 no shape. Walls/facets/boxes are usually
                fixed boundaries: select spheres with ``kind == 0``.
``clumpId``     id of the clump a member belongs to, -1 otherwise. A clump is a
                body of its own (kind 4, no shape): its ``pos`` is its centre of
                mass, ``vel``/``angVel`` its rigid motion, ``ori`` its orientation;
                YADE moves every member with it (Clump::moveMembers) and makes
                no interactions between members of one clump.
``dynamic``     b.dynamic (bool)
``pos``         (n,3) b.state.pos [m]; in a periodic cell positions are NOT
                wrapped (YADE lets them leave the base cell).
``vel``         (n,3) b.state.vel [m/s]: absolute velocity (includes the
                homogeneous field velGrad @ pos in a deforming cell).
``angVel``      (n,3) b.state.angVel [rad/s], global frame.
``ori``         (n,4) b.state.ori, YADE's Quaternion as (w, x, y, z), scalar
                first (Eigen stores x, y, z, w): the active rotation from the
                body's frame to the lab frame (x_lab = pos + ori * x_body).
                Written by "full" since version 3 ("extra" only before).
``radius``      sphere radius [m]; NaN for non-spheres.
``mass``        b.state.mass [kg]                                  [extra]

Keys: interactions (one row per REAL interaction, O.interactions order)
----------------------------------------------------------------------
``id1``, ``id2`` body ids as YADE stores them (id1 < id2 for sphere pairs).
``cellDist``    (m,3) int64: periodic image shift of id2 (in cell periods).
``normal``      (m,3) i.geom.normal: unit vector from id1 TOWARD id2's
                periodic image.
``contactPoint``(m,3) i.geom.contactPoint [m]; for sphere-sphere
                contactPoint = pos[id1] + (refR1 - penetrationDepth/2)*normal.
``penetrationDepth`` (m,) overlap [m], > 0 in contact.
``refR1``, ``refR2`` (m,) reference radii [m] (sphere radii for spheres).
``normalForce`` (m,3) i.phys.normalForce [N]  } acting on id2
``shearForce``  (m,3) i.phys.shearForce [N]   } (id1 receives minus these).
                Repulsive contact: normalForce . normal > 0 (pushes id2 away).
``momentTwist``, ``momentBending`` (m,3) [N m] CohFrictPhys.moment_twist /
                moment_bending (same sign convention as the forces: the
                moment applied on id2 is +(twist + bending), on id1 minus);
                NaN rows when the physics has no moments.
``twist``       (m,) ScGeom6D.twist [rad], NaN if not ScGeom6D.    [extra]
``bending``     (m,3) ScGeom6D.bending [rad], NaN if not ScGeom6D. [extra]
``incidentVel`` (m,3) i.geom.incidentVel(i, avoidGranularRatcheting=False)
                [m/s]: exact velocity of id2's material point at the contact
                point minus id1's, periodic image shift velocity included:
                vel2 + angVel2 x (c - x2img) - vel1 - angVel1 x (c - pos1)
                + velGrad @ prevHSize @ cellDist   (YADE 2023.02a
                ScGeom::getIncidentVel with Cell::intrShiftVel).
``incidentVelRatchet`` (m,3) i.geom.incidentVel(i, True), YADE's default
                "anti-ratcheting" variant: alpha*(vel2 - vel1 + velGrad @ prevHSize @ cellDist)
                + angVel2 x (-refR2 n) - angVel1 x (refR1 n), with
                alpha = (refR1+refR2)/(refR1+refR2-penetrationDepth). NOT the
                contact-point velocity (differs by O(overlap/R)). [extra]
``relAngVel``   (m,3) i.geom.relAngVel(i) = angVel[id2] - angVel[id1] [rad/s]. [extra]
``kn``, ``ks``  (m,) stiffnesses i.phys.kn, i.phys.ks [N/m] (NaN if absent). [extra]

Field sets (``Recorder(..., fields=...)``, stored in key ``fields``)
------------------------------------------------------------------
"full" (default): every key above not marked [extra].
"extra": all keys. "kinematics": "full" without the per-interaction detail
(normal, contactPoint, penetrationDepth, refR1, refR2, normalForce,
shearForce, momentTwist, momentBending, incidentVel): bodies + topology
(id1, id2, cellDist) + cell; about a third of the size of "full".

Periodic images (verified in fixtures/yade/check_periodic.py and check_servo.py)
-------------------------------------------------------------------------------
shift   = hSize @ cellDist                   (Cell::intrShiftPos)
x2img   = pos[id2] + shift
v2img   = vel[id2] + velGrad @ prevHSize @ cellDist   (Cell::intrShiftVel,
          every homoDeform; the leapfrog form: vel is mid-step, v(t - dt/2),
          and velGrad @ prevHSize is the cell's rate over that half-open step)
branch  = x2img - pos[id1]  ==  (refR1 + refR2 - penetrationDepth) * normal
relative contact velocity (spheres):
  v2img + angVel[id2] x (c - x2img) - vel[id1] - angVel[id1] x (c - pos[id1])
  with c = contactPoint; equals ``incidentVel``. Leaving out the image
  velocity gives large spurious velocities at contacts crossing the boundary;
  velGrad @ hSize @ cellDist instead is off by dt velGrad @ velGrad @ prevHSize
  @ cellDist (zero for simple shear in one plane, not for shear in two
  planes, shear with stretching or compression, or a servo). Recordings of
  version 1 lack prevHSize: ``fabric.io.read_yade`` rebuilds it as
  solve(I + dt velGrad, hSize), YADE's cell update inverted.

When to call (important)
------------------------
YADE's step is ForceResetter, collider, InteractionLoop (geometry and forces
from the current positions), NewtonIntegrator (new velocities, then new
positions). Call the recorder from a PyRunner placed BETWEEN InteractionLoop
and NewtonIntegrator: positions, geometry and forces are then of the same
instant, and ``vel``/``angVel`` are the leapfrog mid-step values
v(t - dt/2) that YADE itself uses at that instant. Called after a step
(e.g. after ``O.run(n, True)`` or from a PyRunner at the end of the engine
list), ``pos`` is one step ahead of ``normal``/``contactPoint``
(branch-vector error ~ |vel| dt), and a velGrad changed by NewtonIntegrator
(a servo, or a value set from Python) is no longer the one the step's cell
update used: then hSize != (I + dt velGrad) prevHSize, which the reader
reports. A PyRunner that changes velGrad (a servo) may sit before or after
the recorder's: the change takes effect in NewtonIntegrator.
"""

import os

import numpy as np

RECORDER_VERSION = 3  # 2: prevHSize; 3: ori in "full"
BODY_KINDS = ("sphere", "facet", "wall", "box", "clump", "other", "none")
_KIND_CODE = {"Sphere": 0, "Facet": 1, "Wall": 2, "Box": 3, "Clump": 4}


def _v3(v):
    return (float(v[0]), float(v[1]), float(v[2]))


def _m3(m):
    return [[float(m[r][c]) for c in range(3)] for r in range(3)]


def _yade():
    """Return (O, utils, version) from the running YADE interpreter."""
    import __main__

    O = getattr(__main__, "O", None)
    from yade import utils  # only available inside YADE

    if O is None:
        from yade import Omega

        O = Omega()
    try:
        import yade.config

        version = str(yade.config.version)
    except Exception:  # pragma: no cover
        version = "unknown"
    return O, utils, version


# keys written only with fields="extra" (derivable or redundant for spheres;
# they roughly double the file size)
EXTRA_KEYS = ("mass", "twist", "bending", "incidentVelRatchet", "relAngVel", "kn", "ks")
# interaction keys dropped by fields="kinematics" (only the topology id1, id2,
# cellDist is kept; normals etc. follow from positions for spheres)
CONTACT_DETAIL_KEYS = (
    "normal", "contactPoint", "penetrationDepth", "refR1", "refR2", "normalForce",
    "shearForce", "momentTwist", "momentBending", "incidentVel")
FIELD_SETS = ("full", "extra", "kinematics")


def snapshot(fields="full"):
    """Collect the current YADE state into a dict of numpy arrays.

    fields: "full" (default: every key not marked [extra]), "extra" (all
    keys), or "kinematics" (as "full" minus CONTACT_DETAIL_KEYS).
    """
    if fields not in FIELD_SETS:
        raise ValueError("fields must be one of %s" % (FIELD_SETS,))
    O, utils, version = _yade()
    nan3 = (np.nan, np.nan, np.nan)

    # ---- bodies
    ids, kind, clump, dyn, pos, vel, angvel, ori, rad, mass = ([] for _ in range(10))
    for b in O.bodies:
        if b is None:
            continue
        ids.append(b.id)
        shp = b.shape
        name = type(shp).__name__ if shp is not None else None
        if name is None:
            k = 6
        else:
            k = _KIND_CODE.get(name, 5)
        if b.isClump:
            k = 4
        kind.append(k)
        clump.append(b.clumpId if b.isClumpMember else -1)
        dyn.append(bool(b.dynamic))
        st = b.state
        pos.append(_v3(st.pos))
        vel.append(_v3(st.vel))
        angvel.append(_v3(st.angVel))
        q = st.ori
        ori.append((float(q[3]), float(q[0]), float(q[1]), float(q[2])))
        rad.append(float(shp.radius) if k == 0 else np.nan)
        mass.append(float(st.mass))

    # ---- interactions
    cols = {k: [] for k in (
        "id1", "id2", "cellDist", "normal", "contactPoint", "penetrationDepth",
        "refR1", "refR2", "normalForce", "shearForce", "momentTwist",
        "momentBending", "twist", "bending", "incidentVel", "incidentVelRatchet",
        "relAngVel", "kn", "ks")}
    for i in O.interactions:
        if not i.isReal:
            continue
        g, p = i.geom, i.phys
        cols["id1"].append(i.id1)
        cols["id2"].append(i.id2)
        cd = i.cellDist
        cols["cellDist"].append((int(cd[0]), int(cd[1]), int(cd[2])))
        cols["normal"].append(_v3(g.normal))
        cols["contactPoint"].append(_v3(g.contactPoint))
        cols["penetrationDepth"].append(float(getattr(g, "penetrationDepth", np.nan)))
        cols["refR1"].append(float(getattr(g, "refR1", np.nan)))
        cols["refR2"].append(float(getattr(g, "refR2", np.nan)))
        cols["normalForce"].append(_v3(p.normalForce))
        cols["shearForce"].append(_v3(p.shearForce))
        mt = getattr(p, "moment_twist", None)
        mb = getattr(p, "moment_bending", None)
        cols["momentTwist"].append(_v3(mt) if mt is not None else nan3)
        cols["momentBending"].append(_v3(mb) if mb is not None else nan3)
        tw = getattr(g, "twist", None)
        be = getattr(g, "bending", None)
        cols["twist"].append(float(tw) if tw is not None else np.nan)
        cols["bending"].append(_v3(be) if be is not None else nan3)
        try:
            cols["incidentVel"].append(_v3(g.incidentVel(i, False)))
            cols["incidentVelRatchet"].append(_v3(g.incidentVel(i, True)))
        except Exception:
            cols["incidentVel"].append(nan3)
            cols["incidentVelRatchet"].append(nan3)
        try:
            cols["relAngVel"].append(_v3(g.relAngVel(i)))
        except Exception:
            cols["relAngVel"].append(nan3)
        cols["kn"].append(float(getattr(p, "kn", np.nan)))
        cols["ks"].append(float(getattr(p, "ks", np.nan)))

    out = {
        "time": np.float64(O.time),
        "iter": np.int64(O.iter),
        "dt": np.float64(O.dt),
        "periodic": np.bool_(O.periodic),
        "yadeVersion": np.str_(version),
        "recorderVersion": np.int64(RECORDER_VERSION),
        "bodyKindNames": np.array(BODY_KINDS),
        "id": np.array(ids, dtype=np.int64),
        "kind": np.array(kind, dtype=np.int8),
        "clumpId": np.array(clump, dtype=np.int64),
        "dynamic": np.array(dyn, dtype=bool),
        "pos": np.array(pos, dtype=np.float64).reshape(-1, 3),
        "vel": np.array(vel, dtype=np.float64).reshape(-1, 3),
        "angVel": np.array(angvel, dtype=np.float64).reshape(-1, 3),
        "ori": np.array(ori, dtype=np.float64).reshape(-1, 4),
        "radius": np.array(rad, dtype=np.float64),
        "mass": np.array(mass, dtype=np.float64),
    }
    for k, v in cols.items():
        if k in ("id1", "id2"):
            out[k] = np.array(v, dtype=np.int64)
        elif k == "cellDist":
            out[k] = np.array(v, dtype=np.int64).reshape(-1, 3)
        elif k in ("penetrationDepth", "refR1", "refR2", "twist", "kn", "ks"):
            out[k] = np.array(v, dtype=np.float64)
        else:
            out[k] = np.array(v, dtype=np.float64).reshape(-1, 3)

    if O.periodic:
        c = O.cell
        out["hSize"] = np.array(_m3(c.hSize))
        out["prevHSize"] = np.array(_m3(c.prevHSize))
        out["velGrad"] = np.array(_m3(c.velGrad))
        out["trsf"] = np.array(_m3(c.trsf))
        out["homoDeform"] = np.int64(c.homoDeform)
        try:
            out["stress"] = np.array(_m3(utils.getStress()))
        except Exception:
            out["stress"] = np.full((3, 3), np.nan)
    else:
        out["hSize"] = np.zeros((3, 3))
        out["prevHSize"] = np.zeros((3, 3))
        out["velGrad"] = np.zeros((3, 3))
        out["trsf"] = np.eye(3)
        out["homoDeform"] = np.int64(-1)
        out["stress"] = np.full((3, 3), np.nan)
    try:
        out["unbalancedForce"] = np.float64(utils.unbalancedForce())
    except Exception:
        out["unbalancedForce"] = np.float64(np.nan)
    try:
        ft = utils.fabricTensor()
        out["fabricTensor"] = np.array(_m3(ft[0] if isinstance(ft, tuple) else ft))
    except Exception:
        out["fabricTensor"] = np.full((3, 3), np.nan)
    drop = () if fields == "extra" else EXTRA_KEYS
    if fields == "kinematics":
        drop = drop + CONTACT_DETAIL_KEYS
    for k in drop:
        out.pop(k, None)
    out["fields"] = np.str_(fields)
    return out


class Recorder:
    """Callable that writes ``<outdir>/<prefix>_<iter:08d>.npz`` per call."""

    def __init__(self, outdir, prefix="snap", verbose=False, fields="full"):
        if fields not in FIELD_SETS:
            raise ValueError("fields must be one of %s" % (FIELD_SETS,))
        self.fields = fields
        self.outdir = str(outdir)
        self.prefix = prefix
        self.verbose = verbose
        self.files = []
        os.makedirs(self.outdir, exist_ok=True)

    def __call__(self):
        data = snapshot(self.fields)
        fn = os.path.join(self.outdir, "%s_%08d.npz" % (self.prefix, int(data["iter"])))
        np.savez_compressed(fn, **data)
        self.files.append(fn)
        if self.verbose:
            print("[recorder] iter %d t=%.6g contacts=%d -> %s" % (
                int(data["iter"]), float(data["time"]), len(data["id1"]), fn))
        return fn


def record(outdir, prefix="snap", fields="full"):
    """One-shot helper: write a single snapshot now; returns the file name."""
    return Recorder(outdir, prefix, fields=fields)()
