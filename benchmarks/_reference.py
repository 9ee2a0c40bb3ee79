"""Extended-precision reference motions (mpmath), written from the paper's definitions.

Independent of the package's algebra: the rigid motion solves the normal equations of
eq. 24 in 40 digits; Type 2 rolling builds il, ik, iz of eq. 38-40; Type 3 rolling uses
eq. 44 with K = P/R for spheres.
"""

from __future__ import annotations

import mpmath
import numpy as np

mpmath.mp.dps = 40
M = mpmath.mpf


def _v(a):
    return [M(float(x)) for x in a]


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def _skew(r):
    return mpmath.matrix([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])


def contact(c):
    """All motions of one 3D sphere contact (dict of 1-D float64 arrays) in 40 digits."""
    n, rp, rq = _v(c["normal"]), _v(c["arm_p"]), _v(c["arm_q"])
    vp, vq, wp, wq = _v(c["velocity_p"]), _v(c["velocity_q"]), _v(c["spin_p"]), _v(c["spin_q"])
    radius_p, radius_q = M(float(c["radius_p"])), M(float(c["radius_q"]))
    out = {}
    # rigid: least squares over the observer motions, eq. 10 and 24
    t = mpmath.zeros(12, 6)
    for blk, r in ((0, rp), (6, rq)):
        s = _skew(r)
        for i in range(3):
            t[blk + i, i] = 1
            t[blk + 3 + i, 3 + i] = 1
            for j in range(3):
                t[blk + i, 3 + j] = s[i, j]
    m = mpmath.matrix(vp + wp + vq + wq)
    x = mpmath.lu_solve(t.T * t, t.T * m)
    out["rigid_velocity"], out["rigid_spin"] = [x[i] for i in range(3)], [x[i] for i in range(3, 6)]
    # deformation, eq. 30
    d = [a + b - e - f for a, b, e, f in zip(vq, _cross(wq, rq), vp, _cross(wp, rp))]
    dn = _dot(d, n)
    out["deformation"], out["normal_deformation"] = d, [dn]
    sliding = [a - dn * b for a, b in zip(d, n)]
    out["sliding"] = sliding
    rw = [a - b for a, b in zip(wq, wp)]
    tw = _dot(rw, n)
    r1 = [a - tw * b for a, b in zip(rw, n)]
    out["rolling_1"], out["twisting"] = r1, [tw]
    # Type 2, eq. 38-43
    l = [a - b for a, b in zip(rp, rq)]
    r2 = []
    for i in range(3):
        e = [M(0)] * 3
        e[i] = M(1)
        il = [l[k] - l[i] * e[k] for k in range(3)]
        length = mpmath.sqrt(_dot(il, il))
        k = [v / length for v in il]
        z = _cross(k, e)
        spin = (vq[i] - vp[i]) / length
        r2.append((_dot(rp, k) * (_dot(wp, z) - spin) + _dot(rq, k) * (_dot(wq, z) - spin)) / 2)
    out["rolling_2"] = r2
    # Type 3, eq. 44 with K = P / R (rank 2: H = P R^p R^q / (R^p + R^q))
    h = radius_p * radius_q / (radius_p + radius_q)
    turn = _cross(r1, n)
    kq_vt = [v / radius_q for v in sliding]  # K^q v_t = v_t / R^q (v_t tangent)
    out["rolling_3"] = [h * (a + b) - v / 2 for a, b, v in zip(turn, kq_vt, sliding)]
    return {k: np.array([float(v) for v in vals]) for k, vals in out.items()}
