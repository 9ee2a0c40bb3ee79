"""End to end: LAMMPS dumps to archive plus summary through the CLI, as a user runs it.

Run: ``python benchmarks/end_to_end.py [--sizes 0.25 1] [--workers 1 2] [--dir DIR]``.
Writes ``benchmarks/results/end_to_end.md`` (``--md``).

The series is ``benchmarks/convert.py``'s (:func:`convert.make_series`): the LAMMPS fixture
``tests/data/lammps/series`` replayed forward and backward, each replica translated by a
small random vector, one plain-text snapshot per file (``atoms_<step>.dump``,
``pairs_<step>.dump``); smaller sizes are symlinks to the first files of the largest.

Each size and worker count is one run of ``fabric convert lammps --atoms ... --contacts ...
--dt 2e-6 -o ARCHIVE --summary SUMMARY --workers N --no-progress`` in a fresh process (the
console script of this checkout's environment), timed by its wall clock; the run's memory
is the peak over the run of the summed resident sizes of the process and all its
descendants (the worker processes), sampled every 0.1 s with psutil. Side by side in the
same run, on the same files (the smallest size):

* ``pandas.read_csv`` (C engine, one thread) of every file's body (``skiprows=9``), the
  rate the issue's goal is stated against;
* ``fabric.io.dump.read_dump`` of the atoms and the pairs files (parsing alone);
* ``zstd -1`` (the command-line tool, one thread) compressing the archive's raw variables
  (the bytes the archive's codec compresses), and ``cat`` of the same file for the pipe.

MB/s are of dump text per second of wall time; contact-snapshots/s count the archive's
active contacts over all snapshots. The machine is shared with other jobs: ratios between
rows of one run mean more than the absolute figures.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from convert import make_series, subset  # noqa: E402  (the same series as benchmarks/convert.py)

RESULTS = HERE / "results" / "end_to_end.md"
DT = 2e-6


def _fabric() -> list[str]:
    script = Path(sys.executable).parent / "fabric"
    return [str(script)] if script.exists() else [sys.executable, "-m", "fabric.cli"]


def _tree_rss(proc) -> int:
    import psutil

    total = 0
    try:
        members = [proc, *proc.children(recursive=True)]
    except psutil.NoSuchProcess:
        return 0
    for p in members:
        try:
            total += p.memory_info().rss
        except psutil.NoSuchProcess:
            pass
    return total


def run_sampled(argv: list[str]) -> tuple[str, float, int, list]:
    """Run ``argv`` to its end: (stdout, wall seconds, peak summed RSS of the process and its
    descendants in bytes, (t, rss) samples every 0.1 s); RuntimeError with its stderr if it fails."""
    import psutil

    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watched = psutil.Process(proc.pid)
    samples, stop = [], threading.Event()

    def sample():
        while not stop.is_set():
            samples.append((time.perf_counter() - start, _tree_rss(watched)))
            time.sleep(0.1)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    out, err = proc.communicate()
    seconds = time.perf_counter() - start
    stop.set()
    sampler.join()
    if proc.returncode:
        raise RuntimeError(err)
    return out, seconds, max((rss for _, rss in samples), default=0), samples


def run_cli(directory: Path, work: Path, workers: int, archive: bool = True, parts: bool = False) -> dict:
    """One ``fabric convert ... --summary`` in a fresh process: seconds, peak tree RSS, outputs;
    ``parts``: the archive a parts archive (``--parts``: each worker writes its own parts)."""
    summary = work / "summary.nc"
    archive = (work / "archive.d" if parts else work / "archive.nc") if archive else None
    argv = [*_fabric(), "convert", "lammps", "--atoms", str(directory / "atoms_*.dump"),
            "--contacts", str(directory / "pairs_*.dump"), "--dt", str(DT),
            *(["-o", str(archive)] if archive else ["--no-archive"]), *(["--parts"] if parts else []),
            "--summary", str(summary), "--workers", str(workers), "--no-progress"]
    _, seconds, peak, samples = run_sampled(argv)
    return {"seconds": seconds, "peak_mb": peak / 2**20, "samples": samples, "archive": archive,
            "summary": summary, "argv": argv}


_PARTS = r"""
import json, sys, warnings
from concurrent.futures import ProcessPoolExecutor
from fabric.io.onepass import Job, plan, write_range
def one(args):
    job, rng, k, work = args
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [str(p) for p in write_range(job, rng, f"{work}/part{k:05d}.nc", f"{work}/summary{k:05d}.nc")]


