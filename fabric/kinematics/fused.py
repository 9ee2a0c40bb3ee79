"""Fused, compiled kernels: every requested motion in one pass over the contacts.

The numpy kernels in this package are the reference: short, array-at-a-time, and
exact. They make many passes over memory with temporaries, which leaves the full
decomposition several times below the machine's streaming bound. These numba kernels
read each contact's inputs once, compute what was asked for in registers, and write
each output once. They compute the same formulas as the reference kernels (same
groupings, so results agree to a few ulp) for spheres and disks; general curvature
tensors use the numpy path.

One module-level loop per dimension takes the set of motions as a runtime argument (a
tuple of flags, order of :data:`OUTPUTS`); an output whose flag is off is never touched.
The branches cost more than their tests: LLVM cannot schedule across them, and the loop
runs at 0.5-0.8x of one compiled with the flags as constants. So the common motion sets
(:data:`SPECIALISED`: every motion, ``sliding``, ``rolling_3`` with ``sliding``) have a
loop of their own, the same code inlined with the flags and ``normalize=False`` as
constants; any other set, or ``normalize=True``, runs the runtime-flag loop. Every
version gives the same bits for a motion whatever else is asked for (the intermediate
values two motion families share are computed apart from both, so that LLVM fuses the
same multiply-adds everywhere), and the same bits as the closure kernels they replace
(as compiled without ``prange``, for dask input).
Inputs are flattened to ``(N, d)`` vectors and ``(N,)`` scalars; threads run the one
compiled loop on parts of the contacts.

Checks. The 3D loop screens the contract's value rules (``fabric.checks``) in its own pass
over the inputs: it counts the contacts with inf in a vector, a radius not positive, a
normal off unit length by more than ``tolerance`` (the rule's measure,
``fabric.value_counts.unit_error``) or, with ``normalize``, zero, and the active contacts
with NaN or inf in an input. ``fabric.decompose`` gives it half the rule's tolerance (the
two passes' last bits may differ) and runs the exact pass, which words the error and
counts NaN per variable, only where a contact is flagged. The 2D loop counts only normals
with ``| |n|^2 - 1 | > 2 tolerance`` and active contacts with NaN: the same screen there
changed the last bits of Type 2 rolling (LLVM fused its multiply-adds otherwise), so
``decompose`` runs the exact pass first in 2D (:data:`SCREENED`).

Compilation. Each loop has one explicit signature per dtype (float64, float32) whose
inputs are C-contiguous arrays, read-only or not (inputs a motion set does not need are
``np.zeros``, whose pages the system maps only when read), so every input shares one
compiled version. Versions are compiled on first use with ``cache=True``: numba keeps
them on disk (in ``__pycache__`` beside this module when that is writable, as in a
virtual environment; otherwise in the user's cache directory, or in ``NUMBA_CACHE_DIR``
when set; a specialisation's constants are part of its cache key), so a new process
loads them instead of compiling. :func:`warm` compiles (or loads) every version.
"""

from __future__ import annotations

import concurrent.futures
import functools
import math
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numba
from numba import types
import numpy as np
from numpy.typing import DTypeLike, NDArray

from . import compiled
from ..value_counts import unit_error  # (the rule's one definition, shared with the exact pass)
from .arrays import FloatArray
from ..schema import core_dims  # (a table of plain data: no import beyond the standard library)

#: Order of the kernels' inputs.
_INPUTS = ("normal", "arm_p", "arm_q", "velocity_p", "spin_p", "velocity_q", "spin_q", "radius_p", "radius_q")

#: Order of the flags and of the outputs.
OUTPUTS = (
    "rigid_velocity",
    "rigid_spin",
    "deformation",
    "normal_deformation",
    "sliding",
    "rolling_1",
    "twisting",
    "rolling_2",
    "rolling_3",
)


