"""Fabric tensors, anisotropy coefficients and coordination numbers of a contact history.

All functions take a dataset in the data contract (``DESIGN.md``) and reduce over
``contact``, counting only active contacts; they are lazy on dask input (nothing is
computed until asked), read each chunk once, work in 2D (``i = x, y``) and 3D, and give
NaN for a snapshot without active contacts.

* :func:`fabric_tensor` -- the RAW moment tensor ``<w a_i b_j>`` over active contacts
  (contact normals, branch vectors, normal or tangential forces; order 2 or 4);
* :func:`deviator`, :func:`normalize_fabric`, :func:`anisotropy`,
  :func:`kanatani_second_kind` -- the normalisations that engines and papers print;
* :func:`principal_values` -- eigenvalues and eigenvectors over time;
* :func:`anisotropy_coefficients` -- Rothenburg & Bathurst (1989) / Ouadfel & Rothenburg
  (2001) coefficients ``a``, ``a_l``, ``a_n``, ``a_t`` (2D Fourier and 3D tensor forms;
  ``convention="lammps"`` reproduces LAMMPS ``compute fabric``);
* :func:`coordination_number`, :func:`mechanical_coordination_number`.

References
----------
Satake, M. (1982). Fabric tensor in granular materials. In Vermeer & Luger (eds.),
    IUTAM Symposium on Deformation and Failure of Granular Materials, Delft, 63-68.
Kanatani, K.-I. (1984). Distribution of directional data and fabric tensors.
    International Journal of Engineering Science 22(2), 149-164.
Rothenburg, L. & Bathurst, R. J. (1989). Analytical study of induced anisotropy in
    idealized granular materials. Geotechnique 39(4), 601-614.
Ouadfel, H. & Rothenburg, L. (2001). 'Stress-force-fabric' relationship for assemblies
    of ellipsoids. Mechanics of Materials 33(4), 201-221.
Thornton, C. (2000). Numerical simulations of deviatoric shear deformation of granular
    media. Geotechnique 50(1), 43-53.
"""

from __future__ import annotations

import warnings
from collections.abc import Hashable

import dask
import dask.array as dsa
import numba
import numpy as np
import xarray as xr

from .reductions import DIM, contact_apply, contact_sum, masked_moments, safe_divide
from .common import active_mask, component_labels, eigh
from .._deprecation import outside_stacklevel, renamed_arguments
from ..errors import require_variables

__all__ = [
    "CONVENTIONS",
    "KINDS",
    "anisotropy",
    "anisotropy_coefficients",
    "coordination_number",
    "deviator",
    "fabric_tensor",
    "kanatani_second_kind",
    "mechanical_coordination_number",
    "normalize_fabric",
    "principal_values",
]

INDEX_DIMS = ("i", "j", "k", "l")

SATAKE = "Satake (1982)"
KANATANI = "Kanatani (1984)"
RB = "Rothenburg and Bathurst (1989)"
OR = "Ouadfel and Rothenburg (2001)"

#: ``kind`` of :func:`fabric_tensor`: (what is averaged, units, long name).
KINDS = {
    "normal": ("n_i n_j", "1", "contact-normal fabric tensor <n n>"),
    "branch": ("l_i l_j, l = arm_p - arm_q", "m2", "branch-vector fabric tensor <l l>"),
    "force_normal": ("f_n n_i n_j, f_n = force_normal . n", "N", "normal-force fabric tensor <f_n n n>"),
    "force_tangential": ("sym(f^t_i n_j)", "N", "tangential-force fabric tensor <sym(f_t n)>"),
}


#: The variables each kind of fabric tensor reads.
_NEEDS = {"normal": ("normal",), "branch": ("arm_p", "arm_q"), "force_normal": ("normal", "force_normal"),
          "force_tangential": ("force_tangential", "normal")}


# ---------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------


def _index_dims(F: xr.DataArray) -> tuple[str, ...]:
    dims = tuple(d for d in INDEX_DIMS if d in F.dims)
    if len(dims) not in (2, 4):
        raise ValueError(f"expected a tensor with dims ('i', 'j') or ('i', 'j', 'k', 'l'), got {F.dims}")
    return dims


