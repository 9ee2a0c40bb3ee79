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

Example::

    fabric convert lammps --atoms 'post/atoms_*.dump.gz' --contacts 'post/pairs_*.dump.gz' \\
        --dt 2e-6 -o history.nc
    fabric convert liggghts --atoms 'post/atoms_*.dump' --contacts 'post/pairs_*.dump' \\
        --wall-contacts 'post/walls_*.dump' --dt 1e-5 -o history.nc
    fabric convert yade --snapshots 'out/snap_*.npz' -o history.nc --append
    fabric convert yade --snapshots 'box/walls_*.npz' --walls drop -o spheres.nc
"""

from __future__ import annotations

import argparse
import os
import sys
import time as _time
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from .archive import (CODECS, ArchiveError, _open_netcdf, codec_of, refuse_input_as_output, refuse_other_codec,
                      resolve_codec, to_archive)
from .lammps import iter_lammps, iter_liggghts
from .locking import archive_lock
from .sources import expand
from .yade import iter_yade

try:  # optional: a nicer progress bar where tqdm is installed (not a dependency)
    from tqdm import tqdm as _tqdm
except ImportError:  # pragma: no cover - exercised where tqdm is absent
    _tqdm = None

__all__ = ["ENGINES", "convert", "register"]

#: engine name -> streaming reader (yields time blocks of the one-shot reader's dataset)
ENGINES = {"lammps": iter_lammps, "liggghts": iter_liggghts, "yade": iter_yade}

#: Default snapshots per block and per checkpoint.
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
    block: int = DEFAULT_BLOCK,
    progress: bool = True,
    mode: str = "w",
    checkpoint: int | None = DEFAULT_CHECKPOINT,
    chunks: Mapping[str, int] | None = None,
    compression: str | None = None,
    level: int | None = None,
    shuffle: bool | None = None,
    complevel: int | None = None,
    **reader_options: Any,
) -> Path:
    """Convert a series of dumps (or YADE snapshots) into one archive, in bounded memory.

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
    out : str or path-like
        The archive. Its directory must exist.
    block : int
        Snapshots read, assembled and handed to the archive at a time: the memory bound.
    progress : bool
        A progress bar on stderr (tqdm if installed, else a plain line every second)
        and a summary line at the end.
    mode : {"w", "a"}
        ``"w"`` writes a new archive (replacing ``out``); ``"a"`` appends to it,
        skipping snapshots already archived (resume after an interruption), or creates it.
    checkpoint : int or None
        Commit the archive every this many snapshots, or every quarter of the archived
        snapshots once that is more (each commit after the first copies the archive: see
        :func:`checkpoint_after`); None or 0: only at the end, all or nothing.
    chunks
        As for :func:`fabric.io.to_archive` (ignored on append).
    compression, level, shuffle, complevel
        The codec, as for :func:`fabric.io.to_archive`: default zstd 1 without shuffle;
        ``compression="zlib"`` for readers without zstd; ``complevel=N`` is the legacy
        zlib N + shuffle. On append the archive keeps its own codec.
    **reader_options
        Passed to the reader: e.g. ``dt``, ``time_origin``, ``erate``, ``columns``,
        ``keywords``, ``arms``, ``strict`` (see :func:`fabric.io.lammps.iter_lammps`);
        for LIGGGHTS ``wall_contacts`` (the ``compute wall/gran/local`` dump files, counted
        in the progress bar), ``wall_keywords`` and ``walls`` (``"keep"`` or ``"drop"``), as
        for :func:`fabric.io.read_liggghts`; for YADE ``walls`` (``"keep"`` or ``"drop"``,
        as for :func:`fabric.io.read_yade`).

    Returns
    -------
    pathlib.Path
        The archive's path.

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
    ``(p, q)``), the file's chunking along ``contact``, the ``history`` attribute, and
    LAMMPS/LIGGGHTS cell rates derived from box differences (and velocities of periodic
    images built on them), which agree to rounding (~1e-13 relative).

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
    if block is None or int(block) < 1:
        raise ValueError(f"block must be at least 1 snapshot, not {block}")
    if out is None:
        raise ValueError("out= is required: the archive to write")
    codec = resolve_codec(compression, level, shuffle, complevel)  # a bad codec fails before parsing
    out = Path(out)
    if not out.parent.is_dir():
        raise FileNotFoundError(f"cannot write archive {out}: directory {out.parent} does not exist")

    files, sources = _sources(name, atoms, contacts, reader_options)
    refuse_input_as_output(out, files)
    # One writer from reading what is archived to the last commit: a second conversion into
    # the same archive waits, then appends to what this one committed (issue 12).
    with archive_lock(out):
        done = _archived(out) if mode == "a" else None
        if done is not None:
            refuse_other_codec(done["codec"], codec, out)  # before parsing, even if nothing is left to append
        if done is not None and name == "yade":
            reader_options["skip_times"] = done["time"]
        elif done is not None and done.get("step") is not None and len(done["step"]):
            reader_options["start_step"] = int(done["step"].max()) + 1

        bar = _Progress(sum(os.path.getsize(f) for f in files), enabled=progress)
        started = _time.perf_counter()
        blocks = ENGINES[name](*sources, block=int(block), on_file=lambda f, n: bar.update(n), **reader_options)
        try:
            _write(_counted(blocks, bar), out, mode, checkpoint, chunks, codec,
                   archived=0 if done is None else len(done["time"]))
        finally:
            bar.close()
    if progress:
        _summary(out, done, bar, _time.perf_counter() - started)
    return out


