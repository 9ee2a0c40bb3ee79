"""Fabric tensors, anisotropy coefficients, coordination numbers (``fabric.analyses.tensors``).

Analytic cases (isotropic and known anisotropic distributions, exact quadratures),
metamorphic properties (frame rotation, symmetry, trace), laziness and eager/lazy
equality, empty snapshots, and engine checks on the committed fixtures: YADE's own
``utils.fabricTensor`` and LAMMPS's ``compute fabric`` output (``fabric.txt``).
"""

from __future__ import annotations

import gzip
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import fabric
import fabric.data
from fabric.analyses import tensors as T
from fabric.analyses.reductions import contact_sum, masked_moments

from . import raise_if_dask_computes

DATA = Path(__file__).parent / "data"
LMP = DATA / "lammps"
LAMMPS_ORDER = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]  # xx yy zz xy xz yz


# ---------------------------------------------------------------------------------------
# Builders
# ---------------------------------------------------------------------------------------


def contacts(normal, active=None, *, fn=None, ft=None, length=None):
    """A contract dataset from normals (t, c, d), with optional forces and branch lengths."""
    normal = np.asarray(normal, float)
    t_n, c_n, d = normal.shape
    labels = ["x", "y", "z"][:d]
    length = np.full((t_n, c_n), 2e-3) if length is None else np.asarray(length, float)
    arm_p = 0.5 * length[..., None] * normal
    ds = xr.Dataset(
        {
            "normal": (("time", "contact", "i"), normal, {"units": "1"}),
            "arm_p": (("time", "contact", "i"), arm_p, {"units": "m"}),
            "arm_q": (("time", "contact", "i"), -arm_p, {"units": "m"}),
        },
        coords={"time": np.arange(t_n, dtype=float), "i": labels,
                "p": ("contact", np.arange(c_n)), "q": ("contact", np.arange(c_n) + c_n)},
    )
    if fn is not None:
        ds["force_normal"] = (("time", "contact", "i"), np.asarray(fn)[..., None] * normal, {"units": "N"})
    if ft is not None:
        ds["force_tangential"] = (("time", "contact", "i"), np.asarray(ft, float), {"units": "N"})
    active = np.ones((t_n, c_n), bool) if active is None else np.asarray(active, bool)
    ds["active"] = (("time", "contact"), active)
    for name in ("normal", "arm_p", "arm_q", "force_normal", "force_tangential"):
        if name in ds:
            ds[name] = ds[name].where(ds["active"])
    return ds


def random_normals(rng, shape, d):
    n = rng.normal(size=shape + (d,))
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def sample_2d(rng, n, a, theta_a):
    """Angles from (1 + a cos 2(theta - theta_a)) / (2 pi), by rejection."""
    out = []
    while sum(len(o) for o in out) < n:
        th = rng.uniform(-np.pi, np.pi, 4 * n)
        keep = rng.uniform(0, 1 + a, th.size) < 1 + a * np.cos(2 * (th - theta_a))
        out.append(th[keep])
    return np.concatenate(out)[:n]


def sample_3d(rng, n, A):
    """Unit vectors from (1 + A_ij n_i n_j) / (4 pi), by rejection."""
    top = 1 + np.abs(np.linalg.eigvalsh(A)).max()
    out = []
    while sum(len(o) for o in out) < n:
        v = random_normals(rng, (4 * n,), 3)
        keep = rng.uniform(0, top, len(v)) < 1 + np.einsum("ci,ij,cj->c", v, A, v)
        out.append(v[keep])
    return np.concatenate(out)[:n]


def rotation(d, angles):
    if d == 2:
        c, s = np.cos(angles[0]), np.sin(angles[0])
        return np.array([[c, -s], [s, c]])
    a, b, g = angles
    rz = lambda t: np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return rz(a) @ rx @ rz(g)


def traceless(rng, d, scale):
    m = rng.normal(size=(d, d))
    m = 0.5 * (m + m.T)
    m -= np.trace(m) / d * np.eye(d)
    return scale * m / np.abs(np.linalg.eigvalsh(m)).max()


