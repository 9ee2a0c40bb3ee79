"""Coarse-graining kernels: point quantities spread onto a grid over the cell (array core).

``Q(x) = sum_c Q_c W(x - x_c)`` with a *separable* kernel
``W(s) = prod_a W_1(s_a) / V``-style in the cell's fractional coordinates ``s = H^-1 (x - o)``
(``H`` the cell matrix, columns the cell vectors, ``o`` its origin): one 1D kernel along
each cell axis. What the grid holds is each voxel's *integral* of the kernel, computed
exactly as a difference of the 1D kernel's cumulative distribution function at the voxel's
faces, so the weights of one point sum to one up to rounding (the differences telescope).
No xarray here: plain arrays in, plain arrays out (the labelled layer is
:mod:`fabric.analyses.fields`).

Kernels (``u = (s - s_c) / w``, ``w`` the width as a fraction of the cell axis):

* ``"heaviside"``: the voxel's indicator, direct binning (each point's whole weight in the
  voxel that holds it; ``w`` is the voxel).
* ``"lucy"``: ``W_1(u) = (1 - 6u^2 + 8|u|^3 - 3u^4) / (0.8 w)`` on ``|u| <= 1`` (Lucy 1977, the
  1D form of MercuryCG's): support ``w`` either side, standard deviation
  ``sqrt(2/21) w = 0.309 w`` (:data:`STD`).
* ``"gaussian"``: normal with standard deviation ``w``, truncated at ``CUTOFF w`` = 3 w and
  renormalised (MercuryCG's default cutoff).

Boundaries, per axis: ``"periodic"`` (the window wraps: indices modulo the bin count, so a
sheared triclinic cell wraps exactly, the kernel living in cell coordinates); a wall with
``"mirror"`` (the mass beyond the wall reflected back into the domain, exact because the
wall is a voxel face), ``"renormalize"`` (each point's weights divided by their sum inside
the domain) or ``"truncate"`` (the mass beyond the wall is lost: the field is the plain
convolution, and does not conserve). The first two conserve.
"""

from __future__ import annotations

from collections.abc import Sequence

import math

import numba
import numpy as np

__all__ = ["BOUNDARIES", "CUTOFF", "KERNELS", "STD", "deposit", "deposit_snapshots", "half_support"]

KERNELS = ("heaviside", "lucy", "gaussian")
BOUNDARIES = ("periodic", "mirror", "renormalize", "truncate")

#: Truncation of the Gaussian, in standard deviations.
CUTOFF = 3.0

#: Standard deviation of each smooth 1D kernel, in units of the width ``w``
#: (Lucy: ``int u^2 W_1 du = 2/21``).
STD = {"lucy": float(np.sqrt(2 / 21)), "gaussian": 1.0}


def half_support(kernel: str) -> float:
    """Half the support of the 1D kernel in units of the width (Lucy 1, Gaussian ``CUTOFF``)."""
    return {"lucy": 1.0, "gaussian": CUTOFF}[kernel]


_KERNEL_CODE = {"heaviside": 0, "lucy": 1, "gaussian": 2}
_BOUNDARY_CODE = {"periodic": 0, "mirror": 1, "renormalize": 2, "truncate": 3}


