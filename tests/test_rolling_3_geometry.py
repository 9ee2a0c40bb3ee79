"""Type 3 rolling against geometry (eq. 44 derived from its definition).

"The average of the rates at which the two points of contact move across the two
rolling surfaces": two spheres move rigidly for a small time +-dt (exact rotations);
the contact point on each surface is found again and expressed in each body's own
frame; its central-difference rate, mapped back to space, is the rate at which the
contact point moves across that surface. Their average must match ``rolling_3``, with
the error falling as dt^2 (the order of the central difference), not merely below a
loose tolerance.
"""

import numpy as np
import pytest
import xarray as xr
from scipy.spatial.transform import Rotation

import fabric
from fabric import kinematics as kin


def _contact_points_in_body_frames(state, t, radius_p, radius_q):
    """Body-frame positions of the contact point on each sphere surface at time t.

    Each sphere's surface point nearest the other: ``x^p + a n`` and ``x^q - b n``
    with n along the line of centres and the surfaces' radii a, b fixed.
    """
    xp = state["xp"] + t * state["vp"]
    xq = state["xq"] + t * state["vq"]
    rot_p = Rotation.from_rotvec(t * state["wp"]).as_matrix()
    rot_q = Rotation.from_rotvec(t * state["wq"]).as_matrix()
    n = (xq - xp) / np.linalg.norm(xq - xp)
    return rot_p.T @ (radius_p * n), rot_q.T @ (-radius_q * n)


def surface_rates(state, dt, radius_p, radius_q):
    """Central-difference rates of the contact points across the surfaces, in space at t = 0."""
    plus = _contact_points_in_body_frames(state, dt, radius_p, radius_q)
    minus = _contact_points_in_body_frames(state, -dt, radius_p, radius_q)
    return [(a - b) / (2 * dt) for a, b in zip(plus, minus)]


def random_state(rng, radius_p, radius_q, overlap=0.0):
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    xp = rng.normal(size=3)
    return dict(
        n=n,
        xp=xp,
        xq=xp + (radius_p + radius_q - overlap) * n,
        vp=rng.normal(size=3),
        vq=rng.normal(size=3),
        wp=rng.normal(size=3),
        wq=rng.normal(size=3),
    )


def kernel_rolling_3(state, arm_p, arm_q, radius_p, radius_q):
    s, n = state, state["n"]
    d = kin.deformation(s["vp"], s["wp"], arm_p, s["vq"], s["wq"], arm_q)
    _, sliding = kin.split_deformation(d, n)
    r1 = kin.rolling_1(s["wp"], s["wq"], n)
    return kin.rolling_3_spheres(r1, sliding, n, radius_p, radius_q)


@pytest.mark.parametrize("radius_p, radius_q", [(1.0, 1.0), (1.0, 0.3), (0.05, 5.0), (2.0, 0.02)])
def test_touching_spheres_second_order(radius_p, radius_q):
    rng = np.random.default_rng(int(1000 * radius_p + radius_q))
    for _ in range(5):
        s = random_state(rng, radius_p, radius_q)
        expected = kernel_rolling_3(s, radius_p * s["n"], -radius_q * s["n"], radius_p, radius_q)
        errors = []
        dts = [1e-2, 5e-3, 2.5e-3, 1.25e-3]
        for dt in dts:
            u_p, u_q = surface_rates(s, dt, radius_p, radius_q)
            # Only the tangential parts are motion across the surface.
            average = 0.5 * (u_p + u_q)
            average -= (average @ s["n"]) * s["n"]
            errors.append(np.linalg.norm(average - expected))
        orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
        assert np.all(orders > 1.8), (errors, orders)
        assert errors[-1] < 1e-4 * (1 + np.linalg.norm(expected))


