"""Type 3 rolling: Kuhn & Bagi (2005), eq. 44-46 and appendix A.24-A.28.

Type 3 rolling is "the average of the rates at which the two points of contact move
across the two rolling surfaces". Let ``u_p`` and ``u_q`` be those rates (the contact
point's velocity minus the material velocity of each body there). Rigid-contact
kinematics (Montana 1988) give

    u_p - u_q = v_t                      (the sliding rate, eq. 45)
    K^p u_p + K^q u_q = v_roll1 x n      (the normal turns with both bodies)

with the curvature tensors ``K`` positive for convex surfaces (spheres: ``K = (I - n n)/R``).
With ``H = pinv(K^p + K^q)`` the average is

    v_roll3 = (u_p + u_q) / 2 = H (v_roll1 x n) + H (K^q - K^p) v_t / 2.

Eq. 44 in its reconstructed form, ``H (v_roll1 x n + K^q v_t) - v_t / 2``, is the same
wherever ``K^p + K^q`` has rank 2 on the tangent plane; the symmetric form used here
is in addition exactly invariant when p and q are relabelled (as the average of two
rates must be). Where ``K^p + K^q`` has rank below 2 (two flat faces, parallel
cylinders) Type 3 rolling does not exist: those equal forms then disagree, so the
result is NaN there, not a number.

Spheres and disks use the radii (curvature ``1/R``, 0 for a flat wall with ``R = inf``)
and never build a tensor.
"""

from __future__ import annotations

import numpy as np

from .arrays import FloatArray
from .vectors import cross

#: Relative size of the smaller tangential eigenvalue of K^p + K^q below which the
#: sum counts as rank-deficient and Type 3 rolling is NaN.
RANK_TOLERANCE = 64 * np.finfo(np.float64).eps


def _roll_cross_normal(rolling_1: FloatArray, normal: FloatArray) -> FloatArray:
    """``v_roll1 x n``; in 2D ``v_roll1`` is the scalar z rate and ``w e_z x n = w (-n_y, n_x)``."""
    if normal.shape[-1] == 3:
        return cross(rolling_1, normal)
    return np.stack((-rolling_1 * normal[..., 1], rolling_1 * normal[..., 0]), axis=-1)


def rolling_3_spheres(
    rolling_1: FloatArray, sliding: FloatArray, normal: FloatArray, radius_p: FloatArray,
    radius_q: FloatArray,
) -> FloatArray:
    """Type 3 rolling between spheres (3D) or disks (2D), eq. 44 with ``K = (I - n n)/R``.

    Parameters
    ----------
    rolling_1 : (..., 3) array, or (...) in 2D
        Type 1 rolling rate [rad s-1] (``fabric.kinematics.rolling_1``).
    sliding : (..., d) array
        Sliding rate, the tangential deformation [m s-1].
    normal : (..., d) array
        Unit contact normal, outward from p.
    radius_p, radius_q : (...) array
        Radii of curvature at the contact [m]; ``inf`` for a flat surface (a wall).

    Returns
    -------
    (..., d) array
        ``(v_roll1 x n + (1/R^q - 1/R^p) v_t / 2) / (1/R^p + 1/R^q)`` [m s-1]; NaN where
        both surfaces are flat.

    Notes
    -----
    For overlapping spheres, pass the radii of the two spheres that touch at the
    tracked contact point (see ``fabric.contacts``): with the point dividing the
    centre distance in the ratio R^p : R^q these are ``R L / (R^p + R^q)``.
    """
    with np.errstate(divide="ignore"):
        curv_p = 1.0 / np.asarray(radius_p)
        curv_q = 1.0 / np.asarray(radius_q)
    total = curv_p + curv_q
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = np.where(total > 0, 1.0 / total, np.nan)
    turn = _roll_cross_normal(rolling_1, normal)
    return inverse[..., None] * (turn + (0.5 * (curv_q - curv_p))[..., None] * sliding)


def tangent_pinv(curvature_sum: FloatArray, normal: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Pseudo-inverse of a curvature sum on the tangent plane, in closed form.

    Parameters
    ----------
    curvature_sum : (..., d, d) array
        ``K^p + K^q`` in the global basis [m-1]; projected onto the tangent plane
        ``P M P`` (``P = I - n n``) first, so a tensor with a small normal part is accepted.
    normal : (..., d) array
        Unit contact normal.

    Returns
    -------
    pinv : (..., d, d) array
        ``pinv(P M P)`` [m]; NaN where the tangential part has rank below d - 1.
    condition : (...) array
        Ratio of the larger to the smaller tangential eigenvalue (inf where singular).

    Notes
    -----
    On the tangent plane a symmetric M has eigenvalues ``a, b`` with ``a + b = tr M``
    and ``a b = ((tr M)^2 - tr(M^2)) / 2``; Cayley-Hamilton then gives
    ``pinv(M) = (tr(M) P - M) / (a b)`` in 3D and ``P / tr M`` in 2D, with no
    per-contact eigen-solver or inversion.
    """
    d = normal.shape[-1]
    projector = np.eye(d) - normal[..., :, None] * normal[..., None, :]
    sym = 0.5 * (curvature_sum + np.swapaxes(curvature_sum, -1, -2))
    tangent = projector @ sym @ projector
    trace = np.trace(tangent, axis1=-2, axis2=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        if d == 2:
            product = trace
            pinv = projector / trace[..., None, None]
            condition = np.where(trace != 0, 1.0, np.inf)
            singular = ~(np.abs(trace) > 0)
        else:
            product = 0.5 * (trace**2 - np.einsum("...ij,...ji->...", tangent, tangent))
            pinv = (trace[..., None, None] * projector - tangent) / product[..., None, None]
            spread = np.sqrt(np.maximum(trace**2 - 4.0 * product, 0.0))
            larger = 0.5 * (np.abs(trace) + spread)
            smaller = np.abs(product) / larger
            condition = larger / smaller
            singular = ~(smaller > RANK_TOLERANCE * larger)
    pinv = np.where(singular[..., None, None], np.nan, pinv)
    condition = np.where(singular, np.inf, condition)
    return pinv, condition


def rolling_3(
    rolling_1: FloatArray, sliding: FloatArray, normal: FloatArray, curvature_p: FloatArray,
    curvature_q: FloatArray,
) -> FloatArray:
    """Type 3 rolling for smooth bodies of any shape, eq. 44 (symmetric form).

    Parameters
    ----------
    rolling_1 : (..., 3) array, or (...) in 2D
        Type 1 rolling rate [rad s-1].
    sliding : (..., d) array
        Sliding rate [m s-1].
    normal : (..., d) array
        Unit contact normal, outward from p.
    curvature_p, curvature_q : (..., d, d) array
        Curvature tensors of the two surfaces at the contact in the global basis
        [m-1], positive for convex surfaces, with n in their null space.

    Returns
    -------
    (..., d) array
        ``H (v_roll1 x n) + H (K^q - K^p) v_t / 2`` [m s-1] with ``H = pinv(K^p + K^q)``;
        NaN where ``K^p + K^q`` is rank-deficient on the tangent plane.
    """
    pinv, _ = tangent_pinv(curvature_p + curvature_q, normal)
    turn = _roll_cross_normal(rolling_1, normal)
    spread = 0.5 * np.einsum("...ij,...j->...i", curvature_q - curvature_p, sliding)
    return np.einsum("...ij,...j->...i", pinv, turn + spread)
