"""The first ``fabric.decompose`` in a new process, with numba's disk cache cold and warm.

Run: ``python benchmarks/first_call.py [--quick]``. Every case runs in a fresh Python
process (``subprocess``), which imports fabric, builds a small synthetic dataset
(``fabric.synthetic.random_contacts``, 4 snapshots x 500 contacts) and times its first
``fabric.decompose`` (with ``.compute()`` on dask input), then a second one. The cache is
a temporary ``NUMBA_CACHE_DIR``: "cold" cases each start from an empty one; "warm" cases
share one that ``fabric.kinematics.fused.warm()`` filled in an earlier process. The
import of fabric is timed apart (it is paid whether or not anything is compiled).

A second part compares, in this one process, the speed of the module-level kernels (motion
set a runtime argument) with the specialised closure kernels they replace
(``benchmarks/_specialised.py``, one compiled kernel per motion set), on 2e6 contacts with
outputs paged in, and checks that their outputs are identical bit for bit.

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

#: What one fresh process does; prints one JSON line.
CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import dask
import numpy as np
import fabric
from fabric.kinematics import fused
from fabric.synthetic import random_contacts
t_import = time.perf_counter() - t0
motions, d, dtype, backend, primed = json.loads(sys.argv[1])
ds = random_contacts(4, 500, planar=(d == 2), seed=1, dtype=np.dtype(dtype))
if backend == "dask":
    ds = ds.chunk({"time": 2})
motions = fabric.ALL_MOTIONS if motions == "all" else motions
if d == 2:
    motions = [m for m in motions if m != "twisting"]
t_numba = t_dask = float("nan")
if primed:  # the start-up costs that are not fabric's, paid first and timed apart
    from numba.core.registry import cpu_target
    t = time.perf_counter()
    cpu_target.target_context.refresh()  # numba's first use of its CPU target (any kernel)
    t_numba = time.perf_counter() - t
    t = time.perf_counter()
    dask.array.ones(2).sum().compute()  # dask's first compute (imports distributed if installed)
    t_dask = time.perf_counter() - t

def run():
    t = time.perf_counter()
    out = fabric.decompose(ds, motions)
    if backend == "dask":
        out = out.compute()
    return time.perf_counter() - t

first = run()
second = run()
used = list(fused._KERNELS.values())  # the kernel versions this process used
print(json.dumps({"import": t_import, "numba": t_numba, "dask": t_dask, "first": first, "second": second,
                  "cache_hits": sum(sum(k.stats.cache_hits.values()) for k in used),
                  "cache_misses": sum(sum(k.stats.cache_misses.values()) for k in used)}))
"""

WARM = "from fabric.kinematics import fused; fused.warm()"


def child(case, cache_dir):
    """Run one case in a fresh process with ``NUMBA_CACHE_DIR=cache_dir``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(case)], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def cases(quick):
    sets = ["all", ["sliding"], ["rolling_3", "sliding"]] if not quick else ["all", ["sliding"]]
    for motions in sets:
        for d in (3, 2):
            for dtype in ("float64", "float32"):
                for backend in ("numpy", "dask"):
                    yield [motions, d, dtype, backend]


def label(case):
    motions, d, dtype, backend = case
    name = "all" if motions == "all" else "+".join(motions)
    return f"{name:18s} {d}D {dtype:7s} {backend:5s}"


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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer motion sets, two cold cases")
    parser.add_argument("--speed-only", action="store_true", help="only the kernel speed part (prints, writes nothing)")
    args = parser.parse_args(argv)
    if args.speed_only:
        return kernel_speed()
    lines = [f"# First `decompose` in a new process ({time.strftime('%Y-%m-%d %H:%M')}, "
             f"{os.cpu_count()} cores, shared machine)", "",
             "`python benchmarks/first_call.py`: each row is a fresh process (4 x 500 contacts); "
             "times in s. *first*: the first `fabric.decompose` (+ `.compute()` on dask); "
             "*second*: the same call again; *import*: `import fabric` and its dependencies; "
             "*numba start-up*: numba's first use of its CPU target (`cpu_target.target_context.refresh()`, "
             "which any numba kernel's first call or cache load pays once per process), and *dask start-up*: "
             "dask's first `compute` (it imports `distributed` when installed), both timed before the first "
             "`decompose` where given, else inside it; *loaded/compiled*: kernel versions numba loaded from "
             "its disk cache / compiled.", ""]
    with tempfile.TemporaryDirectory() as tmp:
        warm_dir = Path(tmp) / "warm"
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", WARM], env=dict(os.environ, NUMBA_CACHE_DIR=str(warm_dir)), check=True)
        t_warm = time.perf_counter() - t
        lines += [f"Filling the cache (`fused.warm()`, 16 versions: 2D/3D x float64/float32 x the runtime-flag "
                  f"loop and the 3 specialised motion sets, in one new process): {t_warm:.1f} s.", ""]
        header = ["| case | cache | import | numba start-up | dask start-up | first | second | loaded | compiled |",
                  "|---|---|---|---|---|---|---|---|---|"]
        rows = []
        all_cases = list(cases(args.quick))

        def row(case, cache, primed):
            r = child(case + [primed], Path(tmp) / cache if cache != "warm" else warm_dir)
            fmt = lambda x: "" if x != x else f"{x:.2f}"  # noqa: E731 (NaN: not measured apart)
            first = f"**{r['first']:.3f}**" if cache == "warm" else f"{r['first']:.3f}"
            rows.append(f"| {label(case)} | {cache.rstrip('0123456789')} | {r['import']:.2f} | {fmt(r['numba'])} | "
                        f"{fmt(r['dask'])} | {first} | {r['second']:.3f} | {r['cache_hits']} | {r['cache_misses']} |")
            print(rows[-1], flush=True)

        for case in all_cases:  # the start-ups timed apart: what remains is fabric's own first call
            row(case, "warm", True)
        for case in all_cases[:4]:  # as a user sees it: the start-ups inside the first call
            row(case, "warm", False)
        cold = [all_cases[0], all_cases[3]] if args.quick else [all_cases[0], all_cases[3], all_cases[10], all_cases[17]]
        for k, case in enumerate(cold):
            row(case, f"cold{k}", True)
        lines += header + rows + [""]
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
