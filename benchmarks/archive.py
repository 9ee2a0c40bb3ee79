"""Benchmark of the netCDF archive: write throughput, compression, two read patterns.

Run: ``python benchmarks/archive.py [--contacts 5000] [--snapshots 400] [--repeat 5] [--dir DIR]``.
Writes ``benchmarks/results/archive.md`` (``--md``; a section from the line
``<!-- notes -->`` on is kept when it is rewritten).

A synthetic history (about 370 MB uncompressed by default) with realistic structure:
contacts live for a random span of snapshots (NaN and ``active = False`` outside it),
normals and arms turn slowly, velocities and spins vary smoothly with small noise, radii
are constant in time. It is written with several chunk layouts, and read back with the
two access patterns that matter:

* one snapshot: every variable at one time, all contacts;
* time series: every variable over all times for 1 contact, or for 100 contacts, either
  scattered (a random sample, the usual case: contacts picked by a criterion) or
  consecutive.

Reads go through ``xarray.open_dataset`` without dask (the backend's lazy indexing
reads only the selected hyperslab), the same reader for every layout, plus
``fabric.io.archive.open_archive`` (dask) for the default layout, with its default dask
chunks (the file's) and with larger ones (4 x 4 file chunks, and whole). Each read opens the
file afresh (so HDF5's chunk cache starts empty) and is repeated ``--repeat`` times;
the tables give the best and the range (the machine is shared). The file is in the page
cache (warm): the timings measure the layout and the decompression, not the disk. The
layouts are measured one after the other in one run, on the same data. The compression
ratio is the in-memory size (``Dataset.nbytes``) over the file size; it is also given
for the LAMMPS fixture ``tests/data/lammps/series`` (real DEM output) converted with the
defaults.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import xarray as xr

from fabric.io.archive import DEFAULT_CHUNKS, open_archive, to_archive
from fabric.schema import VARIABLES
from fabric.synthetic import random_contacts

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "archive.md"
FIXTURE = HERE.parent / "tests" / "data" / "lammps" / "series"
NOTES = "<!-- notes -->"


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


def timed(f, repeat: int = 3) -> list[float]:
    """Wall times of ``repeat`` calls of ``f``."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return times


def best_of(f, repeat: int = 3) -> float:
    return min(timed(f, repeat))


READS = ("snapshot", "1 contact", "100 scattered", "100 consecutive")


def measure(ds: xr.Dataset, path: Path, write, label: str, idx: dict, repeat: int) -> dict:
    t_write = best_of(lambda: write(ds, path), repeat=1)
    size = path.stat().st_size
    mid = ds.sizes["time"] // 2

    def read(select):
        with xr.open_dataset(path, engine="netcdf4", chunks=None, decode_timedelta=False) as f:
            select(f).load()

    with xr.open_dataset(path, engine="netcdf4", chunks=None) as f:
        chunks = f["normal"].encoding.get("chunksizes")
    selects = {
        "snapshot": lambda f: f.isel(time=mid),
        "1 contact": lambda f: f.isel(contact=idx["one"]),
        "100 scattered": lambda f: f.isel(contact=idx["scattered"]),
        "100 consecutive": lambda f: f.isel(contact=idx["block"]),
    }
    row = {"layout": label, "chunks": chunks, "write MB/s": ds.nbytes / 1e6 / t_write,
           "ratio": ds.nbytes / size, "file MB": size / 1e6}
    for name, select in selects.items():
        row[name] = [1e3 * t for t in timed(lambda s=select: read(s), repeat)]
    return row


def fixture_ratio(tmp: Path) -> dict | None:
    """Compression of real DEM output: the LAMMPS fixture series with the defaults."""
    if not FIXTURE.is_dir():
        return None
    from fabric.io import read_lammps

    ds = read_lammps(str(FIXTURE / "atoms_*.dump.gz"), str(FIXTURE / "pairs_*.dump.gz"), dt=2e-6)
    path = to_archive(ds, tmp / "fixture.nc")
    with xr.open_dataset(path, engine="netcdf4") as f:
        chunks = f["normal"].encoding.get("chunksizes")
    return {"sizes": dict(ds.sizes), "nbytes": ds.nbytes, "file": path.stat().st_size, "chunks": chunks}


