"""The compiled pass of the contract's value rules (``fabric.checks.check_values``).

Its own module so that ``fabric.checks`` (and ``import fabric``) need not import numba:
this one is imported by the first check of values. The kinds of variable are
``fabric.checks``' codes: 0 plain, 1 normal, 2 normal to renormalize, 3 radius, 4 overlap.
"""

from __future__ import annotations

import math

import numba

from .kinematics.compiled import lazy  # (numba's njit, its cached versions read without the registries)


@lazy(nogil=True)
def count(flats, kinds, active, tolerance, radius_p, radius_q, counts, worst):  # pragma: no cover - compiled
    """Per variable (one stream at a time): entries with NaN where active, with inf,
    breaking their rule (normal off unit length, radius not positive, overlap >= R_p +
    R_q), zero normals; and the worst |n| - 1 and overlap ratio."""
    j = 0
    for a in flats:
        _count_one(a, kinds[j], active, tolerance, radius_p, radius_q, counts[j], worst, j)
        j += 1


@numba.njit(cache=True, nogil=True, inline="always")
def unit_error(square):  # pragma: no cover - compiled
    """| |n| - 1 | of a vector whose squared length is ``square``: the unit-normal rule's
    measure, here and in the fused kernels' screen (``fabric.kinematics.fused``)."""
    return abs(math.sqrt(square) - 1.0)


@numba.njit(cache=True, nogil=True, inline="always")
def _row(a, c, width):  # pragma: no cover - compiled
    """Sum, sum of squares and "some component is inf" of row ``c``."""
    if width == 3:  # spelled out: a loop of runtime length costs 2x here
        x, y, z = a[c, 0], a[c, 1], a[c, 2]
        return x + y + z, x * x + y * y + z * z, (abs(x) == math.inf) | (abs(y) == math.inf) | (abs(z) == math.inf)
    total = 0.0
    square = 0.0
    infinite = False
    for k in range(width):
        x = a[c, k]
        total += x
        square += x * x
        infinite |= abs(x) == math.inf
    return total, square, infinite


@numba.njit(cache=True, nogil=True, inline="always")
def _count_one(a, kind, active, tolerance, radius_p, radius_q, count, worst, j):  # pragma: no cover - compiled
    # Branch-free counting (the kind is tested outside the loops): LLVM vectorizes these.
    width = a.shape[1]
    nan = 0
    inf = 0
    bad = 0
    zero = 0
    most = worst[j]
    if kind == 3:  # radius: positive, inf (a wall) or NaN
        for c in range(a.shape[0]):
            r = a[c, 0]
            nan += (r != r) & active[c]
            bad += r <= 0  # (False for NaN)
    elif kind == 1:  # normal: of unit length
        for c in range(a.shape[0]):
            total, square, infinite = _row(a, c, width)
            nan += (total != total) & ~infinite & active[c]
            inf += infinite
            error = unit_error(square)
            off = (error > tolerance) & ~infinite  # (False for NaN)
            bad += off
            most = max(most, error if off else 0.0)
    elif kind == 4:  # overlap: below R_p + R_q
        for c in range(a.shape[0]):
            total = a[c, 0]
            infinite = abs(total) == math.inf
            nan += (total != total) & active[c]
            inf += infinite
            reach = radius_p[c] + radius_q[c]
            over = (total >= reach) & ~infinite  # (False for NaN radii, and for a wall: reach inf)
            bad += over
            most = max(most, total / reach if over else 0.0)
    else:  # any other (kind 2: a normal to renormalize, which must not be zero)
        for c in range(a.shape[0]):
            total, square, infinite = _row(a, c, width)
            nan += (total != total) & ~infinite & active[c]
            inf += infinite
            zero += (square == 0.0) & (kind == 2)
    count[0] += nan
    count[1] += inf
    count[2] += bad
    count[3] += zero
    worst[j] = most
