"""Finite increments from two configurations (``fabric.kinematics.increments``, issue 17 item 4).

Tolerances: the kernel does a few tens of float64 operations per contact (quaternion
products, scipy's rotation-vector log and exp, the arcs), each rounding by at most one
unit of 2.2e-16 of its largest term; 64 eps of the motion's scale bounds their sum.
"""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from fabric.kinematics.increments import configuration_increments

from .strategies import normals, radii

EPS = np.finfo(float).eps
TOL = 64 * EPS


def quat(rotation):
    return rotation.as_quat(scalar_first=True)


@st.composite
def rotations(draw):
    return Rotation.from_rotvec(draw(normals()) * draw(st.floats(0.0, np.pi)))


@st.composite
def orbits(draw):
    """p fixed anywhere; q on it at normal n0, orbiting about an axis e orthogonal to n0."""
    n0 = draw(normals())
    e = np.cross(n0, draw(normals().filter(lambda v: abs(v @ n0) < 0.95)))
    e /= np.linalg.norm(e)
    a, b = draw(radii), draw(radii)
    return dict(n0=n0, e=e, a=a, b=b, rp=draw(rotations()), rq0=draw(rotations()))


def run(rp0, rq0, n0, rp1, rq1, n1, a, b):
    return configuration_increments(quat(rp0), quat(rq0), n0, quat(rp1), quat(rq1), n1, a, b)


def tangent_at_mid(o, alpha):
    """The orbit's direction of travel at its midpoint: e x n(alpha / 2)."""
    return np.cross(o["e"], Rotation.from_rotvec(0.5 * alpha * o["e"]).apply(o["n0"]))


@settings(max_examples=60, deadline=None)
@given(orbits(), st.floats(0.01, 0.95))
def test_rolling_without_slip_on_a_sphere_is_exact(o, fraction):
    """q rolls on a fixed p by an orbit angle alpha: q turns by alpha (a + b) / b about e; the
    contact point travels a alpha over both surfaces; nothing slides or twists."""
    a, b, e = o["a"], o["b"], o["e"]
    alpha = fraction * np.pi * b / (a + b)  # q's own turn stays below half a turn
    orbit = Rotation.from_rotvec(alpha * e)
    turn = Rotation.from_rotvec(alpha * (a + b) / b * e)
    inc = run(o["rp"], o["rq0"], o["n0"], o["rp"], turn * o["rq0"], orbit.apply(o["n0"]), a, b)
    assert np.allclose(inc["rolling_1"], alpha * (a + b) / b * e, rtol=0, atol=TOL * np.pi)
    assert abs(inc["twisting"]) <= TOL * np.pi
    assert np.allclose(inc["rolling_3"], a * alpha * tangent_at_mid(o, alpha), rtol=0, atol=TOL * np.pi * a)
    assert np.abs(inc["sliding"]).max() <= TOL * np.pi * (a + b)


@settings(max_examples=60, deadline=None)
@given(orbits(), st.floats(-3.1, 3.1))
def test_pure_twist_is_exact(o, angle):
    """q turns about the (fixed) normal by a known angle: twisting is that angle, nothing else moves."""
    twist = Rotation.from_rotvec(angle * o["n0"])
    inc = run(o["rp"], o["rq0"], o["n0"], o["rp"], twist * o["rq0"], o["n0"], o["a"], o["b"])
    assert abs(inc["twisting"] - angle) <= TOL * np.pi
    assert np.abs(inc["rolling_1"]).max() <= TOL * np.pi
    scale = TOL * np.pi * (o["a"] + o["b"])
    assert np.abs(inc["rolling_3"]).max() <= scale and np.abs(inc["sliding"]).max() <= scale


@settings(max_examples=60, deadline=None)
@given(orbits(), st.floats(0.01, 3.0))
def test_pure_sliding_along_a_great_circle_is_exact(o, alpha):
    """q orbits p by alpha without turning: it slides (a + b) alpha (the arc its centre and its
    material point at the contact run); the contact point runs a alpha over p and b alpha
    backwards over q, so Type 3 rolling is (a - b) alpha / 2; no rotation."""
    a, b = o["a"], o["b"]
    n1 = Rotation.from_rotvec(alpha * o["e"]).apply(o["n0"])
    inc = run(o["rp"], o["rq0"], o["n0"], o["rp"], o["rq0"], n1, a, b)
    t = tangent_at_mid(o, alpha)
    assert np.allclose(inc["sliding"], (a + b) * alpha * t, rtol=0, atol=TOL * np.pi * (a + b))
    assert np.allclose(inc["rolling_3"], 0.5 * (a - b) * alpha * t, rtol=0, atol=TOL * np.pi * (a + b))
    assert np.abs(inc["rolling_1"]).max() <= TOL * np.pi and abs(inc["twisting"]) <= TOL * np.pi