def _ms(values) -> str:
    """Best (range) of repeated timings in ms."""
    lo, hi = min(values), max(values)
    f = (lambda x: f"{x:.0f}") if lo >= 10 else (lambda x: f"{x:.1f}")
    return f"{f(lo)}" if f(lo) == f(hi) else f"{f(lo)} ({f(lo)}-{f(hi)})"


def _machine() -> str:
    import netCDF4

    cpu = "unknown CPU"
    try:
        cpu = next(ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                   if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (f"{os.cpu_count()} cores ({cpu}), shared with other workers running tests (load average at start "
            f"{os.getloadavg()[0]:.1f}); Python {platform.python_version()}, xarray {xr.__version__}, netCDF4 "
            f"{netCDF4.__version__} (netCDF-C {netCDF4.__netcdf4libversion__}, HDF5 {netCDF4.__hdf5libversion__})")


def report(args, argv, ds, rows, lazy, t_append, fixture, started, machine) -> str:
    n_t, n_c = ds.sizes["time"], ds.sizes["contact"]
    c_t, c_c = DEFAULT_CHUNKS["time"], DEFAULT_CHUNKS["contact"]
    cmd = "python benchmarks/archive.py " + " ".join(shlex.quote(a) for a in argv)
    default = rows[0]
    out = [
        "# Archive layout: compression and the two read patterns",
        "",
        "Made by `benchmarks/archive.py` (its docstring says how the history is built and read).",
        "",
        f"`{cmd}` ({started}). Machine: {machine}.",
        "",
        ("**The chosen layout** (`fabric/io/archive.py`, `DEFAULT_CHUNKS`): every numeric variable is "
        f"zlib (level 4) + shuffle, chunked `(time {c_t}, contact {c_c}, whole trailing dims)`; along "
        f"`contact` the chunk is `min({c_c}, max(16, next power of two >= the contacts of the first "
        f"snapshot))`, `particle` variables `(time {c_t}, min({DEFAULT_CHUNKS['particle']}, particles), ...)`, "
        f"other dims whole. A 3-vector float64 chunk is {c_t} x {c_c} x 3 x 8 B = "
        f"{c_t * c_c * 3 * 8 // 1024} KiB uncompressed. `time` and `contact` are unlimited (append, new "
        "contacts get new columns)."),
        "",
        (f"**History**: {n_t} snapshots x {n_c} contacts, {ds.nbytes / 1e6:.0f} MB uncompressed (synthetic, "
        "contacts live for a random span, NaN outside it). Reads: `xarray.open_dataset(engine='netcdf4', "
        f"chunks=None)` then `.load()`; best (min-max) of {args.repeat} reads in ms, warm page cache. "
        "\"snapshot\": all variables at one time, all contacts; \"1 contact\": all variables, all times, one "
        "contact; \"100 scattered\" / \"100 consecutive\": the same for 100 contacts (a random sample / a "
        "run of neighbouring columns)."),
        "",
        ("| layout | chunk (time, contact, i) | file MB | ratio | write MB/s | snapshot ms | 1 contact ms | "
        "100 scattered ms | 100 consecutive ms |"),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        chunk = "contiguous" if not r["chunks"] else "(" + ", ".join(str(c) for c in r["chunks"]) + ")"
        out.append(f"| {r['layout']} | {chunk} | {r['file MB']:.0f} | {r['ratio']:.2f} | {r['write MB/s']:.0f} | "
                   + " | ".join(_ms(r[k]) for k in READS) + " |")
    out += ["", "Relative to the default (best times; > 1: the default is faster):", "",
            "| layout | snapshot | 1 contact | 100 scattered | 100 consecutive |", "|---|---|---|---|---|"]
    for r in rows[1:]:
        out.append(f"| {r['layout']} | " + " | ".join(f"{min(r[k]) / min(default[k]):.2f}" for k in READS) + " |")
    out += ["", ("`open_archive` (dask) on the default layout, by dask chunking (`open_archive(path, chunks=...)`; "
            "the default is the file's own chunks), the same reads, best (min-max) in ms:"), "",
            "| dask chunks | open | snapshot | 1 contact | 100 scattered |", "|---|---|---|---|---|"]
    for label, m in lazy.items():
        out.append(f"| {label} | {_ms(m['open'])} | {_ms(m['snapshot'])} | {_ms(m['one'])} | {_ms(m['scattered'])} |")
    out += ["",
            (f"Append 8 snapshots to the uncompressed {rows[2]['file MB']:.0f} MB archive (copy-on-write): "
            f"{1e3 * t_append:.0f} ms.")]
    if fixture:
        s = fixture["sizes"]
        chunk = "(" + ", ".join(str(c) for c in fixture["chunks"]) + ")"
        out += ["", (f"Real DEM output: the LAMMPS fixture (`tests/data/lammps/series`: {s['time']} snapshots, "
                f"{s.get('particle', 0)} particles, {s.get('contact', 0)} contacts) converted with the defaults "
                f"(contact chunk {chunk}): {fixture['nbytes'] / 1e6:.2f} MB in memory, "
                f"{fixture['file'] / 1e6:.2f} MB on disk, ratio {fixture['nbytes'] / fixture['file']:.2f}.")]
    return "\n".join(out) + "\n"


def write_md(path: Path, text: str) -> None:
    old = path.read_text() if path.exists() else ""
    if NOTES in old:
        text = text.rstrip("\n") + "\n\n" + old[old.index(NOTES):].rstrip("\n") + "\n"
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--contacts", type=int, default=5000)
    parser.add_argument("--snapshots", type=int, default=400)
    parser.add_argument("--repeat", type=int, default=5, help="reads per pattern and layout")
    parser.add_argument("--dir", default=None, help="scratch directory (default: a temporary one)")
    parser.add_argument("--md", default=str(RESULTS), help="markdown output ('' for none)")
    args = parser.parse_args(argv)
    started = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    machine = _machine()

    ds = history(args.snapshots, args.contacts)
    rng = np.random.default_rng(0)
    idx = {
        "scattered": np.sort(rng.choice(args.contacts, 100, replace=False)),
        "block": np.arange(args.contacts // 2, args.contacts // 2 + 100),
        "one": [int(rng.integers(args.contacts))],
    }
    n_t, n_c = ds.sizes["time"], ds.sizes["contact"]
    print(f"history: {n_t} snapshots x {n_c} contacts, {ds.nbytes / 1e6:.0f} MB uncompressed", flush=True)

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
        ("fabric (8, 1024) zlib4", fabric({"time": 8, "contact": 1024})),
        (f"snapshot-shaped (1, {n_c}) zlib4", fabric({"time": 1, "contact": n_c})),
        (f"series-shaped ({n_t}, 32) zlib4", fabric({"time": n_t, "contact": 32})),
        ("contiguous, uncompressed (xarray)", contiguous),
    ]
    rows = []
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        for k, (label, write) in enumerate(layouts):
            rows.append(measure(ds, Path(tmp) / f"layout{k}.nc", write, label, idx, args.repeat))
            print(f"  measured {label}", flush=True)
        default = Path(tmp) / "layout0.nc"
        mid = n_t // 2
        lazy = {}
        for label, dask_chunks in ((f"file chunks ({c_t}, {c_c}) (default)", None),
                                   (f"({4 * c_t}, {4 * c_c})", {"time": 4 * c_t, "contact": 4 * c_c}),
                                   (f"whole ({n_t}, {n_c})", {"time": n_t, "contact": n_c})):
            def lazy_read(select, chunks=dask_chunks):
                with open_archive(default, chunks=chunks) as f:
                    select(f).compute()

            m = {"open": timed(lambda chunks=dask_chunks: open_archive(default, chunks=chunks).close(), args.repeat)}
            m["snapshot"] = timed(lambda r=lazy_read: r(lambda f: f.isel(time=mid)), args.repeat)
            m["one"] = timed(lambda r=lazy_read: r(lambda f: f.isel(contact=idx["one"])), args.repeat)
            m["scattered"] = timed(lambda r=lazy_read: r(lambda f: f.isel(contact=idx["scattered"])), args.repeat)
            lazy[label] = {k: [1e3 * t for t in v] for k, v in m.items()}
            print(f"  measured open_archive, dask chunks {label}", flush=True)
        extra = ds.isel(time=slice(n_t - 8, None)).assign_coords(time=ds.time[-8:] + ds.time[-1] + 1)
        t_append = best_of(lambda: to_archive(extra, Path(tmp) / "layout2.nc", mode="a"), repeat=1)
        fixture = fixture_ratio(Path(tmp))

    text = report(args, argv, ds, rows, lazy, t_append, fixture, started, machine)
    print()
    print(text)
    if args.md:
        write_md(Path(args.md), text)
        print(f"wrote {args.md}")


if __name__ == "__main__":
    main()
