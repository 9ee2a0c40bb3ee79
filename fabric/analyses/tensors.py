"""Fabric tensors of a contact history: the raw moments and the normalisations engines print.

All functions take a dataset in the data contract (``DESIGN.md``) and reduce over
``contact``, counting only active contacts; they are lazy on dask input (nothing is
computed until asked), read each chunk once, work in 2D (``i = x, y``) and 3D, and give
NaN for a snapshot without active contacts.

* :func:`fabric_tensor` -- the RAW moment tensor ``<w a_i b_j>`` over active contacts
  (contact normals, branch vectors, normal or tangential forces; order 2 or 4);
* :func:`deviator`, :func:`normalize_fabric`, :func:`anisotropy`,
  :func:`kanatani_second_kind` -- the normalisations that engines and papers print;
* :func:`principal_values` -- eigenvalues and eigenvectors over time (deprecated:
  :func:`fabric.analyses.eigh`);
* :func:`~fabric.analyses.coefficients.anisotropy_coefficients` (in
  :mod:`fabric.analyses.coefficients`) and
  :func:`~fabric.analyses.coordination.coordination_number`,
  :func:`~fabric.analyses.coordination.mechanical_coordination_number` (in
  :mod:`fabric.analyses.coordination`) are importable from here too, as before.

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
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Hashable

import numpy as np
import xarray as xr

from .reductions import DIM, contact_sum, masked_moments, safe_divide
from .common import active_mask, component_labels, eigh
from .outputs import KANATANI as KANATANI
from .outputs import OR as OR
from .outputs import RB as RB
from .outputs import SATAKE as SATAKE
from .._deprecation import outside_stacklevel, renamed_arguments
from ..errors import require_variables

__all__ = [
    "CONVENTIONS",
    "KINDS",
    "anisotropy",
    "deviator",
    "fabric_tensor",
    "kanatani_second_kind",
    "normalize_fabric",
    "principal_values",
]

INDEX_DIMS = ("i", "j", "k", "l")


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


def index_dims(F: xr.DataArray) -> tuple[str, ...]:
    dims = tuple(d for d in INDEX_DIMS if d in F.dims)
    if len(dims) not in (2, 4):
        raise ValueError(f"expected a tensor with dims ('i', 'j') or ('i', 'j', 'k', 'l'), got {F.dims}")
    return dims


def identity(F: xr.DataArray, a: str = "i", b: str = "j") -> xr.DataArray:
    d = F.sizes[a]
    coords = {k: F[k].values for k in (a, b) if k in F.coords}
    return xr.DataArray(np.eye(d), dims=(a, b), coords=coords)


def trace(F: xr.DataArray) -> xr.DataArray:
    return (F * identity(F)).sum(("i", "j"), skipna=False)


def with_attrs(F: xr.DataArray, units: str, long_name: str, reference: str, **extra) -> xr.DataArray:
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


def branch_vector(ds: xr.Dataset) -> xr.DataArray:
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
        a, b = branch_vector(ds), None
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
    return with_attrs(F, _times(units, w_units), long_name, SATAKE, kind=kind, averaged=what,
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
    index_dims(tensor)
    d = tensor.sizes["i"]
    out = tensor - trace(tensor) * identity(tensor) / d
    out = out.transpose(*tensor.dims)
    return with_attrs(out, tensor.attrs.get("units", "1"), "deviator of " + tensor.attrs.get("long_name", "tensor"),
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
    dims = index_dims(tensor)
    func = _kanatani2 if len(dims) == 2 else _kanatani4
    out = xr.apply_ufunc(func, tensor, input_core_dims=[list(dims)], output_core_dims=[list(dims)],
                         dask="parallelized", output_dtypes=[np.float64])
    out = out.transpose(*tensor.dims)
    return with_attrs(out, "1", f"Kanatani tensor of the second kind, order {len(dims)}", KANATANI)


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
    index_dims(tensor)
    if tensor.ndim and len(index_dims(tensor)) != 2:
        raise ValueError("normalize_fabric takes a second-order tensor; use kanatani_second_kind for order 4")
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {sorted(CONVENTIONS)}, got {convention!r}")
    d = tensor.sizes["i"]
    if convention in ("raw", "yade"):
        return tensor
    Fh = safe_divide(tensor, trace(tensor))
    I = identity(tensor)
    if convention == "trace":
        out = Fh
    elif convention == "deviator":
        out = Fh - I / d
    elif convention == "kanatani":
        out = (4.0 if d == 2 else 7.5) * (Fh - I / d)
    elif convention == "lammps":
        out = 7.5 * (Fh - trace(Fh) / 3.0 * I)
    elif convention == "spam":
        if d != 3:
            raise ValueError("the spam convention is defined in 3D")
        out = 7.5 * (Fh - I / 3.0)
    else:  # kratos
        out = 4.0 * (Fh - I / d)
    out = out.transpose(*tensor.dims)
    return with_attrs(out, "1", f"{tensor.attrs.get('long_name', 'fabric tensor')}, {convention} convention",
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
    index_dims(tensor)
    d = tensor.sizes["i"]
    if convention == "tensor":
        A = tensor
        c = 0.5 if d == 2 else 1.5
        long_name = "scalar anisotropy sqrt(A:A/2) (2D) or sqrt(3/2 A:A) (3D)"
    else:
        D = safe_divide(tensor, trace(tensor)) - identity(tensor) / d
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
    return with_attrs(out, "1", long_name, RB if convention == "rb" else "")


@renamed_arguments(F="tensor")
def principal_values(tensor: xr.DataArray) -> xr.Dataset:
    """Deprecated: :func:`fabric.analyses.eigh`, whose variables are named ``eigenvalue``, ``eigenvector``.

    The same numbers as ``value`` (..., principal) and ``direction`` (..., i, principal),
    ``principal`` from 0; warns ``DeprecationWarning``. Removed in the release after next.
    """
    warnings.warn("fabric.analyses.principal_values is deprecated: use fabric.analyses.eigh (the same numbers, "
                  "named eigenvalue and eigenvector)", DeprecationWarning, stacklevel=outside_stacklevel())
    index_dims(tensor)
    name = tensor.attrs.get("long_name", "tensor")
    out = eigh(tensor)
    w = with_attrs(out["eigenvalue"].copy(), tensor.attrs.get("units", "1"), f"principal values of {name} (major first)",
               tensor.attrs.get("reference", ""))
    v = with_attrs(out["eigenvector"].copy(), "1", f"principal directions of {name}", tensor.attrs.get("reference", ""))
    return xr.Dataset({"value": w, "direction": v})


#: Names defined in their own modules since session 6, importable from here as before.
_MOVED = {"anisotropy_coefficients": "coefficients", "coordination_number": "coordination",
          "mechanical_coordination_number": "coordination"}


def __getattr__(name: str) -> object:
    # PEP 562: loaded on first use, so that those modules may import this one.
    if name in _MOVED:
        return getattr(importlib.import_module(f".{_MOVED[name]}", __package__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
