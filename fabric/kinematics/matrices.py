"""The matrix form of Kuhn & Bagi (2005): [T] (eq. 10) and the [A(.)] blocks (appendix A).

A pair's motion is the stacked vector ``m = [v^p; w^p; v^q; w^q]`` (eq. 2-3): 12
entries in 3D, 6 in the plane (``[v^p_x, v^p_y, w^p_z, v^q_x, v^q_y, w^q_z]``, as in
Section 3). Each generalized motion is ``A m`` with a block built here; an observer
motion ``[v^BA; w^BA]`` changes ``m`` by ``T [v^BA; w^BA]``.

These builders are for users who want the matrices in their own formulations, and
for the tests that prove the closed-form kernels (``fabric.kinematics``) equal them.
To compute motions, use the kernels: they are exact and far faster than ``A @ m``.

Every builder takes arrays with the component on the last axis and any leading shape
and returns ``(..., rows, columns)``.
"""

from __future__ import annotations

import numpy as np

from .arrays import FloatArray
from .vectors import dot


def skew(r: FloatArray) -> FloatArray:
    """``[W(r)]`` with ``W(r) v = r x v`` (3D, ``(..., 3, 3)``), or in the plane the
    ``(..., 2, 1)`` column with ``W(r) w = r x (w e_z) = w (r_y, -r_x)``."""
    zero = np.zeros_like(r[..., 0])
    if r.shape[-1] == 2:
        return np.stack((r[..., 1], -r[..., 0]), axis=-1)[..., None]
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    return np.stack(
        (
            np.stack((zero, -z, y), axis=-1),
            np.stack((z, zero, -x), axis=-1),
            np.stack((-y, x, zero), axis=-1),
        ),
        axis=-2,
    )


def _sizes(r: FloatArray) -> tuple[int, int]:
    d = r.shape[-1]
    return d, (3 if d == 3 else 1)  # translation and rotation components


def _blocks(*blocks: FloatArray) -> FloatArray:
    """Concatenate ``(..., rows, c_k)`` blocks along the columns, broadcasting."""
    shape = np.broadcast_shapes(*(b.shape[:-2] for b in blocks))
    return np.concatenate([np.broadcast_to(b, shape + b.shape[-2:]) for b in blocks], axis=-1)


def motion_vector(
    velocity_p: FloatArray, spin_p: FloatArray, velocity_q: FloatArray, spin_q: FloatArray,
) -> FloatArray:
    """Stack the particle motions into ``[v^p; w^p; v^q; w^q]`` (eq. 2-3), ``(..., 12)`` or ``(..., 6)``."""
    if velocity_p.shape[-1] == 2:
        spin_p, spin_q = spin_p[..., None], spin_q[..., None]
    parts = [np.asarray(p) for p in (velocity_p, spin_p, velocity_q, spin_q)]
    shape = np.broadcast_shapes(*(p.shape[:-1] for p in parts))
    return np.concatenate([np.broadcast_to(p, shape + p.shape[-1:]) for p in parts], axis=-1)


def observer_matrix(arm_p: FloatArray, arm_q: FloatArray) -> FloatArray:
    """``[T]`` of eq. 10: how an observer motion ``[v^BA; w^BA]`` changes the pair's motion.

    Observers at the contact see each reference point at ``-r`` (erratum to eq. 7-9),
    so ``T = [[I, W(r^p)], [0, I], [I, W(r^q)], [0, I]]``: ``(..., 12, 6)`` or ``(..., 6, 3)``.
    """
    d, k = _sizes(arm_p)
    shape = np.broadcast_shapes(arm_p.shape[:-1], arm_q.shape[:-1])
    eye_v = np.broadcast_to(np.eye(d), shape + (d, d))
    eye_w = np.broadcast_to(np.eye(k), shape + (k, k))
    zero = np.zeros(shape + (k, d))
    rows_p = _blocks(eye_v, skew(arm_p))
    rows_q = _blocks(eye_v, skew(arm_q))
    spin_rows = _blocks(zero, eye_w)
    return np.concatenate((rows_p, spin_rows, rows_q, spin_rows), axis=-2)


def deformation_matrix(arm_p: FloatArray, arm_q: FloatArray) -> FloatArray:
    """``[A_def]`` (eq. 31, A.16): ``[-I, W(r^p), I, -W(r^q)]``, ``(..., d, 12|6)``."""
    d, _ = _sizes(arm_p)
    eye = np.eye(d)
    return _blocks(-eye, skew(arm_p), eye, -skew(arm_q))


def _relative_spin_matrix(normal: FloatArray) -> FloatArray:
    """The block giving ``w^q - w^p``: ``[0, -I, 0, I]``."""
    d, k = _sizes(normal)
    zero = np.zeros(normal.shape[:-1] + (k, d))
    eye = np.broadcast_to(np.eye(k), normal.shape[:-1] + (k, k))
    return _blocks(zero, -eye, zero, eye)


def rolling_1_matrix(normal: FloatArray) -> FloatArray:
    """``[A_roll,1]`` (eq. 33, A.17): ``[0, -P, 0, P]`` with ``P = I - n n``; ``[0, -1, 0, 1]`` in 2D."""
    relative = _relative_spin_matrix(normal)
    if normal.shape[-1] == 2:
        return relative
    projector = np.eye(3) - normal[..., :, None] * normal[..., None, :]
    return projector @ relative