def _sphere_factors_py(radius_p, radius_q):
    """``1 / (k^p + k^q)`` and ``(k^q - k^p) / (2 (k^p + k^q))`` for curvatures ``k = 1/R``:
    with one division, ``R^p R^q / (R^p + R^q)`` and ``(R^p - R^q) / (2 (R^p + R^q))``; a
    flat wall (``R = inf``) takes the curvature form, two flat faces give NaN."""
    if radius_p < math.inf and radius_q < math.inf:
        h = 1.0 / (radius_p + radius_q)
        return radius_p * radius_q * h, 0.5 * (radius_p - radius_q) * h
    kp, kq = 1.0 / radius_p, 1.0 / radius_q
    total = kp + kq
    inv = 1.0 / total if total > 0 else math.nan
    return inv, 0.5 * (kq - kp) * inv


def _type2_py(perp2, lever_p, lever_q, turn_p, turn_q, dv):
    """One Type 2 component, eq. 43 (see ``fabric.kinematics.rolling_2``)."""
    if perp2 > 0:
        return (lever_p * (turn_p - dv) + lever_q * (turn_q - dv)) / (2.0 * perp2)
    return math.nan


#: numpy's error model: x/0 gives inf/nan (inactive contacts), not an exception.
#: "contract" lets LLVM fuse multiply-adds (a few ulp from the numpy reference, and
#: about 1.3x faster); no other fast-math flag, so NaN and inf keep their meaning.
JIT_OPTIONS: dict[str, Any] = dict(nogil=True, error_model="numpy", fastmath={"contract"})
type2_component = numba.njit(inline="always", **JIT_OPTIONS)(_type2_py)
sphere_factors = numba.njit(inline="always", **JIT_OPTIONS)(_sphere_factors_py)


def _inf_3_py(a, c):
    return abs(a[c, 0]) == math.inf or abs(a[c, 1]) == math.inf or abs(a[c, 2]) == math.inf


_inf_3 = numba.njit(inline="always", **JIT_OPTIONS)(_inf_3_py)