def _sources(name, atoms, contacts, options) -> tuple[list[str], tuple]:
    """The files (for the progress total) and the reader's positional arguments."""
    if name == "yade":
        snapshots = options.pop("snapshots", None)
        if atoms is not None and snapshots is not None:
            raise ValueError("give the YADE snapshots once: atoms= or snapshots=")
        paths = atoms if atoms is not None else snapshots
        if paths is None:
            raise ValueError("convert yade needs the snapshot files: atoms= (or snapshots=) a pattern or list")
        if contacts is not None:
            raise ValueError("YADE snapshots hold the contacts: give atoms= (the snapshot files) and no contacts=")
        return [str(f) for f in expand(paths, "YADE snapshots")], (paths,)
    if atoms is None or contacts is None:
        missing = " and ".join(w for w, v in (("atoms=", atoms), ("contacts=", contacts)) if v is None)
        raise ValueError(f"convert {name} needs {missing}: the particle (dump custom) and contact "
                         "(dump local) files, as paths, patterns or lists")
    files = [str(f) for f in expand(atoms, "atoms dump files")] + [str(f) for f in expand(contacts, "contacts dump files")]
    if options.get("wall_contacts") is not None:
        if name != "liggghts":
            raise ValueError(f"wall_contacts= is for LIGGGHTS (compute wall/gran/local); convert {name} has no "
                             "separate wall dumps")
        files += [str(f) for f in expand(options["wall_contacts"], "wall contacts dump files")]
    return files, (atoms, contacts)


def _archived(out: Path) -> dict[str, np.ndarray] | None:
    """Times and steps already in the archive at ``out`` (None if there is none)."""
    if not out.exists():
        return None
    if out.is_dir():  # before parsing: the summary and provenance read one file
        raise ArchiveError(f"{out} is a directory: fabric convert writes a single-file archive; a parts archive "
                           "takes parts written by to_archive and committed with fabric.io.parts.commit_part")
    with _open_netcdf(out, "r", shown_as=out) as nc:
        nc.set_auto_mask(False)
        found = {"time": np.asarray(nc["time"][:]) if "time" in nc.variables else np.empty(0)}
        found["step"] = np.asarray(nc["step"][:]) if "step" in nc.variables else None
        found["n_contact"] = len(nc.dimensions["contact"]) if "contact" in nc.dimensions else 0
        found["codec"] = codec_of(nc)
    return found


