"""Finite contact increments from two configurations (Kuhn & Bagi 2005, eq. 33, 34, 44, 45).

The rates of the decomposition, integrated over an interval between snapshots, depend on
how the rates vary inside it (the trapezoid of two sampled rates breaks down at a few
steps' stride: ``fabric.cautions``). These increments are read from the two
configurations instead, for a contact that persists from ``t0`` to ``t1`` between two
spheres (or clump member spheres) of contact radii ``a`` (on p) and ``b`` (on q), a sphere
and a flat wall, or two disks (or a disk and a wall) in 2D (the last two sections).

Inputs per snapshot: the orientations ``R_p``, ``R_q`` (active rotations body -> lab,
``fabric.schema`` convention) and the unit normal ``n`` (outward from p).

Derivation (every quantity first in **p's body frame**, which an observer cannot change:
under ``x -> Q(t) x + c(t)`` every ``R`` becomes ``Q R`` and ``n`` becomes ``Q n``):

1. Relative orientation ``M = R_p^T R_q``. With ``dR/dt = [w]x R``,
   ``dM/dt = [R_p^T (w_q - w_p)]x M``: its increment ``dM = M(t1) M(t0)^T`` is the relative
   rotation accumulated over the interval, and its rotation vector
   ``phi = log(dM) = R_p^T (w_q - w_p) dt + O(dt^2)`` integrates eq. 33-34's relative spin.
   The lab-frame product ``R_q R_p^T`` is not this relative orientation: its rate is
   ``[w_q]x R_q R_p^T - R_q R_p^T [w_p]x``, not a rotation by ``w_q - w_p`` (two bodies
   turning together change it), and its increment changes under an observer rotating
   between the snapshots (on ``tests/data/yade/clumps``, a 0.1 rad turn of the observer
   changes its angle by a median 110 times its size over 400 steps; ``M``'s by 8e-14).
2. Normal in p's frame ``nu = R_p^T n``, its midpoint ``nu_m = (nu0 + nu1) / |nu0 + nu1|``.
   **Twisting** ``phi . nu_m`` [rad] (eq. 34); **Type 1 rolling** ``phi - (phi . nu_m) nu_m``
   [rad] (eq. 33).
3. The contact point sits on p's surface in the body direction ``nu`` and on q's in
   ``mu = -R_q^T n``. The distance it travelled over each sphere is the geodesic: radius
   times the angle, ``theta = 2 atan2(|d1 - d0|, |d1 + d0|)`` for unit ``d0 -> d1``, along the
   great circle, whose tangent at the arc's midpoint is along the chord ``d1 - d0``. So the
   travel vectors are ``s_p = a theta_p (nu1 - nu0)/|nu1 - nu0|`` (p's frame) and
   ``s_q = b theta_q (mu1 - mu0)/|mu1 - mu0|`` (q's frame, brought to p's by the relative
   orientation at the interval's midpoint, ``M_m = M0 exp(log(M0^T M1) / 2)``).
   These integrate ``u_p``, ``u_q`` of ERRATA 4 (the contact point's velocity over each
   surface: ``u_p = a R_p dnu/dt``).
4. **Type 3 rolling** is the mean of the two travels, ``(s_p + s_q) / 2`` [m], as eq. 44
   is the mean of the two rates; **sliding** is their difference ``s_p - s_q`` [m]: the
   relative tangential velocity of the material points in contact is ``u_p - u_q = v_t``
   (ERRATA 4, eq. 45), so the relative tangential displacement they accumulate is the
   difference of the distances the contact point moved over each surface. (The
   separation of the two material points that touched at ``t0`` is not it: it is
   ``O(a theta^2)`` for rolling without slip.)
5. Vectors are returned in the lab frame through p's orientation at the interval's
   midpoint, ``R_p,m = R_p0 exp(log(R_p0^T R_p1) / 2)``. Their lengths, the twist and
   their components along the midpoint normal ``R_p,m nu_m`` do not depend on the
   observer at all (any finite rigid motions at ``t0`` and ``t1``); under one fixed
   rotation ``Q`` the vectors turn with ``Q`` (objectivity Condition 1 as well).

Exact for motions with a constant relative axis (a sphere rolling on another, pure
twist, pure sliding along a great circle); to second order in the stride the
trapezoid integral of the rates otherwise (both are midpoint-accurate).
Angles of half a turn or more between snapshots are not resolved (a rotation vector's
angle is in [0, pi]; in 2D every turn is taken in [-pi, pi)).

Walls (``radius_q = inf``, a plane q). The contact point's travel over the plane is its
displacement relative to the wall's material points, ``(c1 - c0) - (x_w1 - x_w0)`` for a
wall that translates (``wall_travel``: the caller knows the wall's motion), less its part
along the midpoint normal (the change of overlap moves the point across, not over, the
plane); it replaces ``s_q`` (brought into p's midpoint frame), and the sphere's travel is
the geodesic as above, so sliding and Type 3 rolling are step 4's. Type 1 rolling and
twisting are step 1's with the wall's orientation for ``R_q`` (the identity for a wall that
does not turn: then the sphere's own rotation, reversed). Rolling without slip on a plane:
both travels are the distance rolled, sliding is 0 and Type 3 rolling that distance.

In the plane (2D, ``normal`` of 2 components, orientations the angles ``theta`` [rad]
about z). With ``alpha`` the angle of ``n``, the contact point's body-frame angle on p is
``alpha - theta_p`` and on q ``alpha + pi - theta_q``; over the interval (turns wrapped to
[-pi, pi)) the point runs the signed arcs ``a d(alpha - theta_p)`` over p and ``b
d(alpha - theta_q)`` over q, the latter backwards along the tangent ``t = e_z x n`` (q's
point faces ``-n``). Along ``t`` at the midpoint normal: Type 3 rolling ``(s_p + s_q) / 2``,
sliding ``s_p - s_q`` with ``s_p = a d(alpha - theta_p)``, ``s_q = -b d(alpha - theta_q)``
(3D steps 3-4 with a fixed axis e_z: the geodesics are these arcs), and Type 1 rolling
the relative turn ``d(theta_q - theta_p)`` [rad] (eq. 33: in the plane the relative spin is
all tangential, so there is no twisting). The arcs and the turn are exact for any motion
within half a turn (every 2D rotation is about the one axis e_z, so the rates integrate to
these differences of angles); the vectors put the arcs along the midpoint tangent, within
O(h^3) of the rates' integral along the turning tangent. An observer turning by any angles
at the two snapshots adds the same angle to ``alpha``, ``theta_p`` and ``theta_q`` at each
and changes none of the arcs.
"""