if __name__ == "__main__":
    spec = json.loads(sys.argv[1])
    job = Job("lammps", (spec["atoms"], spec["contacts"]), {"dt": spec["dt"]}, 64, {})
    ranges = plan(job)
    with ProcessPoolExecutor(spec["workers"]) as pool:
        parts = list(pool.map(one, [(job, r, k, spec["work"]) for k, r in enumerate(ranges)]))
    print(json.dumps(parts))
"""


def run_parts(directory: Path, work: Path, workers: int) -> dict:
    """The seam: every range written by a worker to its own part file (``onepass.write_range``),
    no single writer; not yet an archive a user opens as one (the directory-of-parts format)."""
    import json

    script = work / "parts.py"
    script.write_text(_PARTS)
    spec = {"atoms": str(directory / "atoms_*.dump"), "contacts": str(directory / "pairs_*.dump"), "dt": DT,
            "workers": workers, "work": str(work)}
    out, seconds, peak, samples = run_sampled([sys.executable, str(script), json.dumps(spec)])
    parts = json.loads(out.strip().splitlines()[-1])
    n_t = cs = 0
    size = 0
    for archive, _ in parts:
        a, b = contact_snapshots(Path(archive))
        n_t, cs, size = n_t + a, cs + b, size + Path(archive).stat().st_size
    return {"seconds": seconds, "peak_mb": peak / 2**20, "samples": samples, "snapshots": n_t,
            "contact_snapshots": cs, "archive_mb": size / 1e6}


def writer_alone(directory: Path, work: Path) -> dict:
    """The single writer's share: the blocks read (and summarised) into memory first, then
    timed separately: ``to_archive`` of the blocks, and ``summary_dataset`` of each."""
    from fabric.io.archive import to_archive
    from fabric.io.onepass import Job, Range, read_range, summarise_block

    job = Job("lammps", (str(directory / "atoms_*.dump"), str(directory / "pairs_*.dump")), {"dt": DT}, 64, {})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = time.perf_counter()
        blocks = list(read_range(job, Range(None, None)))
        read = time.perf_counter() - t
        t = time.perf_counter()
        for b in blocks:
            summarise_block(b, {})
        summarised = time.perf_counter() - t
    raw = sum(v.nbytes for b in blocks for v in b.variables.values())
    t = time.perf_counter()
    to_archive(iter(blocks), work / "alone.nc")
    written = time.perf_counter() - t
    return {"read + gather s": read, "summary_dataset s": summarised, "to_archive s": written,
            "raw MB": raw / 1e6, "archive MB": (work / "alone.nc").stat().st_size / 1e6}


_STAGES = r"""
import collections, functools, importlib, json, sys, time, warnings
from pathlib import Path
warnings.simplefilter("ignore")
import pandas as pd
from fabric.io import onepass
from fabric.io.archive import to_archive
spent = collections.Counter()


def timed(module, name, label):  # CPU seconds inside module.name, by label (inclusive)
    inner = getattr(module, name)

    @functools.wraps(inner)
    def outer(*a, **k):
        t = time.process_time()
        try:
            return inner(*a, **k)
        finally:
            spent[label] += time.process_time() - t
    setattr(module, name, outer)


# Each stage is the first of its (module, name) spellings this checkout has, patched where it is
# called from (a name imported by a module is that module's attribute): the io split of session 6
# moved the parse from fabric.io.lammps._read to fabric.io.dump_series.read_files, from_frames to
# fabric.io.dump_assembly, and later checkouts may move them again (a stage it lacks is left out).
STAGES = (("parse (read_dump)", (("fabric.io.dump_series", "read_files"), ("fabric.io.lammps", "_read"))),
          ("frames (columns, checks)", (("fabric.io.lammps", "_lammps_frames"),)),
          ("from_frames", (("fabric.io.dump_assembly", "from_frames"), ("fabric.io.lammps", "from_frames"))),
          ("of which gather", (("fabric.contacts", "gather"),)))