def _counted(blocks: Iterable[xr.Dataset], bar: _Progress) -> Iterator[xr.Dataset]:
    for ds in blocks:
        bar.snapshots(ds.sizes.get("time", 1))
        yield ds


def _write(blocks: Iterator[xr.Dataset], out: Path, mode: str, checkpoint, chunks, codec=None,
           archived: int = 0) -> list[int]:
    """Feed the blocks to ``to_archive``, one call (one atomic commit) per checkpoint
    (:func:`checkpoint_after`); ``archived``: snapshots in ``out`` before. Returns the
    snapshots of each commit."""
    pending = next(blocks, None)
    if pending is None and mode == "w":
        raise ArchiveError("no snapshots to write: the series is empty")
    commits = []

    def segment(limit):
        nonlocal pending
        n = 0
        while pending is not None:
            ds = pending
            yield ds
            n += ds.sizes.get("time", 1)
            pending = next(blocks, None)  # read before returning: it starts the next segment
            if n >= limit:
                break
        commits.append(n)

    while pending is not None:
        to_archive(segment(checkpoint_after(archived, checkpoint)), out, mode=mode, chunks=chunks,
                   compression=codec)
        archived += commits[-1]
        mode = "a"
    return commits


def _summary(out: Path, before, bar: _Progress, seconds: float) -> None:
    after = _archived(out) or {"time": np.empty(0), "n_contact": 0}
    old = 0 if before is None else len(before["time"])
    new = len(after["time"]) - old
    skipped = f", {bar.n_snapshots - new} already archived" if bar.n_snapshots > new else ""
    rate = bar.done / 1e6 / seconds if seconds > 0 else float("nan")
    print(f"fabric convert: {out}: {new} new snapshots{skipped}; {len(after['time'])} snapshots, "
          f"{after['n_contact']} contacts in all; {bar.done / 1e6:.1f} MB read in {seconds:.1f} s "
          f"({rate:.1f} MB/s)", file=sys.stderr)
    for line in provenance(out):
        print(f"fabric convert: {line}", file=sys.stderr)


#: Archive attributes that say where an input came from, in the order they are printed.
PROVENANCE = ("geometry_source", "image_velocity_source", "cell_rate_source", "time_source", "time_level")


def provenance(path) -> list[str]:
    """``"name: where it came from"`` for each provenance attribute of the archive at ``path``
    (:data:`PROVENANCE` first, then any other ``*_source`` attribute): what ``fabric convert``
    prints, so that every estimate the reader made is in front of the user."""
    with _open_netcdf(Path(path), "r", shown_as=path) as nc:
        attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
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
        if enabled and _tqdm is not None:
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


# ----------------------------------------------------------------------------- the command


