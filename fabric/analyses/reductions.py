"""Shared helpers for the analyses: active-masked, lazy, one-pass reductions over ``contact``.

Every analysis of a contact history reduces ``(time, contact, ...)`` data over the
``contact`` dim, counting only the contacts that exist (``active``). The helpers here do
that once, for all analyses:

* which contacts exist: :func:`fabric.analyses.common.active_mask`;
* :func:`contact_sum` -- a *sum-decomposable* reduction over ``contact``: a numpy (or
  numba) kernel returns per-snapshot partial sums over the contacts of one block; the
  partial sums of the blocks along ``contact`` are added. On numpy input the kernel runs
  once on the whole arrays; on dask input it runs once per ``(time, contact)`` block
  (``dask.array.blockwise``), so every chunk is read once and nothing is computed until
  asked. Pack several sums into the kernel's last output axis to get them from one pass,
  then slice that axis (slices of one graph: still one pass);
* :func:`contact_apply` -- a reduction that needs a whole snapshot at once (e.g. the
  iterative removal of rattlers): one kernel call per time block, ``contact`` in one chunk;
* :func:`safe_divide` / :func:`mean_from_sums` -- NaN where nothing was counted, without
  a ``RuntimeWarning`` (the test suite turns warnings into errors);
* :func:`masked_moments` -- the numba kernel behind fabric tensors: count, and weighted
  sums of ``a_i b_j`` (or ``a_i a_j a_k a_l``) over the active contacts of a block.

A kernel for :func:`contact_sum` is called as ``kernel(mask, *blocks)`` where ``mask`` is a
``(t, c)`` bool array and each block is the numpy array of one input with dims ordered
``(time, contact, *rest)`` (inputs without ``contact``, e.g. a per-snapshot tensor, come as
``(time, *rest)``); it returns an array ``(t, *out_shape)``. Inactive contacts must not
contribute: the kernel receives the mask for that (inactive values are NaN by the data
contract, so multiplying by zero is not enough).
"""

from __future__ import annotations

from typing import Any

import string
from collections.abc import Callable, Mapping, Sequence

import dask.array as dsa
import numba
import numpy as np
from numpy.typing import DTypeLike
import xarray as xr

from ..kinematics.compiled import lazy  # (numba's njit, its cached versions read without the registries)

__all__ = [
    "contact_apply",
    "contact_sum",
    "masked_moments",
    "mean_from_sums",
    "one_block",
    "safe_divide",
]

DIM = "contact"


def _ordered(arr: xr.DataArray, dim: str) -> xr.DataArray:
    lead = [d for d in ("time", dim) if d in arr.dims]
    return arr.transpose(*lead, ...)


def _letters(dims_list: Sequence[Sequence[str]], extra: Sequence[str]) -> tuple[dict[str, str], list[str]]:
    # Output dims always get fresh indices: an output ``i`` is a new axis of the kernel's
    # result, not the input's ``i`` (which the kernel contracts).
    names: dict[str, str] = {}
    pool = iter(string.ascii_letters)
    for dims in dims_list:
        for d in dims:
            if d not in names:
                names[d] = next(pool)
    return names, [next(pool) for _ in extra]


