"""Benchmark of ``fabric convert``: peak memory against series size and block, and throughput.

Run: ``python benchmarks/convert.py [--sizes 0.25 0.5 1 2] [--block 64] [--blocks 16 256]
[--sweep-size 1] [--repeat 2] [--dir DIR]``; diagnostics of what sets the memory:
``--checkpoints 256 0``, ``--cache-mb 1 4``, ``--blocks-cache-mb 1``, ``--trace-sizes 0.25 1``
(see below).
Writes ``benchmarks/results/convert.md`` (``--md``; ``--append`` adds this run's tables
to it instead of replacing them; a section from the line ``<!-- notes -->`` on is kept).

A LAMMPS dump series of the largest size (GB of plain dump text) is made from the
fixture ``tests/data/lammps/series`` (30 snapshots, 150 spheres, ~410 contacts): the
snapshots are played forward and backward (0..29, 28..1, 0..29, ...: the box stays
continuous), stepped by 160, and every replica's particles are translated by a small
random vector (|d| < 0.1 um, 1e-4 of a radius). A rigid translation keeps every contact
and its branch vector, so the pair dump bodies are reused as they are. Files are plain
text (``atoms_<step>.dump``, ``pairs_<step>.dump``), one snapshot each, as ``dump ...
*.dump`` writes them. Smaller sizes are directories of symlinks to the first files.

Each conversion runs in its own process (``fabric.io.convert.convert``, ``progress=False``,
otherwise the defaults: ``checkpoint=1024``, zlib 4, default chunks); its peak resident
memory is that process's ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` (MiB), and a thread
samples its RSS (``/proc/self/statm``) every 0.1 s to show how it evolves during the run.
The baseline is the same process converting 2 snapshots (imports, numba's compiled
parser, xarray). The one-shot path (``read_lammps`` then ``to_archive``) is measured at
``--one-shot-sizes`` (default: the smallest size) for contrast. Throughput is MB of dump
text per second of wall time. Each streaming point is run ``--repeat`` times (ranges are
min-max: the machine is shared).

Diagnostics, at ``--sweep-size`` GB: ``--checkpoints`` converts with other
``checkpoint=`` values (0: one commit at the end); ``--cache-mb`` sets netCDF-C's default
per-variable HDF5 chunk cache (``netCDF4.set_chunk_cache``) in the child before
converting; ``--trace-sizes`` runs with ``tracemalloc`` on (Python objects and numpy
buffers; not the C libraries' own allocations) and reports its peak beside the RSS.
Everything is written under a temporary directory (``--dir``), removed at the end.
"""

from __future__ import annotations

import argparse
import datetime
import gzip
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
FIXTURE = HERE.parent / "tests" / "data" / "lammps" / "series"
RESULTS = HERE / "results" / "convert.md"
NOTES = "<!-- notes -->"
DT = 2e-6

_CHILD = r"""
import json, os, resource, sys, threading, time
opts = json.loads(sys.argv[1])
if opts.get("cache_mb") is not None:
    import netCDF4
    size, nelems, preemption = netCDF4.get_chunk_cache()
    netCDF4.set_chunk_cache(int(opts["cache_mb"] * 2**20), nelems, preemption)
from fabric.io.convert import convert
from fabric.io import read_lammps, to_archive
if opts.get("tracemalloc"):  # after the imports: what the conversion allocates
    import tracemalloc
    tracemalloc.start()
page = os.sysconf("SC_PAGE_SIZE")
samples, stop = [], threading.Event()
def sample():
    t0 = time.perf_counter()
    with open("/proc/self/statm") as f:
        while not stop.is_set():
            f.seek(0)
            samples.append((time.perf_counter() - t0, int(f.read().split()[1]) * page / 2**20))
            stop.wait(0.1)
thread = threading.Thread(target=sample, daemon=True)
thread.start()
t = time.perf_counter()
if opts["how"] == "stream":
    extra = {} if opts.get("checkpoint", -1) == -1 else {"checkpoint": opts["checkpoint"]}
    convert("lammps", opts["atoms"], opts["contacts"], opts["out"], dt=opts["dt"], block=opts["block"],
            progress=False, **extra)
else:
    to_archive(read_lammps(opts["atoms"], opts["contacts"], dt=opts["dt"]), opts["out"])
seconds = time.perf_counter() - t
stop.set()
thread.join()
result = {"seconds": seconds, "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
          "samples": samples}
if opts.get("tracemalloc"):
    result["traced_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
print(json.dumps(result))
"""


