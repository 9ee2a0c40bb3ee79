"""The paper's worked example (Section 3, Table 2, eq. 47): two equal disks.

Disk p at the origin, disk q at (2r, 0), both of radius r, touching at (r, 0).
The 2D motion vector is [v^p_x, v^p_y, w^p, v^q_x, v^q_y, w^q]. The ten rows of
eq. 47 are reconstructed from the definitions (the extracted text lost them):

  1-2   deformation (normal, tangential)
  3     Type 1 rolling (a z rate in the plane)
  4-5   Type 2 rolling (x: does not exist since l is along x; y)
  6-7   Type 3 rolling (x: zero, normal direction; y)
  8-10  rigid translation (x, y) and rigid rotation
"""

import numpy as np
import pytest

from fabric import kinematics as kin
from fabric.kinematics import matrices

R = 0.7  # the disks' radius, an arbitrary value so that r and r^2 + 1 both show


def _geometry(r=R):
    arm_p = np.array([r, 0.0])
    arm_q = np.array([-r, 0.0])  # erratum: Table 2 prints [r, 0]
    normal = np.array([1.0, 0.0])
    return arm_p, arm_q, normal


def eq47(r=R):
    """The ten rows of eq. 47, derived by hand from eq. 24, 30, 33, 43, 44."""
    g = 4 * r**2 + 4
    return np.array(
        [
            [-1, 0, 0, 1, 0, 0],  # 1 normal deformation: stretching along n = e1
            [0, -1, -r, 0, 1, -r],  # 2 tangential deformation
            [0, 0, -1, 0, 0, 1],  # 3 Type 1 rolling
            [np.nan] * 6,  # 4 Type 2 rolling along e1: l parallel to e1, does not exist
            [0, 0, r / 2, 0, 0, -r / 2],  # 5 Type 2 rolling along e2
            [0, 0, 0, 0, 0, 0],  # 6 Type 3 rolling, x: in the normal direction, zero
            [0, 0, -r / 2, 0, 0, r / 2],  # 7 Type 3 rolling, y: opposite to Type 2
            [0.5, 0, 0, 0.5, 0, 0],  # 8 rigid translation x
            [0, 0.5, 0, 0, 0.5, 0],  # 9 rigid translation y
            [0, -2 * r / g, 2 / g, 0, 2 * r / g, 2 / g],  # 10 rigid rotation about (r, 0)
        ]
    )


def stacked_matrix(r=R):
    arm_p, arm_q, normal = _geometry(r)
    curv = matrices.sphere_curvature(normal, r)
    return np.concatenate(
        [
            matrices.deformation_matrix(arm_p, arm_q),
            matrices.rolling_1_matrix(normal),
            matrices.rolling_2_matrix(arm_p, arm_q),
            matrices.rolling_3_matrix(arm_p, arm_q, normal, curv, curv),
            matrices.rigid_matrix(arm_p, arm_q),
        ]
    )


def test_table_2_intermediate_terms():
    r = R
    arm_p, arm_q, normal = _geometry(r)
    branch, centre_sum = arm_p - arm_q, arm_p + arm_q
    np.testing.assert_array_equal(branch, [2 * r, 0])  # [l] = [2r, 0]
    np.testing.assert_array_equal(centre_sum, [0, 0])  # [s] = [0, 0]
    # 1l = 0, 2l = 2r (A.4-A.5); in the plane 3l = |l| = 2r
    from fabric.kinematics.vectors import others_sum

    np.testing.assert_allclose(np.sqrt(others_sum(branch * branch)), [0, 2 * r])
    assert branch @ branch + 4 == pytest.approx(4 * r**2 + 4)  # G
    assert branch @ centre_sum == 0  # a = l . s
    # [Wp] = [0, -r], [Wq] = [0, r]: the sign the extraction lost (erratum)
    np.testing.assert_array_equal(matrices.skew(arm_p)[:, 0], [0, -r])
    np.testing.assert_array_equal(matrices.skew(arm_q)[:, 0], [0, r])
    curv = matrices.sphere_curvature(normal, r)
    np.testing.assert_allclose(curv, [[0, 0], [0, 1 / r]])  # [Kp] = [Kq]
    pinv, _ = kin.tangent_pinv(curv + curv, normal)
    np.testing.assert_allclose(pinv, [[0, 0], [0, r / 2]])  # [Kp + Kq]^+
    np.testing.assert_allclose(np.eye(2) - np.outer(normal, normal), [[0, 0], [0, 1]])  # [P]


@pytest.mark.parametrize("r", [R, 1.0, 3.5])
def test_eq_47_rows(r):
    np.testing.assert_allclose(stacked_matrix(r), eq47(r), rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize("r", [R, 2.0])
def test_eq_47_closed_form_kernels(r):
    """Applying the kernels to each unit motion reproduces the columns of eq. 47."""
    arm_p, arm_q, normal = _geometry(r)
    rows = []
    for m in np.eye(6):
        vp, wp, vq, wq = m[0:2], m[2], m[3:5], m[5]
        d = kin.deformation(vp, wp, arm_p, vq, wq, arm_q)
        _, sliding = kin.split_deformation(d, normal)
        r1 = kin.rolling_1(wp, wq, normal)
        rv, rs = kin.rigid_motion(vp, wp, arm_p, vq, wq, arm_q)
        rows.append(
            np.concatenate(
                [d, [r1], kin.rolling_2(vp, wp, arm_p, vq, wq, arm_q),
                 kin.rolling_3_spheres(r1, sliding, normal, r, r), rv, [rs]]
            )
        )
    np.testing.assert_allclose(np.array(rows).T, eq47(r), rtol=1e-15, atol=1e-15)


def test_canonical_motions():
    """Section 3: each independent row, used as a motion, produces its canonical motion."""
    a = eq47()
    arm_p, arm_q, normal = _geometry()

    def motions(m):
        vp, wp, vq, wq = m[0:2], m[2], m[3:5], m[5]
        d = kin.deformation(vp, wp, arm_p, vq, wq, arm_q)
        return d, kin.rolling_1(wp, wq, normal), kin.rigid_motion(vp, wp, arm_p, vq, wq, arm_q)

    # (1) stretching along n: only the normal deformation
    d, r1, _ = motions(a[0])
    np.testing.assert_allclose(d, [2, 0], atol=1e-15)
    assert r1 == 0
    # (2) tangential shearing: only the tangential deformation, no rolling
    d, r1, _ = motions(a[1])
    assert d[0] == 0 and d[1] != 0 and r1 == 0
    # (3) rolling: no deformation
    d, r1, _ = motions(a[2])
    np.testing.assert_allclose(d, [0, 0], atol=1e-15)
    assert r1 == 2
    # (8-10) rigid motions: no deformation, no rolling; row 10 rotates about (r, 0)
    for row in a[7:]:
        d, r1, _ = motions(row)
        np.testing.assert_allclose(d, 0, atol=1e-15)
        assert r1 == pytest.approx(0, abs=1e-15)
    vp, wp, vq, wq = a[9][0:2], a[9][2], a[9][3:5], a[9][5]
    # velocities of the centres equal w e_z x (centre - (r, 0))
    np.testing.assert_allclose(vp, wp * np.array([0, -R]))
    np.testing.assert_allclose(vq, wq * np.array([0, R]))


def test_six_independent_rows():
    """The ten rows of eq. 47 contain six independent ones (the 6 degrees of freedom)."""
    a = eq47()
    finite = a[~np.isnan(a).any(axis=1)]
    assert np.linalg.matrix_rank(finite) == 6
