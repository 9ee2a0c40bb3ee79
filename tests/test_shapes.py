"""Normals and curvature tensors of ellipsoids and superquadrics (``fabric.kinematics.shapes``)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fabric.errors import ContractError
from fabric.kinematics import shapes

from .strategies import normals

EPS = np.finfo(np.float64).eps

semi_axes = hnp.arrays(np.float64, (3,), elements=st.floats(-3.0, -2.0)).map(lambda e: 10.0**e)  # 1-10 mm
blockiness = hnp.arrays(np.float64, (2,), elements=st.floats(2.0, 8.0))
quaternions = hnp.arrays(np.float64, (4,), elements=st.floats(-1.0, 1.0)).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(lambda q: q / np.linalg.norm(q))


def _off_planes(direction):
    """``direction`` with every component at least 0.2 in size (off the body's coordinate planes)."""
    return np.where(np.abs(direction) < 0.2, np.where(direction < 0, -0.2, 0.2), direction)


def _on_surface(direction, axes, n=None):
    """The body-frame point of the surface along ``direction`` from the centre (F = 1)."""
    value = shapes.implicit_derivatives(direction, axes, n)[0]
    exponent = 2.0 if n is None else n[0]  # F is homogeneous of degree n1
    return direction / value ** (1.0 / exponent)


@settings(deadline=None)  # (the first call imports scipy)
@given(normals(), st.floats(-3.0, -1.0).map(lambda e: 10.0**e), quaternions)
def test_a_sphere_has_the_curvature_of_a_sphere(direction, radius, orientation):
    """a = b = c = R: K = (I - n n) / R and the normal is radial, for any orientation; a
    superquadric with n1 = n2 = 2 is the same ellipsoid."""
    axes = np.full(3, radius)
    point = radius * direction
    expected = (np.eye(3) - np.outer(direction, direction)) / radius
    for kw in (dict(), dict(blockiness=np.array([2.0, 2.0]))):
        k = shapes.curvature_tensor(point, axes, orientation=orientation, **kw)
        np.testing.assert_allclose(k, expected, rtol=0, atol=64 * EPS / radius)
        np.testing.assert_allclose(shapes.surface_normal(point, axes, orientation=orientation, **kw),
                                   direction, rtol=0, atol=64 * EPS)
        # inside, at half the radius: the level surface through the point, a sphere of R/2
        k = shapes.curvature_tensor(0.5 * point, axes, orientation=orientation, **kw)
        np.testing.assert_allclose(k, 2.0 * expected, rtol=0, atol=128 * EPS / radius)


def test_the_ellipsoid_curvatures_at_the_ends_of_its_axes():
    """At (a, 0, 0) the principal curvatures are a/b^2 (along y) and a/c^2 (along z), and
    likewise at the other ends: the closed form."""
    a, b, c = 3e-3, 2e-3, 1.5e-3
    axes = np.array([a, b, c])
    ends = np.array([[a, 0, 0], [0, b, 0], [0, 0, c], [-a, 0, 0]])
    expected = np.array([np.diag([0, a / b**2, a / c**2]), np.diag([b / a**2, 0, b / c**2]),
                         np.diag([c / a**2, c / b**2, 0]), np.diag([0, a / b**2, a / c**2])])
    for n in (None, np.array([2.0, 2.0])):
        np.testing.assert_allclose(shapes.curvature_tensor(ends, axes, n), expected, rtol=0, atol=16 * EPS / c)
        np.testing.assert_allclose(shapes.surface_normal(ends, axes, n), ends / np.abs(ends).sum(-1)[:, None],
                                   atol=16 * EPS)


def test_a_blocky_face_is_flat_at_its_centre_and_the_cylinder_pole_is_undefined():
    """n1 = 4: |z/c|^4 has zero second derivative at z = 0 along the face... at (0, 0, c) the
    in-plane part contributes |y|^(n1 - 2) -> 0: zero curvature. n1 = 2 < n2 there is not
    twice differentiable (NaN)."""
    axes = np.array([3.0, 2.0, 1.5])
    pole = np.array([0.0, 0.0, 1.5])
    np.testing.assert_array_equal(shapes.curvature_tensor(pole, axes, np.array([4.0, 3.0])), np.zeros((3, 3)))
    # a hair off the axis: no overflow of u^(n1/n2 - 2) (numpy warnings are errors here), and the same limit
    near = shapes.curvature_tensor(pole + [1e-44, 1e-44, 0.0], axes, np.array([7.25, 7.25]))
    np.testing.assert_allclose(near, np.zeros((3, 3)), rtol=0, atol=1e-12)  # (|y|^(n1 - 2): 1e-233 here)
    assert np.isnan(shapes.curvature_tensor(pole, axes, np.array([2.0, 3.0]))).all()


@settings(max_examples=50, deadline=None)
@given(normals(), semi_axes, blockiness, quaternions, quaternions)
def test_normal_and_curvature_are_frame_indifferent(direction, axes, n, orientation, turn):
    """Turning the particle and the point by Q turns the normal by Q and K into Q K Q^T.
    Points stay off the body's coordinate planes, where |y_i|^(n - 2) makes K only Hoelder
    continuous for 2 < n < 3 (a rounding of 1e-18 in y_i changes K by 1e-9 at n = 2.5)."""
    direction = _off_planes(direction)
    point = shapes.rotation_matrices(orientation) @ _on_surface(direction, axes, n)
    q = shapes.rotation_matrices(turn)
    # the turned orientation: the product of quaternions turn * orientation, as matrices
    w1, v1, w2, v2 = turn[0], turn[1:], orientation[0], orientation[1:]
    turned = np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])
    k = shapes.curvature_tensor(point, axes, n, orientation)
    assume(np.isfinite(k).all())  # (NaN only on the axis of n1 = 2 < n2: not twice differentiable there)
    k_turned = shapes.curvature_tensor(q @ point, axes, n, turned)
    scale = 1.0 / axes.min()
    np.testing.assert_allclose(k_turned, q @ k @ q.T, rtol=0, atol=1e-12 * scale)
    normal = shapes.surface_normal(point, axes, n, orientation)
    np.testing.assert_allclose(shapes.surface_normal(q @ point, axes, n, turned), q @ normal, rtol=0, atol=1e-12)
    # tangent, symmetric, positive semi-definite (convex)
    np.testing.assert_allclose(k @ normal, 0.0, atol=1e-12 * scale)
    np.testing.assert_array_equal(k, k.T)
    assert np.linalg.eigvalsh(k).min() >= -1e-12 * scale


