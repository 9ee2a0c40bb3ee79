"""Moving a rigid body's reference point: the arm and the velocity that go with it.

A rigid body moving with velocity ``v`` at its reference point ``x`` and spin ``w``
moves with ``v + w x d`` at the point ``x + d``; the arm from the new point to a contact
point is ``r - d``. The spin does not change. Kuhn & Bagi (2005) measure each particle's
motion at a reference point of the user's choice (their Fig. 1); their Table 1 says which
motions do not depend on that choice (all objective ones but Type 2 rolling).
"""

from __future__ import annotations

from .arrays import FloatArray
from .vectors import spin_cross


def move_reference(
    velocity: FloatArray, spin: FloatArray, arm: FloatArray, offset: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Arm and velocity of a rigid body measured at its reference point moved by ``offset``.

    Parameters
    ----------
    velocity : (..., d) array
        Velocity of the old reference point [m s-1]; d = 3, or 2 in the plane.
    spin : (..., 3) array, or (...) in 2D
        Angular velocity of the body [rad s-1] (unchanged by the move).
    arm : (..., d) array
        Arm from the old reference point to the contact point [m].
    offset : (..., d) array
        New reference point minus the old one [m].

    Returns
    -------
    tuple of (..., d) arrays
        ``(arm - offset, velocity + spin x offset)``: the arm from the new reference point
        to the same contact point, and the velocity of the new reference point.
    """
    return arm - offset, velocity + spin_cross(spin, offset)
