"""Translational contact deformation: Kuhn & Bagi (2005), eq. 27-31 and 45.

The deformation rate is the velocity of the material of q at the contact minus that
of p, ``v_def = (v^q + w^q x r^q) - (v^p + w^p x r^p)``; its normal part is
indentation (positive: separating, since n points from p to q) and its tangential
part is sliding.
"""

from __future__ import annotations


from .arrays import FloatArray
from .vectors import spin_cross, tangential


def deformation(
    velocity_p: FloatArray, spin_p: FloatArray, arm_p: FloatArray, velocity_q: FloatArray, spin_q: FloatArray,
    arm_q: FloatArray,
) -> FloatArray:
    """Translational deformation rate of q relative to p, eq. 29-30.

    Parameters
    ----------
    velocity_p, velocity_q : (..., d) array
        Reference-point velocities [m s-1].
    spin_p, spin_q : (..., 3) array, or (...) in 2D
        Angular velocities [rad s-1].
    arm_p, arm_q : (..., d) array
        Arms r^p, r^q from the reference points to the contact point [m].

    Returns
    -------
    (..., d) array
        ``v^{q,c} - v^{p,c}`` [m s-1], independent of the reference points.
    """
    material_q = velocity_q + spin_cross(spin_q, arm_q)
    material_p = velocity_p + spin_cross(spin_p, arm_p)
    return material_q - material_p


def split_deformation(deformation_rate: FloatArray, normal: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Normal and tangential parts of the deformation rate, eq. 45.

    Parameters
    ----------
    deformation_rate : (..., d) array
        ``v_def`` [m s-1].
    normal : (..., d) array
        Unit contact normal, outward from p.

    Returns
    -------
    normal_deformation : (...) array
        ``v_def . n`` [m s-1]; positive when the particles separate.
    sliding : (..., d) array
        ``v_def - (v_def . n) n`` [m s-1], in the tangent plane.
    """
    return tangential(deformation_rate, normal)
