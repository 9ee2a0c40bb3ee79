"""Mapping a multi-output kernel over dask blocks without copying its inputs.

``xarray.apply_ufunc(..., dask="parallelized")`` goes through ``dask.array.apply_gufunc``,
which hands each block's core dimensions to the kernel through ``concatenate3``: a full
copy of every input block even when the core dimension is a single chunk. For a
streaming kernel that doubles the memory traffic. ``map_blocks_multi`` builds the same
graph with ``blockwise(..., concatenate=False)`` and unwraps the single block instead.
It is used through ``apply_ufunc(..., dask="allowed")``, so xarray still does the labels.
"""

from __future__ import annotations

import operator
import string
from collections.abc import Callable, Sequence
from typing import Any

import dask.array as da
import numpy as np
from numpy.typing import DTypeLike


def _unwrap(block, n_core: int):
    # blockwise(concatenate=False) passes contracted (core) indices as nested lists.
    for _ in range(n_core):
        if isinstance(block, list):
            if len(block) != 1:
                raise ValueError("core dimensions must be a single chunk")
            block = block[0]
    return block


def map_blocks_multi(
    func: Callable[..., tuple[np.ndarray, ...]],
    arrays: Sequence[Any],
    core_ndims: Sequence[int],
    output_core_shapes: Sequence[tuple[int, ...]],
    dtype: DTypeLike,
) -> list[Any]:
    """Apply ``func(*blocks) -> tuple of arrays`` block by block.

    Parameters
    ----------
    func : callable
        Takes one numpy block per input, returns a tuple with one array per output, each
        shaped ``loop_shape + output_core_shape``.
    arrays : list of dask or numpy arrays
        Each shaped ``loop_shape + core_shape`` (loop dims broadcast: size 1 allowed).
    core_ndims : list of int
        Number of trailing core dims of each input (each a single chunk).
    output_core_shapes : list of tuple
        Core shape of each output (e.g. ``(3,)`` or ``()``).
    dtype : dtype
        Of every output.

    Returns
    -------
    list of dask.array.Array
        One per output, chunked like the inputs' loop dims.
    """
    n_loop = max(a.ndim - k for a, k in zip(arrays, core_ndims))
    letters = iter(string.ascii_letters)
    loop = "".join(next(letters) for _ in range(n_loop))
    args = []
    for a, k in zip(arrays, core_ndims):
        a = da.asarray(a)
        a = a.rechunk({a.ndim - 1 - j: -1 for j in range(k)}) if any(len(a.chunks[-1 - j]) > 1 for j in range(k)) else a
        # left-pad missing loop dims; inputs already carry size-1 dims where broadcast
        index = loop[n_loop - (a.ndim - k):] + "".join(next(letters) for _ in range(k))
        args += [a, index]

    def call(*blocks):
        return func(*(_unwrap(b, k) for b, k in zip(blocks, core_ndims)))

    packed = da.blockwise(call, loop, *args, concatenate=False, meta=np.empty((0,) * n_loop, dtype), dtype=dtype)
    outputs = []
    for k, core_shape in enumerate(output_core_shapes):
        chunks = packed.chunks + tuple((c,) for c in core_shape)
        new_axis = list(range(n_loop, n_loop + len(core_shape)))
        outputs.append(
            packed.map_blocks(operator.getitem, k, dtype=dtype, chunks=chunks, new_axis=new_axis or None,
                              meta=np.empty((0,) * (n_loop + len(core_shape)), dtype))
        )
    return outputs
