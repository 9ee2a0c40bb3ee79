"""Every LAMMPS and LIGGGHTS fixture read by each checkout: the same datasets, warnings and errors.

Run: ``python benchmarks/reader_identity.py --roots OLD NEW`` (prints one line per difference
and the count; exit status 1 if any).

For each fixture series of ``tests/data/lammps`` and ``tests/data/liggghts`` (with the
options their tests use: logs, ``erate=``, rigid bodies, walls kept and dropped), the
one-shot reader (``read_lammps`` / ``read_liggghts``) and the block readers at ``block=``
1, 3 and 64 run in one process per checkout (``PYTHONPATH`` = the root); the datasets are
compared with ``xarray.testing.assert_identical`` (values bit for bit, coordinates,
attributes), the warnings (class and text) and any error (class and text) for equality.
The fixtures are this checkout's (the same paths for both: the attributes name them).
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

_CHILD = r"""
import pickle, sys, warnings
import numpy as np
from fabric.io import read_lammps, read_liggghts, iter_lammps, iter_liggghts
D = sys.argv[2]
L, G = f'{D}/lammps', f'{D}/liggghts'
BAND_LOG = sys.argv[3]
TIME = {"dt": 2e-6, "time_origin": 0.08}
cases = {
 "lammps/series": ("lammps", (f"{L}/series/atoms_*.dump.gz", f"{L}/series/pairs_*.dump.gz"), {**TIME, "log": f"{L}/log.lammps.gz"}),
 "lammps/series-noLog": ("lammps", (f"{L}/series/atoms_*.dump.gz", f"{L}/series/pairs_*.dump.gz"), TIME),
 "lammps/series-erate": ("lammps", (f"{L}/series/atoms_*.dump.gz", f"{L}/series/pairs_*.dump.gz"), {**TIME, "erate": {"x": 2.5, "y": 2.5, "z": -5.0}, "erate_start": 0}),
 "lammps/servo": ("lammps", (f"{L}/servo/atoms_*.dump.gz", f"{L}/servo/pairs_*.dump.gz"), {"dt": 2e-6, "log": f"{L}/servo/log.lammps.gz"}),
 "lammps/band": ("lammps", (f"{L}/band/atoms_*.dump.gz", f"{L}/band/pairs_*.dump.gz"), {"log": BAND_LOG}),
 "lammps/band-dt": ("lammps", (f"{L}/band/atoms_*.dump.gz", f"{L}/band/pairs_*.dump.gz"), {"dt": 2e-6, "log": BAND_LOG}),
 "lammps/rigid": ("lammps", (f"{L}/rigid/atoms_*.dump.gz", f"{L}/rigid/pairs_*.dump.gz"), {"log": f"{L}/rigid/log.lammps.gz", "bodies": f"{L}/rigid/bodies_*.dump.gz"}),
 "lammps/rigid-members": ("lammps", (f"{L}/rigid/atoms_*.dump.gz", f"{L}/rigid/pairs_*.dump.gz"), {"log": f"{L}/rigid/log.lammps.gz", "bodies": "members"}),
 "lammps/rigid_molecule": ("lammps", (f"{L}/rigid_molecule/atoms_*.dump.gz", f"{L}/rigid_molecule/pairs_*.dump.gz"), {"dt": 2e-6, "bodies": "members"}),
 "liggghts/series": ("liggghts", (f"{G}/series/atoms_*.dump.gz", f"{G}/series/pairs_*.dump.gz"), {**TIME, "density": 2650.0}),
 "liggghts/series-erate": ("liggghts", (f"{G}/series/atoms_*.dump.gz", f"{G}/series/pairs_*.dump.gz"), {**TIME, "density": 2650.0, "erate": {"x": 2.5, "y": 2.5, "z": -5.0}, "erate_start": 0}),
 "liggghts/servo": ("liggghts", (f"{G}/servo/atoms_*.dump.gz", f"{G}/servo/pairs_*.dump.gz"), {"dt": 2e-6, "log": f"{G}/servo/log.liggghts.gz"}),
 "liggghts/walls": ("liggghts", (f"{G}/walls/atoms_*.dump.gz", f"{G}/walls/pairs_*.dump.gz"), {"dt": 2e-6, "wall_contacts": f"{G}/walls/walls_*.dump.gz"}),
 "liggghts/walls-log": ("liggghts", (f"{G}/walls/atoms_*.dump.gz", f"{G}/walls/pairs_*.dump.gz"), {"dt": 2e-6, "log": f"{G}/walls/log.liggghts.gz", "wall_contacts": f"{G}/walls/walls_*.dump.gz"}),
 "liggghts/walls-drop": ("liggghts", (f"{G}/walls/atoms_*.dump.gz", f"{G}/walls/pairs_*.dump.gz"), {"dt": 2e-6, "wall_contacts": f"{G}/walls/walls_*.dump.gz", "walls": "drop"}),
 "liggghts/walls-dense": ("liggghts", (f"{G}/walls/dense_atoms_*.dump.gz", f"{G}/walls/dense_pairs_*.dump.gz"), {"dt": 2e-6, "wall_contacts": f"{G}/walls/dense_walls_*.dump.gz"}),
 "liggghts/multisphere": ("liggghts", (f"{G}/multisphere/atoms_*.dump.gz", f"{G}/multisphere/pairs_*.dump.gz"), {"dt": 2e-6, "cell_rate": np.zeros((3, 3)), "log": f"{G}/multisphere/log.liggghts.gz", "bodies": f"{G}/multisphere/bodies_*.dump.gz"}),
}
out = {}
for name, (engine, src, kw) in cases.items():
    whole = read_lammps if engine == "lammps" else read_liggghts
    blocks = iter_lammps if engine == "lammps" else iter_liggghts
    for how in ("whole", 1, 3, 64):
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            try:
                if how == "whole":
                    got = [whole(*src, **kw)]
                else:
                    got = list(blocks(*src, block=how, **kw))
            except Exception as e:
                got = f"{type(e).__name__}: {e}"
        out[(name, how)] = (got, [(type(x.message).__name__, str(x.message)) for x in w])
