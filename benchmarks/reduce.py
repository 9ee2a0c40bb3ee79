"""Reductions over an archive against the archive's raw read rate, side by side.

Run: ``python benchmarks/reduce.py [--snapshots 256] [--contacts 20000] [--repeats 3]``.

Two archives are made once (kept in ``--dir``, default ``/tmp/fabric-bench-reduce``) from
the long history of ``benchmarks/pipeline.py`` (the embedded YADE sample replayed and
tiled; the default codec, zstd 1): the raw history, and its decomposition
(``fabric.pipeline.decompose_archive``, motions ``sliding`` and ``rolling_3``, with
``active``, ``normal``, the radii and ``force_normal`` kept beside them).

Then, in this one process and interleaved (each case once per round, ``--repeats``
rounds, best time kept; the page cache is warm, so the cost is decompression and
compute), each reduction beside the raw read of exactly the variables it needs:

* **raw read**: every chunk of those variables read into memory with ``netCDF4``
  directly (one thread, slabs of the dask time chunk x all contacts, the file's own
  chunks; no dask, no analysis);
* **fabric_tensor**: ``fabric.analyses.fabric_tensor(fabric.open_archive(path))`` and
  ``.compute()`` on the threaded scheduler (reads ``normal``, ``active``);
* **summary_dataset**: ``fabric.pipeline.summary_dataset`` on the decomposed archive
  opened with the chunks ``summarize`` chooses, ``.compute()`` (reads ``sliding``,
  ``rolling_3``, ``normal``, ``active``);
* **summarize**: ``fabric.pipeline.summarize(decomposed, out)`` end to end, the file
  written (the same reads);
* **summarize (raw)**: ``summarize`` of the raw archive, decomposing on the fly (reads the
  decomposition's inputs, ``normal`` and ``active``).

Ratio = raw read time / reduction time (1.0: the reduction runs at the read rate).
Writes ``benchmarks/results/reduce.md``.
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


def raw_read(path: Path, names, time_chunk: int) -> float:
    """Read ``names`` whole into memory with netCDF4, in slabs of ``time_chunk`` snapshots."""
    import netCDF4

    start = time.perf_counter()
    with netCDF4.Dataset(path) as nc:
        n_t = len(nc.dimensions["time"])
        for name in names:
            var = nc[name]
            var.set_auto_maskandscale(False)
            for t0 in range(0, n_t, time_chunk):
                np.asarray(var[t0:t0 + time_chunk])
    return time.perf_counter() - start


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
        needed = ("sliding", "rolling_3")
        present = [m for m in needed if m in header]
        reads = sorted(set(pipeline._inputs_of(header, [m for m in needed if m not in present])) | set(present)
                       | ({"normal", "active"} & set(header.data_vars)))
        extra = sum(pipeline._MOTION_BYTES[m] for m in needed if m not in present)
    finally:
        header.close()
    chunks = pipeline.choose_chunks(path, pipeline.DEFAULT_BUDGET, variables=reads, extra_bytes_per_cell=extra)
    return reads, chunks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--snapshots", type=int, default=256)
    ap.add_argument("--contacts", type=int, default=20_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dir", default="/tmp/fabric-bench-reduce")
    ap.add_argument("--no-raw-summary", action="store_true", help="skip summarize of the raw archive")
    args = ap.parse_args()
    folder = Path(args.dir)
    folder.mkdir(parents=True, exist_ok=True)
    n_t, n_c = args.snapshots, args.contacts

    import fabric
    from fabric import pipeline
    from fabric.analyses.tensors import fabric_tensor

    raw, dec = make_archives(folder, n_t, n_c)
    out = folder / "summary.nc"
    probe = fabric.open_archive(dec)
    tensor_chunk = probe.chunks["time"][0]
    probe.close()
    del probe
    sum_reads, sum_chunks = summary_inputs(dec)
    raw_reads, raw_chunks = summary_inputs(raw)

    def tensor():
        ds = fabric.open_archive(dec)
        try:
            with dask.config.set(scheduler="threads"):
                return fabric_tensor(ds).compute()
        finally:
            ds.close()

    def summary():
        ds = fabric.open_archive(dec, chunks=sum_chunks)
        try:
            with pipeline._small_chunk_cache(), dask.config.set(scheduler="threads"):
                return pipeline.summary_dataset(ds[[v for v in ds.data_vars if v in sum_reads]]).compute()
        finally:
            ds.close()

    def composed():
        from fabric.analyses import _summary

        covers = _summary.covers
        _summary.covers = lambda *a: False  # the composed path, for comparison
        try:
            return summary()
        finally:
            _summary.covers = covers

    cases = {
        "raw read: normal, active": lambda: raw_read(dec, ["normal", "active"], tensor_chunk),
        "fabric_tensor": tensor,
        "raw read: " + ", ".join(sum_reads): lambda: raw_read(dec, sum_reads, sum_chunks["time"]),
        "summary_dataset (decomposed)": summary,
        "summary_dataset (decomposed), composed path": composed,
        "summarize (decomposed)": lambda: pipeline.summarize(dec, out, progress=False),
    }
    if not args.no_raw_summary:
        cases["raw read: inputs of summarize (raw)"] = lambda: raw_read(raw, raw_reads, raw_chunks["time"])
        cases["summarize (raw)"] = lambda: pipeline.summarize(raw, out, progress=False)
    best = {name: np.inf for name in cases}
    cpu = {name: np.inf for name in cases}
    for name, func in cases.items():  # warm-up: page cache, numba, dask
        fresh()
        func()
    for _ in range(args.repeats):
        for name, func in cases.items():
            fresh()
            start, start_cpu = time.perf_counter(), time.process_time()
            func()
            best[name] = min(best[name], time.perf_counter() - start)
            cpu[name] = min(cpu[name], time.process_time() - start_cpu)
    total = n_t * n_c
    names = list(cases)
    pairs = [(names[0], names[1]), (names[2], names[3]), (names[2], names[4]), (names[2], names[5])]
    if not args.no_raw_summary:
        pairs.append((names[6], names[7]))
    for name in names:
        print(f"{name:<60} {best[name]:8.3f} s (cpu {cpu[name]:.3f} s) {total / best[name]:10.3g} contact-snapshots/s")
    for read, red in pairs:
        print(f"{red:<40} / {read:<40}: {best[read] / best[red]:.2f}")


if __name__ == "__main__":
    main()
