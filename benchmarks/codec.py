"""Benchmark of the archive codec: ratio, write and read rates, and ``fabric convert`` /
``fabric decompose`` wall time, per codec, side by side in one run.

Run: ``python benchmarks/codec.py [--text-gb 0.3] [--table-gb 0.08] [--repeat 2] [--dir DIR]``.
Writes ``benchmarks/results/codec.md`` (``--append`` adds this run to it; a section from the
line ``<!-- notes -->`` on is kept).

Data (real engine output, not synthetic):

* **LAMMPS series**: the fixture ``tests/data/lammps/series`` (30 snapshots, 150 spheres,
  ~410 contacts) played forward and backward into a plain-text dump series by
  :func:`benchmarks.convert.make_series` (each replica's particles rigidly translated,
  printed ``%.9g``; the pair dump bodies, ``%.10g``, reused as they are), read with
  ``fabric.io.read_lammps`` (``--table-gb`` GB of text) into memory;
* **YADE sample**: the embedded sample (``fabric.data.load_sample()``: 20 snapshots, 426
  contacts, 150 particles), as it is;
* **motions**: ``fabric.decompose`` of each (all nine motions, float64), the motions alone.

Codec table: each dataset is written with ``to_archive(ds, path, compression=...)`` from
memory (numpy), then every variable is read back whole with netCDF4 (``var[:]``, the file in
the page cache: the read rate is decompression plus HDF5). Rates are MB (1e6 B) of raw
(uncompressed, in-memory) data per second; ratio is raw bytes over the file's size. Every
(dataset, codec) is measured ``--repeat`` times, rounds interleaved over the codecs, and the
YADE sample (3 MB) is written ``--small-repeat`` times a round; the table gives the best and
the range. Every round trip is checked bit for bit.

End to end: ``--text-gb`` GB of dump text from the same series, ``fabric convert lammps``
then ``fabric decompose`` (all motions, dask's threaded scheduler) on its archive, each a
fresh process through the command line as a user runs it, with the old default
(``--complevel 4``: zlib 4 + shuffle), zlib 4 without shuffle and the new default (zstd 1),
rounds interleaved. The recorded runs were pinned to one core (``taskset -c 1``, the machine
being shared).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from convert import DT, make_series, subset  # noqa: E402  (the series of benchmarks/convert.py)

RESULTS = HERE / "results" / "codec.md"
NOTES = "<!-- notes -->"

#: (label, to_archive keywords, command-line flags)
CODECS = [
    ("zlib 4 + shuffle (old default)", {"compression": "zlib", "level": 4, "shuffle": True}, ["--complevel", "4"]),
    ("zlib 4", {"compression": "zlib", "level": 4}, ["--compression", "zlib", "--level", "4"]),
    ("zlib 1", {"compression": "zlib", "level": 1}, ["--compression", "zlib", "--level", "1"]),
    ("**zstd 1 (default)**", {"compression": "zstd", "level": 1}, ["--compression", "zstd"]),
    ("zstd 3", {"compression": "zstd", "level": 3}, ["--compression", "zstd", "--level", "3"]),
    ("zstd 9", {"compression": "zstd", "level": 9}, ["--compression", "zstd", "--level", "9"]),
    ("none", {"compression": "none"}, ["--compression", "none"]),
]
END_TO_END = ("zlib 4 + shuffle (old default)", "zlib 4", "**zstd 1 (default)**")


def datasets(text_dir: Path) -> dict:
    import fabric
    import fabric.data
    from fabric.decompose import ALL_MOTIONS
    from fabric.io import read_lammps

    lammps = read_lammps(str(text_dir / "atoms_*.dump"), str(text_dir / "pairs_*.dump"), dt=DT)
    yade = fabric.data.load_sample()
    out = {}
    for name, ds in (("LAMMPS series", lammps), ("YADE sample", yade)):
        out[name] = ds
        dec = fabric.decompose(ds)
        motions = [m for m in ALL_MOTIONS if m in dec]
        out[f"{name}: motions"] = dec[motions].drop_vars([c for c in dec[motions].coords
                                                          if c not in ("time", "p", "q", "i")])
    return out


def raw_bytes(ds) -> int:
    return int(sum(v.nbytes for v in ds.variables.values()))


def write_read(ds, path: Path, kwargs: dict, times: int) -> tuple[float, float, int]:
    """Best write and read seconds over ``times`` round trips, and the file size."""
    import netCDF4

    from fabric.io import open_archive, to_archive

    best_w = best_r = np.inf
    for _ in range(times):
        t = time.perf_counter()
        to_archive(ds, path, **kwargs)
        best_w = min(best_w, time.perf_counter() - t)
        t = time.perf_counter()
        with netCDF4.Dataset(path) as nc:
            nc.set_auto_maskandscale(False)
            for v in nc.variables.values():
                v[:]
        best_r = min(best_r, time.perf_counter() - t)
    back = open_archive(path).load()
    for name, var in ds.variables.items():  # bit for bit
        a, b = np.asarray(var.values), np.asarray(back[name].values)
        assert a.dtype.kind in "UO" or a.tobytes() == b.astype(a.dtype).tobytes(), (name, kwargs)
    back.close()
    return best_w, best_r, path.stat().st_size


def codec_table(data: dict, work: Path, repeat: int, small_repeat: int) -> list[dict]:
    rows = {(d, c[0]): {"w": [], "r": [], "size": None} for d in data for c in CODECS}
    for _ in range(repeat):
        for dname, ds in data.items():
            times = small_repeat if raw_bytes(ds) < 20e6 else 1
            for label, kwargs, _ in CODECS:
                w, r, size = write_read(ds, work / "codec.nc", kwargs, times)
                row = rows[(dname, label)]
                row["w"].append(w)
                row["r"].append(r)
                row["size"] = size
    out = []
    for (dname, label), row in rows.items():
        raw = raw_bytes(data[dname])
        out.append({"data": dname, "codec": label, "raw_mb": raw / 1e6, "ratio": raw / row["size"],
                    "write": [raw / 1e6 / s for s in row["w"]], "read": [raw / 1e6 / s for s in row["r"]]})
    return out


def _fabric(*args: str) -> float:
    """Seconds of one ``fabric ...`` command in a fresh process."""
    t = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "fabric.cli", *args], capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - t
    if run.returncode:
        raise RuntimeError(f"fabric {shlex.join(args)} failed:\n{run.stderr}")
    return seconds


def end_to_end(text_dir: Path, text_mb: float, work: Path, repeat: int) -> list[dict]:
    import netCDF4

    rows = {label: {"convert": [], "decompose": []} for label in END_TO_END}
    flags = {label: f for label, _, f in CODECS}
    for _ in range(repeat):
        for label in END_TO_END:
            raw, motions = work / "raw.nc", work / "motions.nc"
            rows[label]["convert"].append(_fabric(
                "convert", "lammps", "--atoms", str(text_dir / "atoms_*.dump"), "--contacts",
                str(text_dir / "pairs_*.dump"), "--dt", str(DT), "-o", str(raw), "--no-progress", *flags[label]))
            rows[label]["decompose"].append(_fabric("decompose", str(raw), "-o", str(motions), "--no-progress",
                                                    *flags[label]))
            with netCDF4.Dataset(raw) as nc:
                rows[label]["snapshots"] = len(nc.dimensions["time"])
                rows[label]["contacts"] = len(nc.dimensions["contact"])
                rows[label]["filters"] = nc["normal"].filters()
            rows[label]["raw_mb"], rows[label]["motions_mb"] = raw.stat().st_size / 1e6, motions.stat().st_size / 1e6
            raw.unlink()
            motions.unlink()
    return [{"codec": label, "text_mb": text_mb, **row} for label, row in rows.items()]


def _span(values, fmt="{:.0f}") -> str:
    lo, hi = fmt.format(min(values)), fmt.format(max(values))
    return lo if lo == hi else f"{lo}-{hi}"


def report(table, e2e, args, started, load) -> str:
    import netCDF4

    lines = [f"### Run of {started:%Y-%m-%d %H:%M} UTC", "",
             f"`python benchmarks/codec.py {shlex.join(sys.argv[1:])}`", "",
             f"Machine: {os.cpu_count()} cores ({platform.processor() or platform.machine()}), shared with other "
             f"engineers running tests and engines (load average at start {load:.1f}); Python "
             f"{platform.python_version()}, netCDF4 {netCDF4.__version__} (netCDF-C {netCDF4.__netcdf4libversion__}, "
             f"HDF5 {netCDF4.__hdf5libversion__}).", "",
             "**Codecs** (`to_archive` from memory, then every variable read back whole with netCDF4; MB/s of raw "
             f"data, best of {args.repeat} rounds and the range; each round trip bit-identical):", "",
             "| data | raw MB | codec | ratio | write MB/s | read MB/s |", "|---|---|---|---|---|---|"]
    for r in table:
        lines.append(f"| {r['data']} | {r['raw_mb']:.1f} | {r['codec']} | {r['ratio']:.2f} | "
                     f"{max(r['write']):.0f} ({_span(r['write'])}) | {max(r['read']):.0f} ({_span(r['read'])}) |")
    if e2e:
        lines += ["", f"**End to end** on {e2e[0]['text_mb']:.0f} MB of dump text ({e2e[0]['snapshots']} snapshots, "
                  f"{e2e[0]['contacts']} contacts): `fabric convert lammps ... FLAGS` then `fabric decompose RAW -o "
                  f"MOTIONS FLAGS` (all motions), each a fresh process; seconds, min-max over {args.repeat} rounds:", "",
                  "| codec | flags | convert s | convert MB/s of text | archive MB | decompose s | motions MB | "
                  "convert + decompose s |", "|---|---|---|---|---|---|---|---|"]
        flags = {label: f for label, _, f in CODECS}
        for r in e2e:
            total = [a + b for a, b in zip(r["convert"], r["decompose"])]
            lines.append(f"| {r['codec']} | `{' '.join(flags[r['codec']])}` | {_span(r['convert'], '{:.1f}')} | "
                         f"{_span([r['text_mb'] / s for s in r['convert']], '{:.1f}')} | {r['raw_mb']:.0f} | "
                         f"{_span(r['decompose'], '{:.1f}')} | {r['motions_mb']:.0f} | {_span(total, '{:.1f}')} |")
        old = {r["codec"]: r for r in e2e}[END_TO_END[0]]
        lines += ["", "Ratios to the old default in the same run (best against best):", ""]

        def both(r):
            return min(a + b for a, b in zip(r["convert"], r["decompose"]))

        for r in e2e[1:]:
            lines.append(f"* {r['codec']}: convert {min(old['convert']) / min(r['convert']):.2f}x faster, "
                         f"decompose {min(old['decompose']) / min(r['decompose']):.2f}x, both "
                         f"{both(old) / both(r):.2f}x; archive {r['raw_mb'] / old['raw_mb']:.2f} and motions "
                         f"{r['motions_mb'] / old['motions_mb']:.2f} of the old size")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--text-gb", type=float, default=0.3, help="dump text for the end-to-end runs (0: skip them)")
    ap.add_argument("--table-gb", type=float, default=0.08, help="dump text read into memory for the codec table")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--small-repeat", type=int, default=5, help="round trips a round of the (3 MB) YADE sample")
    ap.add_argument("--dir", default=None, help="scratch directory (removed at the end)")
    ap.add_argument("--md", default=str(RESULTS))
    ap.add_argument("--append", action="store_true", help="add this run to the results instead of replacing them")
    args = ap.parse_args()
    started, load = datetime.datetime.now(datetime.UTC), os.getloadavg()[0]
    root = Path(tempfile.mkdtemp(prefix="fabric-codec-", dir=args.dir))
    try:
        series = root / "series"
        series.mkdir()
        files = make_series(series, max(args.text_gb, args.table_gb))
        table_dir, _ = subset(files, args.table_gb, root / "table")
        text_dir, text_mb = subset(files, args.text_gb, root / "text") if args.text_gb else (None, 0)
        data = datasets(table_dir)
        table = codec_table(data, root, args.repeat, args.small_repeat)
        e2e = end_to_end(text_dir, text_mb, root, args.repeat) if text_dir else []
    finally:
        shutil.rmtree(root, ignore_errors=True)
    text = report(table, e2e, args, started, load)
    print(text)
    md = Path(args.md)
    old = md.read_text() if md.exists() else ""
    notes = old[old.index(NOTES):] if NOTES in old else ""
    head = ("# Archive codec: ratio, write and read rates, `fabric convert` and `fabric decompose`\n\n"
            "Made by `benchmarks/codec.py` (its docstring says what is measured and how).\n\n")
    if args.append and old:
        head = (old[:old.index(NOTES)] if notes else old).rstrip("\n") + "\n\n"
    md.write_text(head + text + ("\n" + notes if notes else ""))


if __name__ == "__main__":
    main()