# The loops: one per dimension. Threads split the contacts between calls of this one
# compiled loop (it releases the GIL), rather than a numba ``prange`` version: that is
# compiled apart, and LLVM fuses multiply-adds differently there, which changed the last
# bit of some results between numpy and dask input.
def _loop_3d(normal, arm_p, arm_q, vel_p, spin_p, vel_q, spin_q, rad_p, rad_q, active, tolerance,
             normalize, flags, o_rv, o_rs, o_def, o_nd, o_sl, o_r1, o_tw, o_r2, o_r3):
    f_rigid_v, f_rigid_s, f_def, f_nd, f_sl, f_r1, f_tw, f_r2, f_r3 = flags
    need_def = f_def or f_nd or f_sl or f_r3
    need_spin = f_r1 or f_tw or f_r3
    need_normal = f_nd or f_sl or f_r1 or f_tw or f_r3
    screened = 0
    nan_active = 0
    for c in range(normal.shape[0]):
        nx, ny, nz = normal[c, 0], normal[c, 1], normal[c, 2]
        # The contract's value rules screened in the same pass (module docstring, "Checks"):
        # inf, or NaN where active, among the vectors; radii not positive, NaN where active;
        # normals off unit length. (Inputs a motion set does not read are zeros.)
        total = (nx + ny + nz + arm_p[c, 0] + arm_p[c, 1] + arm_p[c, 2] + arm_q[c, 0] + arm_q[c, 1]
                 + arm_q[c, 2] + vel_p[c, 0] + vel_p[c, 1] + vel_p[c, 2] + vel_q[c, 0] + vel_q[c, 1]
                 + vel_q[c, 2] + spin_p[c, 0] + spin_p[c, 1] + spin_p[c, 2] + spin_q[c, 0]
                 + spin_q[c, 1] + spin_q[c, 2])
        if total - total != 0.0:  # (NaN: some component is NaN or inf)
            if active[c]:
                nan_active += 1
            elif (_inf_3(normal, c) or _inf_3(arm_p, c) or _inf_3(arm_q, c) or _inf_3(vel_p, c)
                  or _inf_3(vel_q, c) or _inf_3(spin_p, c) or _inf_3(spin_q, c)):
                screened += 1
        if f_r3:
            if rad_p[c] <= 0.0 or rad_q[c] <= 0.0:
                screened += 1
            elif active[c] and (rad_p[c] != rad_p[c] or rad_q[c] != rad_q[c]):
                nan_active += 1
        if need_normal:
            if unit_error(nx * nx + ny * ny + nz * nz) > tolerance:  # (False for NaN)
                screened += 1
        if normalize:
            norm = math.sqrt(nx * nx + ny * ny + nz * nz)
            if norm == 0.0 and need_normal:  # (a zero normal cannot be renormalized)
                screened += 1
            nx, ny, nz = nx / norm, ny / norm, nz / norm
        px, py, pz = arm_p[c, 0], arm_p[c, 1], arm_p[c, 2]
        qx, qy, qz = arm_q[c, 0], arm_q[c, 1], arm_q[c, 2]
        ax, ay, az = spin_p[c, 0], spin_p[c, 1], spin_p[c, 2]
        bx, by, bz = spin_q[c, 0], spin_q[c, 1], spin_q[c, 2]
        vpx, vpy, vpz = vel_p[c, 0], vel_p[c, 1], vel_p[c, 2]
        vqx, vqy, vqz = vel_q[c, 0], vel_q[c, 1], vel_q[c, 2]
        lx, ly, lz = px - qx, py - qy, pz - qz  # branch l = r^p - r^q
        dvx, dvy, dvz = vqx - vpx, vqy - vpy, vqz - vpz
        if f_rigid_v or f_rigid_s or f_r2:
            # Shared by the rigid motion and Type 2 rolling, computed apart from both so that
            # LLVM fuses the same multiply-adds whichever of them is asked for (bit for bit
            # the same values in every compiled version: tests/test_kernel_cache.py)
            xx, yy, zz = lx * lx, ly * ly, lz * lz
        if f_rigid_v or f_rigid_s:
            sx, sy, sz = px + qx, py + qy, pz + qz
            inv_g = 1.0 / (xx + yy + zz + 4.0)  # one division, three products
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
            ppx, ppy, ppz = px * lx, py * ly, pz * lz
            qqx, qqy, qqz = qx * lx, qy * ly, qz * lz
            o_r2[c, 0] = type2_component(yy + zz, ppy + ppz, qqy + qqz, apx, aqx, dvx)
            o_r2[c, 1] = type2_component(xx + zz, ppx + ppz, qqx + qqz, apy, aqy, dvy)
            o_r2[c, 2] = type2_component(xx + yy, ppx + ppy, qqx + qqy, apz, aqz, dvz)
    return screened, nan_active


def _loop_2d(normal, arm_p, arm_q, vel_p, spin_p, vel_q, spin_q, rad_p, rad_q, active, tolerance,
             normalize, flags, o_rv, o_rs, o_def, o_nd, o_sl, o_r1, o_tw, o_r2, o_r3):
    f_rigid_v, f_rigid_s, f_def, f_nd, f_sl, f_r1, _, f_r2, f_r3 = flags
    need_def = f_def or f_nd or f_sl or f_r3
    bad_normals = 0
    nan_active = 0
    for c in range(normal.shape[0]):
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
        if f_rigid_v or f_rigid_s or f_r2:
            xx, yy = lx * lx, ly * ly  # shared, computed apart: see _loop_3d
        if f_rigid_v or f_rigid_s:
            g = xx + yy + 4.0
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
            o_r2[c, 0] = type2_component(yy, py * ly, qy * ly, -a * ly, -b * ly, dvx)
            o_r2[c, 1] = type2_component(xx, px * lx, qx * lx, a * lx, b * lx, dvy)
    return bad_normals, nan_active


_LOOPS = {3: _loop_3d, 2: _loop_2d}

#: The dimensions whose loop screens every value rule (module docstring, "Checks").
SCREENED = (3,)

# The same loops inlined into the specialisations below, where the flags are constants.
_inline_3d = numba.njit(inline="always", **JIT_OPTIONS)(_loop_3d)
_inline_2d = numba.njit(inline="always", **JIT_OPTIONS)(_loop_2d)