for label, spellings in STAGES:
    for module_name, name in spellings:
        try:
            module = importlib.import_module(module_name)
        except ImportError:
            continue
        if hasattr(module, name):
            timed(module, name, label)
            break
spec = json.loads(sys.argv[1])
job = onepass.Job("lammps", (spec["atoms"], spec["contacts"]), {"dt": spec["dt"]}, 64, {})
if hasattr(onepass, "listed"):
    job = onepass.listed(job)
ranges = onepass.plan(job)
rng = ranges[len(ranges) // 2]


def one_range():
    spent.clear()
    t0 = time.process_time()
    blocks = list(onepass.read_range(job, rng))
    t1 = time.process_time()
    for b in blocks:
        onepass.summarise_block(b, {})
    t2 = time.process_time()
    to_archive(iter(blocks), spec["work"] + "/stages.nc", mode="w")
    t3 = time.process_time()
    return blocks, {"read + gather (all)": t1 - t0, **spent, "summary_dataset": t2 - t1, "to_archive": t3 - t2,
                    "the range, end to end": t3 - t0}


one_range()  # imports, kernels loaded
best = None
for _ in range(spec["repeat"]):
    blocks, got = one_range()
    best = got if best is None else {k: min(v, got[k]) for k, v in best.items()}
steps = {int(s) for b in blocks for s in b["step"].values}
files = [f for f in sorted(Path(spec["directory"]).glob("*.dump")) if int(f.stem.split("_")[1]) in steps]
seconds = float("inf")
for _ in range(spec["repeat"]):
    t = time.process_time()
    for f in files:
        pd.read_csv(f, sep=" ", header=None, skiprows=9, engine="c")
    seconds = min(seconds, time.process_time() - t)
print(json.dumps({"snapshots": len(steps), "mb": sum(f.stat().st_size for f in files) / 1e6, "pandas": seconds,
                  "stages": best}))
"""


def stages(directory: Path, work: Path, roots: list[Path], repeat: int) -> list[dict]:
    """The stages of one 64-snapshot range (the series' middle one) in one process, CPU seconds,
    best of ``repeat``, beside pandas.read_csv of the same files, for the code of each checkout
    in ``roots`` (its ``PYTHONPATH``), one after the other in this run: before and after."""
    script = work / "stages.py"
    script.write_text(_STAGES)
    spec = {"atoms": str(directory / "atoms_*.dump"), "contacts": str(directory / "pairs_*.dump"), "dt": DT,
            "directory": str(directory), "work": str(work), "repeat": repeat}
    rows = []
    for root in roots:
        env = {**os.environ, "PYTHONPATH": str(root)}
        run = subprocess.run([sys.executable, str(script), json.dumps(spec)], capture_output=True, text=True,
                             env=env, check=False)
        if run.returncode:
            raise RuntimeError(run.stderr)
        rows.append({"root": str(root), **json.loads(run.stdout.strip().splitlines()[-1])})
        print(rows[-1], flush=True)
    return rows


def stages_report(rows, command, started, machine) -> str:
    order = ["read + gather (all)", "parse (read_dump)", "frames (columns, checks)", "from_frames", "of which gather",
             "summary_dataset", "to_archive", "the range, end to end"]
    names = [n for n in order if any(n in r["stages"] for r in rows)]
    lines = [f"`{command}`, {started}; {machine}. One 64-snapshot range of the series (its middle one: "
             f"{rows[0]['snapshots']} snapshots, {rows[0]['mb']:.1f} MB of text) through "
             "`onepass.read_range`, `summarise_block` and `to_archive` in one process, CPU seconds (best of the "
             "repeats; inclusive: `from_frames` holds `gather`), beside pandas.read_csv of the same files, for the "
             "code of each checkout, one after the other in this run.", "",
             "| stage | " + " | ".join(Path(r["root"]).resolve().name for r in rows) + " |",
             "|---|" + "---|" * len(rows)]
    for name in names:
        lines.append(f"| {name} | " + " | ".join(f"{r['stages'].get(name, float('nan')):.3f}" for r in rows) + " |")
    lines.append("| pandas.read_csv (same files) | " + " | ".join(f"{r['pandas']:.3f}" for r in rows) + " |")
    lines.append("| **x pandas.read_csv** (its seconds / the range's) | " + " | ".join(
        f"**{r['pandas'] / r['stages']['the range, end to end']:.2f}**" for r in rows) + " |")
    # each checkout's pandas ran in its own process, minutes apart on a shared machine: against
    # the fastest of them too, so that a slower pandas does not flatter one checkout
    fastest = min(r["pandas"] for r in rows)
    lines.append("| x the run's fastest pandas.read_csv | " + " | ".join(
        f"{fastest / r['stages']['the range, end to end']:.2f}" for r in rows) + " |")
    return "\n".join(lines) + "\n"



def contact_snapshots(archive: Path) -> tuple[int, int]:
    import netCDF4

    if archive.is_dir():  # a parts archive: the sum over its parts
        counts = [contact_snapshots(part) for part in sorted(archive.glob("part-*.nc"))]
        return sum(n for n, _ in counts), sum(c for _, c in counts)
    with netCDF4.Dataset(archive) as nc:
        active = nc["active"]
        n_t = len(nc.dimensions["time"])
        total = sum(int(np.asarray(active[t:t + 64]).astype(bool).sum()) for t in range(0, n_t, 64))
    return n_t, total


def raw_variables(archive: Path, out: Path, limit: int = 256 << 20) -> int:
    """The archive's numeric variables, raw, into one file (up to ``limit`` bytes)."""
    import netCDF4

    written = 0
    with netCDF4.Dataset(archive) as nc, open(out, "wb") as f:
        nc.set_auto_maskandscale(False)
        for v in nc.variables.values():
            if v.dtype == str or v.dtype.kind not in "biuf" or not v.dimensions or v.dimensions[0] != "time":
                continue
            n_t = v.shape[0]
            for t in range(0, n_t, 64):
                data = np.ascontiguousarray(v[t:t + 64]).tobytes()
                f.write(data)
                written += len(data)
                if written >= limit:
                    return written
    return written


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def side_by_side(directory: Path, archive: Path, work: Path, repeat: int) -> dict:
    """pandas.read_csv of the bodies, read_dump, zstd -1 of the raw variables: MB/s."""
    import pandas as pd

    from fabric.io.dump import read_dump
    from fabric.io.lammps import iter_lammps

    atoms = sorted(directory.glob("atoms_*.dump"))
    pairs = sorted(directory.glob("pairs_*.dump"))
    files = atoms + pairs
    mb = sum(f.stat().st_size for f in files) / 1e6

    def pandas_all():
        for f in files:
            pd.read_csv(f, sep=" ", header=None, skiprows=9, engine="c")

    def gathered():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the replayed box turns back: "rate not constant"
            for _ in iter_lammps(atoms, pairs, dt=DT, block=64):
                pass

    read_dump(atoms[:2])  # compile / load the kernel
    rates = {"pandas.read_csv (bodies)": mb / _best(pandas_all, repeat),
             "read_dump (atoms + pairs)": mb / _best(lambda: (read_dump(atoms), read_dump(pairs)), repeat),
             "iter_lammps (parse + gather into datasets)": mb / _best(gathered, 1)}
    raw = work / "raw.bin"
    n = raw_variables(archive, raw)
    zstd = shutil.which("zstd")
    if zstd:
        seconds = _best(lambda: subprocess.run([zstd, "-1", "-T1", "-q", "-c", str(raw)], stdout=subprocess.DEVNULL,
                                               check=True), repeat)
        rates["zstd -1, 1 thread (raw archive variables)"] = n / 1e6 / seconds
        packed = subprocess.run([zstd, "-1", "-T1", "-q", "-c", str(raw)], capture_output=True, check=True).stdout
        rates["zstd ratio"] = n / len(packed)
    raw.unlink()
    return {"mb": mb, "rates": rates}


def _machine() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",) * 3
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}; load average at start {load[0]:.1f}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[0.25, 1.0], help="GB of dump text")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=2, help="runs of the side-by-side measurements (best kept)")
    ap.add_argument("--dir", type=Path, default=None, help="where the series is written (default: a temporary dir)")
    ap.add_argument("--md", type=Path, default=RESULTS)
    ap.add_argument("--series", type=Path, default=None,
                    help="a series written before by make_series (atoms_<step>.dump, pairs_<step>.dump): not written again")
    ap.add_argument("--stages", type=Path, nargs="*", default=None, metavar="CHECKOUT",
                    help="only the stages of one range in one process, CPU seconds, for the code of each CHECKOUT "
                         "(default: this one), e.g. --stages /work/main . for before and after")
    ap.add_argument("--writer", action="store_true",
                    help="only the stages in one process: read + gather, summary_dataset, to_archive, timed apart")
    ap.add_argument("--parts-archive", action="store_true",
                    help="also run each worker count with --parts (a parts archive, each worker writing its own parts)")
    ap.add_argument("--parts", action="store_true",
                    help="only the seam: each worker writes its ranges to part files (no single writer)")
    args = ap.parse_args(argv)
    if args.stages is not None and args.md == RESULTS:
        args.md = RESULTS.with_name("end_to_end_stages.md")
    started = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    machine = _machine()
    root = Path(tempfile.mkdtemp(dir=args.dir, prefix="fabric-e2e-"))
    rows, side = [], None
    try:
        (root / "all").mkdir()
        if args.series is not None:
            steps = sorted(int(f.stem.split("_")[1]) for f in args.series.glob("atoms_*.dump"))
            files = [(args.series / f"atoms_{k}.dump", args.series / f"pairs_{k}.dump") for k in steps]
        else:
            files = make_series(root / "all", max(args.sizes))
        for size in sorted(args.sizes):
            directory, mb = subset(files, size, root / f"{size:g}GB")
            if args.stages is not None:
                work = root / f"stages-{size:g}"
                work.mkdir()
                rows = stages(directory, work, args.stages or [HERE.parent], args.repeat)
                break
            if args.writer:
                work = root / f"writer-{size:g}"
                work.mkdir()
                got = writer_alone(directory, work)
                rows.append({"size": size, "mb": mb, **got})
                print(size, got, flush=True)
                shutil.rmtree(work)
                continue
            if args.parts:
                for workers in args.workers:
                    work = root / f"parts-{size:g}-{workers}"
                    work.mkdir()
                    got = run_parts(directory, work, workers)
                    rows.append({"size": size, "mb": mb, "workers": f"{workers}, part files", **got,
                                 "peak": got["peak_mb"], "rss_trace": [s for _, s in got["samples"]]})
                    print(f"{size:g} GB, {workers} workers writing parts: {got['seconds']:.1f} s", flush=True)
                    shutil.rmtree(work)
                continue
            for workers, parts in [(w, p) for w in args.workers for p in ((False, True) if args.parts_archive
                                                                          else (False,))]:
                work = root / f"out-{size:g}-{workers}{'-parts' if parts else ''}"
                work.mkdir()
                got = run_cli(directory, work, workers, parts=parts)
                n_t, cs = contact_snapshots(got["archive"])
                size_of = (sum(f.stat().st_size for f in got["archive"].glob("part-*.nc")) if parts
                           else got["archive"].stat().st_size)
                row = {"size": size, "mb": mb, "workers": f"{workers}, --parts" if parts else workers,
                       "seconds": got["seconds"], "peak": got["peak_mb"],
                       "snapshots": n_t, "contact_snapshots": cs,
                       "archive_mb": size_of / 1e6,
                       "rss_trace": [s for _, s in got["samples"]]}
                print(f"{size:g} GB, {workers} workers: {got['seconds']:.1f} s, {mb / got['seconds']:.1f} MB/s, "
                      f"{cs / got['seconds']:.3g} contact-snapshots/s, peak {got['peak_mb']:.0f} MiB", flush=True)
                if side is None:
                    side = side_by_side(directory, got["archive"], work, args.repeat)
                    print(side, flush=True)
                rows.append(row)
                shutil.rmtree(work)
            if size == min(args.sizes):  # the same without the archive: what writing it costs
                work = root / f"out-{size:g}-summary"
                work.mkdir()
                got = run_cli(directory, work, 1, archive=False)
                rows.append({**rows[0], "workers": "1, --no-archive", "seconds": got["seconds"], "peak": got["peak_mb"],
                             "archive_mb": 0.0, "rss_trace": [s for _, s in got["samples"]]})
                print(f"{size:g} GB --no-archive: {got['seconds']:.1f} s", flush=True)
                shutil.rmtree(work)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    command = "python benchmarks/end_to_end.py " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.stages is not None:
        args.md.write_text(stages_report(rows, command.strip(), started, machine))
    elif args.writer:
        args.md.write_text(writer_report(rows, command.strip(), started, machine))
    elif args.parts:
        args.md.write_text(parts_report(rows, command.strip(), started, machine))
    else:
        args.md.write_text(report(rows, side, command.strip(), started, machine))
    print(args.md.read_text())


