"""Type 3 rolling between non-spherical particles against the contact point's path (issue 17, item 3).

No engine here writes contacting ellipsoids or superquadrics (LAMMPS 2022: ``atom_style
ellipsoid`` but its granular pair styles need ``radius``, i.e. spheres; LIGGGHTS 3.8 as built
here: "Invalid atom style" for ``superquadric``, "Surface model used without support for
superquadric particles"), so the case is constructed: a superquadric (or ellipsoid) p and
an ellipsoid q that touch at every instant, moving smoothly.

Construction, exact at every t: p moves and turns freely; the contact point runs along a
smooth path on p's surface, given in p's body frame by the superquadric's parametric angles;
the normal there is p's outward normal; q turns freely, and its contact point is the point
of q's surface whose outward normal is the opposite one (the ellipsoid's support mapping);
q's centre is placed so that the two points coincide. The rates (velocities of the centres,
spins) are derivatives of these closed-form paths, taken by the complex step
``f'(t) = Im f(t + i h) / h`` (h = 1e-20: no subtraction, exact to rounding), so the
decomposition's input is exact.

What is compared: Type 3 rolling is, by the paper's definition (Section 2.4.3), "the
average of the rates at which the two points of contact move across the two rolling
surfaces". The rate at which the contact point moves over p's surface is the velocity of
its body-frame position ``y_p(t) = R_p(t)^T (c(t) - x_p(t))``, mapped to the lab:
``u_p = R_p(t) dy_p/dt`` (= ``dc/dt`` less the material velocity of p at c). Central
differences of ``y_p`` at t +- h give it with an error ``h^2/6 y'''``; so the difference
between ``(u_p + u_q)/2`` from finite differences and ``fabric.decompose``'s ``rolling_3``
(eq. 44 with the curvature tensors from the shapes) must fall as h^2, if the curvature
tensors are right, and likewise ``u_p - u_q`` against ``sliding`` (eq. 45). A wrong
curvature leaves an error that does not fall with h.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import fabric
from fabric.kinematics import shapes

STEP = 1e-20  # complex step
P_AXES, P_BLOCKINESS = np.array([3e-3, 2e-3, 1.5e-3]), np.array([4.0, 3.0])
Q_AXES = np.array([2.5e-3, 1.2e-3, 1.8e-3])


def _quat_exp(r):
    """The unit quaternion of the rotation vector r (complex-safe: no abs)."""
    angle = np.sqrt((r * r).sum())
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * r / angle])


def _quat_mul(a, b):
    return np.concatenate([[a[0] * b[0] - a[1:] @ b[1:]], a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])])


def _matrix(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _superquadric_point(eta, psi, axes, n):
    """Parametric point of the superquadric's first octant (eta, psi in (0, pi/2)) and its
    outward body-frame normal (grad F, first octant: no abs, complex-safe)."""
    e1, e2 = 2.0 / n[0], 2.0 / n[1]
    a, b, c = axes
    y = np.array([a * np.cos(eta) ** e1 * np.cos(psi) ** e2, b * np.cos(eta) ** e1 * np.sin(psi) ** e2,
                  c * np.sin(eta) ** e1])
    ratio = n[0] / n[1]
    u = (y[0] / a) ** n[1] + (y[1] / b) ** n[1]
    grad = np.array([ratio * u ** (ratio - 1) * n[1] / a * (y[0] / a) ** (n[1] - 1),
                     ratio * u ** (ratio - 1) * n[1] / b * (y[1] / b) ** (n[1] - 1),
                     n[0] / c * (y[2] / c) ** (n[0] - 1)])
    return y, grad / np.sqrt((grad * grad).sum())


def _configuration(t, p_blockiness):
    """Centres, orientations (quaternions) and the contact point at time t (real or complex)."""
    x_p = np.array([1e-3, -2e-3, 0.5e-3]) + np.array([2e-3, 1e-3, -1e-3]) * t + np.array([-1e-3, 3e-3, 2e-3]) * t**2
    q_p = _quat_mul(_quat_mul(_quat_exp(np.array([0.7, -0.4, 1.1]) * t), _quat_exp(np.array([0.3, 0.5, -0.2]) * t**2)),
                    np.array([0.8, 0.2, -0.4, 0.4]) / np.linalg.norm([0.8, 0.2, -0.4, 0.4]))
    q_q = _quat_mul(_quat_exp(np.array([-0.5, 0.9, 0.3]) * t + np.array([0.2, 0.1, -0.6]) * t**2),
                    np.array([0.3, -0.7, 0.5, 0.4]) / np.linalg.norm([0.3, -0.7, 0.5, 0.4]))
    eta, psi = 0.6 + 0.3 * t - 0.2 * t**2, 0.5 + 0.4 * np.sin(t)
    r_p, r_q = _matrix(q_p), _matrix(q_q)
    if p_blockiness is None:  # an ellipsoid: the same parametrisation with n1 = n2 = 2
        y_p, m_p = _superquadric_point(eta, psi, P_AXES, np.array([2.0, 2.0]))
    else:
        y_p, m_p = _superquadric_point(eta, psi, P_AXES, p_blockiness)
    normal = r_p @ m_p
    m_q = -(r_q.T @ normal)  # q's outward normal at the contact, body frame
    y_q = Q_AXES**2 * m_q / np.sqrt((Q_AXES**2 * m_q * m_q).sum())
    contact = x_p + r_p @ y_p
    x_q = contact - r_q @ y_q
    return dict(x_p=x_p, x_q=x_q, q_p=q_p, q_q=q_q, r_p=r_p, r_q=r_q, contact=contact, normal=normal)


def _rates(t, p_blockiness):
    """The configuration at t and the exact rates (complex step): velocities and spins."""
    now = {k: np.real(v) for k, v in _configuration(t, p_blockiness).items()}
    moved = _configuration(t + 1j * STEP, p_blockiness)
    rates = {k: np.imag(v) / STEP for k, v in moved.items()}
    for side in "pq":
        spin = rates[f"r_{side}"] @ now[f"r_{side}"].T  # dR/dt R^T = [w]x
        now[f"spin_{side}"] = np.array([spin[2, 1], spin[0, 2], spin[1, 0]])
        now[f"velocity_{side}"] = rates[f"x_{side}"]
    return now


def _dataset(state, p_blockiness):
    """The snapshot as an engine would hand it over: frames through ``fabric.io.from_frames``."""
    rows = []
    for pid, side in ((1, "p"), (2, "q")):
        x, v, w, q = state[f"x_{side}"], state[f"velocity_{side}"], state[f"spin_{side}"], state[f"q_{side}"]
        axes = P_AXES if side == "p" else Q_AXES
        n = (P_BLOCKINESS if p_blockiness is not None else [2.0, 2.0]) if side == "p" else [2.0, 2.0]
        rows.append(dict(time=0.0, id=pid, x=x[0], y=x[1], z=x[2], vx=v[0], vy=v[1], vz=v[2], wx=w[0], wy=w[1],
                         wz=w[2], radius=axes.max(), qw=q[0], qx=q[1], qy=q[2], qz=q[3], semi_axis_x=axes[0],
                         semi_axis_y=axes[1], semi_axis_z=axes[2], blockiness_1=n[0], blockiness_2=n[1]))
    c = state["contact"]
    contacts = pd.DataFrame([dict(time=0.0, id1=1, id2=2, contact_point_x=c[0], contact_point_y=c[1],
                                  contact_point_z=c[2])])
    return fabric.io.from_frames(pd.DataFrame(rows), contacts, arms="contact_point")


def _path_rates(t, h, p_blockiness):
    """(u_p, u_q) by central differences of the contact point's body-frame positions."""
    ends = [{k: np.real(v) for k, v in _configuration(t + s, p_blockiness).items()} for s in (h, -h)]
    now = {k: np.real(v) for k, v in _configuration(t, p_blockiness).items()}
    out = []
    for side in "pq":
        body = [e[f"r_{side}"].T @ (e["contact"] - e[f"x_{side}"]) for e in ends]
        out.append(now[f"r_{side}"] @ (body[0] - body[1]) / (2 * h))
    return out


