"""Analyses of decomposed contact histories: lazy over dask, reducing over ``contact``
where ``active``, in 2D and 3D.

- :mod:`~fabric.analyses.rolling_sliding`: predominantly rolling versus sliding contacts
  (``classify``, ``fractions``, ``ratio_distribution``);
- :mod:`~fabric.analyses.directions`: rolling-direction statistics;
- :mod:`~fabric.analyses.tensors`: fabric tensors and their normalisations;
- :mod:`~fabric.analyses.coefficients`: anisotropy coefficients (Rothenburg-Bathurst,
  Ouadfel-Rothenburg);
- :mod:`~fabric.analyses.coordination`: coordination numbers;
- :mod:`~fabric.analyses.fields`: coarse-grained fields over space (densities, profiles, maps),
  on the array core :mod:`~fabric.analyses.coarse_graining`;
- :mod:`~fabric.analyses.increments`: increments over snapshot intervals, from the
  configurations (orientations) or from the integrated rates;
- :mod:`~fabric.analyses.bands`: a shear band's centre and width per snapshot, fitted
  to a profile across it, with uncertainties;
- :mod:`~fabric.analyses.common`: one definition each of what they share (the active
  contacts, a vector's length, the cell's velocity gradient, ``eigh``, R*).
"""

from ..lazy import attach, submodules_of

# Imported on first use (dask.array, numba, scipy are not imported with fabric): each
# name, by the module that defines it.
_DEFINED_IN = {
    **dict.fromkeys(["active_mask", "effective_radius", "eigh", "norm", "velocity_gradient"], "common"),
    **dict.fromkeys(["angle_to", "azimuth", "circular_histogram", "circular_mean", "orientation_tensor",
                     "principal_axes", "rolling_direction", "spherical_histogram", "von_mises_fit"], "directions"),
    **dict.fromkeys(["CLASSES", "characteristic_rate", "classify", "fractions", "motion_magnitudes",
                     "orientation_groups", "particle_pair_groups", "ratio_distribution"], "rolling_sliding"),
    **dict.fromkeys(["anisotropy", "deviator", "fabric_tensor", "kanatani_second_kind", "normalize_fabric",
                     "principal_values"], "tensors"),
    "anisotropy_coefficients": "coefficients",
    **dict.fromkeys(["coordination_number", "mechanical_coordination_number"], "coordination"),
    **dict.fromkeys(["fit_band", "shear_band"], "bands"),
    **dict.fromkeys(["configuration_increments", "increment_kind"], "increments"),
}
__getattr__, __dir__ = attach(__name__, _DEFINED_IN, submodules=submodules_of(__path__))
del attach, submodules_of

__all__ = [
    "rolling_sliding", "fractions", "classify", "ratio_distribution", "motion_magnitudes",
    "characteristic_rate", "effective_radius", "orientation_groups", "particle_pair_groups", "CLASSES",
    "rolling_direction", "angle_to", "velocity_gradient", "principal_axes", "azimuth",
    "circular_histogram", "circular_mean", "von_mises_fit", "orientation_tensor", "spherical_histogram",
    "fabric_tensor", "deviator", "normalize_fabric", "anisotropy", "kanatani_second_kind",
    "principal_values", "anisotropy_coefficients", "coordination_number",
    "mechanical_coordination_number", "directions", "tensors", "coefficients", "coordination",
    "active_mask", "eigh", "norm", "common", "bands", "shear_band", "fit_band",
    "fields", "coarse_graining", "field_width",
    "increments", "configuration_increments", "increment_kind",
]
