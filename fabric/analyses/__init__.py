"""Analyses of decomposed contact histories: lazy over dask, reducing over ``contact``
where ``active``, in 2D and 3D.

- :mod:`~fabric.analyses.rolling_sliding`: predominantly rolling versus sliding contacts
  (``classify``, ``fractions``, ``ratio_distribution``);
- :mod:`~fabric.analyses.directions`: rolling-direction statistics;
- :mod:`~fabric.analyses.tensors`: fabric tensors, anisotropy coefficients, coordination;
- :mod:`~fabric.analyses.increments`: increments over snapshot intervals, from the
  configurations (orientations) or from the integrated rates;
- :mod:`~fabric.analyses.bands`: a shear band's centre and width per snapshot, fitted
  to a profile across it, with uncertainties;
- :mod:`~fabric.analyses.common`: one definition each of what they share (the active
  contacts, a vector's length, the cell's velocity gradient, ``eigh``, R*).
"""

from .common import active_mask, effective_radius, eigh, norm, velocity_gradient
from .directions import (
    angle_to,
    azimuth,
    circular_histogram,
    circular_mean,
    orientation_tensor,
    principal_axes,
    rolling_direction,
    spherical_histogram,
    von_mises_fit,
)
from . import bands, common, directions, increments, rolling_sliding, tensors
from .bands import fit_band, shear_band
from .increments import configuration_increments, increment_kind
from .rolling_sliding import (
    CLASSES,
    characteristic_rate,
    classify,
    fractions,
    motion_magnitudes,
    orientation_groups,
    particle_pair_groups,
    ratio_distribution,
)
from .tensors import (
    anisotropy,
    anisotropy_coefficients,
    coordination_number,
    deviator,
    fabric_tensor,
    kanatani_second_kind,
    mechanical_coordination_number,
    normalize_fabric,
    principal_values,
)

__all__ = [
    "rolling_sliding", "fractions", "classify", "ratio_distribution", "motion_magnitudes",
    "characteristic_rate", "effective_radius", "orientation_groups", "particle_pair_groups", "CLASSES",
    "rolling_direction", "angle_to", "velocity_gradient", "principal_axes", "azimuth",
    "circular_histogram", "circular_mean", "von_mises_fit", "orientation_tensor", "spherical_histogram",
    "fabric_tensor", "deviator", "normalize_fabric", "anisotropy", "kanatani_second_kind",
    "principal_values", "anisotropy_coefficients", "coordination_number",
    "mechanical_coordination_number", "directions", "tensors",
    "active_mask", "eigh", "norm", "common", "bands", "shear_band", "fit_band",
    "increments", "configuration_increments", "increment_kind",
]
