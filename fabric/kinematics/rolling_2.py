"""Type 2 rolling: Kuhn & Bagi (2005), eq. 38-43 and appendix A.18-A.23.

Type 2 rolling extends Iwashita & Oda's (1998) disk rolling to 3D bodies of any
shape. For each global axis e_i the branch vector is projected onto the plane normal
to e_i, ``il = l - (l . e_i) e_i`` with length ``il_len`` (eq. 38-39); with
``ik = il / il_len`` and ``iz = ik x e_i`` (eq. 40),

    v_i = 1/2 [ (r^p . ik)(w^p . iz - dv_i / il_len) + (r^q . ik)(w^q . iz - dv_i / il_len) ]

where ``dv = v^q - v^p`` (eq. 43). Using ``w . iz = (w x l)_i / il_len`` this becomes

    v_i = [ (r^p . il)((w^p x l)_i - dv_i) + (r^q . il)((w^q x l)_i - dv_i) ] / (2 il_len^2)

which is what is evaluated. The three values are scalars, one per global axis, not
the components of a vector; they depend on the choice of reference points.

Where ``l`` is parallel to ``e_i`` (``il_len = 0``) the component does not exist
(paper, after eq. 43) and is NaN. ``il_len^2`` and ``r . il`` are summed from the two
components other than ``i`` (A.4-A.6), never as ``l.l - l_i^2``, which cancels
catastrophically as ``l`` approaches the axis.
"""

from __future__ import annotations

import numpy as np

from .arrays import FloatArray
from .vectors import others_sum, spin_cross


def rolling_2(
    velocity_p: FloatArray, spin_p: FloatArray, arm_p: FloatArray, velocity_q: FloatArray, spin_q: FloatArray,
    arm_q: FloatArray,
) -> FloatArray:
    """Type 2 rolling, one scalar per global axis, eq. 43.

    Parameters
    ----------
    velocity_p, velocity_q : (..., d) array
        Reference-point velocities [m s-1].
    spin_p, spin_q : (..., 3) array, or (...) in 2D
        Angular velocities [rad s-1].
    arm_p, arm_q : (..., d) array
        Arms r^p, r^q [m].

    Returns
    -------
    (..., d) array
        ``v_i^{roll,2}`` for i = x, y(, z) [m s-1]; NaN where the branch vector is
        parallel to that axis. Not a vector: the values do not transform as one.
    """
    branch = arm_p - arm_q
    relative_velocity = velocity_q - velocity_p
    perp_length2 = others_sum(branch * branch)
    arm_p_proj = others_sum(arm_p * branch)
    arm_q_proj = others_sum(arm_q * branch)
    numerator = arm_p_proj * (spin_cross(spin_p, branch) - relative_velocity) + arm_q_proj * (
        spin_cross(spin_q, branch) - relative_velocity
    )
    with np.errstate(all="ignore"):
        out = numerator / (2.0 * perp_length2)
    return np.where(perp_length2 > 0, out, np.nan)
