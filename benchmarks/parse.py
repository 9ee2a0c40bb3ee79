"""Parsing throughput of ``fabric.io.dump.read_dump`` against ``pandas.read_csv`` (C engine).

Run:  python benchmarks/parse.py [--mb 200] [--repeat 3]

Builds, in a temporary directory, large dumps by replicating the committed fixture
snapshots (tests/data/lammps/series/atoms_*.dump.gz, pairs_*.dump.gz):

* ``atoms.dump``: many ``dump custom`` snapshots in one file (real headers);
* ``pairs.dump``: many ``dump local`` snapshots in one file;
* ``one.dump``: a single huge snapshot (atoms rows repeated under one header).

and times, in the same run, our parser (headers, boxes and all columns) against
``pandas.read_csv(engine="c")`` on the same bytes: for the single snapshot the whole
file with ``skiprows=9``; for the many-snapshot files pandas is given a file of the
bodies alone (headers stripped beforehand, not timed), so pandas does strictly less work. MB/s are
of the file size on disk (uncompressed text). pandas.read_csv runs in one thread;
fabric is timed both in one thread (``threads=1``) and with ``os.cpu_count()``
threads (its numba kernel releases the GIL), and both ratios are printed.
"""

from __future__ import annotations

import argparse
import gzip
import os
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fabric.io.dump import _pacsv, read_dump  # noqa: E402

SERIES = ROOT / "tests" / "data" / "lammps" / "series"


def _snapshots(kind: str) -> list[str]:
    files = sorted(SERIES.glob(f"{kind}_*.dump.gz"), key=lambda p: int(p.name.split("_")[1].split(".")[0]))
    return [gzip.open(f, "rt").read() for f in files]


def _renumber(text: str, step: int) -> str:
    head, rest = text.split("\n", 2)[0], text.split("\n", 2)[2]
    return f"{head}\n{step}\n{rest}"


def build(directory: Path, megabytes: float) -> dict[str, tuple[Path, Path | None]]:
    """Write the three benchmark dumps and, for pandas, their header-free bodies."""
    out = {}
    for kind in ("atoms", "pairs"):
        snaps = _snapshots(kind)
        path, body = directory / f"{kind}.dump", directory / f"{kind}.body"
        size, step = 0, 0
        with open(path, "w") as f, open(body, "w") as g:
            while size < megabytes * 1e6:
                for text in snaps:
                    text = _renumber(text, step)
                    f.write(text)
                    g.write(text.split("\n", 9)[9])
                    size += len(text)
                    step += 160
        out[kind] = (path, body)
    rows = _snapshots("atoms")[0].split("\n", 9)
    header, body = "\n".join(rows[:9]), rows[9]
    copies = int(megabytes * 1e6 / len(body)) + 1
    count = body.count("\n") * copies
    header = header.replace("\n150\n", f"\n{count}\n")
    path = directory / "one.dump"
    with open(path, "w") as f:
        f.write(header + "\n")
        for _ in range(copies):
            f.write(body)
    out["one"] = (path, None)
    return out


def _best(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=200.0, help="size of each dump [MB]")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"pandas {pd.__version__}; fabric: numba kernel (fallback {'pyarrow.csv' if _pacsv else 'pandas'})")
    with tempfile.TemporaryDirectory() as tmp:
        files = build(Path(tmp), args.mb)
        n = os.cpu_count() or 1
        print(f"pandas: 1 thread; fabric: 1 thread and {n} threads (os.cpu_count())")
        print(f"{'file':<10}{'MB':>8}{'fabric 1t MB/s':>16}{f'fabric {n}t MB/s':>16}{'pandas MB/s':>14}"
              f"{'ratio 1t':>10}{f'ratio {n}t':>10}")
        for name, (path, body) in files.items():
            mb = path.stat().st_size / 1e6
            one = _best(lambda: read_dump(path, threads=1), args.repeat)
            ours = _best(lambda: read_dump(path, threads=n), args.repeat)
            if body is None:
                theirs = _best(lambda: pd.read_csv(path, sep=" ", header=None, skiprows=9, engine="c"), args.repeat)
            else:  # the bodies alone, from a file of their own: pandas cannot split snapshots itself
                theirs = _best(lambda: pd.read_csv(body, sep=" ", header=None, engine="c"), args.repeat)
            print(f"{name:<10}{mb:>8.0f}{mb / one:>16.0f}{mb / ours:>16.0f}{mb / theirs:>14.0f}"
                  f"{theirs / one:>10.2f}{theirs / ours:>10.2f}")


if __name__ == "__main__":
    main()
