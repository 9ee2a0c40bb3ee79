"""A new process is ready fast (issue 13): ``import fabric`` imports neither numba nor
dask.array, netCDF4, scipy or matplotlib, and the first ``decompose`` loads its compiled
kernels from numba's disk cache without numba's compiler start-up
(``fabric.kinematics.compiled``), giving the bits numba's own loading gives; ``fabric
convert``'s modules import nothing a plain conversion does not use (scipy.spatial, ...).

One new process, because a new process is what is tested; no timing is asserted
(``benchmarks/first_call.py`` measures).
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

import numba
import numpy as np
import pytest

import fabric
from fabric.kinematics import fused
from fabric.lazy import attach, submodules_of
from fabric.synthetic import random_contacts

#: Not imported by ``import fabric`` (each costs 0.1-0.6 s of a new process).
HEAVY = ("numba", "dask", "dask.array", "distributed", "scipy", "netCDF4", "matplotlib")
#: Not imported by ``fabric convert``'s modules either: a plain conversion's parent does not use
#: them (rigid bodies rebuilt from their members import scipy.spatial, opening parts dask.array).
NOT_CONVERTING = ("scipy.spatial", "scipy.optimize", "scipy.stats", "dask.array", "distributed", "matplotlib")

CHILD = r"""
import json, sys
import numpy as np
import fabric
after_import = sorted(m for m in sys.argv[2].split(",") if m in sys.modules)
import fabric.cli.convert  # the conversion's parent process: what `fabric convert` imports
convert_path = sorted(m for m in sys.argv[3].split(",") if m in sys.modules)
from fabric.kinematics import fused
from fabric.synthetic import random_contacts
ds = random_contacts(4, 500, seed=3)
out = fabric.decompose(ds)
np.savez(sys.argv[1], **{m: out[m].values for m in fabric.ALL_MOTIONS})
kernel = fused.kernel(3, np.float64, fused.flags_of(fabric.ALL_MOTIONS, 3))
print(json.dumps({"after_import": after_import,
                  "registries": [m for m in ("numba.np.arraymath", "numba.np.linalg", "scipy.linalg") if m in sys.modules],
                  "convert_path": convert_path,
                  "hits": sum(kernel.stats.cache_hits.values()), "misses": sum(kernel.stats.cache_misses.values())}))
"""


def _bits(a):
    return a.view(np.uint64)


def test_a_new_process_imports_little_and_loads_the_cached_kernels_as_numba_does(tmp_path):
    flags = fused.flags_of(fabric.ALL_MOTIONS, 3)
    kernel = fused.kernel(3, np.float64, flags)  # in numba's disk cache from here on (compiled if it was not)
    fabric.checks.warm()  # (the value checks' pass too)
    # numba's own loading of the same cached version (its registries refreshed first)
    standard = numba.njit(fused.signature(3, np.float64), cache=True, **fused.JIT_OPTIONS)(kernel.py_func)
    assert sum(standard.stats.cache_hits.values()) == 1

    path = tmp_path / "motions.npz"
    done = subprocess.run([sys.executable, "-c", CHILD, str(path), ",".join(HEAVY), ",".join(NOT_CONVERTING)], check=True,
                          capture_output=True, text=True)
    child = json.loads(done.stdout.strip().splitlines()[-1])
    assert child["after_import"] == []
    assert child["registries"] == []  # the kernels came without numba's compiler start-up
    assert (child["hits"], child["misses"]) == (1, 0)
    assert child["convert_path"] == []

    ds = random_contacts(4, 500, seed=3)
    n = ds.sizes["time"] * ds.sizes["contact"]
    args = [np.ascontiguousarray(np.broadcast_to(ds[k].values, ds[k].shape).reshape((n,) + ds[k].shape[2:]))
            for k in ("normal", "arm_p", "arm_q", "velocity_p", "spin_p", "velocity_q", "spin_q",
                      "radius_p", "radius_q")]
    outs = [np.empty((n,) if fused.is_scalar(m, 3) else (n, 3)) for m in fused.OUTPUTS]
    fused.run(standard, args, np.zeros(n, bool), np.inf, False, flags, outs, 1)
    got = np.load(path)
    for name, expected in zip(fused.OUTPUTS, outs):
        np.testing.assert_array_equal(_bits(got[name].reshape(expected.shape)), _bits(expected), err_msg=name)


@pytest.mark.parametrize("package", [fabric, fabric.io, fabric.analyses])
def test_every_public_name_resolves_and_is_listed(package):
    listed = dir(package)
    assert set(submodules_of(package.__path__)) <= set(listed)  # (each reached on first use, as package.name)
    for name in package.__all__:
        assert name in listed
        assert getattr(package, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        package.not_a_name  # noqa: B018


def test_a_lazy_name_cannot_be_its_own_submodule():
    with pytest.raises(ValueError, match="decompose"):
        attach("fabric", {"decompose": "decompose"})



#: What the child computes (``path``, ``dump_path`` given): a summary, fabric tensors,
#: anisotropy coefficients and a parsed dump, saved to ``path``.
ANALYSES = r"""
import numpy as np
import fabric
from fabric import analyses, pipeline
from fabric.io.dump import read_dump
from fabric.synthetic import random_contacts

