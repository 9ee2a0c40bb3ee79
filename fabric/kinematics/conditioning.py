"""How sensitive each motion is: per-contact relative condition numbers.

Each function returns the factor by which a motion amplifies relative errors of its
inputs. Multiply it by the relative precision of the data to get the relative error to
expect: ``1e-16`` for float64 computed in memory, ``6e-8`` for float32, ``1e-9`` for a dump
written with ``%.9g``, ``1e-6`` for LIGGGHTS's 6-digit box bounds. tests/test_conditioning.py
checks them against 40-digit arithmetic on perturbed inputs, and
``fabric.decompose(..., diagnostics=True)`` adds them as variables, so that a user can
mask the contacts where a motion has no digits left.

Where the methods fail, and why:

* deformation (and sliding, and through it Type 3 rolling) is a difference of the two
  material velocities at the contact; when the relative motion is tiny compared with
  the absolute velocities it cancels: ``(|v^{p,c}| + |v^{q,c}|) / |v_def|``;
* Type 1 rolling and twisting: the same for the two spins;
* Type 2 rolling divides by ``il``, the length of the branch vector projected normal to
  each axis: an error of the arms of relative size d (normwise, as any rounding of
  positions leaves) tilts the projection by d |l| / il, so errors grow as
  ``|l| / il = 1/sin`` of the angle between l and the nearest axis, and on the axis the
  component does not exist (NaN). The kernel's own arithmetic stays accurate there (it
  never forms ``l.l - l_i^2``, which would lose ``|l|^2 / il^2``): it is the data's rounding
  that is amplified;
* Type 3 rolling inverts ``K^p + K^q`` on the tangent plane: its condition number (1 for
  spheres, whatever the radius ratio; infinite for two flat faces or parallel cylinders);
* the rigid motion is conditioned like ``1 + |l|`` in the unit of length (``G = l.l + 4``);
* the branch vector (and with it the normal and the arms) gathered from absolute
  positions: ``(|x^p| + |x^q|) / |x^q - x^p|``. The subtraction itself is exact for
  neighbours (Sterbenz), but positions stored far from the origin have already lost
  ``eps |x|``: float32 coordinates 1e6 radii from the origin leave the normal about one
  digit. The decomposition never sees absolute positions (only arms), so it is
  unaffected; the loss happens when the positions are stored.
"""

from __future__ import annotations

import numpy as np

from .arrays import FloatArray
from .rolling_3 import tangent_pinv
from .vectors import dot, norm, others_sum, spin_cross


def _norm(v: FloatArray, vector: bool = True) -> FloatArray:
    return norm(v) if vector else np.abs(v)  # (a 2D spin is a scalar)


def deformation_condition(
    velocity_p: FloatArray, spin_p: FloatArray, arm_p: FloatArray, velocity_q: FloatArray, spin_q: FloatArray,
    arm_q: FloatArray,
) -> FloatArray:
    """``(|v^{p,c}| + |v^{q,c}|) / |v_def|``: the cancellation in the deformation rate."""
    material_p = velocity_p + spin_cross(spin_p, arm_p)
    material_q = velocity_q + spin_cross(spin_q, arm_q)
    with np.errstate(all="ignore"):
        return (_norm(material_p) + _norm(material_q)) / _norm(material_q - material_p)


def relative_spin_condition(spin_p: FloatArray, spin_q: FloatArray) -> FloatArray:
    """``(|w^p| + |w^q|) / |w^q - w^p|``: the cancellation in Type 1 rolling and twisting."""
    vector = np.ndim(spin_p) > 0 and np.shape(spin_p)[-1] == 3
    with np.errstate(all="ignore"):
        return (_norm(spin_p, vector) + _norm(spin_q, vector)) / _norm(spin_q - spin_p, vector)


def rolling_2_amplification(arm_p: FloatArray, arm_q: FloatArray) -> FloatArray:
    """``|l| / min_i il``: 1/sin of the angle between the branch vector and the nearest axis
    (inf on an axis)."""
    branch = arm_p - arm_q
    with np.errstate(all="ignore"):
        return np.sqrt(dot(branch, branch) / others_sum(branch * branch).min(axis=-1))


def rolling_2_condition(
    velocity_p: FloatArray, spin_p: FloatArray, arm_p: FloatArray, velocity_q: FloatArray, spin_q: FloatArray,
    arm_q: FloatArray,
) -> FloatArray:
    """Type 2 rolling: the branch's amplification plus the cancellation of the relative velocity."""
    return rolling_2_amplification(arm_p, arm_q) + deformation_condition(
        velocity_p, spin_p, arm_p, velocity_q, spin_q, arm_q
    )


def rolling_3_condition(
    normal: FloatArray, curvature_p: FloatArray | None = None, curvature_q: FloatArray | None = None,
    radius_p: FloatArray | None = None, radius_q: FloatArray | None = None,
) -> FloatArray:
    """Condition number of ``K^p + K^q`` on the tangent plane: 1 for spheres with a curved
    surface, inf where Type 3 rolling does not exist."""
    if curvature_p is None:
        with np.errstate(divide="ignore"):
            total = 1.0 / np.asarray(radius_p) + 1.0 / np.asarray(radius_q)
        return np.where(total > 0, 1.0, np.inf) + 0.0 * normal[..., 0]
    if curvature_q is None:
        raise TypeError("rolling_3_condition takes both curvature_p and curvature_q, or both radii")
    return tangent_pinv(curvature_p + curvature_q, normal)[1]


def branch_condition(position_p: FloatArray, position_q: FloatArray) -> FloatArray:
    """``(|x^p| + |x^q|) / |x^q - x^p|``: how much the storage precision of absolute positions
    is amplified in the branch vector, the normal and the arms gathered from them."""
    with np.errstate(all="ignore"):
        return (_norm(position_p) + _norm(position_q)) / _norm(position_q - position_p)
