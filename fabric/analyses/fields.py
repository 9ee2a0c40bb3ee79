"""Coarse-grained fields over space: where in the sample contacts roll, slide, align.

``Q(x) = sum_c Q_c W(x - x_c)`` (Goldhirsch 2010; Weinhart et al. 2012) of any quantity at
the contact points (or particle centres), on a grid over the cell, lazily over dask, in 2D
and 3D. :func:`coarse_grain` is the one primitive; the fields below are ratios of its
densities:

* :func:`number_density`, :func:`coordination_field` (``2 n_c / n_p``);
* :func:`fabric_density` (the contact-normal fabric tensor density, whose integral over the
  cell over ``N_c`` is :func:`fabric.analyses.tensors.fabric_tensor`), :func:`fabric_field`
  (the local ``<n n>``) and its anisotropy :func:`fabric_anisotropy`;
* :func:`class_fractions` (the predominantly rolling / sliding / quiescent fractions of
  :func:`fabric.analyses.rolling_sliding.classify`, a ratio of two densities);
* :func:`mean_field` (the contact mean of any variable) and :func:`motion_fields`
  (mean ``|sliding|``, ``|rolling_1|``, ``|rolling_3|``, ``|twisting|``);
* :func:`rolling_direction_tensor` (the local orientation tensor of rolling directions);
* :func:`branch_coarse_grain`: quantities spread along the branch, not at the contact point.

The grid
--------
The grid lives in the cell's fractional coordinates ``s = H^-1 (x - o)`` (``cell`` H, whose
columns are the cell vectors, and ``origin`` o): voxel ``k`` of axis ``a`` is
``k/n <= s_a < (k+1)/n``. In a sheared (Lees-Edwards, triclinic) or deforming cell the
voxels deform with the cell, so a periodic kernel wraps exactly. The planes ``s_y = const``
of a simple-shear cell (x driven by y) are planes of constant height y: a profile along
``y`` is a profile across the shear plane. Model no more than the scene needs: ``along=("y",)``
is a 1D profile (the kernel integrated over the other axes: their average), two axes a 2D
map, three a 3D field (ask for it).

Coordinates: each gridded axis is a dim (``x``, ``y``, ``z``: the cell axes 0, 1, 2, the
global axes of an orthogonal box) whose coordinate is the voxel centre's fraction of the
cell, fixed in the cell (units 1). ``moving=True`` adds ``y_position`` (time, y) [m], the
voxel centre's distance from the origin plane along the plane's normal
(``n_a . o + s_a h_a``, ``h_a = 1 / |row a of H^-1|`` the spacing of the cell's faces),
which moves with the cell.

Kernels and why separable
-------------------------
``kernel="heaviside"`` bins (each point in the voxel that holds it: direct binning);
``"lucy"`` and ``"gaussian"`` (truncated at 3 standard deviations) are products of 1D
kernels along the cell axes, of width ``width`` [m] measured across each pair of faces
(:mod:`fabric.analyses.coarse_graining`). A separable kernel's voxel integral is a product
of 1D CDF differences, exact and cheap, and it telescopes: the grid sum of a density times
the voxel volume equals the contact sum to rounding, for every kernel, in sheared cells and
across the periodic boundary. Against the radial kernels of Weinhart et al. (2012) and
Goldhirsch (2010), ``W(|x - x_c|)``: a product kernel is not isotropic (its level sets are
boxy, slightly wider along the diagonals: in 3D the Gaussian product *is* the radial
Gaussian, the Lucy product is not), which matters for gradients at the scale of ``w`` and
not for profiles and maps resolved well above it; the voxel integral of a radial kernel
has no closed form (MercuryCG samples it at points, so its grid sums conserve only
approximately). In a triclinic cell the product is taken along the cell axes, so its
width is ``w`` across the faces and its shape shears with the cell.

Walls and masks
---------------
A non-periodic axis (``periodic`` False, e.g. walls or a servo-controlled box) is bounded
by the cell's faces, or by ``box``: ``boundary="mirror"`` (default) reflects the kernel's
mass beyond a wall back inside (exact: the wall is a voxel face; conserves),
``"renormalize"`` divides each point's weights by their sum inside (conserves),
``"truncate"`` loses it (the plain convolution). A point beyond a wall (a wall's contact
point lies on it up to rounding) is moved onto the wall first. ``mask`` (bool over the
grid dims, True inside the region studied) makes the density NaN outside the region; the
mass deposited there is not moved (the sum over the region is then the contact sum minus
what fell outside: conservation holds only over the whole grid). Ratios of densities
(fractions, means, coordination) are unaffected by the kernel's normalisation near a wall.

Quantities that live on the branch (the contact stress ``f_i l_j``, Goldhirsch 2010) are spread
along it, from p's reference point to q's touching image, by :func:`branch_coarse_grain`.

References
----------
- Lucy, L.B. (1977). A numerical approach to the testing of the fission hypothesis. Astron. J.
  82.
- Goldhirsch, I. (2010). Stress, stress asymmetry and couple stress: from discrete particles to
  continuous fields. Granular Matter 12, 239-252.
- Weinhart, T., Thornton, A.R., Luding, S. and Bokhove, O. (2012). From discrete particles to
  continuum fields near a boundary. Granular Matter 14, 289-294.
- Weinhart, T., Labra, C., Luding, S. and Ooi, J.Y. (2016). Influence of coarse-graining
  parameters on the analysis of DEM simulations of silo flow. Powder Technology 293, 138-148.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import overload

import dask.array as dsa
import numpy as np
import xarray as xr

from ..contacts import cell_inverse, contact_point_of
from ..errors import ContractError
from . import coarse_graining as cg
from .common import active_mask, component_labels, norm, require
from .directions import rolling_direction
from .reductions import contact_sum, safe_divide

__all__ = [
    "Magnitude",
    "branch_coarse_grain",
    "class_fractions",
    "coarse_grain",
    "coordination_field",
    "face_spacing",
    "fabric_anisotropy",
    "fabric_density",
    "fabric_field",
    "mean_field",
    "motion_fields",
    "number_density",
    "rolling_direction_tensor",
]

AXES = ("x", "y", "z")


# ----------------------------------------------------------------------------- the primitive
def _axes(along, d: int) -> tuple[str, ...]:
    along = (along,) if isinstance(along, str) else tuple(along)
    if not along or len(set(along)) != len(along) or any(a not in AXES[:d] for a in along):
        raise ValueError(f"along must name distinct cell axes among {AXES[:d]}, got {along!r}")
    return along


def _bins(bins, along) -> tuple[int, ...]:
    if isinstance(bins, Mapping):
        out = tuple(int(bins[a]) for a in along)
    else:
        out = (int(bins),) * len(along)
    if min(out) < 1:
        raise ValueError(f"bins must be positive, got {bins!r}")
    return out


def _frame(ds: xr.Dataset, box, d: int):
    """(cell H (time?, i, j), origin (time?, i), periodic flags) of the grid."""
    labels = component_labels(ds, d)
    if box is not None:
        if set(box) != set(AXES[:d]):
            raise ValueError(f"box must give (low, high) for each of {AXES[:d]}, got {sorted(box)}")
        lo = np.array([float(box[a][0]) for a in AXES[:d]])
        hi = np.array([float(box[a][1]) for a in AXES[:d]])
        if not (hi > lo).all():
            raise ValueError(f"box: every high must exceed its low, got {box!r}")
        cell = xr.DataArray(np.diag(hi - lo), dims=("i", "j"), coords={"i": labels, "j": labels})
        origin = xr.DataArray(lo, dims=("i",), coords={"i": labels})
    else:
        require(ds, ["cell"], "the grid over the cell (or pass box={'x': (low, high), ...})")
        cell = ds["cell"]
        origin = ds["origin"] if "origin" in ds else xr.zeros_like(cell.isel(j=0, drop=True))
        if not isinstance(cell.data, dsa.Array) and not (np.abs(np.linalg.det(cell.values)) > 0).all():
            raise ContractError("variable 'cell': singular (no cell, e.g. a YADE scene without a periodic "
                                "cell): pass box={'x': (low, high), ...} to bound the grid")
    if "periodic" in ds:
        periodic = ds["periodic"]
        if periodic.dims != ("i",) or periodic.sizes["i"] != d:
            raise ContractError(f"variable 'periodic': expected one flag per axis {AXES[:d]} on dim 'i', got "
                                f"dims {periodic.dims}")
        periodic = periodic.astype(bool)
    else:
        periodic = xr.DataArray(np.full(d, box is None), dims=("i",))
    return cell, origin, periodic


def face_spacing(ds: xr.Dataset, box: Mapping[str, tuple[float, float]] | None = None) -> xr.DataArray:
    """Distance ``h_a = 1 / |row a of H^-1|`` [m] between the two faces of the cell (or ``box``)
    across each cell axis, dims ``(time, i)``; the voxel spacing of a grid of n bins is ``h_a / n``."""
    d = ds["contact_point"].sizes["i"] if "contact_point" in ds else ds.sizes["i"]
    cell, _, _ = _frame(ds, box, d)
    hinv = cell_inverse(cell)
    h = 1 / norm(hinv.rename(i="_row", j="i")).rename(_row="i")
    return h.assign_attrs(units="m", long_name="distance between the cell's faces across each cell axis")


def _block_kernel(axes_index, shape, kernel, width, wall, recipe, has_plain):
    def kernel_fn(mask, pos, cell, origin, periodic, *quantities):
        # mask (t, c); pos (t, c, i); cell (t, i, j); origin (t, i); periodic (i,); then
        # plain (t, c, p), then each vector (t, c, v) as read (not joined: a copy per block).
        # The flags come as data, not read in coarse_grain: reading them would compute a
        # lazy dataset.
        boundaries = ["periodic" if periodic[a] else wall for a in axes_index]
        n_t = mask.shape[0]
        cell = np.broadcast_to(cell, (n_t, *cell.shape[-2:]))
        origin = np.broadcast_to(origin, (n_t, origin.shape[-1]))
        if width is None:
            widths = np.broadcast_to(1.0 / np.asarray(shape, float), (n_t, len(shape)))
        else:  # w across the faces: h_a = 1 / |row a of H^-1|
            spacing = 1.0 / np.linalg.norm(np.linalg.inv(cell), axis=-1)
            widths = width / spacing[:, axes_index]
        rest = list(quantities)
        plain = rest.pop(0) if has_plain else None
        vectors = rest or None
        return cg.deposit_snapshots(mask, pos, cell, origin, axes_index, shape, kernel, widths, boundaries,
                                    plain=plain, vectors=vectors, recipe=recipe)
    return kernel_fn


class Magnitude:
    """A vector's length ``|a|`` as a quantity of :func:`coarse_grain`, formed in the kernel
    (``coarse_grain(out, {"s": Magnitude("sliding")})``): no ``|a|`` array is made first.

    Parameters
    ----------
    vector : str or xarray.DataArray
        A vector on ``(time, contact, i)``; NaN components give NaN (which does not count).
    """

    def __init__(self, vector: str | xr.DataArray):
        self.vector = vector

    def __repr__(self) -> str:
        return f"Magnitude({getattr(self.vector, 'name', self.vector)!r})"


#: One quantity :func:`coarse_grain` spreads: values, a variable's name, a pair of vectors (their
#: outer product), a :class:`Magnitude`, or None (1 per point: a count).
_Quantity = xr.DataArray | str | tuple[xr.DataArray | str, xr.DataArray | str] | Magnitude | None


def _points(ds: xr.Dataset, position: str) -> xr.DataArray:
    """The positions of the points to coarse-grain: ``ds[position]``, or, for the contact point
    of a dataset without one, p's reference point plus ``arm_p`` (:func:`fabric.contacts.contact_point`)."""
    point = contact_point_of(ds) if position == "contact_point" else None
    if point is not None:
        return point
    require(ds, [position], f"the positions of the points to coarse-grain ({position!r}"
            + (", or 'position' and 'arm_p' to make it)" if position == "contact_point" else ")"))
    return ds[position]


