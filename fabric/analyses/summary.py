"""The per-snapshot summary of a contact history in two fused passes over each block.

:func:`fabric.pipeline.summary_dataset` reports, per snapshot, the rolling/sliding/
quiescent fractions, the contact-normal fabric tensor, mean motion magnitudes and the
``|rolling| / |sliding|`` histogram. Composed from the analyses (``classify``,
``fractions``, ``fabric_tensor``, ...), that is ~70 elementwise xarray operations, each a
layer of dask tasks and a temporary array per block. Here the same numbers come from two
functions per ``(time, contact)`` block (numba kernels and numpy), one task each:

1. :func:`_magnitudes_block` (a dask block: :func:`_magnitude_block` per motion):
   ``|sliding|`` and ``|rolling|`` [m s-1] of every contact (NaN where inactive);
2. the characteristic rate (the median ``|sliding|`` of each snapshot) over the first
   pass's output (the one step that needs a whole snapshot: one float per contact);
3. :func:`_sums_block`: per-snapshot partial sums over the block's contacts (most from one
   kernel, :func:`_second_pass`) -- class counts, active count, ``masked_moments`` of the
   normals, sums of motion magnitudes, histogram counts -- packed in one array and added
   over the contact blocks;
4. :func:`_finish`: fractions, fabric tensor, means and histogram from those totals
   (numpy; on dask input one task per time chunk after dask's sums over the contact
   blocks, which fix the bits, instead of ~85 xarray operations on (time, K) arrays).

On numpy input (a block in memory, as a conversion's workers summarise it) every step is
a plain call and the dataset is built once at the end (:func:`_assembled`): no xarray
arithmetic, no graph.

The operations, their order and the blocks are those of the composed path, so the results
are identical bit for bit (``tests/test_pipeline.py`` checks it on numpy and dask input):
elementwise values are the same IEEE operations in numpy's order (``(x^2 + y^2) + z^2``;
order statistics for the median; counts are exact); every sum over contacts is, per block,
``numpy.sum`` of the same values or a kernel in its pairwise order (``_pairwise_sum``), and
the blocks' partial sums are added by dask's tree in the same layout (each mean's partials
along a contiguous axis, as ``DataArray.sum`` does; the moments as ``contact_sum`` does).
Options this path does not cover
(:func:`covers`) take the composed path.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import dask.array as dsa
import numba
import numpy as np
import xarray as xr

from . import rolling_sliding as rs
from ..kinematics.compiled import lazy  # (numba's njit, its cached versions read without the registries)
from .reductions import DIM, masked_moments, one_block
from .common import active_mask, component_labels
from .tensors import KINDS, SATAKE

#: classify_kwargs the fused path handles (others: the composed path).
_HANDLED = {"threshold", "relative_to", "ratio"}


def covers(dec: xr.Dataset, rolling: str, shown: Sequence[str], classify_kwargs: Mapping[str, Any]) -> bool:
    """Whether the fused path computes this summary (else :func:`summary_dataset`'s
    composed path): instantaneous rates, ``rolling_3`` or ``rolling_2`` (norm), the median
    sliding rate, an absolute or given threshold, float64 motions."""
    if set(classify_kwargs) - _HANDLED or rolling not in ("rolling_3", "rolling_2"):
        return False
    rel = classify_kwargs.get("relative_to", "median_sliding")
    if isinstance(rel, str) and rel != "median_sliding":
        return False
    if isinstance(rel, xr.DataArray):
        return False
    names = ["sliding", rolling, *[m for m in shown if m in dec]]
    variables = dec.variables  # (not dec[n]: a DataArray built per look)
    if any(n not in dec or variables[n].dtype != np.float64 for n in names):
        return False
    if any("i" not in variables[n].dims for n in ("sliding", rolling)):
        return False
    return all(variables[n].dims[:2] == ("time", DIM) for n in [*names, "active"] if n in dec) and "time" in dec.dims


@lazy(nogil=True)
def _vector_norms(active, v, skipna, out):
    # rolling_sliding._norm where active: sqrt((v0^2 + v1^2) + v2^2) in numpy's order (its
    # sum over a short axis is a left fold); skipna: NaN squares count 0 (rolling_2).
    t_n, c_n, d = v.shape
    for t in range(t_n):
        for c in range(c_n):
            if not active[t, c]:
                out[t, c] = np.nan
                continue
            acc = v[t, c, 0] * v[t, c, 0]
            if skipna and np.isnan(acc):
                acc = 0.0
            for k in range(1, d):
                sq = v[t, c, k] * v[t, c, k]
                if skipna and np.isnan(sq):
                    sq = 0.0
                acc += sq
            out[t, c] = np.sqrt(acc)
    return out


def _norms(active: np.ndarray, v: np.ndarray, vector: bool, skipna: bool = False,
           out: np.ndarray | None = None) -> np.ndarray:
    """(t, c) magnitudes of a motion where active (NaN elsewhere), as the composed path;
    a vector's written into ``out`` where given."""
    if not vector:
        return np.where(active, np.abs(v), np.nan)
    out = np.empty(active.shape) if out is None else out
    return _vector_norms(np.ascontiguousarray(active), np.ascontiguousarray(v, dtype=np.float64), skipna, out)