def _trace(values, points=(0.25, 0.5, 0.75, 1.0)) -> str:
    if not values:
        return ""
    n = len(values)
    return " / ".join(f"{max(values[:max(1, int(p * n))]) / 2**20:.0f}" for p in points)


def report(rows, side, command, started, machine) -> str:
    pandas = side["rates"]["pandas.read_csv (bodies)"]
    lines = [
        "# End to end: dumps to archive plus summary (`fabric convert ... --summary`)", "",
        f"`{command}`, {started}; {machine}. **The machine was shared with other engineers' jobs** "
        "(2 cores, loaded): figures are indicative; ratios within the run mean more. To be re-measured "
        "on a quiet machine.", "",
        __doc__.split("\n\n", 1)[1].split("MB/s are")[0].strip(), "",
        f"Side by side, on the {side['mb']:.0f} MB series:", "",
        "| what | MB/s |", "|---|---|",
        *[f"| {k} | {v:.1f} |" for k, v in side["rates"].items() if k != "zstd ratio"], "",
        f"zstd -1 ratio on the raw variables: {side['rates'].get('zstd ratio', float('nan')):.2f}.", "",
        "| text | workers | snapshots | wall s | MB/s | x pandas.read_csv | contact-snapshots/s | peak RSS MiB "
        "(all processes) | RSS at 25/50/75/100 % of the run | archive MB |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        rate = r["mb"] / r["seconds"]
        lines.append(f"| {r['mb']:.0f} MB | {r['workers']} | {r['snapshots']} | {r['seconds']:.1f} | {rate:.1f} | "
                     f"{rate / pandas:.2f} | {r['contact_snapshots'] / r['seconds']:.3g} | {r['peak']:.0f} | "
                     f"{_trace(r['rss_trace'])} | {r['archive_mb']:.0f} |")
    return "\n".join(lines) + "\n"


def _report(intro: str, columns: list[str], cells: list[list[str]]) -> str:
    """``intro``, then a markdown table with ``columns`` and one row of ``cells`` a run."""
    lines = [intro, "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in cells]) + "\n"


def writer_report(rows, command, started, machine) -> str:
    return _report(f"`{command}`, {started}; {machine} (shared, loaded). The stages of one process timed apart "
                   "(the blocks held in memory between them).",
                   ["text", "read + gather s", "summary_dataset s", "to_archive s", "raw MB", "to_archive raw MB/s",
                    "archive MB"],
                   [[f"{r['mb']:.0f} MB", f"{r['read + gather s']:.1f}", f"{r['summary_dataset s']:.1f}",
                     f"{r['to_archive s']:.1f}", f"{r['raw MB']:.0f}", f"{r['raw MB'] / r['to_archive s']:.1f}",
                     f"{r['archive MB']:.0f}"] for r in rows])


def parts_report(rows, command, started, machine) -> str:
    return _report(f"`{command}`, {started}; {machine} (shared, loaded). Each worker writes whole ranges to part "
                   "files with `fabric.io.onepass.write_range` (archive + summary per range): the seam for the "
                   "directory-of-parts archive, without its format.",
                   ["text", "workers", "snapshots", "wall s", "MB/s", "contact-snapshots/s",
                    "peak RSS MiB (all processes)", "parts MB"],
                   [[f"{r['mb']:.0f} MB", str(r["workers"]), str(r["snapshots"]), f"{r['seconds']:.1f}",
                     f"{r['mb'] / r['seconds']:.1f}", f"{r['contact_snapshots'] / r['seconds']:.3g}",
                     f"{r['peak']:.0f}", f"{r['archive_mb']:.0f}"] for r in rows])


if __name__ == "__main__":
    main()