out = fabric.decompose(random_contacts(4, 500, seed=3))
plane = fabric.decompose(random_contacts(4, 500, seed=3, planar=True))  # (2D: the exact value pass first)
tables = {"plane": plane[list(fabric.ALL_MOTIONS[:6])],"summary": pipeline.summary_dataset(out, histograms=True),
          "coefficients": analyses.anisotropy_coefficients(out),
          "fabric": analyses.fabric_tensor(out, kind="normal").to_dataset(name="F"),
          "fourth": analyses.fabric_tensor(out, kind="normal", order=4).to_dataset(name="F")}
dump = read_dump(dump_path).rows
arrays = {f"{k}/{v}": np.asarray(t[v].values) for k, t in tables.items() for v in t.data_vars}
arrays.update({f"dump/{c}": dump[c].to_numpy() for c in dump.columns if dump[c].dtype.kind in "fiu"})
np.savez(path, **arrays)
"""

ANALYSES_CHILD = "import sys\npath, dump_path = sys.argv[1:3]\n" + ANALYSES + r"""
import json
from fabric import value_counts
from fabric.analyses import coefficients, reductions, summary
from fabric.io import dump_parse, dump_scan
kernels = [dump_scan.skip_lines, summary._vector_norms, summary._second_pass,
           reductions._moments, reductions._moments2_self3, coefficients._weighted_sums,
           dump_parse._parse_block, value_counts.count]
print(json.dumps({"registries": [m for m in ("numba.np.arraymath", "numba.np.linalg", "scipy.linalg") if m in sys.modules],
                  "used": [k.__name__ for k in kernels if k.signatures],
                  "misses": sum(sum(k.stats.cache_misses.values()) for k in kernels)}))
"""


def test_a_new_process_loads_the_analysis_and_parser_kernels_without_the_registries(tmp_path):
    """The summary, fabric tensor, coefficient and dump-parser kernels (``compiled.lazy``) come
    from numba's disk cache without its compiler start-up, with the bits of this process's."""
    dump = Path(__file__).parent / "data" / "lammps" / "series" / "atoms_0.dump.gz"
    exec(ANALYSES, {"path": tmp_path / "here.npz", "dump_path": dump})  # (fills numba's disk cache)
    done = subprocess.run([sys.executable, "-c", ANALYSES_CHILD, str(tmp_path / "child.npz"), str(dump)],
                          check=True, capture_output=True, text=True)
    child = json.loads(done.stdout.strip().splitlines()[-1])
    assert child["registries"] == []
    assert child["misses"] == 0
    assert set(child["used"]) >= {"_vector_norms", "_second_pass", "_moments", "_moments2_self3",
                                  "_weighted_sums", "skip_lines", "_parse_block", "count"}
    here, there = np.load(tmp_path / "here.npz"), np.load(tmp_path / "child.npz")
    assert sorted(here) == sorted(there)
    for name in here:
        np.testing.assert_array_equal(here[name].view(np.uint8), there[name].view(np.uint8), err_msg=name)
