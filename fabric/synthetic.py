"""Synthetic contact datasets that follow the data contract.

For tests, benchmarks and trying the API without simulation output: random sphere
(disk) pairs in contact, with random motions. Not physics: real histories come from
the readers in ``fabric.io``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import DTypeLike
import xarray as xr

from .schema import COMPONENTS_2D, COMPONENTS_3D, VARIABLES


def random_contacts(
    n_time: int = 4,
    n_contact: int = 100,
    *,
    planar: bool = False,
    seed: int = 0,
    max_radius_ratio: float = 10.0,
    overlap_fraction: float = 0.0,
    dtype: DTypeLike = "float64",
) -> xr.Dataset:
    """Random touching spheres (disks) with centre reference points and random motions.

    Parameters
    ----------
    n_time, n_contact : int
        Snapshots and contacts.
    planar : bool
        2D scene (``i = x, y``, scalar spins).
    seed : int
        Seed of ``numpy.random.default_rng``.
    max_radius_ratio : float
        Radii are log-uniform in ``[1, max_radius_ratio]`` mm.
    overlap_fraction : float
        Overlap as a fraction of the smaller radius; adds an ``overlap`` variable and
        puts the contact point at the ratio point when positive.
    dtype : dtype
        Floating dtype of every variable.
    """
    rng = np.random.default_rng(seed)
    d = 2 if planar else 3
    shape = (n_time, n_contact)
    normal = rng.normal(size=shape + (d,))
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    radius_p = 1e-3 * np.exp(rng.uniform(0, np.log(max_radius_ratio), shape))
    radius_q = 1e-3 * np.exp(rng.uniform(0, np.log(max_radius_ratio), shape))
    overlap = overlap_fraction * np.minimum(radius_p, radius_q)
    shrink = 1.0 - overlap / (radius_p + radius_q)
    arm_p = (radius_p * shrink)[..., None] * normal
    arm_q = -(radius_q * shrink)[..., None] * normal
    spin_shape = shape if planar else shape + (3,)
    scale = 1e-3  # m s-1
    data = {
        "normal": normal,
        "arm_p": arm_p,
        "arm_q": arm_q,
        "velocity_p": scale * rng.normal(size=shape + (d,)),
        "velocity_q": scale * rng.normal(size=shape + (d,)),
        "spin_p": scale / 1e-3 * rng.normal(size=spin_shape),
        "spin_q": scale / 1e-3 * rng.normal(size=spin_shape),
        "radius_p": radius_p,
        "radius_q": radius_q,
    }
    if overlap_fraction > 0:
        data["overlap"] = overlap
    variables = {}
    for name, values in data.items():
        spec = VARIABLES[name]
        variables[name] = xr.Variable(spec.dims_for(planar), values.astype(dtype), spec.attrs())
    ds = xr.Dataset(
        variables,
        coords={
            "time": ("time", np.arange(n_time, dtype=float), {"units": "s"}),
            "i": list(COMPONENTS_2D if planar else COMPONENTS_3D),
            "p": ("contact", np.arange(n_contact)),
            "q": ("contact", np.arange(n_contact) + n_contact),
        },
    )
    ds["active"] = (("time", "contact"), np.ones(shape, bool))
    return ds
