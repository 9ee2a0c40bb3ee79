"""Where the methods fail: errors against 40-digit arithmetic, and the per-contact
condition numbers that ``fabric.decompose(..., diagnostics=True)`` reports.

Each test pins the behaviour: accurate where it should be; where the motion is
ill-conditioned, the condition number says by how much the data's own rounding is
amplified (checked by perturbing the inputs in 40-digit arithmetic); NaN where the motion
does not exist.
"""

import mpmath
import numpy as np
import pytest

import fabric
from fabric import kinematics as kin
from fabric.kinematics import conditioning as cond
from fabric.synthetic import random_contacts

mpmath.mp.dps = 40
M = mpmath.mpf


def mp_vec(v):
    return [M(float(x)) for x in v]


def mp_rolling_2(vp, wp, rp, vq, wq, rq):
    """Eq. 38-43 from their definitions, in 40 digits (independent of the kernel's algebra)."""
    l = [a - b for a, b in zip(mp_vec(rp), mp_vec(rq))]
    out = []
    for i in range(3):
        e = [M(0)] * 3
        e[i] = M(1)
        il = [l[k] - l[i] * e[k] for k in range(3)]  # eq. 38
        length = mpmath.sqrt(sum(x * x for x in il))
        if length == 0:
            out.append(np.nan)
            continue
        k = [x / length for x in il]  # eq. 39
        z = [k[1] * e[2] - k[2] * e[1], k[2] * e[0] - k[0] * e[2], k[0] * e[1] - k[1] * e[0]]  # eq. 40
        dot = lambda a, b: sum(x * y for x, y in zip(a, b))  # noqa: E731
        dv = M(float(vq[i])) - M(float(vp[i]))
        pair_spin = dv / length
        value = (dot(mp_vec(rp), k) * (dot(mp_vec(wp), z) - pair_spin)
                 + dot(mp_vec(rq), k) * (dot(mp_vec(wq), z) - pair_spin)) / 2  # eq. 43
        out.append(float(value))
    return np.array(out)


def mp_deformation(vp, wp, rp, vq, wq, rq):
    def cross(a, b):
        return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]

    mq = [a + b for a, b in zip(mp_vec(vq), cross(mp_vec(wq), mp_vec(rq)))]
    mp_ = [a + b for a, b in zip(mp_vec(vp), cross(mp_vec(wp), mp_vec(rp)))]
    return np.array([float(a - b) for a, b in zip(mq, mp_)])


def contact_near_axis(angle, rng):
    """Branch vector at ``angle`` from e_z; reference points off the centres."""
    direction = np.array([np.sin(angle), 0.0, np.cos(angle)])
    rp = 0.5 * direction + np.array([0.1, 0.2, -0.05])
    rq = -0.4 * direction + np.array([0.1, 0.2, -0.05])
    return [rng.normal(size=3) for _ in range(2)], [rng.normal(size=3) for _ in range(2)], rp, rq


def perturbed(v, rng, size):
    """A normwise perturbation: each component moved by +-size |v| (as rounding leaves)."""
    v = np.asarray(v)
    return v + size * np.linalg.norm(v) * rng.choice([-1.0, 1.0], size=v.shape)


def test_rolling_2_near_an_axis_amplifies_the_data_rounding_and_is_flagged():
    """Branch vector at 1e-1 ... 1e-12 rad from e_z. The kernel's arithmetic stays accurate
    (it sums il^2 from the other components), but a normwise change of 1e-13 in the arms
    moves the z component by about 1e-13 / angle: the condition number says how much."""
    rng = np.random.default_rng(0)
    size = 1e-13
    for angle in 10.0 ** -np.arange(1, 13):
        (vp, vq), (wp, wq), rp, rq = contact_near_axis(angle, rng)
        reference = mp_rolling_2(vp, wp, rp, vq, wq, rq)
        got = kin.rolling_2(vp, wp, rp, vq, wq, rq)
        assert abs(got[2] - reference[2]) <= 1e-13 * abs(reference[2])  # exact inputs: accurate
        assert abs(got[0] - reference[0]) <= 1e-13 * abs(reference[0])
        condition = float(cond.rolling_2_condition(vp, wp, rp, vq, wq, rq))
        assert condition == pytest.approx(1 / np.sin(angle), rel=0.1, abs=10)
        # any normwise perturbation of the arms moves it by at most ~ condition * size ...
        moved = mp_rolling_2(vp, wp, perturbed(rp, rng, size), vq, wq, perturbed(rq, rng, size))
        assert abs(moved[2] - reference[2]) / abs(reference[2]) <= 10 * condition * size
        # ... and a shift of the contact point along x by size |l| (rounding of a position
        # at the scale of the branch) does move it that much: the amplification is real
        shift = np.array([size * np.linalg.norm(rp - rq), 0.0, 0.0])
        moved = mp_rolling_2(vp, wp, rp + shift, vq, wq, rq)
        change = abs(moved[2] - reference[2]) / abs(reference[2])
        assert 0.1 * condition * size <= change <= 10 * condition * size
    (vp, vq), (wp, wq), rp, rq = contact_near_axis(0.0, rng)
    assert np.isnan(kin.rolling_2(vp, wp, rp, vq, wq, rq)[2])  # on the axis: does not exist


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_deformation_cancellation_is_reported(dtype):
    """Relative motion tiny compared with the absolute velocities: v_def cancels, and the
    error of the dtype's arithmetic grows as the condition number says."""
    rng = np.random.default_rng(1)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    rp, rq = (0.5 * n).astype(dtype), (-0.5 * n).astype(dtype)
    eps = np.finfo(dtype).eps
    for relative in 10.0 ** -np.arange(0, 8):
        common = rng.normal(size=3)
        vp = common.astype(dtype)
        vq = (common + relative * rng.normal(size=3)).astype(dtype)
        wp = wq = np.zeros(3, dtype)
        reference = mp_deformation(vp, wp, rp, vq, wq, rq)
        got = kin.deformation(vp, wp, rp, vq, wq, rq)
        assert got.dtype == dtype
        error = np.abs(got - reference).max() / np.abs(reference).max()
        condition = float(cond.deformation_condition(vp, wp, rp, vq, wq, rq))
        expected = (np.linalg.norm(vp) + np.linalg.norm(vq)) / np.linalg.norm(reference)
        assert condition == pytest.approx(expected, rel=1e-3)
        assert condition > 0.1 / relative
        assert error <= 10 * eps * condition


