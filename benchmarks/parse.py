"""Parsing throughput of ``fabric.io.dump.read_dump`` against ``pandas.read_csv`` (C engine).

Run:  python benchmarks/parse.py [--mb 200] [--repeat 5]   (writes benchmarks/results/parse.md)

Builds, in a temporary directory, large dumps by replicating the committed fixture
snapshots (tests/data/lammps/series/atoms_*.dump.gz, pairs_*.dump.gz):

* ``atoms.dump``: many ``dump custom`` snapshots in one file (real headers);
* ``pairs.dump``: many ``dump local`` snapshots in one file;
* ``one.dump``: a single huge snapshot (atoms rows repeated under one header);
* ``atoms.dump.gz``: the first, gzip-compressed (pandas reads the bodies, gzipped too);
* ``files``: one snapshot per file, the usual ``dump ... atoms_*.dump`` output, a quarter
  of the size (pandas: one ``read_csv(skiprows=9)`` per file, then ``concat``), plain and
  gzipped (``atoms_*.dump.gz``, as LIGGGHTS users often write them).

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
import importlib.util
import os
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fabric.io.dump import read_dump  # noqa: E402
from _timing import interleaved_best  # noqa: E402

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


def build_files(directory: Path, megabytes: float) -> list[Path]:
    """One snapshot per file (``dump ... atoms_*.dump``, the usual LAMMPS output): the
    fixture's 30 snapshots renumbered until ``megabytes`` of text."""
    directory.mkdir()
    snaps, out, size, step = _snapshots("atoms"), [], 0, 0
    while size < megabytes * 1e6:
        for text in snaps:
            path = directory / f"atoms_{step}.dump"
            path.write_text(_renumber(text, step))
            out.append(path)
            size += len(text)
            step += 160
    return out


def _pandas_files(files):
    return pd.concat([pd.read_csv(f, sep=" ", header=None, skiprows=9, engine="c") for f in files],
                     ignore_index=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=200.0, help="size of each dump [MB]")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "parse.md")
    args = ap.parse_args(argv)
    n = os.cpu_count() or 1
    lines = [f"pandas {pd.__version__}; fabric: numba kernel (fallback {'pyarrow.csv' if importlib.util.find_spec('pyarrow') else 'pandas'})",
             f"pandas: 1 thread; fabric: 1 thread and {n} threads (os.cpu_count()); best of {args.repeat} "
             "rounds, the three taking turns in each round", "",
             f"| file | MB | fabric 1t MB/s | fabric {n}t MB/s | pandas MB/s | ratio 1t | ratio {n}t |",
             "|---|---|---|---|---|---|---|"]
    print("\n".join(lines))
    with tempfile.TemporaryDirectory() as tmp:
        files = build(Path(tmp), args.mb)
        cases = {}
        for name, (path, body) in files.items():
            mb = path.stat().st_size / 1e6
            if body is None:
                theirs = (lambda path=path: pd.read_csv(path, sep=" ", header=None, skiprows=9, engine="c"))
            else:  # the bodies alone, from a file of their own: pandas cannot split snapshots itself
                theirs = (lambda body=body: pd.read_csv(body, sep=" ", header=None, engine="c"))
            cases[name] = (mb, lambda t=None, path=path: read_dump(path, threads=t), theirs)
        gz = Path(tmp) / "atoms.dump.gz"  # the same text, gzip level 6 (both decompress it)
        gzb = Path(tmp) / "atoms.body.gz"
        for src, dst in ((files["atoms"][0], gz), (files["atoms"][1], gzb)):
            with open(src, "rb") as f, gzip.open(dst, "wb", compresslevel=6) as g:
                g.write(f.read())
        cases["atoms.gz"] = (files["atoms"][0].stat().st_size / 1e6, lambda t=None: read_dump(gz, threads=t),
                             lambda: pd.read_csv(gzb, sep=" ", header=None, engine="c"))
        many = build_files(Path(tmp) / "files", args.mb / 4)
        mb = sum(f.stat().st_size for f in many) / 1e6
        cases[f"{len(many)} files"] = (mb, lambda t=None: read_dump(many, threads=t), lambda: _pandas_files(many))
        zipped = []
        for f in many:
            zipped.append(f.with_suffix(".dump.gz"))
            with gzip.open(zipped[-1], "wb", compresslevel=6) as g:
                g.write(f.read_bytes())
        cases[f"{len(many)} files.gz"] = (mb, lambda t=None: read_dump(zipped, threads=t),
                                          lambda: _pandas_files(zipped))
        for name, (mb, ours, theirs) in cases.items():
            ours(1)  # compile / warm the page cache
            best = interleaved_best({"1t": lambda: ours(1), "nt": lambda: ours(n), "pandas": theirs}, args.repeat,
                                   warm_up=False)
            row = (f"| {name} | {mb:.0f} | {mb / best['1t']:.0f} | {mb / best['nt']:.0f} | {mb / best['pandas']:.0f} "
                   f"| {best['pandas'] / best['1t']:.2f} | {best['pandas'] / best['nt']:.2f} |")
            print(row)
            lines.append(row)
    command = "python benchmarks/parse.py " + " ".join(argv if argv is not None else sys.argv[1:])
    args.out.write_text("# Parsing throughput: fabric.io.dump.read_dump against pandas.read_csv\n\n"
                        f"`{command.strip()}`, {time.strftime('%Y-%m-%d')}, {n} cores (shared machine).\n\n"
                        + __doc__.split("\n\n", 1)[1] + "\n" + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