def _snapshots(path: Path) -> tuple[list[str], list[str]]:
    """(header lines before the body, body lines) of a one-snapshot dump."""
    with gzip.open(path, "rt") as f:
        lines = f.read().splitlines()
    return lines[:9], lines[9:]


def make_series(directory: Path, size_gb: float, seed: int = 1) -> list[tuple[Path, Path]]:
    """Write ``size_gb`` GB of atoms/pairs dumps; returns the (atoms, pairs) files in step order."""
    steps = sorted(int(p.name.split("_")[1].split(".")[0]) for p in FIXTURE.glob("atoms_*.dump.gz"))
    atoms = [_snapshots(FIXTURE / f"atoms_{s}.dump.gz") for s in steps]
    pairs = [_snapshots(FIXTURE / f"pairs_{s}.dump.gz") for s in steps]
    cols = atoms[0][0][8].split()[2:]
    ix = cols.index("x")
    tables = [[row.split() for row in body] for _, body in atoms]
    xyz = [np.array([[float(r[ix + k]) for k in range(3)] for r in t]) for t in tables]
    heads = [[" ".join(r[:ix]) for r in t] for t in tables]
    tails = [[" ".join(r[ix + 3:]) for r in t] for t in tables]
    pair_bodies = ["\n".join(body) + "\n" for _, body in pairs]
    cycle = list(range(len(steps))) + list(range(len(steps) - 2, 0, -1))  # forward, then back
    rng = np.random.default_rng(seed)
    files, written, k = [], 0, 0
    target = size_gb * 1e9
    while written < target:
        s = cycle[k % len(cycle)]
        shift = rng.uniform(-1, 1, 3) * 1e-7 / np.sqrt(3)  # m: a rigid translation keeps every contact
        moved = xyz[s] + shift
        step = k * 160
        a, p = directory / f"atoms_{step}.dump", directory / f"pairs_{step}.dump"
        head = atoms[s][0].copy()
        head[1] = str(step)
        body = "\n".join(f"{h} {x:.9g} {y:.9g} {z:.9g} {t}" for h, (x, y, z), t in zip(heads[s], moved, tails[s]))
        a.write_text("\n".join(head) + "\n" + body + "\n")
        phead = pairs[s][0].copy()
        phead[1] = str(step)
        p.write_text("\n".join(phead) + "\n" + pair_bodies[s])
        written += a.stat().st_size + p.stat().st_size
        files.append((a, p))
        k += 1
    return files


def subset(files, size_gb: float, directory: Path) -> tuple[Path, float]:
    """A directory of symlinks to the first files making ``size_gb`` GB; its size in MB."""
    directory.mkdir()
    total = 0
    for a, p in files:
        if total >= size_gb * 1e9:
            break
        for f in (a, p):
            (directory / f.name).symlink_to(f)
            total += f.stat().st_size
    return directory, total / 1e6


def _n_contact(path: Path) -> int:
    import netCDF4

    with netCDF4.Dataset(path) as nc:
        return len(nc.dimensions["contact"])


def measure(how: str, directory: Path, out: Path, block: int, **opts) -> dict:
    """One conversion in a fresh process: seconds, peak RSS, RSS samples, archive size, contacts."""
    spec = {"how": how, "atoms": str(directory / "atoms_*.dump"), "contacts": str(directory / "pairs_*.dump"),
            "out": str(out), "block": block, "dt": DT, **opts}
    run = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(spec)], capture_output=True, text=True,
                         check=False)
    if run.returncode:
        raise RuntimeError(run.stderr)
    result = json.loads(run.stdout.strip().splitlines()[-1])
    result["archive_mb"] = out.stat().st_size / 1e6
    result["contacts"] = _n_contact(out)
    out.unlink()
    return result