@pytest.mark.parametrize("p_blockiness", [P_BLOCKINESS, None], ids=["superquadric-ellipsoid", "ellipsoids"])
def test_type_3_rolling_is_the_average_rate_of_the_contact_point_over_the_two_surfaces(p_blockiness):
    t = 0.3
    state = _rates(t, p_blockiness)
    ds = _dataset(state, p_blockiness)
    # the construction touches: q's surface normal at the point is the opposite of p's, both unit
    np.testing.assert_allclose(ds["normal"].values[0, 0], state["normal"], rtol=0, atol=1e-12)
    out = fabric.decompose(ds, motions=["normal_deformation", "sliding", "rolling_3"])
    assert "shapes" in out["rolling_3"].attrs["curvature"]
    rolling, sliding = out["rolling_3"].values[0, 0], out["sliding"].values[0, 0]
    scale = np.linalg.norm(rolling) + np.linalg.norm(sliding)
    # surfaces that stay in touch do not approach: eq. 45's normal part is zero
    assert abs(float(out["normal_deformation"].values[0, 0])) < 1e-12 * scale
    steps = 0.04 / 2.0 ** np.arange(6)  # 0.04 ... 0.00125 (the motion's time scale is 1)
    errors = []
    for h in steps:
        u_p, u_q = _path_rates(t, h, p_blockiness)
        errors.append([np.linalg.norm(0.5 * (u_p + u_q) - rolling), np.linalg.norm(u_p - u_q - sliding)])
    errors = np.array(errors)
    slopes = [np.polyfit(np.log(steps), np.log(errors[:, k]), 1)[0] for k in range(2)]
    assert min(slopes) > 1.8, (slopes, errors)
    # and they converge on it: h^2/6 |d3y/dt3|, the path's third derivative a few 0.01 m s-3
    # here, is ~1e-8 m s-1 at h = 1.25e-3, 1e-4 of the rates (measured: 5e-6 relative)
    assert errors[-1].max() < 1e-4 * scale