# Specialisations: the loop with the motion flags (a closure constant) and normalize=False
# fixed at compile time, so that LLVM removes the branches and schedules what is left as
# one block (as fast as the closure kernels before issue 13; the runtime-flag loop runs
# at 0.5-0.8x of them: benchmarks/results/first_call.md). numba keeps them in its disk
# cache like the loops: the closure's constants are part of the cache key.
def _specialise_3d(flags):
    def loop_3d(normal, arm_p, arm_q, vel_p, spin_p, vel_q, spin_q, rad_p, rad_q, active, tolerance,
                normalize, runtime_flags, o_rv, o_rs, o_def, o_nd, o_sl, o_r1, o_tw, o_r2, o_r3):
        return _inline_3d(normal, arm_p, arm_q, vel_p, spin_p, vel_q, spin_q, rad_p, rad_q, active, tolerance,
                          False, flags, o_rv, o_rs, o_def, o_nd, o_sl, o_r1, o_tw, o_r2, o_r3)
    return loop_3d


def _specialise_2d(flags):
    def loop_2d(normal, arm_p, arm_q, vel_p, spin_p, vel_q, spin_q, rad_p, rad_q, active, tolerance,
                normalize, runtime_flags, o_rv, o_rs, o_def, o_nd, o_sl, o_r1, o_tw, o_r2, o_r3):
        return _inline_2d(normal, arm_p, arm_q, vel_p, spin_p, vel_q, spin_q, rad_p, rad_q, active, tolerance,
                          False, flags, o_rv, o_rs, o_def, o_nd, o_sl, o_r1, o_tw, o_r2, o_r3)
    return loop_2d


_SPECIALISE = {3: _specialise_3d, 2: _specialise_2d}

#: Motion sets with a compiled loop of their own (for ``normalize=False``): every motion,
#: and the two a summary asks for. Any other set runs the runtime-flag loop.
SPECIALISED = (OUTPUTS, ("sliding",), ("rolling_3", "sliding"))


def flags_of(motions: Iterable[str], d: int) -> tuple[bool, ...]:
    """The flags (order of :data:`OUTPUTS`) of a set of motions in dimension ``d``
    (twisting does not exist in the plane: its flag is off in 2D)."""
    wanted = set(motions)
    return tuple(name in wanted and not (d == 2 and name == "twisting") for name in OUTPUTS)

#: The dtypes with a compiled version (others are computed in float64 by the caller).
DTYPES = (np.dtype(np.float64), np.dtype(np.float32))


def output_buffers(motions: Iterable[str], size: int, d: int, dtype: DTypeLike
                   ) -> tuple[tuple[bool, ...], list[np.ndarray]]:
    """The kernels' output flags (order of :data:`OUTPUTS`) and buffers: ``(size,)`` or
    ``(size, d)`` for each motion asked for, a one-element placeholder for the others."""
    wanted = set(motions)
    outs = []
    for name in OUTPUTS:
        shape = (size,) if is_scalar(name, d) else (size, d)
        outs.append(np.empty(shape if name in wanted else (1,) * len(shape), dtype))
    return tuple(name in wanted for name in OUTPUTS), outs


def is_scalar(name: str, d: int) -> bool:
    """Whether output ``name`` is one number per contact in dimension ``d`` (the schema's
    core dims; twisting, absent in the plane, has a scalar dummy there)."""
    return not core_dims(name, d == 2)


def signature(d: int, dtype: DTypeLike) -> tuple[Any, ...]:
    """The argument types of the kernel for dimension ``d`` and ``dtype``: C-contiguous
    inputs (read-only or not: a zero-stride "A" layout costs up to 1.8x in indexing) and
    writable C outputs."""
    t = numba.from_dtype(np.dtype(dtype))
    vec_in = types.Array(t, 2, "C", readonly=True)
    sca_in = types.Array(t, 1, "C", readonly=True)
    spin_in = vec_in if d == 3 else sca_in
    outs = [types.Array(t, 1 if is_scalar(name, d) else 2, "C") for name in OUTPUTS]
    return (vec_in, vec_in, vec_in, vec_in, spin_in, vec_in, spin_in, sca_in, sca_in,
            types.Array(types.boolean, 1, "C", readonly=True), types.float64, types.boolean,
            types.UniTuple(types.boolean, len(OUTPUTS)), *outs)


