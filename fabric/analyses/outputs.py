"""The analyses' outputs: every variable they return, its dims, units, long name and reference.

What :mod:`fabric.schema` is for the data contract and the motions, this table is for the
analyses (:mod:`~fabric.analyses.rolling_sliding`, :mod:`~fabric.analyses.tensors`,
:mod:`~fabric.analyses.coefficients`, :mod:`~fabric.analyses.coordination`,
:mod:`~fabric.analyses.directions`, :mod:`~fabric.analyses.common`,
:mod:`~fabric.analyses.bands` and the one-pass summary
of :func:`fabric.pipeline.summary_dataset`): one entry per output variable, under the
function that returns it. No output is named as a contract variable, a motion or a dim
(``tests/test_outputs.py`` checks it, and that each function returns what it declares), so
an analysis merged into its input, or written beside it into one file, never shadows it.

A name with ``{rolling}`` or ``{motion}`` is a pattern: the function fills in the motion
it was given (``rolling_3_direction``). Dims are those of a 3D scene and the default call
(in 2D, ``i`` and ``j`` have two components; ``fractions(by=...)`` adds the group dim).
Units of the inputs' own (``mean_{motion}``) are given as ``None``.

The analyses take the names, units and long names from here (:func:`declared`) where
their outputs are fixed, and check against it (the test) where they depend on the call.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import xarray as xr

from ..schema import PAPER

__all__ = ["Output", "ANALYSES", "OUTPUTS", "declared", "output"]

KB = f"{PAPER}, eq. 33, 43-45"
SATAKE = "Satake (1982)"
KANATANI = "Kanatani (1984)"
RB = "Rothenburg and Bathurst (1989)"
OR = "Ouadfel and Rothenburg (2001)"
THORNTON = "Thornton (2000)"
MARDIA = "Mardia and Jupp (2000)"


@dataclass(frozen=True)
class Output:
    """One output variable of an analysis.

    Attributes
    ----------
    name : str
        The variable's name (or a pattern with ``{rolling}`` / ``{motion}``).
    dims : tuple of str
        Its dims in a 3D scene, for the default call.
    units : str or None
        CF units; None where they are the input's.
    long_name : str
        What it holds (the function may add to it: the rule, the weights).
    reference : str
        The paper and equation it follows, where there is one.
    """

    name: str
    dims: tuple[str, ...]
    units: str | None
    long_name: str
    reference: str = ""

    def names(self, motions: tuple[str, ...]) -> tuple[str, ...]:
        """The name, or for a pattern the names it takes for each of ``motions``."""
        if "{" not in self.name:
            return (self.name,)
        return tuple(self.name.format(rolling=m, motion=m) for m in motions)

    def attrs(self) -> dict[str, str]:
        """``units``, ``long_name`` and ``reference`` (where given), for ``assign_attrs``."""
        out = {"long_name": self.long_name}
        if self.units is not None:
            out = {"units": self.units, **out}
        if self.reference:
            out["reference"] = self.reference
        return out


def _o(*args: Any) -> Output:
    return Output(*args)


_T, _TC, _TIJ = ("time",), ("time", "contact"), ("time", "i", "j")

#: The output variables of each analysis, by the function that returns them.
ANALYSES: dict[str, tuple[Output, ...]] = {
    # rolling_sliding
    "classify": (_o("motion_class", _TC, "1", "predominant contact motion", KB),),
    "fractions": (_o("fraction", ("time", "motion"), "1", "fraction of contacts", KB),),
    "ratio_distribution": (_o("ratio_fraction", ("time", "ratio"), "1", "fraction of contacts by |rolling| / |sliding|"),),
    "motion_magnitudes": (
        _o("rolling_magnitude", _TC, "m s-1", "rolling rate magnitude", KB),
        _o("sliding_magnitude", _TC, "m s-1", "sliding rate magnitude", f"{PAPER}, eq. 45"),
    ),
    "characteristic_rate": (_o("characteristic_rate", _T, "m s-1", "characteristic rate c of the quiescent class"),),
    # increments (from two configurations: fabric.kinematics.increments)
    "configuration_increments": (
        _o("rolling_1_increment", _TC + ("i",), "rad",
           "Type 1 rolling over the interval (tangential relative rotation vector)", f"{PAPER}, eq. 33"),
        _o("twisting_increment", _TC, "rad", "twisting over the interval (normal relative rotation)",
           f"{PAPER}, eq. 34"),
        _o("rolling_3_increment", _TC + ("i",), "m",
           "Type 3 rolling over the interval (mean travel of the contact point over the two surfaces)",
           f"{PAPER}, eq. 44"),
        _o("sliding_increment", _TC + ("i",), "m",
           "sliding over the interval (relative tangential displacement of the material points in contact)",
           f"{PAPER}, eq. 45"),
    ),
    "orientation_groups": (_o("orientation_group", _TC, "1", "orientation bin of each contact normal"),),
    "particle_pair_groups": (_o("particle_groups", ("contact",), None, "the groups of p and q, sorted, joined by |"),),
    # tensors
    "fabric_tensor": (
        _o("fabric_normal", _TIJ, "1", "contact-normal fabric tensor <n n>", SATAKE),
        _o("fabric_branch", _TIJ, "m2", "branch-vector fabric tensor <l l>", SATAKE),
        _o("fabric_force_normal", _TIJ, "N", "normal-force fabric tensor <f_n n n>", SATAKE),
        _o("fabric_force_tangential", _TIJ, "N", "tangential-force fabric tensor <sym(f_t n)>", SATAKE),
    ),
    # coefficients
    "anisotropy_coefficients": (
        _o("a_tensor", _TIJ, "1", "contact-normal anisotropy tensor a_ij", OR),
        _o("a_l_tensor", _TIJ, "1", "branch-length anisotropy tensor a^l_ij", OR),
        _o("a_n_tensor", _TIJ, "1", "normal-force anisotropy tensor a^n_ij", OR),
        _o("a_t_tensor", _TIJ, "1", "tangential-force anisotropy tensor a^t_ij", OR),
        _o("a", _T, "1", "anisotropy coefficient a of the contact normals", OR),
        _o("a_l", _T, "1", "anisotropy coefficient a_l of the branch lengths", OR),
        _o("a_n", _T, "1", "anisotropy coefficient a_n of the normal forces", OR),
        _o("a_t", _T, "1", "anisotropy coefficient a_t of the tangential forces", OR),
        _o("theta_a", _T, "rad", "direction of the contact-normal anisotropy (from x, 2D only)", RB),
        _o("theta_l", _T, "rad", "direction of the branch-length anisotropy (from x, 2D only)", RB),
        _o("theta_n", _T, "rad", "direction of the normal-force anisotropy (from x, 2D only)", RB),
        _o("theta_t", _T, "rad", "direction of the tangential-force anisotropy (from x, 2D only)", RB),
        _o("l0", _T, "m", "mean branch length l0", OR),
        _o("f0", _T, "N", "mean normal force f0", OR),
    ),
    # coordination
    "coordination_number": (_o("coordination_number", _T, "1", "coordination number 2 N_c / N_p"),),
    "mechanical_coordination_number": (
        _o("mechanical_coordination_number", _T, "1", "mechanical coordination number (rattlers excluded)",
           THORNTON),),
    # common
    "velocity_gradient": (_o("velocity_gradient", _TIJ, "s-1", "velocity gradient dH/dt H^-1 of the cell"),),
    "effective_radius": (_o("effective_radius", _TC, "m", "effective radius R^p R^q / (R^p + R^q)"),),
    "eigh": (
        _o("eigenvalue", ("time", "principal"), None, "eigenvalues (decreasing)"),
        _o("eigenvector", ("time", "i", "principal"), "1", "unit eigenvectors"),
    ),
    # directions
    "rolling_direction": (_o("{rolling}_direction", ("time", "contact", "i"), "1", "direction of rolling"),),
    "angle_to": (_o("angle_{rolling}_to_reference", _TC, "rad", "angle between the rolling direction and a reference"),),
    "circular_histogram": (_o("circular_histogram", ("time", "angle"), "1", "fraction per sector"),),
    "circular_mean": (
        _o("mean_direction", _T, "rad", "circular mean direction", MARDIA),
        _o("resultant_length", _T, "1", "mean resultant length", MARDIA),
        _o("count", _T, "1", "number (total weight) of directions"),
    ),
    "von_mises_fit": (
        _o("mu", _T, "rad", "von Mises mean direction", MARDIA),
        _o("kappa", _T, "1", "von Mises concentration", MARDIA),
        _o("resultant_length", _T, "1", "mean resultant length", MARDIA),
    ),
    "orientation_tensor": (_o("orientation_tensor", _TIJ, "1", "orientation tensor <d d>", KANATANI),),
    "spherical_histogram": (_o("spherical_histogram", ("time", "cos_theta", "phi"), "1", "fraction per equal-area cell"),),
    # bands (units None: those of the profile and of its coordinate)
    "shear_band": (
        _o("centre", _T, None, "shear band centre (fitted)"),
        _o("centre_error", _T, None, "standard error of the band centre"),
        _o("width", _T, None, "shear band width: standard deviation of the Gaussian rate profile"),
        _o("width_error", _T, None, "standard error of the band width"),
        _o("amplitude", _T, None, "velocity jump across the band, or peak rate above background"),
        _o("amplitude_error", _T, None, "standard error of the amplitude"),
        _o("baseline", _T, None, "velocity on the low side of the band, or background rate"),
        _o("delta_bic", _T, "1", "BIC margin of one band over the better of a constant and a line"),
        _o("verdict", _T, None, "what the profile holds"),
    ),
    # the one-pass summary (fabric.pipeline.summary_dataset, fabric summarize)
    "summary_dataset": (
        _o("fraction", ("time", "motion"), "1", "fraction of contacts", KB),
        _o("n_classified", _T, "1", "number of classified contacts"),
        _o("fabric_normal", _TIJ, "1", "contact-normal fabric tensor <n n>", SATAKE),
        _o("n_contacts", _T, "1", "number of active contacts N_c"),
        _o("mean_{motion}", _T, None, "mean magnitude of the motion over the active contacts"),
        _o("ratio_fraction", ("time", "ratio"), "1", "fraction of contacts by |rolling| / |sliding|"),
    ),
}


def _by_name() -> dict[str, Output]:
    found: dict[str, Output] = {}
    for outputs in ANALYSES.values():
        for o in outputs:
            if found.setdefault(o.name, o) != o and (found[o.name].dims, found[o.name].units) != (o.dims, o.units):
                raise ValueError(f"output {o.name!r} is declared twice, differently")  # (a bug in this table)
    return found


#: Every declared output by name (one name, one meaning, whichever analysis returns it).
OUTPUTS: Mapping[str, Output] = _by_name()


def output(name: str) -> Output:
    """The declaration of output ``name``; KeyError naming the declared outputs otherwise."""
    try:
        return OUTPUTS[name]
    except KeyError:
        raise KeyError(f"{name!r} is not a declared analysis output; declared: {sorted(OUTPUTS)}") from None


def declared(da: xr.DataArray, name: str, **extra: Any) -> xr.DataArray:
    """``da`` named ``name``, with the declared units, long name and reference (plus ``extra``).

    Parameters
    ----------
    da : xarray.DataArray
        The values (modified in place: a fresh result of the calling analysis).
    name : str
        A name of :data:`OUTPUTS`.
    **extra
        Further attributes (``rule=...``), or ``long_name=`` to refine the declared one.
    """
    da.name = name
    da.attrs = {**output(name).attrs(), **extra}
    return da