def _magnitude_block(active, v, skipna):
    """(t, c) ``|v|`` of a vector motion where active, NaN elsewhere (a dask block)."""
    return _norms(np.ascontiguousarray(active), one_block(v), True, skipna)


def _magnitudes_block(active, sliding, rolling, skipna_r):
    """(2, t, c): ``|sliding|``, ``|rolling|`` where active, NaN elsewhere, each written
    into its half of the block (no temporary)."""
    active = np.ascontiguousarray(active)
    out = np.empty((2,) + active.shape)
    for k, (v, skipna) in enumerate(((sliding, False), (rolling, skipna_r))):
        _norms(active, one_block(v), True, skipna, out=out[k])
    return out


@numba.njit(nogil=True, cache=True, inline="always")
def _zeroed(v):
    return 0.0 if np.isnan(v) else v


@numba.njit(nogil=True, cache=True, inline="always")
def _leaf_sum(x, lo, n):
    # numpy's pairwise_sum on a leaf (n <= 128): a left fold below 8 values, else 8
    # accumulators combined as ((0+1)+(2+3))+((4+5)+(6+7)), then the rest; NaN as 0.
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += _zeroed(x[i])
        return res
    a0, a1, a2, a3 = _zeroed(x[lo]), _zeroed(x[lo + 1]), _zeroed(x[lo + 2]), _zeroed(x[lo + 3])
    a4, a5, a6, a7 = _zeroed(x[lo + 4]), _zeroed(x[lo + 5]), _zeroed(x[lo + 6]), _zeroed(x[lo + 7])
    i, end = lo + 8, lo + n - n % 8
    while i < end:
        a0 += _zeroed(x[i])
        a1 += _zeroed(x[i + 1])
        a2 += _zeroed(x[i + 2])
        a3 += _zeroed(x[i + 3])
        a4 += _zeroed(x[i + 4])
        a5 += _zeroed(x[i + 5])
        a6 += _zeroed(x[i + 6])
        a7 += _zeroed(x[i + 7])
        i += 8
    res = ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7))
    for k in range(i, lo + n):
        res += _zeroed(x[k])
    return res


@numba.njit(nogil=True, cache=True, inline="always")
def _pairwise_sum(x):
    # numpy.sum of a contiguous row with NaN as 0, bit for bit: numpy's pairwise_sum halves
    # n > 128 at n2 = n // 2 rounded down to a multiple of 8 and adds left + right (here an
    # explicit stack, post-order, for numba's cache); the reduction adds that to 0.0.
    n_all = x.shape[0]
    los, ns, states = np.empty(64, np.int64), np.empty(64, np.int64), np.empty(64, np.int64)
    vals = np.empty(64)
    sp, vp = 0, 0
    los[0], ns[0], states[0] = 0, n_all, 0
    while sp >= 0:
        lo, n = los[sp], ns[sp]
        if n <= 128:
            vals[vp] = _leaf_sum(x, lo, n)
            vp += 1
            sp -= 1
            continue
        n2 = n // 2
        n2 -= n2 % 8
        if states[sp] == 0:
            states[sp] = 1
            sp += 1
            los[sp], ns[sp], states[sp] = lo, n2, 0
        elif states[sp] == 1:
            states[sp] = 2
            sp += 1
            los[sp], ns[sp], states[sp] = lo + n2, n - n2, 0
        else:
            vp -= 1
            vals[vp - 1] = vals[vp - 1] + vals[vp]
            sp -= 1
    return 0.0 + vals[0]


