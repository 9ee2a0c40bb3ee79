"""The first ``fabric.decompose`` in a new process, with numba's disk cache cold and warm.

Run: ``python benchmarks/first_call.py [--quick] [--compare OLD_TREE] [--runs 2]``. Every
case runs in a fresh Python process (``subprocess``), which imports fabric (timed apart:
it is paid whether or not anything is compiled, and the heavy modules it loaded are
listed), builds a small synthetic dataset (``fabric.synthetic.random_contacts``, 4
snapshots x 500 contacts) and times its first ``fabric.decompose`` (on dask input with
``.compute()``: with dask's default scheduler lookup, which imports dask.distributed when
installed, or with ``scheduler=dask.threaded.get``, which does not), then a second one;
CPU time (the machine is shared) and wall time. The cache is a temporary
``NUMBA_CACHE_DIR``: "cold" cases each start from an empty one; "warm" cases share one
that ``fused.warm()`` and ``checks.warm()`` filled in an earlier process. With
``--compare OLD_TREE`` (a source tree of fabric, e.g. ``/work/main``), every warm case runs
with that tree and with this one in turn (``PYTHONPATH``), each with its own warm cache.

A second part compares, in this one process, the speed of the module-level kernels (motion
set a runtime argument) with the specialised closure kernels they replace
(``benchmarks/_specialised.py``, one compiled kernel per motion set), on 2e6 contacts with
outputs paged in, and checks that their outputs are identical bit for bit (``--no-speed``
skips it).

Writes ``benchmarks/results/first_call.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _timing import interleaved_best

HERE = Path(__file__).parent

#: What one fresh process does; prints one JSON line. Nothing of fabric but ``import
#: fabric`` runs before the first call (``fabric.kinematics.fused`` imports numba).
CHILD = r"""
import json, sys, time
clock = lambda: (time.process_time(), time.perf_counter())
since = lambda t: [a - b for a, b in zip(clock(), t)]
t0 = clock()
import fabric
t_import = since(t0)
heavy = [m for m in ("numba", "dask.array", "distributed", "scipy", "netCDF4", "matplotlib") if m in sys.modules]
import dask
import numpy as np
from fabric.synthetic import random_contacts
motions, d, dtype, backend, primed = json.loads(sys.argv[1])
ds = random_contacts(4, 500, planar=(d == 2), seed=1, dtype=np.dtype(dtype))  # (xarray imports dask.array here)
if backend != "numpy":
    ds = ds.chunk({"time": 2})
import dask.threaded
scheduler = dask.threaded.get if backend == "dask-threads" else None
motions = fabric.ALL_MOTIONS if motions == "all" else motions
if d == 2:
    motions = [m for m in motions if m != "twisting"]
t_numba = t_dask = [float("nan")] * 2
if primed:  # the start-up costs that are not fabric's, paid first and timed apart
    t = clock()
    import numba  # (loading its cached kernels is fabric's: in "first")
    t_numba = since(t)
    t = clock()
    dask.array.ones(2).sum().compute(scheduler=scheduler)  # dask's first compute
    t_dask = since(t)

def run():
    t = clock()
    out = fabric.decompose(ds, motions)
    if backend != "numpy":
        out = out.compute(scheduler=scheduler)
    return since(t)

first = run()
second = run()
from fabric.kinematics import fused
used = list(fused._KERNELS.values())  # the kernel versions this process used
print(json.dumps({"import": t_import, "heavy": heavy, "numba": t_numba, "dask": t_dask, "first": first,
                  "second": second, "cache_hits": sum(sum(k.stats.cache_hits.values()) for k in used),
                  "cache_misses": sum(sum(k.stats.cache_misses.values()) for k in used)}))
