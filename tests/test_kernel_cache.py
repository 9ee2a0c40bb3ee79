"""The module-level fused kernels, kept in numba's disk cache.

Until issue 13 each motion set compiled its own closure kernel in every process. The
module-level kernels (the common motion sets specialised, the others taking the flags at
run time) are kept in numba's disk cache; these tests check that no motion's value depends
on which other motions were asked for or on threading, and that a second process loads the
compiled kernels from the disk cache instead of compiling them. (That they equal the old
closure kernels bit for bit was tested in sessions 4 and 5; the closures now live only in git
history, commit 028d990, so the comparison is `benchmarks/first_call.py`'s, not a test's: a
test must not need a checkout's history. The compiled kernels are tested against the
independent numpy reference kernels in test_decompose.py and test_hostile.py.)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fabric.kinematics import fused
from fabric.synthetic import random_contacts

NAMES = ("normal", "arm_p", "arm_q", "velocity_p", "spin_p", "velocity_q", "spin_q", "radius_p", "radius_q")


def _flat_inputs(planar, dtype="float64", n_contact=3000):
    ds = random_contacts(2, n_contact, planar=planar, seed=7, dtype=dtype)
    n = 2 * n_contact
    return {k: np.ascontiguousarray(ds[k].values.reshape((n,) + ds[k].shape[2:])) for k in NAMES}


def _motions(planar):
    return [m for m in fused.OUTPUTS if not (planar and m == "twisting")]


def _bits(a):
    """The raw bits of a float array, so that equality is bit for bit (NaN included)."""
    return a.view(np.uint64 if a.dtype == np.float64 else np.uint32)


def test_the_common_motion_sets_have_kernels_of_their_own():
    runtime = fused.kernel(3, np.float64)
    chosen = {m: fused.kernel(3, np.float64, fused.flags_of(m, 3)) for m in fused.SPECIALISED}
    assert len({id(k) for k in chosen.values()} | {id(runtime)}) == len(fused.SPECIALISED) + 1
    assert fused.kernel(3, np.float64, fused.flags_of(["rigid_spin"], 3)) is runtime
    # in the plane the full set has no twisting: its flag is ignored
    assert fused.kernel(2, np.float64, fused.flags_of(fused.OUTPUTS, 2)) is fused.kernel(
        2, np.float64, (True,) * len(fused.OUTPUTS))


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_each_motion_does_not_depend_on_the_others_asked_for(planar, dtype, monkeypatch):
    """Every motion alone, and a few sets, equal the all-motions pass bit for bit, threaded or not."""
    monkeypatch.setattr(fused, "MIN_PER_THREAD", 1000)  # split these 6000 contacts between threads
    inputs = _flat_inputs(planar, dtype)
    motions = _motions(planar)
    full, _ = fused.decompose_spheres(inputs, motions, parallel=False, dtype=dtype)
    subsets = [[m] for m in motions] + [["rolling_3", "sliding"], ["rigid_spin", "rolling_2"]]
    for subset in subsets:
        for parallel in (False, True):
            got, _ = fused.decompose_spheres({k: inputs[k] for k in NAMES}, subset, parallel=parallel, dtype=dtype)
            assert set(got) == set(subset)
            for name in subset:
                assert got[name].dtype == np.dtype(dtype)
                np.testing.assert_array_equal(_bits(got[name]), _bits(full[name]), err_msg=f"{name} in {subset}")


def test_one_version_serves_every_motion_set_and_input_layout():
    """Contiguous inputs, dummies (inputs a motion set does not need) and read-only
    arrays all go to the one compiled version per dimension and dtype."""
    inputs = _flat_inputs(False)
    for value in inputs.values():
        value.flags.writeable = False
    radii = ("radius_p", "radius_q")
    for subset, left_out in ((["sliding"], radii), (["twisting"], radii + ("arm_p", "arm_q")), (list(fused.OUTPUTS), ())):
        got, _ = fused.decompose_spheres({k: v for k, v in inputs.items() if k not in left_out}, subset, parallel=False)
        assert set(got) == set(subset)
    dispatcher = fused.kernel(3, np.dtype(np.float64))
    assert len(dispatcher.signatures) == 1


CHILD = """
import json, numpy as np
from fabric.kinematics import fused
kernels = [fused.kernel(2, np.dtype(np.float32)), fused.kernel(2, np.dtype(np.float32), fused.flags_of(["sliding"], 2))]
print(json.dumps({"hits": sum(sum(k.stats.cache_hits.values()) for k in kernels),
                  "misses": sum(sum(k.stats.cache_misses.values()) for k in kernels),
                  "path": kernels[0].stats.cache_path}))
"""


def test_a_second_process_loads_the_kernel_from_the_disk_cache(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))

    def run():
        out = subprocess.run([sys.executable, "-c", CHILD], env=env, check=True, capture_output=True, text=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    first = run()
    assert (first["hits"], first["misses"]) == (0, 2)  # an empty cache: compiled, and saved
    assert Path(first["path"]).is_relative_to(tmp_path)
    assert len(list(Path(first["path"]).glob("fused._loop_2d-*.nbi"))) == 1
    assert len(list(Path(first["path"]).glob("fused._specialise_2d.locals.loop_2d-*.nbi"))) == 1
    second = run()
    assert (second["hits"], second["misses"]) == (2, 0)  # loaded, not compiled