@lazy(nogil=True)
def _second_pass(s, r, active, cut, ratio, edges, histogram, classes, count, sums, bins):
    # Per snapshot of the block, in one read of |s| and |r| (t, c):
    # classes: classify's counts -- rolling if |r| > ratio |s|, quiescent if both < cut,
    #   none if either is NaN;
    # count: active contacts;
    # sums: |s| and |r| summed with NaN as 0 (DataArray.sum's nansum, numpy's order);
    # bins (if histogram): ratio_distribution's bin of |r| / |s| (inf where s = 0 < r)
    #   among the sorted edges (searchsorted side="right", a binary search), the outer
    #   bins open-ended; contacts with r = s = 0 or NaN are left out.
    t_n, c_n = s.shape
    nb = edges.shape[0] - 1
    for t in range(t_n):
        n_active = n_rolling = n_sliding = n_quiescent = 0
        ct = cut[t]
        for c in range(c_n):
            n_active += active[t, c]
            sv, rv = s[t, c], r[t, c]
            if np.isnan(sv) or np.isnan(rv):
                continue
            if rv < ct and sv < ct:
                n_quiescent += 1
            elif rv > ratio * sv:
                n_rolling += 1
            else:
                n_sliding += 1
            if histogram and (rv > 0 or sv > 0):
                q = rv / sv if sv > 0 else np.inf
                lo, hi = 0, nb + 1  # k = the number of edges <= q (sorted edges)
                while lo < hi:
                    mid = (lo + hi) // 2
                    if edges[mid] <= q:
                        lo = mid + 1
                    else:
                        hi = mid
                bins[t, min(max(lo - 1, 0), nb - 1)] += 1.0
        classes[t, 0], classes[t, 1], classes[t, 2] = n_rolling, n_sliding, n_quiescent
        count[t] = n_active
        sums[t, 0] = _pairwise_sum(s[t])
        sums[t, 1] = _pairwise_sum(r[t])