def _plain(v: xr.DataArray, dim: str) -> xr.DataArray:
    rest = [x for x in v.dims if x not in ("time", dim)]
    flat = v.stack(_m=rest) if rest else v.expand_dims(_m=1)
    return flat.drop_vars([c for c in flat.coords if c not in ("time", dim)]).astype(np.float64, copy=False).transpose(..., "_m")


# the result's type follows ``values``: a mapping gives a Dataset, one quantity a DataArray
@overload
def coarse_grain(ds: xr.Dataset, values: Mapping[str, _Quantity], *, along: str | Sequence[str] = ...,
                 bins: int | Mapping[str, int] = ..., kernel: str = ..., width: float | None = ..., boundary: str = ...,
                 box: Mapping[str, tuple[float, float]] | None = ..., mask: xr.DataArray | None = ...,
                 moving: bool = ..., position: str = ..., dim: str = ...) -> xr.Dataset: ...
@overload
def coarse_grain(ds: xr.Dataset, values: _Quantity = ..., *, along: str | Sequence[str] = ...,
                 bins: int | Mapping[str, int] = ..., kernel: str = ..., width: float | None = ..., boundary: str = ...,
                 box: Mapping[str, tuple[float, float]] | None = ..., mask: xr.DataArray | None = ...,
                 moving: bool = ..., position: str = ..., dim: str = ...) -> xr.DataArray: ...
