"""Type 1 rolling and twisting: Kuhn & Bagi (2005), eq. 33 and 34.

Both split the relative rotation rate ``w^q - w^p`` at the contact: its tangential
part is Type 1 rolling, its normal component is twisting. In the plane the relative
rotation is about z, always tangential to an in-plane normal: Type 1 rolling is the
scalar ``w^q - w^p`` and there is no twisting.
"""

from __future__ import annotations


from .arrays import FloatArray
from .vectors import dot, tangential


def rolling_1(spin_p: FloatArray, spin_q: FloatArray, normal: FloatArray) -> FloatArray:
    """Type 1 rolling, the tangential relative rotation rate, eq. 33.

    Parameters
    ----------
    spin_p, spin_q : (..., 3) array, or (...) in 2D
        Angular velocities [rad s-1].
    normal : (..., d) array
        Unit contact normal, outward from p.

    Returns
    -------
    (..., 3) array, or (...) in 2D
        ``(w^q - w^p) - ((w^q - w^p) . n) n`` [rad s-1].
    """
    relative = spin_q - spin_p
    if normal.shape[-1] == 2:
        return relative + 0.0 * normal[..., 0]  # broadcast to the contact shape
    return tangential(relative, normal)[1]


def twisting(spin_p: FloatArray, spin_q: FloatArray, normal: FloatArray) -> FloatArray:
    """Twisting rate, the normal relative rotation rate, eq. 34 (3D only).

    Returns
    -------
    (...) array
        ``(w^q - w^p) . n`` [rad s-1].
    """
    if normal.shape[-1] != 3:
        raise ValueError("twisting exists only in 3D: in the plane the relative spin is tangential")
    return dot(spin_q - spin_p, normal)