def register(subparsers) -> None:
    """Add ``fabric convert {lammps,liggghts,yade}`` to the ``fabric`` command."""
    parser = subparsers.add_parser(
        "convert", help="convert a dump series into one netCDF archive (streaming, bounded memory)",
        description="Convert a series of LAMMPS/LIGGGHTS dumps or YADE recorder snapshots into one "
                    "chunked, compressed netCDF archive, block by block. Interrupted? Run the same "
                    "command with --append: snapshots already archived are skipped.",
    )
    engines = parser.add_subparsers(dest="engine", metavar="ENGINE", required=True)
    for name, what in (("lammps", "LAMMPS dump custom + dump local (compute pair/local)"),
                       ("liggghts", "LIGGGHTS dump custom + dump local (compute pair/gran/local)")):
        p = engines.add_parser(name, help=what, description=f"Convert a {what} series.")
        p.add_argument("--atoms", nargs="+", required=True, metavar="PATTERN",
                       help="particle dump files: paths or quoted glob patterns (plain, .gz, .bz2, .xz)")
        p.add_argument("--contacts", nargs="+", required=True, metavar="PATTERN", help="dump local files")
        _output_options(p)
        p.add_argument("--dt", type=float, help="timestep [s]: time = time_origin + step * dt (needed unless "
                                                "the dumps have ITEM: TIME)")
        p.add_argument("--time-origin", type=float, default=0.0, help="time at step 0 [s] (default 0)")
        p.add_argument("--erate", type=_erate, metavar="x=RATE,y=RATE,...",
                       help="fix deform erate rates [s-1] (box rate; default: from the box history)")
        p.add_argument("--erate-start", type=int, metavar="STEP", help="step at which that fix deform started")
        p.add_argument("--engine-version", dest="version", help="engine version for the attributes")
        p.add_argument("--log", help="log.lammps (plain or gzip): the engine version and (LAMMPS) the box rate "
                                     "from its fix deform history, preferred to --erate and the box history")
        if name == "lammps":
            p.add_argument("--columns", type=_names, metavar="KEY,KEY,...",
                           help="keyword of every dump local column (default: patom1,patom2,dist,force,fx,fy,fz,p1..p12)")
            p.add_argument("--planar", action="store_true", help="a 2D run (dimension 2)")
        else:
            p.add_argument("--keywords", type=_names, metavar="KEY,KEY,...",
                           help="compute pair/gran/local keywords (default: pos,vel,id,force,torque,delta,contactPoint)")
            p.add_argument("--wall-contacts", nargs="+", metavar="PATTERN",
                           help="dump local files of compute wall/gran/local (particle-mesh contacts, same steps)")
            p.add_argument("--density", type=float, metavar="KG_M3",
                           help="particle density, for the masses where the atoms dump has no 'mass' column: with "
                                "--dt they take the half kick off the ghosts' velocities (exact box rate)")
            p.add_argument("--wall-keywords", type=_names, metavar="KEY,KEY,...",
                           help="compute wall/gran/local keywords (default: those of --keywords)")
            p.add_argument("--walls", choices=("keep", "drop"), default="keep",
                           help="keep the wall contacts (q = -1 - mesh index, q_is_wall) or drop them (default keep)")
        p.set_defaults(func=_run)
    p = engines.add_parser("yade", help="YADE snapshots of fabric/io/yade_recorder.py (.npz)",
                           description="Convert a series of YADE recorder snapshots (.npz).")
    p.add_argument("--snapshots", "--atoms", dest="snapshots", nargs="+", required=True, metavar="PATTERN",
                   help="recorder snapshot files: paths or quoted glob patterns")
    _output_options(p)
    p.add_argument("--walls", choices=("keep", "drop"), default="keep",
                   help="keep the contacts with facets, walls and boxes (q = -1 - body id, q_is_wall) or drop "
                        "them (default keep)")
    p.set_defaults(func=_run)


def _output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--out", required=True, metavar="OUT.nc", help="the archive (its directory must exist)")
    p.add_argument("--append", action="store_true",
                   help="append to OUT.nc, skipping snapshots already in it (resume an interrupted conversion)")
    p.add_argument("--block", type=int, default=DEFAULT_BLOCK,
                   help=f"snapshots per block: the memory bound (default {DEFAULT_BLOCK})")
    p.add_argument("--checkpoint", type=int, default=DEFAULT_CHECKPOINT, metavar="N",
                   help=f"commit the archive every N snapshots, 0: only at the end (default {DEFAULT_CHECKPOINT})")
    codec_options(p)
    p.add_argument("--arms", choices=("spheres", "contact_point"), default="spheres", help="see fabric.contacts.gather")
    p.add_argument("--strict", action="store_true", help="errors instead of warnings on incomplete or missing snapshots")
    p.add_argument("--skip-bad", action="store_true",
                   help="warnings instead of errors on damaged snapshots before the end of the series (skipped)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar or summary")