def contact_sum(
    kernel: Callable[..., np.ndarray],
    inputs: Sequence[xr.DataArray],
    active: xr.DataArray,
    out_dims: Sequence[str] = (),
    out_sizes: Mapping[str, int] | None = None,
    *,
    dtype: DTypeLike = np.float64,
    dim: str = DIM,
    coords: Mapping[str, object] | None = None,
) -> xr.DataArray:
    """A sum over ``contact`` computed by ``kernel`` block by block, lazily on dask input.

    Parameters
    ----------
    kernel : callable
        ``kernel(mask, *blocks) -> (t, *out_shape) array``: per-snapshot partial sums over
        the contacts of the block (see the module docstring). It must be additive over
        contacts: the results of the blocks along ``contact`` are summed.
    inputs : sequence of xarray.DataArray
        Dims ``(time, contact, ...)`` or ``(time, ...)``; any order (transposed here).
    active : xarray.DataArray
        Bool ``(time, contact)``.
    out_dims : sequence of str
        Dims of the kernel's output after ``time``.
    out_sizes : mapping, optional
        Sizes of the ``out_dims``; taken from the inputs where they share the dim.
    dtype : dtype
        Output dtype.
    dim : str
        The contact dim.
    coords : mapping, optional
        Coordinates for the result (e.g. ``i``, ``j`` labels).

    Returns
    -------
    xarray.DataArray
        Dims ``(time, *out_dims)``, dask-backed if any input is; one task per block plus a
        tree sum over the contact blocks. A dataset without ``time`` gives a result
        without ``time``.
    """
    squeeze = "time" not in active.dims
    if squeeze:
        active = active.expand_dims("time")
        inputs = [a.expand_dims("time") if "time" not in a.dims else a for a in inputs]
    active = _ordered(active, dim)
    inputs = [_ordered(a, dim) for a in inputs]
    sizes = dict(out_sizes or {})
    for a in inputs:
        for d in out_dims:
            if d in a.dims and d not in sizes:
                sizes[d] = a.sizes[d]
    missing = [d for d in out_dims if d not in sizes]
    if missing:
        raise ValueError(f"sizes of output dims {missing} are unknown: pass out_sizes")
    lazy = any(isinstance(a.data, dsa.Array) for a in [active, *inputs])
    n_time = active.sizes["time"]

    if not lazy:
        data = kernel(np.asarray(active.data, bool), *[np.asarray(a.data) for a in inputs])
    else:
        # Trailing dims (i, j, ...) must be whole in each block; time and contact may be chunked.
        def whole(a):
            d = a.data if isinstance(a.data, dsa.Array) else dsa.from_array(a.data, chunks=-1)
            tail = {k: -1 for k in range(a.ndim) if a.dims[k] not in ("time", dim)}
            return d.rechunk(tail) if tail else d

        letters, fresh = _letters([active.dims, *[a.dims for a in inputs]], out_dims)
        t, c = letters["time"], letters[dim]
        args = [whole(active), t + c]
        for a in inputs:
            args += [whole(a), "".join(letters[d] for d in a.dims)]
        out_ind = t + c + "".join(fresh)
        new_axes = {f: sizes[d] for f, d in zip(fresh, out_dims)}

        def block(mask, *blocks):
            # One block of contacts -> (t, 1, *out_shape): a length-1 axis per contact block.
            return np.asarray(kernel(mask, *[one_block(b) for b in blocks]), dtype=dtype)[:, None]

        partial = dsa.blockwise(
            block, out_ind, *args,
            new_axes=new_axes, adjust_chunks={c: 1}, dtype=dtype, concatenate=False,
            meta=np.empty((0,) * len(out_ind), dtype=dtype),
        )
        data = partial.sum(axis=1, dtype=dtype)
    out = xr.DataArray(data, dims=("time", *out_dims))
    out = out.assign_coords(time=active["time"]) if "time" in active.coords else out
    for name in ("step",):
        if name in active.coords and active[name].dims == ("time",):
            out = out.assign_coords({name: active[name]})
    if coords:
        out = out.assign_coords({k: v for k, v in coords.items() if k in out.dims or k in out.coords})
    assert out.sizes["time"] == n_time
    return out.isel(time=0, drop=True) if squeeze else out


def one_block(block: Any) -> np.ndarray:
    """The block of a ``dask.array.blockwise(..., concatenate=False)`` argument whose
    contracted dims are one chunk each (dask wraps it in a list per contracted dim).
    ``concatenate=True`` would copy it (``numpy.concatenate`` of one array): a fresh
    array per block, as large as the input, for nothing."""
    while isinstance(block, list):
        if len(block) != 1:
            raise ValueError(f"expected one chunk along each contracted dim, got {len(block)}")
        block = block[0]
    return block


def contact_apply(
    kernel: Callable[..., np.ndarray],
    active: xr.DataArray,
    inputs: Sequence[xr.DataArray] = (),
    out_dims: Sequence[str] = (),
    out_sizes: Mapping[str, int] | None = None,
    *,
    dtype: DTypeLike = np.float64,
    dim: str = DIM,
) -> xr.DataArray:
    """A per-snapshot reduction that needs every contact of a snapshot at once.

    ``kernel(mask, *blocks) -> (t, *out_shape)`` is called once per time block with the
    whole ``contact`` dim (dask concatenates the contact blocks of a time block: chunk a
    history along ``time``). Inputs may be ``(time, contact, ...)``, ``(contact, ...)``
    (e.g. the ``p``, ``q`` coordinates) or ``(time, ...)``. Lazy on dask input; a
    zero-length ``contact`` dim is fine.
    """
    squeeze = "time" not in active.dims
    if squeeze:
        active = active.expand_dims("time")
    active = _ordered(active, dim)
    inputs = [_ordered(a, dim) for a in inputs]
    sizes = dict(out_sizes or {})
    out_shape = tuple(sizes[d] for d in out_dims)
    lazy = any(isinstance(a.data, dsa.Array) for a in [active, *inputs])
    if not lazy:
        data = np.asarray(kernel(np.asarray(active.data, bool), *[np.asarray(a.data) for a in inputs]), dtype=dtype)
    else:
        def whole(a):
            d = a.data if isinstance(a.data, dsa.Array) else dsa.from_array(a.data, chunks=-1)
            tail = {k: -1 for k in range(a.ndim) if a.dims[k] != "time"}
            return d.rechunk(tail) if tail else d

        letters, fresh = _letters([active.dims, *[a.dims for a in inputs]], out_dims)
        args = [whole(active), "".join(letters[d] for d in active.dims)]
        for a in inputs:
            args += [whole(a), "".join(letters[d] for d in a.dims)]
        data = dsa.blockwise(
            lambda *b: np.asarray(kernel(*b), dtype=dtype), letters["time"] + "".join(fresh), *args,
            new_axes={f: sizes[d] for f, d in zip(fresh, out_dims)}, dtype=dtype, concatenate=True,
            meta=np.empty((0,) * (1 + len(out_shape)), dtype=dtype),
        )
    out = xr.DataArray(data, dims=("time", *out_dims),
                       coords={k: v for k, v in active.coords.items() if set(v.dims) <= {"time"}})
    return out.isel(time=0, drop=True) if squeeze else out