def test_surface_rates_satisfy_the_kinematic_relations():
    """u_p - u_q = v_t and K^p u_p + K^q u_q = v_roll1 x n (erratum 4), by finite differences."""
    rng = np.random.default_rng(11)
    radius_p, radius_q = 0.8, 0.3
    s = random_state(rng, radius_p, radius_q)
    n = s["n"]
    p = np.eye(3) - np.outer(n, n)
    u_p, u_q = (p @ u for u in surface_rates(s, 1e-4, radius_p, radius_q))
    d = kin.deformation(s["vp"], s["wp"], radius_p * n, s["vq"], s["wq"], -radius_q * n)
    _, sliding = kin.split_deformation(d, n)
    r1 = kin.rolling_1(s["wp"], s["wq"], n)
    np.testing.assert_allclose(u_p - u_q, sliding, atol=1e-6)
    np.testing.assert_allclose(u_p / radius_p + u_q / radius_q, np.cross(r1, n), atol=1e-6)


@pytest.mark.parametrize("overlap_fraction", [0.01, 0.05])
def test_overlapping_spheres_effective_radii_exact(overlap_fraction):
    """Erratum 5: with the contact point dividing the centre distance in the ratio R^p : R^q
    and the effective radii a = R^p L/(R^p+R^q), b = R^q L/(R^p+R^q), Type 3 is exact
    (second-order convergence); the true radii at that point leave an O(overlap/R) error."""
    rng = np.random.default_rng(5)
    radius_p, radius_q = 1.0, 0.4
    overlap = overlap_fraction * radius_q
    s = random_state(rng, radius_p, radius_q, overlap)
    length = radius_p + radius_q - overlap
    a, b = radius_p * length / (radius_p + radius_q), radius_q * length / (radius_p + radius_q)
    n = s["n"]
    ds = xr.Dataset(
        {
            "normal": ("i", n),
            "arm_p": ("i", a * n),
            "arm_q": ("i", -b * n),
            "velocity_p": ("i", s["vp"]),
            "velocity_q": ("i", s["vq"]),
            "spin_p": ("i", s["wp"]),
            "spin_q": ("i", s["wq"]),
            "radius_p": ((), radius_p),
            "radius_q": ((), radius_q),
            "overlap": ((), overlap),
        },
        coords={"i": ["x", "y", "z"]},
    ).expand_dims(contact=1)
    effective = fabric.decompose(ds, ["rolling_3"])["rolling_3"].values[0]
    nominal = fabric.decompose(ds, ["rolling_3"], effective_radii=False)["rolling_3"].values[0]
    errors = []
    for dt in [4e-3, 2e-3, 1e-3]:
        u_p, u_q = surface_rates(s, dt, a, b)
        average = 0.5 * (u_p + u_q)
        average -= (average @ n) * n
        errors.append(np.linalg.norm(average - effective))
    assert np.log2(errors[0] / errors[1]) > 1.8 and np.log2(errors[1] / errors[2]) > 1.8
    # The nominal radii are off by a fraction of the order of overlap / radius.
    relative = np.linalg.norm(nominal - average) / np.linalg.norm(average)
    assert relative < 10 * overlap_fraction
    assert relative > 100 * errors[-1] / np.linalg.norm(average)  # a real, non-converging error


def test_equal_disks_fixed_centres_type_3_opposite_to_type_2():
    """Section 2.4.3 and erratum 4: for equal disks with fixed centres Type 3 = -Type 2."""
    rng = np.random.default_rng(2)
    for _ in range(10):
        theta = rng.uniform(0.1, 1.4)
        n = np.array([np.cos(theta), np.sin(theta)])
        r = 0.6
        zero = np.zeros(2)
        wp, wq = rng.normal(), rng.normal()
        d = kin.deformation(zero, wp, r * n, zero, wq, -r * n)
        _, sliding = kin.split_deformation(d, n)
        r3 = kin.rolling_3_spheres(kin.rolling_1(wp, wq, n), sliding, n, r, r)
        r2 = kin.rolling_2(zero, wp, r * n, zero, wq, -r * n)
        np.testing.assert_allclose(r3, -r2, atol=1e-14)