def codec_options(p: argparse.ArgumentParser, legacy: bool = True) -> None:
    """``--compression``, ``--level``, ``--shuffle`` (and the legacy ``--complevel``)."""
    p.add_argument("--compression", choices=tuple(CODECS), metavar="{" + ",".join(CODECS) + "}",
                   help="codec of the archive (default zstd: netCDF-C >= 4.9 reads it; zlib for older readers; "
                        "on --append the archive keeps its own)")
    p.add_argument("--level", type=int, metavar="N", help="codec level: zstd 1-22 (default 1), zlib 1-9 (default 4)")
    p.add_argument("--shuffle", action=argparse.BooleanOptionalAction, default=None,
                   help="the HDF5 shuffle filter, zlib only (default off: slower, for a ratio a few per cent either way)")
    if legacy:
        p.add_argument("--complevel", type=int, metavar="N",
                       help="legacy: zlib level N with shuffle, 0 none (= --compression zlib --level N --shuffle)")


def codec_arguments(args: argparse.Namespace) -> dict[str, Any]:
    """The codec keywords of ``to_archive`` from :func:`codec_options`' arguments."""
    return {k: getattr(args, k, None) for k in ("compression", "level", "shuffle", "complevel")}


def _names(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _erate(text: str) -> dict[str, float]:
    out = {}
    for item in _names(text):
        key, sep, value = item.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected x=RATE,y=RATE,... (e.g. x=2.5,y=2.5,z=-5), got {text!r}") from None
        if not sep:
            raise argparse.ArgumentTypeError(f"expected x=RATE,y=RATE,... (e.g. x=2.5,y=2.5,z=-5), got {text!r}")
    return out


def _run(args: argparse.Namespace) -> int:
    from ..cli import disk_full

    options = {"arms": args.arms, "strict": args.strict, "skip_bad": args.skip_bad}
    one = lambda patterns: patterns[0] if len(patterns) == 1 else patterns  # one pattern: a str, as the API is called
    if args.engine == "yade":
        sources = {"atoms": one(args.snapshots)}
        options["walls"] = args.walls
    else:
        sources = {"atoms": one(args.atoms), "contacts": one(args.contacts)}
        options.update(dt=args.dt, time_origin=args.time_origin, erate=args.erate, erate_start=args.erate_start,
                       version=args.version, log=args.log)
        for key in ("columns", "keywords"):
            if getattr(args, key, None) is not None:
                options[key] = args.keywords if key == "keywords" else args.columns
        if getattr(args, "planar", False):
            options["planar"] = True
        if args.engine == "liggghts":
            options["walls"] = args.walls
            if args.density is not None:
                options["density"] = args.density
            if args.wall_contacts is not None:
                options["wall_contacts"] = one(args.wall_contacts)
            if args.wall_keywords is not None:
                options["wall_keywords"] = args.wall_keywords
    try:
        convert(args.engine, out=args.out, block=args.block, progress=args.progress,
                mode="a" if args.append else "w", checkpoint=args.checkpoint, **codec_arguments(args),
                **sources, **options)
    except KeyboardInterrupt:
        kept = _archived(Path(args.out))
        n = 0 if kept is None else len(kept["time"])
        print(f"fabric convert: interrupted; {args.out} holds {n} snapshots (the last checkpoint): run the same "
              "command with --append to resume", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, OSError) as err:  # DumpError, ArchiveError, FrameError are ValueErrors
        if isinstance(err, OSError) and disk_full(err, args.out):
            raise  # fabric.cli.main says so, with what the archive holds
        print(f"fabric convert {args.engine}: error: {_cli_words(err)}", file=sys.stderr)
        return 1
    return 0


def _cli_words(err: Exception) -> str:
    """The library's message, with its keyword arguments named as the command's options."""
    text = str(err)
    for word, option in (("dt= (fabric convert --dt)", "--dt"), ("time_origin= (--time-origin)", "--time-origin"),
                         ("atoms= (or snapshots=)", "--snapshots"), ("out=", "-o")):
        text = text.replace(word, option)
    return text