def coarse_grain(
    ds: xr.Dataset,
    values: _Quantity | Mapping[str, _Quantity] = None,
    *,
    along: str | Sequence[str] = ("y",),
    bins: int | Mapping[str, int] = 32,
    kernel: str = "lucy",
    width: float | None = None,
    boundary: str = "mirror",
    box: Mapping[str, tuple[float, float]] | None = None,
    mask: xr.DataArray | None = None,
    moving: bool = False,
    position: str = "contact_point",
    dim: str = "contact",
) -> xr.DataArray | xr.Dataset:
    """The density ``Q(x) = sum_c Q_c W(x - x_c)`` of a point quantity on a grid over the cell.

    Parameters
    ----------
    ds : xarray.Dataset
        Contact data (``contact_point``, ``active``, ``cell``, ``origin``, ``periodic``; without
        ``contact_point``, p's ``position`` plus ``arm_p``: :func:`fabric.contacts.contact_point`),
        or particle data with ``position=\"position\"``, ``dim=\"particle\"``.
    values : DataArray, str, mapping of them, or None
        ``Q_c`` on ``(time, dim[, ...])`` (further dims, e.g. ``i, j``, are kept), a variable
        name, or a mapping ``{name: Q}`` (all spread in one pass: a Dataset back). None: 1
        per point (the number density). A pair ``(a, b)`` of vectors (names or DataArrays on
        ``(time, dim, i)``): the outer product ``a_i b_j`` (dims ``i, j``), formed in the
        kernel without a ``(time, contact, i, j)`` temporary; :class:`Magnitude` ``(a)``
        its length. A NaN ``Q_c`` at an existing point does not count.
    along : str or sequence of {"x", "y", "z"}
        The gridded cell axes; the others are averaged over.
    bins : int or mapping
        Voxels per gridded axis.
    kernel : {"lucy", "gaussian", "heaviside"}
        See the module docstring; ``"heaviside"`` is direct binning.
    width : float, optional
        ``w`` [m, the position's units], across each pair of cell faces: Lucy's support
        radius, the Gaussian's standard deviation. None: one voxel.
    boundary : {"mirror", "renormalize", "truncate"}
        What happens at the walls of a non-periodic axis (module docstring).
    box : mapping, optional
        ``{"x": (low, high), ...}`` [m]: an orthogonal box for data without a cell (walls).
    mask : bool xarray.DataArray, optional
        Over the grid dims (and optionally time): the density is NaN where False.
    moving : bool
        Add the ``<axis>_position`` (time, axis) [m] coordinates that move with the cell.
    position : str
        The points' position variable.
    dim : str
        The point dim.

    Returns
    -------
    xarray.DataArray or Dataset
        Densities, dims ``(time, *along, *extra)``, units ``[Q] m-d`` (m-3 in 3D, m-2 in
        2D), attrs ``kernel``, ``width``, ``bins``; lazy on dask input (one pass).

    Notes
    -----
    The value in voxel ``V_k`` is ``(1 / |V_k|) sum_c Q_c int_{V_k} W(x - x_c) dx``, so that
    ``sum_k |V_k| Q_k = sum_c Q_c`` (to rounding, for every kernel; not with
    ``boundary="truncate"``). ``|V_k| = det H / prod(bins)``.
    """
    pos = _points(ds, position)
    d = pos.sizes["i"]
    axes = _axes(along, d)
    shape = _bins(bins, axes)
    if kernel not in cg.KERNELS:
        raise ValueError(f"kernel must be one of {cg.KERNELS}, got {kernel!r}")
    if boundary not in cg.BOUNDARIES[1:]:
        raise ValueError(f"boundary must be one of {cg.BOUNDARIES[1:]}, got {boundary!r}")
    if width is not None and not (np.isfinite(width) and width > 0):
        raise ValueError(f"width must be a positive length, got {width!r}")
    cell, origin, periodic = _frame(ds, box, d)
    axes_index = [AXES.index(a) for a in axes]

    single = not isinstance(values, Mapping)
    named: dict[str, _Quantity] = dict(values) if isinstance(values, Mapping) else {"density": values}
    plains: list[xr.DataArray] = []
    vectors: list[xr.DataArray] = []
    recipe: list[tuple[int, int, int]] = []
    # per name: (its extra dims, their sizes, their coordinates), and its units
    extras: dict[str, tuple[list, dict, dict]] = {}
    units: dict[str, str] = {}
    n_plain = n_vector = 0

    def variable(v):
        if isinstance(v, str):
            require(ds, [v], "the quantity to coarse-grain")
            v = ds[v]
        if not isinstance(v, xr.DataArray) or dim not in v.dims:
            raise ValueError(f"{name}: the quantity must be a DataArray with the point dim {dim!r}, got "
                             f"{getattr(v, 'dims', type(v).__name__)}")
        return v

    seen: list[tuple[xr.DataArray, int]] = []

    def column(a):
        # the first vector column of ``a`` among the kernel's vectors (each vector passed once)
        nonlocal n_vector
        for b, start in seen:
            # the same data (comparing values would compute a lazy dataset)
            same = a.data is b.data or (isinstance(a.data, dsa.Array) and isinstance(b.data, dsa.Array)
                                         and a.data.name == b.data.name)
            if same and a.dims == b.dims:
                return start
        vectors.append(a.drop_vars([c for c in a.coords if c not in ("time", dim)]).transpose(..., "i"))
        seen.append((a, n_vector))
        n_vector += a.sizes["i"]
        return seen[-1][1]

    for name, v in named.items():
        if v is None:  # a count: 1 per point, made in the kernel
            recipe.append((0, 0, 0))
            extras[name], units[name] = ([], {}, {}), "1"
        elif isinstance(v, Magnitude):  # |a|, made in the kernel
            a = variable(v.vector)
            if a.dims[-1:] != ("i",) and ("i" not in a.dims or len(a.dims) != 3):
                raise ValueError(f"{name}: Magnitude takes a vector on (time, {dim}, i)")
            start = column(a)
            recipe.append((3, start, start + a.sizes["i"]))
            extras[name], units[name] = ([], {}, {}), a.attrs.get("units", "1")
        elif isinstance(v, tuple):  # an outer product a_i b_j, made in the kernel
            a, b = (variable(x) for x in v)
            if "i" not in a.dims or "i" not in b.dims or len(a.dims) != 3 or len(b.dims) != 3:
                raise ValueError(f"{name}: an outer product takes two vectors on (time, {dim}, i)")
            na, nb = a.sizes["i"], b.sizes["i"]
            sa, sb = column(a), column(b)
            recipe += [(2, sa + i, sb + j) for i in range(na) for j in range(nb)]
            labels_a, labels_b = component_labels(a, na), component_labels(b, nb)
            extras[name] = (["i", "j"], {"i": na, "j": nb}, {"i": labels_a, "j": labels_b})
            units[name] = " ".join(u for u in (a.attrs.get("units", "1"), b.attrs.get("units", "1")) if u != "1") or "1"
        else:
            v = variable(v)
            rest = [x for x in v.dims if x not in ("time", dim)]
            extras[name] = (rest, {x: v.sizes[x] for x in rest}, {x: v[x] for x in rest if x in v.coords})
            units[name] = v.attrs.get("units", "1")
            flat = _plain(v, dim)
            recipe += [(1, n_plain + k, 0) for k in range(flat.sizes["_m"])]
            n_plain += flat.sizes["_m"]
            plains.append(flat)
    sizes = [int(np.prod(list(e[1].values()))) if e[0] else 1 for e in extras.values()]
    inputs = []
    if plains:
        inputs.append(xr.concat(plains, dim="_m") if len(plains) > 1 else plains[0])
    inputs += [x.rename(i=f"_v{k}") for k, x in enumerate(vectors)]
    active = active_mask(ds, dim) if dim == "contact" else pos.notnull().all("i")
    if "time" not in active.dims:
        active = active.expand_dims(time=pos["time"]) if "time" in pos.dims else active
    pos = pos.transpose(..., "i")
    kern = _block_kernel(axes_index, shape, kernel, width, boundary, np.array(recipe, np.int64), bool(plains))
    grid_dims = tuple(axes) + ("_out",)
    out_sizes = dict(zip(axes, shape), _out=len(recipe))
    cell_in = cell.transpose(..., "i", "j").rename(i="_ci", j="_cj")
    origin_in = origin.rename(i="_ci")
    periodic_in = periodic.drop_vars(list(periodic.coords)).rename(i="_ci")
    total = contact_sum(kern, [pos, cell_in, origin_in, periodic_in, *inputs], active, grid_dims, out_sizes,
                        dim=dim)
    coords = {a: (a, (np.arange(n) + 0.5) / n,
                  {"units": "1", "long_name": f"position along cell axis {a}, fraction of the cell"})
              for a, n in zip(axes, shape)}
    total = total.assign_coords(coords)
    length_units = pos.attrs.get("units", "m")
    said = "the voxel (bins)" if kernel == "heaviside" else "one voxel" if width is None else f"{width} {length_units}"
    attrs = {"kernel": kernel, "width": said,
             "bins": str(dict(zip(axes, shape))), "boundary": f"periodic axes (variable 'periodic') wrap; walls: {boundary}",
             "reference": "Goldhirsch (2010); Weinhart et al. (2012): sum_c Q_c W(x - x_c), voxel-integrated"}
    if moving:
        total = total.assign_coords(_positions(cell, origin, axes, shape, length_units))
    if mask is not None:
        total = total.where(mask)
    out, start = {}, 0
    for (name, (rest, rsizes, rcoords)), m in zip(extras.items(), sizes):
        part = total.isel(_out=slice(start, start + m))
        start += m
        if rest:
            part = xr.DataArray(part.data.reshape(part.shape[:-1] + tuple(rsizes.values())),
                                dims=part.dims[:-1] + tuple(rest), coords=part.coords).assign_coords(rcoords)
        else:
            part = part.isel(_out=0, drop=True)
        vol = f"{length_units}-{d}"
        u = vol if units[name] in ("1", "") else f"{units[name]} {vol}"
        out[name] = part.assign_attrs(units=u, long_name=f"density of {name}", **attrs)
    return out["density"] if single else xr.Dataset(out)


