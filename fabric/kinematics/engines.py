"""The rolling (and twisting) motions that DEM engines' rolling-resistance models use.

Each engine's rolling-resistance model is driven by its own definition of a rolling
motion, and none of them is one of Kuhn and Bagi's (2005) three rolling types by name.
These kernels evaluate each engine's definition on the package's contact data, so that
an engine's rolling resistance can be set beside ``rolling_1`` (eq. 33) and
``rolling_3`` (eq. 44) on the same contacts.

Conventions of the package (``fabric.schema``): the pair is (p, q), the unit normal
``n`` points from p to q, the relative spin is ``w^q - w^p``. Every engine below labels
its pair (i, j) or (P, I) or (id1, id2) and takes its normal in its own direction; each
docstring gives the engine's formula in its own symbols, where it is in the engine's
public source, and what it becomes in ours. Arrays in, arrays out: ``(..., 3)`` vectors
(2D: ``(..., 2)`` with scalar z spins), any leading shape; no xarray here.

=========================  ==================================  =========  =================
kernel                     definition (our symbols)            units      relabelling p<->q
=========================  ==================================  =========  =================
``lammps_rolling``         R_eff (w^q - w^p) x n               m s-1      invariant
``mercurydpm_rolling``     2 R_eff (w^q - w^p) x n             m s-1      invariant
``liggghts_rolling``       (w^q - w^p) - ((w^q - w^p).n) n     rad s-1    changes sign
``yade_increments``        dt (tangential, normal) of w^q-w^p  rad        bending changes sign;
                                                                          twist invariant
=========================  ==================================  =========  =================

with ``R_eff = R^p R^q / (R^p + R^q)``. All four are objective: they depend on the two
spins only through their difference and on the current normal, so an observer spin added
to both particles leaves them unchanged (tested). Identities with Kuhn and Bagi's types,
for spheres (``rolling_3 = H (rolling_1 x n) + H (K^q - K^p) v_t / 2``, eq. 44):

* ``lammps_rolling = R_eff (rolling_1 x n)`` (the normal part of the relative spin drops
  out of the cross product), so ``rolling_3 - lammps_rolling
  = (R^p - R^q) / (2 (R^p + R^q)) v_t`` with the radii as given: the two agree exactly
  without sliding, or for equal radii. With the effective radii of overlapping spheres
  (``fabric.decompose``'s default when ``overlap`` is present) ``rolling_3`` carries in
  addition the factor ``1 - overlap / (R^p + R^q)`` on its first term.
* ``mercurydpm_rolling = 2 lammps_rolling`` (Luding 2008's "objective rolling velocity",
  eq. 15, as MercuryDPM writes it: with the reduced diameter, not the reduced radius).
* ``liggghts_rolling = rolling_1`` (with LIGGGHTS's i = q; its own sign flips with i = p).
* ``yade_increments``: ``dt rolling_1`` and ``dt twisting``, per engine time step.
"""

from __future__ import annotations

import numpy as np

from .arrays import FloatArray
from .radii import effective_radius
from .vectors import spin_cross, tangential


def _relative_spin_cross_normal(spin_p: FloatArray, spin_q: FloatArray, normal: FloatArray) -> FloatArray:
    """``(w^q - w^p) x n``; in 2D the relative spin is the scalar z rate."""
    return spin_cross(spin_q - spin_p, normal)


def lammps_rolling(
    spin_p: FloatArray, spin_q: FloatArray, normal: FloatArray, radius_p: FloatArray, radius_q: FloatArray,
) -> FloatArray:
    """LAMMPS ``pair_style granular`` rolling velocity: ``R_eff (w^q - w^p) x n``.

    Parameters
    ----------
    spin_p, spin_q : (..., 3) array, or (...) in 2D
        Angular velocities [rad s-1].
    normal : (..., d) array
        Unit contact normal, from p to q.
    radius_p, radius_q : (...) array
        Nominal radii [m] (LAMMPS uses the atoms' radii, not overlap-corrected ones);
        ``inf`` for a flat wall, where LAMMPS takes ``R_eff = R_i``.

    Returns
    -------
    (..., d) array
        ``R_eff (w^q - w^p) x n`` [m s-1]; tangential to the contact.

    Notes
    -----
    Source: LAMMPS ``src/GRANULAR/pair_granular.cpp``, ``PairGranular::compute`` (the
    version of the fixtures, 29 Sep 2021 / Debian 20220106), "rolling velocity, see
    eq. 31 of Wang et al, Particuology v 23, p 49 (2015)"; the same formula is in
    ``GranularModel::calculate_forces`` (``src/GRANULAR/granular_model.cpp``) of later
    versions, which evaluate it with a half-step normal. In LAMMPS's symbols

    .. math:: v_{rl} = R_{eff}\\,(\\omega_i - \\omega_j) \\times n_x, \\qquad
              n_x = (x_i - x_j) / |x_i - x_j|, \\quad R_{eff} = R_i R_j / (R_i + R_j).

    Sign convention: ``n_x`` points from j to i, the opposite of ours when i = p. Both
    factors change sign together when i and j are exchanged, so the vector is the same
    whichever of p, q LAMMPS calls i: ``v_rl = R_eff (w^q - w^p) x n`` always. The rolling
    spring-dashpot "force" ``F_r = -k_r xi_r - gamma_r v_rl`` (xi_r, the accumulated
    rolling displacement; capped at ``mu_r F_n``) is what ``compute pair/local p5-p7``
    dumps; the torque on i is ``R_eff n_x x F_r``. LAMMPS's source says it deliberately
    drops Kuhn and Bagi's sliding term (it is there, commented out, as
    ``- 0.5*((radj-radi)/radsum)*vtr``): that term is exactly the difference from
    ``rolling_3`` (module docstring).
    """
    reff = effective_radius(radius_p, radius_q)
    return reff[..., None] * _relative_spin_cross_normal(spin_p, spin_q, normal)


