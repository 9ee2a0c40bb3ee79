"""The data contract: every variable's name, dims, units, long_name and paper reference.

This table is the single source of the names used across the package (readers,
``fabric.decompose``, the analyses, the archive). ``fabric.validate`` checks a dataset
against it. Dims are given for 3D scenes; in the plane (``i = ("x", "y")``) rotation
rates are scalar z rates (their ``i`` dim is dropped) and twisting does not exist.

Each motion of :data:`MOTIONS` also declares, once, the inputs it reads (``inputs``;
``curvature=True``: also the surface curvature of :data:`GEOMETRIES`), its units and the
paper's equation. Core dims (the dims of one contact's value, ``i`` and ``j``) follow
from the dims (:func:`core_dims`). ``fabric.decompose``, its diagnostics, the pipeline
and the fused kernels read these; nothing else lists them. Plain data and functions of
it, no imports: the kernels (``fabric.kinematics``) may read it too.
"""

from __future__ import annotations

from collections.abc import Iterable

from dataclasses import dataclass

PAPER = "Kuhn and Bagi (2005)"

#: Component labels of the vector dims in 3D and 2D scenes.
COMPONENTS_3D = ("x", "y", "z")
COMPONENTS_2D = ("x", "y")


@dataclass(frozen=True)
class Variable:
    """One entry of the contract.

    ``dims`` holds the 3D dims; ``planar`` says what happens in 2D: ``"same"`` (the
    same dims, two components), ``"scalar"`` (a z rate: the ``i`` dim is dropped),
    ``"absent"`` (the quantity does not exist in the plane) or ``"only"`` (it exists in
    the plane only: ``dims`` are its 2D dims).
    """

    name: str
    dims: tuple[str, ...]
    units: str
    long_name: str
    reference: str = ""
    planar: str = "same"
    #: Motions only: the contract inputs the motion reads (before the surface curvature).
    inputs: tuple[str, ...] = ()
    #: Motions only: the motion also reads the surface curvature (:data:`GEOMETRIES`).
    curvature: bool = False

    def dims_for(self, planar: bool) -> tuple[str, ...] | None:
        """Expected dims in a 3D (``planar=False``) or 2D scene; None if absent there."""
        if self.planar == "only":
            return self.dims if planar else None
        if not planar or self.planar == "same":
            return self.dims
        if self.planar == "scalar":
            return tuple(d for d in self.dims if d != "i")
        return None

    def core_dims(self, planar: bool) -> tuple[str, ...] | None:
        """The dims of one contact's value (``()``, ``("i",)`` or ``("i", "j")``) in a 3D
        or 2D scene; None if absent there."""
        dims = self.dims_for(planar)
        return None if dims is None else tuple(d for d in dims if d not in _LOOP_DIMS)

    def attrs(self) -> dict[str, str]:
        """CF-style attributes for a DataArray holding this variable."""
        out = {"units": self.units, "long_name": self.long_name}
        if self.reference:
            out["reference"] = self.reference
        return out


#: The dims a kernel loops over (chunked freely); every other dim is a core dim.
_LOOP_DIMS = ("time", "contact", "particle")

_TC, _TCI, _TCIJ = ("time", "contact"), ("time", "contact", "i"), ("time", "contact", "i", "j")


def _v(*args, **kw) -> Variable:
    return Variable(*args, **kw)


#: Inputs of the decomposition (contact variables).
INPUTS = {
    v.name: v
    for v in (
        _v("normal", _TCI, "1", "unit contact normal, outward from p"),
        _v("arm_p", _TCI, "m", "arm r^p from the reference point of p to the contact point"),
        _v("arm_q", _TCI, "m", "arm r^q from the reference point of q to the contact point"),
        _v("velocity_p", _TCI, "m s-1", "velocity v^p of the reference point of p"),
        _v("velocity_q", _TCI, "m s-1", "velocity v^q of the reference point of q"),
        _v("spin_p", _TCI, "rad s-1", "angular velocity w^p of p", planar="scalar"),
        _v("spin_q", _TCI, "rad s-1", "angular velocity w^q of q", planar="scalar"),
        _v("radius_p", _TC, "m", "radius of p (sphere or disk) at the contact"),
        _v("radius_q", _TC, "m", "radius of q (sphere or disk) at the contact; inf for a flat wall"),
        _v("curvature_p", _TCIJ, "m-1", "curvature tensor of the surface of p at the contact"),
        _v("curvature_q", _TCIJ, "m-1", "curvature tensor of the surface of q at the contact"),
    )
}

