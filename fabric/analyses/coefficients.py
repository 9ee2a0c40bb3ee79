"""Anisotropy coefficients of contact normals, branch lengths and contact forces.

:func:`anisotropy_coefficients`: the Rothenburg & Bathurst (1989) (2D Fourier form) and
Ouadfel & Rothenburg (2001) (3D tensor form) coefficients ``a``, ``a_l``, ``a_n``, ``a_t``
and their tensors, estimated as moments over the active contacts; ``convention="lammps"``
reproduces LAMMPS ``compute fabric``. Lazy on dask input, 2D and 3D, NaN for a snapshot
without active contacts. Output names: :data:`fabric.analyses.outputs.ANALYSES`.

References
----------
Rothenburg, L. & Bathurst, R. J. (1989). Analytical study of induced anisotropy in
    idealized granular materials. Geotechnique 39(4), 601-614.
Ouadfel, H. & Rothenburg, L. (2001). 'Stress-force-fabric' relationship for assemblies
    of ellipsoids. Mechanics of Materials 33(4), 201-221.
"""

from __future__ import annotations

import functools

import numpy as np
import xarray as xr

from ..kinematics.compiled import lazy  # (numba's njit, its cached versions read without the registries)
from .common import active_mask, component_labels
from .reductions import DIM, contact_sum, safe_divide
from .outputs import OR, RB, declared
from .tensors import branch_vector, fabric_tensor, identity, trace

__all__ = ["anisotropy_coefficients"]


@lazy(nogil=True)
def _weighted_sums(mask, n, A, l, fn, ft, has_l, has_f):
    """Sums of 1/(1 + n.A.n) times |l| n n, f_n n n, |f_t| n n, sym(f_t n) per snapshot."""
    t_n, c_n, d = n.shape
    d2 = d * d
    out = np.zeros((t_n, 1 + 4 * d2))
    for t in range(t_n):
        acc = out[t]
        for c in range(c_n):
            if not mask[t, c]:
                continue
            q = 1.0
            for i in range(d):
                for j in range(d):
                    q += A[t, i, j] * n[t, c, i] * n[t, c, j]
            w = 1.0 / q
            acc[0] += w
            if has_l:
                r = 0.0
                for i in range(d):
                    r += l[t, c, i] * l[t, c, i]
                r = np.sqrt(r)
            if has_f:
                fnn = 0.0
                ftm = 0.0
                for i in range(d):
                    fnn += fn[t, c, i] * n[t, c, i]
                    ftm += ft[t, c, i] * ft[t, c, i]
                ftm = np.sqrt(ftm)
            for i in range(d):
                for j in range(d):
                    nn = w * n[t, c, i] * n[t, c, j]
                    k = i * d + j
                    if has_l:
                        acc[1 + k] += nn * r
                    if has_f:
                        acc[1 + d2 + k] += nn * fnn
                        acc[1 + 2 * d2 + k] += nn * ftm
                        acc[1 + 3 * d2 + k] += 0.5 * w * (ft[t, c, i] * n[t, c, j] + n[t, c, i] * ft[t, c, j])
    return out


def _block_sums(mask, n, Ab, *rest, has_l: bool, has_f: bool):
    """One block's weighted sums (``_weighted_sums``) from the blocks ``contact_sum`` hands
    over: the branch vectors, then the normal and tangential forces, where present."""
    rest = list(rest)
    zero = np.zeros((1, 1, 1))
    lv = rest.pop(0) if has_l else zero
    fn = rest.pop(0) if has_f else zero
    ft = rest.pop(0) if has_f else zero

    def f64(x):
        return np.ascontiguousarray(x, dtype=np.float64)

    return _weighted_sums(np.ascontiguousarray(mask), f64(n), f64(Ab), f64(lv), f64(fn), f64(ft), has_l, has_f)