def _identity(F: xr.DataArray, a: str = "i", b: str = "j") -> xr.DataArray:
    d = F.sizes[a]
    coords = {k: F[k].values for k in (a, b) if k in F.coords}
    return xr.DataArray(np.eye(d), dims=(a, b), coords=coords)


def _trace(F: xr.DataArray) -> xr.DataArray:
    return (F * _identity(F)).sum(("i", "j"), skipna=False)


def _attrs(F: xr.DataArray, units: str, long_name: str, reference: str, **extra) -> xr.DataArray:
    F.attrs = {"units": units, "long_name": long_name, **({"reference": reference} if reference else {}), **extra}
    return F


def _weights(ds: xr.Dataset, weights) -> tuple[xr.DataArray | None, str]:
    if weights is None:
        return None, "1"
    w = ds[weights] if isinstance(weights, Hashable) and not isinstance(weights, xr.DataArray) else weights
    if not isinstance(w, xr.DataArray):
        raise TypeError(f"weights must be None, a variable name or a DataArray, got {type(weights).__name__}")
    if set(w.dims) - {"time", DIM}:
        raise ValueError(f"weights must have dims within (time, contact), got {w.dims}")
    return w, w.attrs.get("units", "1")


def _times(u1: str, u2: str) -> str:
    if u1 == "1":
        return u2
    if u2 == "1":
        return u1
    return f"{u1} {u2}"


def _branch(ds: xr.Dataset) -> xr.DataArray:
    return ds["arm_p"] - ds["arm_q"]


def _normal_force(ds: xr.Dataset) -> xr.DataArray:
    # Signed magnitude along n (n from p to q, force on q): positive = repulsive.
    return (ds["force_normal"] * ds["normal"]).sum("i", skipna=False)


# ---------------------------------------------------------------------------------------
# Fabric tensors
# ---------------------------------------------------------------------------------------