def _span(values, fmt: str = "{:.0f}") -> str:
    """``a`` or ``a-b`` (min-max) of repeated measurements."""
    lo, hi = min(values), max(values)
    a, b = fmt.format(lo), fmt.format(hi)
    return a if a == b else f"{a}-{b}"


def _trace(samples, points=(0.1, 0.25, 0.5, 0.75, 1.0)) -> list[float]:
    """RSS (MiB) at fractions of the run's wall time: the max over the samples up to there."""
    if not samples:
        return [float("nan")] * len(points)
    t_end = samples[-1][0]
    return [max(r for t, r in samples if t <= f * t_end + 1e-9) for f in points]


class Bench:
    """Runs the measurements and keeps the rows for the tables."""

    def __init__(self, root: Path, files, args):
        self.root, self.files, self.args = root, files, args
        self.dirs: dict[float, tuple[Path, float, int]] = {}
        self.n_out = 0

    def series(self, size: float) -> tuple[Path, float, int]:
        if size not in self.dirs:
            d, mb = subset(self.files, size, self.root / f"s{size:g}")
            self.dirs[size] = (d, mb, len(list(d.glob("atoms_*.dump"))))
        return self.dirs[size]

    def run(self, how: str, size: float, label: str, repeat: int = 1, block: int | None = None, **opts) -> dict:
        d, mb, n = self.series(size)
        block = self.args.block if block is None else block
        runs = []
        for _ in range(repeat):
            self.n_out += 1
            runs.append(measure(how, d, self.root / f"out{self.n_out}.nc", block, **opts))
        row = {"label": label, "how": how, "size_gb": size, "mb": mb, "snapshots": n, "block": block,
               "contacts": runs[0]["contacts"], "archive_mb": runs[0]["archive_mb"],
               "seconds": [r["seconds"] for r in runs], "rss": [r["maxrss_mb"] for r in runs],
               "trace": _trace(runs[-1]["samples"]), **opts}
        if "traced_peak_mb" in runs[0]:
            row["traced"] = [r["traced_peak_mb"] for r in runs]
        print(f"{label:>28} {mb / 1e3:6.2f} GB {n:6d} snap  peak RSS {_span(row['rss']):>9} MiB  "
              f"{_span(row['seconds'], '{:.1f}'):>11} s  {_span([mb / s for s in row['seconds']], '{:.1f}'):>9} MB/s"
              + (f"  traced peak {_span(row['traced'])} MiB" if "traced" in row else ""), flush=True)
        return row


def _machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    import netCDF4

    return (f"{os.cpu_count()} cores ({cpu}), {mem:.0f} GiB RAM, shared with other workers running tests "
            f"(load average at start {os.getloadavg()[0]:.1f}); Python {platform.python_version()}, "
            f"netCDF4 {netCDF4.__version__} (netCDF-C {netCDF4.__netcdf4libversion__}, HDF5 "
            f"{netCDF4.__hdf5libversion__}), default HDF5 chunk cache {netCDF4.get_chunk_cache()[0] / 2**20:.0f} MiB "
            f"per variable")


def _table(rows, base: float, extra: tuple[str, str] | None = None) -> list[str]:
    head = "| run | dump text GB | snapshots | contacts | archive MB | seconds | MB/s | peak RSS MiB | above baseline MiB |"
    sep = "|---|---|---|---|---|---|---|---|---|"
    if extra:
        head += f" {extra[0]} |"
        sep += "---|"
    lines = [head, sep]
    for r in rows:
        rate = [r["mb"] / s for s in r["seconds"]]
        line = (f"| {r['label']} | {r['mb'] / 1e3:.3f} | {r['snapshots']} | {r['contacts']} | {r['archive_mb']:.0f} | "
                f"{_span(r['seconds'], '{:.1f}')} | {_span(rate, '{:.1f}')} | {_span(r['rss'])} | "
                f"{_span([x - base for x in r['rss']])} |")
        if extra:
            line += f" {r.get(extra[1], '')} |"
        lines.append(line)
    return lines


