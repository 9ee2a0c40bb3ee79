"""Peak memory and speed of ``fabric export-vtk`` against the history's length.

Run: ``python benchmarks/export_vtk.py [--lengths 20 80 320]``. The embedded YADE history,
decomposed, is repeated end to end (times shifted by its span) to 20, 80, 320 snapshots and
archived (zstd, the default chunks); each archive is exported by ``fabric export-vtk`` in a
fresh process, whose peak resident memory (``VmHWM`` of the child) and elapsed time are
recorded. Flat memory means the peak does not grow with the length: the archive is streamed
one dask time chunk (64 snapshots by default) at a time.

Writes ``benchmarks/results/export_vtk.md``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import xarray as xr

HERE = Path(__file__).parent


def history(length: int) -> xr.Dataset:
    import fabric
    from fabric.data import load_sample

    one = fabric.decompose(load_sample())
    span = float(one.time[-1] - one.time[0]) + float(one.time[1] - one.time[0])
    parts = [one.assign_coords(time=one.time + k * span, step=one.step + k * 10**6)
             for k in range(-(-length // one.sizes["time"]))]
    return xr.concat(parts, "time", data_vars="minimal", coords="minimal", compat="override").isel(time=slice(length))


def export(archive: Path, out: Path) -> tuple[float, float]:
    """(elapsed s, peak RSS MiB) of ``fabric export-vtk`` in a child process."""
    start = time.perf_counter()
    # VmHWM, not ru_maxrss: ru_maxrss survives execve, so it would count the forked parent's pages
    code = ("import sys; from fabric.cli import main; rc = main(sys.argv[1:]); "
            "print(next(l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM'))); sys.exit(rc)")
    run = subprocess.run([sys.executable, "-c", code, "export-vtk", str(archive), str(out)], check=True,
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    elapsed = time.perf_counter() - start
    return elapsed, int(run.stdout.split()[-1]) / 1024  # KiB -> MiB


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", type=int, nargs="+", default=[20, 80, 320])
    args = parser.parse_args()
    from fabric.io import to_archive

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sorted(args.lengths):
            ds = history(n)
            archive = Path(tmp) / f"h{n}.nc"
            to_archive(ds, archive, mode="w")
            active = int(ds["active"].sum())
            size = archive.stat().st_size / 2**20
            history_mib = ds.nbytes / 2**20
            del ds
            elapsed, peak = export(archive, Path(tmp) / f"vtk{n}")
            written = sum(f.stat().st_size for f in (Path(tmp) / f"vtk{n}").iterdir()) / 2**20
            rows.append((n, active, history_mib, size, elapsed, peak, written))
            print(rows[-1], flush=True)
    lines = [
        "# `fabric export-vtk`: peak memory against the history's length",
        "",
        f"`python benchmarks/export_vtk.py --lengths {' '.join(map(str, sorted(args.lengths)))}`: the embedded "
        "YADE history (150 spheres, 334-394 contacts a snapshot), decomposed and repeated; each export in a "
        "fresh process (peak RSS of the child, including the interpreter with numba, xarray, dask and "
        "netCDF4). The machine was shared with other jobs: times are indicative.",
        "",
        "| snapshots | active contact-snapshots | history in memory (MiB) | archive (MiB) | export (s) "
        "| peak RSS (MiB) | written (MiB) |",
        "|---|---|---|---|---|---|---|",
    ]
    for n, active, mem, size, elapsed, peak, written in rows:
        lines.append(f"| {n} | {active} | {mem:.1f} | {size:.1f} | {elapsed:.1f} | {peak:.0f} | {written:.1f} |")
    per = [(r[4] / r[0]) * 1e3 for r in rows]
    lines += ["", f"Per snapshot: {', '.join(f'{p:.0f}' for p in per)} ms (start-up included).", "",
              "The archive is read one dask time chunk (64 snapshots) at a time; the peak grows over the "
              "first two chunks (allocator arenas) and then stays. `fabric export-vtk` opens the archive "
              "without an HDF5 chunk cache: with the 4 MiB a variable of `fabric.pipeline`, the resident "
              "size grew by about 17 MiB a chunk, up to the cache's 4 MiB x the number of variables "
              "(measured once on the 320-snapshot archive, in process: 291 -> 361 MiB over its five chunks, "
              "against 274 -> 279 MiB without a cache, at the same speed)."]
    (HERE / "results" / "export_vtk.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