def test_a_wrong_curvature_leaves_an_error_that_does_not_fall():
    """The check has teeth: the spheres' radii in place of the shapes (geometry="spheres",
    bounding radii) miss the path's rates by a fixed amount."""
    t, h = 0.3, 0.00125
    state = _rates(t, P_BLOCKINESS)
    ds = _dataset(state, P_BLOCKINESS)
    radius = ds["radius"].values[0]
    wrong = ds.assign(radius_p=(("time", "contact"), [[radius[0]]]), radius_q=(("time", "contact"), [[radius[1]]]))
    out = fabric.decompose(wrong, motions=["rolling_3"], geometry="spheres")
    u_p, u_q = _path_rates(t, h, P_BLOCKINESS)
    right = fabric.decompose(ds, motions=["rolling_3"])["rolling_3"].values[0, 0]
    fd = 0.5 * (u_p + u_q)
    assert np.linalg.norm(out["rolling_3"].values[0, 0] - fd) > 100 * np.linalg.norm(right - fd)


def test_shapes_on_dask_stay_lazy_and_equal_the_eager_result():
    from . import raise_if_dask_computes

    state = _rates(0.3, P_BLOCKINESS)
    ds = _dataset(state, P_BLOCKINESS)
    eager = fabric.decompose(ds, motions=["rolling_3"])
    # the contact coordinates p, q (one id per contact: which particle's shape) are read, once
    # each, as fabric.contacts.gather reads them; the shapes, arms and motions stay lazy
    with raise_if_dask_computes(max_computes=2):
        lazy = fabric.decompose(ds.chunk({"time": 1}), motions=["rolling_3"])
    assert lazy["rolling_3"].chunks is not None
    np.testing.assert_array_equal(lazy["rolling_3"].values, eager["rolling_3"].values)


def test_shape_curvatures_equal_the_kernel_at_the_contact_point():
    state = _rates(0.3, P_BLOCKINESS)
    ds = _dataset(state, P_BLOCKINESS)
    k = fabric.shapes.contact_curvatures(ds)
    arm_p = state["contact"] - state["x_p"]
    np.testing.assert_array_equal(k["curvature_p"].values[0, 0],
                                  shapes.curvature_tensor(arm_p, P_AXES, P_BLOCKINESS, state["q_p"]))
    assert k["curvature_q"].dims == ("time", "contact", "i", "j")


def test_spheres_given_as_shapes_roll_as_spheres():
    """Semi-axes all equal to the radius, any orientation: the shapes path equals the spheres' path."""
    ds = fabric.synthetic.random_contacts(3, 40, seed=3)
    n = ds.sizes["contact"]
    radii = np.concatenate([ds["radius_p"].values, ds["radius_q"].values], axis=1)  # particles 0..2n-1
    q = np.random.default_rng(3).normal(size=(3, 2 * n, 4))
    shaped = ds.assign_coords(particle=np.arange(2 * n), quaternion=list("wxyz")).assign(
        semi_axes=(("time", "particle", "i"), np.repeat(radii[..., None], 3, axis=-1)),
        orientation=(("time", "particle", "quaternion"), q / np.linalg.norm(q, axis=-1, keepdims=True)))
    from_shapes = fabric.decompose(shaped, motions=["rolling_3"])["rolling_3"]
    spheres = fabric.decompose(ds, motions=["rolling_3"])["rolling_3"]
    scale = float(np.abs(spheres).max())
    np.testing.assert_allclose(from_shapes.values, spheres.values, rtol=0, atol=1e-12 * scale)
    assert "radii" in fabric.decompose(shaped, motions=["rolling_3"], geometry="spheres")["rolling_3"].attrs["curvature"]