def _trace_table(rows) -> list[str]:
    lines = ["| run | dump text GB | RSS MiB at 10 % | 25 % | 50 % | 75 % | 100 % of the run |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['label']} | {r['mb'] / 1e3:.3f} | " + " | ".join(f"{x:.0f}" for x in r["trace"]) + " |")
    return lines


def report(args, argv, base: dict, rows: dict[str, list], started: str) -> str:
    cmd = "python benchmarks/convert.py " + " ".join(shlex.quote(a) for a in argv)
    out = [f"### Run of {started}", "", f"`{cmd}`", "", f"Machine: {_machine()}.", "",
           (f"Baseline (the same child converting 2 snapshots: imports, numba's parser, xarray, netCDF4): "
           f"peak RSS {_span(base['rss'])} MiB."), ""]
    b = min(base["rss"])
    if rows["size"]:
        out += [(f"**Streaming (`convert`, block {args.block}, checkpoint 1024) against the history size**, "
                f"and the one-shot path (`to_archive(read_lammps(...))`) for contrast; ranges are min-max over "
                f"{args.repeat} runs:"), ""]
        out += _table(rows["size"] + rows["one-shot"], b) + [""]
    if rows["block"]:
        out += [(f"**Block sweep at {args.sweep_size:g} GB** (`convert(..., block=B)`, checkpoint 1024; "
                f"rows naming a chunk cache set it with `netCDF4.set_chunk_cache` first):"), ""]
        out += _table(rows["block"], b, ("block", "block")) + [""]
    if rows["checkpoint"]:
        out += [(f"**Checkpoint sweep at {args.sweep_size:g} GB** (`convert(..., checkpoint=K)`, 0: one commit "
                f"at the end; block {args.block}):"), ""]
        out += _table(rows["checkpoint"], b, ("checkpoint", "checkpoint")) + [""]
    if rows["cache"]:
        out += [(f"**HDF5 chunk cache at {args.sweep_size:g} GB** (`netCDF4.set_chunk_cache(MiB)` in the child "
                f"before converting; block {args.block}, checkpoint 1024):"), ""]
        out += _table(rows["cache"], b, ("cache MiB", "cache_mb")) + [""]
    if rows["trace"]:
        out += [("**tracemalloc** (started after the imports: Python objects and numpy buffers, not the C "
                "libraries' own allocations such as HDF5's chunk cache; slower, so not timed):"), "",
                "| run | dump text GB | snapshots | peak RSS MiB | tracemalloc peak MiB |", "|---|---|---|---|---|"]
        for r in rows["trace"]:
            out.append(f"| {r['label']} | {r['mb'] / 1e3:.3f} | {r['snapshots']} | {_span(r['rss'])} | "
                       f"{_span(r['traced'])} |")
        out.append("")
    timed = [r for k in ("size", "block", "checkpoint", "cache") for r in rows[k]]
    if timed:
        out += ["**RSS during the run** (the running peak at fractions of the wall time, last repeat):", ""]
        out += _trace_table(timed) + [""]
    return "\n".join(out)


