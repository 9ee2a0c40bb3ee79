"""Invariants of the closed-form kernels (Kuhn & Bagi 2005, Sections 2.1-2.4, Table 1).

Every property here is a statement of the paper checked on random geometries
(hypothesis): objectivity (Condition 2, eq. 7-15; Condition 1, eq. 5-6), the
weakened objectivity of the rigid motion (eq. 21, 23), reference-point independence
(Table 1), ranks (Table 1), the closed forms against the matrix forms, and the
symmetry under relabelling p and q.
"""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from fabric import kinematics as kin
from fabric.kinematics import matrices
from fabric.kinematics.vectors import others_sum

from .strategies import pairs, vectors

OBJECTIVE = ("deformation", "normal_deformation", "sliding", "rolling_1", "twisting", "rolling_2", "rolling_3")


def motions(c):
    """Every motion of a contact dict, by the numpy kernels."""
    kinematic = [c[k] for k in ("velocity_p", "spin_p", "arm_p", "velocity_q", "spin_q", "arm_q")]
    out = {}
    out["rigid_velocity"], out["rigid_spin"] = kin.rigid_motion(*kinematic)
    out["deformation"] = kin.deformation(*kinematic)
    out["normal_deformation"], out["sliding"] = kin.split_deformation(out["deformation"], c["normal"])
    out["rolling_1"] = kin.rolling_1(c["spin_p"], c["spin_q"], c["normal"])
    if c["normal"].shape[-1] == 3:
        out["twisting"] = kin.twisting(c["spin_p"], c["spin_q"], c["normal"])
    out["rolling_2"] = kin.rolling_2(*kinematic)
    out["rolling_3"] = kin.rolling_3_spheres(
        out["rolling_1"], out["sliding"], c["normal"], c["radius_p"], c["radius_q"]
    )
    return out


def branch_conditioning(c):
    """Largest amplification 1 / sin(angle to an axis) that Type 2 rolling suffers (inf on an axis)."""
    branch = c["arm_p"] - c["arm_q"]
    perp = others_sum(branch * branch).min()
    with np.errstate(over="ignore"):  # a subnormal perp: as good as on the axis
        return np.sqrt(branch @ branch / perp) if perp > 0 else np.inf


def assert_close_rolling_2(a, b, c):
    """Type 2 rolling: compared where it is well conditioned (Section 'failure regions' of the
    README covers the rest), with a tolerance growing as 1/sin^2 of the angle to the axis."""
    cond = branch_conditioning(c)
    if cond < 1e4:
        assert_close(a, b, 10 * cond**2)


def assert_close(a, b, scale, rtol=1e-12):
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


def observe(c, v_obs, w_obs):
    """The contact as seen by an observer moving with (v_obs, w_obs) relative to the first (eq. 7-9)."""
    t = matrices.observer_matrix(c["arm_p"], c["arm_q"])
    planar = c["normal"].shape[-1] == 2
    m = matrices.motion_vector(c["velocity_p"], c["spin_p"], c["velocity_q"], c["spin_q"])
    m2 = m - t @ np.concatenate([v_obs, np.atleast_1d(w_obs)])
    d = 2 if planar else 3
    k = 1 if planar else 3
    out = dict(c)
    out["velocity_p"], out["velocity_q"] = m2[:d], m2[d + k: 2 * d + k]
    out["spin_p"], out["spin_q"] = m2[d: d + k], m2[2 * d + k:]
    if planar:
        out["spin_p"], out["spin_q"] = out["spin_p"][0], out["spin_q"][0]
    return out