#: Optional contact variables, where the source has them.
OPTIONAL = {
    v.name: v
    for v in (
        _v("active", _TC, "1", "contact exists in this snapshot"),
        _v("contact_point", _TCI, "m", "position of the contact point"),
        _v("overlap", _TC, "m", "overlap of the two spheres, R^p + R^q - |x^q - x^p|"),
        _v("force_normal", _TCI, "N", "normal contact force on q"),
        _v("force_tangential", _TCI, "N", "tangential contact force on q"),
        # Rolling and twisting resistance (LAMMPS pair_style granular, LIGGGHTS rolling_friction).
        # They act on p and q as couples, not as action and reaction: the signs below hold
        # whichever of the two the engine called i (checked in tests/test_io_lammps.py).
        _v("force_rolling", _TCI, "N",
           "rolling resistance force on q at the contact point, lever R_eff = R^p R^q / (R^p + R^q): "
           "torque on q -R_eff n x force_rolling; p feels the same force (its torque: the opposite)"),
        _v("torque_rolling", _TCI, "N m", "rolling resistance torque on q (on p: the opposite)",
           planar="scalar"),
        _v("torque_twisting", _TC, "N m",
           "twisting resistance torque on q about the normal: torque_twisting n on q, the opposite on p",
           planar="absent"),
    )
}

#: State of the wall q on contacts with walls (coordinate ``q_is_wall`` True, wall id
#: ``-1 - q``), written by ``fabric.io.from_frames`` and read by ``fabric.contacts.gather``.
#: NaN on particle-particle contacts, so they are not in :data:`VARIABLES` (whose NaN
#: in active contacts ``fabric.validate`` counts).
WALLS = {
    v.name: v
    for v in (
        _v("wall_point", _TCI, "m", "reference point of the wall q (arm_q is measured from it)"),
        _v("wall_normal", _TCI, "1", "unit normal of the flat wall q at the contact, toward p"),
        _v("wall_velocity", _TCI, "m s-1", "velocity of the wall q at its reference point"),
        _v("wall_spin", _TCI, "rad s-1", "angular velocity of the wall q", planar="scalar"),
    )
}

#: The kinematic inputs: velocities, spins and arms of both particles (in the kernels' order).
KINEMATIC = ("velocity_p", "spin_p", "arm_p", "velocity_q", "spin_q", "arm_q")
_KN = KINEMATIC + ("normal",)

#: The surface curvature Type 3 rolling reads, per geometry: particle shapes (ellipsoids,
#: superquadrics: the curvature tensors at the contact point computed from ``semi_axes``,
#: ``orientation`` and the arms, :mod:`fabric.shapes`), spheres and disks (radii; inf for a
#: flat wall), or general surfaces (curvature tensors). ``geometry="auto"`` takes the first present.
GEOMETRIES = {"shapes": ("semi_axes", "orientation"), "spheres": ("radius_p", "radius_q"),
              "curvature": ("curvature_p", "curvature_q")}

#: Optional input of the ``spheres`` geometry: with it, ``fabric.decompose`` takes the
#: effective radii of overlapping spheres (:func:`fabric.kinematics.vectors.contact_radii`).
OVERLAP = "overlap"

#: Outputs of ``fabric.decompose``; names fixed by the contract. Each declares its inputs.
MOTIONS = {
    v.name: v
    for v in (
        _v("rigid_velocity", _TCI, "m s-1", "rigid translation of the pair at the contact point",
           f"{PAPER}, eq. 24 and 26, rows 1-3", inputs=KINEMATIC),
        _v("rigid_spin", _TCI, "rad s-1", "rigid rotation rate of the pair",
           f"{PAPER}, eq. 24 and 26, rows 4-6", planar="scalar", inputs=KINEMATIC),
        _v("deformation", _TCI, "m s-1", "translational contact deformation rate v^def",
           f"{PAPER}, eq. 29-31", inputs=KINEMATIC),
        _v("normal_deformation", _TC, "m s-1", "normal deformation rate v^def . n (positive: separating)",
           f"{PAPER}, eq. 29-31 and 45", inputs=_KN),
        _v("sliding", _TCI, "m s-1", "sliding rate, tangential part of v^def", f"{PAPER}, eq. 45", inputs=_KN),
        _v("rolling_1", _TCI, "rad s-1", "Type 1 rolling rate", f"{PAPER}, eq. 33", planar="scalar",
           inputs=("spin_p", "spin_q", "normal")),
        _v("twisting", _TC, "rad s-1", "twisting rate", f"{PAPER}, eq. 34", planar="absent",
           inputs=("spin_p", "spin_q", "normal")),
        _v("rolling_2", _TCI, "m s-1",
           "Type 2 rolling rate, one scalar per global axis (not a vector)", f"{PAPER}, eq. 38-43",
           inputs=KINEMATIC),
        _v("rolling_3", _TCI, "m s-1", "Type 3 rolling rate", f"{PAPER}, eq. 44-46", inputs=_KN, curvature=True),
    )
}

#: Particle variables, from which ``fabric.contacts.gather`` derives the inputs.
PARTICLES = {
    v.name: v
    for v in (
        _v("position", ("time", "particle", "i"), "m", "particle reference point position"),
        _v("velocity", ("time", "particle", "i"), "m s-1", "particle velocity"),
        _v("spin", ("time", "particle", "i"), "rad s-1", "particle angular velocity", planar="scalar"),
        _v("radius", ("time", "particle"), "m", "particle radius"),
    )
}