@st.composite
def intervals(draw):
    """Two configurations of a contact (orientations, normals and radii) inside the kernel's
    domain (its docstring): the contact point travels less than half a great circle over p and
    over q (body-frame normals not opposite) and the relative rotation turns by less than half a turn;
    at either limit the increment is undefined (a midpoint normal of zero length, a rotation
    vector of length pi in either sense). Kept 0.05 pi inside both limits."""
    c = dict(rp0=draw(rotations()), rq0=draw(rotations()), n0=draw(normals()),
             rp1=draw(rotations()), rq1=draw(rotations()), n1=draw(normals()),
             a=draw(radii), b=draw(radii))
    for r0, r1 in (("rp0", "rp1"), ("rq0", "rq1")):  # the contact point over p, over q
        nu0, nu1 = c[r0].inv().apply(c["n0"]), c[r1].inv().apply(c["n1"])
        assume(np.arccos(np.clip(nu0 @ nu1, -1, 1)) < 0.95 * np.pi)
    relative = (c["rp1"].inv() * c["rq1"]) * (c["rp0"].inv() * c["rq0"]).inv()  # M1 M0^T, M = R_p^T R_q
    assume(relative.magnitude() < 0.95 * np.pi)
    return c


def invariants(inc, n_mid):
    """What no observer may change: lengths, the twist, components along the midpoint
    normal and the vectors' mutual inner products."""
    vec = [inc[k] for k in ("rolling_1", "rolling_3", "sliding")]
    return np.array([inc["twisting"], *[v @ n_mid for v in vec],
                     *[vec[i] @ vec[j] for i in range(3) for j in range(i, 3)]])


def mid_normal(c):
    nu = c["rp0"].inv().apply(c["n0"]) + c["rp1"].inv().apply(c["n1"])
    half = c["rp0"] * Rotation.from_rotvec(0.5 * (c["rp0"].inv() * c["rp1"]).as_rotvec())
    return half.apply(nu / np.linalg.norm(nu))


def observed(c, q0, q1):
    return dict(c, rp0=q0 * c["rp0"], rq0=q0 * c["rq0"], n0=q0.apply(c["n0"]),
                rp1=q1 * c["rp1"], rq1=q1 * c["rq1"], n1=q1.apply(c["n1"]))


def increments_of(c):
    return run(c["rp0"], c["rq0"], c["n0"], c["rp1"], c["rq1"], c["n1"], c["a"], c["b"])


@settings(max_examples=80, deadline=None)
@given(intervals(), rotations(), rotations())
def test_objective_under_finite_rigid_motions_of_the_observer(c, q0, q1):
    """An observer rotated by Q0 at t0 and by another Q1 at t1 (translations do not enter:
    the increments read no position) sees the same twist, lengths and components along
    the midpoint normal; one fixed rotation Q turns the vectors by Q. Inside the kernel's domain
    for both observers: p turns by less than half a turn between the snapshots (the midpoint
    orientation that carries the vectors to the lab is undefined at half a turn)."""
    for r0, r1 in ((c["rp0"], c["rp1"]), (q0 * c["rp0"], q1 * c["rp1"]), (q0 * c["rp0"], q0 * c["rp1"])):
        assume((r0.inv() * r1).magnitude() < 0.95 * np.pi)
    base, seen = increments_of(c), increments_of(observed(c, q0, q1))
    scale = np.pi * (1 + c["a"] + c["b"]) ** 2
    assert np.allclose(invariants(seen, mid_normal(observed(c, q0, q1))), invariants(base, mid_normal(c)),
                       rtol=0, atol=4 * TOL * scale)
    fixed = increments_of(observed(c, q0, q0))
    for name in ("rolling_1", "rolling_3", "sliding"):
        assert np.allclose(fixed[name], q0.apply(base[name]), rtol=0, atol=4 * TOL * scale)