_KERNELS: dict[tuple[Any, ...], Any] = {}
_KERNELS_LOCK = threading.Lock()  # dask threads ask for a kernel at once: compile it once


def kernel(d: int, dtype: DTypeLike, flags: Sequence[bool] | None = None) -> Any:
    """The compiled kernel for a dimension and a dtype (:data:`DTYPES`), called as
    ``kernel(*inputs, active, tolerance, normalize, flags, *outputs)``; compiled on first
    use, or loaded from numba's disk cache (:func:`fabric.kinematics.compiled.load`: without
    numba's compiler start-up).

    With ``flags`` (:func:`flags_of`) of a set in :data:`SPECIALISED`: the loop
    specialised for it, which ignores its ``normalize`` and ``flags`` arguments (it is
    for ``normalize=False`` only). Otherwise: the loop taking both at run time."""
    d = int(d)
    specialised = {flags_of(m, d) for m in SPECIALISED}
    flags = tuple(bool(f) for f in flags) if flags is not None else None
    if flags is not None and d == 2:
        flags = flags_of([name for name, f in zip(OUTPUTS, flags) if f], 2)
    key = (d, np.dtype(dtype), flags if flags in specialised else None)
    found = _KERNELS.get(key)
    if found is None:
        with _KERNELS_LOCK:
            found = _KERNELS.get(key)
            if found is None:
                loop = _LOOPS[d] if key[2] is None else _SPECIALISE[d](key[2])
                found = _KERNELS[key] = compiled.njit([signature(d, key[1])], **JIT_OPTIONS)(loop)
    return found


def warm(processes: int = 1) -> int:
    """Compile (or load from the disk cache) every version of the kernels: 2D and 3D,
    float64 and float32, the runtime-flag loop and the :data:`SPECIALISED` ones. Returns
    the number of versions.

    ``processes`` > 1, on a cold cache: this process compiles the first dimension while
    new processes compile the others (each dimension's loops have their own cache index
    files, so no two write the same file); this process then loads those from the cache.
    Compiling costs ~10 s a version, once per installation. The cache is taken as warm
    when the version this function compiles last in the first dimension loads from it
    (starting processes only to load a warm cache costs seconds of imports); versions
    still missing then compile here, one after another.
    """
    first, *others = _LOOPS
    probe = kernel(first, DTYPES[-1], flags_of(SPECIALISED[-1], first))
    if processes > 1 and others and sum(probe.stats.cache_misses.values()):
        import multiprocessing

        with concurrent.futures.ProcessPoolExecutor(min(processes - 1, len(others)),
                                                    mp_context=multiprocessing.get_context("spawn")) as pool:
            compiled = pool.map(_warm_dimension, others)
            _warm_dimension(first)
            list(compiled)
    return sum(_warm_dimension(d) for d in _LOOPS)


def _warm_dimension(d: int) -> int:
    count = 0
    for dtype in DTYPES:
        for flags in (None, *(flags_of(m, d) for m in SPECIALISED)):
            kernel(d, dtype, flags)
            count += 1
    return count


#: Contacts per thread below which one thread does it all (a call costs ~10 us).
MIN_PER_THREAD = 1 << 16


@functools.lru_cache(maxsize=None)
def _pool():
    """One pool for every call (a call uses as many of its threads as its size allows)."""
    return concurrent.futures.ThreadPoolExecutor(numba.config.NUMBA_NUM_THREADS, thread_name_prefix="fabric-fused")


