"""Small vector helpers for arrays with the component on the last axis.

Every function here takes plain arrays of shape ``(..., 3)`` (3D) or ``(..., 2)``
(2D, vectors in the x-y plane) and broadcasts over the leading axes. In 2D a
rotation rate is a scalar (the z component), shape ``(...)``.

Written out by components rather than with :func:`numpy.cross`, which builds the
full 3-vector through several temporaries and is several times slower on large
arrays.
"""

from __future__ import annotations

import numpy as np

from .arrays import FloatArray


def dot(a: FloatArray, b: FloatArray) -> FloatArray:
    """Inner product over the last axis: ``(..., d), (..., d) -> (...)``."""
    out = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        out = out + a[..., k] * b[..., k]
    return out


def norm(a: FloatArray) -> FloatArray:
    """Euclidean length over the last axis, ``sqrt(a . a)``: ``(..., d) -> (...)``.

    The one norm of the package: NaN in any component gives NaN (the
    ``fabric.analyses`` wrappers keep that, ``skipna=False``); the sum in component
    order, so that every caller gets the same bits.
    """
    return np.sqrt(dot(a, a))


def others_sum(product: FloatArray) -> FloatArray:
    """For each component i, the sum over the other components ``j != i``: ``(..., d) -> (..., d)``.

    Applied to ``l * l`` it gives each axis's squared distance of ``l`` from it (Type 2
    rolling, eq. 43; its matrix form A.21-A.23 and its conditioning).
    """
    if product.shape[-1] == 2:
        return product[..., ::-1]
    p0, p1, p2 = product[..., 0], product[..., 1], product[..., 2]
    return np.stack((p1 + p2, p0 + p2, p0 + p1), axis=-1)


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product of 3-vectors: ``(..., 3), (..., 3) -> (..., 3)``."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def spin_cross(spin: FloatArray, r: FloatArray) -> FloatArray:
    """``w x r`` for any dimension.

    3D: ``spin`` is ``(..., 3)``. 2D: ``spin`` is the scalar z rate ``(...)`` and
    ``w e_z x r = w (-r_y, r_x)``.
    """
    if r.shape[-1] == 3:
        return cross(spin, r)
    return np.stack((-spin * r[..., 1], spin * r[..., 0]), axis=-1)


def cross_z(a: FloatArray, b: FloatArray) -> FloatArray:
    """z component of ``a x b`` for in-plane vectors: ``(..., 2), (..., 2) -> (...)``."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def tangential(vector: FloatArray, normal: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Split ``vector`` into its normal component and its tangential part.

    Returns ``(vector . n, vector - (vector . n) n)`` for a unit ``normal``.
    """
    along = dot(vector, normal)
    return along, vector - along[..., None] * normal


def is_planar(arm: FloatArray) -> bool:
    """True for 2D data (two components on the last axis), False for 3D; else error."""
    d = arm.shape[-1]
    if d not in (2, 3):
        raise ValueError(f"vectors must have 2 or 3 components on the last axis, got {d}")
    return d == 2