def test_broadcast_shapes_nan_and_walls():
    rng = np.random.default_rng(0)
    qs = Rotation.random(12, random_state=rng).as_quat(scalar_first=True).reshape(4, 3, 4)
    n = rng.normal(size=(2, 3, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    radius_q = np.ones(3)
    radius_q[1] = np.inf  # a wall
    qp0 = qs[0].copy()
    qp0[2, 0] = np.nan
    inc = configuration_increments(qp0, qs[1], n[0], qs[2], qs[3], n[1], 0.5, radius_q)
    assert inc["rolling_1"].shape == (3, 3) and inc["twisting"].shape == (3,)
    assert np.isfinite(inc["sliding"][0]).all()
    assert np.isnan(inc["sliding"][1]).all() and np.isnan(inc["twisting"][2])
    none = configuration_increments(np.empty((0, 4)), np.empty((0, 4)), np.empty((0, 3)),
                                    np.empty((0, 4)), np.empty((0, 4)), np.empty((0, 3)), 1.0, 1.0)
    assert none["rolling_3"].shape == (0, 3)


# ----------------------------------------------------------------------------- convergence
def spin_of(rotvec, rate):
    """w = J(theta) dtheta/dt, SO(3)'s left Jacobian (d/dt exp([theta]x) = [w]x exp([theta]x)),
    for (n, 3) arrays: J v = v + (1 - cos f)/f^2 theta x v + (f - sin f)/f^3 theta x (theta x v)."""
    phi = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    once = np.cross(rotvec, rate)
    return rate + (1 - np.cos(phi)) / phi**2 * once + (phi - np.sin(phi)) / phi**3 * np.cross(rotvec, once)


class SmoothMotion:
    """Two touching spheres: p at the origin turning by exp(A t + B t^2 + c), q's centre at
    (a + b) n(t), n(t) = exp(C t + D t^2 + c') exp(c')^-1 n0, q turning by exp(E t + F t^2 + c''):
    every rate in closed form (the constants c keep the rotation vectors off zero)."""

    def __init__(self, rng, a=1.0, b=0.6):
        self.a, self.b = a, b
        self.coef = {k: rng.normal(size=(3, 3)) for k in ("p", "n", "q")}
        self.n0 = np.array([0.0, 0.0, 1.0])

    def _rot(self, key, t):
        c1, c2, c0 = self.coef[key]
        t = np.asarray(t, float)[:, None]
        return c0 + c1 * t + c2 * t * t, c1 + 2 * c2 * t

    def state(self, t):
        (tp, dp), (tn, dn), (tq, dq) = (self._rot(k, t) for k in ("p", "n", "q"))
        n = (Rotation.from_rotvec(tn) * Rotation.from_rotvec(self.coef["n"][2]).inv()).apply(self.n0)
        return dict(rp=Rotation.from_rotvec(tp), rq=Rotation.from_rotvec(tq), n=n, wp=spin_of(tp, dp),
                    wq=spin_of(tq, dq), vq=(self.a + self.b) * np.cross(spin_of(tn, dn), n))

    def rates(self, t):
        from fabric.kinematics import deformation, rolling_1, rolling_3_spheres, split_deformation, twisting
        s = self.state(t)
        v_def = deformation(np.zeros(3), s["wp"], self.a * s["n"], s["vq"], s["wq"], -self.b * s["n"])
        sliding = split_deformation(v_def, s["n"])[1]
        roll = rolling_1(s["wp"], s["wq"], s["n"])
        return dict(rolling_1=roll, twisting=twisting(s["wp"], s["wq"], s["n"]), sliding=sliding,
                    rolling_3=rolling_3_spheres(roll, sliding, s["n"], self.a, self.b))

    def integrated(self, h, steps=2000):
        """The rates' integral over [0, h]: trapezoid of ``steps`` sub-steps, error ~ h^3 / (12 steps^2)."""
        t = np.linspace(0.0, h, steps + 1)
        return {k: np.trapezoid(v, t, axis=0) for k, v in self.rates(t).items()}

    def configuration(self, h):
        s = self.state([0.0, h])
        return {k: v[0] for k, v in configuration_increments(
            s["rp"][0].as_quat(scalar_first=True), s["rq"][0].as_quat(scalar_first=True), s["n"][0],
            s["rp"][1].as_quat(scalar_first=True), s["rq"][1].as_quat(scalar_first=True), s["n"][1],
            np.array([self.a]), np.array([self.b])).items()}


@pytest.mark.parametrize("seed", range(4))
def test_converge_to_the_integrated_rates_as_the_stride_shrinks(seed):
    """Both are midpoint-accurate approximations of the same motion, so they differ by
    O(h^3) over an interval h (the increments themselves are O(h)): the slope of
    log(difference) against log(h), fitted over strides 0.08 to 0.01 (a fit rather than each
    halving: one motion's leading coefficient may nearly vanish), must exceed 2.5 (the
    analysis says 3), for every motion."""
    motion = SmoothMotion(np.random.default_rng(seed))
    strides = np.array([0.08, 0.04, 0.02, 0.01])
    errors = {k: [] for k in ("rolling_1", "twisting", "rolling_3", "sliding")}
    for h in strides:
        exact, conf = motion.integrated(h), motion.configuration(h)
        for k in errors:
            errors[k].append(np.max(np.abs(conf[k] - exact[k])))
    for k, e in errors.items():
        slope = np.polyfit(np.log(strides), np.log(e), 1)[0]
        assert slope > 2.5, (k, e, slope)


# ----------------------------------------------------------------------------- in the plane
def polar(angle):
    return np.array([np.cos(angle), np.sin(angle)])


def perp(angle):
    """e_z x n(angle): the tangent at the normal of that angle."""
    return np.array([-np.sin(angle), np.cos(angle)])


@settings(max_examples=60, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi), radii, radii,
       st.floats(-0.95, 0.95))
def test_planar_rolling_without_slip_and_pure_sliding_are_exact(alpha0, theta_p, theta_q, a, b, fraction):
    """Disks: q rolls without slip on a fixed p by an orbit angle alpha (q turns alpha (a + b) / b),
    then q orbits by alpha without turning (pure sliding (a + b) alpha, Type 3 rolling
    (a - b) alpha / 2); both along the tangent at the midpoint normal."""
    alpha = fraction * np.pi * b / (a + b)  # q's own turn stays below half a turn
    n0, n1, t = polar(alpha0), polar(alpha0 + alpha), perp(alpha0 + alpha / 2)
    rolls = configuration_increments(theta_p, theta_q, n0, theta_p, theta_q + alpha * (a + b) / b, n1, a, b)
    assert set(rolls) == {"rolling_1", "rolling_3", "sliding"} and np.shape(rolls["rolling_1"]) == ()
    assert abs(rolls["rolling_1"] - alpha * (a + b) / b) <= TOL * np.pi
    assert np.allclose(rolls["rolling_3"], a * alpha * t, rtol=0, atol=TOL * np.pi * (a + b))
    assert np.abs(rolls["sliding"]).max() <= TOL * np.pi * (a + b)
    slides = configuration_increments(theta_p, theta_q, n0, theta_p, theta_q, n1, a, b)
    assert abs(slides["rolling_1"]) <= TOL * np.pi
    assert np.allclose(slides["sliding"], (a + b) * alpha * t, rtol=0, atol=TOL * np.pi * (a + b))
    assert np.allclose(slides["rolling_3"], 0.5 * (a - b) * alpha * t, rtol=0, atol=TOL * np.pi * (a + b))


@settings(max_examples=80, deadline=None)
@given(*[st.floats(-np.pi, np.pi)] * 6, radii, radii, st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi))
def test_planar_objective_under_finite_rotations_of_the_observer(alpha0, alpha1, tp0, tq0, tp1, tq1, a, b, q0, q1):
    """An observer turned by q0 at t0 and q1 at t1 (translations do not enter) sees the same turn
    and the same arcs along the midpoint tangent, which turns with the observer's mean turn
    (taken as q0 + wrap(q1 - q0) / 2, as the kernel takes the normal's). Inside the kernel's
    domain for both observers: the normal turns by less than half a turn (the midpoint tangent of
    two opposite normals is undefined), and so do the contact point over each disk and q relative
    to p (an arc or a turn of half a circle has either sense)."""
    for turn in (alpha1 - alpha0, alpha1 + q1 - alpha0 - q0, (alpha1 - tp1) - (alpha0 - tp0),
                 (alpha1 - tq1) - (alpha0 - tq0), (tq1 - tp1) - (tq0 - tp0)):
        assume(abs(np.angle(np.exp(1j * turn))) < 0.95 * np.pi)
    base = configuration_increments(tp0, tq0, polar(alpha0), tp1, tq1, polar(alpha1), a, b)
    seen = configuration_increments(tp0 + q0, tq0 + q0, polar(alpha0 + q0), tp1 + q1, tq1 + q1,
                                    polar(alpha1 + q1), a, b)
    scale = TOL * 8 * np.pi * (1 + a + b)
    assert abs(np.angle(np.exp(1j * (seen["rolling_1"] - base["rolling_1"])))) <= scale
    # the arcs: signed components along each one's own midpoint tangent; their lengths
    for name in ("rolling_3", "sliding"):
        assert abs(np.linalg.norm(seen[name]) - np.linalg.norm(base[name])) <= scale
        turn0 = alpha0 + 0.5 * np.angle(np.exp(1j * (alpha1 - alpha0)))
        turn1 = alpha0 + q0 + 0.5 * np.angle(np.exp(1j * (alpha1 + q1 - alpha0 - q0)))
        assert abs(seen[name] @ perp(turn1) - base[name] @ perp(turn0)) <= scale


