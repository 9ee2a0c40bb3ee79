"""Throughput of the contact-normal fabric tensor against the machine's streaming bound.

Run: ``python benchmarks/analyses.py [--snapshots 10000] [--contacts 10000] [--complevel 1]``
(default 10^8 contact-snapshots). Everything is measured in this one process, side by
side, since the machines are shared and noisy:

* the streaming bound: the bytes each contact-snapshot must read (``normal``, 3 float64,
  and ``active``, 1 byte as stored) divided by the all-core copy bandwidth
  (``benchmarks/_bandwidth.py``);
* the numba moment kernel alone on numpy arrays in memory (``masked_moments``);
* ``fabric_tensor`` on a numpy-backed dataset in memory;
* the archive read alone: every chunk of ``normal`` and ``active`` decompressed and
  touched (``dask`` sum), no analysis;
* ``fabric_tensor`` end to end, lazily from the netCDF archive (``fabric.open_archive``,
  threaded dask scheduler), then ``.compute()``.

The archive is written once by a child process (so that its memory does not count in
this process's peak) with ``fabric.io.to_archive`` from synthetic snapshots (isotropic
random normals, 90 % active, a different draw per block of 16 snapshots) and kept in
``--dir`` (default ``/tmp/fabric-bench``) for later runs. Peak memory: this process's
``resource.getrusage(RUSAGE_SELF).ru_maxrss``. Writes ``benchmarks/results/analyses.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import dask
import numpy as np
import xarray as xr

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

from _bandwidth import best_time, copy_bandwidth

BYTES_PER_CONTACT = 3 * 8 + 1  # normal (float64 x 3) + active (int8 on disk)
BLOCK = 16


def blocks(n_time: int, n_contact: int, seed: int = 0):
    """Synthetic snapshots, one dataset per block of ``BLOCK`` snapshots."""
    rng = np.random.default_rng(seed)
    for start in range(0, n_time, BLOCK):
        t = min(BLOCK, n_time - start)
        n = rng.standard_normal((t, n_contact, 3))
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        active = rng.uniform(size=(t, n_contact)) < 0.9
        n[~active] = np.nan
        yield xr.Dataset(
            {"normal": (("time", "contact", "i"), n, {"units": "1"}),
             "active": (("time", "contact"), active)},
            coords={"time": ("time", 1e-3 * np.arange(start, start + t), {"units": "s"}),
                    "i": ["x", "y", "z"],
                    "p": ("contact", np.arange(n_contact)), "q": ("contact", np.arange(n_contact) + n_contact)},
        )


def write_archive(path: Path, n_time: int, n_contact: int, complevel: int) -> None:
    import fabric

    fabric.io.to_archive(blocks(n_time, n_contact), path, complevel=complevel)


def maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--snapshots", type=int, default=10_000)
    ap.add_argument("--contacts", type=int, default=10_000)
    ap.add_argument("--complevel", type=int, default=1)
    ap.add_argument("--chunk-time", type=int, default=256, help="dask chunks along time when reading")
    ap.add_argument("--dir", default="/tmp/fabric-bench")
    ap.add_argument("--write-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    n_t, n_c = args.snapshots, args.contacts
    total = n_t * n_c
    folder = Path(args.dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"fabric_tensor_{n_t}x{n_c}_z{args.complevel}.nc"
    if args.write_only:
        write_archive(path, n_t, n_c, args.complevel)
        return

    import fabric
    from fabric.analyses.reductions import masked_moments
    from fabric.analyses.tensors import fabric_tensor

    rows = []
    write_s = None
    if not path.exists():
        start = time.perf_counter()
        subprocess.run([sys.executable, __file__, "--write-only", "--snapshots", str(n_t), "--contacts", str(n_c),
                        "--complevel", str(args.complevel), "--dir", str(folder)], check=True)
        write_s = time.perf_counter() - start
    size_gb = path.stat().st_size / 1e9
    rss0 = maxrss_mb()

    ds = fabric.open_archive(path, chunks={"time": args.chunk_time})
    with dask.config.set(scheduler="threads"):
        # Warm the page cache and measure the read + decompression alone.
        start = time.perf_counter()
        dask.compute(ds["normal"].data.sum(), ds["active"].data.sum())
        read_cold = time.perf_counter() - start
        start = time.perf_counter()
        dask.compute(ds["normal"].data.sum(), ds["active"].data.sum())
        read_s = time.perf_counter() - start
        read_rate = total / read_s
        start = time.perf_counter()
        F = fabric_tensor(ds)
        graph_s = time.perf_counter() - start
        start = time.perf_counter()
        values = F.compute()
        run_s = time.perf_counter() - start
    assert np.allclose(values.isel(time=0).values, np.eye(3) / 3, atol=0.02)
    rss = maxrss_mb()  # peak of the archive phase (before the in-memory runs below)

    bandwidth = copy_bandwidth(1 << 29)
    bound = bandwidth / BYTES_PER_CONTACT  # contact-snapshots per second
    rows.append(("streaming bound (copy bandwidth / 25 B)", bound, 1.0))
    rows.append(("archive read + decompress only (dask sum)", read_rate, read_rate / bound))
    rows.append(("fabric_tensor lazily from the archive, end to end", total / run_s, total / run_s / bound))

    # In memory: a slab of 10^7 contact-snapshots (or less).
    mem_t = max(1, min(n_t, 10_000_000 // n_c))
    slab = next(iter(blocks(mem_t, n_c, seed=1))) if mem_t <= BLOCK else xr.concat(
        list(blocks(mem_t, n_c, seed=1)), "time")
    mask, normal = slab["active"].values, slab["normal"].values
    k = best_time(lambda: masked_moments(mask, normal))
    rows.append(("numba kernel, numpy in memory", mask.size / k, mask.size / k / bound))
    k = best_time(lambda: fabric_tensor(slab).values)
    rows.append(("fabric_tensor, numpy-backed dataset", mask.size / k, mask.size / k / bound))

    rows.append(rows.pop(1))
    rows.append(rows.pop(1))

    print(f"granular-fabric fabric_tensor benchmark: {n_t} snapshots x {n_c} contacts = {total:.3g} "
          f"contact-snapshots; archive {size_gb:.2f} GB (zlib {args.complevel}){'' if write_s is None else f', written in {write_s:.0f} s'}")
    print(f"{os.cpu_count()} cores, copy bandwidth {bandwidth / 1e9:.1f} GB/s (read + write), "
          f"{BYTES_PER_CONTACT} B read per contact-snapshot")
    print(f"{'what':<52} {'contact-snapshots/s':>20} {'of bound':>9}")
    for name, rate, frac in rows:
        print(f"{name:<52} {rate:>20.3g} {frac:>9.1%}")
    print(f"first (cold-cache) archive read {read_cold:.1f} s; graph build {graph_s * 1e3:.0f} ms; "
          f"end-to-end compute {run_s:.1f} s")
    print(f"peak RSS while reading the archive {rss:.0f} MB (before: {rss0:.0f} MB; raw data {total * 25 / 1e9:.1f} GB)")
    out = {
        "snapshots": n_t, "contacts": n_c, "contact_snapshots": total, "archive_gb": size_gb,
        "complevel": args.complevel, "chunk_time": args.chunk_time, "cores": os.cpu_count(),
        "copy_bandwidth_Bps": bandwidth, "bytes_per_contact": BYTES_PER_CONTACT,
        "rates": {name: rate for name, rate, _ in rows}, "end_to_end_s": run_s, "read_only_s": read_s,
        "cold_read_s": read_cold, "peak_rss_mb": rss, "write_s": write_s,
        "machine": platform.platform(), "python": platform.python_version(),
    }
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "analyses.json").write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