@pytest.mark.parametrize("d", [3, 2])
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_objectivity_condition_2(d, data):
    """An observer motion leaves every objective motion unchanged; the rigid motion
    changes by exactly the observer motion (eq. 21)."""
    c = data.draw(pairs(d))
    v_obs = data.draw(vectors(d, 5.0))
    w_obs = data.draw(vectors(3, 5.0)) if d == 3 else np.float64(data.draw(st.floats(-5, 5)))
    seen_a, seen_b = motions(c), motions(observe(c, v_obs, w_obs))
    for name in OBJECTIVE:
        if name == "rolling_2":
            assert_close_rolling_2(seen_b[name], seen_a[name], c)
        elif name in seen_a:
            assert_close(seen_b[name], seen_a[name], 10)
    # eq. 21: [v^A,rigid] - [v^B,rigid] = [v^BA]
    length = 1 + np.abs(c["arm_p"]).max() + np.abs(c["arm_q"]).max()
    assert_close(seen_a["rigid_velocity"] - seen_b["rigid_velocity"], v_obs, 50 * length**2)
    assert_close(seen_a["rigid_spin"] - seen_b["rigid_spin"], w_obs, 50 * length**2)


@pytest.mark.parametrize("d", [3, 2])
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_rigid_is_pinv_of_T(d, data):
    """[A_rigid] [T] = I (eq. 23) and [A_rigid] = pinv(T) (eq. 24); [A_obj] [T] = 0 (eq. 15)."""
    c = data.draw(pairs(d))
    t = matrices.observer_matrix(c["arm_p"], c["arm_q"])
    a_rigid = matrices.rigid_matrix(c["arm_p"], c["arm_q"])
    np.testing.assert_allclose(a_rigid @ t, np.eye(t.shape[-1]), atol=1e-13)
    np.testing.assert_allclose(a_rigid, np.linalg.pinv(t), atol=1e-12)
    for a in objective_blocks(c):
        a = a[np.isfinite(a).all(axis=-1)]  # Type 2 rows that do not exist are NaN
        np.testing.assert_allclose(a @ t, 0, atol=1e-12 * max(1, np.abs(a).max(initial=0)))


def objective_blocks(c):
    normal = c["normal"]
    curv_p = matrices.sphere_curvature(normal, c["radius_p"])
    curv_q = matrices.sphere_curvature(normal, c["radius_q"])
    blocks = [
        matrices.deformation_matrix(c["arm_p"], c["arm_q"]),
        matrices.rolling_1_matrix(normal),
        matrices.rolling_2_matrix(c["arm_p"], c["arm_q"]),
        matrices.rolling_3_matrix(c["arm_p"], c["arm_q"], normal, curv_p, curv_q),
    ]
    if normal.shape[-1] == 3:
        blocks.append(matrices.twisting_matrix(normal))
    return blocks


@settings(max_examples=100, deadline=None)
@given(c=pairs(3), data=st.data())
def test_objectivity_condition_1(c, data):
    """A rotated observer frame (eq. 5-6): vector motions rotate, scalar motions are invariant.
    Type 2 rolling is three scalars tied to the global axes, not a vector: it is left out."""
    q = Rotation.from_rotvec(data.draw(vectors(3, 3.0))).as_matrix()
    rotated = {k: (q @ v if np.ndim(v) == 1 else v) for k, v in c.items()}
    a, b = motions(c), motions(rotated)
    for name in ("rigid_velocity", "rigid_spin", "deformation", "sliding", "rolling_1", "rolling_3"):
        assert_close(b[name], q @ a[name], 10 * (1 + np.abs(a[name]).max()))
    for name in ("normal_deformation", "twisting"):
        assert_close(b[name], a[name], 10)


@pytest.mark.parametrize("d", [3, 2])
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_reference_point_independence(d, data):
    """Table 1: moving the reference points leaves deformation, Type 1 and Type 3 rolling and
    twisting unchanged, and changes Type 2 rolling."""
    c = data.draw(pairs(d))
    shift_p, shift_q = data.draw(vectors(d, 0.3)), data.draw(vectors(d, 0.3))
    moved = dict(c)
    # The new reference point of p is at x^p - shift_p: its arm grows by shift_p, and it
    # moves with v^p + w^p x (-shift_p).
    moved["arm_p"] = c["arm_p"] + shift_p
    moved["arm_q"] = c["arm_q"] + shift_q
    moved["velocity_p"] = c["velocity_p"] - kin.vectors.spin_cross(c["spin_p"], shift_p)
    moved["velocity_q"] = c["velocity_q"] - kin.vectors.spin_cross(c["spin_q"], shift_q)
    a, b = motions(c), motions(moved)
    for name in ("deformation", "normal_deformation", "sliding", "rolling_1", "twisting", "rolling_3"):
        if name in a:
            assert_close(b[name], a[name], 10)


