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
    ``orientation`` (2D: ``angle``; ``fabric.schema.PARTICLES_OPTIONAL``) and spheres or
    disks (``radius_p``, ``radius_q``), or flat walls (``radius_q = inf``, with the wall's
    velocity and the contact point); does not depend on the stride.

:func:`increment_kind` is the one reading of ``increments=`` for every analysis:
``True`` means configuration increments where the data has orientations or angles (and the rolling
asked for is one they give: not Type 2), integrated rates otherwise.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..contacts import contact_indices, contact_point_of, nearest_image, wall_flags
from ..errors import ContractError
from ..kinematics.increments import INCREMENTS
from ..kinematics.increments import configuration_increments as increments_kernel
from ..kinematics.radii import contact_radii
from .common import active_mask, interval_active, interval_coords, interval_ends, require
from .outputs import declared

__all__ = ["configuration_increments", "increment_kind", "KINDS"]

#: The kinds of increment (``increments=``), besides ``False`` (rates, no increments).
KINDS = ("configuration", "rates")

_NEEDS = ["normal", "radius_p", "radius_q"]
def increment_kind(out: xr.Dataset, increments: bool | str, rolling: str = "rolling_3") -> str | None:
    """Which increments ``increments=`` asks for on ``out``: None (rates, no increments),
    ``"configuration"`` or ``"rates"``.

    Parameters
    ----------
    out : xarray.Dataset
        The contact history.
    increments : bool or {"configuration", "rates"}
        False: none; True: ``"configuration"`` where ``out`` has ``orientation`` (2D:
        ``angle``) and ``rolling`` is not ``"rolling_2"`` (configurations give no Type 2 rolling),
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
        planar = "i" in out.dims and out.sizes["i"] == 2
        usable = ("angle" if planar else "orientation") in out and rolling != "rolling_2"
        return "configuration" if usable else "rates"
    if increments not in KINDS:
        raise ValueError(f"increments must be False, True, 'configuration' or 'rates', not {increments!r}")
    if increments == "configuration" and rolling == "rolling_2":
        raise ValueError("configuration increments give Type 1 and Type 3 rolling, not Type 2: use "
                         "increments='rates' for rolling='rolling_2'")
    return increments


def variables_read(out: xr.Dataset) -> set[str]:
    """The variables :func:`configuration_increments` may read of ``out``: the particles'
    ``orientation`` (2D: ``angle``), the radii and ``overlap`` (besides ``normal`` and
    ``active``), and on wall contacts (``q_is_wall``) the wall's ``wall_velocity`` and
    ``wall_spin``, the periodic cell and the contact point (``contact_point``, or what
    :func:`fabric.contacts.contact_point` makes it of)."""
    reads = {"orientation", "angle", "radius_p", "radius_q", "overlap"}
    if "q_is_wall" in out.coords:
        reads |= {"wall_velocity", "wall_spin", "contact_point", "cell", "periodic"}
        if "contact_point" not in out:
            reads |= {"position", "arm_p", "clump_position"}
    return reads


def _at(orientation: xr.DataArray, index: xr.DataArray) -> xr.DataArray:
    return orientation.isel(particle=index).transpose("time", "contact", ...)


def _wall_orientation(orientation: xr.DataArray, out: xr.Dataset, wall: xr.DataArray) -> xr.DataArray:
    """``orientation`` (q's, per contact) with a wall's own where q is one: the identity (2D:
    angle 0) for a wall that does not turn (``wall_spin`` zero or absent), NaN for one that
    does (the data holds no wall orientation)."""
    still = xr.DataArray([1.0, 0.0, 0.0, 0.0], dims="quaternion") if "quaternion" in orientation.dims else 0.0
    if "wall_spin" in out:
        spin = out["wall_spin"]
        turning = (spin != 0).any("i") if "i" in spin.dims else spin != 0
        still = xr.where(turning, np.nan, still)
    return xr.where(wall, still, orientation)


def _wall_travel(out: xr.Dataset, wall: xr.DataArray) -> xr.DataArray | None:
    """The contact point's displacement relative to the wall over each interval [m] (lab
    frame), on the wall contacts; None without a contact point or the wall's velocity.

    ``(c1 - c0) - (v_w0 + v_w1) dt / 2``: the wall's displacement from its velocity (exact for
    a wall at constant velocity; LIGGGHTS gives no material point of a mesh). The contact
    point ``c`` is ``contact_point``, or p's reference point plus ``arm_p``
    (:func:`fabric.contacts.contact_point`). In periodic directions the displacement is taken to the
    nearest image (a particle wrapped into the cell between the snapshots).
    """
    point = contact_point_of(out) if "wall_velocity" in out else None
    if point is None:
        return None
    (c0, c1), (v0, v1) = interval_ends(point.where(wall)), interval_ends(out["wall_velocity"].where(wall))
    t0, t1 = interval_ends(out["time"].astype(float))
    travel = (c1 - c0) - 0.5 * (v0 + v1) * (t1 - t0)
    if "cell" in out and "periodic" in out and bool(np.any(out["periodic"].values)):
        # minimum image in the periodic directions: k = round(H^-1 travel), travel - H k
        travel = nearest_image(travel, interval_ends(out["cell"])[1], out["periodic"])
    return travel.transpose("time", "contact", "i")


def configuration_increments(out: xr.Dataset) -> xr.Dataset:
    """Finite increments of the persisting contacts over each snapshot interval, from the configurations.

    Parameters
    ----------
    out : xarray.Dataset
        A contact history (the input or the output of :func:`fabric.decompose`) with
        ``orientation`` (time, particle, quaternion) in 3D or ``angle`` (time, particle) in
        2D, ``normal``, ``radius_p``, ``radius_q`` (``overlap`` optional: the radii are
        then those of the spheres touching at the contact point,
        :func:`fabric.kinematics.radii.contact_radii`, averaged over the two ends, as
        ``decompose`` takes them for Type 3 rolling) and contact coordinates ``p``, ``q``.
        Contacts with flat walls (``q_is_wall``) need ``wall_velocity`` and the contact
        point (``contact_point``, or ``position`` and ``arm_p``: :func:`fabric.contacts.contact_point`); a wall that turns
        (``wall_spin`` not zero) gives NaN.

    Returns
    -------
    xarray.Dataset
        ``rolling_1_increment`` (time, contact, i) [rad] (2D: (time, contact)),
        ``twisting_increment`` (time, contact) [rad] (3D only), ``rolling_3_increment``
        (time, contact, i) [m], ``sliding_increment`` (time, contact, i) [m] (named apart
        from the rates they integrate) over each interval (Kuhn and Bagi 2005, eq. 33, 34,
        44, 45, finite: :mod:`fabric.kinematics.increments`); ``time`` the interval's
        midpoint, with ``time_start``, ``time_end``; NaN where the contact is not active at
        both ends. Lazy on dask input.

    Raises
    ------
    MissingVariable
        Without the variables above.
    ContractError
        With fewer than two snapshots.
    """
    planar = out.sizes.get("i", 3) == 2
    orientation_name = "angle" if planar else "orientation"
    require(out, [orientation_name, *_NEEDS], "configuration increments" + (" in 2D" if planar else ""))
    if "time" not in out.dims or out.sizes["time"] < 2:
        raise ContractError("configuration increments need at least two snapshots along 'time'")
    wall = wall_flags(out)  # None without wall contacts: no masking passes over q's orientations and radii then
    indices = contact_indices(out, wall)  # (a wall's q is p: its own orientation replaces p's below)
    orientation = out[orientation_name]
    at_p, at_q = _at(orientation, indices["p"]), _at(orientation, indices["q"])
    radius_p, radius_q = out["radius_p"], out["radius_q"]
    if wall is not None:
        at_q = _wall_orientation(at_q, out, wall).transpose(*at_p.dims)
        radius_q = radius_q.where(~wall, np.inf)
    if "overlap" in out:
        radius_p, radius_q = contact_radii(radius_p, radius_q, out["overlap"])  # arithmetic: lazy stays lazy
    starts, ends = zip(*(interval_ends(a) for a in (at_p, at_q, out["normal"].transpose(..., "i"), radius_p,
                                                    radius_q)))
    radius_p, radius_q = (0.5 * (s + e) for s, e in zip(starts[3:], ends[3:]))
    travel = None if wall is None else _wall_travel(out, wall)
    names = [name for name in INCREMENTS if not (planar and name == "twisting")]
    vector = {"rolling_3", "sliding"} | (set() if planar else {"rolling_1"})

    def kernel(qp0, qq0, n0, qp1, qq1, n1, a, b, *wall_travel):
        result = increments_kernel(qp0, qq0, n0, qp1, qq1, n1, a, b, wall_travel[0] if wall_travel else None)
        return tuple(result[name] for name in names)

    core = [[] if planar else ["quaternion"]] * 2 + [["i"]]
    results = xr.apply_ufunc(
        kernel, *starts[:3], *ends[:3], radius_p, radius_q, *([] if travel is None else [travel]),
        input_core_dims=[*core, *core, [], [], *([] if travel is None else [["i"]])],
        output_core_dims=[["i"] if name in vector else [] for name in names],
        dask="parallelized", output_dtypes=[float] * len(names),
    )
    persists = interval_active(active_mask(out))
    coords = interval_coords(out["time"])
    data = {}
    for name, value in zip(names, results):
        data[f"{name}_increment"] = declared(value.assign_coords(coords).where(persists), f"{name}_increment",
                                             increments="configuration (fabric.kinematics.increments)")
    return xr.Dataset(data)
