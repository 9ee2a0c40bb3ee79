"""CPU time of Type 3 rolling by geometry: spheres, given curvature tensors, particle shapes.

Run: ``python benchmarks/shapes.py [--snapshots 20] [--contacts 20000]``. On
``fabric.synthetic.random_contacts`` (random touching pairs), ``fabric.decompose(ds,
motions=["rolling_3"])`` with the spheres' radii (numba and numpy backends), with curvature
tensors given (``curvature_p``, ``curvature_q``: the numpy path), and from particle shapes
(ellipsoids with semi-axes R x (1, 0.7, 0.5), and superquadrics with blockiness 4, 3, at
random orientations: the curvature tensors computed at the contact points, then the same
path). Best of three, CPU time (``time.process_time``: the machine is shared), per
contact-snapshot. Prints a table; writes nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import fabric


def cases(n_time: int, n_contact: int) -> dict:
    ds = fabric.synthetic.random_contacts(n_time, n_contact, seed=1)
    radii = np.concatenate([ds["radius_p"].values, ds["radius_q"].values], axis=1)  # particles 0 .. 2n-1
    q = np.random.default_rng(0).normal(size=(n_time, 2 * n_contact, 4))
    ellipsoids = ds.assign_coords(particle=np.arange(2 * n_contact), quaternion=list("wxyz"),
                                  exponent=["n1", "n2"]).assign(
        semi_axes=(("time", "particle", "i"), radii[..., None] * np.array([1.0, 0.7, 0.5])),
        orientation=(("time", "particle", "quaternion"), q / np.linalg.norm(q, axis=-1, keepdims=True)))
    superquadrics = ellipsoids.assign(blockiness=(("particle", "exponent"), np.tile([4.0, 3.0], (2 * n_contact, 1))))
    given = ds.drop_vars(["radius_p", "radius_q"]).assign(fabric.shapes.contact_curvatures(ellipsoids))
    return {"spheres, numba": (ds, {}), "spheres, numpy": (ds, {"backend": "numpy"}),
            "curvature tensors given": (given, {}), "ellipsoids (shapes)": (ellipsoids, {}),
            "superquadrics (shapes)": (superquadrics, {})}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--snapshots", type=int, default=20)
    parser.add_argument("--contacts", type=int, default=20000)
    args = parser.parse_args()
    cells = args.snapshots * args.contacts
    print(f"| rolling_3 from | CPU s ({cells:.1e} contact-snapshots) | ns per contact-snapshot |\n|---|---|---|")
    for name, (ds, kw) in cases(args.snapshots, args.contacts).items():
        fabric.decompose(ds.isel(time=slice(0, 1)), motions=["rolling_3"], **kw)  # (compiles, imports)
        best = np.inf
        for _ in range(3):
            start = time.process_time()
            fabric.decompose(ds, motions=["rolling_3"], **kw)
            best = min(best, time.process_time() - start)
        print(f"| {name} | {best:.2f} | {best / cells * 1e9:.0f} |")


if __name__ == "__main__":
    main()