@renamed_arguments(weight="weights")
def fabric_tensor(
    ds: xr.Dataset,
    kind: str = "normal",
    weights: str | xr.DataArray | None = None,
    order: int = 2,
    *,
    dim: str = DIM,
) -> xr.DataArray:
    """The raw fabric tensor: the mean over active contacts of ``w a_i b_j`` (Satake 1982).

    Parameters
    ----------
    ds : xarray.Dataset
        Contact data: ``normal`` (time, contact, i) and ``active``; ``arm_p``, ``arm_q``
        for ``kind="branch"``; ``force_normal``, ``force_tangential`` for the force kinds.
    kind : {"normal", "branch", "force_normal", "force_tangential"}
        What is averaged (:data:`KINDS`):

        * ``"normal"``: :math:`F_{ij} = \\langle n_i n_j \\rangle` (trace 1), the
          contact-normal fabric of Satake (1982); YADE's ``utils.fabricTensor``.
        * ``"branch"``: :math:`\\langle l_i l_j \\rangle`, ``l = arm_p - arm_q`` (the
          branch vector from p's to q's reference point), in m2 (trace ``<|l|^2>``).
        * ``"force_normal"``: :math:`\\langle f_n n_i n_j \\rangle`, ``f_n`` the signed
          normal force on q along n (positive: repulsive), in N (trace ``<f_n>``).
        * ``"force_tangential"``: :math:`\\langle (f^t_i n_j + n_i f^t_j)/2 \\rangle`,
          the symmetric part of the tangential force (on q) times n, in N (trace 0).
    weights : str or xarray.DataArray, optional
        A further per-contact weight ``w`` (variable name, or DataArray on
        ``(time, contact)``), e.g. ``"overlap"``; units multiply. (``weight=`` is its
        deprecated spelling: it warns, and goes in the next release.)
    order : {2, 4}
        2: dims ``(time, i, j)``; 4: :math:`\\langle w a_i a_j a_k a_l \\rangle`, dims
        ``(time, i, j, k, l)`` (not for ``"force_tangential"``).
    dim : str
        The contact dim.

    Returns
    -------
    xarray.DataArray
        The raw tensor, dims ``(time, i, j[, k, l])``, with coordinate ``n_contacts``
        (time) = number of active contacts N_c; NaN where N_c = 0. Lazy on dask input:
        one pass over the blocks of ``(time, contact)``.

    Notes
    -----
    .. math:: F_{ij} = \\frac{1}{N_c} \\sum_{c \\in \\text{active}} w^c a^c_i b^c_j

    No normalisation is applied: :func:`normalize_fabric` gives the conventions engines
    print (YADE: raw; LAMMPS ``compute fabric``: 15/2 of the deviator, ...).

    Examples
    --------
    >>> import fabric.data
    >>> from fabric.analyses.tensors import fabric_tensor
    >>> F = fabric_tensor(fabric.data.load_sample())
    >>> F.dims
    ('time', 'i', 'j')
    >>> round(float(F.isel(time=0).values.trace()), 12)
    1.0
    >>> bool((abs(F - normalize_fabric(F, "yade")) == 0).all())
    True
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {sorted(KINDS)}, got {kind!r}")
    if order not in (2, 4):
        raise ValueError(f"order must be 2 or 4, got {order}")
    if order == 4 and kind == "force_tangential":
        raise ValueError("order=4 is defined for one vector (normal, branch, force_normal), not force_tangential")
    require_variables(ds, _NEEDS[kind], f"fabric_tensor(kind={kind!r})",
                      hint=f"the dataset has {sorted(map(str, ds.data_vars))}")
    active = active_mask(ds, dim)
    w, w_units = _weights(ds, weights)
    if kind == "normal":
        a, b = ds["normal"], None
    elif kind == "branch":
        a, b = _branch(ds), None
    elif kind == "force_normal":
        a, b = ds["normal"], None
        fn = _normal_force(ds)
        w = fn if w is None else fn * w
    else:
        a, b = ds["force_tangential"], ds["normal"]
    d = a.sizes["i"]
    labels = component_labels(ds, d)
    inputs = [a] + ([b] if b is not None else []) + ([w] if w is not None else [])
    has_b, has_w = b is not None, w is not None

    def kernel(mask, *blocks):
        blocks = list(blocks)
        av = blocks.pop(0)
        bv = blocks.pop(0) if has_b else None
        wv = blocks.pop(0) if has_w else None
        return masked_moments(mask, av, bv, wv, order=order)

    # A weight on (contact,) only, or (time,) only, is broadcast to (time, contact).
    if w is not None and set(w.dims) != {"time", dim} and "time" in active.dims:
        w = w.broadcast_like(active)
        inputs[-1] = w
    packed = contact_sum(kernel, inputs, active, ("term",), {"term": 1 + d**order}, dim=dim)
    count = packed.isel(term=0, drop=True)
    dims = INDEX_DIMS[:order]
    lead = [x for x in packed.dims if x != "term"]
    sums = packed.isel(term=slice(1, None))
    data = sums.data.reshape(sums.shape[:-1] + (d,) * order)
    total = xr.DataArray(data, dims=(*lead, *dims), coords={k: v for k, v in sums.coords.items() if "term" not in v.dims})
    F = safe_divide(total, count)
    if kind == "force_tangential":
        F = 0.5 * (F + F.rename(i="j", j="i").transpose(*F.dims))
    F = F.assign_coords({x: labels for x in dims}).assign_coords(n_contacts=count.astype(np.float64))
    F["n_contacts"].attrs = {"units": "1", "long_name": "number of active contacts N_c"}
    what, units, long_name = KINDS[kind]
    if order == 4:
        long_name = long_name.replace("tensor", "tensor, fourth order").replace(" n n>", " n n n n>").replace(" l l>", " l l l l>")
    if w is not None and weights is not None:
        long_name += f", weighted by {weights if isinstance(weights, str) else (weights.name or 'w')}"
    F.name = f"fabric_{kind}"
    return _attrs(F, _times(units, w_units), long_name, SATAKE, kind=kind, averaged=what,
                  normalization="raw: (1/N_c) sum over active contacts")


@renamed_arguments(F="tensor")
def deviator(tensor: xr.DataArray) -> xr.DataArray:
    """The deviator :math:`F_{ij} - F_{kk} \\delta_{ij} / d` of a second-order tensor (same units).

    Parameters
    ----------
    tensor : (..., i, j) xarray.DataArray
        A second-order tensor F.

    Returns
    -------
    xarray.DataArray, traceless, same dims and units.
    """
    _index_dims(tensor)
    d = tensor.sizes["i"]
    out = tensor - _trace(tensor) * _identity(tensor) / d
    out = out.transpose(*tensor.dims)
    return _attrs(out, tensor.attrs.get("units", "1"), "deviator of " + tensor.attrs.get("long_name", "tensor"),
                  tensor.attrs.get("reference", ""))


def _kanatani2(N: np.ndarray) -> np.ndarray:
    d = N.shape[-1]
    tr = np.trace(N, axis1=-2, axis2=-1)[..., None, None]
    Nh = N / tr
    c = 4.0 if d == 2 else 15.0 / 2.0
    return c * (Nh - np.eye(d) / d)


def _sym_delta_n(N2: np.ndarray) -> np.ndarray:
    """delta_(ij N_kl): the symmetrised product of delta and N (six terms / 6)."""
    d = N2.shape[-1]
    e = np.eye(d)
    t = (np.einsum("ij,...kl->...ijkl", e, N2) + np.einsum("ik,...jl->...ijkl", e, N2)
         + np.einsum("il,...jk->...ijkl", e, N2) + np.einsum("jk,...il->...ijkl", e, N2)
         + np.einsum("jl,...ik->...ijkl", e, N2) + np.einsum("kl,...ij->...ijkl", e, N2))
    return t / 6.0


def _sym_delta_delta(d: int) -> np.ndarray:
    e = np.eye(d)
    return (np.einsum("ij,kl->ijkl", e, e) + np.einsum("ik,jl->ijkl", e, e) + np.einsum("il,jk->ijkl", e, e)) / 3.0


def _kanatani4(N4: np.ndarray) -> np.ndarray:
    d = N4.shape[-1]
    N2 = np.einsum("...ijkk->...ij", N4)
    tr = np.trace(N2, axis1=-2, axis2=-1)[..., None, None]
    N4, N2 = N4 / tr[..., None, None], N2 / tr
    if d == 3:
        return 315.0 / 8.0 * (N4 - 6.0 / 7.0 * _sym_delta_n(N2) + 3.0 / 35.0 * _sym_delta_delta(3))
    return 16.0 * (N4 - _sym_delta_n(N2) + _sym_delta_delta(2) / 8.0)


@renamed_arguments(N="tensor")
def kanatani_second_kind(tensor: xr.DataArray) -> xr.DataArray:
    """Kanatani's (1984) fabric tensor of the second kind, of order 2 or 4.

    The coefficients of the expansion of the direction density in the plane or on the
    sphere, :math:`E(n) = (1 + D_{ij} n_i n_j + D_{ijkl} n_i n_j n_k n_l + \\dots)/S`
    (``S`` = 2 pi or 4 pi), from the moment tensors N (first kind, normalised to trace 1):

    * 3D: :math:`D_{ij} = \\tfrac{15}{2}(N_{ij} - \\tfrac13 \\delta_{ij})`,
      :math:`D_{ijkl} = \\tfrac{315}{8}(N_{ijkl} - \\tfrac67 \\delta_{(ij}N_{kl)}
      + \\tfrac{3}{35} \\delta_{(ij}\\delta_{kl)})`;
    * 2D: :math:`D_{ij} = 4(N_{ij} - \\tfrac12 \\delta_{ij})`,
      :math:`D_{ijkl} = 16(N_{ijkl} - \\delta_{(ij}N_{kl)} + \\tfrac18 \\delta_{(ij}\\delta_{kl)})`,

    with :math:`\\delta_{(ij}N_{kl)}` the symmetrised product (sum over the six index
    placements / 6). Each D is symmetric and traceless; E of order 2 uses D_ij alone, the
    order 4 expansion needs D_ij from the order 2 tensor as well.

    Parameters
    ----------
    tensor : (..., i, j) or (..., i, j, k, l) xarray.DataArray
        A raw moment tensor N from :func:`fabric_tensor` (``order`` 2 or 4).

    Returns
    -------
    xarray.DataArray, dimensionless, same dims.
    """
    dims = _index_dims(tensor)
    func = _kanatani2 if len(dims) == 2 else _kanatani4
    out = xr.apply_ufunc(func, tensor, input_core_dims=[list(dims)], output_core_dims=[list(dims)],
                         dask="parallelized", output_dtypes=[np.float64])
    out = out.transpose(*tensor.dims)
    return _attrs(out, "1", f"Kanatani tensor of the second kind, order {len(dims)}", KANATANI)


#: Named normalisations of :func:`normalize_fabric`: F^ = F / tr F, d = 2 or 3.
CONVENTIONS = {
    "raw": "F itself (YADE utils.fabricTensor prints <n n>)",
    "yade": "F itself (YADE utils.fabricTensor prints <n n>)",
    "trace": "F / tr F",
    "deviator": "F^ - I/d",
    "kanatani": "Kanatani (1984) second kind: 15/2 (F^ - I/3) in 3D, 4 (F^ - I/2) in 2D",
    "lammps": "LAMMPS compute fabric 'contact': 15/2 (F^ - tr(F^)/3 I), literally (also in 2D)",
    "spam": "spam (3D): 15/2 (F^ - I/3), the deviatoric fabric of the second kind",
    "kratos": "4 (F^ - I/d), as the project issue states for Kratos (not checked against Kratos's source)",
}


@renamed_arguments(F="tensor")
def normalize_fabric(tensor: xr.DataArray, convention: str = "trace") -> xr.DataArray:
    """A raw second-order fabric tensor in one of the conventions engines and papers print.

    Parameters
    ----------
    tensor : (..., i, j) xarray.DataArray
        Raw tensor F from :func:`fabric_tensor`.
    convention : str
        One of :data:`CONVENTIONS` (with ``F^ = F / tr F``):

        * ``"raw"`` / ``"yade"``: F (YADE's ``utils.fabricTensor()`` is the raw <n n>);
        * ``"trace"``: F^ (trace 1; equals F for unit normals);
        * ``"deviator"``: F^ - I/d;
        * ``"kanatani"``: Kanatani's (1984) tensor of the second kind,
          15/2 (F^ - I/3) in 3D, 4 (F^ - I/2) in 2D: the a_ij of
          E(n) = (1 + a_ij n_i n_j)/(4 pi) (3D) or /(2 pi) (2D);
        * ``"lammps"``: LAMMPS ``compute fabric ... contact`` (Ouadfel and Rothenburg
          2001), 15/2 (F^ - tr(F^)/3 I); in 2D this is what LAMMPS prints for the
          x, y components of a 2D run (n_z = 0), which is not traceless;
        * ``"spam"``: 15/2 (F^ - I/3) (3D only);
        * ``"kratos"``: 4 (F^ - I/d), as stated in the project's issue (not verified
          against Kratos's source here).

    Returns
    -------
    xarray.DataArray
        Same dims; dimensionless except for ``"raw"``.
    """
    _index_dims(tensor)
    if tensor.ndim and len(_index_dims(tensor)) != 2:
        raise ValueError("normalize_fabric takes a second-order tensor; use kanatani_second_kind for order 4")
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {sorted(CONVENTIONS)}, got {convention!r}")
    d = tensor.sizes["i"]
    if convention in ("raw", "yade"):
        return tensor
    Fh = safe_divide(tensor, _trace(tensor))
    I = _identity(tensor)
    if convention == "trace":
        out = Fh
    elif convention == "deviator":
        out = Fh - I / d
    elif convention == "kanatani":
        out = (4.0 if d == 2 else 7.5) * (Fh - I / d)
    elif convention == "lammps":
        out = 7.5 * (Fh - _trace(Fh) / 3.0 * I)
    elif convention == "spam":
        if d != 3:
            raise ValueError("the spam convention is defined in 3D")
        out = 7.5 * (Fh - I / 3.0)
    else:  # kratos
        out = 4.0 * (Fh - I / d)
    out = out.transpose(*tensor.dims)
    return _attrs(out, "1", f"{tensor.attrs.get('long_name', 'fabric tensor')}, {convention} convention",
                  tensor.attrs.get("reference", ""), convention=CONVENTIONS[convention])


@renamed_arguments(F="tensor")
def anisotropy(tensor: xr.DataArray, convention: str = "rb") -> xr.DataArray:
    """Scalar anisotropy of a second-order fabric tensor (frame-invariant).

    Parameters
    ----------
    tensor : (..., i, j) xarray.DataArray
        Raw fabric tensor F (normalised here by its trace), or an anisotropy tensor of
        :func:`anisotropy_coefficients` with ``convention="tensor"``.
    convention : {"rb", "invariant", "tensor"}
        With :math:`D = F/\\mathrm{tr}F - I/d`:

        * ``"rb"`` (default): the Rothenburg & Bathurst coefficient a of
          E = (1 + a cos 2(theta - theta_a))/(2 pi) in 2D, a = sqrt(A:A/2) with
          A = 4 D (= 2 (lambda_1 - lambda_2)); in 3D a = sqrt(3/2 A:A) with
          A = 15/2 D (Ouadfel & Rothenburg 2001; spam's scalar a).
        * ``"invariant"``: sqrt(d/(d-1) D:D): sqrt(3/2 D:D) in 3D, the difference of the
          principal values in 2D and for an axisymmetric 3D fabric.
        * ``"tensor"``: F is already an anisotropy tensor A: sqrt(A:A/2) in 2D,
          sqrt(3/2 A:A) in 3D (no trace normalisation).

    Returns
    -------
    xarray.DataArray, dims of F without ``i``, ``j``; dimensionless.
    """
    _index_dims(tensor)
    d = tensor.sizes["i"]
    if convention == "tensor":
        A = tensor
        c = 0.5 if d == 2 else 1.5
        long_name = "scalar anisotropy sqrt(A:A/2) (2D) or sqrt(3/2 A:A) (3D)"
    else:
        D = safe_divide(tensor, _trace(tensor)) - _identity(tensor) / d
        if convention == "rb":
            A = D * (4.0 if d == 2 else 7.5)
            c = 0.5 if d == 2 else 1.5
            long_name = "Rothenburg-Bathurst anisotropy coefficient a"
        elif convention == "invariant":
            A, c = D, d / (d - 1.0)
            long_name = "deviatoric fabric invariant sqrt(d/(d-1) D:D)"
        else:
            raise ValueError(f"convention must be 'rb', 'invariant' or 'tensor', got {convention!r}")
    out = np.sqrt(c * (A * A).sum(("i", "j"), skipna=False))
    return _attrs(out, "1", long_name, RB if convention == "rb" else "")


@renamed_arguments(F="tensor")
def principal_values(tensor: xr.DataArray) -> xr.Dataset:
    """Deprecated: :func:`fabric.analyses.eigh`, whose variables are named ``eigenvalue``, ``eigenvector``.

    The same numbers as ``value`` (..., principal) and ``direction`` (..., i, principal),
    ``principal`` from 0; warns ``DeprecationWarning``. Removed in the release after next.
    """
    warnings.warn("fabric.analyses.principal_values is deprecated: use fabric.analyses.eigh (the same numbers, "
                  "named eigenvalue and eigenvector)", DeprecationWarning, stacklevel=outside_stacklevel())
    _index_dims(tensor)
    name = tensor.attrs.get("long_name", "tensor")
    out = eigh(tensor)
    w = _attrs(out["eigenvalue"].copy(), tensor.attrs.get("units", "1"), f"principal values of {name} (major first)",
               tensor.attrs.get("reference", ""))
    v = _attrs(out["eigenvector"].copy(), "1", f"principal directions of {name}", tensor.attrs.get("reference", ""))
    return xr.Dataset({"value": w, "direction": v})


# ---------------------------------------------------------------------------------------
# Rothenburg-Bathurst / Ouadfel-Rothenburg anisotropy coefficients
# ---------------------------------------------------------------------------------------


@numba.njit(nogil=True, cache=True)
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
        Tensors (time, i, j), dimensionless: ``contact`` (a_ij), ``branch`` (a^l_ij),
        ``force_normal`` (a^n_ij), ``force_tangential`` (a^t_ij); scalars (time): ``a``,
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
    I = _identity(phi)
    tr_phi = _trace(phi)
    A = c2 * (phi - (tr_phi / 3.0 if lammps else tr_phi / d) * I)
    A = A.transpose(*phi.dims)

    has_l = "arm_p" in ds and "arm_q" in ds
    has_f = "force_normal" in ds and "force_tangential" in ds
    inputs = [normal, A.fillna(0.0)]
    if has_l:
        inputs.append(_branch(ds))
    if has_f:
        inputs += [ds["force_normal"], ds["force_tangential"]]

    def kernel(mask, n, Ab, *rest):
        rest = list(rest)
        zero = np.zeros((1, 1, 1))
        lv = rest.pop(0) if has_l else zero
        fn = rest.pop(0) if has_f else zero
        ft = rest.pop(0) if has_f else zero
        f64 = lambda x: np.ascontiguousarray(x, dtype=np.float64)
        return _weighted_sums(np.ascontiguousarray(mask), f64(n), f64(Ab), f64(lv), f64(fn), f64(ft), has_l, has_f)

    out = xr.Dataset()
    A_out = _attrs(A.assign_coords(i=labels, j=labels), "1", "contact-normal anisotropy tensor a_ij", OR if d == 3 else RB)
    out["contact"] = A_out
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
            tr = _trace(X)
            dev = X - (tr / 3.0 if lammps else tr / d) * I.assign_coords(i=labels, j=labels)
            return (c * safe_divide(dev, norm)).transpose(*lead, "i", "j")

        if has_l:
            D = part(0)
            out["branch"] = _attrs(scaled_dev(D, _trace(D), c2), "1", "branch-length anisotropy tensor a^l_ij", OR)
            out["l0"] = _attrs(_trace(D), ds["arm_p"].attrs.get("units", "m"), "mean branch length l0", OR)
        if has_f:
            Xn, Xtm, Xt = part(1), part(2), part(3)
            f0 = _trace(Xn)
            out["force_normal"] = _attrs(scaled_dev(Xn, f0, c2), "1", "normal-force anisotropy tensor a^n_ij", OR)
            if lammps:
                at = scaled_dev(Xtm, f0, 5.0)
                ln = "tangential-force tensor of LAMMPS compute fabric (|f_t| n n)"
            else:
                at = (ct * safe_divide(Xt, f0)).transpose(*lead, "i", "j")
                ln = "tangential-force anisotropy tensor a^t_ij"
            out["force_tangential"] = _attrs(at, "1", ln, OR)
            out["f0"] = _attrs(f0, ds["force_normal"].attrs.get("units", "N"), "mean normal force f0", OR)
    c = 0.5 if d == 2 else 1.5
    scalar = {"contact": "a", "branch": "a_l", "force_normal": "a_n", "force_tangential": "a_t"}
    for name in list(out.data_vars):
        if name not in scalar:
            continue
        T = out[name]
        out[scalar[name]] = _attrs(np.sqrt(c * (T * T).sum(("i", "j"), skipna=False)), "1",
                                   f"anisotropy coefficient {scalar[name]} of {name}", RB if d == 2 else OR)
        if d == 2:
            theta = 0.5 * np.arctan2(T.isel(i=0, j=1, drop=True), T.isel(i=0, j=0, drop=True))
            out["theta" + scalar[name][1:] if scalar[name] != "a" else "theta_a"] = _attrs(
                theta, "rad", f"direction of {name} anisotropy (from x)", RB)
    out = out.assign_coords(n_contacts=count)
    out.attrs = {"convention": convention, "reference": f"{RB}; {OR}" + ("; LAMMPS compute fabric" if lammps else "")}
    return out


# ---------------------------------------------------------------------------------------
# Coordination numbers
# ---------------------------------------------------------------------------------------


def _lazy_union_size(ds: xr.Dataset):
    p, q = ds["p"].data, ds["q"].data
    if not (isinstance(p, dsa.Array) or isinstance(q, dsa.Array)):
        return len(np.union1d(p, q))
    size = dask.delayed(lambda a, b: float(len(np.union1d(a, b))))(p, q)
    return xr.DataArray(dsa.from_delayed(size, shape=(), dtype=np.float64))


def coordination_number(ds: xr.Dataset, n_particles: int | None = None, *, dim: str = DIM) -> xr.DataArray:
    """Coordination number :math:`Z = 2 N_c / N_p` per snapshot.

    Parameters
    ----------
    ds : xarray.Dataset
        ``active`` (or ``normal``); ``N_p`` from the ``particle`` coordinate if present,
        else ``n_particles``, else the number of distinct ids in ``p`` and ``q``
        (which misses particles without any contact: pass ``n_particles``).
    n_particles : int, optional
    dim : str

    Returns
    -------
    xarray.DataArray (time), dimensionless; lazy on dask input.
    """
    if "particle" in ds.coords:
        n_p = ds.sizes["particle"]
    elif n_particles is not None:
        n_p = int(n_particles)
    else:
        n_p = _lazy_union_size(ds)
    n_c = active_mask(ds, dim).sum(dim)
    z = safe_divide(2.0 * n_c, xr.DataArray(n_p) if not isinstance(n_p, xr.DataArray) else n_p)
    attrs = {"n_particles": n_p} if isinstance(n_p, int) else {}
    return _attrs(z, "1", "coordination number 2 N_c / N_p", "", **attrs)


def _mechanical_kernel(ids, min_contacts, iterative):
    def kernel(mask, p, q):
        mask = np.asarray(mask, bool)
        t_n = mask.shape[0]
        universe = np.union1d(p, q) if ids is None else ids
        n_p = len(universe)
        p_idx, q_idx = np.searchsorted(universe, p), np.searchsorted(universe, q)
        for k, name in ((p_idx, p), (q_idx, q)):
            if len(k) and (k.max() >= n_p or not np.array_equal(universe[k], name)):
                raise ValueError("contact ids p, q are not all in the particle coordinate")
        alive_c = mask.copy()
        alive_p = np.ones((t_n, n_p), bool)
        offs = (np.arange(t_n) * n_p)[:, None]
        rows = np.arange(t_n)[:, None]
        while True:
            deg = np.bincount((offs + p_idx)[alive_c], minlength=t_n * n_p)
            deg = (deg + np.bincount((offs + q_idx)[alive_c], minlength=t_n * n_p)).reshape(t_n, n_p)
            dead = alive_p & (deg < min_contacts)
            if not dead.any():
                break
            alive_p &= ~dead
            if not iterative:
                # Thornton (2000): drop the rattlers; their contacts still count for the others.
                num = (deg * alive_p).sum(axis=1).astype(float)
                break
            alive_c &= alive_p[rows, p_idx] & alive_p[rows, q_idx]
        if iterative or not dead.any():
            num = 2.0 * alive_c.sum(axis=1)
        den = alive_p.sum(axis=1).astype(float)
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)

    return kernel


def mechanical_coordination_number(
    ds: xr.Dataset,
    min_contacts: int | None = None,
    *,
    iterative: bool = True,
    dim: str = DIM,
) -> xr.DataArray:
    """Mechanical coordination number: Z over the particles that are not rattlers.

    Parameters
    ----------
    ds : xarray.Dataset
        ``active``, the contact coordinates ``p``, ``q``; particle ids from the
        ``particle`` coordinate if present, else the ids seen in ``p`` and ``q``.
    min_contacts : int, optional
        A particle with fewer contacts is a rattler. Default 2, in 2D and 3D: the rattlers
        of Thornton (2000) for frictional assemblies, particles with no contact (N_0) or
        one (N_1), which cannot carry a load (a frictional particle can be held by two
        opposite contacts). For frictionless packings pass ``d + 1`` (3 in 2D, 4 in 3D),
        the fewest contacts that hold a frictionless particle (O'Hern et al. 2003,
        Phys. Rev. E 68, 011306, remove those iteratively). Beware: on a frictional
        packing at Z ~ 4.5 (the embedded YADE sample) the iterative d + 1 rule removes
        every particle (NaN) in most snapshots.
    iterative : bool
        True (default): remove rattlers and their contacts, recount, and repeat until
        every remaining particle has at least ``min_contacts`` contacts (a chain hanging
        off the network goes as a whole); then Z_m = 2 N_c' / N_p' over what remains.
        False: Thornton's (2000) one-step rule, Z_m = (sum of the contacts of the
        retained particles) / (number retained); with ``min_contacts=2`` this is his
        (2 C - N_1) / (N - N_0 - N_1).
    dim : str

    Returns
    -------
    xarray.DataArray (time), dimensionless; NaN where no particle remains. Lazy on dask
    input (one task per time block, the contacts of a snapshot in one chunk).
    """
    ids = np.sort(np.asarray(ds["particle"].values)) if "particle" in ds.coords else None
    m = 2 if min_contacts is None else int(min_contacts)
    kernel = _mechanical_kernel(ids, m, iterative)
    z = contact_apply(kernel, active_mask(ds, dim), [ds["p"], ds["q"]], dim=dim)
    rule = (f"rattlers (fewer than {m} contacts) removed " + ("iteratively with their contacts" if iterative
            else "once (Thornton 2000)"))
    return _attrs(z, "1", "mechanical coordination number (rattlers excluded)", "Thornton (2000)", rule=rule)