#: Components of ``orientation`` (dim ``quaternion``): scalar first, as YADE's Quaternion.
QUATERNION = ("w", "x", "y", "z")
#: What an ``orientation`` means (also its ``convention`` attribute).
ORIENTATION_CONVENTION = (
    "unit quaternion (w, x, y, z), scalar first: the active rotation from the body frame to the lab frame, "
    "x_lab = position + R(q) x_body (YADE's state.ori; scipy's Rotation.as_quat(scalar_first=True))")
#: What an ``angle`` means (also its ``convention`` attribute): the 2D orientation.
ANGLE_CONVENTION = (
    "rotation angle of the particle in the plane [rad], counterclockwise about z: the active rotation from the "
    "body frame to the lab frame, x_lab = position + R(angle) x_body")

#: Components of ``blockiness`` (dim ``exponent``): LIGGGHTS' ``blockiness1``, ``blockiness2``.
BLOCKINESS = ("n1", "n2")
#: What the particle shapes mean (``fabric.kinematics.shapes``; also the ``definition`` attribute).
SHAPE_DEFINITION = (
    "body frame: F(y) = (|y1/a|^n2 + |y2/b|^n2)^(n1/n2) + |y3/c|^n1 <= 1 (LIGGGHTS' superquadric; "
    "no blockiness: the ellipsoid n1 = n2 = 2), centred on the particle's position")

#: Optional particle variables, where the source has them. ``semi_axes`` (with
#: ``orientation``, and ``blockiness`` for superquadrics) makes ``fabric.decompose`` take the
#: curvature of Type 3 rolling from the shapes (:data:`GEOMETRIES`, ``"shapes"``).
PARTICLES_OPTIONAL = {
    v.name: v
    for v in (
        _v("orientation", ("time", "particle", "quaternion"), "1",
           "orientation of the particle, a unit quaternion (w, x, y, z): active rotation body -> lab frame",
           planar="absent"),
        _v("angle", ("time", "particle"), "rad",
           "orientation of the particle in the plane: rotation angle about z, body -> lab frame", planar="only"),
        _v("semi_axes", ("time", "particle", "i"), "m",
           "semi-axes a, b, c of an ellipsoid or superquadric along its body axes x, y, z", planar="absent"),
        _v("blockiness", ("time", "particle", "exponent"), "1",
           "blockiness n1, n2 >= 2 of a superquadric (2, 2: an ellipsoid)", planar="absent"),
    )
}

VARIABLES: dict[str, Variable] = {**INPUTS, **OPTIONAL, **MOTIONS, **PARTICLES, **PARTICLES_OPTIONAL}


def core_dims(name: str, planar: bool = False) -> tuple[str, ...] | None:
    """The core dims of contract variable ``name`` (:meth:`Variable.core_dims`)."""
    return variable(name).core_dims(planar)


def motion_list(motions: Iterable[str] | str | None = None, planar: bool = False) -> tuple[str, ...]:
    """The motions asked for, checked: the one reading of a ``motions=`` argument.

    Parameters
    ----------
    motions : iterable of str, str or None
        Names of :data:`MOTIONS`; a string is one name or several, comma-separated.
        None: every motion of the scene (in 2D all but twisting).
    planar : bool
        A 2D scene, where twisting does not exist.

    Returns
    -------
    tuple of str
        The names in the order given, each once.

    Raises
    ------
    ValueError
        For an unknown name, or ``twisting`` asked for in a 2D scene.
    """
    if motions is None:
        return tuple(m for m, v in MOTIONS.items() if v.dims_for(planar) is not None)
    if isinstance(motions, str):
        motions = [m.strip() for m in motions.split(",") if m.strip()]
    motions = tuple(dict.fromkeys(motions))
    unknown = [m for m in motions if m not in MOTIONS]
    if unknown:
        raise ValueError(f"unknown motions {unknown}; choose from {list(MOTIONS)}")
    absent = [m for m in motions if MOTIONS[m].dims_for(planar) is None]
    if absent:
        raise ValueError(f"{absent[0]!r} does not exist in a 2D scene (the relative spin is tangential)")
    return motions


def inputs_of(motions: Iterable[str], geometry: str | None = None) -> tuple[str, ...]:
    """The contract inputs the motions read, in contract order (:data:`INPUTS`).

    Parameters
    ----------
    motions : iterable of str
        Names of :data:`MOTIONS`.
    geometry : {"spheres", "curvature"}, optional
        The surface curvature of the motions that read it (:data:`GEOMETRIES`); None:
        left out (the caller adds it).
    """
    names = {n for m in motions for n in MOTIONS[m].inputs}
    if geometry is not None and any(MOTIONS[m].curvature for m in motions):
        names |= set(GEOMETRIES[geometry])
    return tuple(n for n in INPUTS if n in names)


def variable(name: str) -> Variable:
    """The contract entry for ``name``; KeyError naming the known variables otherwise."""
    try:
        return VARIABLES[name]
    except KeyError:
        raise KeyError(f"{name!r} is not in the data contract; known: {sorted(VARIABLES)}") from None