@pytest.mark.parametrize("ratio", [1.0, 1e2, 1e4, 1e6])
def test_rolling_3_accurate_for_any_radius_ratio_and_on_a_wall(ratio):
    """Spheres: K^p + K^q = (1/R^p + 1/R^q) P never loses conditioning, whatever the ratio."""
    rng = np.random.default_rng(int(np.log10(ratio)))
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    r1 = np.cross(rng.normal(size=3), n)
    sliding = np.cross(rng.normal(size=3), n)
    for rp, rq in ((1.0, ratio), (ratio, 1.0), (1.0, np.inf)):
        got = kin.rolling_3_spheres(r1, sliding, n, rp, rq)
        kp, kq = M(0) if np.isinf(rp) else 1 / M(rp), M(0) if np.isinf(rq) else 1 / M(rq)
        turn = mp_vec(np.cross(r1, n))
        reference = np.array([float((t + (kq - kp) * M(float(s)) / 2) / (kp + kq))
                              for t, s in zip(turn, sliding)])
        np.testing.assert_allclose(got, reference, rtol=1e-14, atol=1e-15 * np.abs(reference).max())
    assert cond.rolling_3_condition(n, radius_p=1.0, radius_q=ratio) == 1.0
    assert cond.rolling_3_condition(n, radius_p=1.0, radius_q=np.inf) == 1.0
    assert np.isnan(kin.rolling_3_spheres(r1, sliding, n, np.inf, np.inf)).all()


def test_rolling_3_general_curvature_near_rank_loss():
    """Two cylinders whose axes close on each other: K^p + K^q loses rank; the condition number
    reports it, and past the rank tolerance Type 3 is NaN rather than a number."""
    n = np.array([0.0, 0.0, 1.0])
    r1, sliding = np.array([0.3, -0.1, 0.0]), np.array([0.01, 0.02, 0.0])
    kp = np.diag([1.0, 0.0, 0.0])
    for angle, finite in ((1e-1, True), (1e-4, True), (1e-9, False), (0.0, False)):
        axis = np.array([np.cos(angle), np.sin(angle), 0.0])
        kq = np.outer(axis, axis)
        condition = float(cond.rolling_3_condition(n, kp, kq))
        value = kin.rolling_3(r1, sliding, n, kp, kq)
        assert np.isfinite(value).all() == finite
        if finite:
            assert condition == pytest.approx(4 / angle**2, rel=0.05)
        else:
            assert condition == np.inf


def test_decompose_diagnostics_flag_the_unreliable_contacts():
    ds = random_contacts(1, 200, seed=3)
    # make contact 0 cancel: both particles share a large common velocity, tiny relative motion
    for name in ("velocity_p", "velocity_q"):
        ds[name][0, 0] = ds["velocity_p"][0, 0] * 0 + 1e3
    ds["velocity_q"][0, 0, 0] += 1e-12
    ds["spin_p"][0, 0] = 0.0
    ds["spin_q"][0, 0] = 0.0
    out = fabric.decompose(ds, diagnostics=True)
    condition = out["condition_deformation"]
    assert condition.attrs["units"] == "1"
    assert float(condition[0, 0]) > 1e12  # flagged: no digits left
    assert float(condition[0, 1:].max()) < 1e4  # the others are fine
    assert float(out["condition_rolling_3"].max()) == 1.0
    lazy = fabric.decompose(ds.chunk({"contact": 50}), diagnostics=True)
    np.testing.assert_array_equal(lazy["condition_rolling_2"].values, out["condition_rolling_2"].values)
    only = fabric.decompose(ds, ["rolling_1"], diagnostics=True)
    assert "condition_rolling_1" in only and "condition_deformation" not in only


@pytest.mark.parametrize("offset", [1e3, 1e4, 1e5, 1e6])
def test_float32_positions_far_from_the_origin(offset):
    """Two touching unit spheres 'offset' radii from the origin, positions stored in float32:
    the gathered normal loses eps32 * |x| / |l|, as the branch condition number says; the
    decomposition itself only sees the (relative) arms, so moving the origin changes
    nothing once the arms are given."""
    rng = np.random.default_rng(int(np.log10(offset)))
    errors, predicted = [], []
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        centre = offset * rng.normal(size=3) / np.sqrt(3)
        xp, xq = centre, centre + 2.0 * n
        stored_p, stored_q = xp.astype(np.float32), xq.astype(np.float32)
        branch = stored_q.astype(np.float64) - stored_p.astype(np.float64)
        got = branch / np.linalg.norm(branch)
        errors.append(np.linalg.norm(got - n))
        predicted.append(np.finfo(np.float32).eps * cond.branch_condition(xp, xq))
    errors, predicted = np.array(errors), np.array(predicted)
    assert np.all(errors <= predicted)  # the estimate bounds the loss ...
    assert np.median(errors) >= 0.05 * np.median(predicted)  # ... and it is real
    # in float32 itself the difference of neighbours is exact (Sterbenz): no extra loss
    np.testing.assert_array_equal((stored_q - stored_p).astype(np.float64), branch)