def run(compiled: Callable[..., tuple[int, int]], args: Sequence[FloatArray], mask: NDArray[np.bool_], tolerance: float,
        normalize: bool, flags: tuple[bool, ...], outs: Sequence[FloatArray], threads: int) -> tuple[int, int]:
    """``compiled`` over the contacts, split in ``threads`` contiguous ranges run
    concurrently; the counts are summed. Outputs of one element (flag off) are not split."""
    size = mask.shape[0]
    threads = max(1, min(int(threads), size // MIN_PER_THREAD))
    if threads == 1:
        return compiled(*args, mask, tolerance, normalize, flags, *outs)
    edges = np.linspace(0, size, threads + 1).astype(int)

    def part(k):
        cut = slice(edges[k], edges[k + 1])
        return compiled(*(a[cut] for a in args), mask[cut], tolerance, normalize, flags,
                        *(o[cut] if o.shape[0] == size else o for o in outs))

    counts = list(_pool().map(part, range(threads)))
    return sum(c[0] for c in counts), sum(c[1] for c in counts)


def decompose_spheres(inputs: Mapping[str, FloatArray], motions: Iterable[str], *, normalize: bool = False,
                      parallel: bool = True, dtype: DTypeLike = np.float64, active: NDArray[np.bool_] | None = None,
                      tolerance: float = np.inf) -> tuple[dict[str, FloatArray], tuple[int, ...]]:
    """Run the fused kernel on sphere/disk data.

    Parameters
    ----------
    inputs : dict of str to array
        ``normal, arm_p, arm_q, velocity_p, spin_p, velocity_q, spin_q`` (vectors,
        ``(..., d)``; spins ``(...)`` in 2D) and ``radius_p, radius_q`` (``(...)``);
        entries that no requested motion needs may be left out.
    motions : iterable of str
        Names from :data:`OUTPUTS`.
    normalize : bool
        Divide each normal by its length first.
    parallel : bool
        Split the contacts between ``NUMBA_NUM_THREADS`` threads (off inside dask tasks,
        which are already parallel).
    dtype : dtype
        Of the outputs (and of the dummies for inputs left out).
    active : array of bool, optional
        Where contacts exist (broadcast to the inputs); NaN inputs there are counted.
    tolerance : float
        Largest accepted | |n| - 1 | (2D: | |n|^2 - 1 | / 2); normals beyond it are counted
        (inf: no check).

    Returns
    -------
    motions : dict of str to array
        The requested motions, shaped like the broadcast inputs.
    counts : tuple of int
        ``(flagged, nan_in_active)``: in 3D, contacts that may break a value rule
        (module docstring, "Checks"), and active contacts with NaN or inf in an input;
        in 2D, normals with ``| |n|^2 - 1 | > 2 tolerance`` and active contacts with NaN.
    """
    d = next(v.shape[-1] for k, v in inputs.items() if k in ("normal", "arm_p", "velocity_p"))
    vector_names = {k for k in _INPUTS if core_dims(k, d == 2)}  # (the schema's: spins are scalars in 2D)
    lead = np.broadcast_shapes(
        *(np.shape(v)[:-1] if k in vector_names else np.shape(v) for k, v in inputs.items())
    )
    size = int(np.prod(lead))
    # The compiled dtypes; any other is computed in float64 and cast at the end.
    compute = np.dtype(dtype) if np.dtype(dtype) in DTYPES else np.dtype(np.float64)

    def flat(name):
        core = (d,) if name in vector_names else ()
        if name not in inputs:  # not needed by the requested motions: zeros, never written,
            return np.zeros((size,) + core, compute)  # so their pages stay unallocated
        # A view for contiguous input; broadcast inputs (e.g. radii without a time dim) are copied.
        value = np.asarray(inputs[name], dtype=compute)
        return np.ascontiguousarray(np.broadcast_to(value, lead + core)).reshape((size,) + core)

    args = [flat(k) for k in _INPUTS]
    wanted = set(motions)
    flags, outs = output_buffers(wanted, size, d, compute)
    if active is None:
        mask = np.zeros(size, bool)
    else:
        mask = np.ascontiguousarray(np.broadcast_to(np.asarray(active, bool), lead)).reshape(size)
    threads = numba.config.NUMBA_NUM_THREADS if parallel else 1  # type: ignore[attr-defined]  # (not in numba's stubs)
    compiled = kernel(d, compute, None if normalize else flags)
    counts = run(compiled, args, mask, float(tolerance), bool(normalize), flags, outs, threads)
    result = {name: out.reshape(lead + out.shape[1:]).astype(dtype, copy=False)
              for name, out in zip(OUTPUTS, outs) if name in wanted}
    return result, tuple(int(c) for c in counts)