@settings(max_examples=30, deadline=None)
@given(normals(), blockiness)
def test_gradient_and_hessian_match_central_differences_of_the_shape_function(direction, n):
    """Central differences of F in scaled units (semi-axes 1-3, away from the coordinate
    planes where |y|^n is least smooth): with step h = 1e-4 the truncation error is
    h^2/6 F''' ~ 2e-9 F''' (gradient) and h^2/12 F'''' (Hessian), the rounding 2 eps F / h^2
    ~ 4e-8 (Hessian): 1e-6 of the largest entry bounds both with margin."""
    direction = _off_planes(direction)
    axes = np.array([3.0, 2.0, 1.0])
    y = _on_surface(direction, axes, n)
    _, gradient, hessian = shapes.implicit_derivatives(y, axes, n)
    h = 1e-4
    steps = h * np.eye(3)

    def f(p):
        return shapes.implicit_derivatives(p, axes, n)[0]

    fd_gradient = np.array([(f(y + s) - f(y - s)) / (2 * h) for s in steps])
    fd_hessian = np.array([[(f(y + s + t) - f(y + s - t) - f(y - s + t) + f(y - s - t)) / (4 * h * h)
                            for t in steps] for s in steps])
    np.testing.assert_allclose(gradient, fd_gradient, rtol=0, atol=1e-6 * np.abs(gradient).max())
    np.testing.assert_allclose(hessian, fd_hessian, rtol=0, atol=1e-6 * np.abs(hessian).max())


@settings(deadline=None)
@given(normals(), semi_axes, quaternions)
def test_the_ellipsoid_support_point_has_the_given_normal(normal, axes, orientation):
    point = shapes.ellipsoid_support(normal, axes, orientation)
    body = shapes.rotation_matrices(orientation).T @ point
    assert abs(shapes.implicit_derivatives(body, axes)[0] - 1.0) < 16 * EPS
    np.testing.assert_allclose(shapes.surface_normal(point, axes, None, orientation), normal, rtol=0, atol=1e-12)


def test_shapes_that_are_not_convex_and_smooth_are_refused():
    with pytest.raises(ContractError, match="semi-axes must be positive"):
        shapes.curvature_tensor(np.ones(3), np.array([1.0, 0.0, 1.0]))
    with pytest.raises(ContractError, match="blockiness n1, n2 must be >= 2"):
        shapes.curvature_tensor(np.ones(3), np.ones(3), np.array([1.5, 2.0]))
