"""Increments over snapshot intervals: from the configurations, or from the integrated rates.

Two kinds of increment of a contact's motions over an interval between snapshots:

``"rates"``
    The trapezoid integral of the sampled rates (``fabric.decompose``'s output). It
    depends on how the rates varied inside the interval: it holds up to a stride of about
    4 steps (``fabric.cautions``).
``"configuration"``
    Read from the two configurations of a contact that persists (the same (p, q) active
    at both ends): Type 1 rolling and twisting from the particles' orientations, Type 3
    rolling and sliding from the distances the contact point travelled over each surface
    (:mod:`fabric.kinematics.increments`, which states the derivation). Needs
    ``orientation`` (``fabric.schema.PARTICLES_OPTIONAL``), spheres (``radius_p``,
    ``radius_q``) and 3D; does not depend on the stride.

:func:`increment_kind` is the one reading of ``increments=`` for every analysis:
``True`` means configuration increments where the data has orientations (and the rolling
asked for is one they give: not Type 2), integrated rates otherwise.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..contacts import particle_index
from ..errors import ContractError
from ..kinematics.increments import INCREMENTS
from ..kinematics.increments import configuration_increments as increments_kernel
from ..kinematics.radii import contact_radii
from .common import active_mask, interval_active, interval_coords, interval_ends, require
from .outputs import declared

__all__ = ["configuration_increments", "increment_kind", "KINDS"]

#: The kinds of increment (``increments=``), besides ``False`` (rates, no increments).
KINDS = ("configuration", "rates")

_NEEDS = ["orientation", "normal", "radius_p", "radius_q"]
def increment_kind(out: xr.Dataset, increments: bool | str, rolling: str = "rolling_3") -> str | None:
    """Which increments ``increments=`` asks for on ``out``: None (rates, no increments),
    ``"configuration"`` or ``"rates"``.

    Parameters
    ----------
    out : xarray.Dataset
        The contact history.
    increments : bool or {"configuration", "rates"}
        False: none; True: ``"configuration"`` where ``out`` has ``orientation``, is 3D and
        ``rolling`` is not ``"rolling_2"`` (configurations give no Type 2 rolling),
        ``"rates"`` otherwise; a kind by name is taken as it is.
    rolling : str
        The rolling measure the caller compares.

    Raises
    ------
    ValueError
        For another value, or ``"configuration"`` with ``rolling="rolling_2"``.
    """
    if increments is False or increments is None:
        return None
    if increments is True:
        three_d = "i" not in out.dims or out.sizes["i"] == 3
        usable = "orientation" in out and three_d and rolling != "rolling_2"
        return "configuration" if usable else "rates"
    if increments not in KINDS:
        raise ValueError(f"increments must be False, True, 'configuration' or 'rates', not {increments!r}")
    if increments == "configuration" and rolling == "rolling_2":
        raise ValueError("configuration increments give Type 1 and Type 3 rolling, not Type 2: use "
                         "increments='rates' for rolling='rolling_2'")
    return increments


def _at(orientation: xr.DataArray, index: xr.DataArray) -> xr.DataArray:
    return orientation.isel(particle=index).transpose("time", "contact", "quaternion")


def configuration_increments(out: xr.Dataset) -> xr.Dataset:
    """Finite increments of the persisting contacts over each snapshot interval, from the configurations.

    Parameters
    ----------
    out : xarray.Dataset
        A 3D contact history (the input or the output of :func:`fabric.decompose`) with
        ``orientation`` (time, particle, quaternion), ``normal``, ``radius_p``,
        ``radius_q`` (``overlap`` optional: the radii are then those of the spheres
        touching at the contact point, :func:`fabric.kinematics.radii.contact_radii`,
        averaged over the two ends, as ``decompose`` takes them for Type 3 rolling) and
        contact coordinates ``p``, ``q``.

    Returns
    -------
    xarray.Dataset
        ``rolling_1_increment`` (time, contact, i) [rad], ``twisting_increment`` (time, contact)
        [rad], ``rolling_3_increment`` (time, contact, i) [m], ``sliding_increment`` (time,
        contact, i) [m] (named apart from the rates they integrate) over each
        interval (Kuhn and Bagi 2005, eq. 33, 34, 44, 45, finite:
        :mod:`fabric.kinematics.increments`); ``time`` the interval's midpoint, with
        ``time_start``, ``time_end``; NaN where the contact is not active at both ends,
        and for contacts with walls. Lazy on dask input.

    Raises
    ------
    MissingVariable
        Without the variables above.
    ContractError
        In 2D, or with fewer than two snapshots.
    """
    require(out, _NEEDS, "configuration increments")
    if out.sizes.get("i", 3) != 3:
        raise ContractError("configuration increments are built in 3D only (2D scenes have no orientation "
                            "quaternion)")
    if "time" not in out.dims or out.sizes["time"] < 2:
        raise ContractError("configuration increments need at least two snapshots along 'time'")
    wall = out["q_is_wall"] if "q_is_wall" in out.coords else None
    q_ids = out["q"] if wall is None else out["q"].where(~wall, out["p"])  # a wall's increments are NaN
    index_p, index_q = particle_index(out, out["p"]), particle_index(out, q_ids)
    radius_p, radius_q = out["radius_p"], out["radius_q"]
    if wall is not None:
        radius_q = radius_q.where(~wall, np.inf)
    if "overlap" in out:
        radius_p, radius_q = contact_radii(radius_p, radius_q, out["overlap"])  # arithmetic: lazy stays lazy
    starts, ends = zip(*(interval_ends(a) for a in (_at(out["orientation"], index_p), _at(out["orientation"], index_q),
                                            out["normal"].transpose(..., "i"), radius_p, radius_q)))
    radius_p, radius_q = (0.5 * (s + e) for s, e in zip(starts[3:], ends[3:]))

    def kernel(qp0, qq0, n0, qp1, qq1, n1, a, b):
        result = increments_kernel(qp0, qq0, n0, qp1, qq1, n1, a, b)
        return tuple(result[name] for name in INCREMENTS)

    core = [["quaternion"], ["quaternion"], ["i"]]
    results = xr.apply_ufunc(
        kernel, *starts[:3], *ends[:3], radius_p, radius_q,
        input_core_dims=[*core, *core, [], []],
        output_core_dims=[[] if name == "twisting" else ["i"] for name in INCREMENTS],
        dask="parallelized", output_dtypes=[float] * len(INCREMENTS),
    )
    persists = interval_active(active_mask(out))
    coords = interval_coords(out["time"])
    data = {}
    for name, value in zip(INCREMENTS, results):
        data[f"{name}_increment"] = declared(value.assign_coords(coords).where(persists), f"{name}_increment",
                                             increments="configuration (fabric.kinematics.increments)")
    return xr.Dataset(data)
