"""Finite contact increments from two configurations (Kuhn & Bagi 2005, eq. 33, 34, 44, 45).

The rates of the decomposition, integrated over an interval between snapshots, depend on
how the rates vary inside it (the trapezoid of two sampled rates breaks down at a few
steps' stride: ``fabric.cautions``). These increments are read from the two
configurations instead, for a contact that persists from ``t0`` to ``t1`` between two
spheres (or clump member spheres) of contact radii ``a`` (on p) and ``b`` (on q).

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
Walls (``inf`` radius) are NaN: a plane's travel needs the contact point's position in
the wall's frame, not built. Angles of half a turn or more between snapshots are not
resolved (a rotation vector's angle is in [0, pi]).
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


def configuration_increments(orientation_p0, orientation_q0, normal0,
                             orientation_p1, orientation_q1, normal1,
                             radius_p, radius_q):
    """Type 1 rolling, twisting, Type 3 rolling and sliding over an interval, from its two configurations.

    The derivation is the module docstring's; 3D only.

    Parameters
    ----------
    orientation_p0, orientation_q0, orientation_p1, orientation_q1 : (..., 4) array
        Unit quaternions (w, x, y, z), active rotations body -> lab, of p and q at the
        interval's start (0) and end (1). Rows are renormalised (scipy).
    normal0, normal1 : (..., 3) array
        Unit contact normals, outward from p, at the start and the end.
    radius_p, radius_q : (...) array
        Radii of the spheres that touch at the contact point [m] (the mean over the
        interval for overlapping spheres: ``fabric.kinematics.radii.contact_radii``);
        ``inf`` (a wall) gives NaN.

    Returns
    -------
    dict of arrays
        ``rolling_1`` (..., 3) [rad], ``twisting`` (...) [rad], ``rolling_3`` (..., 3) [m],
        ``sliding`` (..., 3) [m] (:data:`INCREMENTS`); vectors in the lab frame at the
        interval's midpoint orientation of p. NaN where an input is not finite.
    """
    normal0, normal1 = np.asarray(normal0, float), np.asarray(normal1, float)
    if normal0.shape[-1] != 3:
        raise ValueError("configuration increments are built in 3D only (normals of 3 components)")
    shape = np.broadcast_shapes(normal0.shape[:-1], normal1.shape[:-1], np.shape(orientation_p0)[:-1],
                                np.shape(orientation_q0)[:-1], np.shape(orientation_p1)[:-1],
                                np.shape(orientation_q1)[:-1], np.shape(radius_p), np.shape(radius_q))
    n = int(np.prod(shape))

    def flat(a, k):
        # a copy: scipy's rotations take no read-only (broadcast) buffers
        return np.array(np.broadcast_to(np.asarray(a, float), (*shape, k) if k else shape).reshape((n, k) if k else n))

    empty = {name: np.full((*shape, 3) if name != "twisting" else shape, np.nan) for name in INCREMENTS}
    if n == 0:
        return empty
    (rp0, okp0), (rq0, okq0) = _rotations(flat(orientation_p0, 4)), _rotations(flat(orientation_q0, 4))
    (rp1, okp1), (rq1, okq1) = _rotations(flat(orientation_p1, 4)), _rotations(flat(orientation_q1, 4))
    n0, n1 = flat(normal0, 3), flat(normal1, 3)
    a, b = flat(radius_p, 0), flat(radius_q, 0)
    a[~np.isfinite(a)], b[~np.isfinite(b)] = np.nan, np.nan  # a wall's travel is not built: NaN, not inf * 0
    # 1. relative orientation and its increment, in p's body frame
    to_p0, to_p1, to_q0, to_q1 = rp0.inv(), rp1.inv(), rq0.inv(), rq1.inv()  # lab -> body frames
    m0, m1 = to_p0 * rq0, to_p1 * rq1
    phi = (m1 * m0.inv()).as_rotvec()
    # 2. the normal in p's frame, twist and Type 1 rolling
    nu0, nu1 = to_p0.apply(n0), to_p1.apply(n1)
    nu_mid = _unit(nu0 + nu1)
    twist, roll_1 = tangential(phi, nu_mid)
    # 3. the contact point's travel over each surface; q's brought into p's frame
    travel_p = _travel(nu0, nu1, a)
    travel_q = _halfway(m0, m1).apply(_travel(-to_q0.apply(n0), -to_q1.apply(n1), b))
    # 4. Type 3 rolling and sliding; 5. to the lab frame
    to_lab = _halfway(rp0, rp1)
    bad = ~(okp0 & okq0 & okp1 & okq1 & np.isfinite(a) & np.isfinite(b))
    results = {
        "rolling_1": to_lab.apply(roll_1),
        "twisting": twist,
        "rolling_3": to_lab.apply(0.5 * (travel_p + travel_q)),
        "sliding": to_lab.apply(travel_p - travel_q),
    }
    for name, value in results.items():
        value[bad] = np.nan
        empty[name] = value.reshape(empty[name].shape)
    return empty
