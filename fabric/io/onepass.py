"""Dumps to archive and summary in one pass: a series cut into ranges, each read once.

:func:`fabric.io.convert.convert` with ``summary=`` runs through here. The series is cut
into contiguous ranges of snapshots (:func:`plan`); each range is read, gathered, and, for
the summary, decomposed and reduced (:func:`convert_range`), in this process or in worker
processes (``workers=``) or on a dask.distributed cluster (``scheduler=``); the results
come back in order (:func:`ranges_in_order`, a bounded number in flight, so memory stays
flat) to one writer.

Cuts that do not matter. Each range reads one snapshot beyond either end (the reader's
halo) where a snapshot's values depend on its neighbours (the cell rate from box
differences, :func:`fabric.io.frames.three_point_rate`), so every snapshot gets the
values a read of the whole series gives, bit for bit, wherever the series is cut. The
ranges are a function of the series and ``block`` alone (not of the number of workers),
and each range yields the same blocks in any process, so the archive is the same, column
order included, for any number of workers.

Summary. Each block is summarised by :func:`fabric.pipeline.summary_dataset` on the
variables ``fabric summarize`` reads (:func:`summary_inputs`); the per-block summaries are
the per-snapshot rows of the summary of the whole history, since every reduction is over
the contacts of one snapshot.

The seam for an archive of parts: :func:`write_range` writes one range to one complete
single-file archive (and optionally its summary), as a worker of a directory-of-parts
archive would.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import threading
import warnings
from collections import deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from .caught import raised_again, recorded

__all__ = ["Job", "Range", "RangeResult", "listed", "plan", "read_range", "convert_range", "write_range",
           "part_range", "process_pool", "ranges_in_order", "summary_inputs", "summarise_block"]


@dataclass(frozen=True)
class Range:
    """Snapshots with steps (LAMMPS, LIGGGHTS) or times [s] (YADE) in ``[start, stop)``;
    None: from the series' start, to its end."""

    start: float | None
    stop: float | None


@dataclass(frozen=True)
class Job:
    """What every range of one conversion shares (picklable: it goes to the workers).

    ``engine``, ``sources`` (the reader's positional arguments) and ``options`` (its
    keywords) as for :func:`fabric.io.convert.convert`; ``block``: snapshots per block;
    ``summary``: keywords of :func:`fabric.pipeline.summary_dataset`, or None for no
    summary; ``archive``: return the blocks themselves (False: the summary alone).
    """

    engine: str
    sources: tuple
    options: Mapping[str, Any]
    block: int
    summary: Mapping[str, Any] | None = None
    archive: bool = True


@dataclass
class RangeResult:
    """One range, converted: its blocks (if the job keeps them), their summaries (if asked),
    the files it parsed, and the warnings raised while reading (re-raised by the consumer)."""

    blocks: list = field(default_factory=list)
    summaries: list = field(default_factory=list)
    files: list = field(default_factory=list)
    caught: list = field(default_factory=list)
    #: The part file the worker wrote the blocks to (:func:`part_range`), with its snapshots.
    part: str | None = None
    part_snapshots: int = 0
    #: Its :class:`fabric.io.parts.PartDescription`, read here: the committing process need not open it.
    description: Any = None

    @property
    def n_snapshots(self) -> int:
        if self.part is not None:
            return self.part_snapshots
        return sum(s.sizes.get("time", 1) for s in (self.blocks or self.summaries))


# ----------------------------------------------------------------------------- the cut


def listed(job: Job) -> Job:
    """``job`` with its LAMMPS/LIGGGHTS dump series listed once (:class:`fabric.io.dump_series.Listing`):
    every range then reads its own files without globbing and ``stat``-ing the whole series
    again (which made a conversion quadratic in the series' length). Damaged or empty files
    are left out (or refused, with ``strict``) here, once, as a read of the whole series does.
    """
    if job.engine == "yade":
        return job
    from dataclasses import replace

    from .dump_series import listing

    strict, skip_bad = bool(job.options.get("strict")), bool(job.options.get("skip_bad"))
    atoms, contacts = job.sources
    options = dict(job.options)
    if options.get("wall_contacts") is not None:
        options["wall_contacts"] = listing(options["wall_contacts"], "ENTRIES", "wall contacts", strict, skip_bad)
    return replace(job, sources=(listing(atoms, "ATOMS", "atoms", strict, skip_bad),
                                 listing(contacts, "ENTRIES", "contacts", strict, skip_bad)), options=options)


