"""The archive's format on disk: what a fabric archive holds and how its values are stored.

The format attribute and version, the default chunking, the layout of the variables (read
from the first snapshot or from the file), how bools, strings, fill values and attributes are
stored, the checks that appended data fit the archive and continue its series, and the
opening of a file as a fabric archive. :mod:`fabric.io.archive` writes and reads archives with
these; the format itself is described there.
"""

from __future__ import annotations

import functools
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import netCDF4
import numpy as np
import xarray as xr

from ..errors import ArchiveError
from ..schema import VARIABLES

__all__ = ["FORMAT_VERSION", "DEFAULT_CHUNKS", "SERIES_ATTRS", "SERIES_VAR_ATTRS", "ArchiveLayout", "check_series"]

#: Global attribute marking a fabric archive, and its format version.
FORMAT_ATTR = "fabric_archive_format"
FORMAT_VERSION = 2
CONVENTIONS = "CF-1.10"

#: Default chunk lengths along ``time``, ``contact`` and ``particle``.
#:
#: A chunk of a 3-vector float64 variable is 16 x 256 x 3 x 8 B = 96 KiB uncompressed.
#: Reading one snapshot decompresses 16 snapshots' worth of data; reading the series of
#: one contact decompresses 256 contacts' worth. ``benchmarks/archive.py`` (400 snapshots
#: x 5000 contacts, 370 MB; ``benchmarks/results/archive.md``) measured this against
#: (32, 512), (64, 128), (8, 1024), snapshot-shaped (1, all contacts), series-shaped
#: (all times, 32) and contiguous layouts: a snapshot reads in 87-89 ms and one contact's
#: whole history in 100-101 ms, where every other compressed layout is 3-20x slower on one
#: of the two (snapshot-shaped 22 ms and 1.9 s, series-shaped 1.6 s and 23 ms; (32, 512)
#: about 2x slower on both); 100 consecutive contacts 188-198 ms, 100 scattered 1.8 s
#: (they touch every contact chunk, in any compressed layout). ``time`` is also
#: the write buffer: the writer holds 16 snapshots in memory and writes each chunk once,
#: whole, so no chunk is recompressed.
DEFAULT_CHUNKS: dict[str, int] = {"time": 16, "contact": 256, "particle": 256}

INTERNAL_ATTRS = (FORMAT_ATTR,)


# ---------------------------------------------------------------------------------------
# The layout: what the archive holds, from the first snapshot or from the file
# ---------------------------------------------------------------------------------------


@dataclass
class ArchiveVariable:
    """One archived variable: dims and dtype (bool, not the int8 on disk)."""

    name: str
    dims: tuple[str, ...]
    dtype: np.dtype

    @property
    def timed(self) -> bool:
        return "time" in self.dims

    @property
    def per_contact(self) -> bool:
        return "contact" in self.dims


@dataclass
class ArchiveLayout:
    variables: dict[str, ArchiveVariable] = field(default_factory=dict)
    coords: set[str] = field(default_factory=set)

    @classmethod
    def from_dataset(cls, ds: xr.Dataset) -> ArchiveLayout:
        layout = cls({n: ArchiveVariable(n, v.dims, v.dtype) for n, v in ds.variables.items()}, set(ds.coords))
        for var in layout.variables.values():
            check_storable(var)
        return layout

    @classmethod
    def from_netcdf(cls, nc: netCDF4.Dataset) -> ArchiveLayout:
        variables = {}
        for name, v in nc.variables.items():
            if is_chars(v):
                variables[name] = ArchiveVariable(name, v.dimensions[:-1], np.dtype("U"))
                continue
            dtype = np.dtype(bool) if is_bool(v) else np.dtype("U" if v.dtype is str else v.dtype)
            variables[name] = ArchiveVariable(name, v.dimensions, dtype)
        coords = set(nc.dimensions) & set(nc.variables)
        for v in nc.variables.values():
            coords.update(getattr(v, "coordinates", "").split())
        coords.update(getattr(nc, "coordinates", "").split())
        return cls(variables, coords)


def has_steps(layout: ArchiveLayout) -> bool:
    """Snapshots numbered by an integer ``step`` on ``time`` (the engines' readers)."""
    var = layout.variables.get("step")
    return var is not None and var.dims == ("time",) and var.dtype.kind in "iu"


def archived_steps(nc: netCDF4.Dataset) -> np.ndarray | None:
    """The archive's steps, in its order (None where it has none)."""
    if "step" not in nc.variables or nc["step"].dimensions != ("time",) or nc["step"].dtype.kind not in "iu":
        return None
    return np.asarray(nc["step"][:])


def is_bool(v: netCDF4.Variable) -> bool:
    return "dtype" in v.ncattrs() and v.getncattr("dtype") == "bool"