"""

WARM = "from fabric import checks; from fabric.kinematics import fused; fused.warm(); checks.warm()"
#: ``--quick``: only the versions its cases use (every motion, and sliding; 2D, 3D; float64, float32).
WARM_QUICK = ("import numpy as np; from fabric import checks; from fabric.kinematics import fused; checks.warm(); "
              "[fused.kernel(d, np.dtype(t), fused.flags_of(m, d)) for d in (3, 2) for t in ('float64', 'float32') "
              "for m in (fused.OUTPUTS, ['sliding'])]")


def child(case, cache_dir, tree=None):
    """Run one case in a fresh process with ``NUMBA_CACHE_DIR=cache_dir`` (and fabric from ``tree``)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    if tree:
        env["PYTHONPATH"] = str(tree)
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(case)], env=env, check=True,
                         capture_output=True, text=True, cwd=Path(cache_dir).parent)  # (no tree: "-c" puts the cwd first)
    return json.loads(out.stdout.strip().splitlines()[-1])


def cases(quick):
    sets = ["all", ["sliding"], ["rolling_3", "sliding"]] if not quick else ["all", ["sliding"]]
    for motions in sets:
        for d in (3, 2):
            for dtype in ("float64", "float32"):
                for backend in ("numpy", "dask", "dask-threads"):
                    yield [motions, d, dtype, backend]


def label(case):
    motions, d, dtype, backend = case
    name = "all" if motions == "all" else "+".join(motions)
    return f"{name:18s} {d}D {dtype:7s} {backend}"


def kernel_speed(n=2_000_000, rounds=5):
    """The kernels chosen at run time against the specialised closures (and the
    runtime-flag loop alone): rates and bit identity, float64 and float32, 2D and 3D."""
    import numba
    import numpy as np

    sys.path.insert(0, str(HERE))
    import _specialised
    from fabric.kinematics import fused
    from fabric.synthetic import random_contacts

    names = ("normal", "arm_p", "arm_q", "velocity_p", "spin_p", "velocity_q", "spin_q", "radius_p", "radius_q")
    threads = numba.config.NUMBA_NUM_THREADS
    rows = []
    for dtype in (np.float64, np.float32):
        for d in (3, 2):
            ds = random_contacts(1, n, planar=(d == 2), seed=0, dtype=dtype)
            flat = {k: np.ascontiguousarray(ds[k].values.reshape((n,) + ds[k].shape[2:])) for k in names}
            args = [flat[k] for k in names]
            mask = np.zeros(n, bool)
            for motions in (list(fused.OUTPUTS), ["sliding"], ["rolling_3", "sliding"], ["rigid_velocity"]):
                if d == 2:
                    motions = [m for m in motions if m != "twisting"]
                flags = fused.flags_of(motions, d)

                def outputs():
                    return [np.zeros(((n,) if fused.is_scalar(m, d) else (n, d)) if m in motions else
                                     ((1,) if fused.is_scalar(m, d) else (1, 1)), dtype) for m in fused.OUTPUTS]

                o_old, o_new, o_flags = outputs(), outputs(), outputs()
                old = _specialised.kernel(d, flags, False, True)
                new = fused.kernel(d, np.dtype(dtype), flags)
                runtime = fused.kernel(d, np.dtype(dtype))
                best = interleaved_best({
                    "old": lambda: old(*args, mask, np.inf, *o_old),
                    "new": lambda: fused.run(new, args, mask, np.inf, False, flags, o_new, threads),
                    "flags": lambda: fused.run(runtime, args, mask, np.inf, False, flags, o_flags, threads),
                }, rounds)
                a = _specialised.decompose_spheres(flat, motions, parallel=False, dtype=dtype)
                b, _ = fused.decompose_spheres(flat, motions, dtype=dtype)
                identical = all(np.array_equal(a[m].view(np.uint8), b[m].view(np.uint8)) for m in motions)
                name = "all" if len(motions) >= 8 else "+".join(motions)
                rows.append((np.dtype(dtype).name, d, name, new is not runtime,
                             *(n / best[k] for k in ("old", "new", "flags")), identical))
                print(rows[-1], flush=True)
    return rows


