"""The dump reader's cost per range, old checkout against new, side by side (issue 13).

Run: ``python benchmarks/reader.py --roots OLD NEW [--series DIR] [--block 256] [--repeat 5]``
(writes ``benchmarks/results/reader.md``; ``--md`` elsewhere).

One range of ``--block`` snapshots (the middle one of :func:`fabric.io.onepass.plan`) of a
LAMMPS series of one snapshot per file (default ``/tmp/s7-e2e/series``, the benchmark
series of ``benchmarks/end_to_end.py``; ``fabric convert lammps ... --dt 2e-6 --block N``),
timed in one process per checkout (``PYTHONPATH`` = the root), the processes kept alive and
taking turns round by round, so that a burst of load on the shared machine hits them alike:

* ``read_range``: :func:`fabric.io.onepass.read_range`, the blocks in memory (parse, frames,
  checks, gather);
* ``part_range``: :func:`fabric.io.onepass.part_range` as a worker of ``fabric convert
  --parts`` runs it (read, summary of each block, the part written, uncompressed).

CPU seconds (``time.process_time``), best of ``--repeat`` after one warm-up call each. The
blocks of every checkout are then compared with ``xarray.testing.assert_identical`` against
the first root's (values, coordinates and attributes, bit for bit).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pickle
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "reader.md"

_CHILD = r"""
import json, os, pickle, sys, time, warnings
import fabric
from fabric.io import onepass

spec = json.loads(sys.argv[1])
warnings.simplefilter("ignore")
series = spec["series"]
job = onepass.listed(onepass.Job("lammps", (f"{series}/atoms_*.dump", f"{series}/pairs_*.dump"), {"dt": 2e-6},
                                 spec["block"], {}, True))  # {}: the default summary
ranges = onepass.plan(job)
rng = ranges[len(ranges) // 2]
options = {"chunks": None, "compression": None}


def read():
    return list(onepass.read_range(job, rng))


def part():
    result = onepass.part_range(job, rng, spec["work"], options)
    os.unlink(result.part)
    return result


blocks = read()
part()
with open(spec["blocks"], "wb") as f:
    pickle.dump(blocks, f)
print(json.dumps({"snapshots": sum(b.sizes["time"] for b in blocks), "blocks": len(blocks),
                  "fabric": os.path.dirname(fabric.__file__)}), flush=True)
for line in sys.stdin:
    times = {}
    for name, call in (("read_range", read), ("part_range", part)):
        t = time.process_time()
        call()
        times[name] = time.process_time() - t
    print(json.dumps(times), flush=True)
"""


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--roots", nargs="+", required=True, help="checkouts to compare (the first: reference)")
    parser.add_argument("--series", default="/tmp/s7-e2e/series")
    parser.add_argument("--block", type=int, default=256)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--md", default=str(RESULTS))
    args = parser.parse_args(argv)
    started = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="reader-bench-") as work:
        children = []
        for k, root in enumerate(args.roots):
            spec = {"series": args.series, "block": args.block, "work": work, "blocks": f"{work}/blocks{k}.pkl"}
            proc = subprocess.Popen([sys.executable, "-c", _CHILD, json.dumps(spec)], stdin=subprocess.PIPE,
                                    stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(root)},
                                    cwd=work)  # (python -c puts its working directory first on sys.path)
            children.append((root, proc, spec))
        heads = [json.loads(proc.stdout.readline()) for _, proc, _ in children]
        for (root, _, _), head in zip(children, heads):  # each checkout's own code
            if Path(head["fabric"]).resolve() != (Path(root) / "fabric").resolve():
                raise RuntimeError(f"{root}: the child imported fabric from {head['fabric']}")
        best = [{"read_range": float("inf"), "part_range": float("inf")} for _ in children]
        for _ in range(args.repeat):
            for k, (_, proc, _) in enumerate(children):
                proc.stdin.write("go\n")
                proc.stdin.flush()
                got = json.loads(proc.stdout.readline())
                best[k] = {n: min(v, got[n]) for n, v in best[k].items()}
        for _, proc, _ in children:
            proc.stdin.close()
            proc.wait()
        identical = _compare([spec["blocks"] for _, _, spec in children])
    load_after = os.getloadavg()
    rows = [{"root": str(root), **head, **times} for (root, _, _), head, times in zip(children, heads, best)]
    for row in rows:
        print(row)
    machine = (f"{platform.machine()}, {os.cpu_count()} cores, load {load_before[0]:.1f} before and "
               f"{load_after[0]:.1f} after (1-min average)")
    text = _report(rows, identical, " ".join(["python benchmarks/reader.py", *(argv or sys.argv[1:])]), started,
                   machine)
    Path(args.md).write_text(text)
    print(text)


def _compare(paths) -> list[str]:
    """For each pickled list of blocks after the first, "identical" or the first difference."""
    import xarray as xr

    with open(paths[0], "rb") as f:
        reference = pickle.load(f)
    out = []
    for path in paths[1:]:
        with open(path, "rb") as f:
            blocks = pickle.load(f)
        try:
            assert len(blocks) == len(reference), f"{len(blocks)} blocks, not {len(reference)}"
            for a, b in zip(reference, blocks):
                xr.testing.assert_identical(a, b)
            out.append("identical")
        except AssertionError as err:
            out.append(f"DIFFERENT: {str(err)[:300]}")
    return out


def _report(rows, identical, command, started, machine) -> str:
    names = [Path(r["root"]).resolve().name for r in rows]
    n = rows[0]["snapshots"]
    lines = [f"`{command}`, {started}; {machine}.", "",
             f"One range of {n} snapshots ({rows[0]['blocks']} block(s)) of the series, CPU seconds, best of the "
             "rounds (the checkouts' processes taking turns); ms a snapshot in brackets.", "",
             "| stage | " + " | ".join(names) + " |", "|---|" + "---|" * len(rows)]
    for stage in ("read_range", "part_range"):
        lines.append(f"| {stage} | " + " | ".join(f"{r[stage]:.3f} ({r[stage] / n * 1e3:.2f})" for r in rows) + " |")
    lines.append("| ratio to the first | " + " | ".join(
        f"{rows[0]['read_range'] / r['read_range']:.2f}x / {rows[0]['part_range'] / r['part_range']:.2f}x"
        for r in rows) + " |")
    lines += ["", "Blocks against the first checkout's (`xarray.testing.assert_identical`): "
              + "; ".join(f"{name}: {verdict}" for name, verdict in zip(names[1:], identical)), ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
