"""Surfaces of convex particles: ellipsoids and superquadrics, their normals and curvature tensors.

A superquadric as LIGGGHTS defines it (``atom_style superquadric``, Podlozhnyuk et al.
2017), in its body frame, with semi-axes ``a, b, c`` and blockiness ``n1, n2 >= 2``, is
the set ``F(y) <= 1`` of

    F(y) = (|y_1 / a|^n2 + |y_2 / b|^n2)^(n1 / n2) + |y_3 / c|^n1,

and the ellipsoid is ``n1 = n2 = 2``: ``F = (y_1/a)^2 + (y_2/b)^2 + (y_3/c)^2``. At a point
``y`` the outward normal is ``m = grad F / |grad F|`` and the curvature tensor (the shape
operator, Kuhn & Bagi 2005, Section 2.4.3 and Appendix A: "referred to the
three-dimensional basis", rank 2, ``m`` in its null space, positive for convex surfaces) is

    K = P H P / |grad F|,     P = I - m m^T,   H = the Hessian of F.

A sphere of radius R gives ``K = P / R``. The formula is that of the level surface of
``F`` through ``y``: ``F`` is homogeneous (``F(s y) = s^n1 F(y)``), so that surface is the
particle's shape scaled about its centre, through ``y``. On the surface itself it is the
surface's curvature; for a point a little inside (overlapping particles) it is the
curvature of the shrunken particle through the point, the generalisation of the radii
``R L / (R^p + R^q)`` that ``fabric.decompose`` takes for overlapping spheres
(``fabric.kinematics.radii.contact_radii``). The result does not depend on how ``F`` is
scaled (``phi(F)`` gives the same ``K``: ``P`` removes the ``phi'' grad F grad F^T`` part).

Lab frame: with the orientation ``R`` (a unit quaternion (w, x, y, z), scalar first, the
active rotation body -> lab, ``fabric.schema.ORIENTATION_CONVENTION``) a lab offset
``r`` from the centre is ``y = R^T r`` in the body frame, and ``m_lab = R m``,
``K_lab = R K R^T``.

Where the surface is not twice differentiable (on the ``y_3`` axis of a superquadric with
``n1 = 2 < n2``: the curvature there depends on the direction of approach) the curvature
is NaN. Blocky faces have zero curvature along them (``n > 2``: ``K`` of rank below 2 at
a face's centre), which Type 3 rolling between two such faces does not survive
(``fabric.kinematics.rolling_3``: NaN there).
"""

from __future__ import annotations

import numpy as np

from ..errors import ContractError
from .arrays import FloatArray

__all__ = ["implicit_derivatives", "surface_normal", "curvature_tensor", "ellipsoid_support",
           "rotation_matrices"]


def rotation_matrices(orientation: FloatArray) -> FloatArray:
    """Rotation matrices of unit quaternions (w, x, y, z), scalar first, body -> lab.

    Parameters
    ----------
    orientation : (..., 4) array
        Quaternions; normalised here. Non-finite ones give NaN matrices.

    Returns
    -------
    (..., 3, 3) array
        ``R`` with ``x_lab = R x_body``.
    """
    from scipy.spatial.transform import Rotation  # on first use: scipy is not imported with fabric

    q = np.asarray(orientation, dtype=np.float64)
    flat = q.reshape(-1, 4)
    finite = np.isfinite(flat).all(axis=-1) & (np.abs(flat).sum(axis=-1) > 0)
    safe = np.where(finite[:, None], flat, [1.0, 0.0, 0.0, 0.0])
    matrices = Rotation.from_quat(safe, scalar_first=True).as_matrix()
    matrices[~finite] = np.nan
    return matrices.reshape(q.shape[:-1] + (3, 3))


def _check_shape(semi_axes, blockiness) -> None:
    bad = np.asarray(semi_axes) <= 0
    if bad.any():
        raise ContractError(f"semi-axes must be positive: {int(bad.sum())} entries are not (the smallest: "
                            f"{np.nanmin(semi_axes)!r} m)")
    if blockiness is not None:
        bad = np.asarray(blockiness) < 2
        if bad.any():
            raise ContractError(
                f"blockiness n1, n2 must be >= 2 (LIGGGHTS' superquadrics: convex, smooth); {int(bad.sum())} "
                f"entries are below (the smallest: {np.nanmin(blockiness)!r})")


