"""The plain numpy reference of :mod:`fabric.analyses.coarse_graining` (for the tests only).

Window arrays and ``bincount``, one axis at a time: what the numba kernel
``coarse_graining.deposit`` must equal (``tests/test_fields.py``). The 1D kernels' CDFs
(:func:`cdf`), the voxel weights and boundary rules (:func:`axis_weights`) of the module
docstring of :mod:`fabric.analyses.coarse_graining`, in numpy, apart from its numba code.
(Moved out of the package in session 7: nothing in it called them.)
"""

from __future__ import annotations

import numpy as np
from scipy.special import erf

from fabric.analyses.coarse_graining import BOUNDARIES, CUTOFF, KERNELS, half_support


def cdf(kernel: str, u: np.ndarray) -> np.ndarray:
    """Cumulative distribution ``F(u) = int_-inf^u W_1`` of the 1D kernel; exactly 0 and 1
    outside the support (so that the voxel weights of a point telescope to exactly 1 - 0)."""
    u = np.asarray(u, dtype=np.float64)
    if kernel == "lucy":
        a = np.clip(np.abs(u), 0.0, 1.0)
        # int_0^a (1 - 6r^2 + 8r^3 - 3r^4) dr / 0.8, odd in u
        half = (a - 2 * a**3 + 2 * a**4 - 0.6 * a**5) / 0.8
        return 0.5 + np.sign(u) * half
    if kernel == "gaussian":
        c = CUTOFF
        v = np.clip(u, -c, c)
        return (erf(v / np.sqrt(2)) + erf(c / np.sqrt(2))) / (2 * erf(c / np.sqrt(2)))
    raise ValueError(f"kernel must be one of {KERNELS[1:]} here, got {kernel!r}")


def axis_weights(s: np.ndarray, n: int, kernel: str, width: float, boundary: str):
    """Voxel integrals of the 1D kernel along one cell axis.

    Parameters
    ----------
    s : (N,) ndarray
        Fractional coordinates of the points along the axis (wrapped into ``[0, 1)`` here
        for a periodic axis, moved onto the nearest face for a wall).
    n : int
        Voxels along the axis (voxel ``k`` is ``[k/n, (k+1)/n)``).
    kernel : {"heaviside", "lucy", "gaussian"}
    width : float
        ``w`` as a fraction of the axis (ignored for ``"heaviside"``).
    boundary : {"periodic", "mirror", "renormalize", "truncate"}

    Returns
    -------
    index : (N, K) ndarray of int
        Voxel of each weight, in ``0 .. n-1``.
    weight : (N, K) ndarray
        ``int_voxel W_1``; each row sums to 1 (up to rounding) except with ``"truncate"``.
    """
    s = np.asarray(s, dtype=np.float64)
    if boundary == "periodic":
        s = s - np.floor(s)
        s = np.where(s >= 1.0, 0.0, s)  # -tiny - floor(-tiny) rounds to 1.0
    else:
        s = np.clip(s, 0.0, 1.0)
    if kernel == "heaviside":
        index = np.minimum((s * n).astype(np.int64), n - 1)[:, None]
        return index, np.ones(index.shape)
    half = half_support(kernel) * width
    if boundary == "mirror" and half > 1.0:
        raise ValueError(f"the kernel reaches {half:.3g} of the axis beyond a wall: mirror needs at most 1")
    first = np.floor((s - half) * n).astype(np.int64)
    k = int(np.ceil(2 * half * n)) + 2
    index = first[:, None] + np.arange(k)
    edges = np.concatenate([index, index[:, -1:] + 1], axis=1) / n
    big = cdf(kernel, (edges - s[:, None]) / width)
    weight = np.diff(big, axis=1)
    if boundary == "periodic":
        return index % n, weight
    outside = (index < 0) | (index >= n)
    if boundary == "mirror":
        index = np.where(index < 0, -index - 1, index)
        index = np.where(index >= n, 2 * n - 1 - index, index)
        # the window's last voxels may lie past the support (weight exactly 0) and past a
        # second reflection: park them anywhere in range
        return np.clip(index, 0, n - 1), weight
    weight = np.where(outside, 0.0, weight)
    index = np.clip(index, 0, n - 1)
    if boundary == "renormalize":
        weight = weight / weight.sum(axis=1, keepdims=True)
    elif boundary != "truncate":
        raise ValueError(f"boundary must be one of {BOUNDARIES}, got {boundary!r}")
    return index, weight


def deposit_reference(s, values, shape, kernel, widths, boundaries) -> np.ndarray:
    """``coarse_graining.deposit`` in plain numpy (window arrays and ``bincount``): the reference."""
    s = np.asarray(s, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    n_points, m = values.shape
    total = int(np.prod(shape))
    out = np.zeros((total, m))
    if n_points == 0:
        return out.reshape(*shape, m)
    flat = np.zeros((n_points, 1), np.int64)
    weight = np.ones((n_points, 1))
    for a, n in enumerate(shape):
        idx, w = axis_weights(s[:, a], n, kernel, widths[a], boundaries[a])
        # the window of the points grows one axis at a time: (N, K_0 * ... * K_a)
        flat = (flat[:, :, None] * n + idx[:, None, :]).reshape(n_points, -1)
        weight = (weight[:, :, None] * w[:, None, :]).reshape(n_points, -1)
    flat = flat.ravel()
    for j in range(m):
        out[:, j] = np.bincount(flat, weights=(weight * values[:, j:j + 1]).ravel(), minlength=total)
    return out.reshape(*shape, m)