def test_shape_inputs_are_checked_with_clear_errors():
    state = _rates(0.3, P_BLOCKINESS)
    ds = _dataset(state, P_BLOCKINESS)
    assert {"semi_axes", "blockiness", "orientation"} <= set(ds.data_vars)
    assert not {"radius_p", "radius_q", "overlap"} & set(ds.data_vars)  # (those of spheres)
    with pytest.raises(fabric.MissingVariable, match="orientation"):
        fabric.decompose(ds.drop_vars("orientation"), motions=["rolling_3"])
    with pytest.raises(fabric.MissingVariable, match="orientation"):
        fabric.validate(ds.drop_vars("orientation"))
    particles = pd.DataFrame([dict(time=0.0, id=k, x=k * 1e-3, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, wx=0.0,
                                   wy=0.0, wz=0.0, radius=1e-3, qw=1.0, qx=0.0, qy=0.0, qz=0.0, semi_axis_x=1e-3,
                                   semi_axis_y=5e-4, semi_axis_z=5e-4) for k in (1, 2)])
    contacts = pd.DataFrame([dict(time=0.0, id1=1, id2=2, contact_point_x=1.5e-3, contact_point_y=0.0,
                                  contact_point_z=0.0)])
    with pytest.raises(fabric.FrameError, match="arms='contact_point'"):
        fabric.io.from_frames(particles, contacts)
    with pytest.raises(fabric.FrameError, match=r"\['semi_axis_z'\]"):
        fabric.io.from_frames(particles.drop(columns="semi_axis_z"), contacts, arms="contact_point")
    with pytest.raises(fabric.FrameError, match="semi_axes"):
        fabric.io.from_frames(particles.assign(semi_axis_y=0.0), contacts, arms="contact_point")
    with pytest.raises(fabric.FrameError, match="blockiness of at least 2"):
        fabric.io.from_frames(particles.assign(blockiness_1=1.5, blockiness_2=2.0), contacts, arms="contact_point")
    # the engine's normal, where given, is the normal (flipped onto p -> q)
    tilted = contacts.assign(id1=2, id2=1, normal_x=-0.8, normal_y=0.6, normal_z=0.0)
    ds = fabric.io.from_frames(particles, tilted, arms="contact_point")
    np.testing.assert_array_equal(ds["normal"].values[0, 0], [0.8, -0.6, 0.0])
    # without it, p's outward surface normal at the point: here the end of its long axis, +x
    ds = fabric.io.from_frames(particles, contacts, arms="contact_point")
    np.testing.assert_allclose(ds["normal"].values[0, 0], [1.0, 0.0, 0.0], rtol=0, atol=1e-15)


def test_an_archive_of_shaped_particles_decomposes_as_in_memory(tmp_path):
    """``fabric.pipeline.decompose_archive`` reads the particle shapes beside the contacts."""
    from fabric.pipeline import decompose_archive

    ds = _dataset(_rates(0.3, P_BLOCKINESS), P_BLOCKINESS)
    fabric.io.to_archive(ds, tmp_path / "shapes.nc")
    decompose_archive(tmp_path / "shapes.nc", tmp_path / "out.nc", motions=["rolling_3"], progress=False)
    with fabric.open_archive(tmp_path / "out.nc") as out:
        np.testing.assert_array_equal(out["rolling_3"].values, fabric.decompose(ds, motions=["rolling_3"])["rolling_3"].values)


def _turned(state, turn):
    """The state as an observer turned by the quaternion ``turn`` sees it (orientations: turn * q)."""
    state = dict(state)
    r = shapes.rotation_matrices(turn)
    for key in ("x_p", "x_q", "contact", "normal", "velocity_p", "velocity_q", "spin_p", "spin_q"):
        state[key] = r @ state[key]
    for side in "pq":
        state[f"q_{side}"] = _quat_mul(turn, state[f"q_{side}"])
    return state