class PlanarMotion:
    """Two touching disks: p at the origin turning by theta_p(t), q's centre at (a + b) n(alpha(t)),
    q turning by theta_q(t); quadratic angles, every rate in closed form."""

    def __init__(self, rng, a=1.0, b=0.6):
        self.a, self.b = a, b
        self.coef = {k: rng.normal(size=3) for k in ("p", "n", "q")}

    def _angle(self, key, t):
        c0, c1, c2 = self.coef[key]
        t = np.asarray(t, float)
        return c0 + c1 * t + c2 * t * t, c1 + 2 * c2 * t

    def rates(self, t):
        from fabric.kinematics import deformation, rolling_1, rolling_3_spheres, split_deformation
        (_, wp), (alpha, da), (_, wq) = (self._angle(k, t) for k in ("p", "n", "q"))
        n = np.stack([np.cos(alpha), np.sin(alpha)], axis=-1)
        vq = (self.a + self.b) * da[:, None] * np.stack([-n[:, 1], n[:, 0]], axis=-1)
        v_def = deformation(np.zeros(2), wp, self.a * n, vq, wq, -self.b * n)
        sliding = split_deformation(v_def, n)[1]
        roll = rolling_1(wp, wq, n)
        return dict(rolling_1=roll, sliding=sliding, rolling_3=rolling_3_spheres(roll, sliding, n, self.a, self.b))

    def integrated(self, h, steps=2000):
        t = np.linspace(0.0, h, steps + 1)
        return {k: np.trapezoid(v, t, axis=0) for k, v in self.rates(t).items()}

    def configuration(self, h):
        (tp, _), (alpha, _), (tq, _) = (self._angle(k, [0.0, h]) for k in ("p", "n", "q"))
        n = np.stack([np.cos(alpha), np.sin(alpha)], axis=-1)
        return configuration_increments(tp[0], tq[0], n[0], tp[1], tq[1], n[1], self.a, self.b)


@pytest.mark.parametrize("seed", range(4))
def test_planar_converge_to_the_integrated_rates_as_the_stride_shrinks(seed):
    """As in 3D: the turn and the arcs integrate the rates exactly (to the sub-steps'
    trapezoid, h^3 / (12 * 2000^2) of the second derivative), the vectors' direction along the
    midpoint tangent is the midpoint rule: O(h^3) over an interval h, fitted slope > 2.5; the
    one-step increment is the rates' mean over the step times h (slope of the increments 1)."""
    motion = PlanarMotion(np.random.default_rng(seed))
    strides = np.array([0.08, 0.04, 0.02, 0.01])
    errors = {k: [] for k in ("rolling_1", "rolling_3", "sliding")}
    for h in strides:
        exact, conf = motion.integrated(h), motion.configuration(h)
        for k in errors:
            errors[k].append(np.max(np.abs(conf[k] - exact[k])))
    assert max(errors["rolling_1"]) <= 1e-12  # a difference of angles: exact
    for k in ("rolling_3", "sliding"):
        slope = np.polyfit(np.log(strides), np.log(errors[k]), 1)[0]
        assert slope > 2.5, (k, errors[k], slope)