def safe_divide(num: xr.DataArray, den: xr.DataArray) -> xr.DataArray:
    """``num / den`` with NaN where ``den`` is 0 (no RuntimeWarning, lazy-safe)."""
    return num / den.where(den != 0)


def mean_from_sums(total: xr.DataArray, count: xr.DataArray) -> xr.DataArray:
    """A mean from a sum and a count: NaN where nothing was counted."""
    return safe_divide(total, count)


# ---------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------


@numba.njit(nogil=True, cache=True, inline="always")
def _add_second(acc, wt, a, b, d):
    # acc[1 + i d + j] += w a_i b_j
    for i in range(d):
        ai = wt * a[i]
        for j in range(d):
            acc[1 + i * d + j] += ai * b[j]


@numba.njit(nogil=True, cache=True, inline="always")
def _add_fourth(acc, wt, a, d):
    # acc[1 + ((i d + j) d + k) d + m] += w a_i a_j a_k a_m
    for i in range(d):
        for j in range(d):
            aij = wt * a[i] * a[j]
            for k in range(d):
                aijk = aij * a[k]
                base = 1 + ((i * d + j) * d + k) * d
                for m in range(d):
                    acc[base + m] += aijk * a[m]


@lazy(nogil=True)
def _moments(mask, a, b, w, use_w, fourth):
    # Per snapshot: the count of active contacts, then the second (a b) or fourth (a a a a)
    # moments, each contact added in order.
    t_n, c_n, d = a.shape
    out = np.zeros((t_n, 1 + (d * d * d * d if fourth else d * d)))
    for t in range(t_n):
        acc = out[t]
        for c in range(c_n):
            if not mask[t, c]:
                continue
            wt = w[t, c] if use_w else 1.0
            acc[0] += 1.0
            if fourth:
                _add_fourth(acc, wt, a[t, c], d)
            else:
                _add_second(acc, wt, a[t, c], b[t, c], d)
    return out


@lazy(nogil=True)
def _moments2_self3(mask, a):
    # _moments for a = b, d = 3, second order, no weight: the six distinct sums in registers, each
    # added over the contacts in the same order (a_i a_j = a_j a_i exactly): the same bits.
    t_n, c_n, _ = a.shape
    out = np.zeros((t_n, 10))
    for t in range(t_n):
        n = xx = xy = xz = yy = yz = zz = 0.0
        for c in range(c_n):
            if not mask[t, c]:
                continue
            x, y, z = a[t, c, 0], a[t, c, 1], a[t, c, 2]
            n += 1.0
            xx += x * x
            xy += x * y
            xz += x * z
            yy += y * y
            yz += y * z
            zz += z * z
        o = out[t]
        o[0], o[1], o[2], o[3] = n, xx, xy, xz
        o[4], o[5], o[6] = xy, yy, yz
        o[7], o[8], o[9] = xz, yz, zz
    return out


def masked_moments(mask: np.ndarray, a: np.ndarray, b: np.ndarray | None = None, w: np.ndarray | None = None,
                   order: int = 2) -> np.ndarray:
    """Count and weighted moment sums over the active contacts of a block (numba, one pass).

    Parameters
    ----------
    mask : (t, c) bool array
    a, b : (t, c, d) arrays
        Vectors; ``b`` defaults to ``a``. ``order=4`` uses ``a`` only.
    w : (t, c) array, optional
        Per-contact weight.
    order : {2, 4}

    Returns
    -------
    (t, 1 + d**order) float64 array
        Column 0: number of active contacts; then ``sum w a_i b_j`` (C order over
        ``i, j``) or ``sum w a_i a_j a_k a_l``.
    """
    a = np.ascontiguousarray(a, dtype=np.float64)
    use_w = w is not None
    w = np.ascontiguousarray(w, dtype=np.float64) if use_w else np.zeros((1, 1))
    mask = np.ascontiguousarray(mask, dtype=np.bool_)
    if order == 2:
        if b is None and not use_w and a.shape[-1] == 3:
            return _moments2_self3(mask, a)
        b = a if b is None else np.ascontiguousarray(b, dtype=np.float64)
        return _moments(mask, a, b, w, use_w, False)
    if order == 4:
        return _moments(mask, a, a, w, use_w, True)
    raise ValueError(f"order must be 2 or 4, got {order}")