# ---------------------------------------------------------------------------------------
# Kernels and basic properties
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("d", [2, 3])
def test_moments_match_naive(d):
    rng = np.random.default_rng(1)
    a, b, w = rng.normal(size=(3, 7, d)), rng.normal(size=(3, 7, d)), rng.normal(size=(3, 7))
    mask = rng.uniform(size=(3, 7)) < 0.6
    out = masked_moments(mask, a, b, w)
    np.testing.assert_array_equal(out[:, 0], mask.sum(1))
    ref = np.einsum("tc,tci,tcj->tij", w * mask, a, b).reshape(3, -1)
    np.testing.assert_allclose(out[:, 1:], ref, rtol=1e-13, atol=1e-14)
    out4 = masked_moments(mask, a, w=w, order=4)
    ref4 = np.einsum("tc,tci,tcj,tck,tcl->tijkl", w * mask, a, a, a, a).reshape(3, -1)
    np.testing.assert_allclose(out4[:, 1:], ref4, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("d", [2, 3])
def test_kinds_match_naive(d):
    rng = np.random.default_rng(2)
    n = random_normals(rng, (2, 50), d)
    fn, ft = rng.uniform(0.1, 1, (2, 50)), rng.normal(size=(2, 50, d))
    ft -= (ft * n).sum(-1, keepdims=True) * n
    length = rng.uniform(1e-3, 3e-3, (2, 50))
    active = rng.uniform(size=(2, 50)) < 0.8
    ds = contacts(n, active, fn=fn, ft=ft, length=length)
    m = active[..., None, None]
    cnt = active.sum(1)[:, None, None]
    l = length[..., None] * n
    ref = {
        "normal": (np.einsum("tci,tcj->tcij", n, n) * m).sum(1) / cnt,
        "branch": (np.einsum("tci,tcj->tcij", l, l) * m).sum(1) / cnt,
        "force_normal": (fn[..., None, None] * np.einsum("tci,tcj->tcij", n, n) * m).sum(1) / cnt,
    }
    tn = np.einsum("tci,tcj->tcij", ft, n)
    ref["force_tangential"] = (0.5 * (tn + np.swapaxes(tn, -1, -2)) * m).sum(1) / cnt
    units = {"normal": "1", "branch": "m2", "force_normal": "N", "force_tangential": "N"}
    for kind, r in ref.items():
        F = T.fabric_tensor(ds, kind)
        assert F.dims == ("time", "i", "j") and F.attrs["units"] == units[kind]
        assert "long_name" in F.attrs and F.attrs["reference"] == "Satake (1982)"
        np.testing.assert_allclose(F.values, r, rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(F["n_contacts"].values, active.sum(1))
    Fw = T.fabric_tensor(ds, "normal", weights=ds["arm_p"].isel(i=0).fillna(0.0).rename("wx"))
    np.testing.assert_allclose(
        Fw.values, (0.5 * l[..., 0][..., None, None] * np.einsum("tci,tcj->tcij", n, n) * m).sum(1) / cnt,
        rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("d", [2, 3])
def test_isotropic_normals(d):
    rng = np.random.default_rng(3)
    ds = contacts(random_normals(rng, (2, 20000), d))
    F = T.fabric_tensor(ds)
    # sampling error of n_i n_j: std <= 0.5/sqrt(N) = 0.0035; allow ~4 sigma
    np.testing.assert_allclose(F.values, np.broadcast_to(np.eye(d) / d, F.shape), atol=0.015)
    assert float(T.anisotropy(F).max()) < 0.1


@given(seed=st.integers(0, 2**31), d=st.sampled_from([2, 3]), n=st.integers(1, 40))
@settings(max_examples=30, deadline=None)
def test_symmetric_trace_one(seed, d, n):
    rng = np.random.default_rng(seed)
    F = T.fabric_tensor(contacts(random_normals(rng, (1, n), d)))
    np.testing.assert_allclose(F.values, np.swapaxes(F.values, -1, -2), atol=1e-15)
    np.testing.assert_allclose(np.trace(F.values, axis1=-2, axis2=-1), 1.0, atol=1e-13)
    F4 = T.fabric_tensor(contacts(random_normals(rng, (1, n), d)), order=4).values[0]
    for perm in [(1, 0, 2, 3), (2, 1, 0, 3), (3, 1, 2, 0)]:
        np.testing.assert_allclose(F4, F4.transpose(perm), atol=1e-15)


@given(
    seed=st.integers(0, 2**31),
    d=st.sampled_from([2, 3]),
    angles=hnp.arrays(np.float64, (3,), elements=st.floats(-np.pi, np.pi)),
)
@settings(max_examples=10, deadline=None)  # a broken rotation fails on any draw: 10 of them, both dimensions
def test_frame_rotation(seed, d, angles):
    """Tensors rotate (F' = R F R^T), scalars are invariant."""
    rng = np.random.default_rng(seed)
    n = random_normals(rng, (2, 30), d)
    fn = rng.uniform(0.1, 1, (2, 30))
    ft = rng.normal(size=(2, 30, d))
    ft -= (ft * n).sum(-1, keepdims=True) * n
    length = rng.uniform(1e-3, 3e-3, (2, 30))
    R = rotation(d, angles)
    rot = lambda v: np.einsum("ij,tcj->tci", R, v)
    ds, dr = contacts(n, fn=fn, ft=ft, length=length), contacts(rot(n), fn=fn, ft=rot(ft), length=length)
    for kind in T.KINDS:
        F, Fr = T.fabric_tensor(ds, kind).values, T.fabric_tensor(dr, kind).values
        np.testing.assert_allclose(Fr, R @ F @ R.T, atol=1e-12 * max(1.0, np.abs(F).max()))
    F, Fr = T.fabric_tensor(ds), T.fabric_tensor(dr)
    np.testing.assert_allclose(T.anisotropy(Fr).values, T.anisotropy(F).values, atol=1e-12)
    np.testing.assert_allclose(T.eigh(Fr)["eigenvalue"].values, T.eigh(F)["eigenvalue"].values, atol=1e-12)
    c, cr = T.anisotropy_coefficients(ds), T.anisotropy_coefficients(dr)
    for name in ("a", "a_l", "a_n", "a_t"):
        np.testing.assert_allclose(cr[name].values, c[name].values, atol=1e-9)
    for name in ("a_tensor", "a_n_tensor", "a_t_tensor"):
        np.testing.assert_allclose(cr[name].values, R @ c[name].values @ R.T, atol=1e-9)
    F4, F4r = T.fabric_tensor(ds, order=4).values, T.fabric_tensor(dr, order=4).values
    np.testing.assert_allclose(F4r, np.einsum("ai,bj,ck,dl,tijkl->tabcd", R, R, R, R, F4), atol=1e-12)


# ---------------------------------------------------------------------------------------
# Normalisations, Kanatani, principal values
# ---------------------------------------------------------------------------------------


def quadrature(d, density, n=64):
    """Nodes and weights integrating trigonometric/spherical polynomials exactly (weights sum 1 x mean E)."""
    if d == 2:
        th = (np.arange(n) + 0.5) * 2 * np.pi / n
        v = np.stack([np.cos(th), np.sin(th)], -1)
        q = np.full(n, 2 * np.pi / n)
    else:
        x, wx = np.polynomial.legendre.leggauss(n // 4)
        ph = (np.arange(n) + 0.5) * 2 * np.pi / n
        ct, p = np.meshgrid(x, ph, indexing="ij")
        st_ = np.sqrt(1 - ct**2)
        v = np.stack([st_ * np.cos(p), st_ * np.sin(p), ct], -1).reshape(-1, 3)
        q = (wx[:, None] * np.full(n, 2 * np.pi / n)[None]).reshape(-1)
    w = q * density(v)
    return v, w * len(v)  # raw mean of w n n = integral of E n n


@pytest.mark.parametrize("d", [2, 3])
def test_kanatani_recovers_density(d):
    """An exact quadrature of E(n) = (1 + D2:nn + D4::nnnn)/S gives back D2 and D4."""
    rng = np.random.default_rng(4)
    S = 2 * np.pi if d == 2 else 4 * np.pi
    D2 = traceless(rng, d, 0.3)
    M = rng.normal(size=(d,) * 4)
    M = sum(M.transpose(p) for p in __import__("itertools").permutations(range(4))) / 24
    # make M traceless (a pure fourth-order harmonic) by subtracting its traces
    for _ in range(20):
        tr2 = np.einsum("ijkk->ij", M)
        M = M - (6 / (d + 4)) * T._sym_delta_n(tr2) + (3 / ((d + 2) * (d + 4))) * np.trace(tr2) * T._sym_delta_delta(d)
    assert np.abs(np.einsum("ijkk->ij", M)).max() < 1e-12
    D4 = 0.2 * M / np.abs(M).max()
    density = lambda v: (1 + np.einsum("ij,ci,cj->c", D2, v, v)
                         + np.einsum("ijkl,ci,cj,ck,cl->c", D4, v, v, v, v)) / S
    v, w = quadrature(d, density)
    ds = contacts(v[None])
    ds["w"] = (("time", "contact"), w[None])
    N2 = T.fabric_tensor(ds, weights="w")
    N4 = T.fabric_tensor(ds, weights="w", order=4)
    np.testing.assert_allclose(np.trace(N2.values[0]), 1.0, atol=1e-12)
    np.testing.assert_allclose(T.kanatani_second_kind(N2).values[0], D2, atol=1e-12)
    np.testing.assert_allclose(T.normalize_fabric(N2, "kanatani").values[0], D2, atol=1e-12)
    np.testing.assert_allclose(T.kanatani_second_kind(N4).values[0], D4, atol=1e-12)
    # the order-2 anisotropy coefficient of this density (exact moments)
    c = 0.5 if d == 2 else 1.5
    np.testing.assert_allclose(T.anisotropy(N2).values[0], np.sqrt(c * (D2 * D2).sum()), atol=1e-12)


def test_normalization_conventions():
    rng = np.random.default_rng(5)
    F = T.fabric_tensor(contacts(random_normals(rng, (3, 200), 3)))
    I = np.eye(3)
    dev = F.values - I / 3
    np.testing.assert_array_equal(T.normalize_fabric(F, "yade").values, F.values)
    np.testing.assert_allclose(T.normalize_fabric(F, "deviator").values, dev, atol=1e-15)
    np.testing.assert_allclose(T.deviator(F).values, dev, atol=1e-15)
    for name in ("lammps", "spam", "kanatani"):
        np.testing.assert_allclose(T.normalize_fabric(F, name).values, 7.5 * dev, atol=1e-14)
    np.testing.assert_allclose(T.normalize_fabric(F, "kratos").values, 4 * dev, atol=1e-14)
    np.testing.assert_allclose(T.anisotropy(F, "invariant").values,
                               np.sqrt(1.5 * (dev * dev).sum((-2, -1))), atol=1e-14)
    np.testing.assert_allclose(T.anisotropy(F).values, 7.5 * np.sqrt(1.5 * (dev * dev).sum((-2, -1))), atol=1e-13)
    with pytest.raises(ValueError, match="convention"):
        T.normalize_fabric(F, "nope")
    F2 = T.fabric_tensor(contacts(random_normals(rng, (3, 200), 2)))
    lam = np.linalg.eigvalsh(F2.values)
    np.testing.assert_allclose(T.anisotropy(F2, "invariant").values, lam[:, 1] - lam[:, 0], atol=1e-14)
    np.testing.assert_allclose(T.anisotropy(F2).values, 2 * (lam[:, 1] - lam[:, 0]), atol=1e-14)


@pytest.mark.parametrize("d", [2, 3])
def test_principal_values(d):
    rng = np.random.default_rng(6)
    F = T.fabric_tensor(contacts(random_normals(rng, (4, 100), d)))
    pv = T.eigh(F)
    w, v = pv["eigenvalue"].values, pv["eigenvector"].transpose("time", "i", "principal").values
    assert (np.diff(w, axis=-1) <= 0).all()
    np.testing.assert_allclose(np.einsum("tij,tjk->tik", F.values, v), v * w[:, None, :], atol=1e-14)
    np.testing.assert_allclose(np.einsum("tji,tjk->tik", v, v), np.broadcast_to(np.eye(d), (4, d, d)), atol=1e-14)
    assert pv["eigenvalue"].attrs["units"] == "1"


# ---------------------------------------------------------------------------------------
# Rothenburg-Bathurst / Ouadfel-Rothenburg coefficients
# ---------------------------------------------------------------------------------------


def test_rothenburg_bathurst_2d():
    """Sample E(theta), f_n(theta), f_t(theta), l(theta) and recover every coefficient."""
    rng = np.random.default_rng(7)
    N = 60000
    a, ta, an, tn, at, tt, al, tl = 0.4, 0.3, 0.6, -0.5, 0.25, 0.9, 0.1, 1.2
    th = sample_2d(rng, N, a, ta)
    n = np.stack([np.cos(th), np.sin(th)], -1)
    t = np.stack([-np.sin(th), np.cos(th)], -1)  # counterclockwise tangent
    f0, l0 = 2.0, 2e-3
    fn = f0 * (1 + an * np.cos(2 * (th - tn)))
    ft = (-f0 * at * np.sin(2 * (th - tt)))[:, None] * t
    length = l0 * (1 + al * np.cos(2 * (th - tl)))
    c = T.anisotropy_coefficients(contacts(n[None], fn=fn[None], ft=ft[None], length=length[None]))
    tol = 4 / np.sqrt(N) * 3  # a few sigma of the moment estimates
    for name, val in (("a", a), ("a_n", an), ("a_t", at), ("a_l", al)):
        assert abs(float(c[name][0]) - val) < tol, (name, float(c[name][0]), val)
    wrap = lambda x: (x + np.pi / 2) % np.pi - np.pi / 2
    for name, val, amp in (("theta_a", ta, a), ("theta_n", tn, an), ("theta_t", tt, at), ("theta_l", tl, al)):
        assert abs(wrap(float(c[name][0]) - val)) < tol / amp, name
    assert abs(float(c["f0"][0]) - f0) < 0.02 and abs(float(c["l0"][0]) - l0) < 2e-5
    assert c["theta_a"].attrs["units"] == "rad" and c["a"].attrs["units"] == "1"


def test_ouadfel_rothenburg_3d():
    rng = np.random.default_rng(8)
    N = 60000
    A, An, At, Al = traceless(rng, 3, 0.4), traceless(rng, 3, 0.5), traceless(rng, 3, 0.3), traceless(rng, 3, 0.1)
    n = sample_3d(rng, N, A)
    f0, l0 = 1.5, 2e-3
    fn = f0 * (1 + np.einsum("ij,ci,cj->c", An, n, n))
    ft = f0 * (n @ At.T - np.einsum("kl,ck,cl->c", At, n, n)[:, None] * n)
    length = l0 * (1 + np.einsum("ij,ci,cj->c", Al, n, n))
    c = T.anisotropy_coefficients(contacts(n[None], fn=fn[None], ft=ft[None], length=length[None]))
    for name, ref in (("a_tensor", A), ("a_n_tensor", An), ("a_t_tensor", At), ("a_l_tensor", Al)):
        np.testing.assert_allclose(c[name].values[0], ref, atol=0.04, err_msg=name)
    np.testing.assert_allclose(c["a"].values[0], np.sqrt(1.5 * (A * A).sum()), atol=0.04)


# ---------------------------------------------------------------------------------------
# Coordination numbers
# ---------------------------------------------------------------------------------------


def test_coordination_numbers():
    # particles 0..5: a triangle 0-1-2 with 3 tied to 0 and 1 (so 0,1 have 3 contacts),
    # 4 hanging on 2 (one contact), 5 alone.
    pairs = [(0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 4)]
    n = random_normals(np.random.default_rng(9), (2, len(pairs)), 2)
    ds = contacts(n, active=[[True] * 6, [False] * 6])
    ds = ds.assign_coords(p=("contact", [p for p, _ in pairs]), q=("contact", [q for _, q in pairs]),
                          particle=np.arange(6))
    z = T.coordination_number(ds)
    np.testing.assert_allclose(z.values, [2 * 6 / 6, 0.0])
    # min 3 (d + 1 in 2D): 4 (1 contact) and 5 (0) go, then 2 and 3 (2 left each), then 0, 1
    assert np.isnan(T.mechanical_coordination_number(ds, 3).values).all()
    # default min 2, iterative: 4, 5 go; 2 keeps 2 contacts; 0,1,2,3 remain with 5 contacts
    np.testing.assert_allclose(T.mechanical_coordination_number(ds).values, [2 * 5 / 4, np.nan])
    # Thornton (2000): (2C - N1) / (N - N0 - N1) = (12 - 1) / (6 - 1 - 1)
    np.testing.assert_allclose(T.mechanical_coordination_number(ds, 2, iterative=False).values[0], 11 / 4)


def test_coordination_sample_lazy():
    ds = fabric.data.load_sample()
    z = T.coordination_number(ds)
    np.testing.assert_allclose(z.values, 2 * ds["active"].sum("contact").values / 150)
    zm = T.mechanical_coordination_number(ds)
    assert (zm.values >= z.values).all() and (zm.values < 8).all()
    lazy = ds.chunk({"time": 7})
    with raise_if_dask_computes():
        zl, zml = T.coordination_number(lazy), T.mechanical_coordination_number(lazy)
    assert zl.chunks is not None and zml.chunks is not None
    np.testing.assert_allclose(zml.values, zm.values)
    np.testing.assert_allclose(zl.values, z.values)


# ---------------------------------------------------------------------------------------
# Laziness, empty snapshots
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("d", [2, 3])
def test_lazy_equals_eager(d):
    rng = np.random.default_rng(10)
    n = random_normals(rng, (6, 80), d)
    ft = rng.normal(size=(6, 80, d))
    ds = contacts(n, rng.uniform(size=(6, 80)) < 0.7, fn=rng.uniform(size=(6, 80)), ft=ft)
    lazy = ds.chunk({"time": 4, "contact": 30})
    with raise_if_dask_computes():
        out = {k: T.fabric_tensor(lazy, k) for k in T.KINDS}
        out["order4"] = T.fabric_tensor(lazy, order=4)
        out["lammps"] = T.normalize_fabric(out["normal"], "lammps")
        out["kanatani4"] = T.kanatani_second_kind(out["order4"])
        out["a"] = T.anisotropy(out["normal"])
        pv = T.eigh(out["normal"])
        coef = T.anisotropy_coefficients(lazy)
        coef_l = T.anisotropy_coefficients(lazy, "lammps")
    for v in [*out.values(), pv["eigenvalue"], pv["eigenvector"], *coef.data_vars.values()]:
        assert v.chunks is not None
    for k in T.KINDS:
        xr.testing.assert_allclose(out[k], T.fabric_tensor(ds, k), rtol=1e-12, atol=1e-15)
    xr.testing.assert_allclose(out["order4"], T.fabric_tensor(ds, order=4), rtol=1e-12, atol=1e-15)
    xr.testing.assert_allclose(pv.compute(), T.eigh(T.fabric_tensor(ds)), atol=1e-12)
    xr.testing.assert_allclose(coef.compute(), T.anisotropy_coefficients(ds), atol=1e-12)
    xr.testing.assert_allclose(coef_l.compute(), T.anisotropy_coefficients(ds, "lammps"), atol=1e-12)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("chunked", [False, True])
def test_empty_and_inactive_snapshots(d, chunked):
    rng = np.random.default_rng(11)
    n = random_normals(rng, (3, 10), d)
    active = np.ones((3, 10), bool)
    active[1] = False
    ds = contacts(n, active, fn=np.ones((3, 10)), ft=np.zeros((3, 10, d)))
    empty = contacts(np.zeros((2, 0, d)), fn=np.zeros((2, 0)), ft=np.zeros((2, 0, d)))
    if chunked:
        ds, empty = ds.chunk({"time": 2}), empty.chunk({"time": 1})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for data, bad in ((ds, [False, True, False]), (empty, [True, True])):
            F = T.fabric_tensor(data)
            np.testing.assert_array_equal(np.isnan(F.values).all((-2, -1)), bad)
            np.testing.assert_array_equal(np.isnan(T.fabric_tensor(data, order=4).values).all((-4, -3, -2, -1)), bad)
            np.testing.assert_array_equal(np.isnan(T.anisotropy(F).values), bad)
            np.testing.assert_array_equal(np.isnan(T.eigh(F)["eigenvalue"].values).all(-1), bad)
            np.testing.assert_array_equal(np.isnan(T.normalize_fabric(F, "lammps").values).all((-2, -1)), bad)
            coef = T.anisotropy_coefficients(data).compute()
            for name in ("a", "a_n", "a_l"):
                np.testing.assert_array_equal(np.isnan(coef[name].values), bad)
            assert np.isnan(T.mechanical_coordination_number(data).values).all()


def test_single_snapshot_without_time():
    ds = fabric.data.load_sample()
    F = T.fabric_tensor(ds.isel(time=3))
    assert F.dims == ("i", "j")
    np.testing.assert_allclose(F.values, T.fabric_tensor(ds).isel(time=3).values)


def test_bad_arguments():
    ds = contacts(random_normals(np.random.default_rng(0), (1, 5), 3))
    with pytest.raises(ValueError, match="kind"):
        T.fabric_tensor(ds, "nope")
    with pytest.raises(ValueError, match="order"):
        T.fabric_tensor(ds, order=3)
    with pytest.raises(ValueError, match="force_tangential"):
        T.fabric_tensor(ds, "force_tangential", order=4)


def test_contact_sum_generic():
    """The shared helper reduces any additive per-block kernel, eagerly and lazily."""
    ds = contacts(random_normals(np.random.default_rng(12), (5, 40), 3), np.random.default_rng(1).uniform(size=(5, 40)) < 0.5)

    def count_and_sum_x(mask, n):
        return np.stack([mask.sum(1), np.where(mask, n[..., 0], 0).sum(1)], -1)

    eager = contact_sum(count_and_sum_x, [ds["normal"]], ds["active"], ("k",), {"k": 2})
    with raise_if_dask_computes():
        lazy = contact_sum(count_and_sum_x, [ds["normal"].chunk({"contact": 7})], ds["active"].chunk({"time": 2}), ("k",), {"k": 2})
    xr.testing.assert_allclose(lazy.compute(), eager)
    np.testing.assert_array_equal(eager.values[:, 0], ds["active"].sum("contact").values)


# ---------------------------------------------------------------------------------------
# Engine checks on the committed fixtures
# ---------------------------------------------------------------------------------------


def test_yade_fabric_tensor_engine_check():
    """Our contact-normal fabric equals YADE's own utils.fabricTensor() on every snapshot."""
    ds = fabric.data.load_sample()
    F = T.fabric_tensor(ds)
    yade = T.normalize_fabric(F, "yade")
    assert F.sizes["time"] == 20
    np.testing.assert_allclose(yade.values, ds["yade_fabric_tensor"].values, rtol=0, atol=2e-15)


@pytest.fixture(scope="module")
def lammps():
    ds = fabric.io.read_lammps(LMP / "series/atoms_*.dump.gz", LMP / "series/pairs_*.dump.gz",
                               dt=2e-6, time_origin=0.08)
    ref = np.loadtxt(LMP / "fabric.txt")
    return ds, ref


def _lammps_columns(coef, name):
    t = coef[name].values
    return np.stack([t[:, a, b] for a, b in LAMMPS_ORDER], -1)


def _with_engine_branch(ds):
    """The dataset with branch vectors and normals from the pair dump's x_i - x_j (p10-p12)."""
    pairs = pd.MultiIndex.from_arrays([ds["p"].values, ds["q"].values])
    branch = np.full(ds["normal"].shape, np.nan)
    for t, step in enumerate(ds["step"].values):
        with gzip.open(LMP / f"series/pairs_{step}.dump.gz", "rt") as f:
            rows = f.read().splitlines()[9:]
        a = np.array([r.split() for r in rows], float)
        i1, i2 = a[:, 0].astype(int), a[:, 1].astype(int)
        c = pairs.get_indexer(pd.MultiIndex.from_arrays([np.minimum(i1, i2), np.maximum(i1, i2)]))
        branch[t, c] = -a[:, 16:19] * np.where(i1 < i2, 1.0, -1.0)[:, None]  # from p to q
    out = ds.copy()
    out["normal"] = ds["normal"].copy(data=branch / np.linalg.norm(branch, axis=-1, keepdims=True))
    out["arm_p"] = ds["arm_p"].copy(data=0.5 * branch)
    out["arm_q"] = ds["arm_q"].copy(data=-0.5 * branch)
    return out


def test_lammps_compute_fabric_engine_check(lammps):
    """All four tensors of LAMMPS compute fabric (contact branch force/normal force/tangential).

    With the engine's own x_i - x_j (pair dump, 9 digits) every component agrees to <1e-9.
    With the dataset's normals (rebuilt from the atom dump's positions, which differ from
    the pair dump's x_i - x_j by up to 1.1e-7 m, fixtures/README.md) the contact tensor
    agrees to 3.5e-5 (of components up to 0.37).
    """
    ds, ref = lammps
    np.testing.assert_array_equal(ref[:, 0], ds["step"].values)
    coef = T.anisotropy_coefficients(_with_engine_branch(ds), "lammps")
    np.testing.assert_array_equal(coef["n_contacts"].values, ref[:, 1])
    for k, name in enumerate(["a_tensor", "a_l_tensor", "a_n_tensor", "a_t_tensor"]):
        np.testing.assert_allclose(_lammps_columns(coef, name), ref[:, 2 + 6 * k:8 + 6 * k], rtol=0, atol=2e-9,
                                   err_msg=name)
    contact = T.normalize_fabric(T.fabric_tensor(ds), "lammps")
    cols = np.stack([contact.values[:, a, b] for a, b in LAMMPS_ORDER], -1)
    np.testing.assert_allclose(cols, ref[:, 2:8], rtol=0, atol=5e-5)
    np.testing.assert_allclose(cols[0], ref[0, 2:8], rtol=0, atol=5e-9)  # step 0: positions agree