def branch_coarse_grain(
    ds: xr.Dataset,
    values: xr.DataArray | str | Mapping[str, xr.DataArray | str | None] | None = None,
    *,
    nodes: int = 8,
    **grid,
) -> xr.DataArray | xr.Dataset:
    """Goldhirsch's line integral: ``Q(x) = sum_c Q_c int_0^1 W(x - x_p - lambda l) d lambda``.

    For quantities that live on the branch ``l`` from p's reference point ``x_p`` to q's
    touching image (``x_p + l``, ``l = arm_p - arm_q``; for a wall contact the segment ends at
    the contact point), e.g. the contact part of the stress ``f_i l_j`` (Goldhirsch 2010,
    Weinhart et al. 2012). The integral over lambda is Gauss-Legendre with ``nodes`` points
    (each node a point deposit of :func:`coarse_grain`, all in one pass), so conservation is
    exact as for points (the node weights sum to 1); the line integral itself is exact for
    kernels smooth on the scale ``|l| / nodes`` (for a Heaviside kernel it is a sampling of
    the segment).

    Parameters
    ----------
    ds : xarray.Dataset
        Contacts with ``arm_p``, ``arm_q``, ``contact_point`` (or ``position``: see
        :func:`coarse_grain`), ``active`` and a cell.
    values
        As :func:`coarse_grain`.
    nodes : int
        Quadrature points along each branch.
    **grid
        Keywords of :func:`coarse_grain` (``along``, ``bins``, ``kernel``, ``width`` ...).

    Returns
    -------
    As :func:`coarse_grain`, with attr ``branch`` saying how the line was integrated.
    """
    require(ds, ["arm_p", "arm_q"], "the branch line of each contact")
    contact = _points(ds, "contact_point")
    if int(nodes) < 1:
        raise ValueError(f"nodes must be at least 1, got {nodes!r}")
    lam, weight = np.polynomial.legendre.leggauss(int(nodes))
    lam, weight = 0.5 * (lam + 1.0), weight / weight.sum()
    node = xr.DataArray(lam, dims="_node")
    arm_q = ds["arm_q"]
    if "q_is_wall" in ds.coords:  # a wall's reference point is not a particle centre
        arm_q = xr.where(ds["q_is_wall"], 0.0, arm_q)
    active = active_mask(ds).transpose("time", "contact")
    point = contact - (1 - node) * ds["arm_p"] - node * arm_q
    point = point.where(active).transpose("time", "contact", "_node", "i")
    g = xr.DataArray(weight, dims="_node")

    def along_branch(v):
        if v is None:
            return g.broadcast_like(active).assign_attrs(units="1")
        if isinstance(v, str):
            v = ds[v]
        if isinstance(v, (tuple, Magnitude)):
            raise ValueError("branch_coarse_grain takes plain quantities (DataArrays or names)")
        return (v * g).assign_attrs(v.attrs)

    named = {"density": values} if not isinstance(values, Mapping) else dict(values)
    flat = xr.Dataset({"_point": point, **{k: along_branch(v) for k, v in named.items()}})
    for k in named:
        flat[k] = flat[k].transpose("time", "contact", "_node", ...)
    flat = flat.drop_vars([c for c in flat.coords if c not in ("time", "i", "_node")] +
                          (["contact"] if "contact" in flat.coords else []))
    flat = flat.stack(_branch=("contact", "_node")).drop_vars(["_branch", "contact", "_node"], errors="ignore")
    for name in ("cell", "origin", "periodic"):
        if name in ds:
            flat[name] = ds[name]
    flat["_point"].attrs = {"units": contact.attrs.get("units", "m")}
    out = coarse_grain(flat, {k: flat[k] for k in named} if isinstance(values, Mapping) else flat["density"],
                       position="_point", dim="_branch", **grid)
    how = f"Gauss-Legendre, {int(nodes)} nodes along x_p .. x_p + l (l = arm_p - arm_q)"
    return out.assign_attrs(branch=how)


