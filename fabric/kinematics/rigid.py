"""Rigid motion of a particle pair: the Moore-Penrose form of Kuhn & Bagi (2005), eq. 24.

The rigid motion ``(v_rigid, w_rigid)`` is the observer motion that best explains the
pair's twelve velocities in the least-squares sense, ``pinv(T) [v^p; w^p; v^q; w^q]``
with ``[T]`` of eq. 10 (``fabric.kinematics.matrices.observer_matrix``). Solving the
6x6 normal equations by hand (appendix A.10-A.15) gives, with ``l = r^p - r^q``,
``s = r^p + r^q`` and ``G = l.l + 4``,

    w_rigid = ( 2 (w^p + w^q) + l (l . (w^p + w^q)) / 2 + l x (v^q - v^p) ) / G
    v_rigid = (v^p + v^q) / 2 + (w_rigid x s) / 2

``v_rigid`` is the rigid velocity at the contact point. Nothing is inverted per contact;
``w_rigid x s`` is expanded term by term, so that for spheres (s parallel to l) no large
part of ``w_rigid`` along l is multiplied by |s|. Against 40-digit arithmetic the relative
error stays within the problem's own conditioning, about eps |l| (4e-16 at |l| = 1e3, where
the normal equations lose 2e-12; tests/test_precision.py).

Units. ``G`` adds a squared length to the pure number 4: ``[T]^T [T]`` mixes rows of
velocities with rows of rotation rates, so the least-squares weighting, and with it
the rigid motion, depends on the unit of length (metres and millimetres give
different rigid motions). The objective motions (deformation, rolling, twisting) do
not: only the rigid part carries this dependence. This is a property of eq. 24, not
of this implementation.
"""

from __future__ import annotations


from .arrays import FloatArray
from .vectors import cross, cross_z, dot, is_planar, spin_cross


def rigid_motion(
    velocity_p: FloatArray, spin_p: FloatArray, arm_p: FloatArray, velocity_q: FloatArray, spin_q: FloatArray,
    arm_q: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Rigid translation and rotation of the pair, Kuhn & Bagi (2005) eq. 24/26.

    Parameters
    ----------
    velocity_p, velocity_q : (..., d) array
        Velocities of the reference points of p and q [m s-1]; d = 3, or 2 in the plane.
    spin_p, spin_q : (..., 3) array, or (...) in 2D
        Angular velocities [rad s-1].
    arm_p, arm_q : (..., d) array
        From each reference point to the contact point, r^p and r^q [m].

    Returns
    -------
    rigid_velocity : (..., d) array
        Rigid translation at the contact point (rows 1-3 of eq. 26) [m s-1].
    rigid_spin : (..., 3) array, or (...) in 2D
        Rigid rotation rate of the pair (rows 4-6 of eq. 26) [rad s-1].

    Notes
    -----
    Exact closed form of ``pinv(T)`` (appendix A.10), written so that no term cancels
    for long branch vectors: ``(2I + l l^T / 2)`` is applied to ``w^p + w^q`` and the
    cross product ``l x (v^q - v^p)`` is added unscaled, rather than factoring
    ``(2/G)(I + l l^T/4)`` over both (whose ``l l^T (l x dv)`` term is zero only in
    exact arithmetic). The result depends on the length unit through ``G = l^2 + 4``.
    """
    branch = arm_p - arm_q
    centre_sum = arm_p + arm_q
    relative_velocity = velocity_q - velocity_p
    spin_sum = spin_p + spin_q
    g = dot(branch, branch) + 4.0
    if is_planar(arm_p):
        # In the plane l has no z component, so (l l^T / 2) adds nothing to the z spin.
        rigid_spin = (2.0 * spin_sum + cross_z(branch, relative_velocity)) / g
        rigid_velocity = 0.5 * (velocity_p + velocity_q) + 0.5 * spin_cross(rigid_spin, centre_sum)
        return rigid_velocity, rigid_spin
    along = 0.5 * dot(branch, spin_sum)[..., None]
    turn = cross(branch, relative_velocity)
    rigid_spin = (2.0 * spin_sum + along * branch + turn) / g[..., None]
    # w_rigid x s term by term: for spheres s is parallel to l, and the large part of
    # w_rigid along l would otherwise leave rounding of order eps |l| in w x s.
    lever = 2.0 * cross(spin_sum, centre_sum) + along * cross(branch, centre_sum) + cross(turn, centre_sum)
    rigid_velocity = 0.5 * (velocity_p + velocity_q) + 0.5 * lever / g[..., None]
    return rigid_velocity, rigid_spin