def check_storable(var: ArchiveVariable) -> None:
    kind = var.dtype.kind
    if kind in "mM":
        raise ArchiveError(
            f"variable {var.name!r} has dtype {var.dtype}; the archive stores time as numbers "
            "in seconds (the data contract): convert it first"
        )
    if kind not in "biufUO" or var.dtype.itemsize == 2 and kind == "f":
        raise ArchiveError(f"variable {var.name!r} has dtype {var.dtype}, which netCDF4 cannot store")
    if kind in "UO" and (var.timed or var.per_contact):
        raise ArchiveError(f"variable {var.name!r}: strings are only stored for static variables")
    order = [d for d in var.dims if d in ("time", "contact")]
    if tuple(order) != var.dims[: len(order)] or order == ["contact", "time"]:
        raise ArchiveError(
            f"variable {var.name!r} has dims {var.dims}; the archive stores time first, then "
            "contact (the data contract's order): transpose it first"
        )


#: Name stem of the character dim of a string variable (``string1``: xarray's own convention).
CHAR_DIM = "string"


def is_chars(v: netCDF4.Variable) -> bool:
    """A string variable stored as fixed-width UTF-8 characters (archive format 2)."""
    return v.dtype == np.dtype("S1") and "_Encoding" in v.ncattrs() and bool(v.dimensions) and \
        v.dimensions[-1].startswith(CHAR_DIM)


def put_values(target: netCDF4.Variable, region: tuple, values: np.ndarray, dtype: np.dtype) -> None:
    if dtype == bool:
        values = values.astype("i1")
    elif dtype.kind in "UO" and target.dtype is str:  # a netCDF string variable (archive format 1)
        values = np.asarray(values, dtype=object)
    elif dtype.kind in "UO":  # characters: netCDF4 encodes a str array (its _Encoding)
        values = np.asarray(values, dtype=str)
    target[region if region else slice(None)] = values


def fill_value(dtype: np.dtype, raw: bool = False):
    """The fill value: NaN for floats, False (0) for bool, netCDF's default for ints."""
    if dtype.kind == "f":
        return dtype.type(np.nan)
    if dtype == bool:
        return False if raw else np.int8(0)
    if dtype.kind in "iu":
        return netCDF4.default_fillvals[dtype.str[1:]] if raw else None
    return None


def schema_attrs(name: str) -> dict[str, str]:
    spec = VARIABLES.get(name)
    if spec is None:
        return {}
    return {"units": spec.units, "long_name": spec.long_name}


def storable_attr(value) -> bool:
    """netCDF attributes: strings, numbers, 1-D numeric arrays (not bools: no such type)."""
    if isinstance(value, str):
        return True
    array = np.asarray(value) if isinstance(value, (int, float, np.number, list, tuple, np.ndarray)) else None
    return array is not None and array.ndim <= 1 and array.dtype.kind in "iuf" and array.size > 0


def set_attrs(target, attrs: Mapping, name: str | None) -> None:
    for key, value in attrs.items():
        if not storable_attr(value):
            where = f"variable {name!r}" if name else "the dataset"
            raise ArchiveError(
                f"attribute {key!r} of {where} is {value!r} ({type(value).__name__}); netCDF "
                "attributes hold strings, numbers and numeric arrays"
            )
        target.setncattr(key, value)


def check_contact_identity(block: xr.Dataset) -> None:
    if "contact" in block.dims and not {"p", "q"} <= set(block.variables):
        raise ArchiveError("contacts need their identity: coordinates 'p' and 'q' on dim 'contact'")


def check_matches(block: xr.Dataset, layout: ArchiveLayout, nc: netCDF4.Dataset, static: dict) -> None:
    """Clear error if a block's variables, dims, sizes, dtypes or static values differ."""
    check_contact_identity(block)
    missing = sorted(set(layout.variables) - set(block.variables))
    extra = sorted(set(block.variables) - set(layout.variables))
    if missing:
        raise ArchiveError(f"variable {missing[0]!r} is in the archive but missing from the appended data")
    if extra:
        raise ArchiveError(
            f"variable {extra[0]!r} of the appended data is not in the archive "
            f"(the archive holds {sorted(layout.variables)})"
        )
    for name, var in layout.variables.items():
        found = block.variables[name]
        if found.dims != var.dims:
            raise ArchiveError(f"variable {name!r}: expected dims {var.dims}, found {found.dims}")
        if found.dtype != var.dtype and not (var.dtype.kind == found.dtype.kind == "U"):
            raise ArchiveError(f"variable {name!r}: expected dtype {var.dtype}, found {found.dtype}")
    for dim, size in block.sizes.items():
        if dim not in ("time", "contact") and len(nc.dimensions[dim]) != size:
            raise ArchiveError(f"dim {dim!r}: expected size {len(nc.dimensions[dim])}, found {size}")
    for name, var in layout.variables.items():
        if not var.timed and not var.per_contact:
            if name not in static:
                static[name] = np.asarray(nc[name][:])
            stored, found = static[name], np.asarray(block.variables[name].values)
            if var.dtype.kind == "U":
                stored, found = stored.astype(str), found.astype(str)
            if not np.array_equal(stored.astype(var.dtype), found, equal_nan=var.dtype.kind == "f"):
                raise ArchiveError(
                    f"static variable {name!r} differs from the archive's: expected "
                    f"{stored.tolist()}, found {found.tolist()}"
                )


