"""What the contract's value check costs ``fabric.decompose`` (issue 12).

Run: ``python benchmarks/checks.py [--contacts N] [--repeat R]``. On one synthetic
dataset (``fabric.synthetic.random_contacts``, 5 snapshots, float64, with ``active`` and
``overlap``), in one process, taking turns: ``fabric.checks.check_values`` alone on the
inputs ``decompose`` hands it (on as many threads as it), the numba kernel alone (``decompose_spheres``, all motions),
and ``fabric.decompose`` (structure check, value check, kernel, labelled outputs). Medians
of ``--repeat`` turns; the ratios are what matters (the machine may be shared).

Writes ``benchmarks/results/checks.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numba
import numpy as np

import fabric
from fabric.checks import check_values
from fabric.kinematics.fused import decompose_spheres
from fabric.synthetic import random_contacts

HERE = Path(__file__).parent
NAMES = ["arm_p", "arm_q", "normal", "overlap", "radius_p", "radius_q", "spin_p", "spin_q", "velocity_p", "velocity_q"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--contacts", type=int, default=400_000, help="contacts a snapshot (5 snapshots)")
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    ds = random_contacts(5, args.contacts, seed=1, overlap_fraction=0.05)
    inputs = {n: np.ascontiguousarray(ds[n].values) for n in NAMES}
    active = ds["active"].values
    kernel_inputs = {k: v for k, v in inputs.items() if k != "overlap"}
    runs = {
        "check_values": lambda: check_values(inputs, active=active, effective_radii=True,
                                             threads=numba.config.NUMBA_NUM_THREADS),
        "kernel alone": lambda: decompose_spheres(kernel_inputs, fabric.ALL_MOTIONS),
        "fabric.decompose": lambda: fabric.decompose(ds, backend="numba"),
    }
    for run in runs.values():  # compile, page in
        run()
    times = {k: [] for k in runs}
    for _ in range(args.repeat):
        for name, run in runs.items():
            t = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - t)
    median = {k: float(np.median(v)) for k, v in times.items()}
    n = 5 * args.contacts
    lines = [
        "# The contract's value check in `fabric.decompose`",
        "",
        f"`python benchmarks/checks.py --contacts {args.contacts} --repeat {args.repeat}` "
        f"({n:.2g} contact-snapshots, float64, all motions, numba engine; {platform.processor() or platform.machine()}, "
        "a machine shared with other jobs: the ratios, measured in turns in one run, are what to read).",
        "",
        "| run | median s | M contacts/s | of decompose |",
        "|---|---|---|---|",
    ]
    for name, t in median.items():
        lines.append(f"| {name} | {t:.3f} | {n / t / 1e6:.1f} | {t / median['fabric.decompose']:.2f} |")
    lines += ["", f"The check is {median['check_values'] / median['kernel alone']:.2f}x the kernel's time "
              f"and {median['check_values'] / median['fabric.decompose']:.0%} of decompose's "
              f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the end of the run)."]
    text = "\n".join(lines) + "\n"
    (HERE / "results" / "checks.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