@numba.njit(nogil=True, cache=True, error_model="numpy", inline="always")
def _cdf1(code: int, u: float) -> float:
    if code == 1:
        a = min(abs(u), 1.0)
        b = a * a
        half = a * (1.25 + b * (-2.5 + a * (2.5 - 0.75 * a)))  # (a - 2a^3 + 2a^4 - 0.6a^5) / 0.8
        # 0.5 + half or 0.5 - half without a branch (mispredicted once per window): the same bits
        return 0.5 + math.copysign(half, u)
    c = CUTOFF
    v = min(max(u, -c), c)
    return (math.erf(v / math.sqrt(2.0)) + math.erf(c / math.sqrt(2.0))) / (2 * math.erf(c / math.sqrt(2.0)))


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _deposit_snapshots(mask, pos, plain, vectors, recipe, hinv, origin, axes, shape, code, widths, bounds, kmax,
                       out):
    # Snapshot t, point c: s = H^-1 (x - o) along the gridded axes; the point's row of
    # quantities from the recipe (1, a plain column, or a product of two vector columns:
    # no (t, c, i, j) temporaries; NaN -> 0, a NaN value does not count); its window along
    # each axis (voxels, CDF differences); the product of the windows added to ``out``.
    # One function, no calls taking arrays: each such call costs reference counting, and
    # cost more than the arithmetic here. ``vectors`` is a tuple of (t, c, v) arrays (e.g.
    # normal and sliding as read: joining them would copy every block), numbered as if
    # joined; a point's components are gathered into ``joined`` once.
    n_t, n_c, dim = pos.shape
    d = len(axes)
    m = recipe.shape[0]
    idx = np.zeros((d, kmax), np.int64)
    wts = np.zeros((d, kmax))
    count = np.zeros(d, np.int64)
    row = np.zeros(m)
    n_v = 0
    for arr in vectors:
        n_v += arr.shape[2]
    joined = np.zeros(n_v)
    halves = np.zeros(d)
    steps = np.zeros(d)
    for t in range(n_t):
        grid = out[t]
        for a in range(d):  # per snapshot, not per point: a division less per point
            halves[a] = (1.0 if code == 1 else CUTOFF) * widths[t, a]
            steps[a] = 1.0 / (shape[a] * widths[t, a])  # the voxel in units of w
        for c in range(n_c):
            if not mask[t, c]:
                continue
            total = 0.0
            for i in range(dim):
                total += pos[t, c, i]
            if not math.isfinite(total):  # a NaN or infinite coordinate: no position
                continue
            k = 0
            for arr in vectors:
                for j in range(arr.shape[2]):
                    joined[k] = arr[t, c, j]
                    k += 1
            for q in range(m):
                kind = recipe[q, 0]
                if kind == 0:
                    v = 1.0
                elif kind == 1:
                    v = plain[t, c, recipe[q, 1]]
                elif kind == 2:
                    v = joined[recipe[q, 1]] * joined[recipe[q, 2]]
                else:  # the length of vector columns recipe[q, 1] .. recipe[q, 2] - 1
                    v = 0.0
                    for k in range(recipe[q, 1], recipe[q, 2]):
                        v += joined[k] * joined[k]
                    v = math.sqrt(v)
                row[q] = v if v == v else 0.0
            for a in range(d):
                r = axes[a]
                x = 0.0
                for i in range(dim):
                    x += hinv[t, r, i] * (pos[t, c, i] - origin[t, i])
                n = shape[a]
                bound = bounds[a]
                if bound == 0:
                    x = x - math.floor(x)
                    if x >= 1.0:
                        x = 0.0
                else:
                    x = min(max(x, 0.0), 1.0)
                if code == 0:
                    idx[a, 0] = min(int(x * n), n - 1)
                    wts[a, 0] = 1.0
                    count[a] = 1
                    continue
                w = widths[t, a]
                half = halves[a]
                first = math.floor((x - half) * n)
                k_n = min(math.floor((x + half) * n) - first + 1, kmax)  # the voxels the support touches
                step = steps[a]
                u0 = (first / n - x) / w
                # the first face is at or before the support, the last at or after it: F = 0
                # and 1 there, exactly (so the weights telescope to exactly 1)
                lo = 0.0
                norm = 0.0
                for k in range(k_n):
                    j = first + k
                    hi = 1.0 if k == k_n - 1 else _cdf1(code, u0 + (k + 1) * step)
                    wk = hi - lo
                    lo = hi
                    if bound == 0:
                        if j < 0:
                            j += n * ((-j) // n + 1)
                        if j >= n:
                            j = j % n
                    elif bound == 1:  # mirror: reflect about the wall (a voxel face)
                        if j < 0:
                            j = -j - 1
                        if j >= n:
                            j = 2 * n - 1 - j
                        j = min(max(j, 0), n - 1)
                    elif j < 0 or j >= n:
                        wk = 0.0
                        j = 0
                    idx[a, k] = j
                    wts[a, k] = wk
                    norm += wk
                if bound == 2:
                    for k in range(k_n):
                        wts[a, k] /= norm
                count[a] = k_n
            if d == 1:
                for k0 in range(count[0]):
                    w0 = wts[0, k0]
                    if w0 != 0.0:
                        f = idx[0, k0]
                        for q in range(m):
                            grid[f, q] += w0 * row[q]
            elif d == 2:
                for k0 in range(count[0]):
                    base = idx[0, k0] * shape[1]
                    for k1 in range(count[1]):
                        w01 = wts[0, k0] * wts[1, k1]
                        if w01 != 0.0:
                            f = base + idx[1, k1]
                            for q in range(m):
                                grid[f, q] += w01 * row[q]
            else:
                for k0 in range(count[0]):
                    for k1 in range(count[1]):
                        base = (idx[0, k0] * shape[1] + idx[1, k1]) * shape[2]
                        w01 = wts[0, k0] * wts[1, k1]
                        for k2 in range(count[2]):
                            w012 = w01 * wts[2, k2]
                            if w012 != 0.0:
                                f = base + idx[2, k2]
                                for q in range(m):
                                    grid[f, q] += w012 * row[q]


def _codes(kernel, shape, widths, boundaries):
    shape_arr = np.asarray(shape, np.int64)
    widths_arr = np.asarray(widths, np.float64)
    code = _KERNEL_CODE[kernel]
    bounds = np.asarray([_BOUNDARY_CODE[b] for b in boundaries], np.int64)
    if code:
        half = half_support(kernel) * widths_arr
        if ((bounds == 1) & (half > 1.0)).any():
            raise ValueError(f"the kernel reaches {half.max():.3g} of the axis beyond a wall: mirror needs at most 1")
        kmax = int(np.ceil(2 * half.max() * shape_arr.max())) + 2
    else:
        kmax = 1
    return shape_arr, widths_arr, code, bounds, kmax


def deposit_snapshots(mask, pos, cell, origin, axes, shape, kernel, widths, boundaries, *,
                      plain=None, vectors=None, recipe=None) -> np.ndarray:
    """:func:`deposit` of the points of several snapshots in their cells (the block kernel).

    Parameters
    ----------
    mask : (T, N) bool ndarray
        The points that exist.
    pos : (T, N, d) ndarray
        Positions [m]; a point with a NaN coordinate is skipped.
    cell, origin : (T, d, d), (T, d) ndarray
        Cell matrices (columns the cell vectors) and origins.
    axes : sequence of D int
        The gridded cell axes.
    shape, boundaries
        As :func:`deposit`.
    widths : (T, D) ndarray
        ``w`` as a fraction of each gridded axis, per snapshot.
    plain : (T, N, P) ndarray, optional
        Quantities; a NaN one does not count.
    vectors : (T, N, V) ndarray or sequence of (T, N, V_k) ndarrays, optional
        Components whose pairwise products are spread (e.g. ``n_i n_j``); a sequence is
        numbered as if joined along the last axis (it is not joined: no copy).
    recipe : (M, 3) int ndarray, optional
        Output column ``q``: ``(0, -, -)`` 1 (a count), ``(1, k, -)`` ``plain[..., k]``,
        ``(2, a, b)`` ``vectors[..., a] * vectors[..., b]``, ``(3, a, b)`` the length of
        ``vectors[..., a:b]``. Default: every plain column. Columns that are the same
        quantity (``(2, a, b)`` and ``(2, b, a)``: a symmetric ``n_i n_j``) are spread once
        and copied: the same numbers, bit for bit.

    Returns
    -------
    (T, *shape, M) ndarray
        Voxel sums divided by the voxel volume ``|det H| / prod(shape)``: densities.
    """
    shape_arr, widths_arr, code, bounds, kmax = _codes(kernel, shape, np.asarray(widths).max(axis=0), boundaries)
    n_t, n_c = mask.shape
    c = np.ascontiguousarray
    plain = np.zeros((n_t, n_c, 0)) if plain is None else plain
    if vectors is None:
        vectors = [np.zeros((n_t, n_c, 0))]
    elif isinstance(vectors, np.ndarray):
        vectors = [vectors]
    vectors = tuple(c(v, np.float64) for v in vectors)
    if recipe is None:
        recipe = np.array([(1, k, 0) for k in range(plain.shape[-1])], np.int64).reshape(-1, 3)
    recipe = np.asarray(recipe, np.int64).reshape(-1, 3)
    # one column per distinct quantity: a product's factors in order, a count's unused entries 0
    canonical = recipe.copy()
    products = canonical[:, 0] == 2
    canonical[products, 1:] = np.sort(canonical[products, 1:], axis=1)
    canonical[canonical[:, 0] == 0, 1:] = 0
    canonical[canonical[:, 0] == 1, 2] = 0
    distinct, which = np.unique(canonical, axis=0, return_inverse=True)
    hinv = np.linalg.inv(cell)
    out = np.zeros((n_t, int(np.prod(shape_arr)), distinct.shape[0]))
    _deposit_snapshots(c(mask, bool), c(pos, np.float64), c(plain, np.float64), vectors, distinct,
                       c(hinv), c(origin, np.float64), np.asarray(axes, np.int64), shape_arr, code,
                       c(widths, np.float64), bounds, kmax, out)
    out *= (np.prod(shape_arr) / np.abs(np.linalg.det(cell)))[:, None, None]
    if distinct.shape[0] != recipe.shape[0] or (which != np.arange(len(which))).any():
        out = out[..., which.ravel()]
    return out.reshape(n_t, *shape, recipe.shape[0])


def deposit(
    s: np.ndarray,
    values: np.ndarray,
    shape: Sequence[int],
    kernel: str,
    widths: Sequence[float],
    boundaries: Sequence[str],
) -> np.ndarray:
    """``sum_c values_c prod_a weight_a(c)``: points spread onto a grid of voxels.

    Parameters
    ----------
    s : (N, D) ndarray
        Fractional coordinates of the points along the D gridded axes.
    values : (N, M) ndarray
        M quantities per point; a NaN one does not count.
    shape : sequence of D int
        Voxels per gridded axis.
    kernel : str
    widths, boundaries : sequences of D
        Per gridded axis: the width ``w`` as a fraction of the axis (ignored for
        ``"heaviside"``) and one of :data:`BOUNDARIES`. (Tested against a plain numpy
        reference, ``tests/reference_coarse_graining.py``.)

    Returns
    -------
    (*shape, M) ndarray
        The voxel sums (not yet divided by the voxel volume).
    """
    s = np.ascontiguousarray(s, dtype=np.float64)
    values = np.ascontiguousarray(values, dtype=np.float64)
    shape_arr, widths_arr, code, bounds, kmax = _codes(kernel, shape, widths, boundaries)
    n_points, d = s.shape
    m = values.shape[1]
    out = np.zeros((1, int(np.prod(shape_arr)), m))
    # the points as one snapshot in the unit cell: s is its own fractional coordinate
    _deposit_snapshots(np.ones((1, n_points), bool), s[None], values[None], (np.zeros((1, n_points, 0)),),
                       np.array([(1, k, 0) for k in range(m)], np.int64).reshape(-1, 3), np.eye(d)[None],
                       np.zeros((1, d)), np.arange(d, dtype=np.int64), shape_arr, code, widths_arr[None], bounds,
                       kmax, out)
    return out.reshape(*shape, m)