def _row_medians(x: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
    """numpy.nanmedian of each row of ``x`` (t, c), or of the rows of blocks side by side
    along ``c`` (a list: no concatenated copy), NaN for a row without a number: the
    middle order statistic, or the mean ``(lo + hi) / 2`` of the two middle ones, as
    numpy.median. The values' order does not matter (order statistics; magnitudes are never
    -0). numpy, a row at a time: numba's ``np.partition`` lives in ``numba.np.arraymath``,
    whose import (scipy.linalg with it) costs ~0.3 s of a new process."""
    blocks = [x] if isinstance(x, np.ndarray) else list(x)
    out = np.full(blocks[0].shape[0], np.nan)
    for t in range(out.size):
        rows = [b[t] for b in blocks]
        values = rows[0][~np.isnan(rows[0])] if len(rows) == 1 else np.concatenate([r[~np.isnan(r)] for r in rows])
        n = values.size
        if n:
            values.partition(n // 2)  # (in place: ``values`` is a fresh array; np.partition copies it)
            hi = values[n // 2]
            out[t] = hi if n % 2 else (values[: n // 2].max() + hi) / 2.0
    return out


def _row_medians_of_blocks(blocks: list[np.ndarray]) -> np.ndarray:
    # A module-level function, not a lambda: a dask worker process looks it up by name.
    return _row_medians(blocks)


def _median_rate(s: xr.DataArray) -> xr.DataArray:
    """``rolling_sliding``'s median sliding rate of each snapshot (NaN where none)."""
    if not isinstance(s.data, dsa.Array):
        return s[:, 0].copy(data=_row_medians(np.ascontiguousarray(s.data)))
    data = dsa.blockwise(_row_medians_of_blocks, "t", s.data, "tc", concatenate=False, dtype=np.float64,
                         meta=np.empty((0,)))
    return s[:, 0].copy(data=data)


def _nansum(x: np.ndarray) -> np.ndarray:
    """``DataArray.sum("contact")`` of a (t, c) block (xarray's nansum: NaN as 0)."""
    return np.sum(np.where(np.isnan(x), 0.0, x), axis=1)


def _sums_block(s, r, cut, active, *rest, ratio, edges, layout, fabric):
    """(t, K) partial sums over the block's contacts (``layout`` names the columns);
    ``rest``: the fabric's mask and normals if ``fabric``, then the other motions."""
    fmask, normal, extras = (rest[0], rest[1], rest[2:]) if fabric else (None, None, rest)
    t = s.shape[0]
    s, r = np.ascontiguousarray(s), np.ascontiguousarray(r)
    cut = np.ascontiguousarray(np.broadcast_to(cut, (t,)), dtype=np.float64)
    edges = np.ascontiguousarray(edges, dtype=np.float64)
    classes, count = np.zeros((t, len(rs.CLASSES))), np.empty((t, 1))
    sums, bins = np.empty((t, 2)), np.zeros((t, len(edges) - 1))
    histogram = any(kind == "ratio" for kind, _ in layout)
    _second_pass(s, r, np.ascontiguousarray(active), cut, float(ratio), edges, histogram, classes, count[:, 0],
                 sums, bins)
    cols = []
    for kind, arg in layout:
        if kind == "classes":
            cols.append(classes)
        elif kind == "count":
            cols.append(count)
        elif kind == "fabric":
            cols.append(masked_moments(fmask, normal))
        elif kind == "mean":
            source, index, vector, skipna = arg
            if source in ("s", "r"):
                cols.append(sums[:, :1] if source == "s" else sums[:, 1:])
            else:
                cols.append(_nansum(_norms(active, extras[index], vector, skipna))[:, None])
        elif kind == "ratio":
            cols.append(bins)
    return np.concatenate(cols, axis=1)


def _ordered(a: xr.DataArray) -> xr.DataArray:
    return a.transpose(*[d for d in ("time", DIM) if d in a.dims], ...)


def _blockwise_sums(func, args: list[xr.DataArray], n_cols: int, **kwargs):
    """``func`` over the (time, contact) blocks of ``args``: (t, n_blocks, K) partials
    (dask) or (t, 1, K) (numpy, one call on the whole arrays)."""
    args = [_ordered(a) for a in args]
    if not any(isinstance(a.data, dsa.Array) for a in args):
        return np.asarray(func(*[np.asarray(a.data) for a in args], **kwargs))[:, None, :]
    letters = {"time": "t", DIM: "c"}
    pool = iter("abdefghijlmnopqrsuvwxyz")  # not t, c or k (the output's)
    spec = []
    for a in args:
        d = a.data if isinstance(a.data, dsa.Array) else dsa.from_array(a.data, chunks=-1)
        tail = {k: -1 for k in range(a.ndim) if a.dims[k] not in ("time", DIM)}
        d = d.rechunk(tail) if tail else d
        for x in a.dims:
            if x not in letters:
                letters[x] = next(pool)
        spec += [d, "".join(letters[x] for x in a.dims)]

    def block(*blocks, **kw):
        return np.asarray(func(*[one_block(b) for b in blocks], **kw))[:, None, :]

    return dsa.blockwise(block, "tck", *spec, new_axes={"k": n_cols}, adjust_chunks={"c": 1}, dtype=np.float64,
                         concatenate=False, meta=np.empty((0, 0, 0)), **kwargs)


def _added(partial, cols) -> np.ndarray:
    """Sum over the contact blocks: a slice of columns (like ``contact_sum``) or one column
    (like ``DataArray.sum``: the block partials along a contiguous last axis)."""
    if isinstance(cols, int):
        return partial[:, :, cols].sum(axis=1)
    return partial[:, :, cols].sum(axis=1, dtype=np.float64)


def _plan(dec: xr.Dataset, rolling: str, shown: Sequence[str], fabric: bool, histograms: bool, bins):
    """The columns of the partial sums: ``layout`` (kind, argument), their ``spans`` and
    total width, the other motions read (``extras``), the means reported, the edges."""
    edges = np.logspace(-3, 3, 25) if bins is None else np.asarray(bins, float)
    has_fabric = fabric and "normal" in dec
    layout, extras = [("classes", None), ("count", None)], []
    width = {"classes": len(rs.CLASSES), "count": 1, "mean": 1, "ratio": len(edges) - 1}
    if has_fabric:
        layout.append(("fabric", None))
        width["fabric"] = 1 + dec.sizes["i"] ** 2
    means = []
    for m in shown:
        if m not in dec:
            continue  # twisting in 2D
        v = dec[m]
        if m == "sliding":
            arg = ("s", None, None, None)
        elif m == rolling:
            arg = ("r", None, None, None)
        else:
            arg = ("x", len(extras), "i" in v.dims, m == "rolling_2")
            extras.append(m)
        layout.append(("mean", arg))
        means.append(m)
    if histograms:
        layout.append(("ratio", None))
    spans, start = [], 0
    for kind, _ in layout:
        spans.append((start, start + width[kind]))
        start += width[kind]
    return layout, spans, start, extras, means, edges, has_fabric


def _totals(partial, spans, n_means: int, has_fabric: bool, histograms: bool) -> list:
    """The sums over the contact blocks of the partials (numpy or dask), in the order
    :func:`_finish` takes them: class counts, active count, the fabric's count and moments,
    each mean's sum, the histogram's counts."""
    out = [_added(partial, slice(*spans[0])), _added(partial, spans[1][0])]
    k = 2
    if has_fabric:
        out.append(_added(partial, slice(*spans[k])))
        k += 1
    for _ in range(n_means):
        out.append(_added(partial, spans[k][0]))
        k += 1
    if histograms:
        out.append(_added(partial, slice(*spans[k])))
    return out


def _divided(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """``safe_divide(num, den)`` on arrays: NaN where ``den`` is 0, ``den`` broadcast over
    the trailing dims of ``num`` (the same IEEE operations as the xarray path)."""
    den = np.where(den != 0, den, np.nan)
    return num / den.reshape(den.shape + (1,) * (num.ndim - den.ndim))


def _finish(classes, count, *rest, d: int, n_means: int, has_fabric: bool, histograms: bool) -> list[np.ndarray]:
    """The summary's variables from the sums over contacts (numpy, a time block; the totals
    are integers in float64, exact in any order): fraction, n_classified, fabric_normal
    (t, d, d) and n_contacts, each mean, ratio_fraction."""
    total = np.sum(classes, axis=1)
    out = [_divided(classes, total), total]
    rest = list(rest)
    if has_fabric:
        packed = rest.pop(0)
        n_c = packed[:, 0]
        out += [_divided(packed[:, 1:].reshape(packed.shape[:1] + (d, d)), n_c), n_c]
    present = np.where(count > 0, count, np.nan)
    out += [rest.pop(0) / present for _ in range(n_means)]
    if histograms:
        counts = rest.pop(0)
        out.append(_divided(counts, np.sum(counts, axis=1)))
    return out


def _finish_block(*blocks, **kw) -> np.ndarray:
    """:func:`_finish` of one time block, its results flattened side by side (t, K)."""
    res = _finish(*[one_block(b) for b in blocks], **kw)
    return np.concatenate([r.reshape(r.shape[0], -1) for r in res], axis=1)


def _finished_lazily(totals: list, shapes: list[tuple[int, ...]], **kw) -> list:
    """:func:`_finish` over dask totals: one task per time chunk, then a slice per
    variable (instead of ~85 xarray operations, each a layer of the graph); ``shapes``:
    each variable's shape after ``time``."""
    pool = iter("abcdefghijklmnopqrsuvwxy")
    spec = []
    for a in totals:
        spec += [a, "t" + "".join(next(pool) for _ in range(a.ndim - 1))]
    widths = [math.prod(shape) for shape in shapes]
    packed = dsa.blockwise(_finish_block, "tz", *spec, new_axes={"z": sum(widths)}, concatenate=False,
                           dtype=np.float64, meta=np.empty((0, 0)), **kw)
    out, lo = [], 0
    for shape, w in zip(shapes, widths):
        column = packed[:, lo:lo + w]
        out.append(column.reshape((column.shape[0], *shape)) if shape != (w,) else column)
        lo += w
    return out


def one_pass(dec: xr.Dataset, *, rolling: str, shown: Sequence[str], fabric: bool, histograms: bool,
             bins, threshold: float = 0.1, relative_to="median_sliding", ratio: float = 1.0) -> xr.Dataset:
    """The summary variables of :func:`fabric.pipeline.summary_dataset`, in two passes.

    On numpy input every step is numpy and the dataset is built once at the end (the
    summary of an in-memory block, as a conversion's workers make it, is then a few
    kernels and no xarray arithmetic); on dask input the same steps are one graph:
    blockwise passes, the sums over contact blocks, then one task per time chunk."""
    layout, spans, n_cols, extras, means, edges, has_fabric = _plan(dec, rolling, shown, fabric, histograms, bins)
    active = _ordered(active_mask(dec))
    inputs = [active, dec["sliding"], dec[rolling], *([dec["normal"]] if has_fabric else []),
              *(dec[m] for m in extras)]
    eager = not any(isinstance(a.data, dsa.Array) for a in inputs)
    d = dec.sizes["i"] if has_fabric else 0
    kw = {"d": d, "n_means": len(means), "has_fabric": has_fabric, "histograms": histograms}
    if eager:
        partial, how = _eager_partials(inputs, rolling == "rolling_2", threshold, relative_to, ratio, edges, layout,
                                       has_fabric)
        totals = _totals(partial, spans, len(means), has_fabric, histograms)
        values = _finish(*totals, **kw)
    else:
        partial, how = _lazy_partials(dec, active, rolling, threshold, relative_to, ratio, edges, layout,
                                      has_fabric, extras, n_cols)
        totals = _totals(partial, spans, len(means), has_fabric, histograms)
        shapes = [(len(rs.CLASSES),), (), *([(d, d), ()] if has_fabric else []), *[()] * len(means),
                  *([(len(edges) - 1,)] if histograms else [])]
        values = _finished_lazily(totals, shapes, **kw)
    return _assembled(dec, active, values, rolling, means, edges, has_fabric, histograms, ratio, how)


def _threshold_rule(threshold, relative_to) -> str:
    if relative_to is None:
        return f"absolute threshold {threshold} m s-1"
    return f"threshold {threshold} x {relative_to if isinstance(relative_to, str) else 'given rate'}"


def _eager_partials(inputs, skipna_r, threshold, relative_to, ratio, edges, layout, has_fabric):
    """The (t, 1, K) partial sums of numpy inputs: the two passes on the whole arrays."""
    arrays = [np.asarray(a.variable.transpose(*[x for x in ("time", DIM) if x in a.dims], ...).data)
              for a in inputs]
    active, sliding, roll = arrays[:3]
    both = _magnitudes_block(active, sliding, roll, skipna_r=skipna_r)
    s, r = both[0], both[1]
    if relative_to is None:
        cut = np.asarray(float(threshold))
    elif isinstance(relative_to, str):
        cut = threshold * _row_medians(np.ascontiguousarray(s))
    else:
        cut = threshold * np.asarray(float(relative_to))
    rest = [active, arrays[3]] if has_fabric else []
    extras = arrays[4:] if has_fabric else arrays[3:]
    partial = _sums_block(s, r, cut, active, *rest, *extras, ratio=ratio, edges=edges, layout=layout,
                          fabric=has_fabric)
    return np.asarray(partial)[:, None, :], _threshold_rule(threshold, relative_to)


def _lazy_partials(dec, active, rolling, threshold, relative_to, ratio, edges, layout, has_fabric, extras, n_cols):
    """The (t, n_blocks, K) partial sums of dask inputs: one task per block and pass."""
    sliding, roll = dec["sliding"], dec[rolling]
    skipna_r = rolling == "rolling_2"
    # pass 1: magnitudes, (time, contact) each
    args = [_ordered(a) for a in (active, sliding, roll)]
    if any(isinstance(a.data, dsa.Array) for a in args):
        # one task per block and motion: a slice of a (2, t, c) block would be copied by dask
        arrays = [a.data.rechunk({2: -1}) if a.ndim == 3 else a.data for a in args]
        both = [dsa.blockwise(_magnitude_block, "tc", arrays[0], "tc", v, "tci", concatenate=False, dtype=np.float64,
                              meta=np.empty((0, 0)), skipna=skipna)
                for v, skipna in ((arrays[1], False), (arrays[2], skipna_r))]
    else:
        both = _magnitudes_block(*[np.asarray(a.data) for a in args], skipna_r=skipna_r)
    coords = {k: v for k, v in args[0].coords.items() if set(v.dims) <= {"time"}}
    s, r = (xr.DataArray(both[k], dims=("time", DIM), coords=coords) for k in range(2))
    # the characteristic rate, as classify computes it
    if relative_to is None:
        cut = xr.DataArray(float(threshold))
    else:
        char = _median_rate(s) if isinstance(relative_to, str) else xr.DataArray(float(relative_to))
        cut = threshold * char
    cut_arg = cut if "time" in cut.dims else cut.expand_dims(time=dec.sizes["time"]).assign_coords(time=dec["time"])
    if isinstance(cut_arg.data, np.ndarray) and isinstance(s.data, dsa.Array):
        cut_arg = cut_arg.chunk({"time": s.data.chunks[0]})
    partial = _blockwise_sums(
        _sums_block, [s, r, cut_arg, active, *([active_mask(dec), dec["normal"]] if has_fabric else []),
                      *(dec[m] for m in extras)],
        n_cols, ratio=ratio, edges=edges, layout=layout, fabric=has_fabric,
    )
    return partial, _threshold_rule(threshold, relative_to)


def _assembled(dec, active, values, rolling, means, edges, has_fabric, histograms, ratio, how) -> xr.Dataset:
    """The summary dataset of :func:`_finish`'s values (numpy or dask), built at once with
    the coordinates and attributes of the composed path, in its order."""
    coords = {k: v.variable for k, v in active.coords.items() if set(v.dims) <= {"time"}}
    values = list(values)
    rule = f"rolling if |rolling| > {ratio} |sliding|, quiescent if both < c; {how}"
    definition = ("|rolling_3| (eq. 44)" if rolling == "rolling_3"
                  else "sqrt of the sum of squares of the finite rolling_2 components (eq. 43)")
    out = dict(coords)
    out["motion"] = xr.Variable("motion", np.asarray(list(rs.CLASSES)))
    out["fraction"] = xr.Variable(("time", "motion"), values.pop(0), {
        "units": "1", "long_name": "fraction of contacts", "rule": rule, "rolling_definition": definition,
        "over": "instantaneous rates",
        "reference": "Kuhn and Bagi (2004); Kuhn and Bagi (2005), eq. 33, 43-45; Iwashita and Oda (1998)"})
    out["n_classified"] = xr.Variable("time", values.pop(0), {"units": "1", "long_name": "number of classified contacts"})
    if has_fabric:
        labels = np.asarray(component_labels(dec, dec.sizes["i"]))
        out["i"], out["j"] = xr.Variable("i", labels), xr.Variable("j", labels)
        what, units, long_name = KINDS["normal"]
        out["fabric_normal"] = xr.Variable(("time", "i", "j"), values.pop(0), {
            "units": units, "long_name": long_name, "reference": SATAKE, "kind": "normal", "averaged": what,
            "normalization": "raw: (1/N_c) sum over active contacts"})
        out["n_contacts"] = xr.Variable("time", values.pop(0),
                                        {"units": "1", "long_name": "number of active contacts N_c"})
    for m in means:
        attrs = dec[m].attrs
        out[f"mean_{m}"] = xr.Variable("time", values.pop(0), {
            **attrs, "units": attrs.get("units", ""), "long_name": f"mean |{m}| over the active contacts",
            "reference": attrs.get("reference", "")})
    if histograms:
        centres = np.sqrt(edges[:-1] * edges[1:]) if edges[0] > 0 else 0.5 * (edges[:-1] + edges[1:])
        out["ratio"] = xr.Variable("ratio", centres, {"long_name": "|rolling| / |sliding|", "units": "1"})
        out["ratio_lower"], out["ratio_upper"] = xr.Variable("ratio", edges[:-1]), xr.Variable("ratio", edges[1:])
        out["ratio_fraction"] = xr.Variable(("time", "ratio"), values.pop(0), {
            "units": "1", "long_name": f"fraction of contacts by |{rolling}| / |sliding|",
            "rolling_definition": definition})
    names = [*coords, *(["ratio_lower", "ratio_upper"] if histograms else [])]
    return xr.Dataset(out).set_coords([n for n in names if n not in out or out[n].dims != (n,)])