def _positions(cell, origin, axes, shape, units) -> dict:
    hinv = cell_inverse(cell)
    coords = {}
    for a, n in zip(axes, shape):
        row = hinv.isel(i=AXES.index(a), drop=True).rename(j="i")
        length = norm(row)
        normal = row / length
        base = (normal * origin.assign_coords(i=row["i"].values) if "i" in origin.coords
                else normal * origin).sum("i")
        frac = xr.DataArray((np.arange(n) + 0.5) / n, dims=(a,))
        coords[f"{a}_position"] = (base + frac / length).assign_attrs(
            units=units, long_name=f"distance from the origin across cell axis {a}")
    return coords


# ----------------------------------------------------------------------------- fields
def _ratio(num: xr.DataArray, den: xr.DataArray, units: str, long_name: str, **attrs) -> xr.DataArray:
    keep = {k: v for k, v in num.attrs.items() if k in ("kernel", "width", "bins", "boundary")}
    return safe_divide(num, den).assign_attrs(units=units, long_name=long_name, **keep, **attrs)


def number_density(ds: xr.Dataset, **grid) -> xr.DataArray:
    """Number of contacts per unit volume [m-3, 2D m-2] (:func:`coarse_grain` of 1)."""
    out = coarse_grain(ds, None, **grid)
    return out.assign_attrs(long_name="contact number density")


