"""CPU time of ``read_liggghts`` on the LIGGGHTS fixtures, two source trees side by side.

Run: ``python benchmarks/liggghts_read.py OLD_TREE NEW_TREE [--repeat 5]`` (e.g. a worktree
of main and this one). Each case (``tests/data/liggghts``: series, servo, walls kept and
dropped, multisphere) is read in a fresh process per tree, the trees alternating, each
read ``--repeat`` times after one warm-up read (best CPU time, ``time.process_time``: the
machine is shared); the datasets of the two trees are compared bit for bit
(``xarray.testing.assert_identical``, attributes included); one more read under cProfile
counts the calls of the id and box checks and the particle lookups and their CPU time.
Prints a table; writes only temporary pickles.
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "liggghts"
CASES = {
    "series": (("series/atoms_*.dump.gz", "series/pairs_*.dump.gz"), {"dt": 2e-6, "time_origin": 0.08, "density": 2650.0}),
    "servo": (("servo/atoms_*.dump.gz", "servo/pairs_*.dump.gz"),
              {"dt": 2e-6, "keywords": ("pos", "vel", "id", "force", "force_normal", "torque", "delta", "contactPoint")}),
    "walls kept": (("walls/atoms_*.dump.gz", "walls/pairs_*.dump.gz"), {"wall_contacts": "walls/walls_*.dump.gz", "dt": 2e-6}),
    "walls dropped": (("walls/atoms_*.dump.gz", "walls/pairs_*.dump.gz"),
                      {"wall_contacts": "walls/walls_*.dump.gz", "dt": 2e-6, "walls": "drop"}),
    "multisphere": (("multisphere/atoms_*.dump.gz", "multisphere/pairs_*.dump.gz"),
                    {"log": "multisphere/log.liggghts.gz", "dt": 2e-6, "bodies": "multisphere/bodies_*.dump.gz",
                     "cell_rate": "zeros"}),
}


#: the checks and lookups whose calls are counted (cProfile, one more read)
WATCHED = ("check_ids", "check_boxes", "of_particles")


def _options(options):
    import numpy as np

    out = {}
    for k, v in options.items():
        if k == "cell_rate":
            out[k] = np.zeros((3, 3))
        elif k in ("wall_contacts", "log", "bodies"):
            out[k] = str(DATA / v)
        else:
            out[k] = v
    return out


def _child(case: str, repeat: int, out: str) -> None:
    import time
    import warnings

    from fabric.io import read_liggghts

    (atoms, pairs), options = CASES[case]
    warnings.simplefilter("ignore")
    run = lambda: read_liggghts(str(DATA / atoms), str(DATA / pairs), **_options(options))  # noqa: E731
    ds = run()  # warm-up: imports, numba
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        ds = run()
        best = min(best, time.process_time() - t0)
    import cProfile
    import pstats

    profile = cProfile.Profile(time.process_time)
    profile.runcall(run)
    stats = pstats.Stats(profile).stats
    calls = {}
    for (_, _, name), (_, ncalls, _, cumulative, _) in stats.items():
        if name in WATCHED:
            n, c = calls.get(name, (0, 0.0))
            calls[name] = (n + ncalls, c + cumulative)
    with open(out, "wb") as f:
        pickle.dump((best, calls, ds), f)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old")
    p.add_argument("new")
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child:
        return _child(a.child[0], a.repeat, a.child[1])
    import xarray as xr

    print(f"{'case':<15} {'old s CPU':>10} {'new s CPU':>10} {'saved':>7}  identical  "
          + "  ".join(f"{w} calls, ms old/new" for w in WATCHED))
    with tempfile.TemporaryDirectory() as tmp:
        for case in CASES:
            got = {}
            for tree in (a.old, a.new):
                out = os.path.join(tmp, "out.pkl")
                env = {**os.environ, "PYTHONPATH": tree}
                subprocess.run([sys.executable, __file__, a.old, a.new, "--repeat", str(a.repeat), "--child", case, out],
                               env=env, check=True)
                with open(out, "rb") as f:
                    got[tree] = pickle.load(f)
            (t_old, c_old, ds_old), (t_new, c_new, ds_new) = got[a.old], got[a.new]
            xr.testing.assert_identical(ds_old, ds_new)
            counted = "  ".join(f"{c_old.get(w, (0, 0))[0]}/{c_new.get(w, (0, 0))[0]}, "
                                f"{1e3 * c_old.get(w, (0, 0))[1]:.2f}/{1e3 * c_new.get(w, (0, 0))[1]:.2f}" for w in WATCHED)
            print(f"{case:<15} {t_old:10.3f} {t_new:10.3f} {1 - t_new / t_old:7.1%}  yes        {counted}")


if __name__ == "__main__":
    main()
