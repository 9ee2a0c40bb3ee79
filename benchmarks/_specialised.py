"""Today's specialised kernels, kept for comparison: one closure per motion set.

Until issue 13, ``fabric.kinematics.fused`` compiled one kernel per set of motions,
the flags of the motions not asked for being closure constants (their branches removed
at compile time). numba cannot keep those closures in its disk cache, so every process
compiled them again. ``benchmarks/first_call.py`` and ``tests/test_kernel_cache.py``
compare the module-level kernels (the motion set a runtime argument) with these, for
speed and bit for bit. The code is the package's at commit 028d990, unchanged.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from fabric.kinematics.fused import OUTPUTS, JIT_OPTIONS, is_scalar, sphere_factors, type2_component


def _make_3d(flags, normalize, parallel):
    """Compile the 3D kernel for one set of flags: off branches are removed at compile time."""
    f_rigid_v, f_rigid_s, f_def, f_nd, f_sl, f_r1, f_tw, f_r2, f_r3 = flags
    need_def = f_def or f_nd or f_sl or f_r3
    need_spin = f_r1 or f_tw or f_r3

    def kernel(normal, arm_p, arm_q, vel_p, spin_p, vel_q, spin_q, rad_p, rad_q, active, tolerance,
               o_rv, o_rs, o_def, o_nd, o_sl, o_r1, o_tw, o_r2, o_r3):
        bad_normals = 0
        nan_active = 0
        for c in numba.prange(normal.shape[0]):
            nx, ny, nz = normal[c, 0], normal[c, 1], normal[c, 2]
            # Value checks in the same pass: |n|^2 - 1 ~ 2 (|n| - 1); NaN anywhere in an
            # active contact's inputs makes the probe NaN.
            if abs(nx * nx + ny * ny + nz * nz - 1.0) > 2.0 * tolerance:
                bad_normals += 1
            if active[c]:
                probe = (nx + ny + nz + arm_p[c, 0] + arm_p[c, 1] + arm_p[c, 2] + arm_q[c, 0] + arm_q[c, 1]
                         + arm_q[c, 2] + vel_p[c, 0] + vel_p[c, 1] + vel_p[c, 2] + vel_q[c, 0] + vel_q[c, 1]
                         + vel_q[c, 2] + spin_p[c, 0] + spin_p[c, 1] + spin_p[c, 2] + spin_q[c, 0]
                         + spin_q[c, 1] + spin_q[c, 2] + rad_p[c] + rad_q[c])
                if probe != probe:
                    nan_active += 1
            if normalize:
                norm = math.sqrt(nx * nx + ny * ny + nz * nz)
                nx, ny, nz = nx / norm, ny / norm, nz / norm
            px, py, pz = arm_p[c, 0], arm_p[c, 1], arm_p[c, 2]
            qx, qy, qz = arm_q[c, 0], arm_q[c, 1], arm_q[c, 2]
            ax, ay, az = spin_p[c, 0], spin_p[c, 1], spin_p[c, 2]
            bx, by, bz = spin_q[c, 0], spin_q[c, 1], spin_q[c, 2]
            vpx, vpy, vpz = vel_p[c, 0], vel_p[c, 1], vel_p[c, 2]
            vqx, vqy, vqz = vel_q[c, 0], vel_q[c, 1], vel_q[c, 2]
            lx, ly, lz = px - qx, py - qy, pz - qz  # branch l = r^p - r^q
            dvx, dvy, dvz = vqx - vpx, vqy - vpy, vqz - vpz
            if f_rigid_v or f_rigid_s:
                sx, sy, sz = px + qx, py + qy, pz + qz
                inv_g = 1.0 / (lx * lx + ly * ly + lz * lz + 4.0)  # one division, three products
                wx, wy, wz = ax + bx, ay + by, az + bz
                half_lw = 0.5 * (lx * wx + ly * wy + lz * wz)
                rsx = (2.0 * wx + half_lw * lx + (ly * dvz - lz * dvy)) * inv_g
                rsy = (2.0 * wy + half_lw * ly + (lz * dvx - lx * dvz)) * inv_g
                rsz = (2.0 * wz + half_lw * lz + (lx * dvy - ly * dvx)) * inv_g
                if f_rigid_s:
                    o_rs[c, 0], o_rs[c, 1], o_rs[c, 2] = rsx, rsy, rsz
                if f_rigid_v:
                    # w_rigid x s term by term (see fabric.kinematics.rigid)
                    tx, ty, tz = ly * dvz - lz * dvy, lz * dvx - lx * dvz, lx * dvy - ly * dvx
                    lsx, lsy, lsz = ly * sz - lz * sy, lz * sx - lx * sz, lx * sy - ly * sx
                    o_rv[c, 0] = 0.5 * (vpx + vqx) + 0.5 * inv_g * (
                        2.0 * (wy * sz - wz * sy) + half_lw * lsx + (ty * sz - tz * sy))
                    o_rv[c, 1] = 0.5 * (vpy + vqy) + 0.5 * inv_g * (
                        2.0 * (wz * sx - wx * sz) + half_lw * lsy + (tz * sx - tx * sz))
                    o_rv[c, 2] = 0.5 * (vpz + vqz) + 0.5 * inv_g * (
                        2.0 * (wx * sy - wy * sx) + half_lw * lsz + (tx * sy - ty * sx))
            if need_def:
                # v_def = (v^q + w^q x r^q) - (v^p + w^p x r^p), eq. 30
                ddx = (vqx + (by * qz - bz * qy)) - (vpx + (ay * pz - az * py))
                ddy = (vqy + (bz * qx - bx * qz)) - (vpy + (az * px - ax * pz))
                ddz = (vqz + (bx * qy - by * qx)) - (vpz + (ax * py - ay * px))
                dn = ddx * nx + ddy * ny + ddz * nz
                slx, sly, slz = ddx - dn * nx, ddy - dn * ny, ddz - dn * nz
                if f_def:
                    o_def[c, 0], o_def[c, 1], o_def[c, 2] = ddx, ddy, ddz
                if f_nd:
                    o_nd[c] = dn
                if f_sl:
                    o_sl[c, 0], o_sl[c, 1], o_sl[c, 2] = slx, sly, slz
            if need_spin:
                rwx, rwy, rwz = bx - ax, by - ay, bz - az
                tw = rwx * nx + rwy * ny + rwz * nz
                r1x, r1y, r1z = rwx - tw * nx, rwy - tw * ny, rwz - tw * nz
                if f_tw:
                    o_tw[c] = tw
                if f_r1:
                    o_r1[c, 0], o_r1[c, 1], o_r1[c, 2] = r1x, r1y, r1z
                if f_r3:
                    inv, inv_spread = sphere_factors(rad_p[c], rad_q[c])
                    # (v_roll1 x n + (k^q - k^p) v_t / 2) / (k^p + k^q), eq. 44
                    o_r3[c, 0] = inv * (r1y * nz - r1z * ny) + inv_spread * slx
                    o_r3[c, 1] = inv * (r1z * nx - r1x * nz) + inv_spread * sly
                    o_r3[c, 2] = inv * (r1x * ny - r1y * nx) + inv_spread * slz
            if f_r2:
                # (w x l) for each particle, and per-axis projections on the plane normal to e_i
                apx, apy, apz = ay * lz - az * ly, az * lx - ax * lz, ax * ly - ay * lx
                aqx, aqy, aqz = by * lz - bz * ly, bz * lx - bx * lz, bx * ly - by * lx
                xx, yy, zz = lx * lx, ly * ly, lz * lz
                ppx, ppy, ppz = px * lx, py * ly, pz * lz
                qqx, qqy, qqz = qx * lx, qy * ly, qz * lz
                o_r2[c, 0] = type2_component(yy + zz, ppy + ppz, qqy + qqz, apx, aqx, dvx)
                o_r2[c, 1] = type2_component(xx + zz, ppx + ppz, qqx + qqz, apy, aqy, dvy)
                o_r2[c, 2] = type2_component(xx + yy, ppx + ppy, qqx + qqy, apz, aqz, dvz)


        return bad_normals, nan_active

    return numba.njit(parallel=parallel, **JIT_OPTIONS)(kernel)


def _make_2d(flags, normalize, parallel):
    """Compile the 2D kernel for one set of flags (twisting does not exist in the plane)."""
    f_rigid_v, f_rigid_s, f_def, f_nd, f_sl, f_r1, _, f_r2, f_r3 = flags
    need_def = f_def or f_nd or f_sl or f_r3

    def kernel(normal, arm_p, arm_q, vel_p, spin_p, vel_q, spin_q, rad_p, rad_q, active, tolerance,
               o_rv, o_rs, o_def, o_nd, o_sl, o_r1, o_tw, o_r2, o_r3):
        bad_normals = 0
        nan_active = 0
        for c in numba.prange(normal.shape[0]):
            nx, ny = normal[c, 0], normal[c, 1]
            if abs(nx * nx + ny * ny - 1.0) > 2.0 * tolerance:
                bad_normals += 1
            if active[c]:
                probe = (nx + ny + arm_p[c, 0] + arm_p[c, 1] + arm_q[c, 0] + arm_q[c, 1] + vel_p[c, 0]
                         + vel_p[c, 1] + vel_q[c, 0] + vel_q[c, 1] + spin_p[c] + spin_q[c] + rad_p[c] + rad_q[c])
                if probe != probe:
                    nan_active += 1
            if normalize:
                norm = math.sqrt(nx * nx + ny * ny)
                nx, ny = nx / norm, ny / norm
            px, py = arm_p[c, 0], arm_p[c, 1]
            qx, qy = arm_q[c, 0], arm_q[c, 1]
            a, b = spin_p[c], spin_q[c]
            vpx, vpy = vel_p[c, 0], vel_p[c, 1]
            vqx, vqy = vel_q[c, 0], vel_q[c, 1]
            lx, ly = px - qx, py - qy
            dvx, dvy = vqx - vpx, vqy - vpy
            if f_rigid_v or f_rigid_s:
                g = lx * lx + ly * ly + 4.0
                rs = (2.0 * (a + b) + (lx * dvy - ly * dvx)) / g
                if f_rigid_s:
                    o_rs[c] = rs
                if f_rigid_v:
                    sx, sy = px + qx, py + qy
                    o_rv[c, 0] = 0.5 * (vpx + vqx) + 0.5 * (-rs * sy)
                    o_rv[c, 1] = 0.5 * (vpy + vqy) + 0.5 * (rs * sx)
            if need_def:
                ddx = (vqx - b * qy) - (vpx - a * py)
                ddy = (vqy + b * qx) - (vpy + a * px)
                dn = ddx * nx + ddy * ny
                slx, sly = ddx - dn * nx, ddy - dn * ny
                if f_def:
                    o_def[c, 0], o_def[c, 1] = ddx, ddy
                if f_nd:
                    o_nd[c] = dn
                if f_sl:
                    o_sl[c, 0], o_sl[c, 1] = slx, sly
            r1 = b - a
            if f_r1:
                o_r1[c] = r1
            if f_r3:
                inv, inv_spread = sphere_factors(rad_p[c], rad_q[c])
                o_r3[c, 0] = inv * (-r1 * ny) + inv_spread * slx
                o_r3[c, 1] = inv * (r1 * nx) + inv_spread * sly
            if f_r2:
                # w e_z x l = w (-l_y, l_x)
                o_r2[c, 0] = type2_component(ly * ly, py * ly, qy * ly, -a * ly, -b * ly, dvx)
                o_r2[c, 1] = type2_component(lx * lx, px * lx, qx * lx, a * lx, b * lx, dvy)


        return bad_normals, nan_active

    return numba.njit(parallel=parallel, **JIT_OPTIONS)(kernel)


@functools.lru_cache(maxsize=None)
def kernel(d: int, flags: tuple, normalize: bool, parallel: bool):
    """The compiled kernel for a dimension, a tuple of output flags (order of
    :data:`OUTPUTS`), normalization and threading; compiled once per process."""
    return (_make_3d if d == 3 else _make_2d)(flags, normalize, parallel)


def decompose_spheres(inputs: dict, motions, *, normalize=False, parallel=True, dtype=np.float64):
    """The old :func:`fabric.kinematics.fused.decompose_spheres` for inputs that are all
    given, contiguous ``(N, d)`` / ``(N,)`` arrays of ``dtype``; no value checks."""
    d = inputs["normal"].shape[-1]
    names = ("normal", "arm_p", "arm_q", "velocity_p", "spin_p", "velocity_q", "spin_q", "radius_p", "radius_q")
    size = inputs["normal"].shape[0]
    wanted = set(motions)
    flags = tuple(name in wanted for name in OUTPUTS)
    outs = []
    for name in OUTPUTS:
        shape = (size,) if is_scalar(name, d) else (size, d)
        outs.append(np.empty(shape if name in wanted else (1,) * len(shape), dtype))
    mask = np.broadcast_to(np.zeros(1, bool), (size,))
    kernel(d, flags, bool(normalize), bool(parallel))(*(inputs[k] for k in names), mask, np.inf, *outs)
    return {name: out for name, out in zip(OUTPUTS, outs) if name in wanted}
