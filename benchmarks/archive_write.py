"""The archive writer's cost per call, old tree against this one, side by side in one run.

Run: ``python benchmarks/archive_write.py --base OLD_TREE [--series DIR] [--range 1]
[--repeat 5] [--rounds 2] [--md]``, where ``OLD_TREE`` is a checkout of the code to compare
with (e.g. ``git archive main | tar -x -C /tmp/base``). Writes
``benchmarks/results/archive_write.md`` with ``--md`` (a section from the line
``<!-- notes -->`` on is kept when it is rewritten).

The input, prepared once in this process (with this tree's reader) and handed to both trees
as the same pickle: range ``--range`` of the LAMMPS benchmark series (``--series``, dt 2e-6,
blocks of 256 snapshots, as ``fabric convert ... --parts --summary --block 256`` plans it),
read by :func:`fabric.io.onepass.convert_range`: its block and its summary block
(:func:`fabric.io.onepass.summarise_block`).

Measured in a child process per tree (``PYTHONPATH`` = the tree), the trees taking turns
``--rounds`` times, each measure repeated ``--repeat`` times; CPU time of the process
(``time.process_time``: the fsyncs' waits are not in it), best over all:

* (a) ``to_archive(iter([block]), new_part)``: one 256-snapshot block into a new file, as a
  worker writes a part;
* (b) 30 successive ``to_archive(iter([summary_block]), path, mode="a")``: the parent's
  summary appends, one a range (the range's summary block shifted by a range's steps and
  times each time: the same values, 30 ranges' times);
* (c) ``fabric.io.onepass.part_range`` of the range: read, gather, summarise, write the part.

Bit-identity: each child keeps its last outputs of (a), (b) and (c); this script compares
the two trees' files variable by variable (dims, dtype, chunking, filters, attributes,
the raw bytes of the values) and global attributes except ``history``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pickle
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TREE = HERE.parent
RESULTS = HERE / "results" / "archive_write.md"
N_APPENDS = 30
NOTES = "<!-- notes -->"
MEASURES = {"a": "(a) one 256-snapshot block to a new part", "b": f"(b) {N_APPENDS} summary appends",
            "c": "(c) part_range of one range"}


def prepare(series: Path, index: int, out: Path) -> dict:
    """Range ``index`` of the series: the job, the range, its block(s) and summaries."""
    sys.path.insert(0, str(TREE))
    from fabric.io.onepass import Job, convert_range, listed, plan

    job = listed(Job("lammps", (f"{series}/atoms_*.dump", f"{series}/pairs_*.dump"), {"dt": 2e-6}, 256, {}))  # summary: the defaults
    ranges = plan(job)
    result = convert_range(job, ranges[index])
    data = {"job": job, "range": ranges[index], "blocks": result.blocks, "summaries": result.summaries,
            "width": ranges[index + 1].start - ranges[index].start}
    with open(out, "wb") as f:
        pickle.dump(data, f)
    return data


def child(data_path: Path, out: Path, repeat: int) -> dict:
    """Measure (a), (b), (c) with the fabric on ``PYTHONPATH``; outputs left in ``out``."""
    import fabric
    from fabric.io.archive import to_archive
    from fabric.io.onepass import part_range

    with open(data_path, "rb") as f:
        data = pickle.load(f)
    block, summary, width = data["blocks"][0], data["summaries"][0], data["width"]
    dt = 2e-6
    summaries = [summary.assign_coords(time=summary["time"] + k * width * dt, step=summary["step"] + k * width)
                 for k in range(N_APPENDS)]
    out.mkdir(parents=True, exist_ok=True)
    count = iter(range(1 << 30))

    def a():
        to_archive(iter([block]), out / f"part-{next(count)}.nc")

    def b():
        path = out / "summary.nc"
        path.unlink(missing_ok=True)
        for s in summaries:
            to_archive(iter([s]), path, mode="a")

    def c():
        staging = out / f"staging-{next(count)}"
        staging.mkdir()
        part_range(data["job"], data["range"], str(staging), {"chunks": None, "compression": None})

    best = {}
    for name, f in {"a": a, "b": b, "c": c}.items():
        f()  # warm: imports, numba's cache, the page cache
        times = []
        for _ in range(repeat):
            t0 = time.process_time()
            f()
            times.append(time.process_time() - t0)
        best[name] = min(times)
    # the last output of each measure, under a fixed name, for the comparison
    parts = sorted(out.glob("part-*.nc"), key=lambda p: int(p.stem.split("-")[1]))
    parts[-1].rename(out / "a.nc")
    stagings = sorted(out.glob("staging-*"), key=lambda p: int(p.name.split("-")[1]))
    next(stagings[-1].glob("*.nc")).rename(out / "c.nc")
    (out / "summary.nc").rename(out / "b.nc")
    for p in [*out.glob("part-*.nc"), *out.glob("staging-*")]:
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    return {"fabric": fabric.__file__, "best": best}


def described(path: Path) -> dict:
    """Everything compared of a file: per variable dims, dtype, chunking, filters, attributes
    and the raw bytes of its values; the dims; the global attributes except ``history``."""
    import netCDF4
    import numpy as np

    found = {}
    with netCDF4.Dataset(path) as nc:
        nc.set_auto_maskandscale(False)
        found["dims"] = {k: (len(v), v.isunlimited()) for k, v in nc.dimensions.items()}
        found["attrs"] = {k: repr(nc.getncattr(k)) for k in nc.ncattrs() if k != "history"}
        for name, v in nc.variables.items():
            values = np.asarray(v[:])
            found[name] = (v.dimensions, str(v.dtype), v.chunking(), v.filters(),
                           {k: repr(v.getncattr(k)) for k in v.ncattrs()}, values.dtype.str, values.shape,
                           values.tobytes())
    return found


def differences(old: Path, new: Path) -> list[str]:
    a, b = described(old), described(new)
    return sorted(set(a) ^ set(b)) + [k for k in a if k in b and a[k] != b[k]]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, help="the old tree (a checkout of the code to compare with)")
    parser.add_argument("--series", type=Path, default=Path("/tmp/s7-e2e/series"))
    parser.add_argument("--range", type=int, default=1, help="which range of the series (default 1)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--dir", type=Path, help="scratch directory (default: a temporary one)")
    parser.add_argument("--md", action="store_true", help=f"write {RESULTS.relative_to(TREE)}")
    parser.add_argument("--child", nargs=2, metavar=("DATA", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(child(Path(args.child[0]), Path(args.child[1]), args.repeat)))
        return 0
    if args.base is None:
        parser.error("--base OLD_TREE is required")
    with tempfile.TemporaryDirectory(dir=args.dir) as scratch:
        scratch = Path(scratch)
        prepare(args.series, args.range, scratch / "data.pkl")
        trees = {"old": args.base.resolve(), "new": TREE}
        best = {label: dict.fromkeys(MEASURES, float("inf")) for label in trees}
        loads = [os.getloadavg()[0]]
        for _ in range(args.rounds):
            for label, tree in trees.items():
                env = {**os.environ, "PYTHONPATH": str(tree)}
                run = subprocess.run([sys.executable, __file__, "--repeat", str(args.repeat), "--child",
                                      str(scratch / "data.pkl"), str(scratch / label)],
                                     env=env, check=True, capture_output=True, text=True)
                found = json.loads(run.stdout.strip().splitlines()[-1])
                if not found["fabric"].startswith(str(tree)):
                    raise RuntimeError(f"the {label} child imported {found['fabric']}, not {tree}")
                for name, t in found["best"].items():
                    best[label][name] = min(best[label][name], t)
                loads.append(os.getloadavg()[0])
        diff = {name: differences(scratch / "old" / f"{name}.nc", scratch / "new" / f"{name}.nc")
                for name in MEASURES}
    rows = [f"| {what} | {best['old'][k]:.3f} | {best['new'][k]:.3f} | {best['old'][k] / best['new'][k]:.2f} | "
            f"{'identical' if not diff[k] else 'DIFFER: ' + ', '.join(diff[k])} |" for k, what in MEASURES.items()]
    table = "\n".join(["| measure | old CPU [s] | new CPU [s] | old / new | files old vs new |",
                       "|---|---|---|---|---|", *rows])
    print(table)
    print(f"load average (1 min) during the run: {min(loads):.1f}-{max(loads):.1f}")
    if args.md:
        command = "python benchmarks/archive_write.py " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
        when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
        notes = RESULTS.read_text().partition(NOTES)[2] if RESULTS.exists() else ""
        RESULTS.write_text(
            "# The archive writer's per-call costs, old tree against new\n\n"
            f"Command: `{command}`; {when}, {platform.node()}, {os.cpu_count()} cores (shared: load average "
            f"{min(loads):.1f}-{max(loads):.1f} during the run). Input: range {args.range} of `{args.series}` "
            f"(256 snapshots). CPU time of the process, best of {args.repeat} x {args.rounds} rounds, the trees "
            "taking turns.\n\n" + table + "\n" + (f"\n{NOTES}{notes}" if notes else ""))
    return 1 if any(diff.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
