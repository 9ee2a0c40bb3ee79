"""Throughput of the full decomposition against the machine's streaming bound.

Run: ``python benchmarks/decompose.py [--contacts 2000000]``. Everything is measured in
this one process, side by side, since the machines are shared and noisy; the paths are
called in turn (best of each over ``--rounds`` rounds), so that a burst of load from
other processes hits all of them alike:

* the streaming bound: bytes each contact must read (23 float64 inputs: normal, two
  arms, two velocities, two spins, two radii) and write (23 float64 outputs: every
  motion) divided by the all-core copy bandwidth;
* a trivial kernel with the same 18 memory streams (7 vectors and 2 scalars in and out):
  the ceiling that many concurrent streams leave, below the two-stream copy;
* the fused numba kernel alone (outputs already paged in), without and with the value
  screen ``decompose`` asks of it (``fabric.kinematics.fused``, "Checks": inf, radii,
  unit normals, NaN in active contacts);
* ``fabric.decompose`` end to end on a numpy-backed dataset (fresh outputs each call),
  and the same with the exact value pass first (``fabric.checks.check_values`` over the
  inputs, then the kernel: the path before session 7, which 2D still takes);
* ``fabric.decompose`` on a dask-chunked dataset (threaded scheduler): the motions
  computed to numpy (dask then copies the chunks into whole arrays), the same with the
  exact value pass first, the whole dataset computed (inputs too, as before session 4),
  and a streaming reduction of every motion (``.sum()``: no whole array is built);
* the numpy reference kernels (``backend="numpy"``);
* the matrix form: the [A(.)] blocks built per contact and applied with einsum.

Writes ``benchmarks/results/decompose.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import dask
import numba
import numpy as np

import fabric
from fabric.kinematics import fused, matrices
from fabric.synthetic import random_contacts

from _bandwidth import best_time, copy_bandwidth, same_streams
from _timing import interleaved_best

INPUTS = ("normal", "arm_p", "arm_q", "velocity_p", "spin_p", "velocity_q", "spin_q", "radius_p", "radius_q")
BYTES_PER_CONTACT = (7 * 3 + 2) * 8 + (7 * 3 + 2) * 8  # read + write, float64


def matrix_form(ds):
    """Every motion by the matrix form: build the blocks, stack, apply with einsum."""
    v = {k: ds[k].values for k in INPUTS}
    n = v["normal"]
    kp = matrices.sphere_curvature(n, v["radius_p"])
    kq = matrices.sphere_curvature(n, v["radius_q"])
    a = np.concatenate(
        [
            matrices.rigid_matrix(v["arm_p"], v["arm_q"]),
            matrices.deformation_matrix(v["arm_p"], v["arm_q"]),
            matrices.rolling_1_matrix(n),
            matrices.twisting_matrix(n),
            matrices.rolling_2_matrix(v["arm_p"], v["arm_q"]),
            matrices.rolling_3_matrix(v["arm_p"], v["arm_q"], n, kp, kq),
        ],
        axis=-2,
    )
    m = matrices.motion_vector(v["velocity_p"], v["spin_p"], v["velocity_q"], v["spin_q"])
    return np.einsum("...ij,...j->...i", a, m)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--contacts", type=int, default=2_000_000)
    parser.add_argument("--chunk", type=int, default=500_000, help="contacts per dask chunk")
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args(argv)
    n = args.contacts
    n_time = 10
    ds = random_contacts(n_time, n // n_time, seed=0)
    motions = list(fabric.ALL_MOTIONS)
    results = {"contacts": n, "cores": os.cpu_count(), "machine": platform.processor() or platform.machine(),
               "load_average_before": os.getloadavg()}

    bandwidth = copy_bandwidth()
    bound = bandwidth / BYTES_PER_CONTACT
    results["copy_bandwidth_GBps"] = bandwidth / 1e9
    results["bytes_per_contact"] = BYTES_PER_CONTACT
    results["bound_contacts_per_s"] = bound

    flat = {k: np.ascontiguousarray(ds[k].values.reshape((n,) + ds[k].shape[2:])) for k in INPUTS}
    flags = fused.flags_of(fused.OUTPUTS, 3)
    kernel = fused.kernel(3, np.dtype(np.float64), flags)
    outs = [np.zeros((n,) if name in ("normal_deformation", "twisting") else (n, 3)) for name in fused.OUTPUTS]
    ordered = [flat[k] for k in INPUTS]
    no_mask = np.zeros(n, bool)
    active = np.ascontiguousarray(ds["active"].values.reshape(n))
    threads = numba.config.NUMBA_NUM_THREADS
    chunked = ds.chunk({"time": 1, "contact": min(args.chunk, n // n_time)})

    def exact_pass_first(func):
        """``func`` with the 3D loop's screen off: the exact pass runs first in every chunk."""
        def call():
            screened, fused.SCREENED = fused.SCREENED, ()
            try:
                return func()
            finally:
                fused.SCREENED = screened
        return call

    with dask.config.set(scheduler="threads"):
        paths = {
            "same 18 streams, trivial kernel": same_streams(ordered, outs),
            "fused kernel (outputs paged in)": lambda: fused.run(
                kernel, ordered, no_mask, np.inf, False, flags, outs, threads),
            "fused kernel + value checks": lambda: fused.run(
                kernel, ordered, active, 1e-6, False, flags, outs, threads),
            "decompose, numpy-backed": lambda: fabric.decompose(ds, motions),
            "decompose, numpy, exact pass first": exact_pass_first(lambda: fabric.decompose(ds, motions)),
            "decompose, dask, motions computed": lambda: fabric.decompose(chunked, motions)[motions].compute(),
            "decompose, dask, exact pass first": exact_pass_first(
                lambda: fabric.decompose(chunked, motions)[motions].compute()),
            "decompose, dask, dataset computed": lambda: fabric.decompose(chunked, motions).compute(),
            "decompose, dask, sum of each motion": lambda: fabric.decompose(chunked, motions)[motions].sum().compute(),
        }
        best = interleaved_best(paths, args.rounds)
    rate = {k: n / v for k, v in best.items()}

    # The slow paths on a sample (their throughput does not depend on the size).
    sample = ds.isel(time=slice(0, 1), contact=slice(0, min(n // n_time, 200_000)))
    n_sample = sample.sizes["contact"]
    rate["decompose, numpy reference"] = n_sample / best_time(
        lambda: fabric.decompose(sample, motions, backend="numpy"), repeats=2
    )
    rate["matrix form (einsum)"] = n_sample / best_time(lambda: matrix_form(sample), repeats=1)
    results["load_average_after"] = os.getloadavg()

    results["contacts_per_s"] = rate
    results["fraction_of_bound"] = {k: v / bound for k, v in rate.items()}
    results["fraction_of_same_stream_ceiling"] = {
        k: v / rate["same 18 streams, trivial kernel"] for k, v in rate.items()}
    results["speedup_vs_matrix_form"] = {k: v / rate["matrix form (einsum)"] for k, v in rate.items()}
    print(f"copy bandwidth (all cores): {bandwidth / 1e9:.1f} GB/s; {BYTES_PER_CONTACT} B per contact; "
          f"streaming bound {bound / 1e6:.1f} M contacts/s; load average {results['load_average_before']}")
    ceiling = rate["same 18 streams, trivial kernel"]
    print(f"{'path':40s} {'M contacts/s':>12s} {'of bound':>9s} {'of ceiling':>10s} {'x matrix':>9s}")
    for k, v in rate.items():
        print(f"{k:40s} {v / 1e6:12.2f} {v / bound:9.1%} {v / ceiling:10.1%} {v / rate['matrix form (einsum)']:9.1f}")
    out = Path(__file__).parent / "results" / "decompose.json"
    results["date"] = time.strftime("%Y-%m-%d %H:%M")
    out.write_text(json.dumps(results, indent=2))
    return results


if __name__ == "__main__":
    main()