def coordination_field(ds: xr.Dataset, **grid) -> xr.DataArray:
    """Coordination number field ``Z(x) = 2 n_c(x) / n_p(x)`` [1].

    ``n_c`` the contact number density at the contact points, ``n_p`` the particle number
    density at the particles' ``position`` (the same kernel and grid); a wall contact counts
    as one contact, as in :func:`fabric.analyses.tensors.coordination_number`. NaN where
    no particle's kernel reaches.
    """
    require(ds, ["position"], "the particle number density of the coordination field")
    n_c = coarse_grain(ds, None, **grid)
    n_p = coarse_grain(ds, None, **{**grid, "position": "position", "dim": "particle"})
    return _ratio(2 * n_c, n_p, "1", "coordination number 2 n_c / n_p")


def fabric_density(ds: xr.Dataset, **grid) -> xr.DataArray:
    """Contact-normal fabric tensor density ``sum_c n_i n_j W(x - x_c)`` [m-3], dims
    ``(time, *along, i, j)``; its integral over the cell divided by ``N_c`` is the
    :func:`fabric.analyses.tensors.fabric_tensor` of kind ``"normal"`` (Satake 1982)."""
    require(ds, ["normal"], "the contact-normal fabric density")
    out = coarse_grain(ds, {"nn": ("normal", "normal")}, **grid)["nn"]
    return out.assign_attrs(long_name="contact-normal fabric tensor density sum n n W")