def implicit_derivatives(
    points: FloatArray, semi_axes: FloatArray, blockiness: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The shape function ``F``, its gradient and Hessian at body-frame points.

    Parameters
    ----------
    points : (..., 3) array
        Body-frame positions relative to the particle's centre [m].
    semi_axes : (..., 3) array
        Semi-axes ``a, b, c`` along the body axes [m], positive.
    blockiness : (..., 2) array, optional
        ``n1, n2 >= 2`` (LIGGGHTS' ``blockiness1``, ``blockiness2``); None: an ellipsoid.

    Returns
    -------
    value : (...) array
        ``F(y)`` (1 on the surface, dimensionless).
    gradient : (..., 3) array
        ``grad F`` [m-1].
    hessian : (..., 3, 3) array
        The Hessian of ``F`` [m-2]; NaN where ``F`` is not twice differentiable.
    """
    _check_shape(semi_axes, blockiness)
    y = np.asarray(points, dtype=np.float64)
    axes = np.asarray(semi_axes, dtype=np.float64)
    scaled = y / axes
    if blockiness is None:
        value = (scaled**2).sum(axis=-1)
        gradient = 2.0 * scaled / axes
        hessian = np.broadcast_to(2.0 / axes**2, gradient.shape)[..., None] * np.eye(3)
        return value, gradient, hessian
    n = np.asarray(blockiness, dtype=np.float64)
    n1, n2 = n[..., 0], n[..., 1]
    ratio = n1 / n2
    size = np.abs(scaled)
    sign = np.sign(scaled)
    # In-plane part u = |y1/a|^n2 + |y2/b|^n2 = p1 + p2 and F = u^(n1/n2) + |y3/c|^n1. Written
    # with the shares w_k = p_k / u in [0, 1], every power of u has an exponent >= 0, so
    # that nothing overflows near the y3 axis, where u^(n1/n2 - 2) alone would:
    #   dF/dy_k        = n1 / s_k u^((n1 - 1)/n2) w_k^(1 - 1/n2) sign(y_k)
    #   d2F/dy_k dy_l  = n1 (n1 - n2) / (s_k s_l) u^((n1 - 2)/n2) (w_k w_l)^(1 - 1/n2) sign sign
    #                    + [k = l] n1 (n2 - 1) / s_k^2 u^((n1 - 2)/n2) w_k^(1 - 2/n2)
    # (s = a, b). On the axis itself (u = 0) the limits are 0 for n1 > 2 and the ellipsoid's
    # 2/a^2 for n1 = n2 = 2 (both what w = 0 gives); for n1 = 2 < n2 the Hessian there
    # depends on the direction of approach: NaN.
    pw = size[..., :2] ** n2[..., None]
    u = pw.sum(axis=-1)
    axis = u == 0
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(axis[..., None], 0.0, pw / u[..., None])
    lengths = axes[..., :2]
    n1_, n2_ = n1[..., None], n2[..., None]
    grad_plane = (n1_ / lengths * (u ** ((n1 - 1.0) / n2))[..., None] * share ** (1.0 - 1.0 / n2_)
                  * sign[..., :2])
    level = u ** ((n1 - 2.0) / n2)
    root = share ** (1.0 - 1.0 / n2_) * sign[..., :2] / lengths  # (w_k^(1 - 1/n2) sign / s_k)
    hess_plane = (n1 * (n1 - n2) * level)[..., None, None] * root[..., :, None] * root[..., None, :]
    diagonal = (n1 * (n2 - 1.0) * level)[..., None] * share ** (1.0 - 2.0 / n2_) / lengths**2
    hess_plane = hess_plane + diagonal[..., :, None] * np.eye(2)
    if axis.any():
        rough = axis & (n1 == 2) & (n2 > 2)
        hess_plane = np.where(rough[..., None, None], np.nan, hess_plane)
    value = u**ratio + size[..., 2] ** n1
    grad_3 = n1 * size[..., 2] ** (n1 - 1.0) * sign[..., 2] / axes[..., 2]
    hess_3 = n1 * (n1 - 1.0) * size[..., 2] ** (n1 - 2.0) / axes[..., 2] ** 2
    shape = np.broadcast_shapes(grad_plane.shape[:-1], grad_3.shape)
    gradient = np.empty(shape + (3,))
    gradient[..., :2] = grad_plane
    gradient[..., 2] = grad_3
    hessian = np.zeros(shape + (3, 3))
    hessian[..., :2, :2] = hess_plane
    hessian[..., 2, 2] = hess_3
    return value, gradient, hessian


def _body(points, orientation):
    """Body-frame points and the rotation matrices (None: the identity)."""
    r = np.asarray(points, dtype=np.float64)
    if orientation is None:
        return r, None
    rotation = rotation_matrices(orientation)
    return np.einsum("...ji,...j->...i", rotation, r), rotation


def surface_normal(
    points: FloatArray, semi_axes: FloatArray, blockiness: FloatArray | None = None,
    orientation: FloatArray | None = None,
) -> FloatArray:
    """Outward unit normal of the (scaled) particle surface through each point, lab frame.

    Parameters
    ----------
    points, semi_axes, blockiness, orientation
        As for :func:`curvature_tensor`.

    Returns
    -------
    (..., 3) array
        ``R grad F / |grad F|`` (dimensionless).
    """
    body, rotation = _body(points, orientation)
    _, gradient, _ = implicit_derivatives(body, semi_axes, blockiness)
    normal = gradient / np.linalg.norm(gradient, axis=-1, keepdims=True)
    return normal if rotation is None else np.einsum("...ij,...j->...i", rotation, normal)


def curvature_tensor(
    points: FloatArray, semi_axes: FloatArray, blockiness: FloatArray | None = None,
    orientation: FloatArray | None = None,
) -> FloatArray:
    """Curvature tensor of the (scaled) particle surface through each point, lab frame.

    Parameters
    ----------
    points : (..., 3) array
        Lab-frame offsets from the particle's centre [m] (an arm ``r^p`` to the contact point).
    semi_axes, blockiness
        As for :func:`implicit_derivatives`.
    orientation : (..., 4) array, optional
        Unit quaternion (w, x, y, z), scalar first, body -> lab; None: the identity.

    Returns
    -------
    (..., 3, 3) array
        ``R P H P R^T / |grad F|`` [m-1] (computed as ``P' H' P'`` with the lab-frame
        Hessian ``H' = R H R^T`` and ``P' = R P R^T``): symmetric, tangent to the
        surface (the normal in its null space), positive semi-definite for these convex
        shapes; the ``K^p``, ``K^q`` of Kuhn & Bagi (2005), eq. 44, as ``fabric.decompose``
        takes them (``curvature_p``, ``curvature_q``). Spheres: ``(I - n n) / R``.
    """
    body, rotation = _body(points, orientation)
    _, gradient, hessian = implicit_derivatives(body, semi_axes, blockiness)
    if rotation is not None:  # grad and Hessian of F(R^T x) in the lab frame
        gradient = np.einsum("...ij,...j->...i", rotation, gradient)
        hessian = rotation @ hessian @ np.swapaxes(rotation, -1, -2)
    length = np.linalg.norm(gradient, axis=-1)
    normal = gradient / length[..., None]
    # P H P with P = I - m m^T, written out (stacked 3 x 3 products cost more than these terms)
    turned = np.einsum("...ij,...j->...i", hessian, normal)
    along = (normal * turned).sum(axis=-1)
    outer = normal[..., :, None] * normal[..., None, :]
    curvature = (hessian - normal[..., :, None] * turned[..., None, :] - turned[..., :, None] * normal[..., None, :]
                 + along[..., None, None] * outer) / length[..., None, None]
    return 0.5 * (curvature + np.swapaxes(curvature, -1, -2))  # (exactly symmetric)


def ellipsoid_support(
    normal: FloatArray, semi_axes: FloatArray, orientation: FloatArray | None = None,
) -> FloatArray:
    """The point of an ellipsoid's surface where the outward normal is ``normal`` (the support mapping).

    Parameters
    ----------
    normal : (..., 3) array
        Lab-frame directions (normalised here).
    semi_axes : (..., 3) array
        Semi-axes ``a, b, c`` [m].
    orientation : (..., 4) array, optional
        Unit quaternion (w, x, y, z), scalar first, body -> lab; None: the identity.

    Returns
    -------
    (..., 3) array
        The lab-frame offset from the centre [m]: in the body frame
        ``A^2 m / sqrt(m^T A^2 m)``, ``A = diag(a, b, c)``, ``m = R^T n / |n|``. Superquadrics
        have no closed form (solve ``grad F(y) || m`` numerically).
    """
    _check_shape(semi_axes, None)
    body, rotation = _body(normal, orientation)
    axes2 = np.asarray(semi_axes, dtype=np.float64) ** 2
    body = body / np.linalg.norm(body, axis=-1, keepdims=True)
    point = axes2 * body / np.sqrt((axes2 * body**2).sum(axis=-1, keepdims=True))
    return point if rotation is None else np.einsum("...ij,...j->...i", rotation, point)
