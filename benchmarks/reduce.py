"""Reductions over an archive against the archive's raw read rate, side by side.

Run: ``python benchmarks/reduce.py [--snapshots 512] [--contacts 8192] [--repeats 3]``.

Two archives are made once (kept in ``--dir``, default ``/tmp/fabric-bench-reduce``) from
the long history of ``benchmarks/pipeline.py`` (the embedded YADE sample replayed and
tiled; the default codec, zstd 1): the raw history, and its decomposition
(``fabric.pipeline.decompose_archive``, motions ``sliding`` and ``rolling_3``, with
``active``, ``normal``, the radii and ``force_normal`` kept beside them).

Then, in this one process and interleaved (each case once per round, ``--repeats``
rounds, best time kept; the page cache is warm, so the cost is decompression and
compute), each reduction beside the raw read of exactly the variables it needs:

* **read**: every chunk of those variables read into memory with ``netCDF4`` directly
  (one thread; no dask, no analysis), in slabs of 64 snapshots x all contacts, and in
  the dask chunks the reduction uses (the same file chunks either way);
* **fabric_tensor**: ``fabric.analyses.fabric_tensor(fabric.open_archive(path))``,
  ``.compute()`` (reads ``normal``, ``active``), with open_archive's default chunks and
  with the chunks ``summarize`` chooses;
* **summary_dataset**: ``fabric.pipeline.summary_dataset`` on the decomposed archive
  opened with the chunks ``summarize`` chooses, ``.compute()``; the same through the
  composed analyses (the code before the one-pass path, kept for other options);
* **summarize**: ``fabric.pipeline.summarize(decomposed, out)`` end to end, the file
  written; and of the raw archive (decomposing on the fly), beside the read of the
  decomposition's inputs.

Every case opens the file anew (``fresh``: HDF5 shares an open dataset's chunk cache
between handles, so a handle left open would serve a later read from memory). Ratio =
raw read time / reduction time. Writes ``benchmarks/results/reduce.md``.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import sys
import time
from pathlib import Path

import dask
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _timing import raw_read  # noqa: E402


def make_archives(folder: Path, n_t: int, n_c: int) -> tuple[Path, Path]:
    from fabric import pipeline
    from pipeline import write_archive

    raw = folder / f"raw_{n_t}x{n_c}.nc"
    dec = folder / f"decomposed_{n_t}x{n_c}.nc"
    if not raw.exists():
        write_archive(raw, n_t, n_c)
    if not dec.exists():
        pipeline.decompose_archive(raw, dec, ["sliding", "rolling_3"], progress=False)
    return raw, dec


def fresh() -> None:
    """Close every file xarray still holds, so that each case reads through a new handle
    with an empty HDF5 chunk cache. HDF5 shares one open dataset, and its chunk cache,
    between the handles of one process: a handle left open (``Dataset.chunk`` drops the
    ``close`` of ``open_dataset``, so ``open_archive(...).close()`` leaves the file to the
    garbage collector) would serve a later read from memory, decompressing nothing."""
    from xarray.backends.file_manager import FILE_CACHE

    gc.collect()
    if len(FILE_CACHE):
        raise RuntimeError(f"files still open: {list(FILE_CACHE.keys())}")


def summary_inputs(path: Path, **kw):
    """Variables ``summarize`` reads from ``path`` and the chunks it chooses."""
    import fabric
    from fabric import pipeline

    header = fabric.open_archive(path)
    try:
        reads = pipeline.summary_variables(header)
        extra = pipeline.motion_bytes([m for m in ("sliding", "rolling_3") if m not in header])
    finally:
        header.close()
    chunks = pipeline.choose_chunks(path, pipeline.DEFAULT_BUDGET, variables=reads, extra_bytes_per_cell=extra)
    return reads, chunks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--snapshots", type=int, default=512)
    ap.add_argument("--contacts", type=int, default=8192)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dir", default="/tmp/fabric-bench-reduce")
    ap.add_argument("--no-raw-summary", action="store_true", help="skip summarize of the raw archive")
    args = ap.parse_args()
    folder = Path(args.dir)
    folder.mkdir(parents=True, exist_ok=True)
    n_t, n_c = args.snapshots, args.contacts
    load0 = os.getloadavg()

    import fabric
    from fabric import pipeline
    from fabric.analyses import summary as _summary
    from fabric.io import memory
    from fabric.analyses.tensors import fabric_tensor

    raw, dec = make_archives(folder, n_t, n_c)
    out = folder / "summary.nc"
    probe = fabric.open_archive(dec)
    default_chunks = {"time": probe.chunks["time"][0], "contact": probe.chunks["contact"][0]}
    probe.close()
    del probe
    sum_reads, sum_chunks = summary_inputs(dec)
    raw_reads, raw_chunks = summary_inputs(raw)

    def tensor(chunks=None):
        ds = fabric.open_archive(dec, chunks=chunks)
        with dask.config.set(scheduler="threads"):
            return fabric_tensor(ds).compute()

    def summary(composed=False):
        covers = _summary.covers
        if composed:
            _summary.covers = lambda *a: False  # the composed path, for comparison
        try:
            ds = fabric.open_archive(dec, chunks=sum_chunks)
            with memory.small_chunk_cache(), dask.config.set(scheduler="threads"):
                return pipeline.summary_dataset(ds[[v for v in ds.data_vars if v in sum_reads]]).compute()
        finally:
            _summary.covers = covers

    tv = ["normal", "active"]
    cases = {
        "read normal, active: slabs": lambda: raw_read(dec, tv),
        "read normal, active: open_archive's chunks": lambda: raw_read(dec, tv, default_chunks),
        "read normal, active: summarize's chunks": lambda: raw_read(dec, tv, sum_chunks),
        "fabric_tensor, open_archive's chunks": tensor,
        "fabric_tensor, summarize's chunks": lambda: tensor(sum_chunks),
        "read summary inputs: slabs": lambda: raw_read(dec, sum_reads),
        "read summary inputs: summarize's chunks": lambda: raw_read(dec, sum_reads, sum_chunks),
        "summary_dataset": summary,
        "summary_dataset, composed path (before)": lambda: summary(composed=True),
        "summarize to a file": lambda: pipeline.summarize(dec, out, progress=False),
    }
    pairs = [
        ("fabric_tensor, open_archive's chunks", "read normal, active: slabs",
         "read normal, active: open_archive's chunks"),
        ("fabric_tensor, summarize's chunks", "read normal, active: slabs", "read normal, active: summarize's chunks"),
        ("summary_dataset", "read summary inputs: slabs", "read summary inputs: summarize's chunks"),
        ("summary_dataset, composed path (before)", "read summary inputs: slabs",
         "read summary inputs: summarize's chunks"),
        ("summarize to a file", "read summary inputs: slabs", "read summary inputs: summarize's chunks"),
    ]
    if not args.no_raw_summary:
        cases["read inputs of summarize (raw archive): slabs"] = lambda: raw_read(raw, raw_reads)
        cases["read inputs of summarize (raw archive): its chunks"] = lambda: raw_read(raw, raw_reads, raw_chunks)
        cases["summarize of the raw archive (decomposes)"] = lambda: pipeline.summarize(raw, out, progress=False)
        pairs.append(("summarize of the raw archive (decomposes)", "read inputs of summarize (raw archive): slabs",
                      "read inputs of summarize (raw archive): its chunks"))
    best = {name: np.inf for name in cases}
    cpu = {name: np.inf for name in cases}
    for func in cases.values():  # warm-up: page cache, numba, dask
        fresh()
        func()
    for _ in range(args.repeats):
        for name, func in cases.items():
            fresh()
            start, start_cpu = time.perf_counter(), time.process_time()
            func()
            best[name] = min(best[name], time.perf_counter() - start)
            cpu[name] = min(cpu[name], time.process_time() - start_cpu)
    load1 = os.getloadavg()
    total = n_t * n_c
    lines = [
        "# Reductions over an archive against its raw read rate",
        "",
        f"`python benchmarks/reduce.py --snapshots {n_t} --contacts {n_c} --repeats {args.repeats}` "
        f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}); {platform.node()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, dask threaded scheduler. The machine is shared: load average "
        f"{load0[0]:.1f} at the start, {load1[0]:.1f} at the end (on {os.cpu_count()} cores), so wall times "
        "carry other jobs' load; process CPU times (all threads of this process) are given beside them.",
        "",
        f"History: {n_t} snapshots x {n_c} contacts = {total:.3g} contact-snapshots (the replayed YADE sample of "
        f"`benchmarks/pipeline.py`, zstd 1); the decomposed archive {dec.stat().st_size / 1e6:.0f} MB, the raw one "
        f"{raw.stat().st_size / 1e6:.0f} MB. open_archive's dask chunks {default_chunks}; summarize's "
        f"{sum_chunks} (reads {', '.join(sum_reads)}). Best of {args.repeats} interleaved rounds, warm page cache, "
        "every case through a new file handle (an empty HDF5 chunk cache).",
        "",
        "| case | wall s | CPU s | contact-snapshots/s |",
        "|---|---|---|---|",
    ]
    for name in cases:
        lines.append(f"| {name} | {best[name]:.3f} | {cpu[name]:.3f} | {total / best[name]:.3g} |")
    lines += ["", "Ratio = raw read time / reduction time (1.0: the reduction runs at the archive's read rate; "
              "the goal of issue 13 is >= 0.8):", "",
              "| reduction | of the slab read (wall) | of the same-chunk read (wall) | of the slab read (CPU) "
              "| of the same-chunk read (CPU) |", "|---|---|---|---|---|"]
    for red, slab, same in pairs:
        lines.append(f"| {red} | {best[slab] / best[red]:.2f} | {best[same] / best[red]:.2f} | "
                     f"{cpu[slab] / cpu[red]:.2f} | {cpu[same] / cpu[red]:.2f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    target = HERE / "results" / "reduce.md"
    notes = ""
    if target.exists() and "<!-- notes -->" in target.read_text():
        notes = target.read_text()[target.read_text().index("<!-- notes -->"):]
    target.write_text(text + ("\n" + notes if notes else ""))


if __name__ == "__main__":
    main()