def _fmt(pair):
    """CPU (wall) seconds; blank where not measured apart."""
    cpu, wall = pair
    return "" if cpu != cpu else f"{cpu:.2f} ({wall:.2f})"


def startup_tables(quick, compare, runs, tmp):
    """The new-process tables (markdown lines), printing each row as it comes."""
    here = HERE.parent
    trees = [("old", Path(compare)), ("new", here)] if compare else [("new", here)]
    lines = []
    warm = {}
    for name, tree in trees:
        warm[name] = Path(tmp) / f"warm-{name}"
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", WARM_QUICK if quick else WARM], check=True, cwd=tmp,
                       env=dict(os.environ, NUMBA_CACHE_DIR=str(warm[name]), PYTHONPATH=str(tree)))
        what = "the 8 versions the cases use" if quick else "`fused.warm()`, 16 versions"
        lines.append(f"Filling the cache of the {name} tree ({tree}; {what}, and `checks.warm()`, in one new "
                     f"process): {time.perf_counter() - t:.1f} s.")
    lines += ["", f"Load average before: {', '.join(f'{x:.1f}' for x in os.getloadavg())} (2 cores, shared).", ""]
    all_cases = list(cases(quick))

    def row(case, tree_name, cache, primed):
        tree = dict(trees)[tree_name]
        r = child(case + [primed], warm[tree_name] if cache == "warm" else Path(tmp) / cache, tree)
        first = f"**{_fmt(r['first'])}**" if cache == "warm" else _fmt(r["first"])
        line = (f"| {label(case)} | {tree_name} | {cache.rstrip('0123456789')} | {_fmt(r['import'])} | "
                f"{', '.join(r['heavy']) or '-'} | {_fmt(r['numba'])} | {_fmt(r['dask'])} | {first} | "
                f"{_fmt(r['second'])} | {r['cache_hits']} | {r['cache_misses']} |")
        print(line, flush=True)
        return line, r

    header = ["| case | tree | cache | import fabric | imported with it | numba import | dask start-up | first "
              "| second | loaded | compiled |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    firsts = {}
    for run in range(runs):  # as a user sees it: every start-up inside the first call
        lines += [f"### Run {run + 1}: as a user sees it (nothing primed), warm cache", ""] + header
        for case in all_cases:
            for tree_name, _ in trees:
                line, r = row(case, tree_name, "warm", False)
                lines.append(line)
                firsts.setdefault((tree_name, case[3]), []).append(r["first"][0])
                firsts.setdefault((tree_name, "`import fabric`"), []).append(r["import"][0])
        lines += ["", f"Load average: {', '.join(f'{x:.1f}' for x in os.getloadavg())}.", ""]
    lines += ["### The start-ups timed apart (new tree): `import numba`, then dask's first compute, then the "
              "first `decompose`", ""] + header
    for case in all_cases[:6]:
        lines.append(row(case, "new", "warm", True)[0])
    cold = [all_cases[0], all_cases[4]] if quick else [all_cases[0], all_cases[4], all_cases[13], all_cases[23]]
    for k, case in enumerate(cold):
        lines.append(row(case, "new", f"cold{k}", True)[0])
    summary = ["| tree | input | first `decompose` (or `import fabric`), CPU s: min, median, max over the cases and runs |",
               "|---|---|---|"]
    for (tree_name, backend), values in firsts.items():
        values = sorted(values)
        summary.append(f"| {tree_name} | {backend} | {values[0]:.2f}, {values[len(values) // 2]:.2f}, "
                       f"{values[-1]:.2f} |")
    return summary + [""] + lines + [""]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer motion sets, two cold cases")
    parser.add_argument("--compare", metavar="OLD_TREE", help="also run every warm case with fabric from this tree")
    parser.add_argument("--runs", type=int, default=1, help="runs of the warm cases (default 1)")
    parser.add_argument("--no-speed", action="store_true", help="skip the kernel speed part")
    parser.add_argument("--speed-only", action="store_true", help="only the kernel speed part (prints, writes nothing)")
    args = parser.parse_args(argv)
    if args.speed_only:
        return kernel_speed()
    lines = [f"# First `decompose` in a new process ({time.strftime('%Y-%m-%d %H:%M')}, "
             f"{os.cpu_count()} cores, shared machine)", "",
             f"`python benchmarks/first_call.py {' '.join(argv if argv is not None else sys.argv[1:])}`: each row "
             "is a fresh process (4 x 500 contacts); CPU seconds (wall seconds). *import fabric*: `import fabric` "
             "alone; *imported with it*: which of numba, dask.array, distributed, scipy, netCDF4, matplotlib it "
             "imported; *first*: the first `fabric.decompose` (on dask input + `.compute()`: *dask* with dask's "
             "default scheduler lookup, which imports dask.distributed when it is installed, *dask-threads* with "
             "`scheduler=dask.threaded.get`, which does not); *second*: the same call again; *numba import*, "
             "*dask start-up*: `import numba` and dask's first compute, timed before the first `decompose` where "
             "given, else inside it; *loaded/compiled*: kernel versions numba loaded from its disk cache / "
             "compiled. The dataset is built before the first call (xarray imports dask.array on its first "
             "Variable when dask is installed, fabric or not).", ""]
    with tempfile.TemporaryDirectory() as tmp:
        lines += startup_tables(args.quick, args.compare, args.runs, tmp)
    if args.no_speed:  # the kernel speed section of the previous run is kept, said so
        out = HERE / "results" / "first_call.md"
        before = out.read_text() if out.exists() else ""
        kept = before[before.find("## Kernel speed"):] if "## Kernel speed" in before else ""
        if kept:
            lines += [kept.splitlines()[0], "", f"(Not re-run with `--no-speed`: kept from {before.splitlines()[0][2:]}.)",
                      *kept.splitlines()[1:]]
        out.write_text("\n".join(lines) + "\n")
        print(out)
        return None
    load = os.getloadavg()
    runs = [kernel_speed(), kernel_speed()]
    lines += ["## Kernel speed: the kernels chosen at run time against the specialised closures", "",
              "Same process, 2e6 contacts, outputs paged in, the three kernels called in turn 5 times "
              "(best of each); two runs, one after the other. M contacts/s (run 1). *old*: the closure "
              "kernels compiled per motion set (`benchmarks/_specialised.py`, numba `prange`, as before "
              "session 3); *new*: what `decompose` runs now, the cached specialisation for the motion set "
              "when it has one (`fused.SPECIALISED`), else the runtime-flag loop; *runtime flags*: that "
              "loop alone (session 3's kernel). *bit-identical*: new against the closure compiled without "
              "`prange` (what the dask path ran), every output. "
              f"Load average before: {load[0]:.1f}, {load[1]:.1f}, {load[2]:.1f} (2 cores, shared).", "",
              "| dtype | dim | motions | specialised | old | new | runtime flags | new / old (run 1, run 2) "
              "| flags / old (run 1, run 2) | bit-identical |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for row, again in zip(*runs):
        dtype, d, name, spec, r_old, r_new, r_flags, same = row
        lines.append(f"| {dtype} | {d}D | {name} | {'yes' if spec else 'no'} | {r_old / 1e6:.1f} | {r_new / 1e6:.1f} | "
                     f"{r_flags / 1e6:.1f} | **{r_new / r_old:.2f}, {again[5] / again[4]:.2f}** | "
                     f"{r_flags / r_old:.2f}, {again[6] / again[4]:.2f} | {same and again[7]} |")
        print(lines[-1], flush=True)
    lines.append("")
    lines.append(f"Load average after: {', '.join(f'{x:.1f}' for x in os.getloadavg())}.")
    out = HERE / "results" / "first_call.md"
    out.write_text("\n".join(lines) + "\n")
    print(out)


if __name__ == "__main__":
    main()