def fabric_field(ds: xr.Dataset, **grid) -> xr.DataArray:
    """The local contact-normal fabric tensor ``<n n>(x)`` = fabric density / contact number
    density [1], dims ``(time, *along, i, j)``, trace 1; NaN where there are no contacts.
    Its anisotropy: ``fabric.analyses.tensors.anisotropy(fabric_field(ds))``."""
    require(ds, ["normal"], "the contact-normal fabric field")
    both = coarse_grain(ds, {"nn": ("normal", "normal"), "count": None}, **grid)
    return _ratio(both["nn"], both["count"], "1", "local contact-normal fabric tensor <n n>",
                  reference="Satake (1982), coarse-grained")


def fabric_anisotropy(ds: xr.Dataset, convention: str = "rb", **grid) -> xr.DataArray:
    """The scalar anisotropy [1] of the local contact-normal fabric :func:`fabric_field`
    (:func:`fabric.analyses.tensors.anisotropy`, ``convention`` as there), dims
    ``(time, *along)``; NaN where there are no contacts."""
    from .tensors import anisotropy

    F = fabric_field(ds, **grid)
    keep = {k: v for k, v in F.attrs.items() if k in ("kernel", "width", "bins", "boundary")}
    return anisotropy(F, convention).assign_attrs(**keep)