def test_rolling_2_depends_on_reference_points():
    """Table 1, column 2: Type 2 rolling does depend on them (a generic case)."""
    rng = np.random.default_rng(3)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    c = dict(arm_p=0.5 * n, arm_q=-0.8 * n, velocity_p=rng.normal(size=3), velocity_q=rng.normal(size=3),
             spin_p=rng.normal(size=3), spin_q=rng.normal(size=3))
    base = kin.rolling_2(c["velocity_p"], c["spin_p"], c["arm_p"], c["velocity_q"], c["spin_q"], c["arm_q"])
    shift = np.array([0.1, -0.05, 0.2])
    moved = kin.rolling_2(c["velocity_p"] - np.cross(c["spin_p"], shift), c["spin_p"], c["arm_p"] + shift,
                          c["velocity_q"], c["spin_q"], c["arm_q"])
    assert np.abs(moved - base).max() > 1e-3


@pytest.mark.parametrize("d", [3, 2])
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_closed_form_equals_matrix_form(d, data):
    """Every kernel equals its [A(.)] block applied to the motion vector, to 1e-12 relative."""
    c = data.draw(pairs(d))
    assume(branch_conditioning(c) < 1e3)
    m = matrices.motion_vector(c["velocity_p"], c["spin_p"], c["velocity_q"], c["spin_q"])
    got = motions(c)
    normal = c["normal"]
    curv_p = matrices.sphere_curvature(normal, c["radius_p"])
    curv_q = matrices.sphere_curvature(normal, c["radius_q"])
    pairs_ = {
        "deformation": matrices.deformation_matrix(c["arm_p"], c["arm_q"]),
        "rolling_1": matrices.rolling_1_matrix(normal),
        "rolling_2": matrices.rolling_2_matrix(c["arm_p"], c["arm_q"]),
        "rolling_3": matrices.rolling_3_matrix(c["arm_p"], c["arm_q"], normal, curv_p, curv_q),
    }
    rigid = matrices.rigid_matrix(c["arm_p"], c["arm_q"]) @ m
    got_rigid = np.concatenate([got["rigid_velocity"], np.atleast_1d(got["rigid_spin"])])
    if d == 3:
        pairs_["twisting"] = matrices.twisting_matrix(normal)
    for name, a in pairs_.items():
        expected = (a @ m).reshape(np.shape(got[name]))
        scale = np.abs(a).max() * np.abs(m).max()
        assert_close(got[name], expected, scale)
    assert_close(got_rigid, rigid, np.abs(m).max() * 10)