def mercurydpm_rolling(
    spin_p: FloatArray, spin_q: FloatArray, normal: FloatArray, radius_p: FloatArray, radius_q: FloatArray,
) -> FloatArray:
    """MercuryDPM rolling velocity (after Luding 2008): ``2 R_eff (w^q - w^p) x n``.

    Parameters
    ----------
    spin_p, spin_q : (..., 3) array, or (...) in 2D
        Angular velocities [rad s-1].
    normal : (..., d) array
        Unit contact normal, from p to q.
    radius_p, radius_q : (...) array
        Radii [m]; ``inf`` for a flat wall. To reproduce MercuryDPM versions that used
        overlap-corrected diameters ``2 R - overlap``, pass ``R - overlap / 2``.

    Returns
    -------
    (..., d) array
        ``2 R_eff (w^q - w^p) x n`` [m s-1], twice :func:`lammps_rolling`.

    Notes
    -----
    Source: MercuryDPM ``Kernel/Interactions/FrictionForceInteractions/FrictionInteraction.cc``,
    ``FrictionInteraction::computeFrictionForce`` ("From Luding2008, objective rolling
    velocity (eq 15) w/o 2.0!"); read in the public fork ``kuwt/MercuryDPM_fork``. In
    MercuryDPM's symbols

    .. math:: v_r = -2 R_{eff}\\; n \\times (\\omega_P - \\omega_I)
              = 2 R_{eff}\\, (\\omega_P - \\omega_I) \\times n,

    with ``n`` from I to P (``BaseParticle::getInteractionWith`` sets the normal to
    ``(P.position - I.position) / distance``) and ``R_eff`` the interaction's
    ``getEffectiveRadius()``. Sign convention: with P = q, I = p this is
    ``2 R_eff (w^q - w^p) x n``; with P = p both factors change sign, so the vector does
    not depend on which particle MercuryDPM calls P. The rolling torque on P is
    ``2 R_eff n x F_r`` with ``F_r = -k_r xi_r - gamma_r v_r``. Older versions
    (``FrictionInteraction::computeForce``, 2013) used the reduced diameter of
    ``2 R - overlap``; MercuryDPM's ``MindlinRollingTorsionInteraction`` was changed to
    use the radius, that is, :func:`lammps_rolling`.
    """
    return 2.0 * lammps_rolling(spin_p, spin_q, normal, radius_p, radius_q)


def liggghts_rolling(spin_p: FloatArray, spin_q: FloatArray, normal: FloatArray) -> FloatArray:
    """LIGGGHTS rolling-friction relative spin: the tangential part of ``w^q - w^p``.

    Parameters
    ----------
    spin_p, spin_q : (..., 3) array, or (...) in 2D
        Angular velocities [rad s-1].
    normal : (..., d) array
        Unit contact normal, from p to q.

    Returns
    -------
    (..., 3) array, or (...) in 2D
        ``(w^q - w^p) - ((w^q - w^p) . n) n`` [rad s-1]: LIGGGHTS's ``wr_t`` with its
        i = q and j = p; equal to Kuhn and Bagi's ``rolling_1`` (eq. 33).

    Notes
    -----
    Source: LIGGGHTS-PUBLIC 3.x ``src/rolling_model_epsd2.h`` and ``src/rolling_model_epsd.h``
    (``RollingModel<ROLLING_EPSD2/EPSD>::calcRollTorque``: "remove normal (torsion) part of
    relative rotation, use only tangential parts for rolling torque") and
    ``src/rolling_model_cdt.h`` (``surfacesIntersect``: the torque along ``w_i - w_j``,
    its normal part removed). In LIGGGHTS's symbols

    .. math:: w_r = \\omega_i - \\omega_j, \\qquad w_{r,t} = w_r - (w_r \\cdot e_n)\\, e_n,

    with ``e_n`` from j to i (the normal force on i is ``F_n e_n``, repulsive). epsd2
    accumulates the spring torque ``M_r += k_r w_{r,t} dt`` (capped at
    ``mu_r R_eff |F_n|``) and applies ``-M_r`` to i, ``+M_r`` to j; cdt applies
    ``mu_r F_n R_eff`` along the tangential part of ``w_r / |w_r|``.

    Sign convention: unlike the two velocities above, ``w_{r,t}`` is a relative spin of i
    with respect to j, so it changes sign when i and j are exchanged (the projection onto
    the tangent plane does not depend on the sign of ``e_n``). It is returned here for
    i = q, j = p, where it equals ``rolling_1``; for a pair that LIGGGHTS stores with
    i = p its own ``w_{r,t}`` (and its ``M_r``) is the negative.
    """
    relative = spin_q - spin_p
    if normal.shape[-1] == 2:
        return relative + 0.0 * normal[..., 0]  # broadcast to the contact shape
    return tangential(relative, normal)[1]


