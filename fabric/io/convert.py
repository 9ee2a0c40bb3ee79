"""Batch conversion of a dump series into one netCDF archive: ``convert`` and ``fabric convert``.

The series is read block by block (:func:`fabric.io.lammps.iter_lammps`,
:func:`~fabric.io.lammps.iter_liggghts`, :func:`fabric.io.yade.iter_yade`) and streamed
into :func:`fabric.io.to_archive`, so memory is bounded by one block of snapshots (and
1 MiB of HDF5 chunk cache a variable), not by the history. Contacts that appear and disappear across blocks are matched to the
archive's columns by ``(p, q)``.

Checkpoints and resuming. The archive is committed (atomically, see
:mod:`fabric.io.archive`) every ``checkpoint`` snapshots, or every quarter of the
snapshots already archived once that is more (:func:`checkpoint_after`); an interrupted
conversion leaves the archive of its last checkpoint. Every commit after the first copies
the archive (copy-on-write): at fixed spacing the copies of a long conversion would grow
with the square of its length, at spacing growing with the archive they add up to at most
``1 / CHECKPOINT_GROWTH`` = 4 archive sizes, and an interruption loses at most a fifth. Converting again with ``mode="a"``
(``--append``) skips the snapshots already archived (files that hold only archived
steps are not even parsed) and appends the rest; appending a longer series to an
archive works the same way.

One pass. With ``summary=`` (``--summary``) the summary that ``fabric summarize`` would
give of the archive is written alongside, from the same parsed blocks
(:mod:`fabric.io.onepass`); ``out=None`` (``--no-archive``) writes it alone. The series is
cut into ranges of whole files, parsed, gathered and summarised in worker processes
(``workers=``, ``--workers``; all cores by default from :data:`PARALLEL_FROM` bytes of
input) or on a dask.distributed cluster (``--scheduler``), and written in order by this
process. Every range reads one snapshot beyond its ends, so cuts do not change any value.

Example::

    fabric convert lammps --atoms 'post/atoms_*.dump.gz' --contacts 'post/pairs_*.dump.gz' \\
        --dt 2e-6 -o history.nc
    fabric convert liggghts --atoms 'post/atoms_*.dump' --contacts 'post/pairs_*.dump' \\
        --wall-contacts 'post/walls_*.dump' --dt 1e-5 -o history.nc
    fabric convert yade --snapshots 'out/snap_*.npz' -o history.nc --append
    fabric convert yade --snapshots 'box/walls_*.npz' --walls drop -o spheres.nc
    fabric convert lammps --atoms 'post/atoms_*.dump' --contacts 'post/pairs_*.dump' --dt 2e-6 \\
        -o history.nc --summary summary.nc --workers 2
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import sys
import time as _time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from ..progress import on_terminal
from .archive import (ArchiveError, check_series, codec_of, open_archive, open_netcdf,
                      refuse_input_as_output, refuse_other_codec, resolve_codec, to_archive)
from .block_size import auto_block
from .join import replace_snapshot
from .lammps import iter_lammps, iter_liggghts
from .locking import archive_lock
from .onepass import Job, RangeResult, default_workers, listed, part_range, plan, process_pool, ranges_in_order
from .parts import codec as parts_codec
from .parts import commit_part, is_parts_archive, part_count, require_parts_archive
from .parts import replace_snapshot as replace_parts_snapshot
from .parts import create as create_parts
from .rigid_members import is_members
from .sources import Listed, expand_names
from .yade import iter_yade

try:  # optional: a nicer progress bar where tqdm is installed (not a dependency)
    from tqdm import tqdm as _tqdm
except ImportError:  # pragma: no cover - exercised where tqdm is absent
    _tqdm = None

__all__ = ["ENGINES", "convert", "archived_snapshots"]

#: engine name -> streaming reader (yields time blocks of the one-shot reader's dataset)
ENGINES = {"lammps": iter_lammps, "liggghts": iter_liggghts, "yade": iter_yade}

#: Snapshots per block where the series' counts cannot size it (the job's placeholder
#: until :func:`~fabric.io.block_size.auto_block` has), and per checkpoint.
DEFAULT_BLOCK = 64
DEFAULT_CHECKPOINT = 1024
#: Checkpoints at least this fraction of the archived snapshots apart.
CHECKPOINT_GROWTH = 0.25


def checkpoint_after(archived: int, checkpoint: int | None) -> float:
    """Snapshots to write before the next commit, with ``archived`` already committed.

    ``max(checkpoint, ceil(CHECKPOINT_GROWTH * archived))``; infinite (one commit at the
    end) for ``checkpoint`` None or 0. A commit copies the archive, so the copies of a
    conversion of N snapshots sum to at most about N / CHECKPOINT_GROWTH snapshots'
    worth, not N^2 / (2 checkpoint).
    """
    if not checkpoint:
        return np.inf
    return max(int(checkpoint), int(np.ceil(CHECKPOINT_GROWTH * archived)))

Source = "str | os.PathLike | Iterable[str | os.PathLike]"


def convert(
    engine: str,
    atoms: Source | None = None,
    contacts: Source | None = None,
    out: str | os.PathLike | None = None,
    *,
    block: int | None = None,
    progress: bool = True,
    report: bool | None = None,
    mode: str = "w",
    checkpoint: int | None = DEFAULT_CHECKPOINT,
    chunks: Mapping[str, int] | None = None,
    compression: str | None = None,
    level: int | None = None,
    shuffle: bool | None = None,
    complevel: int | None = None,
    summary: str | os.PathLike | None = None,
    summary_options: Mapping[str, Any] | None = None,
    workers: int | None = None,
    scheduler: str | Any | None = None,
    parts: bool = False,
    **reader_options: Any,
) -> Path | None:
    """Convert a series of dumps (or YADE snapshots) into one archive and its summary, in one pass.

    Parameters
    ----------
    engine : {"lammps", "liggghts", "yade"}
        Which reader: :func:`~fabric.io.read_lammps`, :func:`~fabric.io.read_liggghts`
        or :func:`~fabric.io.read_yade`, here in their streaming form.
    atoms : str, path or list
        The particle dumps (a path, glob pattern or list); for YADE, the recorder's
        snapshot files (which hold the contacts too; ``snapshots=`` is an alias).
    contacts : str, path or list
        The ``dump local`` contact files (LAMMPS, LIGGGHTS); not for YADE.
    out : str or path-like or None
        The archive. Its directory must exist. None (with ``summary=``): the summary alone.
        A parts archive (a directory, :mod:`fabric.io.parts`) is written as parts.
    parts : bool
        Write ``out`` as a parts archive (created if new; an existing one is appended to
        with ``mode="a"``): every worker compresses and writes its own ranges, each range
        one part committed in order, so writing runs on every core too.
    block : int, optional
        Snapshots read, assembled and handed to the archive at a time: the memory bound.
        Default: about :data:`~fabric.io.block_size.CONTACT_SNAPSHOTS` contact-snapshots a
        block, from the first snapshot's counts, at most 256 snapshots
        (:func:`~fabric.io.block_size.auto_block`; 64 for YADE). The archive and summary are
        the same for any ``block`` but for the last bits of sums over a block's contacts and
        the order of the ``contact`` columns.
    progress : bool
        Progress on stderr: on a terminal a bar (tqdm if installed), elsewhere a plain
        line every second.
    report : bool, optional
        The lines at the end: what was written, how fast, and where each input came from
        (default: as ``progress``).
    mode : {"w", "a"}
        ``"w"`` writes a new archive (replacing ``out``); ``"a"`` appends to it,
        skipping snapshots already archived (resume after an interruption), or creates it.
    checkpoint : int or None
        Commit the archive every this many snapshots, or every quarter of the archived
        snapshots once that is more (each commit after the first copies the archive: see
        :func:`checkpoint_after`); None or 0: only at the end, all or nothing. A parts
        archive commits each range as a part; its summary is appended on this schedule.
    chunks
        As for :func:`fabric.io.to_archive` (ignored on append).
    compression, level, shuffle, complevel
        The codec, as for :func:`fabric.io.to_archive`: default zstd 1 without shuffle;
        ``compression="zlib"`` for readers without zstd; ``complevel=N`` is the legacy
        zlib N + shuffle. On append the archive keeps its own codec.
    summary : str or path-like, optional
        Also write the summary (:func:`fabric.pipeline.summary_dataset`: rolling, sliding
        and quiescent fractions, the contact-normal fabric, mean motions) while parsing:
        what ``fabric summarize OUT`` gives of the archive, without reading it again. With
        ``mode="a"`` the summary is appended alongside the archive.
    summary_options : mapping, optional
        ``motions``, ``rolling``, ``fabric``, ``histograms``, ``bins`` and the classify
        options (``threshold``, ``relative_to``, ...) of
        :func:`~fabric.pipeline.summary_dataset`, as ``fabric summarize`` takes them.
    workers : int, optional
        Processes that parse, gather and summarise ranges of the series while this one
        writes (:mod:`fabric.io.onepass`); default all cores from :data:`PARALLEL_FROM`
        bytes of input on, else 1 (all in this process). The result is the same for any number.
    scheduler : str or distributed.Client, optional
        Run the ranges on this dask.distributed cluster (an address such as
        ``tcp://10.0.0.5:8786``, or a Client) instead of local processes.
    **reader_options
        Passed to the reader: e.g. ``dt``, ``time_origin``, ``erate``, ``keywords``,
        ``arms``, ``strict`` (see :func:`fabric.io.lammps.iter_lammps`);
        ``bodies`` and ``body_keywords`` (rigid bodies: ``compute rigid/local`` or
        ``compute multisphere`` dump files, counted in the progress bar; LAMMPS
        ``bodies="members"``: rebuilt from the atoms, :mod:`fabric.io.rigid_members`);
        for LIGGGHTS ``wall_contacts`` (the ``compute wall/gran/local`` dump files, counted
        in the progress bar), ``wall_keywords`` and ``walls`` (``"keep"`` or ``"drop"``), as
        for :func:`fabric.io.read_liggghts`; for YADE ``walls`` (``"keep"`` or ``"drop"``,
        as for :func:`fabric.io.read_yade`).

    Returns
    -------
    pathlib.Path or None
        The archive's path (None with ``out=None``).

    Raises
    ------
    ValueError
        Unknown engine, missing or superfluous file arguments, bad options; the readers'
        :class:`~fabric.io.dump.DumpError` (e.g. no ``ITEM: TIME`` and no ``dt``).
    FileNotFoundError
        No file matches a pattern (the message names it), or the output directory is missing.
    ArchiveError
        Appending data that do not fit the archive.

    Notes
    -----
    The archive equals ``to_archive(read_<engine>(...), out)`` except for the order of
    the ``contact`` columns (first appearance, block by block, instead of sorted by
    ``(p, q)``), the file's chunking along ``contact`` and the ``history`` attribute,
    whatever ``block``, ``workers`` and checkpoints, and also when the series is
    converted in parts (``mode="a"``): each block is read with its neighbour snapshots,
    and an append reads the archive's last snapshot again with its successor and
    replaces it (:func:`fabric.io.join.replace_snapshot`) where a cell rate from box
    differences was one-sided there.

    Examples
    --------
    >>> convert("lammps", "post/atoms_*.dump.gz", "post/pairs_*.dump.gz", "history.nc",
    ...         dt=2e-6, time_origin=0.08)  # doctest: +SKIP
    """
    name = str(engine).lower()
    if name not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
    if mode not in ("w", "a"):
        raise ValueError(f"mode must be 'w' or 'a', not {mode!r}")
    if block is not None and int(block) < 1:
        raise ValueError(f"block must be at least 1 snapshot, not {block}")
    if out is None and summary is None:
        raise ValueError("out= is required: the archive to write (or summary= for the summary alone)")
    if workers is not None and int(workers) < 1:
        raise ValueError(f"workers must be at least 1, not {workers}")
    codec = resolve_codec(compression, level, shuffle, complevel)  # a bad codec fails before parsing
    outputs = [Path(p) for p in (out, summary) if p is not None]
    for path in outputs:
        if not path.parent.is_dir():
            raise FileNotFoundError(f"cannot write {path}: directory {path.parent} does not exist")
    if len(outputs) == 2 and os.path.realpath(outputs[0]) == os.path.realpath(outputs[1]):
        raise ValueError(f"the archive and the summary are one file ({outputs[0]}): give two paths")
    out, summary = (Path(out) if out is not None else None), (Path(summary) if summary is not None else None)
    as_parts = out is not None and (bool(parts) or is_parts_archive(out))
    if as_parts and mode == "w" and out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ArchiveError(f"{out} exists: a parts archive is written into a new or empty directory (or give "
                           "mode='a' / --append to add parts to it)")
    summary_kwargs = _summary_kwargs(summary_options) if summary is not None else None

    stats: dict[str, os.stat_result] = {}  # the series listed once: each file globbed and stat-ed here only
    files, sources, reader_options = _sources(name, atoms, contacts, reader_options, stats)
    for path in outputs:
        _refuse_input_as_output(path, stats)
    if as_parts:
        create_parts(out)  # before the lock: its lock file is then inside the directory for every writer
    # One writer from reading what is archived to the last commit: a second conversion into
    # the same outputs waits, then appends to what this one committed (issue 12).
    with contextlib.ExitStack() as locks:
        for path in sorted(outputs, key=os.path.realpath):  # one order: two conversions cannot deadlock
            locks.enter_context(archive_lock(path))
        done = {path: (_archived_parts(path) if as_parts and path == out else _archived(path)) if mode == "a"
                else None for path in outputs}
        for path, found in done.items():
            if found is not None:
                refuse_other_codec(found["codec"], codec, path)  # before parsing, even if nothing is left to append
                if found["engine"] is not None and str(found["engine"]).lower() != name:
                    raise ArchiveError(f"cannot append {name} snapshots to the archive {path}: it holds "
                                       f"{found['engine']} data")
        start = _resume_from(name, done)

        n_bytes = sum(stats[f].st_size for f in files)
        # the worker processes start while the series is listed and planned (their count
        # capped by the ranges' below: one more idle worker at most costs its start)
        asked = _workers(workers, scheduler, len(files), n_bytes)
        pool = locks.enter_context(process_pool(asked)) if asked > 1 else None
        job = listed(Job(name, sources, dict(reader_options), int(block or DEFAULT_BLOCK), summary_kwargs,
                         archive=out is not None))
        if block is None:
            firsts = [getattr(s, "files", None) for s in job.sources]  # the listed series (LAMMPS, LIGGGHTS)
            job = dataclasses.replace(job, block=auto_block(name, firsts[0], firsts[-1]))
        ranges = plan(job, start, aligned=as_parts)  # (parts: a resume reads an uninterrupted run's blocks)
        n_workers = _workers(workers, scheduler, len(ranges), n_bytes)
        if n_workers != 1:
            _refuse_unpicklable(job)
        bar = _Progress(n_bytes, enabled=progress)
        started = _time.perf_counter()
        if as_parts:  # each worker compresses and writes its ranges as part files: committed in order here
            staging = out / ".staging"  # in the archive: on its file system, the commit is a rename
            # under the lock no other conversion runs: anything staged is a killed one's, never committed
            shutil.rmtree(staging, ignore_errors=True)
            staging.mkdir()
            results = ranges_in_order(job, ranges, n_workers, scheduler, task=part_range,
                                      task_args=(str(staging), {"chunks": chunks, "compression": codec}), pool=pool)
        else:
            results = ranges_in_order(job, ranges, n_workers, scheduler, pool=pool)
        try:
            if as_parts:
                _commit_parts(results, bar, out, summary, codec, done, checkpoint, stats)
            else:
                _write(_counted(results, bar, stats), out, mode, checkpoint, chunks, codec,
                       archived=0 if done.get(out) is None else len(done[out]["time"]), summary=summary,
                       summarized=0 if done.get(summary) is None else len(done[summary]["time"]),
                       joins={p: found["time"][-1] for p, found in done.items()
                              if found is not None and len(found["time"])})
        finally:
            results.close()
            bar.close()
    if progress if report is None else report:
        _summary(out, summary, done, bar, _time.perf_counter() - started, n_workers, scheduler)
    return out


def _summary_kwargs(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """``summary_options`` checked against :func:`fabric.pipeline.summary_dataset`'s keywords."""
    from ..schema import motion_list

    options = dict(options or {})
    if options.get("increments"):
        raise ValueError("summary_options: increments=True classifies differences between snapshots, which the "
                         "one-pass summary does not (it reduces each snapshot on its own): run fabric summarize "
                         "--increments on the archive")
    if options.get("motions") is not None:
        motion_list(options["motions"])  # unknown motions: an error before parsing
    return options


def _refuse_unpicklable(job: Job) -> None:
    """A clear error, before parsing, where an option cannot be sent to the workers."""
    import pickle

    for key, value in job.options.items():
        try:
            pickle.dumps(value)
        except (pickle.PicklingError, AttributeError, TypeError) as err:
            raise ValueError(f"{key}={value!r} cannot be sent to the worker processes ({err}): give a value that "
                             "pickles (a module-level function, not a lambda) or workers=1") from None


def _resume_from(name: str, done: Mapping[Path, dict | None]) -> float | None:
    """Where an append starts reading: the earliest last snapshot of the outputs (read again:
    its cell rate now has a successor), or the beginning if one output is new or empty."""
    if not done or any(found is None or not len(found["time"]) for found in done.values()):
        return None
    if name == "yade":
        return float(min(found["time"][-1] for found in done.values()))
    steps = [found.get("step") for found in done.values()]
    if any(s is None or not len(s) for s in steps):
        return None  # no steps to start from: read it all, archived snapshots are skipped
    return int(min(int(s[-1]) for s in steps))


#: Bytes of input from which ``workers=None`` means all cores: below, starting the worker
#: processes (imports, the kernels' cache) costs more than they save.
PARALLEL_FROM = 128e6


def _workers(workers: int | None, scheduler, n_ranges: int, n_bytes: int) -> int:
    """Worker processes for ``n_ranges`` ranges of ``n_bytes`` of input: as asked, else all
    cores from :data:`PARALLEL_FROM` bytes on (1 below); never more than the ranges."""
    if scheduler is not None:
        return 0
    if workers is None:
        workers = default_workers() if n_bytes >= PARALLEL_FROM else 1
    return max(1, min(int(workers), n_ranges))


def _refuse_input_as_output(out: Path, stats: Mapping[str, os.stat_result]) -> None:
    """:func:`fabric.io.archive.refuse_input_as_output` on the listed inputs, from their
    ``stat`` results (one ``stat`` of the output, not another of every input): it is told
    of the inputs that are the output's file, if any. Every input exists (it was listed), so
    a missing output is none of them."""
    try:
        out_file = os.stat(out)
    except OSError:
        return
    same = [f for f, st in stats.items() if os.path.samestat(out_file, st)]
    if same:
        refuse_input_as_output(out, same)


def _sources(name, atoms, contacts, options, stats: dict | None = None) -> tuple[list[str], tuple, dict]:
    """The files (for the progress total), the reader's positional arguments and its
    options, their file arguments listed (:func:`fabric.io.sources.expand_names`, each
    file's ``stat`` into ``stats``): the readers then take the lists, not the patterns."""
    if name == "yade":
        snapshots = options.pop("snapshots", None)
        if atoms is not None and snapshots is not None:
            raise ValueError("give the YADE snapshots once: atoms= or snapshots=")
        paths = atoms if atoms is not None else snapshots
        if paths is None:
            raise ValueError("convert yade needs the snapshot files: atoms= (or snapshots=) a pattern or list")
        if contacts is not None:
            raise ValueError("YADE snapshots hold the contacts: give atoms= (the snapshot files) and no contacts=")
        return expand_names(paths, "YADE snapshots", stats), (paths,), options
    if atoms is None or contacts is None:
        missing = " and ".join(w for w, v in (("atoms=", atoms), ("contacts=", contacts)) if v is None)
        raise ValueError(f"convert {name} needs {missing}: the particle (dump custom) and contact "
                         "(dump local) files, as paths, patterns or lists")
    atoms = Listed(expand_names(atoms, "atoms dump files", stats), stats)
    contacts = Listed(expand_names(contacts, "contacts dump files", stats), stats)
    files = [*atoms, *contacts]
    options = dict(options)
    if options.get("wall_contacts") is not None:
        if name != "liggghts":
            raise ValueError(f"wall_contacts= is for LIGGGHTS (compute wall/gran/local); convert {name} has no "
                             "separate wall dumps")
        options["wall_contacts"] = Listed(expand_names(options["wall_contacts"], "wall contacts dump files", stats),
                                          stats)
        files += options["wall_contacts"]
    if options.get("bodies") is not None and not (name == "lammps" and is_members(options["bodies"])):
        files += expand_names(options["bodies"], "bodies dump files", stats)
    return files, (atoms, contacts), options


def archived_snapshots(path: str | os.PathLike) -> dict[str, Any] | None:
    """Times and steps already in the archive at ``path``, a file or a parts archive (None if
    there is none): what a resumed conversion keeps."""
    path = Path(path)
    return _archived_parts(path) if is_parts_archive(path) else _archived(path)


def _archived(out: Path) -> dict[str, np.ndarray] | None:
    """Times and steps already in the archive at ``out`` (None if there is none)."""
    if not out.exists():
        return None
    if out.is_dir():  # before parsing: the summary and provenance read one file
        raise ArchiveError(f"{out} is a directory but not a parts archive: give a file name for a single-file "
                           "archive, or parts=True (--parts) and a new or empty directory for a parts archive")
    with open_netcdf(out, "r", shown_as=out) as nc:
        nc.set_auto_mask(False)
        found = {"time": np.asarray(nc["time"][:]) if "time" in nc.variables else np.empty(0)}
        found["step"] = np.asarray(nc["step"][:]) if "step" in nc.variables else None
        found["n_contact"] = len(nc.dimensions["contact"]) if "contact" in nc.dimensions else 0
        found["codec"] = codec_of(nc)
        found["engine"] = nc.getncattr("engine") if "engine" in nc.ncattrs() else None
    return found


def _archived_parts(out: Path) -> dict[str, Any] | None:
    """As :func:`_archived`, for a parts archive (times and steps from its parts, lazily);
    None for one without parts (new, or its first writer was killed before its first commit)."""
    if not out.exists():
        return None
    require_parts_archive(out)
    if not part_count(out):
        return None
    with open_archive(out) as ds:
        if "time" not in ds.dims:
            return {"time": np.empty(0), "step": None, "n_contact": 0, "codec": None, "engine": None}
        return {"time": ds["time"].values, "step": ds["step"].values if "step" in ds else None,
                "n_contact": ds.sizes.get("contact", 0), "codec": parts_codec(out),
                "engine": ds.attrs.get("engine")}


def _commit_parts(results: Iterator[RangeResult], bar: _Progress, out: Path, summary: Path | None, codec,
                  done: Mapping[Path, dict | None], checkpoint: int | None = DEFAULT_CHECKPOINT,
                  stats: Mapping[str, os.stat_result] | None = None) -> None:
    """Commit each range's part (:func:`fabric.io.parts.commit_part`), in order, and append
    the summary on the checkpoint schedule (:func:`checkpoint_after`, as for a single file:
    each append copies the summary, so once a range made the conversion quadratic in the
    series' length). A summary behind the archive is a state an interruption may leave: the
    resume reads from the earlier end (:func:`_resume_from`) and the parts' snapshots
    already archived are left out (:func:`_joined`). An append reads from the outputs' last
    snapshot again: snapshots an output holds are left out of what is added to it, and its
    last one (the join, now read with its successor) replaces its stored self where it
    differs, so an archive built in parts equals one built at once."""
    held = {path: found for path, found in done.items() if found is not None and len(found["time"])}
    summarized = len(held[summary]["time"]) if summary in held else 0
    pending: list[xr.Dataset] = []
    seen: set[str] = set()

    def flush() -> None:
        nonlocal summarized
        if pending:
            to_archive(iter(pending), summary, mode="a" if summary.exists() else "w", compression=codec)
            summarized += sum(b.sizes["time"] for b in pending)
            pending.clear()

    for result in results:
        _count_files(result, bar, seen, stats or {})  # (the bar and the closing report's MB/s: 0 here before)
        bar.snapshots(result.n_snapshots)
        if result.part is not None:
            part = _joined(Path(result.part), out, held.get(out))
            if part is not None:
                commit_part(out, part, description=result.description if part == Path(result.part) else None)
        if summary is not None and result.summaries:
            blocks = list(result.summaries)
            if summary in held:
                blocks = [_joined_block(b, summary, held[summary]) for b in blocks]
                blocks = [b for b in blocks if b.sizes["time"]]
            pending += blocks
            if sum(b.sizes["time"] for b in pending) >= checkpoint_after(summarized, checkpoint):
                flush()
    if summary is not None:
        flush()


def _joined_block(block: xr.Dataset, path: Path, held: Mapping[str, Any]) -> xr.Dataset:
    """``block`` without the snapshots the file at ``path`` holds, its join replaced there."""
    if held["time"][-1] in block["time"].values:
        replace_snapshot(path, block.sel(time=[held["time"][-1]]))
    return block.isel(time=~np.isin(block["time"].values, held["time"]))


def _joined(part: Path, out: Path, held: Mapping[str, Any] | None) -> Path | None:
    """The part without the snapshots the parts archive ``out`` holds (by step where both
    have steps, else by time), after its join is replaced in ``out`` from the part; None
    (and the file removed) if nothing is left."""
    if held is None:
        return part
    with open_archive(part) as ds:
        key = "step" if held.get("step") is not None and "step" in ds else "time"
        keep = ~np.isin(ds[key].values, held[key])
        if keep.all():
            return part
        join = np.flatnonzero(ds[key].values == held[key][-1])
        if len(join):
            replace_parts_snapshot(out, ds.isel(time=join[:1]).load())
        kept = ds.isel(time=keep).load() if keep.any() else None
    if kept is None:
        part.unlink()
        return None
    with open_netcdf(part, "r", shown_as=part) as nc:
        own = codec_of(nc)
    trimmed = part.with_name(part.stem + "-new.nc")
    to_archive(kept, trimmed, compression=own)
    part.unlink()
    return trimmed


def _count_files(result: RangeResult, bar: _Progress, seen: set, stats: Mapping[str, os.stat_result]) -> None:
    """The bytes of the files ``result``'s range parsed, into the progress bar (sizes from
    the listing's ``stats``); a neighbour file is parsed by two ranges: counted once."""
    for f in result.files:
        if f not in seen:
            seen.add(f)
            st = stats.get(f)
            bar.update(st.st_size if st is not None else os.path.getsize(f))


def _counted(results: Iterator[RangeResult], bar: _Progress,
             stats: Mapping[str, os.stat_result]) -> Iterator[tuple[xr.Dataset | None, xr.Dataset | None]]:
    """``(block, its summary)`` of every range, in order; the progress bar follows."""
    seen = set()
    for result in results:
        _count_files(result, bar, seen, stats)
        bar.snapshots(result.n_snapshots)
        n = max(len(result.blocks), len(result.summaries))
        for k in range(n):
            yield (result.blocks[k] if result.blocks else None, result.summaries[k] if result.summaries else None)
        del result


def _refuse_another_series(first: tuple, out: Path | None, summary: Path | None) -> None:
    """ArchiveError where the series' first block is of another series than an output it is
    appended to (:func:`fabric.io.archive.check_series`: dt and time origin, engine, columns,
    conventions), before anything is written."""
    for path, ds in ((out, first[0]), (summary, first[1])):
        if path is None or ds is None or not path.exists():
            continue
        with open_netcdf(path, "r", shown_as=path) as nc:
            check_series({k: nc.getncattr(k) for k in nc.ncattrs()}, ds.attrs, path, "the appended data")
            for name, var in ds.variables.items():
                if name in nc.variables:
                    stored = nc[name]
                    check_series({k: stored.getncattr(k) for k in stored.ncattrs()}, var.attrs, path,
                                 "the appended data", variable=name)


def _write(pairs: Iterator[tuple], out: Path | None, mode: str, checkpoint, chunks, codec=None,
           archived: int = 0, summary: Path | None = None, summarized: int = 0,
           joins: Mapping[Path, float] | None = None) -> list[int]:
    """Feed the blocks to ``to_archive`` and their summaries to the summary, one call (one
    atomic commit) of each per checkpoint (:func:`checkpoint_after`; the summary right after
    the archive); ``archived``: snapshots in ``out`` before. Returns the snapshots of each
    commit.

    On append, ``joins`` gives each output's last time: that snapshot, read again (now
    with its successor), replaces its stored self where it differs, before anything is
    appended to that output (:func:`fabric.io.join.replace_snapshot`). Snapshots before an
    output's join are already in it: until the join is read they go to the other output only.
    """
    pending = next(pairs, None)
    if pending is None and mode == "w":
        raise ArchiveError("no snapshots to write: the series is empty")
    if pending is not None and mode == "a":  # before the join logic skips or replaces anything
        _refuse_another_series(pending, out, summary)
    joins = dict(joins or {})
    commits = []
    label = f"summarize of {out.name}" if out is not None else "fabric convert (one pass, no archive)"

    def rejoin(path, ds) -> None:
        """Replace ``path``'s join with the snapshot of ``ds`` at its time, once reached."""
        t = joins.get(path)
        if t is None or ds is None or float(ds["time"].values[-1]) < t:
            return
        at = np.flatnonzero(ds["time"].values == t)
        if len(at):
            replace_snapshot(path, ds.isel(time=at[:1]))
        del joins[path]  # replaced, or the series no longer holds that time: nothing to replace it with

    def segment(limit, summaries, before=None):
        nonlocal pending
        n = 0
        while pending is not None:
            ds, part = pending
            if before is not None and float((ds if ds is not None else part)["time"].values[-1]) >= before:
                break  # the archive's join: it is replaced before the archive's next segment
            if part is not None:
                summaries.append(part.assign_attrs(fabric_pipeline=label))
            yield ds
            n += (ds if ds is not None else part).sizes.get("time", 1)
            pending = next(pairs, None)  # read before returning: it starts the next segment
            if n >= limit:
                break
        commits.append(n)

    done = archived if out is not None else summarized
    while pending is not None:
        rejoin(out, pending[0])
        summaries: list[xr.Dataset] = []
        waiting = out is not None and out in joins  # the stream has not reached the archive's join yet
        blocks = segment(checkpoint_after(done, checkpoint), summaries, joins[out] if waiting else None)
        if out is not None and not waiting:
            to_archive(blocks, out, mode=mode, chunks=chunks, compression=codec)
        else:
            for _ in blocks:
                pass
        if summary is not None and summaries:
            for part in summaries:
                rejoin(summary, part)
            to_archive(iter(summaries), summary, mode=mode, compression=codec)
            summarized += sum(s.sizes["time"] for s in summaries)
        done += commits[-1] if not waiting else 0
        mode = "a"
    return commits


def _summary(out: Path | None, summary: Path | None, before, bar: _Progress, seconds: float, workers: int,
             scheduler) -> None:
    rate = bar.done / 1e6 / seconds if seconds > 0 else float("nan")
    how = (f"on the cluster {scheduler}" if scheduler is not None
           else f"{workers} worker processes" if workers > 1 else "in one process")
    attrs = None
    for path in (p for p in (out, summary) if p is not None):
        if path == out and is_parts_archive(out) and part_count(out):  # opened once (every part) for both reports
            with open_archive(out) as ds:
                after = {"time": ds["time"].values if "time" in ds.dims else np.empty(0),
                         "n_contact": ds.sizes.get("contact", 0)}
                attrs = dict(ds.attrs)
        else:
            after = archived_snapshots(path) or {"time": np.empty(0), "n_contact": 0}
        old = 0 if before.get(path) is None else len(before[path]["time"])
        new = len(after["time"]) - old
        skipped = f", {bar.n_snapshots - new} already archived" if bar.n_snapshots > new else ""
        contacts = f", {after['n_contact']} contacts in all" if path == out else " summarised"
        print(f"fabric convert: {path}: {new} new snapshots{skipped}; {len(after['time'])} snapshots{contacts}",
              file=sys.stderr)
    print(f"fabric convert: {bar.done / 1e6:.1f} MB read in {seconds:.1f} s ({rate:.1f} MB/s), {how}", file=sys.stderr)
    if out is not None:
        for line in (provenance(out) if attrs is None else _provenance_lines(attrs)):
            print(f"fabric convert: {line}", file=sys.stderr)


#: Archive attributes that say where an input came from, in the order they are printed.
PROVENANCE = ("geometry_source", "image_velocity_source", "cell_rate_source", "time_source", "time_level")


def provenance(path) -> list[str]:
    """``"name: where it came from"`` for each provenance attribute of the archive at ``path``
    (:data:`PROVENANCE` first, then any other ``*_source`` attribute): what ``fabric convert``
    prints, so that every estimate the reader made is in front of the user."""
    if is_parts_archive(path):
        with open_archive(path) as ds:
            attrs = dict(ds.attrs)
    else:
        with open_netcdf(Path(path), "r", shown_as=path) as nc:
            attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
    return _provenance_lines(attrs)


def _provenance_lines(attrs: Mapping[str, Any]) -> list[str]:
    names = [n for n in PROVENANCE if n in attrs]
    names += sorted(n for n in attrs if n.endswith("_source") and n not in names and n != "source")
    return [f"{n.replace('_source', '')}: {attrs[n]}" for n in names]


class _Progress:
    """Bytes of input parsed, and snapshots assembled: tqdm, or a plain line on stderr."""

    def __init__(self, total: int, enabled: bool = True, interval: float = 1.0):
        self.total, self.enabled, self.interval = total, enabled, interval
        self.done = self.n_snapshots = 0
        self.start = self.last = _time.perf_counter()
        self.bar = None
        if enabled and _tqdm is not None and on_terminal(sys.stderr):  # tqdm redraws with \r
            self.bar = _tqdm(total=total, unit="B", unit_scale=True, desc="fabric convert", file=sys.stderr,
                             mininterval=0.5, dynamic_ncols=True)

    def update(self, n: int) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)
        elif self.enabled and _time.perf_counter() - self.last >= self.interval:
            self._line()

    def snapshots(self, n: int) -> None:
        self.n_snapshots += n
        if self.bar is not None:
            self.bar.set_postfix_str(f"{self.n_snapshots} snapshots", refresh=False)

    def _line(self) -> None:
        self.last = now = _time.perf_counter()
        pct = 100.0 * self.done / self.total if self.total else 100.0
        rate = self.done / 1e6 / max(now - self.start, 1e-9)
        print(f"fabric convert: {self.done / 1e6:.1f}/{self.total / 1e6:.1f} MB ({pct:.0f}%), "
              f"{self.n_snapshots} snapshots, {rate:.1f} MB/s", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.enabled:
            self._line()