def write_md(path: Path, section: str, append: bool) -> None:
    old = path.read_text() if path.exists() else ""
    notes = old[old.index(NOTES):] if NOTES in old else ""
    body = old[: old.index(NOTES)] if NOTES in old else old
    if not append or not body.strip():
        body = ("# `fabric convert`: peak memory against history size and block size\n\n"
                "Made by `benchmarks/convert.py` (its docstring says how the series is built and measured). "
                "MB = 1e6 bytes of dump text; RSS in MiB.\n\n")
    text = body.rstrip("\n") + "\n\n" + section.rstrip("\n") + "\n"
    if notes:
        text += "\n" + notes.rstrip("\n") + "\n"
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=float, nargs="*", default=[0.25, 0.5, 1.0, 2.0], help="series sizes [GB]")
    parser.add_argument("--block", type=int, default=64, help="snapshots per block")
    parser.add_argument("--blocks", type=int, nargs="*", default=[], help="other blocks, at --sweep-size")
    parser.add_argument("--blocks-cache-mb", type=float, nargs="*", default=[],
                        help="also run the block sweep with these HDF5 chunk caches [MiB]")
    parser.add_argument("--sweep-size", type=float, default=1.0, help="series size of the sweeps [GB]")
    parser.add_argument("--checkpoints", type=int, nargs="*", default=[], help="checkpoint values, at --sweep-size")
    parser.add_argument("--cache-mb", type=float, nargs="*", default=[], help="HDF5 chunk caches, at --sweep-size")
    parser.add_argument("--trace-sizes", type=float, nargs="*", default=[], help="sizes run with tracemalloc")
    parser.add_argument("--repeat", type=int, default=1, help="runs per point of the size sweep")
    parser.add_argument("--one-shot-sizes", type=float, nargs="*", default=None,
                        help="sizes of the one-shot contrast (default: the smallest size)")
    parser.add_argument("--no-one-shot", action="store_true", help="skip the one-shot comparison")
    parser.add_argument("--dir", default=None, help="where to write the series (default: a temporary dir)")
    parser.add_argument("--md", default=str(RESULTS), help="markdown output ('' for none)")
    parser.add_argument("--append", action="store_true", help="add this run's tables to --md instead of replacing")
    args = parser.parse_args(argv)
    one_shot = [] if args.no_one_shot else (
        args.one_shot_sizes if args.one_shot_sizes is not None else [min(args.sizes)] if args.sizes else [])
    sweeps = args.blocks or args.checkpoints or args.cache_mb
    largest = max(args.sizes + one_shot + args.trace_sizes + ([args.sweep_size] if sweeps else []))
    started = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    root = Path(tempfile.mkdtemp(prefix="fabric-convert-bench-", dir=args.dir))
    need = 2.2 * largest * 1e9  # the series plus archives
    free = shutil.disk_usage(root).free
    if free < need:
        shutil.rmtree(root, ignore_errors=True)
        raise SystemExit(f"need {need / 1e9:.1f} GB free in {root.parent}, have {free / 1e9:.1f} GB")
    rows = {k: [] for k in ("size", "one-shot", "block", "checkpoint", "cache", "trace")}
    try:
        t = time.perf_counter()
        (root / "series").mkdir()
        files = make_series(root / "series", largest)
        print(f"series: {len(files)} snapshots, {largest:g} GB of plain dump text in {root} "
              f"(made in {time.perf_counter() - t:.0f} s)", flush=True)
        bench = Bench(root, files, args)
        bench.dirs[0.0] = subset(files[:2], 1.0, root / "tiny") + (2,)
        base = bench.run("stream", 0.0, "baseline (2 snapshots)", repeat=max(1, args.repeat))
        for size in sorted(args.sizes):
            rows["size"].append(bench.run("stream", size, f"stream, block {args.block}", repeat=args.repeat))
        for size in sorted(one_shot):
            rows["one-shot"].append(bench.run("one-shot", size, "one-shot"))
        for mib in [None] + args.blocks_cache_mb:
            for block in args.blocks:
                label = f"stream, block {block}" + ("" if mib is None else f", chunk cache {mib:g} MiB")
                opts = {} if mib is None else {"cache_mb": mib}
                rows["block"].append(bench.run("stream", args.sweep_size, label, block=block, **opts))
        for k in args.checkpoints:
            rows["checkpoint"].append(bench.run("stream", args.sweep_size, f"stream, checkpoint {k}", checkpoint=k))
        for mib in args.cache_mb:
            rows["cache"].append(bench.run("stream", args.sweep_size, f"stream, chunk cache {mib:g} MiB",
                                           cache_mb=mib))
        for size in sorted(args.trace_sizes):
            rows["trace"].append(bench.run("stream", size, "stream + tracemalloc", tracemalloc=True))
        section = report(args, argv, base, rows, started)
        print()
        print(section)
        if args.md:
            write_md(Path(args.md), section, args.append)
            print(f"\nwrote {args.md}")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
