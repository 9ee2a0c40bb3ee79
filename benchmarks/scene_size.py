"""A model no larger than the scene: what each economy saves, in time and memory.

Run: ``python benchmarks/scene_size.py``. Measured side by side in one run, each the best
of a few calls of ``fabric.decompose`` on the same scene (peak memory from tracemalloc,
which sees numpy's allocations: the inputs are excluded, the outputs and temporaries
counted):

* a 2D scene with the 2D kernels, against the same scene embedded in 3D (z = 0);
* spheres from their radii, against the same spheres as general curvature tensors;
* only the motions asked for (``motions=["sliding"]``), against all of them;
* float32 kept as float32, against the same data in float64.
"""

from __future__ import annotations

import sys
import tracemalloc
from pathlib import Path

import xarray as xr

import fabric
from fabric.kinematics.matrices import sphere_curvature
from fabric.synthetic import random_contacts

sys.path.insert(0, str(Path(__file__).parent))
from _bandwidth import best_time  # noqa: E402


def embed_in_3d(ds2):
    """The same planar scene as a 3D dataset with z = 0 and spins about z."""
    out = {}
    for name, var in ds2.data_vars.items():
        if "i" in var.dims:
            out[name] = var.pad(i=(0, 1), constant_values=0.0)
        elif name.startswith("spin"):
            zero = xr.zeros_like(var)
            out[name] = xr.concat([zero, zero, var], dim="i").transpose("time", "contact", "i")
        else:
            out[name] = var
    return xr.Dataset(out).assign_coords(i=["x", "y", "z"])


def as_curvature(ds):
    n = ds["normal"].values
    return ds.drop_vars(["radius_p", "radius_q"]).assign(
        curvature_p=(("time", "contact", "i", "j"), sphere_curvature(n, ds["radius_p"].values)),
        curvature_q=(("time", "contact", "i", "j"), sphere_curvature(n, ds["radius_q"].values)),
    )


def measure(ds, **kwargs):
    fabric.decompose(ds, **kwargs)  # compile outside the measurement
    seconds = best_time(lambda: fabric.decompose(ds, **kwargs), repeats=3)
    tracemalloc.start()
    fabric.decompose(ds, **kwargs)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return seconds, peak


def main(n_contact=1_000_000):
    ds3 = random_contacts(1, n_contact, seed=1)
    ds2 = random_contacts(1, n_contact, planar=True, seed=1)
    small = random_contacts(1, 200_000, seed=2)
    cases = [
        ("2D scene, 2D kernels", ds2, {}, "same scene embedded in 3D", embed_in_3d(ds2), {"motions": [m for m in fabric.ALL_MOTIONS if m != "twisting"]}),
        ("spheres from radii (numba)", small, {"motions": ["rolling_3"]}, "curvature tensors (numpy)", as_curvature(small), {"motions": ["rolling_3"]}),
        ("spheres from radii (numpy)", small, {"motions": ["rolling_3"], "engine": "numpy"}, "curvature tensors (numpy)", as_curvature(small), {"motions": ["rolling_3"]}),
        ("motions=['sliding']", ds3, {"motions": ["sliding"]}, "all nine motions", ds3, {}),
        ("float32 kept", ds3.map(lambda a: a.astype("float32") if a.dtype.kind == "f" else a), {}, "float64", ds3, {}),
    ]
    # One pass of everything first: the first allocations of a fresh process page memory in
    # from the host (slow on a VM) and would otherwise penalise whichever case runs first.
    for _, ds_a, kw_a, _, ds_b, kw_b in cases:
        fabric.decompose(ds_a, **kw_a)
        fabric.decompose(ds_b, **kw_b)
    print(f"{'lean':32s} {'ms':>8s} {'MB':>8s}   {'against':28s} {'ms':>8s} {'MB':>8s}   time saved  memory saved")
    for name_a, ds_a, kw_a, name_b, ds_b, kw_b in cases:
        ta, ma = measure(ds_a, **kw_a)
        tb, mb = measure(ds_b, **kw_b)
        print(f"{name_a:32s} {1e3 * ta:8.1f} {ma / 1e6:8.1f}   {name_b:28s} {1e3 * tb:8.1f} {mb / 1e6:8.1f}"
              f"   {1 - ta / tb:9.0%}  {1 - ma / mb:11.0%}")


if __name__ == "__main__":
    main()
