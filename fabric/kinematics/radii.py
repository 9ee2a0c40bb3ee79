"""Radii of a contact: the effective (reduced) radius, and the radii of overlapping spheres.

Two different quantities, one function each (arrays in, arrays out; ``inf`` is the
radius of a flat surface):

- :func:`effective_radius` ``R* = R^p R^q / (R^p + R^q)``, the length the engines'
  rolling models and ``fabric.analyses`` scale ``rolling_1`` by;
- :func:`contact_radii`, the radii of the two spheres that touch where two overlapping
  spheres of radii ``R^p``, ``R^q`` have their contact point, which
  ``fabric.decompose`` takes for Type 3 rolling when ``overlap`` is given.
"""

from __future__ import annotations

import numpy as np

from .arrays import FloatArray


def effective_radius(radius_p: FloatArray, radius_q: FloatArray) -> FloatArray:
    """``R* = R^p R^q / (R^p + R^q)``: NaN where both surfaces are flat.

    Parameters
    ----------
    radius_p, radius_q : (...) array
        Radii [m]; ``inf`` for a flat surface (a wall).

    Returns
    -------
    (...) array
        The effective radius [m], written ``1 / (1/R^p + 1/R^q)`` so that a flat wall
        gives the other radius. Two flat faces have no length to roll over (as Type 3
        rolling is undefined for them: ``fabric.kinematics.rolling_3_spheres``), so NaN,
        not inf: a rolling rate scaled by it is left out of the fractions instead of
        counting as infinite rolling.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        curvature = 1.0 / np.asarray(radius_p) + 1.0 / np.asarray(radius_q)
        return np.where(curvature > 0, 1.0 / curvature, np.nan)


def contact_radii(
    radius_p: FloatArray, radius_q: FloatArray, overlap: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Radii of the two spheres that touch at the contact point of two overlapping ones.

    Parameters
    ----------
    radius_p, radius_q : (...) array
        Radii of the overlapping spheres [m]; ``inf`` for a flat wall.
    overlap : (...) array
        ``R^p + R^q - L`` [m], ``L`` the centre distance.

    Returns
    -------
    radius_p, radius_q : (...) arrays
        ``R L / (R^p + R^q)``: the point dividing ``L`` in the ratio ``R^p : R^q``,
        written ``R (1 - overlap / (R^p + R^q))`` so that a wall (``R^q = inf``) keeps
        ``R^p`` [m].
    """
    shrink = 1.0 - overlap / (radius_p + radius_q)
    return radius_p * shrink, radius_q * shrink