def mean_field(ds: xr.Dataset, values: xr.DataArray | str, **grid) -> xr.DataArray:
    """The local contact mean ``sum_c Q_c W / sum_c W`` of any variable [its units]; contacts
    where ``Q_c`` is NaN are left out of both sums; NaN where no contact counts."""
    v = ds[values] if isinstance(values, str) else values
    name = values if isinstance(values, str) else (v.name or "quantity")
    both = coarse_grain(ds, {"q": v, "n": v.notnull().astype(float).assign_attrs(units="1")}, **grid)
    n = both["n"]
    return _ratio(both["q"], n, v.attrs.get("units", "1"), f"local contact mean of {name}")


def motion_fields(
    out: xr.Dataset,
    motions: Sequence[str] = ("sliding", "rolling_1", "rolling_3", "twisting"),
    **grid,
) -> xr.Dataset:
    """Local means of ``|motion|`` (Kuhn and Bagi 2005, eq. 33, 34, 44, 45): one pass for all.

    Parameters
    ----------
    out : xarray.Dataset
        Output of :func:`fabric.decompose` with ``contact_point`` (or ``position``, ``arm_p``); motions it lacks (e.g.
        ``twisting`` in 2D) are skipped.
    motions : sequence of str
    **grid
        As :func:`coarse_grain`.

    Returns
    -------
    xarray.Dataset
        ``mean_abs_<motion>`` (time, *along), in the motion's units; NaN without contacts.
    """
    have = [m for m in motions if m in out]
    if not have:
        raise ValueError(f"none of the motions {list(motions)} is in the dataset")
    sums = {}
    for m in have:
        v = out[m]
        sums[m] = Magnitude(v) if "i" in v.dims else abs(v)
        defined = v.notnull().all("i") if "i" in v.dims else v.notnull()
        sums[m + "/n"] = defined.astype(float).assign_attrs(units="1")
    both = coarse_grain(out, sums, **grid)
    return xr.Dataset({f"mean_abs_{m}": _ratio(both[m], both[m + "/n"], out[m].attrs.get("units", "1"),
                                               f"local mean |{m}|", reference=out[m].attrs.get("reference", ""))
                       for m in have})


def class_fractions(
    out: xr.Dataset,
    rolling: str = "rolling_3",
    *,
    classes: xr.DataArray | None = None,
    grid: Mapping | None = None,
    **classify_kwargs,
) -> xr.DataArray:
    """Local fractions of predominantly rolling, sliding and quiescent contacts [1].

    The class of each contact is :func:`fabric.analyses.rolling_sliding.classify`'s (or
    ``classes``); fraction = density of the class / density of the classified contacts
    (a ratio of two densities), NaN where no classified contact's kernel reaches.

    Parameters
    ----------
    out : xarray.Dataset
        Output of :func:`fabric.decompose` with ``contact_point`` (or ``position``, ``arm_p``).
    rolling : str
    classes : (time, contact) DataArray of int, optional
    grid : mapping, optional
        Keyword arguments of :func:`coarse_grain`.
    **classify_kwargs
        Passed to ``classify``.

    Returns
    -------
    xarray.DataArray, dims ``(time, *along, motion)``, ``motion`` = rolling, sliding, quiescent.
    """
    from .rolling_sliding import CLASSES, classify

    codes = classify(out, rolling, **classify_kwargs) if classes is None else classes
    onehot = xr.concat([(codes == k) for k in range(len(CLASSES))], dim="motion").astype(float)
    onehot = onehot.where(codes >= 0).assign_coords(motion=list(CLASSES)).assign_attrs(units="1")
    both = coarse_grain(out, {"k": onehot, "n": (codes >= 0).astype(float).assign_attrs(units="1")},
                        **dict(grid or {}))
    frac = _ratio(both["k"], both["n"], "1", "local fraction of contacts",
                  **{k: v for k, v in codes.attrs.items() if k in ("rule", "rolling_definition", "over")})
    return frac.transpose("time", ..., "motion").rename("fraction")


def rolling_direction_tensor(out: xr.Dataset, rolling: str = "rolling_3", **grid) -> xr.DataArray:
    """Local orientation tensor ``<d_i d_j>`` of the rolling directions ``d``
    (:func:`fabric.analyses.directions.rolling_direction`) [1], dims ``(time, *along, i, j)``,
    over the contacts whose direction is defined; NaN where there are none."""
    dirs = rolling_direction(out, rolling)
    defined = dirs.notnull().all("i").astype(float).assign_attrs(units="1")
    both = coarse_grain(out, {"dd": (dirs, dirs), "n": defined}, **grid)
    return _ratio(both["dd"], both["n"], "1", f"local orientation tensor of {rolling} directions")