def yade_increments(
    spin_p: FloatArray, spin_q: FloatArray, normal: FloatArray, dt: FloatArray | float,
) -> tuple[FloatArray, FloatArray | None]:
    """YADE incremental relative rotation over one step: bending and twist increments.

    Parameters
    ----------
    spin_p, spin_q : (..., 3) array, or (...) in 2D
        Angular velocities [rad s-1] of YADE's id1 (= p) and id2 (= q).
    normal : (..., d) array
        Unit contact normal, from p (id1) to q (id2).
    dt : float or (...) array
        Time step [s]: YADE's ``O.dt`` for its own per-step increment; any interval for
        the rectangle-rule increment over it.

    Returns
    -------
    bending : (..., 3) array, or (...) in 2D
        ``dt ((w^q - w^p) - ((w^q - w^p) . n) n)`` [rad] (YADE's ``relRotBend``).
    twist : (...) array, or None in 2D
        ``dt (w^q - w^p) . n`` [rad] (YADE's ``relRotTwist`` is this times ``n``).

    Notes
    -----
    Source: YADE ``pkg/dem/CohesiveFrictionalContactLaw.cpp``,
    ``Law2_ScGeom6D_CohFrictPhys_CohesionMoment::go`` with ``useIncrementalForm=True``
    (the fixture's law), and ``ScGeom::getRelAngVel`` (``pkg/dem/ScGeom.cpp``:
    ``angVel2 - angVel1``). In YADE's symbols

    .. math:: \\Delta\\theta_b = \\Delta t\\,(\\omega_{rel} - (\\omega_{rel} \\cdot n) n), \\quad
              \\Delta\\theta_t = \\Delta t\\,(\\omega_{rel} \\cdot n)\\, n, \\quad
              \\omega_{rel} = \\omega_2 - \\omega_1,

    ``n`` from id1 to id2 (``ScGeom::normal``). Each step YADE first transports the
    stored moments with the contact (``ScGeom::rotate``), then adds
    ``-k_r Delta theta_b`` to ``moment_bending`` and ``-k_tw Delta theta_t`` to
    ``moment_twist``; the moment on id2 is ``+(moment_bending + moment_twist)``.
    Sign convention: id1 < id2 for sphere pairs, so id1 = p and these are exactly
    ``dt rolling_1`` and ``dt twisting``. For a pair stored with id1 = q YADE's bending
    increment (and moment) changes sign; its twist component along its own normal does
    not (both the relative spin and the normal flip), though the twist vector does. YADE's non-incremental form (``ScGeom6D::precomputeRotations``,
    from the orientation quaternions) is a total rotation since first contact and is not
    computed here: it needs the orientations, which the fixtures do not keep.
    """
    relative = spin_q - spin_p
    if normal.shape[-1] == 2:
        return dt * (relative + 0.0 * normal[..., 0]), None
    along, bend = tangential(relative, normal)
    dt = np.asarray(dt)
    return dt[..., None] * bend if dt.ndim else dt * bend, dt * along


def trapezoid_increment(
    rate_before: FloatArray, rate_after: FloatArray, interval: FloatArray | float,
) -> FloatArray:
    """Increment of a rate over an interval by the trapezoid rule: ``(a + b) / 2 * dt``.

    Parameters
    ----------
    rate_before, rate_after : (..., d) or (...) array
        The rate at the two ends of the interval.
    interval : float or array
        Interval length [s]; must broadcast against the rates (for vectors give it a
        trailing axis of length 1).

    Returns
    -------
    array
        ``0.5 (rate_before + rate_after) interval``. The sum of YADE's per-step increments
        over the interval tends to this when the rate varies smoothly (error of order
        ``interval^2`` times the rate's second derivative); it is NaN where either end
        is (an inactive contact).
    """
    return 0.5 * (rate_before + rate_after) * interval


__all__ = [
    "effective_radius",
    "lammps_rolling",
    "liggghts_rolling",
    "mercurydpm_rolling",
    "trapezoid_increment",
    "yade_increments",
]