def anisotropy_coefficients(
    ds: xr.Dataset,
    convention: str = "ouadfel",
    *,
    dim: str = DIM,
) -> xr.Dataset:
    """Anisotropy coefficients of contact normals, branch lengths and contact forces.

    The directional distributions of Rothenburg & Bathurst (1989) (2D) and Ouadfel &
    Rothenburg (2001) (3D), for the contact normals n, the mean branch length l(n), the
    mean normal force f_n(n) and the mean tangential force f_t(n) in direction n:

    * 2D (Fourier form): E(theta) = (1 + a cos 2(theta - theta_a))/(2 pi),
      l(theta) = l0 (1 + a_l cos 2(theta - theta_l)),
      f_n(theta) = f0 (1 + a_n cos 2(theta - theta_n)),
      f_t(theta) = -f0 a_t sin 2(theta - theta_t);
    * 3D (tensor form): E(n) = (1 + a_ij n_i n_j)/(4 pi), l(n) = l0 (1 + a^l_ij n_i n_j),
      f_n(n) = f0 (1 + a^n_ij n_i n_j), f_t(n) = f0 (a^t_ij n_j - (a^t_kl n_k n_l) n_i).

    The 2D Fourier form is the same tensor form in the plane: a_ij =
    a [[cos 2theta_a, sin 2theta_a], [sin 2theta_a, -cos 2theta_a]].

    Parameters
    ----------
    ds : xarray.Dataset
        ``normal`` and ``active``; the branch tensor needs ``arm_p``, ``arm_q``; the force
        tensors need ``force_normal`` and ``force_tangential``. Absent inputs: the
        corresponding outputs are left out.
    convention : {"ouadfel", "lammps"}
        ``"ouadfel"``: the coefficients as defined above, in 2D and 3D (see Notes).
        ``"lammps"``: LAMMPS ``compute fabric ... contact branch force/normal
        force/tangential`` literally (its tangential tensor uses |f_t| n n and keeps its
        3D factors in 2D).
    dim : str
        The contact dim.

    Returns
    -------
    xarray.Dataset
        Tensors (time, i, j), dimensionless: ``a_tensor`` (a_ij), ``a_l_tensor`` (a^l_ij),
        ``a_n_tensor`` (a^n_ij), ``a_t_tensor`` (a^t_ij) (named ``contact``, ``branch``,
        ``force_normal``, ``force_tangential`` before session 6: names of the data
        contract, :mod:`fabric.analyses.outputs`); scalars (time): ``a``,
        ``a_l``, ``a_n``, ``a_t`` (sqrt(A:A/2) in 2D, the Fourier amplitudes;
        sqrt(3/2 A:A) in 3D); in 2D the angles ``theta_a``, ``theta_l``, ``theta_n``,
        ``theta_t`` (rad, in (-pi/2, pi/2]); ``n_contacts``; ``l0`` (m) and ``f0`` (N).

    Notes
    -----
    Estimates are moments over the active contacts (the projection of the data on the
    Fourier/harmonic terms, i.e. the least-squares fit for the empirical distribution).
    With N_c contacts, phi = <n n>, c = 15/2 (3D) or 4 (2D), c_t = 5 (3D) or 4 (2D):

    .. math::
        a_{ij} = c\\,(\\phi_{ij} - \\delta_{ij}/d), \\quad
        w^c = \\frac{1}{N_c (1 + a_{kl} n^c_k n^c_l)}

    The weight w^c turns a sum over contacts into an integral over directions
    (Ouadfel & Rothenburg 2001); with :math:`D = \\sum w |l| n n`,
    :math:`X^n = \\sum w f_n n n`, :math:`X^t = \\sum w\\,\\mathrm{sym}(f^t \\otimes n)`:
    l0 = tr D, f0 = tr X^n,

    .. math::
        a^l_{ij} = c\\,\\frac{D'_{ij}}{\\mathrm{tr} D}, \\quad
        a^n_{ij} = c\\,\\frac{X'^n_{ij}}{\\mathrm{tr} X^n}, \\quad
        a^t_{ij} = c_t\\,\\frac{X^t_{ij}}{\\mathrm{tr} X^n}

    (primes: deviators). These follow from integrating the distributions above over the
    sphere (<n n> = I/3, <n n n n> = sym(delta delta)/5 on the sphere; I/2 and /8 in the
    plane). ``convention="lammps"`` follows LAMMPS ``compute_fabric.cpp``: the same
    contact, branch and normal-force tensors with 3 in place of d and 15/2 in place of c,
    and the tangential tensor 5 (T - tr(T)/3 I)/tr X^n with T = sum w |f_t| n n (the
    magnitude, not the vector: it differs from a^t above). LAMMPS's normal is along
    x_i - x_j and its branch length is |x_i - x_j|; n n is even in n, so the sign of n
    does not matter. A snapshot without active contacts gives NaN (LAMMPS prints 0).
    """
    if convention not in ("ouadfel", "lammps"):
        raise ValueError(f"convention must be 'ouadfel' or 'lammps', got {convention!r}")
    lammps = convention == "lammps"
    active = active_mask(ds, dim)
    normal = ds["normal"]
    d = normal.sizes["i"]
    labels = component_labels(ds, d)
    c2 = 7.5 if (lammps or d == 3) else 4.0
    ct = 5.0 if d == 3 else 4.0

    phi = fabric_tensor(ds, "normal", dim=dim)
    count = phi["n_contacts"]
    phi = phi.drop_vars("n_contacts")
    I = identity(phi)
    tr_phi = trace(phi)
    A = c2 * (phi - (tr_phi / 3.0 if lammps else tr_phi / d) * I)
    A = A.transpose(*phi.dims)

    has_l = "arm_p" in ds and "arm_q" in ds
    has_f = "force_normal" in ds and "force_tangential" in ds
    inputs = [normal, A.fillna(0.0)]
    if has_l:
        inputs.append(branch_vector(ds))
    if has_f:
        inputs += [ds["force_normal"], ds["force_tangential"]]

    # A module-level function (with its flags bound), not a closure: a closure is pickled by
    # value with the numba kernel it calls, which every worker process then compiles again.
    kernel = functools.partial(_block_sums, has_l=has_l, has_f=has_f)

    # Names, units and long names: fabric.analyses.outputs (none is a contract name).
    out = xr.Dataset()
    out["a_tensor"] = declared(A.assign_coords(i=labels, j=labels), "a_tensor", reference=OR if d == 3 else RB)
    if has_l or has_f:
        packed = contact_sum(kernel, inputs, active, ("term",), {"term": 1 + 4 * d * d}, dim=dim)
        lead = [x for x in packed.dims if x != "term"]

        def part(k):
            sl = packed.isel(term=slice(1 + k * d * d, 1 + (k + 1) * d * d))
            data = sl.data.reshape(sl.shape[:-1] + (d, d))
            da = xr.DataArray(data, dims=(*lead, "i", "j"),
                              coords={kk: v for kk, v in sl.coords.items() if "term" not in v.dims})
            # The weights carry 1/N_c (sums are divided here, NaN for N_c = 0).
            return safe_divide(da, count).assign_coords(i=labels, j=labels)

        def scaled_dev(X, norm, c):
            tr = trace(X)
            dev = X - (tr / 3.0 if lammps else tr / d) * I.assign_coords(i=labels, j=labels)
            return (c * safe_divide(dev, norm)).transpose(*lead, "i", "j")

        if has_l:
            D = part(0)
            out["a_l_tensor"] = declared(scaled_dev(D, trace(D), c2), "a_l_tensor")
            out["l0"] = declared(trace(D), "l0", units=ds["arm_p"].attrs.get("units", "m"))
        if has_f:
            Xn, Xtm, Xt = part(1), part(2), part(3)
            f0 = trace(Xn)
            out["a_n_tensor"] = declared(scaled_dev(Xn, f0, c2), "a_n_tensor")
            if lammps:
                at = declared(scaled_dev(Xtm, f0, 5.0), "a_t_tensor",
                              long_name="tangential-force tensor of LAMMPS compute fabric (|f_t| n n)")
            else:
                at = declared((ct * safe_divide(Xt, f0)).transpose(*lead, "i", "j"), "a_t_tensor")
            out["a_t_tensor"] = at
            out["f0"] = declared(f0, "f0", units=ds["force_normal"].attrs.get("units", "N"))
    c = 0.5 if d == 2 else 1.5
    for tensor_name in [n for n in ("a_tensor", "a_l_tensor", "a_n_tensor", "a_t_tensor") if n in out]:
        T = out[tensor_name]
        scalar = tensor_name.removesuffix("_tensor")  # a, a_l, a_n, a_t
        out[scalar] = declared(np.sqrt(c * (T * T).sum(("i", "j"), skipna=False)), scalar,
                               reference=RB if d == 2 else OR)
        if d == 2:
            angle = "theta_" + (scalar[2:] or "a")  # theta_a, theta_l, theta_n, theta_t
            out[angle] = declared(0.5 * np.arctan2(T.isel(i=0, j=1, drop=True), T.isel(i=0, j=0, drop=True)), angle)
    out = out.assign_coords(n_contacts=count)
    out.attrs = {"convention": convention, "reference": f"{RB}; {OR}" + ("; LAMMPS compute fabric" if lammps else "")}
    return out

