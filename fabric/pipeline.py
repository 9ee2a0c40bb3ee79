"""Out-of-core pipelines over long archived histories, in bounded memory.

``decompose_archive`` and ``summarize`` run ``open_archive -> decompose -> classify ->
reduce`` over an archive of any length, on the local threaded (or process) scheduler or
on a ``dask.distributed`` cluster, and stream their results into a new file:

* the input is opened lazily with chunks from :func:`choose_chunks`: whole multiples of
  the file's own chunks (so every dask task reads whole HDF5 chunks, decompressed once)
  sized so that one task stays within a memory budget; the ``contact`` dim is never one
  chunk (a snapshot of 10^5 contacts is not read at once), and nothing is loaded to
  choose;
* the output goes through :func:`fabric.io.to_archive` with a dask source: it computes
  one time block at a time (the dask time chunk is that block, so no chunk is computed
  twice) and writes it, so neither the inputs nor the results of the history sit in
  memory; peak memory is set by the chunk sizes and the snapshot size, not by the
  number of snapshots;
* crash safety is to_archive's: the file is written to a temporary beside ``out`` and
  renamed over it only when complete. A failed computation (a worker lost beyond dask's
  retries, an error in a task, Ctrl-C) leaves ``out`` as it was, or absent.

Memory, in numbers: per task about ``memory_budget`` (inputs, outputs, decompression
buffers); one task per thread (per worker thread on a cluster); plus, in the process that
writes, one output time block (``time`` file chunk x all contacts of the outputs) and its
copy while it is written. ``benchmarks/pipeline.py`` measures it flat against archive
size (``benchmarks/results/pipeline.md``).

Command line::

    fabric decompose history.nc -o motions.nc --motions sliding rolling_3
    fabric summarize motions.nc -o summary.nc --histograms
    fabric summarize history.nc -o summary.nc --scheduler tcp://10.0.0.5:8786

See ``docs/cluster.md`` for a SLURM cluster through dask-jobqueue.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import dask
import numpy as np
import xarray as xr
from dask.utils import format_bytes, parse_bytes

from ._deprecation import renamed_arguments
from .checks import is_planar
from .decompose import ALL_MOTIONS, variables_read
from .shapes import shape_variables
from .errors import MissingVariable
from .progress import BlockProgress
from .io.archive import (DEFAULT_CHUNKS, compute_waiting, open_archive, refuse_input_as_output, resolve_codec,
                         to_archive)
from .io.memory import CHUNK_CACHE, release_memory, set_chunk_cache, small_chunk_cache
from .schema import MOTIONS, motion_list

__all__ = [
    "DEFAULT_BUDGET",
    "choose_chunks",
    "decompose_archive",
    "summarize",
    "summary_dataset",
    "small_chunk_cache",
]

#: Default memory budget of one task.
DEFAULT_BUDGET = "256MiB"

#: Bytes a task holds per byte of the (time, contact) data it reads and writes: the HDF5
#: decompression buffer of each chunk read, and the kernel's temporaries. Measured with
#: ``tests/test_pipeline.py::test_task_memory_within_budget`` (about 1.3-1.6).
OVERHEAD = 2.0

#: Bytes per (time, contact) cell of each motion (float64).
_MOTION_BYTES = {m: 8 * (3 if MOTIONS[m].core_dims(False) else 1) for m in ALL_MOTIONS}


def motion_bytes(motions: Iterable[str]) -> int:
    """Bytes per (time, contact) cell of the motions in float64 (3D: a vector is 24)."""
    return sum(_MOTION_BYTES[m] for m in motions)

#: Variables kept beside the motions in a decomposed archive (where the input has them):
#: what ``summarize`` and the fabric tensors need without going back to the input.
DEFAULT_KEEP = ("active", "normal", "radius_p", "radius_q", "force_normal")


# ---------------------------------------------------------------------------------------
# Chunk choice
# ---------------------------------------------------------------------------------------


def _layout(ds_or_path) -> tuple[dict[str, int], dict[str, int], dict[str, int]]:
    """Sizes, file chunk lengths along time/contact, and bytes per (time, contact) cell of
    each contact variable, from metadata only."""
    if isinstance(ds_or_path, xr.Dataset):
        ds, close = ds_or_path, False
    elif Path(ds_or_path).is_dir():  # a parts archive: its parts joined (reads their headers, p and q)
        ds, close = open_archive(ds_or_path), True
    else:
        # xarray's lazy open reads the header only; netCDF4 directly could collide with
        # a live xarray handle on the same file (see fabric.io.archive).
        ds = xr.open_dataset(ds_or_path, engine="netcdf4", mask_and_scale=False, decode_times=False,
                             decode_timedelta=False)
        close = True
    try:
        sizes = dict(ds.sizes)
        file_chunks = {}
        cells = {}
        for name, var in ds.variables.items():
            if var.dims[:2] != ("time", "contact"):
                continue
            cells[name] = var.dtype.itemsize * int(np.prod([sizes[d] for d in var.dims[2:]], dtype=np.int64))
            for dim, length in zip(var.dims, var.encoding.get("chunksizes") or ()):
                file_chunks.setdefault(dim, int(length))
        for dim in ("time", "contact"):
            file_chunks.setdefault(dim, DEFAULT_CHUNKS[dim])
    finally:
        if close:
            ds.close()
    return sizes, file_chunks, cells


def _layout_cells(ds: xr.Dataset, names) -> dict[str, int]:
    """Bytes per (time, contact) cell of the named variables."""
    return {n: ds[n].dtype.itemsize * int(np.prod([ds.sizes[d] for d in ds[n].dims[2:]], dtype=np.int64))
            for n in names}


def _as_bytes(budget) -> int:
    value = parse_bytes(budget) if isinstance(budget, str) else int(budget)
    if value <= 0:
        raise ValueError(f"memory budget must be positive, not {budget!r}")
    return value


def choose_chunks(
    ds_or_path: xr.Dataset | str | os.PathLike,
    memory_budget: str | int = DEFAULT_BUDGET,
    *,
    variables: Iterable[str] | None = None,
    extra_bytes_per_cell: int = 0,
    time: int | None = None,
    contact: int | None = None,
    overhead: float = OVERHEAD,
) -> dict[str, int]:
    """Dask chunk lengths along ``time`` and ``contact`` for one task within a memory budget.

    Parameters
    ----------
    ds_or_path : xarray.Dataset or path
        An archive (only its header is read) or a dataset (lazy or not; its ``encoding``
        gives the file's chunking, else :data:`fabric.io.archive.DEFAULT_CHUNKS`).
    memory_budget : str or int
        Bytes one task may hold, e.g. ``"256MiB"``, ``"1GB"`` or an int.
    variables : iterable of str, optional
        The ``(time, contact, ...)`` variables a task reads (default: all of them).
    extra_bytes_per_cell : int
        Bytes a task writes per (time, contact) cell (e.g. 8 per scalar motion, 24 per
        vector motion).
    time, contact : int, optional
        Override either length (taken as given).
    overhead : float
        Bytes held per byte read or written (decompression buffers, temporaries).

    Returns
    -------
    dict
        ``{"time": T, "contact": C}``: multiples of the file's chunk lengths (or the whole
        dim where it is shorter than one file chunk) with
        ``overhead * T * C * bytes_per_cell <= memory_budget``. ``contact`` is grown first,
        up to half the contact dim (at least two chunks whenever the dim spans more than
        one file chunk), then ``time``.

    Raises
    ------
    ValueError
        If even one file chunk does not fit the budget.

    Examples
    --------
    >>> import tempfile, fabric.data, fabric.io
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = fabric.io.to_archive(fabric.data.load_sample(), f"{d}/h.nc")
    ...     choose_chunks(path, "64MiB")
    {'time': 32, 'contact': 256}
    """
    budget = _as_bytes(memory_budget)
    sizes, file_chunks, cells = _layout(ds_or_path)
    if variables is not None:
        variables = list(variables)
        missing = [v for v in variables if v not in cells]
        if missing:
            raise MissingVariable(f"variables {missing} are not (time, contact) variables of the archive", missing)
        cells = {v: cells[v] for v in variables}
    per_cell = overhead * (sum(cells.values()) + extra_bytes_per_cell)
    n_t, n_c = sizes.get("time", 1), sizes.get("contact", 1)
    ft, fc = min(file_chunks["time"], max(n_t, 1)), min(file_chunks["contact"], max(n_c, 1))
    chosen = {}
    t = time if time is not None else ft
    if contact is not None:
        c = contact
    else:
        # at most half the dim: never one chunk over all contacts when there are several
        most = max(1, math.ceil(n_c / fc) // 2)
        fit = int(budget // max(per_cell * t * fc, 1))
        if fit < 1:
            raise ValueError(
                f"memory budget {format_bytes(budget)} is below one file chunk: {t} snapshots x {fc} "
                f"contacts x {per_cell:.0f} B = {format_bytes(int(per_cell * t * fc))}; raise it"
            )
        c = fc * min(most, fit)
    if time is None:
        fit_t = int(budget // max(per_cell * c * ft, 1))
        t = ft * max(1, min(math.ceil(n_t / ft), fit_t))
    chosen["time"], chosen["contact"] = int(t), int(c)
    for dim, length in chosen.items():
        if length < 1:
            raise ValueError(f"chunk length along {dim!r} must be positive, not {length}")
    return chosen


# ---------------------------------------------------------------------------------------
# Schedulers and progress
# ---------------------------------------------------------------------------------------


def _is_address(scheduler) -> bool:
    return isinstance(scheduler, str) and ("://" in scheduler or ":" in scheduler)


#: The ``scheduler=`` values that name dask's local schedulers.
_LOCAL = {None: "threads", "threads": "threads", "threading": "threads",
          "processes": "processes", "synchronous": "synchronous", "sync": "synchronous"}


def _local_get(name: str):
    """dask's function for its local scheduler ``name`` ("threads", "processes",
    "synchronous"): the same scheduler as the name, but given by name dask's
    ``get_scheduler`` first imports dask.distributed to look for a Client (0.3-0.6 s of a
    new process, as of dask 2026.11)."""
    if name == "processes":
        import dask.multiprocessing

        return dask.multiprocessing.get
    import dask.local
    import dask.threaded

    return dask.threaded.get if name == "threads" else dask.local.get_sync


def _local_graph(scheduler):
    """Where ``scheduler`` is one of dask's local schedulers: its rechunks are "tasks" (the
    only method they run; asked to choose, dask imports dask.distributed to look for a
    Client, 0.3-0.6 s and ~15 MiB of a new process)."""
    if isinstance(scheduler, str | None) and scheduler in _LOCAL:
        return dask.config.set({"array.rechunk.method": "tasks"})
    return contextlib.nullcontext()


@contextlib.contextmanager
def _scheduler(scheduler, progress: bool, n_blocks: int, label: str):
    """Run the enclosed computations on ``scheduler``; yields ``(client, bar)``: the
    distributed Client or None, and the :class:`BlockProgress` (None without ``progress``).

    ``None``/``"threads"``, ``"processes"``, ``"synchronous"``: dask's local schedulers.
    A scheduler address or a ``distributed.Client``: that cluster (a Client made here is
    closed on exit; the cluster is left running); its dashboard link is printed.
    """
    if scheduler in _LOCAL:
        bar = BlockProgress(n_blocks, label) if progress else None
        with dask.config.set(scheduler=_local_get(_LOCAL[scheduler])), (bar or contextlib.nullcontext()):
            yield None, bar
        return
    try:
        import distributed
    except ImportError as err:  # pragma: no cover - distributed is a test dependency
        raise ImportError("a scheduler address needs dask.distributed: pip install distributed") from err
    if isinstance(scheduler, distributed.Client):
        client, own = scheduler, False
    elif _is_address(scheduler):
        client, own = distributed.Client(scheduler, set_as_default=False), True
    else:
        raise ValueError(
            f"scheduler must be 'threads', 'processes', 'synchronous', a scheduler address "
            f"(tcp://host:port) or a distributed.Client, not {scheduler!r}"
        )
    try:
        if progress:
            n_workers = len(client.scheduler_info().get("workers", {}))
            print(f"{label}: dask.distributed scheduler {client.scheduler.address} ({n_workers} workers); "
                  f"dashboard: {client.dashboard_link}", file=sys.stderr, flush=True)
        # dask's local callbacks do not see a cluster's tasks: the bar moves by whole blocks
        bar = BlockProgress(n_blocks, label) if progress else None
        with dask.config.set(scheduler=client), (bar or contextlib.nullcontext()):
            yield client, bar
    finally:
        if own:
            client.close()


def _computed_blocks(lazy: xr.Dataset, length: int, client, bar: BlockProgress | None = None):
    """Time blocks of ``lazy``, computed one after another (a whole number of dask time
    chunks each, so no chunk is computed twice). On a cluster the next block is computed
    while this process writes the current one; a failure cancels it and propagates.
    ``bar`` advances by one per block computed."""
    n = lazy.sizes.get("time", 0)
    starts = list(range(0, n, length))

    def piece(start):
        return lazy.isel(time=slice(start, min(n, start + length)))

    if client is None:
        for start in starts:
            block = compute_waiting(piece(start))  # waits for every task before an error propagates
            release_memory()
            if bar is not None:
                bar.advance()
            yield block
        return
    pending = client.compute(piece(starts[0])) if starts else None
    try:
        for k in range(len(starts)):
            current = pending
            pending = client.compute(piece(starts[k + 1])) if k + 1 < len(starts) else None
            block = current.result()
            del current
            if bar is not None:
                bar.advance()
            yield block
            del block
            release_memory()
    finally:
        if pending is not None:
            pending.cancel()


def _write(lazy: xr.Dataset, out, length: int, client, bar: BlockProgress | None, **kwargs) -> Path:
    """Stream ``lazy`` to the archive ``out`` in time blocks of ``length`` snapshots."""
    if client is not None:
        client.run(set_chunk_cache, CHUNK_CACHE)  # the workers read the input
    blocks = _computed_blocks(lazy, length, client, bar)
    with small_chunk_cache():
        return to_archive(blocks, out, chunks={"time": length, **kwargs.pop("chunks", {})}, **kwargs)


def _parallelism(client) -> int:
    if client is not None:
        return max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info().get("workers", {}).values()))
    return max(1, dask.config.get("num_workers", None) or os.cpu_count() or 1)


# ---------------------------------------------------------------------------------------
# Decomposition
# ---------------------------------------------------------------------------------------


def _decomposed(ds: xr.Dataset, motions: Sequence[str], **decompose_kwargs) -> xr.Dataset:
    """``ds`` with ``motions`` added: those already in it (a decomposed archive) kept."""
    from .decompose import decompose

    missing = [m for m in motions if m not in ds]
    if not missing:
        return ds
    return decompose(ds, missing, **decompose_kwargs)


def _contact_coords(ds: xr.Dataset) -> list[str]:
    return [c for c in ds.coords if set(ds[c].dims) <= {"time", "contact", "i", "j"}]


@renamed_arguments(engine="backend")
def decompose_archive(
    archive: str | os.PathLike,
    out: str | os.PathLike,
    motions: Iterable[str] | str | None = None,
    *,
    keep: Iterable[str] = DEFAULT_KEEP,
    memory_budget: str | int = DEFAULT_BUDGET,
    chunks: Mapping[str, int] | None = None,
    scheduler: str | Any | None = None,
    progress: bool = True,
    compression: str | None = None,
    level: int | None = None,
    shuffle: bool | None = None,
    complevel: int | None = None,
    **decompose_kwargs: Any,
) -> Path:
    """Decompose every contact of an archived history into a new archive, streaming.

    Parameters
    ----------
    archive : path
        A fabric archive (:func:`fabric.io.to_archive`) with the inputs of
        :func:`fabric.decompose`.
    out : path
        The new archive of the motions; replaced atomically when complete (a failed run
        leaves it as it was).
    motions : list of str or str, optional
        Motions to compute (default all; a comma-separated string is accepted).
    keep : iterable of str
        Input variables copied beside the motions where present (default ``active``,
        ``normal``, the radii and ``force_normal``: what the analyses need).
    memory_budget : str or int
        Memory of one task (:func:`choose_chunks`).
    chunks : mapping, optional
        Override the dask ``contact`` length (``time`` is always the file's time chunk:
        the block ``to_archive`` writes at once, so no chunk is computed twice).
    scheduler : str or distributed.Client, optional
        ``"threads"`` (default), ``"processes"``, ``"synchronous"``, a dask.distributed
        scheduler address (``tcp://host:port``) or a ``distributed.Client``.
    progress : bool
        Progress on stderr: a bar redrawn in place on a terminal, else a line per computed
        block (and, on a cluster, its dashboard link).
    compression, level, shuffle, complevel
        The output's codec, as for :func:`fabric.io.to_archive` (default zstd 1, no
        shuffle; ``complevel=N`` is the legacy zlib N + shuffle).
    **decompose_kwargs
        Passed to :func:`fabric.decompose` (``normalize``, ``backend``, ``dtype``, ...; ``engine`` is the deprecated spelling of ``backend``).

    Returns
    -------
    pathlib.Path
        ``out``.

    Notes
    -----
    Memory: one task per thread at about ``memory_budget``, plus in this process one
    output time block (all contacts x the output variables) and the copy ``to_archive``
    writes from. The block is the file's time chunk, halved until it fits
    ``memory_budget`` (snapshots of ~10^5 contacts: 8 instead of 16); it is also the
    output's time chunk and the dask time chunk. It does not grow with the number of
    snapshots.
    """
    motion_list(motions)  # unknown names: an error before anything is opened
    codec = resolve_codec(compression, level, shuffle, complevel)
    refuse_input_as_output(out, [archive])
    with small_chunk_cache():
        return _decompose_archive(archive, out, motions, keep, memory_budget, chunks, scheduler, progress,
                                  codec, decompose_kwargs)


def _decompose_archive(archive, out, motions, keep, memory_budget, chunks, scheduler, progress, codec,
                       decompose_kwargs) -> Path:
    sizes, file_chunks, _ = _layout(archive)
    header = open_archive(archive)  # lazy: to know the variables and their sizes
    try:
        motions = motion_list(motions, is_planar(header))
        reads = variables_read(header, motions, **{k: v for k, v in decompose_kwargs.items()
                                                   if k in ("geometry", "effective_radii")})
        keep = [k for k in keep if k in header.data_vars and k not in motions]
        extra = motion_bytes(motions)
        if set(shape_variables(header)) <= set(reads):
            # particle shapes: read whole per time block; the two curvature tensors they give are per contact
            reads = [r for r in reads if "contact" in header[r].dims]
            extra += 2 * 9 * 8
        t = min(file_chunks["time"], max(sizes.get("time", 1), 1))
        # The writer holds one output time block of every contact (and a copy of it while
        # it is written): halve the block (a divisor of the file's time chunk, so the
        # HDF5 chunks still align) until it fits the budget too.
        out_cell = extra + sum(_layout_cells(header, keep).values())
        while t > 1 and t % 2 == 0 and t * sizes.get("contact", 0) * out_cell > _as_bytes(memory_budget):
            t //= 2
        chosen = choose_chunks(archive, memory_budget, variables=sorted(set(reads) | set(keep)),
                               extra_bytes_per_cell=extra, time=t, contact=(chunks or {}).get("contact"))
    finally:
        header.close()
    ds = open_archive(archive, chunks=chosen)
    try:
        result = _decomposed(ds, motions, **decompose_kwargs)
        wanted = [*keep, *(m for m in motions if m in result)]
        result = result[wanted]
        result = result.drop_vars([c for c in result.coords if c not in _contact_coords(result)])
        result.attrs = {**ds.attrs, "fabric_pipeline": f"decompose_archive of {Path(archive).name}: "
                        f"{', '.join(m for m in motions if m in result)}"}
        n_blocks = math.ceil(sizes.get("time", 0) / t) if t else 0
        with _scheduler(scheduler, progress, n_blocks, "fabric decompose") as (client, bar):
            _write(result, out, t, client, bar,
                   chunks={"contact": file_chunks["contact"]}, compression=codec)
    finally:
        ds.close()
    return Path(out)


# ---------------------------------------------------------------------------------------
# Summary
# ---------------------------------------------------------------------------------------


def _magnitude(v: xr.DataArray, name: str) -> xr.DataArray:
    from .analyses.common import norm

    # rolling_2: three scalars, not a vector: the finite ones (as rolling_sliding)
    return norm(v, skipna=name == "rolling_2")


def _summary_motions(ds: xr.Dataset, motions, rolling: str) -> tuple[str, ...]:
    """The motions a summary computes: sliding, the rolling measure and those shown."""
    shown = motion_list(motions, is_planar(ds)) if motions is not None else ()
    return tuple(dict.fromkeys(["sliding", rolling, *shown]))


def summary_variables(ds: xr.Dataset, motions: Iterable[str] | str | None = None,
                      rolling: str = "rolling_3", increments: bool | str = False) -> list[str]:
    """The variables of ``ds`` that :func:`summary_dataset` reads, in the order of ``ds``.

    The motions already in ``ds``, the inputs of the others (:func:`fabric.decompose.variables_read`),
    ``normal`` and ``active``, and the radii for ``rolling="rolling_1"`` (its length R*).
    With ``increments`` that are configuration increments on ``ds``
    (:func:`fabric.analyses.increment_kind`), also what those read: ``orientation`` (2D:
    ``angle``), the radii and ``overlap``, and for walls the wall's velocity and spin, the
    contact point (or the positions and ``arm_p``) and the periodic cell; the only
    variables not over ``contact`` are these.
    """
    from .analyses.increments import increment_kind, variables_read as increment_reads

    needed = _summary_motions(ds, motions, rolling)
    present = {m for m in needed if m in ds}
    reads = (set(variables_read(ds, [m for m in needed if m not in present])) | present
             | ({"normal", "active"} & set(ds.data_vars))
             | ({"radius_p", "radius_q"} & set(ds.data_vars) if rolling == "rolling_1" else set()))
    if increments and increment_kind(ds, increments, rolling) == "configuration":
        reads |= increment_reads(ds)
        return [v for v in ds.data_vars if v in reads]
    return [v for v in ds.data_vars if v in reads and "contact" in ds.variables[v].dims]


def summary_dataset(
    ds: xr.Dataset,
    motions: Iterable[str] | str | None = None,
    *,
    rolling: str = "rolling_3",
    fabric: bool = True,
    histograms: bool = False,
    bins: Sequence[float] | None = None,
    **classify_kwargs: Any,
) -> xr.Dataset:
    """The per-snapshot summary of a contact history, lazily on dask input.

    Parameters
    ----------
    ds : xarray.Dataset
        Contacts (decomposed or not: motions already present are used, the others are
        computed with :func:`fabric.decompose`).
    motions : list of str or str, optional
        Motions whose mean magnitude over the active contacts is reported (default
        ``sliding`` and ``rolling``); ``sliding`` and ``rolling`` are always computed.
    rolling : {"rolling_3", "rolling_1", "rolling_2"}
        Rolling measure compared with sliding (:func:`fabric.analyses.rolling_sliding.classify`).
    fabric : bool
        Add the contact-normal fabric tensor ``<n n>`` (needs ``normal``).
    histograms : bool
        Add the distribution of ``|rolling| / |sliding|`` (``ratio_fraction``).
    bins : sequence of float, optional
        Its bin edges (default ``logspace(-3, 3, 25)``).
    **classify_kwargs
        ``threshold``, ``relative_to``, ``ratio``, ... (:func:`~fabric.analyses.rolling_sliding.classify`).

    Returns
    -------
    xarray.Dataset
        Over ``time``: ``fraction (time, motion)`` of rolling, sliding and quiescent
        contacts with ``n_classified``; ``fabric_normal (time, i, j)`` with
        ``n_contacts``; ``mean_<motion>`` for each motion; ``ratio_fraction (time,
        ratio)`` with ``histograms``. Reductions over ``contact`` are sums of per-block
        partial results, so no task needs a whole snapshot, except the median sliding rate
        of the default threshold, which gathers one float per contact of a time chunk.
        With ``increments=``, the attribute ``increment_kind`` says which increments were
        classified: ``"configuration: ..."`` where ``ds`` has ``orientation`` (2D:
        ``angle``; :func:`fabric.analyses.increment_kind`), ``"rates: ..."`` otherwise.
    """
    from .analyses import summary as _summary
    from .analyses.increments import increment_kind

    shown = motion_list(motions, is_planar(ds)) if motions is not None else ("sliding", rolling)
    needed = tuple(dict.fromkeys(["sliding", rolling, *shown]))
    dec = _decomposed(ds, needed)
    if _summary.covers(dec, rolling, shown, classify_kwargs):
        res = _summary.one_pass(dec, rolling=rolling, shown=shown, fabric=fabric, histograms=histograms, bins=bins,
                                **classify_kwargs)
    else:
        res = _composed_summary(dec, rolling, shown, fabric, histograms, bins, classify_kwargs)
    res = res.drop_vars([c for c in res.coords if "contact" in res.variables[c].dims])
    if classify_kwargs.get("increments") and "step" in ds.coords and ds["step"].dims == ("time",):
        res = _interval_steps(res, ds["step"])
    kind = increment_kind(ds, classify_kwargs.get("increments", False), rolling)
    res.attrs = {
        "title": "granular-fabric summary of a contact history",
        "rolling": rolling,
        "motions": ", ".join(shown),
        **{k: str(v) for k, v in classify_kwargs.items()},
        **({} if kind is None else {"increment_kind": f"{kind}: {_INCREMENT_KINDS[kind]}"}),
        **{k: v for k, v in ds.attrs.items() if k in ("source", "engine", "engine_version")},
    }
    return res


#: What each kind of increment in a summary's ``increment_kind`` attribute is.
_INCREMENT_KINDS = {
    "configuration": "from the two configurations of each persisting contact (orientations, "
                     "fabric.kinematics.increments)",
    "rates": "the trapezoid integral of the sampled rates (fabric.cautions: sparse snapshots)",
}


def _interval_steps(res: xr.Dataset, step: xr.DataArray) -> xr.Dataset:
    """``step_start``, ``step_end`` (integers) of each snapshot interval of an increments
    summary, in place of a ``step`` that no interval midpoint has (NaN, float64)."""
    res = res.drop_vars("step", errors="ignore")
    return res.assign_coords(
        step_start=("time", step.data[:-1], {"long_name": "step at the start of the snapshot interval"}),
        step_end=("time", step.data[1:], {"long_name": "step at the end of the snapshot interval"}),
    )


def _composed_summary(dec, rolling, shown, fabric, histograms, bins, classify_kwargs) -> xr.Dataset:
    """:func:`summary_dataset` composed from the analyses, for every option (the one-pass
    path of ``fabric.analyses.summary`` gives the same numbers where it applies)."""
    from .analyses import active_mask, rolling_sliding, tensors

    active = active_mask(dec)
    res = xr.Dataset()
    frac = rolling_sliding.fractions(dec, rolling=rolling, **classify_kwargs)
    res["fraction"] = frac.reset_coords("count", drop=True)
    res["n_classified"] = frac["count"].reset_coords(drop=True).assign_attrs(
        units="1", long_name="number of classified contacts")
    if fabric and "normal" in dec:
        F = tensors.fabric_tensor(dec, "normal")
        res["fabric_normal"] = F.reset_coords("n_contacts", drop=True)
        res["n_contacts"] = F["n_contacts"].reset_coords(drop=True)
    count = active.sum("contact")
    for m in shown:
        mag = _magnitude(dec[m], m).where(active)
        mean = mag.sum("contact") / count.where(count > 0)
        units = dec[m].attrs.get("units", "")
        res[f"mean_{m}"] = mean.assign_attrs(units=units, long_name=f"mean |{m}| over the active contacts",
                                             reference=dec[m].attrs.get("reference", ""))
    if histograms:
        dist = rolling_sliding.ratio_distribution(dec, rolling, bins=bins, **classify_kwargs)
        res["ratio_fraction"] = dist
    return res


def summarize(
    archive: str | os.PathLike,
    out: str | os.PathLike,
    motions: Iterable[str] | str | None = None,
    *,
    rolling: str = "rolling_3",
    fabric: bool = True,
    histograms: bool = False,
    bins: Sequence[float] | None = None,
    memory_budget: str | int = DEFAULT_BUDGET,
    chunks: Mapping[str, int] | None = None,
    scheduler: str | Any | None = None,
    progress: bool = True,
    compression: str | None = None,
    level: int | None = None,
    shuffle: bool | None = None,
    **classify_kwargs: Any,
) -> Path:
    """Summarize an archived history over time into a netCDF file, streaming.

    Opens ``archive`` lazily, decomposes what is not decomposed yet, classifies every
    contact (rolling, sliding, quiescent), reduces over the contacts per snapshot and
    writes the result time block by time block (:func:`summary_dataset` for what is in
    it).

    Parameters
    ----------
    archive : path
        A fabric archive: contacts with the inputs of :func:`fabric.decompose`, or the
        output of :func:`decompose_archive`.
    out : path
        The summary (a fabric archive over ``time``: ``fabric.open_archive`` reads it);
        replaced atomically when complete.
    motions, rolling, fabric, histograms, bins, **classify_kwargs
        See :func:`summary_dataset`.
    memory_budget : str or int
        Memory of one task (:func:`choose_chunks`).
    chunks : mapping, optional
        Override the dask chunk lengths (``time``, ``contact``).
    scheduler : str or distributed.Client, optional
        As in :func:`decompose_archive`.
    progress : bool
        As in :func:`decompose_archive`.
    compression, level, shuffle
        The summary's codec, as for :func:`fabric.io.to_archive` (default zstd 1).

    Returns
    -------
    pathlib.Path
        ``out``.

    Notes
    -----
    The output is written in blocks of whole dask time chunks (at least as many as there
    are threads, up to :data:`SUMMARY_BLOCK` snapshots), so the summary of a history too
    long for memory is never held whole.
    """
    codec = resolve_codec(compression, level, shuffle)
    refuse_input_as_output(out, [archive])
    with small_chunk_cache():
        return _summarize(archive, out, motions, rolling, fabric, histograms, bins, memory_budget, chunks,
                          scheduler, progress, codec, classify_kwargs)


#: Snapshots per written block of ``summarize`` (at most; at least one dask time chunk per thread).
SUMMARY_BLOCK = 2048


def _summarize(archive, out, motions, rolling, fabric, histograms, bins, memory_budget, chunks, scheduler,
               progress, codec, classify_kwargs) -> Path:
    sizes, file_chunks, _ = _layout(archive)
    header = open_archive(archive)
    try:
        reads = summary_variables(header, motions, rolling, classify_kwargs.get("increments", False))
        extra = motion_bytes(m for m in _summary_motions(header, motions, rolling) if m not in header)
        # (the particles' orientations a task of configuration increments also reads: one time
        # chunk of them, not counted in the budget)
        chosen = choose_chunks(archive, memory_budget, variables=[v for v in reads if "contact" in header[v].dims],
                               extra_bytes_per_cell=extra, **dict(chunks or {}))
    finally:
        header.close()
    ds = open_archive(archive, chunks=chosen)
    try:
        if classify_kwargs.get("increments") and "step" in ds.coords:  # for the stride check (fabric.cautions)
            ds = ds.assign_coords(step=ds["step"].compute())
        with _local_graph(scheduler):
            res = summary_dataset(ds[reads], motions, rolling=rolling, fabric=fabric, histograms=histograms,
                                  bins=bins, **classify_kwargs)
        res.attrs["fabric_pipeline"] = f"summarize of {Path(archive).name}"
        n_t = sizes.get("time", 0)
        with _scheduler(scheduler, False, 1, "") as (probe, _):
            k = _parallelism(probe)
        # A whole number of dask time chunks per written block (no chunk computed twice):
        # at least one per thread, and up to SUMMARY_BLOCK snapshots (the summary of a
        # snapshot is a few hundred bytes), so that each computation has enough tasks to
        # keep one thread reading while the others reduce.
        n_chunks = math.ceil(n_t / chosen["time"]) if n_t else 1
        block = chosen["time"] * max(1, min(n_chunks, max(k, SUMMARY_BLOCK // chosen["time"])))
        n_blocks = math.ceil(n_t / block) if n_t else 0
        with _scheduler(scheduler, progress, n_blocks, "fabric summarize") as (client, bar):
            _write(res, out, block, client, bar, compression=codec)
    finally:
        ds.close()
    return Path(out)