def test_relabelling_p_and_q_keeps_type_3_rolling_and_flips_sliding():
    """The superquadric as id 2 and the ellipsoid as id 1: p is now the ellipsoid, so each
    curvature must follow its own particle; the average of the two rates is unchanged and
    the sliding (u_p - u_q) changes sign (Table 1's relabelling)."""
    state = _rates(0.3, P_BLOCKINESS)
    ds = _dataset(state, P_BLOCKINESS)
    relabelled = ds.assign_coords(particle=[2, 1]).sortby("particle")
    contacts = pd.DataFrame([dict(time=0.0, id1=1, id2=2, **{f"contact_point_{a}": c for a, c in
                                                              zip("xyz", state["contact"])})])
    frame = relabelled[["position", "velocity", "spin", "radius", "orientation", "semi_axes", "blockiness"]]
    particles = pd.DataFrame({
        "time": 0.0, "id": frame["particle"].values,
        **{a: frame["position"].values[0, :, k] for k, a in enumerate("xyz")},
        **{f"v{a}": frame["velocity"].values[0, :, k] for k, a in enumerate("xyz")},
        **{f"w{a}": frame["spin"].values[0, :, k] for k, a in enumerate("xyz")},
        "radius": frame["radius"].values[0],
        **{f"q{a}": frame["orientation"].values[0, :, k] for k, a in enumerate("wxyz")},
        **{f"semi_axis_{a}": frame["semi_axes"].values[0, :, k] for k, a in enumerate("xyz")},
        **{f"blockiness_{k + 1}": frame["blockiness"].values[0, :, k] for k in range(2)}})
    swapped = fabric.io.from_frames(particles, contacts, arms="contact_point")
    np.testing.assert_allclose(swapped["normal"].values[0, 0], -state["normal"], rtol=0, atol=1e-12)
    a = fabric.decompose(ds, motions=["sliding", "rolling_3"])
    b = fabric.decompose(swapped, motions=["sliding", "rolling_3"])
    scale = float(np.abs(a["rolling_3"]).max())
    np.testing.assert_allclose(b["rolling_3"].values, a["rolling_3"].values, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(b["sliding"].values, -a["sliding"].values, rtol=0, atol=1e-12 * scale)


@settings(max_examples=15, deadline=None)
@given(hnp.arrays(np.float64, (4,), elements=st.floats(-1.0, 1.0)).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_type_3_rolling_of_shapes_turns_with_the_observer(turn):
    """Objectivity (Condition 1): positions, orientations, velocities and spins all seen from
    a turned frame: Type 3 rolling and sliding are the same vectors, turned."""
    turn = turn / np.linalg.norm(turn)
    state = _rates(0.3, P_BLOCKINESS)
    seen = fabric.decompose(_dataset(_turned(state, turn), P_BLOCKINESS), motions=["sliding", "rolling_3"])
    here = fabric.decompose(_dataset(state, P_BLOCKINESS), motions=["sliding", "rolling_3"])
    r = shapes.rotation_matrices(turn)
    scale = float(np.abs(here["rolling_3"]).max())
    for name in ("rolling_3", "sliding"):
        np.testing.assert_allclose(seen[name].values[0, 0], r @ here[name].values[0, 0], rtol=0, atol=1e-11 * scale)


def test_bad_shapes_are_named_by_variable_particle_and_time():
    ds = _dataset(_rates(0.3, P_BLOCKINESS), P_BLOCKINESS)
    flat = ds.assign(semi_axes=ds["semi_axes"].where(ds["particle"] != 2, 0.0))
    for call in (lambda d: fabric.decompose(d, motions=["rolling_3"]), fabric.validate):
        with pytest.raises(fabric.ContractError, match=r"'semi_axes': 3 of 6 entries are not positive.*particle 2"):
            call(flat)
    pointy = ds.assign(blockiness=ds["blockiness"].where(ds["particle"] != 1, 1.5))
    with pytest.raises(fabric.ContractError, match=r"'blockiness': 2 of 4 .* >= 2.*particle 1"):
        fabric.decompose(pointy, motions=["rolling_3"])
    # on dask input the kernel refuses them when the chunk is computed
    lazy = fabric.decompose(flat.chunk({"time": 1}), motions=["rolling_3"])
    with pytest.raises(fabric.ContractError, match="semi-axes must be positive"):
        lazy.compute()