#: Global attributes that define a series, not a piece of it: an append (or a part of a
#: parts archive) must bring the same value as the archive where both have the key. Values:
#: what each says, for the message.
SERIES_ATTRS: dict[str, str] = {
    "engine": "the engine",
    "time_source": "the times (dt and time origin)",
    "time_level": "the instant of a step each variable belongs to",
    "contact_columns": "the contact dump's columns",
    "force_convention": "the contact force convention",
    "units": "the units",
}

#: Variable attributes that define a series: the contact arm convention (``arms=``) and units.
SERIES_VAR_ATTRS = ("contact_point", "units")

#: The wall dump files named in ``contact_columns`` are provenance, not the columns.
_FROM_FILES = re.compile(r" from [^;]*")


def _series_value(key: str, value) -> Any:
    value = value.tolist() if isinstance(value, np.ndarray) else value
    if key == "contact_columns" and isinstance(value, str):
        return _FROM_FILES.sub("", value)
    return value


def check_series(archived: Mapping, incoming: Mapping, archive_name: str | os.PathLike, incoming_name: str | os.PathLike,
                 *, variable: str | None = None) -> None:
    """ArchiveError where ``incoming`` attributes say another series than ``archived``'s.

    Parameters
    ----------
    archived, incoming : mapping
        Global attributes (or, with ``variable``, that variable's attributes) of the
        archive and of the data to add. Keys missing on either side are not compared.
    archive_name, incoming_name : str or path-like
        What to call each in the message (a path, or "the appended data").
    variable : str, optional
        Compare the attributes of this variable (:data:`SERIES_VAR_ATTRS`) instead of the
        global ones (:data:`SERIES_ATTRS`).

    Raises
    ------
    ArchiveError
        Naming the attribute, what it means, and both values.
    """
    keys = SERIES_VAR_ATTRS if variable else SERIES_ATTRS
    for key in keys:
        if key in archived and key in incoming and _series_value(key, archived[key]) != _series_value(
                key, incoming[key]):
            what = f"attribute {key!r} of variable {variable!r}" if variable else (
                f"attribute {key!r} ({SERIES_ATTRS[key]})")
            raise ArchiveError(
                f"{incoming_name} and {archive_name} are not one series: {what} differs: {archive_name} has "
                f"{archived[key]!r}, {incoming_name} {incoming[key]!r}; write them to separate archives"
            )


EXPECTED = (
    f"expected a netCDF4 file written by fabric.io.to_archive "
    f"(global attribute {FORMAT_ATTR} = {FORMAT_VERSION})"
)


def require_format(attrs: Mapping, path: Path) -> None:
    """ArchiveError unless the global attributes mark a fabric archive this code reads."""
    version = attrs.get(FORMAT_ATTR)
    if version is None:
        raise ArchiveError(f"{path} is not a fabric archive: {EXPECTED}; found global attributes {list(attrs)}")
    if int(version) > FORMAT_VERSION:
        raise ArchiveError(f"{path} has archive format {version}; this fabric reads format {FORMAT_VERSION}")


def open_netcdf(file: Path, mode: str, shown_as: Path) -> netCDF4.Dataset:
    """netCDF4 handle on a fabric archive; errors name ``shown_as`` (the user's path)."""
    try:
        nc = netCDF4.Dataset(file, mode)
    except OSError as err:
        raise ArchiveError(f"{shown_as} is not a fabric archive: {EXPECTED}; netCDF4 says: {err}") from None
    try:
        require_format({k: nc.getncattr(k) for k in nc.ncattrs()}, shown_as)
    except ArchiveError:
        nc.close()
        raise
    return nc


def chunk_of(nc: netCDF4.Dataset, dim: str) -> int | None:
    """The chunk length along ``dim`` of the first chunked multi-dim variable using it."""
    fallback = None
    for v in nc.variables.values():
        if dim in v.dimensions and v.dtype is not str:
            chunking = v.chunking()
            if chunking == "contiguous":
                continue
            length = chunking[v.dimensions.index(dim)]
            if len(v.dimensions) > 1:
                return length
            fallback = fallback or length
    return fallback


@functools.cache  # metadata.version parses the metadata file (1-5 ms a call, once an archive written)
def package_version() -> str:
    try:
        return metadata.version("granular-fabric")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "unknown"