pickle.dump(out, open(sys.argv[1], "wb"))
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--roots", nargs=2, required=True, help="the reference checkout, then the one checked")
    args = parser.parse_args(argv)
    import xarray as xr

    data = HERE.parent / "tests" / "data"
    band_log = HERE.parent / "fabric" / "data" / "lammps-band" / "log.lammps.gz"
    with tempfile.TemporaryDirectory(prefix="reader-identity-") as work:
        results = []
        for k, root in enumerate(args.roots):
            path = f"{work}/{k}.pkl"
            subprocess.run([sys.executable, "-c", _CHILD, path, str(data), str(band_log)], check=True, cwd=work,
                           env={**os.environ, "PYTHONPATH": str(Path(root).resolve())})
            with open(path, "rb") as f:
                results.append(pickle.load(f))
    a, b = results
    different = 0
    for key in a:
        (got_a, warned_a), (got_b, warned_b) = a[key], b.get(key, (None, None))
        try:
            assert type(got_a) is type(got_b), (type(got_a), type(got_b))
            if isinstance(got_a, str):
                assert got_a == got_b, (got_a, got_b)
            else:
                assert len(got_a) == len(got_b), (len(got_a), len(got_b))
                for x, y in zip(got_a, got_b):
                    xr.testing.assert_identical(x, y)
            assert warned_a == warned_b, (warned_a, warned_b)
        except AssertionError as err:
            different += 1
            print("DIFFERENT", key, str(err)[:500])
    print(f"{len(a)} readings ({len(a) // 4} fixture cases x whole, block 1, 3, 64): {different} different")
    return 1 if different else 0


if __name__ == "__main__":
    sys.exit(main())