from __future__ import annotations

import numpy as np

from .vectors import tangential

__all__ = ["configuration_increments", "INCREMENTS"]

#: Names of :func:`configuration_increments`'s results, in order, with their units.
INCREMENTS = {"rolling_1": "rad", "twisting": "rad", "rolling_3": "m", "sliding": "m"}


def _rotations(quaternions):
    """scipy Rotations of an (n, 4) array of (w, x, y, z); non-finite rows as identity."""
    from scipy.spatial.transform import Rotation  # on first use: scipy is not imported with fabric

    finite = np.isfinite(quaternions).all(axis=-1)
    q = np.where(finite[:, None], quaternions, [1.0, 0.0, 0.0, 0.0])
    return Rotation.from_quat(q, scalar_first=True), finite


def _halfway(start, end):
    """The rotation halfway from ``start`` to ``end`` along the geodesic: ``start exp(log(start^T end) / 2)``."""
    from scipy.spatial.transform import Rotation

    return start * Rotation.from_rotvec(0.5 * (start.inv() * end).as_rotvec())


def _unit(v):
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _travel(d0, d1, radius):
    """Geodesic travel vector ``radius * theta * (d1 - d0) / |d1 - d0|`` between unit vectors."""
    chord = d1 - d0
    length = np.linalg.norm(chord, axis=-1)
    theta = 2.0 * np.arctan2(length, np.linalg.norm(d1 + d0, axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        per_chord = np.where(length > 0, theta / length, 1.0)  # theta / |chord| -> 1 as the arc -> 0
    return (radius * per_chord)[:, None] * chord


def _wall_travel(wall_travel, normal_mid, shape, n, d):
    """The contact point's travel over a flat wall: the tangential part of its displacement
    relative to the wall (lab frame), flattened to ``(n, d)``; NaN where not given."""
    if wall_travel is None:
        return np.full((n, d), np.nan)
    travel = np.array(np.broadcast_to(np.asarray(wall_travel, float), (*shape, d)).reshape(n, d))
    return tangential(travel, normal_mid)[1]


def configuration_increments(orientation_p0, orientation_q0, normal0,
                             orientation_p1, orientation_q1, normal1,
                             radius_p, radius_q, wall_travel=None):
    """Type 1 rolling, twisting, Type 3 rolling and sliding over an interval, from its two configurations.

    The derivation is the module docstring's (3D; 2D and walls in its last sections).

    Parameters
    ----------
    orientation_p0, orientation_q0, orientation_p1, orientation_q1 : (..., 4) array, or (...) in 2D
        Unit quaternions (w, x, y, z), active rotations body -> lab, of p and q at the
        interval's start (0) and end (1); rows are renormalised (scipy). In 2D the rotation
        angles [rad] about z. A flat wall q: its orientation (identity, or 0, for a wall
        that does not turn).
    normal0, normal1 : (..., 3) or (..., 2) array
        Unit contact normals, outward from p, at the start and the end.
    radius_p, radius_q : (...) array
        Radii of the spheres (disks) that touch at the contact point [m] (the mean over
        the interval for overlapping spheres: ``fabric.kinematics.radii.contact_radii``);
        ``inf`` for a flat wall q.
    wall_travel : (..., 3) or (..., 2) array, optional
        Where q is a wall: the contact point's displacement relative to the wall over the
        interval (lab frame) [m], ``(c1 - c0) - (wall displacement)`` for a wall that does
        not turn; its part along the normal (a change of overlap) is dropped. None: the
        wall contacts' sliding and Type 3 rolling are NaN (their rotations are given).

    Returns
    -------
    dict of arrays
        ``rolling_1`` (..., 3) [rad] (2D: (...)), ``twisting`` (...) [rad] (3D only),
        ``rolling_3`` (..., d) [m], ``sliding`` (..., d) [m] (:data:`INCREMENTS`); vectors
        in the lab frame at the interval's midpoint orientation of p. NaN where an input
        is not finite.
    """
    normal0, normal1 = np.asarray(normal0, float), np.asarray(normal1, float)
    d = normal0.shape[-1]
    if d not in (2, 3) or normal1.shape[-1] != d:
        raise ValueError(f"normals need 3 (or in 2D 2) components, not {normal0.shape[-1]} and {normal1.shape[-1]}")
    k = 4 if d == 3 else 0  # an orientation's components: a quaternion, or one angle
    shape = np.broadcast_shapes(normal0.shape[:-1], normal1.shape[:-1],
                                *(np.shape(o)[:np.ndim(o) - (1 if k else 0)]
                                  for o in (orientation_p0, orientation_q0, orientation_p1, orientation_q1)),
                                np.shape(radius_p), np.shape(radius_q))
    n = int(np.prod(shape))

    def flat(a, k):
        # a copy: scipy's rotations take no read-only (broadcast) buffers
        return np.array(np.broadcast_to(np.asarray(a, float), (*shape, k) if k else shape).reshape((n, k) if k else n))

    names = [name for name in INCREMENTS if d == 3 or name != "twisting"]  # no twisting in the plane
    scalar = ("twisting",) if d == 3 else ("rolling_1",)  # 2D: a scalar turn about z
    empty = {name: np.full(shape if name in scalar else (*shape, d), np.nan) for name in names}
    if n == 0:
        return empty
    n0, n1 = flat(normal0, d), flat(normal1, d)
    a, b = flat(radius_p, 0), flat(radius_q, 0)
    wall = np.isinf(b)
    a[~np.isfinite(a)] = np.nan  # p is a particle: a finite radius
    b[~np.isfinite(b) & ~wall] = np.nan
    orientations = [flat(o, k) for o in (orientation_p0, orientation_q0, orientation_p1, orientation_q1)]
    step = _spatial if d == 3 else _planar
    results, ok = step(*orientations, n0, n1, a, b, wall, lambda mid: _wall_travel(wall_travel, mid, shape, n, d))
    bad = ~(ok & np.isfinite(a) & (np.isfinite(b) | wall))
    for name in names:
        value = results[name]
        value[bad] = np.nan
        empty[name] = value.reshape(empty[name].shape)
    return empty


def _spatial(qp0, qq0, qp1, qq1, n0, n1, a, b, wall, wall_travel):
    """3D: steps 1-5 of the module docstring on flat ``(n, .)`` arrays; (results, finite rows)."""
    (rp0, okp0), (rq0, okq0) = _rotations(qp0), _rotations(qq0)
    (rp1, okp1), (rq1, okq1) = _rotations(qp1), _rotations(qq1)
    # 1. relative orientation and its increment, in p's body frame
    to_p0, to_p1, to_q0, to_q1 = rp0.inv(), rp1.inv(), rq0.inv(), rq1.inv()  # lab -> body frames
    m0, m1 = to_p0 * rq0, to_p1 * rq1
    phi = (m1 * m0.inv()).as_rotvec()
    # 2. the normal in p's frame, twist and Type 1 rolling
    nu0, nu1 = to_p0.apply(n0), to_p1.apply(n1)
    nu_mid = _unit(nu0 + nu1)
    twist, roll_1 = tangential(phi, nu_mid)
    # 3. the contact point's travel over each surface; q's brought into p's frame
    to_lab = _halfway(rp0, rp1)
    travel_p = _travel(nu0, nu1, a)
    travel_q = _halfway(m0, m1).apply(_travel(-to_q0.apply(n0), -to_q1.apply(n1), np.where(wall, 1.0, b)))
    if wall.any():  # over a plane: the wall's own travel, in p's midpoint frame (section "Walls")
        travel_q[wall] = to_lab.inv().apply(wall_travel(_unit(n0 + n1)))[wall]
    # 4. Type 3 rolling and sliding; 5. to the lab frame
    results = {
        "rolling_1": to_lab.apply(roll_1),
        "twisting": twist,
        "rolling_3": to_lab.apply(0.5 * (travel_p + travel_q)),
        "sliding": to_lab.apply(travel_p - travel_q),
    }
    return results, okp0 & okq0 & okp1 & okq1


def _wrap(angle):
    """Angles to [-pi, pi): the turn between two snapshots, as a rotation vector's angle in 3D."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def _planar(tp0, tq0, tp1, tq1, n0, n1, a, b, wall, wall_travel):
    """2D (section "In the plane" of the module docstring); (results, finite rows)."""
    alpha0 = np.arctan2(n0[:, 1], n0[:, 0])
    turn = _wrap(np.arctan2(n1[:, 1], n1[:, 0]) - alpha0)  # of the normal
    alpha_mid = alpha0 + 0.5 * turn
    normal_mid = np.stack([np.cos(alpha_mid), np.sin(alpha_mid)], axis=-1)
    tangent = np.stack([-normal_mid[:, 1], normal_mid[:, 0]], axis=-1)  # e_z x n
    arc_p = a * _wrap(turn - (tp1 - tp0))  # the contact point over p: its body-frame angle alpha - theta_p
    arc_q = -np.where(wall, 1.0, b) * _wrap(turn - (tq1 - tq0))  # over q, at -n: counted along e_z x n
    if wall.any():
        arc_q = np.where(wall, np.sum(wall_travel(normal_mid) * tangent, axis=-1), arc_q)
    results = {
        "rolling_1": _wrap((tq1 - tp1) - (tq0 - tp0)),
        "rolling_3": (0.5 * (arc_p + arc_q))[:, None] * tangent,
        "sliding": (arc_p - arc_q)[:, None] * tangent,
    }
    return results, np.isfinite(tp0 + tq0 + tp1 + tq1)
