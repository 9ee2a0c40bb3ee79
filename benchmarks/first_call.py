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
kernel = fused.kernel(d, np.dtype(dtype))
print(json.dumps({"import": t_import, "numba": t_numba, "dask": t_dask, "first": first, "second": second,
                  "cache_hits": sum(kernel.stats.cache_hits.values()),
                  "cache_misses": sum(kernel.stats.cache_misses.values())}))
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


def kernel_speed(n=2_000_000, repeats=5):
    """Module-level kernel against the specialised closures: rates and bit identity."""
    import numba
    import numpy as np

    sys.path.insert(0, str(HERE))
    import _specialised
    from fabric.kinematics import fused
    from fabric.synthetic import random_contacts

    from _bandwidth import best_time

    names = ("normal", "arm_p", "arm_q", "velocity_p", "spin_p", "velocity_q", "spin_q", "radius_p", "radius_q")
    rows = []
    for d in (3, 2):
        ds = random_contacts(1, n, planar=(d == 2), seed=0)
        flat = {k: np.ascontiguousarray(ds[k].values.reshape((n,) + ds[k].shape[2:])) for k in names}
        for motions in (list(fused.OUTPUTS), ["sliding"], ["rolling_3", "sliding"], ["rigid_velocity"]):
            if d == 2:
                motions = [m for m in motions if m != "twisting"]
            flags = tuple(m in motions for m in fused.OUTPUTS)
            outs = [np.zeros(((n,) if fused._is_scalar(m, d) else (n, d)) if m in motions else
                             ((1,) if fused._is_scalar(m, d) else (1, 1))) for m in fused.OUTPUTS]
            mask = np.zeros(n, bool)
            args = [flat[k] for k in names]
            new = fused.kernel(d, np.dtype(np.float64))
            threads = numba.config.NUMBA_NUM_THREADS
            old = _specialised.kernel(d, flags, False, True)
            old(*args, mask, np.inf, *outs)  # compile
            t_old = best_time(lambda: old(*args, mask, np.inf, *outs), repeats=repeats)
            t_new = best_time(lambda: fused.run(new, args, mask, np.inf, False, flags, outs, threads), repeats=repeats)
            t_old2 = best_time(lambda: old(*args, mask, np.inf, *outs), repeats=repeats)
            a = _specialised.decompose_spheres(flat, motions)
            b, _ = fused.decompose_spheres(flat, motions)
            identical = all(np.array_equal(a[m].view(np.uint64), b[m].view(np.uint64)) for m in motions)
            name = "all" if len(motions) >= 8 else "+".join(motions)
            rows.append((d, name, n / min(t_old, t_old2), n / t_new, identical))
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer motion sets, two cold cases")
    args = parser.parse_args(argv)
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
        lines += [f"Filling the cache (`fused.warm()`, 4 versions: 2D/3D x float64/float32, "
                  f"in one new process): {t_warm:.1f} s.", ""]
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
    speed = kernel_speed()
    lines += ["## Kernel speed: runtime motion set against the specialised closures", "",
              "Same process, 2e6 contacts, float64, outputs paged in, best of 5 (the closure timed before "
              "and after, best of both). M contacts/s.", "",
              "| dim | motions | specialised (old) | runtime flags (new) | new / old | bit-identical |",
              "|---|---|---|---|---|---|"]
    for d, name, r_old, r_new, same in speed:
        lines.append(f"| {d}D | {name} | {r_old / 1e6:.1f} | {r_new / 1e6:.1f} | {r_new / r_old:.2f} | {same} |")
        print(lines[-1], flush=True)
    out = HERE / "results" / "first_call.md"
    out.write_text("\n".join(lines) + "\n")
    print(out)


if __name__ == "__main__":
    main()
