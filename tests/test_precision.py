"""Precision of the closed forms against an extended-precision reference (mpmath, 40 digits).

Erratum 2: evaluating ``(T^T T)^-1 T^T`` literally loses about eps * l^2 of relative
accuracy for long branch vectors; the closed form used by ``rigid_motion`` stays within
the problem's own conditioning (about eps * l).
"""

import mpmath
import numpy as np
import pytest

from fabric import kinematics as kin
from fabric.kinematics import matrices

mpmath.mp.dps = 40


def mp_rigid(vp, wp, rp, vq, wq, rq):
    """pinv(T) m in 40-digit arithmetic, from the definition (eq. 10 and 24)."""
    t = mpmath.matrix(matrices.observer_matrix(rp, rq).tolist())
    m = mpmath.matrix(matrices.motion_vector(vp, wp, vq, wq).tolist())
    tt = t.T * t
    x = mpmath.lu_solve(tt, t.T * m)
    return np.array([float(v) for v in x])


@pytest.mark.parametrize("length", [1e-3, 1.0, 1e3, 1e5])
def test_rigid_motion_closed_form_is_accurate_for_any_branch_length(length):
    rng = np.random.default_rng(int(np.log10(length)) + 10)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    rp, rq = 0.6 * length * n, -0.4 * length * n
    vp, vq, wp, wq = (rng.normal(size=3) for _ in range(4))
    reference = mp_rigid(vp, wp, rp, vq, wq, rq)
    closed = np.concatenate(kin.rigid_motion(vp, wp, rp, vq, wq, rq))
    literal = np.linalg.solve(
        matrices.observer_matrix(rp, rq).T @ matrices.observer_matrix(rp, rq),
        matrices.observer_matrix(rp, rq).T @ matrices.motion_vector(vp, wp, vq, wq),
    )
    scale = np.abs(reference).max()
    closed_error = np.abs(closed - reference).max() / scale
    literal_error = np.abs(literal - reference).max() / scale
    # The problem itself is conditioned like eps |s| |w_rigid| / |v_rigid| (rounding of the
    # arms alone moves v_rigid that much): the closed form stays within that, ~ eps |l|;
    # the normal equations lose ~ eps |l|^2 (cond(T^T T) ~ |l|^2).
    assert closed_error < 1e-15 * (4 + length)
    if length >= 1e3:
        assert literal_error > 1e3 * closed_error


def test_rigid_motion_depends_on_the_length_unit_and_objective_motions_do_not():
    """Erratum 2: the same contact in metres and in millimetres."""
    rng = np.random.default_rng(1)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    rp, rq = 1e-3 * n, -2e-3 * n  # m
    vp, vq = rng.normal(size=3) * 1e-3, rng.normal(size=3) * 1e-3  # m/s
    wp, wq = rng.normal(size=3), rng.normal(size=3)  # rad/s
    k = 1e3  # m -> mm
    rv_m, rs_m = kin.rigid_motion(vp, wp, rp, vq, wq, rq)
    rv_mm, rs_mm = kin.rigid_motion(k * vp, wp, k * rp, k * vq, wq, k * rq)
    assert np.abs(rs_mm - rs_m).max() > 1e-2 * np.abs(rs_m).max()  # a different rigid spin
    d_m = kin.deformation(vp, wp, rp, vq, wq, rq)
    d_mm = kin.deformation(k * vp, wp, k * rp, k * vq, wq, k * rq)
    np.testing.assert_allclose(d_mm, k * d_m, rtol=1e-13)  # the same deformation, rescaled
    # the objective motions in m s-1 scale with the unit; rolling_1 [rad s-1] has no length in it
    _, slide_m = kin.split_deformation(d_m, n)
    _, slide_mm = kin.split_deformation(d_mm, n)
    assert np.abs(slide_m).max() > 0
    np.testing.assert_allclose(slide_mm, k * slide_m, rtol=1e-13)
    r1 = kin.rolling_1(wp, wq, n)
    r3_m = kin.rolling_3_spheres(r1, slide_m, n, 1e-3, 2e-3)
    r3_mm = kin.rolling_3_spheres(r1, slide_mm, n, 1.0, 2.0)  # radii in mm
    assert np.abs(r3_m).max() > 0
    np.testing.assert_allclose(r3_mm, k * r3_m, rtol=1e-13)
    # while the rigid spin, in rad s-1 too, is not the same in the two units
    assert not np.allclose(rs_mm, rs_m, rtol=1e-3)
