"""A new process is ready fast (issue 13): ``import fabric`` imports neither numba nor
dask.array, netCDF4, scipy or matplotlib, and the first ``decompose`` loads its compiled
kernels from numba's disk cache without numba's compiler start-up
(``fabric.kinematics.compiled``), giving the bits numba's own loading gives.

One new process, because a new process is what is tested; no timing is asserted
(``benchmarks/first_call.py`` measures).
"""

from __future__ import annotations

import json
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

CHILD = r"""
import json, sys
import numpy as np
import fabric
after_import = sorted(m for m in sys.argv[2].split(",") if m in sys.modules)
from fabric.kinematics import fused
from fabric.synthetic import random_contacts
ds = random_contacts(4, 500, seed=3)
out = fabric.decompose(ds)
np.savez(sys.argv[1], **{m: out[m].values for m in fabric.ALL_MOTIONS})
kernel = fused.kernel(3, np.float64, fused.flags_of(fabric.ALL_MOTIONS, 3))
print(json.dumps({"after_import": after_import,
                  "registries": [m for m in ("numba.np.arraymath", "numba.np.linalg", "scipy.linalg") if m in sys.modules],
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
    done = subprocess.run([sys.executable, "-c", CHILD, str(path), ",".join(HEAVY)], check=True,
                          capture_output=True, text=True)
    child = json.loads(done.stdout.strip().splitlines()[-1])
    assert child["after_import"] == []
    assert child["registries"] == []  # the kernels came without numba's compiler start-up
    assert (child["hits"], child["misses"]) == (1, 0)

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
