"""Benchmark of ``fabric convert``: peak memory against series size, and throughput.

Run: ``python benchmarks/convert.py [--sizes 0.25 0.5 1] [--block 64] [--dir DIR]``.

A LAMMPS dump series of the largest size (GB of plain dump text) is made from the
fixture ``tests/data/lammps/series`` (30 snapshots, 150 spheres, ~410 contacts): the
snapshots are played forward and backward (0..29, 28..1, 0..29, ...: the box stays
continuous), stepped by 160, and every replica's particles are translated by a small
random vector (|d| < 0.1 um, 1e-4 of a radius). A rigid translation keeps every contact
and its branch vector, so the pair dump bodies are reused as they are. Files are plain
text (``atoms_<step>.dump``, ``pairs_<step>.dump``), one snapshot each, as ``dump ...
*.dump`` writes them. Smaller sizes are directories of symlinks to the first files.

Each conversion runs in its own process (``fabric.io.convert.convert``); its peak
resident memory is that process's ``resource.getrusage(RUSAGE_SELF).ru_maxrss``. The
baseline is the same process converting 2 snapshots (imports, numba's compiled
parser, xarray). The one-shot path (``read_lammps`` then ``to_archive``) is measured at
the smallest size for contrast. Throughput is MB of dump text per second of wall time.
Everything is written under a temporary directory (``--dir``), removed at the end.
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FIXTURE = Path(__file__).resolve().parent.parent / "tests" / "data" / "lammps" / "series"
DT = 2e-6

_CHILD = r"""
import json, resource, sys, time
from fabric.io.convert import convert
from fabric.io import read_lammps, to_archive
how, atoms, contacts, out, block = sys.argv[1:6]
t = time.perf_counter()
if how == "stream":
    convert("lammps", atoms, contacts, out, dt={dt}, block=int(block), progress=False)
else:
    to_archive(read_lammps(atoms, contacts, dt={dt}), out)
seconds = time.perf_counter() - t
print(json.dumps({{"seconds": seconds, "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
""".format(dt=DT)  # noqa: UP032 - a script template with braces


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


def measure(how: str, directory: Path, out: Path, block: int) -> dict:
    run = subprocess.run(
        [sys.executable, "-c", _CHILD, how, str(directory / "atoms_*.dump"), str(directory / "pairs_*.dump"),
         str(out), str(block)], capture_output=True, text=True, check=False)
    if run.returncode:
        raise RuntimeError(run.stderr)
    return json.loads(run.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[0.25, 0.5, 1.0], help="series sizes [GB]")
    parser.add_argument("--block", type=int, default=64, help="snapshots per block")
    parser.add_argument("--dir", default=None, help="where to write the series (default: a temporary dir)")
    parser.add_argument("--no-one-shot", action="store_true", help="skip the one-shot comparison")
    args = parser.parse_args(argv)
    root = Path(tempfile.mkdtemp(prefix="fabric-convert-bench-", dir=args.dir))
    need = 2.2 * max(args.sizes) * 1e9  # the series plus archives
    free = shutil.disk_usage(root).free
    if free < need:
        raise SystemExit(f"need {need / 1e9:.1f} GB free in {root.parent}, have {free / 1e9:.1f} GB")
    try:
        t = time.perf_counter()
        (root / "series").mkdir()
        files = make_series(root / "series", max(args.sizes))
        print(f"series: {len(files)} snapshots, {max(args.sizes):g} GB of plain dump text in {root} "
              f"(made in {time.perf_counter() - t:.0f} s)")
        tiny, _ = subset(files[:2], 1.0, root / "tiny")
        base = measure("stream", tiny, root / "tiny.nc", args.block)
        print(f"baseline (2 snapshots): peak RSS {base['maxrss_mb']:.0f} MB")
        print(f"{'path':>8} {'size MB':>8} {'snapshots':>9} {'peak RSS MB':>11} {'above base':>10} "
              f"{'seconds':>8} {'MB/s':>6} {'archive MB':>10}")
        rows = []
        for size in sorted(args.sizes):
            d, mb = subset(files, size, root / f"s{size:g}")
            n = len(list(d.glob("atoms_*.dump")))
            runs = ["stream"] + ([] if args.no_one_shot or size != min(args.sizes) else ["one-shot"])
            for how in runs:
                out = root / f"{how}-{size:g}.nc"
                r = measure(how, d, out, args.block)
                row = {"path": how, "size_mb": mb, "snapshots": n, **r, "archive_mb": out.stat().st_size / 1e6}
                rows.append(row)
                print(f"{how:>8} {mb:8.0f} {n:9d} {r['maxrss_mb']:11.0f} {r['maxrss_mb'] - base['maxrss_mb']:10.0f} "
                      f"{r['seconds']:8.1f} {mb / r['seconds']:6.1f} {row['archive_mb']:10.0f}")
                out.unlink()
        print(json.dumps({"block": args.block, "baseline_mb": base["maxrss_mb"], "rows": rows}))
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