def twisting_matrix(normal: FloatArray) -> FloatArray:
    """``[A_twist]`` (eq. 34, A.29): ``[0, -n^T, 0, n^T]``, ``(..., 1, 12)``; 3D only."""
    if normal.shape[-1] != 3:
        raise ValueError("twisting exists only in 3D")
    return normal[..., None, :] @ _relative_spin_matrix(normal)


def rigid_matrix(arm_p: FloatArray, arm_q: FloatArray) -> FloatArray:
    """``[A_rigid] = pinv(T)`` (eq. 24, A.10-A.15) in closed form: ``(..., 6, 12)`` or ``(..., 3, 6)``.

    Rows: rigid velocity at the contact point, then rigid spin. Depends on the unit of
    length through ``G = l.l + 4`` (see ``fabric.kinematics.rigid``).
    """
    d, k = _sizes(arm_p)
    branch = arm_p - arm_q
    centre_sum = arm_p + arm_q
    g = dot(branch, branch) + 4.0
    if d == 3:
        spin_block = 2.0 * np.eye(3) + 0.5 * branch[..., :, None] * branch[..., None, :]
        cross_block = skew(branch)
    else:
        spin_block = np.broadcast_to(np.full((1, 1), 2.0), branch.shape[:-1] + (1, 1))
        # (l x dv)_z = l_x dv_y - l_y dv_x
        cross_block = np.stack((-branch[..., 1], branch[..., 0]), axis=-1)[..., None, :]
    spin_rows = _blocks(-cross_block, spin_block, cross_block, spin_block) / g[..., None, None]
    half = np.broadcast_to(0.5 * np.eye(d), branch.shape[:-1] + (d, d))
    zero = np.zeros(branch.shape[:-1] + (d, k))
    # v_rigid = (v^p + v^q)/2 + (w_rigid x s)/2 = ... - W(s) w_rigid / 2
    if d == 3:
        lever = -0.5 * skew(centre_sum)
    else:
        lever = 0.5 * np.stack((-centre_sum[..., 1], centre_sum[..., 0]), axis=-1)[..., None]
    velocity_rows = _blocks(half, zero, half, zero) + lever @ spin_rows
    return np.concatenate((velocity_rows, spin_rows), axis=-2)


def rolling_2_matrix(arm_p: FloatArray, arm_q: FloatArray) -> FloatArray:
    """``[A_roll,2]`` (eq. 43, A.18-A.23): ``(..., d, 12|6)``; rows of NaN where l is parallel to that axis."""
    from .vectors import others_sum

    d, _ = _sizes(arm_p)
    branch = arm_p - arm_q
    perp_length2 = others_sum(branch * branch)
    with np.errstate(all="ignore"):  # a subnormal il^2 overflows: that row does not exist either
        inv = 0.5 / perp_length2
    inv = np.where((perp_length2 > 0) & np.isfinite(inv), inv, np.nan)
    lever_p = others_sum(arm_p * branch) * inv  # (r^p . il) / (2 il^2), A.21-A.23
    lever_q = others_sum(arm_q * branch) * inv
    # (w x l)_i = -(W(l) w)_i
    if d == 3:
        turn = -skew(branch)
    else:
        turn = np.stack((-branch[..., 1], branch[..., 0]), axis=-1)[..., None]
    translation = (lever_p + lever_q)[..., :, None] * np.eye(d)  # [E], A.19
    return _blocks(translation, lever_p[..., :, None] * turn, -translation, lever_q[..., :, None] * turn)


def rolling_3_matrix(
    arm_p: FloatArray, arm_q: FloatArray, normal: FloatArray, curvature_p: FloatArray,
    curvature_q: FloatArray,
) -> FloatArray:
    """``[A_roll,3]`` (eq. 46, A.28) in the symmetric form: ``(..., d, 12|6)``.

    ``H [(v_roll1 x n) + (K^q - K^p) P v_def / 2]`` with ``H = pinv(K^p + K^q)``;
    curvatures are ``(..., d, d)`` tensors (for spheres ``(I - n n)/R``).
    """
    from .rolling_3 import tangent_pinv

    d, _ = _sizes(normal)
    pinv, _ = tangent_pinv(curvature_p + curvature_q, normal)
    projector = np.eye(d) - normal[..., :, None] * normal[..., None, :]
    if d == 3:
        turn = -skew(normal) @ rolling_1_matrix(normal)  # v_roll1 x n = -n x v_roll1
    else:
        turn = np.stack((-normal[..., 1], normal[..., 0]), axis=-1)[..., None] @ rolling_1_matrix(normal)
    spread = 0.5 * (curvature_q - curvature_p) @ projector @ deformation_matrix(arm_p, arm_q)
    return pinv @ (turn + spread)


def sphere_curvature(normal: FloatArray, radius: FloatArray | float) -> FloatArray:
    """Curvature tensor of a sphere (disk) at the contact, ``(I - n n) / R`` [m-1], ``(..., d, d)``."""
    d = normal.shape[-1]
    projector = np.eye(d) - normal[..., :, None] * normal[..., None, :]
    return projector / np.asarray(radius)[..., None, None]