@pytest.mark.parametrize("d", [3, 2])
def test_ranks_table_1(d):
    """Table 1: ranks 6, 3, 2, 3, 2, 1; rolling_1 with twisting 3; deformation with rolling_1
    (or rolling_3) 5. In the plane: rigid 3, deformation 2, rolling 1, and deformation with
    either rolling 3, all the objective motions there (Section 3)."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        n = rng.normal(size=d)
        n /= np.linalg.norm(n)
        rp, rq = 0.7 * n + 0.1 * rng.normal(size=d), -0.2 * n + 0.05 * rng.normal(size=d)
        kp, kq = matrices.sphere_curvature(n, 0.7), matrices.sphere_curvature(n, 0.2)
        rank = np.linalg.matrix_rank
        a_def = matrices.deformation_matrix(rp, rq)
        a_r1 = matrices.rolling_1_matrix(n)
        a_r3 = matrices.rolling_3_matrix(rp, rq, n, kp, kq)
        assert rank(matrices.rigid_matrix(rp, rq)) == (6 if d == 3 else 3)
        assert rank(a_def) == d
        assert rank(matrices.rolling_2_matrix(rp, rq)) == d
        assert rank(a_r1) == (2 if d == 3 else 1)
        assert rank(a_r3) == (2 if d == 3 else 1)
        assert rank(np.vstack([a_def, a_r1])) == (5 if d == 3 else 3)
        assert rank(np.vstack([a_def, a_r3])) == (5 if d == 3 else 3)
        if d == 3:
            a_tw = matrices.twisting_matrix(n)
            assert rank(a_tw) == 1
            assert rank(np.vstack([a_r1, a_tw])) == 3
            # deformation, Type 1 rolling and twisting span all six objective motions
            assert rank(np.vstack([a_def, a_r1, a_tw])) == 6
            # erratum 6: Type 3 is a combination of Type 1 and the deformation, so it never
            # completes them; twisting completes deformation and Type 3
            assert rank(np.vstack([a_def, a_r1, a_r3])) == 5
            assert rank(np.vstack([a_def, a_r3, a_tw])) == 6


@pytest.mark.parametrize("d", [3, 2])
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_relabelling_p_and_q(d, data):
    """Swapping the labels flips n, v_def, sliding, rolling_1; keeps the normal deformation,
    twisting, rolling_3 (an average of two rates), rolling_2 and the rigid motion."""
    c = data.draw(pairs(d))
    swapped = dict(c)
    for a, b in (("arm", None), ("velocity", None), ("spin", None), ("radius", None)):
        swapped[f"{a}_p"], swapped[f"{a}_q"] = c[f"{a}_q"], c[f"{a}_p"]
    swapped["normal"] = -c["normal"]
    x, y = motions(c), motions(swapped)
    for name in ("deformation", "sliding", "rolling_1"):
        assert_close(y[name], -x[name], 10)
    for name in ("normal_deformation", "twisting", "rolling_3", "rigid_velocity", "rigid_spin"):
        if name in x:
            assert_close(y[name], x[name], 10)
    assert_close_rolling_2(y["rolling_2"], x["rolling_2"], c)


@settings(max_examples=100, deadline=None)
@given(c=pairs(2))
def test_planar_kernels_agree_with_3d_on_embedded_data(c):
    """2D kernels give the in-plane parts of the 3D kernels on the same scene embedded at z = 0."""
    def embed(v):
        return np.append(v, 0.0)

    c3 = {k: embed(v) if np.ndim(v) == 1 else v for k, v in c.items()}
    c3["spin_p"], c3["spin_q"] = np.array([0, 0, c["spin_p"]]), np.array([0, 0, c["spin_q"]])
    a2, a3 = motions(c), motions(c3)
    for name in ("rigid_velocity", "deformation", "sliding", "rolling_3"):
        assert_close(a3[name][:2], a2[name], 10)
        assert a3[name][2] == 0
    # Type 2: the x and y scalars agree (NaN where l lies along that axis); z is zero in-plane.
    assert_close_rolling_2(a3["rolling_2"][:2], a2["rolling_2"], c)
    np.testing.assert_array_equal(np.isnan(a3["rolling_2"][:2]), np.isnan(a2["rolling_2"]))
    assert a3["rolling_2"][2] == 0
    for name in ("rigid_spin", "rolling_1"):
        assert_close(a3[name][2], a2[name], 10)
        np.testing.assert_array_equal(a3[name][:2], 0)
    assert_close(a3["normal_deformation"], a2["normal_deformation"], 10)
    assert a3["twisting"] == 0


def iwashita_oda(c):
    """Iwashita & Oda (1998) disk rolling, eq. 35-37, along t (counter-clockwise about p)."""
    normal = c["normal"]
    t = np.array([-normal[1], normal[0]])
    rp, rq = c["radius_p"], c["radius_q"]
    pair_spin = (c["velocity_q"] - c["velocity_p"]) @ t / (rp + rq)  # eq. 37
    return 0.5 * (rp * (c["spin_p"] - pair_spin) - rq * (c["spin_q"] - pair_spin))  # eq. 36


@settings(max_examples=150, deadline=None)
@given(c=pairs(2, centred=True), equal=st.booleans())
def test_rolling_2_reduces_to_iwashita_oda(c, equal):
    """Eq. 35-37: for disks with centre reference points, Type 2 rolling is Iwashita-Oda rolling
    along t where the radii are equal or there is no normal relative velocity."""
    if equal:
        c = dict(c, radius_q=c["radius_p"], arm_q=-c["radius_p"] * c["normal"])
    else:  # remove the normal relative velocity
        dv = c["velocity_q"] - c["velocity_p"]
        c = dict(c, velocity_q=c["velocity_q"] - (dv @ c["normal"]) * c["normal"])
    normal = c["normal"]
    assume(np.abs(normal).min() > 1e-3)  # both components exist
    t = np.array([-normal[1], normal[0]])
    roll2 = motions(c)["rolling_2"]
    # Each component is the e_i component of the vector v_IO t.
    assert_close_rolling_2(roll2, iwashita_oda(c) * t, c)


@settings(max_examples=150, deadline=None)
@given(c=pairs(3, centred=True))
def test_rolling_2_of_spheres_collapses_to_a_vector(c):
    """Erratum 3: for touching spheres with centre reference points,
    v_roll2 = -v_roll3 - (R^p - R^q)/(2 L) (v_def . n) n."""
    got = motions(c)
    length = c["radius_p"] + c["radius_q"]
    expected = -got["rolling_3"] - (c["radius_p"] - c["radius_q"]) / (2 * length) * got["normal_deformation"] * c["normal"]
    assert_close_rolling_2(got["rolling_2"], expected, c)


def test_rolling_2_nan_where_branch_is_parallel_to_an_axis():
    zeros = np.zeros(3)
    arm_p, arm_q = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -0.5])  # l along z
    out = kin.rolling_2(np.ones(3), np.ones(3), arm_p, zeros, zeros, arm_q)
    assert np.isnan(out[2]) and np.isfinite(out[:2]).all()


def test_rolling_3_flat_faces_is_nan_and_sphere_on_wall_is_finite():
    n = np.array([0.0, 0.0, 1.0])
    r1, sl = np.array([0.3, -0.2, 0.0]), np.array([0.01, 0.02, 0.0])
    assert np.isnan(kin.rolling_3_spheres(r1, sl, n, np.inf, np.inf)).all()
    on_wall = kin.rolling_3_spheres(r1, sl, n, 0.5, np.inf)
    # sphere on a wall: R (v_roll1 x n) - v_t / 2
    np.testing.assert_allclose(on_wall, 0.5 * np.cross(r1, n) - sl / 2)
    # the same through the general path: a zero curvature tensor for the wall
    general = kin.rolling_3(r1, sl, n, matrices.sphere_curvature(n, 0.5), np.zeros((3, 3)))
    np.testing.assert_allclose(general, on_wall)
    # parallel cylinders (rank 1): undefined
    cyl = np.diag([1.0, 0.0, 0.0])
    assert np.isnan(kin.rolling_3(r1, sl, n, cyl, 2 * cyl)).all()


@settings(max_examples=100, deadline=None)
@given(c=pairs(3), data=st.data())
def test_rolling_3_general_curvature_matches_eq_44(c, data):
    """The symmetric form equals eq. 44 (reconstructed) for any two convex curvature tensors."""
    n = c["normal"]
    p = np.eye(3) - np.outer(n, n)

    def tensor():
        a = data.draw(vectors(3, 1.0))
        b = data.draw(vectors(3, 1.0))
        m = p @ (np.outer(a, a) + np.outer(b, b) + 0.5 * np.eye(3)) @ p
        return m

    kp, kq = tensor(), tensor()
    got = motions(c)
    r3 = kin.rolling_3(got["rolling_1"], got["sliding"], n, kp, kq)
    h = np.linalg.pinv(kp + kq, rcond=1e-10)
    eq44 = h @ (np.cross(got["rolling_1"], n) + kq @ got["sliding"]) - got["sliding"] / 2
    assert_close(r3, eq44, 1e3 * (1 + np.abs(eq44).max()))
    # and equals the other grouping, H (v_roll1 x n - K^p v_t) + v_t / 2
    other = h @ (np.cross(got["rolling_1"], n) - kp @ got["sliding"]) + got["sliding"] / 2
    assert_close(r3, other, 1e3 * (1 + np.abs(eq44).max()))
