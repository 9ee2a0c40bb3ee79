"""Coarse-grained fields over an archive against the archive's raw read rate, side by side.

Run: ``python benchmarks/fields.py [--snapshots 256] [--contacts 16384] [--repeats 2]``.

An archive (kept in ``--dir``, default ``/tmp/fabric-bench-fields``) of random contacts in a
shearing periodic cell (``contact_point``, ``normal``, ``sliding``, ``active``, ``cell``,
``origin``, ``periodic``; ``fabric.io.to_archive``'s default codec). Then, in this one
process and interleaved (best of ``--repeats`` rounds after a warm-up; the page cache is
warm, so the cost is decompression and compute):

* **read**: ``contact_point``, ``normal``, ``sliding``, ``active`` read into memory with
  ``netCDF4`` (one thread), in the dask chunks the fields use: the archive's own, and those
  ``fabric.pipeline.choose_chunks`` picks for the default memory budget (as ``summarize``);
* **profile**: a 1D profile along y (64 voxels, Lucy, w = 2 voxels) of three fields in one
  pass (``fabric.analyses.fields.coarse_grain`` of 1, ``(normal, normal)`` and ``Magnitude(sliding)``: the contact
  number density, the local fabric, the mean |sliding|) over ``fabric.open_archive``,
  ``.compute()``, dask threads; its peak resident memory beside the archive's size;
* **64^3**: a 3D grid of 64^3 voxels (number density, Lucy, w = 1 voxel) over the first
  ``--grid-snapshots`` snapshots; its CPU time per contact-snapshot.

* **profile (REV)**, with ``--baseline REV`` (e.g. ``main``): the same profile with
  ``fabric/analyses/fields.py`` and ``coarse_graining.py`` as they are at git revision REV,
  interleaved with the others (old against new in one run; results compared bit for bit).

The read is the fair bound: it reads exactly the per-contact variables the profile reads
(``contact_point`` for the positions, ``normal``, ``sliding``, ``active``); the profile also
reads ``cell``, ``origin`` and ``periodic`` (12 numbers per snapshot). Ratio = read time /
profile time (the issue asks >= 0.5). Writes ``benchmarks/results/fields.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import dask
import numpy as np
import xarray as xr

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _timing import raw_read  # noqa: E402

NAMES = ["contact_point", "normal", "sliding", "active"]


def blocks(n_t: int, n_c: int, block: int = 16, seed: int = 0):
    """Snapshots of random contacts in a periodic cell sheared in x by y over time."""
    from fabric.schema import VARIABLES

    rng = np.random.default_rng(seed)
    length = 0.01
    p = np.arange(n_c)
    for t0 in range(0, n_t, block):
        k = np.arange(t0, min(t0 + block, n_t))
        nt = len(k)
        gamma = 1e-3 * k
        cell = np.broadcast_to(np.eye(3) * length, (nt, 3, 3)).copy()
        cell[:, 0, 1] = gamma * length
        s = rng.uniform(size=(nt, n_c, 3))
        n = rng.normal(size=(nt, n_c, 3))
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        active = rng.uniform(size=(nt, n_c)) < 0.9
        nan = np.where(active[..., None], 1.0, np.nan)
        ds = xr.Dataset(
            {
                "contact_point": (("time", "contact", "i"), np.einsum("tij,tcj->tci", cell, s) * nan,
                                  {"units": "m", "long_name": "position of the contact point"}),
                "normal": (("time", "contact", "i"), n * nan, VARIABLES["normal"].attrs()),
                "sliding": (("time", "contact", "i"), 1e-3 * rng.normal(size=(nt, n_c, 3)) * nan,
                            VARIABLES["sliding"].attrs()),
                "active": (("time", "contact"), active),
                "cell": (("time", "i", "j"), cell, {"units": "m"}),
                "origin": (("time", "i"), np.zeros((nt, 3)), {"units": "m"}),
                "periodic": (("i",), np.ones(3, bool)),
            },
            coords={"time": ("time", 1e-3 * k, {"units": "s"}), "step": ("time", 100 * k),
                    "i": ["x", "y", "z"], "j": ["x", "y", "z"], "p": ("contact", p), "q": ("contact", p + n_c)},
        )
        yield ds


def vm_hwm() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return 0


def reset_hwm() -> None:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def baseline_fields(rev: str, folder: Path):
    """``fabric.analyses.fields`` as at git revision ``rev`` (its ``coarse_graining`` too), a
    module of its own beside the current one (files in ``folder``: numba caches by file)."""
    import importlib.util
    import subprocess

    root = HERE.parent
    mods = {}
    for name in ("coarse_graining", "fields"):
        src = subprocess.run(["git", "-C", str(root), "show", f"{rev}:fabric/analyses/{name}.py"], check=True,
                             capture_output=True, text=True).stdout
        src = src.replace("from . import coarse_graining as cg", "from . import _baseline_coarse_graining as cg")
        file = folder / f"_baseline_{name}.py"
        if not file.exists() or file.read_text() != src:
            file.write_text(src)
        full = f"fabric.analyses._baseline_{name}"
        spec = importlib.util.spec_from_file_location(full, file)
        mods[name] = importlib.util.module_from_spec(spec)
        sys.modules[full] = mods[name]
        spec.loader.exec_module(mods[name])
    return mods["fields"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--snapshots", type=int, default=256)
    ap.add_argument("--contacts", type=int, default=16384)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--grid-snapshots", type=int, default=4)
    ap.add_argument("--dir", default="/tmp/fabric-bench-fields")
    ap.add_argument("--baseline", default=None, help="a git revision: also time the profile as it is there")
    args = ap.parse_args()
    import fabric
    from fabric.analyses import fields
    from fabric.io import to_archive
    from reduce import fresh

    folder = Path(args.dir)
    folder.mkdir(parents=True, exist_ok=True)
    n_t, n_c = args.snapshots, args.contacts
    path = folder / f"fields_{n_t}x{n_c}.nc"
    if not path.exists():
        to_archive(blocks(n_t, n_c), path)
    load0 = os.getloadavg()
    probe = fabric.open_archive(path)
    chunks = {"time": probe.chunks["time"][0], "contact": probe.chunks["contact"][0]}
    probe.close()
    del probe

    from fabric import pipeline

    big = pipeline.choose_chunks(path, pipeline.DEFAULT_BUDGET, variables=NAMES)

    def profile(chunks=chunks, fields=fields):
        ds = fabric.open_archive(path, chunks=chunks)
        q = {"count": None, "nn": ("normal", "normal"), "sliding": fields.Magnitude("sliding")}
        dens = fields.coarse_grain(ds, q, along="y", bins=64, kernel="lucy", width=2 * 0.01 / 64)
        with dask.config.set(scheduler="threads"):
            out = dens.compute()
        ds.close()
        return out

    def grid64():
        ds = fabric.open_archive(path, chunks=chunks).isel(time=slice(0, args.grid_snapshots))
        dens = fields.number_density(ds, along=("x", "y", "z"), bins=64, kernel="lucy", width=0.01 / 64)
        with dask.config.set(scheduler="threads"):
            out = dens.compute()
        ds.close()
        return out

    cases = {"read": lambda: raw_read(path, NAMES, chunks), "profile": profile,
             "read, budget chunks": lambda: raw_read(path, NAMES, big), "profile, budget chunks": lambda: profile(big)}
    identical = ""
    if args.baseline:
        old = baseline_fields(args.baseline, folder)
        cases[f"profile ({args.baseline})"] = lambda: profile(fields=old)
        a, b = profile(), profile(fields=old)
        same = all(np.array_equal(a[k].values, b[k].values, equal_nan=True) for k in a)
        identical = (f" The profile of {args.baseline} timed beside it (its fields.py and coarse_graining.py, "
                     f"the rest of this tree): results {'bit-identical' if same else 'DIFFERENT'}; at "
                     "**{best_placeholder} x** (wall; CPU {cpu_placeholder} x) in the archive's chunks.")
    best = {k: np.inf for k in cases}
    cpu = {k: np.inf for k in cases}
    for f in cases.values():  # warm-up
        fresh()
        f()
    rss = {}
    for _ in range(args.repeats):
        for name, f in cases.items():
            fresh()
            reset_hwm()
            base = vm_hwm()
            t0, c0 = time.perf_counter(), time.process_time()
            f()
            best[name] = min(best[name], time.perf_counter() - t0)
            cpu[name] = min(cpu[name], time.process_time() - c0)
            if name in ("profile", "profile, budget chunks"):
                rss[name] = max(rss.get(name, 0), vm_hwm() - base)
    if args.baseline:
        key = f"profile ({args.baseline})"
        identical = identical.replace("{best_placeholder}", f"{best['read'] / best[key]:.2f}").replace(
            "{cpu_placeholder}", f"{cpu['read'] / cpu[key]:.2f}")
    fresh()
    t0, c0 = time.perf_counter(), time.process_time()
    grid = grid64()
    g_wall, g_cpu = time.perf_counter() - t0, time.process_time() - c0
    n_grid = float(fabric.open_archive(path)["active"].isel(time=slice(0, args.grid_snapshots)).sum())
    load1 = os.getloadavg()
    total = n_t * n_c
    size = path.stat().st_size
    lines = [
        "# Coarse-grained fields against the archive's read rate",
        "",
        f"`python benchmarks/fields.py --snapshots {n_t} --contacts {n_c} --repeats {args.repeats} "
        f"--grid-snapshots {args.grid_snapshots}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}); "
        f"{platform.node()}, {os.cpu_count()} cores, Python {platform.python_version()}, dask threads. "
        f"Shared machine: load average {load0[0]:.1f} before, {load1[0]:.1f} after.",
        "",
        f"Archive: {total:.3g} contact-snapshots ({n_t} x {n_c}), {size / 1e6:.0f} MB on disk, "
        f"dask chunks {chunks}.",
        "",
        "| case | wall s | CPU s | contact-snapshots / s (wall) |",
        "|---|---|---|---|",
    ]
    for name in cases:
        lines.append(f"| {name} | {best[name]:.2f} | {cpu[name]:.2f} | {total / best[name]:.3g} |")
    lines += [
        "",
        f"Profile (three fields, one pass) at **{best['read'] / best['profile']:.2f} x** the read rate "
        f"(wall; CPU {cpu['read'] / cpu['profile']:.2f} x) in the archive's chunks; in the chunks "
        f"`pipeline.choose_chunks` picks for the default memory budget ({big}) at "
        f"**{best['read, budget chunks'] / best['profile, budget chunks']:.2f} x** (CPU "
        f"{cpu['read, budget chunks'] / cpu['profile, budget chunks']:.2f} x). Peak resident memory above the "
        f"process's before each: {rss['profile'] / 1e6:.0f} MB and {rss['profile, budget chunks'] / 1e6:.0f} MB "
        f"(set by the chunks), against {size / 1e6:.0f} MB of archive ({total * 10 * 8 / 1e6:.0f} MB decompressed)."
        + identical,
        "",
        f"64^3 grid (number density, Lucy, w = one voxel: at most 3^3 voxels per contact) over {args.grid_snapshots} "
        f"snapshots ({n_grid:.3g} active contacts): {g_wall:.2f} s wall, {g_cpu:.2f} s CPU, "
        f"{g_cpu / max(n_grid, 1) * 1e6:.2f} us CPU per contact-snapshot; the grid "
        f"{grid.nbytes / 1e6:.0f} MB.",
    ]
    text = "\n".join(lines) + "\n"
    (HERE / "results" / "fields.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