def plan(job: Job, start: float | None = None, aligned: bool = False) -> list[Range]:
    """The ranges of the series from ``start`` (a step, or a YADE time; None: the beginning).

    LAMMPS/LIGGGHTS: runs of whole files (those sharing a first step read together) of
    about ``block`` snapshots (counted in the first file), the first one cut at ``start``;
    ``aligned``: not cut, the ranges from the one holding ``start`` on are those of the
    whole series (a resumed conversion reads the blocks an uninterrupted one reads: the
    same columns and summary bits; the snapshots before ``start`` in the first are read
    again). YADE: runs of ``block`` snapshots. A series in one file is one range.
    """
    if job.engine == "yade":
        from .sources import expand
        from .yade import snapshot_times

        files = expand(job.sources[0], "YADE snapshots")
        timed = snapshot_times(files, bool(job.options.get("strict")), job.sources[0])
        times = [t for t, _ in timed if start is None or t >= start]
        cuts = times[::max(1, int(job.block))]
        return [Range(float(a), float(b) if b is not None else None)
                for a, b in zip(cuts, [*cuts[1:], None])] or [Range(start, None)]
    from .dump_text import read_text
    from .dump_series import DumpSeries

    series = DumpSeries(job.sources[0], "ATOMS", "atoms", bool(job.options.get("strict")), None)
    firsts = series.firsts
    if len(firsts) == 1:
        return [Range(start, None)]
    per_unit = max(1, sum(read_text(f)[0].count(b"ITEM: TIMESTEP") for f in series.units[0]))
    step = max(1, int(job.block) // per_unit)
    u0 = 0 if start is None else max(int(np.searchsorted(firsts, start, side="right")) - 1, 0)
    if aligned:
        u0 -= u0 % step
    starts = [int(firsts[u]) for u in range(u0, len(firsts), step)]
    if start is not None and not aligned:
        starts[0] = max(starts[0], int(start))
    return [Range(a, b) for a, b in zip(starts, [*starts[1:], None])]


# ----------------------------------------------------------------------------- one range


def read_range(job: Job, rng: Range, on_file=None) -> Iterator[xr.Dataset]:
    """The reader's blocks of the snapshots in ``rng`` (neighbours read, not yielded)."""
    from .convert import ENGINES

    options = dict(job.options)
    if job.engine == "yade":
        options.update(start_time=rng.start, stop_time=rng.stop)
    else:
        options.update(start_step=None if rng.start is None else int(rng.start),
                       stop_step=None if rng.stop is None else int(rng.stop))
    yield from ENGINES[job.engine](*job.sources, block=int(job.block), on_file=on_file, **options)


def summary_inputs(ds: xr.Dataset, summary: Mapping[str, Any]) -> list[str]:
    """The variables ``fabric summarize`` reads of an archive like ``ds`` for
    these options (what :func:`fabric.pipeline.summarize` selects before
    :func:`~fabric.pipeline.summary_dataset`)."""
    from ..pipeline import summary_variables

    return summary_variables(ds, summary.get("motions"), summary.get("rolling", "rolling_3"),
                             summary.get("increments", False))


def summarise_block(block: xr.Dataset, summary: Mapping[str, Any]) -> xr.Dataset:
    """:func:`fabric.pipeline.summary_dataset` of one in-memory block, computed."""
    from ..pipeline import summary_dataset

    return summary_dataset(block[summary_inputs(block, summary)], **summary).compute()


def convert_range(job: Job, rng: Range) -> RangeResult:
    """Read, gather and (for a summary) decompose and summarise the snapshots of ``rng``.

    The worker function: top-level and given only picklable arguments, so that it runs
    in a process pool or on a dask worker. Warnings are caught and returned (the consumer
    raises them again, in order).
    """
    result = RangeResult()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for block in read_range(job, rng, on_file=lambda f, n: result.files.append(f)):
            if job.summary is not None:
                result.summaries.append(summarise_block(block, job.summary))
            if job.archive:
                result.blocks.append(block)
    result.caught = recorded(caught)
    return result


def write_range(job: Job, rng: Range, path: str | os.PathLike, summary_path: str | os.PathLike | None = None,
                **archive_options) -> tuple[Path, Path | None]:
    """Write the snapshots of ``rng`` to one complete single-file archive (a part).

    Parameters
    ----------
    job, rng
        As for :func:`convert_range`.
    path : path
        The part: what :func:`fabric.io.to_archive` writes (atomically) for these snapshots.
    summary_path : path, optional
        Their summary (needs ``job.summary``).
    **archive_options
        ``chunks``, ``compression``, ``level``, ``shuffle`` of :func:`fabric.io.to_archive`.

    Returns
    -------
    (pathlib.Path, pathlib.Path or None)
        The part and its summary.
    """
    from .archive import to_archive

    result = convert_range(job, rng)
    with raised_again() as again:
        again(result.caught)
    if not result.blocks:
        raise ValueError(f"range {rng} of the series holds no snapshot")
    part = to_archive(iter(result.blocks), path, **archive_options)
    written = None
    if summary_path is not None:
        if job.summary is None:
            raise ValueError("summary_path= needs a job with summary options")
        written = to_archive(iter(result.summaries), summary_path,
                             **{k: v for k, v in archive_options.items() if k != "chunks"})
    return part, written


def part_range(job: Job, rng: Range, staging: str, archive_options: Mapping[str, Any]) -> RangeResult:
    """:func:`convert_range`, with the blocks written by this process to one part file in
    ``staging`` (what :func:`fabric.io.parts.commit_part` takes) instead of sent back: the
    compression and the writing of each range run in its worker (every core), only the
    path, the part's manifest entry and layout (:func:`fabric.io.parts.describe_part`, read
    here so that the committing process does not open every part again) and the small
    summary return. The file is complete (written atomically by :func:`fabric.io.to_archive`)
    or absent."""
    import uuid

    from .archive import to_archive
    from .parts import describe_part

    result = convert_range(job, rng)
    if result.blocks:
        path = Path(staging) / f"range-{os.getpid()}-{uuid.uuid4().hex}.nc"
        to_archive(iter(result.blocks), path, **archive_options)
        result.description = describe_part(path)
        result.part, result.part_snapshots = str(path), sum(b.sizes.get("time", 1) for b in result.blocks)
        result.blocks = []
    return result


# ----------------------------------------------------------------------------- many ranges


def default_workers() -> int:
    """All the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def process_pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """``workers`` processes for :func:`ranges_in_order`, spawned by a forkserver (no
    inherited state; it imports the conversion's modules once, before forking them),
    starting now: a thread submits one :func:`_started` task a worker, so that the
    forkserver's imports and the workers' start (seconds, a process's first submit waits
    for them) run while this process lists and plans the series, which is serial time
    too (seconds at thousands of files). The caller shuts the pool down."""
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    if context.get_start_method() == "forkserver":
        context.set_forkserver_preload(["fabric.io.onepass", "fabric.io.convert", "fabric.pipeline"])
    pool = concurrent.futures.ProcessPoolExecutor(workers, mp_context=context)

    def start():
        try:
            for _ in range(workers):
                pool.submit(_started)
        except RuntimeError:  # shut down before its processes started (an error while listing)
            pass

    threading.Thread(target=start, name="fabric-workers-start", daemon=True).start()
    return pool


def _started() -> None:
    """A worker's first task: nothing (it makes the pool start its processes)."""


def ranges_in_order(job: Job, ranges: list[Range], workers: int = 1, scheduler=None,
                    in_flight: int | None = None, task=convert_range, task_args: tuple = (),
                    pool: concurrent.futures.Executor | None = None) -> Iterator[RangeResult]:
    """:func:`convert_range` of every range, yielded in order, warnings raised again.

    ``workers`` processes (spawned by a forkserver: no inherited state; ``pool``, a
    :func:`process_pool` started before, is used as they are, and left running), or
    this process for 1; or the dask.distributed cluster at ``scheduler`` (an address or
    a Client). At most ``in_flight`` ranges (default twice the workers) are submitted and
    not yet consumed, which bounds the memory. ``task(job, range, *task_args)`` replaces
    :func:`convert_range` (e.g. :func:`part_range`).
    """
    with raised_again() as again:
        for result in _results(job, ranges, workers, scheduler, in_flight, task, task_args, pool):
            again(result.caught)
            yield result
            del result


def _results(job, ranges, workers, scheduler, in_flight, task, task_args, pool):
    if scheduler is not None:
        yield from _on_cluster(job, ranges, scheduler, in_flight, task, task_args)
        return
    workers = max(1, min(int(workers), len(ranges)))
    if workers == 1:
        for rng in ranges:
            yield task(job, rng, *task_args)
        return
    with contextlib.ExitStack() as own:
        if pool is None:
            pool = own.enter_context(process_pool(workers))
        yield from _bounded(lambda rng: pool.submit(task, job, rng, *task_args), ranges,
                            in_flight or 2 * workers, lambda f: f.result(), lambda f: f.cancel())


def _on_cluster(job, ranges, scheduler, in_flight, task=convert_range, task_args=()):
    import distributed

    own = not isinstance(scheduler, distributed.Client)
    client = distributed.Client(scheduler, set_as_default=False) if own else scheduler
    try:
        n = max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info().get("workers", {}).values()))
        yield from _bounded(lambda rng: client.submit(task, job, rng, *task_args, pure=False), ranges,
                            in_flight or 2 * n, lambda f: f.result(), lambda f: f.cancel())
    finally:
        if own:
            client.close()


def _bounded(submit, ranges, limit: int, result, cancel):
    pending = deque()
    todo = iter(ranges)
    try:
        for rng in todo:
            pending.append(submit(rng))
            if len(pending) >= limit:
                break
        while pending:
            done = result(pending.popleft())
            nxt = next(todo, None)
            if nxt is not None:
                pending.append(submit(nxt))
            yield done
            del done
    finally:
        for f in pending:
            cancel(f)
