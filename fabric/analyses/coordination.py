"""Coordination numbers of a contact history: :func:`coordination_number` (Z = 2 N_c / N_p)
and :func:`mechanical_coordination_number` (rattlers excluded, Thornton 2000).

Both count the active contacts of each snapshot, are lazy on dask input and give NaN where
no particle is counted.

References
----------
Thornton, C. (2000). Numerical simulations of deviatoric shear deformation of granular
    media. Geotechnique 50(1), 43-53.
O'Hern, C. S., Silbert, L. E., Liu, A. J. & Nagel, S. R. (2003). Jamming at zero
    temperature and zero applied stress. Physical Review E 68, 011306.
"""

from __future__ import annotations

import dask
import dask.array as dsa
import numpy as np
import xarray as xr

from .common import active_mask
from .reductions import DIM, contact_apply, safe_divide
from .outputs import declared

__all__ = ["coordination_number", "mechanical_coordination_number"]


def _lazy_union_size(ds: xr.Dataset):
    p, q = ds["p"].data, ds["q"].data
    if not (isinstance(p, dsa.Array) or isinstance(q, dsa.Array)):
        return len(np.union1d(p, q))
    size = dask.delayed(lambda a, b: float(len(np.union1d(a, b))))(p, q)
    return xr.DataArray(dsa.from_delayed(size, shape=(), dtype=np.float64))


def coordination_number(ds: xr.Dataset, n_particles: int | None = None, *, dim: str = DIM) -> xr.DataArray:
    """Coordination number :math:`Z = 2 N_c / N_p` per snapshot.

    Parameters
    ----------
    ds : xarray.Dataset
        ``active`` (or ``normal``); ``N_p`` from the ``particle`` coordinate if present,
        else ``n_particles``, else the number of distinct ids in ``p`` and ``q``
        (which misses particles without any contact: pass ``n_particles``).
    n_particles : int, optional
    dim : str

    Returns
    -------
    xarray.DataArray (time), dimensionless; lazy on dask input.
    """
    if "particle" in ds.coords:
        n_p = ds.sizes["particle"]
    elif n_particles is not None:
        n_p = int(n_particles)
    else:
        n_p = _lazy_union_size(ds)
    n_c = active_mask(ds, dim).sum(dim)
    z = safe_divide(2.0 * n_c, xr.DataArray(n_p) if not isinstance(n_p, xr.DataArray) else n_p)
    attrs = {"n_particles": n_p} if isinstance(n_p, int) else {}
    return declared(z, "coordination_number", **attrs)


def _mechanical_kernel(ids, min_contacts, iterative):
    def kernel(mask, p, q):
        mask = np.asarray(mask, bool)
        t_n = mask.shape[0]
        universe = np.union1d(p, q) if ids is None else ids
        n_p = len(universe)
        p_idx, q_idx = np.searchsorted(universe, p), np.searchsorted(universe, q)
        for k, name in ((p_idx, p), (q_idx, q)):
            if len(k) and (k.max() >= n_p or not np.array_equal(universe[k], name)):
                raise ValueError("contact ids p, q are not all in the particle coordinate")
        alive_c = mask.copy()
        alive_p = np.ones((t_n, n_p), bool)
        offs = (np.arange(t_n) * n_p)[:, None]
        rows = np.arange(t_n)[:, None]
        while True:
            deg = np.bincount((offs + p_idx)[alive_c], minlength=t_n * n_p)
            deg = (deg + np.bincount((offs + q_idx)[alive_c], minlength=t_n * n_p)).reshape(t_n, n_p)
            dead = alive_p & (deg < min_contacts)
            if not dead.any():
                break
            alive_p &= ~dead
            if not iterative:
                # Thornton (2000): drop the rattlers; their contacts still count for the others.
                num = (deg * alive_p).sum(axis=1).astype(float)
                break
            alive_c &= alive_p[rows, p_idx] & alive_p[rows, q_idx]
        if iterative or not dead.any():
            num = 2.0 * alive_c.sum(axis=1)
        den = alive_p.sum(axis=1).astype(float)
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)

    return kernel


def mechanical_coordination_number(
    ds: xr.Dataset,
    min_contacts: int | None = None,
    *,
    iterative: bool = True,
    dim: str = DIM,
) -> xr.DataArray:
    """Mechanical coordination number: Z over the particles that are not rattlers.

    Parameters
    ----------
    ds : xarray.Dataset
        ``active``, the contact coordinates ``p``, ``q``; particle ids from the
        ``particle`` coordinate if present, else the ids seen in ``p`` and ``q``.
    min_contacts : int, optional
        A particle with fewer contacts is a rattler. Default 2, in 2D and 3D: the rattlers
        of Thornton (2000) for frictional assemblies, particles with no contact (N_0) or
        one (N_1), which cannot carry a load (a frictional particle can be held by two
        opposite contacts). For frictionless packings pass ``d + 1`` (3 in 2D, 4 in 3D),
        the fewest contacts that hold a frictionless particle (O'Hern et al. 2003,
        Phys. Rev. E 68, 011306, remove those iteratively). Beware: on a frictional
        packing at Z ~ 4.5 (the embedded YADE sample) the iterative d + 1 rule removes
        every particle (NaN) in most snapshots.
    iterative : bool
        True (default): remove rattlers and their contacts, recount, and repeat until
        every remaining particle has at least ``min_contacts`` contacts (a chain hanging
        off the network goes as a whole); then Z_m = 2 N_c' / N_p' over what remains.
        False: Thornton's (2000) one-step rule, Z_m = (sum of the contacts of the
        retained particles) / (number retained); with ``min_contacts=2`` this is his
        (2 C - N_1) / (N - N_0 - N_1).
    dim : str

    Returns
    -------
    xarray.DataArray (time), dimensionless; NaN where no particle remains. Lazy on dask
    input (one task per time block, the contacts of a snapshot in one chunk).
    """
    ids = np.sort(np.asarray(ds["particle"].values)) if "particle" in ds.coords else None
    m = 2 if min_contacts is None else int(min_contacts)
    kernel = _mechanical_kernel(ids, m, iterative)
    z = contact_apply(kernel, active_mask(ds, dim), [ds["p"], ds["q"]], dim=dim)
    rule = (f"rattlers (fewer than {m} contacts) removed " + ("iteratively with their contacts" if iterative
            else "once (Thornton 2000)"))
    return declared(z, "mechanical_coordination_number", rule=rule)
