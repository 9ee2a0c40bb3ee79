"""Benchmark of the netCDF archive: write throughput, compression, two read patterns.

Run: ``python benchmarks/archive.py [--contacts 5000] [--snapshots 400] [--dir DIR]``.

A synthetic history (about 370 MB uncompressed by default) with realistic structure:
contacts live for a random span of snapshots (NaN and ``active = False`` outside it),
normals and arms turn slowly, velocities and spins vary smoothly with small noise, radii
are constant in time. It is written with several chunk layouts, and read back with the
two access patterns that matter:

* one snapshot: every variable at one time, all contacts;
* time series: every variable over all times for 100 contacts, either scattered
  (a random sample, the usual case: contacts picked by a criterion) or consecutive.

Reads go through ``xarray.open_dataset`` without dask (the backend's lazy indexing
reads only the selected hyperslab), the same reader for every layout, plus
``fabric.io.archive.open_archive`` (dask) for the default layout. Timings are the best
of three, with the file in the page cache (warm): they measure the layout and the
decompression, not the disk.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import xarray as xr

from fabric.io.archive import DEFAULT_CHUNKS, open_archive, to_archive
from fabric.schema import VARIABLES
from fabric.synthetic import random_contacts


def history(n_time: int, n_contact: int, seed: int = 1) -> xr.Dataset:
    """Slowly varying contact history with contacts that appear and disappear."""
    rng = np.random.default_rng(seed)
    base = random_contacts(1, n_contact, seed=seed)
    t = np.arange(n_time, dtype=float)[:, None, None]
    dt = 1e-4  # s

    def smooth(scale, d=3):
        phase = rng.uniform(0, 2 * np.pi, (1, n_contact, d))
        omega = rng.uniform(0.005, 0.05, (1, n_contact, d))
        noise = 1e-3 * rng.normal(size=(n_time, n_contact, d))
        return scale * (np.sin(omega * t + phase) + noise)

    normal = base["normal"].values + 0.2 * smooth(1.0)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    r_p, r_q = base["radius_p"].values, base["radius_q"].values
    data = {
        "normal": normal,
        "arm_p": r_p[..., None] * normal,
        "arm_q": -r_q[..., None] * normal,
        "velocity_p": smooth(1e-2),
        "velocity_q": smooth(1e-2),
        "spin_p": smooth(10.0),
        "spin_q": smooth(10.0),
        "radius_p": np.broadcast_to(r_p, (n_time, n_contact)),
        "radius_q": np.broadcast_to(r_q, (n_time, n_contact)),
    }
    start = rng.integers(0, n_time // 2, n_contact)
    life = rng.integers(n_time // 4, n_time, n_contact)
    active = (t[..., 0] >= start) & (t[..., 0] < start + life)
    ds = xr.Dataset(coords={"time": ("time", dt * t[:, 0, 0], {"units": "s"}), "i": ["x", "y", "z"],
                            "p": base["p"], "q": base["q"]})
    for name, values in data.items():
        values = np.where(active if values.ndim == 2 else active[..., None], values, np.nan)
        ds[name] = (VARIABLES[name].dims, values, VARIABLES[name].attrs())
    ds["active"] = (("time", "contact"), active, VARIABLES["active"].attrs())
    return ds


def best_of(f, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def measure(ds: xr.Dataset, path: Path, write, label: str, idx_scattered, idx_block) -> dict:
    t_write = best_of(lambda: write(ds, path), repeat=1)
    size = path.stat().st_size
    mid = ds.sizes["time"] // 2

    def read(select):
        with xr.open_dataset(path, engine="netcdf4", chunks=None, decode_timedelta=False) as f:
            select(f).load()

    return {
        "layout": label,
        "write MB/s": ds.nbytes / 1e6 / t_write,
        "ratio": ds.nbytes / size,
        "file MB": size / 1e6,
        "snapshot ms": 1e3 * best_of(lambda: read(lambda f: f.isel(time=mid))),
        "100 scattered ms": 1e3 * best_of(lambda: read(lambda f: f.isel(contact=idx_scattered))),
        "100 consecutive ms": 1e3 * best_of(lambda: read(lambda f: f.isel(contact=idx_block))),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--contacts", type=int, default=5000)
    parser.add_argument("--snapshots", type=int, default=400)
    parser.add_argument("--dir", default=None, help="scratch directory (default: a temporary one)")
    args = parser.parse_args()

    ds = history(args.snapshots, args.contacts)
    rng = np.random.default_rng(0)
    scattered = np.sort(rng.choice(args.contacts, 100, replace=False))
    block = np.arange(args.contacts // 2, args.contacts // 2 + 100)
    n_t, n_c = ds.sizes["time"], ds.sizes["contact"]
    print(f"history: {n_t} snapshots x {n_c} contacts, {ds.nbytes / 1e6:.0f} MB uncompressed")

    def fabric(chunks, complevel=4):
        return lambda d, p: to_archive(d, p, chunks=chunks, complevel=complevel)

    def contiguous(d, p):
        d.to_netcdf(p, engine="netcdf4")

    c_t, c_c = DEFAULT_CHUNKS["time"], DEFAULT_CHUNKS["contact"]
    layouts = [
        (f"fabric default ({c_t}, {c_c}) zlib4", fabric(None)),
        (f"fabric ({c_t}, {c_c}) zlib1", fabric(None, complevel=1)),
        (f"fabric ({c_t}, {c_c}) uncompressed", fabric(None, complevel=0)),
        ("fabric (32, 512) zlib4", fabric({"time": 32, "contact": 512})),
        ("fabric (64, 128) zlib4", fabric({"time": 64, "contact": 128})),
        (f"snapshot-shaped (1, {n_c}) zlib4", fabric({"time": 1, "contact": n_c})),
        (f"series-shaped ({n_t}, 32) zlib4", fabric({"time": n_t, "contact": 32})),
        ("contiguous, uncompressed (xarray)", contiguous),
    ]
    rows = []
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        for k, (label, write) in enumerate(layouts):
            rows.append(measure(ds, Path(tmp) / f"layout{k}.nc", write, label, scattered, block))
            print(f"  measured {label}", flush=True)
        default = Path(tmp) / "layout0.nc"
        mid = n_t // 2
        lazy = {
            "snapshot": best_of(lambda: open_archive(default).isel(time=mid).compute()),
            "scattered": best_of(lambda: open_archive(default).isel(contact=scattered).compute()),
            "open": best_of(lambda: open_archive(default)),
        }
        extra = ds.isel(time=slice(n_t - 8, None)).assign_coords(time=ds.time[-8:] + ds.time[-1] + 1)
        t_append = best_of(lambda: to_archive(extra, Path(tmp) / "layout2.nc", mode="a"), repeat=1)

    cols = list(rows[0])
    widths = [max(len(c), 10) for c in cols]
    widths[0] = max(len(r["layout"]) for r in rows)
    print()
    print("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cols, widths))))
    for r in rows:
        cells = [r["layout"].ljust(widths[0])]
        cells += [f"{r[c]:.1f}".rjust(w) for c, w in zip(cols[1:], widths[1:])]
        print("  ".join(cells))
    print()
    print(f"open_archive (dask, default layout): open {1e3 * lazy['open']:.1f} ms, one snapshot "
          f"{1e3 * lazy['snapshot']:.0f} ms, 100 scattered contacts {1e3 * lazy['scattered']:.0f} ms")
    print(f"append 8 snapshots to the uncompressed {rows[2]['file MB']:.0f} MB archive (copy-on-write): "
          f"{1e3 * t_append:.0f} ms")


if __name__ == "__main__":
    main()
