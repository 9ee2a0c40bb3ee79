"""The archive's codec: the HDF5 filters (compressor, level, shuffle) of its variables.

One file holds one codec (an append keeps the archive's): :class:`Codec`, the writer's
:data:`CODECS` and :data:`DEFAULT_CODEC` (zstd level 1, no shuffle; ``benchmarks/results/codec.md``),
:func:`resolve_codec` for the user's options and :func:`codec_of` for a file's own.
"""

from __future__ import annotations

import os

from dataclasses import dataclass
from typing import Any

import netCDF4
import numpy as np

from ..errors import ArchiveError

__all__ = ["CODECS", "Codec", "DEFAULT_CODEC", "resolve_codec", "refuse_other_codec", "codec_of"]

#: Codecs the writer knows: name -> (default level, allowed levels).
CODECS: dict[str, tuple[int | None, range | None]] = {
    "zstd": (1, range(1, 23)),
    "zlib": (4, range(1, 10)),
    "none": (None, None),
}


@dataclass(frozen=True)
class Codec:
    """The HDF5 filters of an archive's variables: a compressor, its level, shuffle or not.

    Attributes
    ----------
    name : {"zstd", "zlib", "none"}
        The compressor (netCDF-C's built-in zstd and deflate filters), or none.
    level : int or None
        zstd 1-22, zlib 1-9; None for ``"none"``.
    shuffle : bool
        The byte-shuffle filter before zlib (netCDF4 sets it with zlib only). It slows
        writing and reading (zlib 4 on the LAMMPS series: 18 against 21 MB/s written, 112
        against 142 MB/s read) and moves the ratio by a few per cent either way; zstd 1
        without it beats both, so the default is off (``benchmarks/results/codec.md``).
    """

    name: str
    level: int | None = None
    shuffle: bool = False

    def __str__(self) -> str:
        if self.name == "none":
            return "none"
        return f"{self.name} {self.level}{' + shuffle' if self.shuffle else ''}"

    def netcdf4_kwargs(self) -> dict[str, Any]:
        """Keywords of ``netCDF4.Dataset.createVariable`` that set these filters."""
        if self.name == "none":
            return {"compression": None, "shuffle": False}
        return {"compression": self.name, "complevel": self.level, "shuffle": self.shuffle}


#: The default codec: zstd 1 without shuffle. On the LAMMPS fixture series it compresses
#: better than the old default, zlib 4 + shuffle (1.86 against 1.79), and writes 3x and
#: reads 2.3x faster; zstd 3-9 gain under 1 % of ratio (benchmarks/results/codec.md).
DEFAULT_CODEC = Codec("zstd", 1, False)


def resolve_codec(
    compression: str | Codec | None = None,
    level: int | None = None,
    shuffle: bool | None = None,
    complevel: int | None = None,
) -> Codec | None:
    """The codec asked for, checked; None where nothing was asked.

    Parameters
    ----------
    compression : {"zstd", "zlib", "none"} or Codec, optional
        The compressor.
    level : int, optional
        Its level (default: zstd 1, zlib 4).
    shuffle : bool, optional
        The shuffle filter (default off; zlib only).
    complevel : int, optional
        Legacy (the option before ``compression=``), meaning what it always meant: zlib
        at that level with shuffle, 0 for none. Not together with the others.

    Returns
    -------
    Codec or None
        None when all four are None: a new archive then gets :data:`DEFAULT_CODEC`, an
        append the archive's own codec.

    Raises
    ------
    ValueError
        An unknown codec name, a level out of the codec's range, a level with ``"none"``,
        shuffle with another codec than zlib, or ``complevel`` together with the others.
    """
    if complevel is not None:
        if compression is not None or level is not None or shuffle is not None:
            raise ValueError("complevel= is the legacy spelling of compression='zlib', level=N, shuffle=True: "
                             "give either complevel= or compression=/level=/shuffle=, not both")
        if isinstance(complevel, bool) or not isinstance(complevel, (int, np.integer)) or not 0 <= complevel <= 9:
            raise ValueError(f"complevel must be 0-9 (zlib level with shuffle; 0: no compression), not {complevel!r}")
        return Codec("none") if complevel == 0 else Codec("zlib", int(complevel), True)
    if isinstance(compression, Codec):
        if level is not None or shuffle is not None:
            raise ValueError("a Codec carries its own level and shuffle: do not give level= or shuffle= with it")
        compression, level, shuffle = compression.name, compression.level, compression.shuffle
    if compression is None and level is None and shuffle is None:
        return None
    name = DEFAULT_CODEC.name if compression is None else str(compression).lower()
    if name not in CODECS:
        raise ValueError(f"unknown compression {compression!r}; expected one of {', '.join(CODECS)}")
    default, allowed = CODECS[name]
    if name == "none":
        if level is not None or shuffle:
            raise ValueError(f"compression 'none' takes no level and no shuffle (got level={level!r}, "
                             f"shuffle={shuffle!r})")
        return Codec("none")
    if shuffle and name != "zlib":
        raise ValueError(f"shuffle is available with zlib only (compression='zlib'): netCDF4 {netCDF4.__version__} "
                         f"sets the HDF5 shuffle filter only together with zlib, not with {name}")
    level = default if level is None else level
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or level not in allowed:
        raise ValueError(f"{name} level must be an integer {allowed.start}-{allowed.stop - 1}, not {level!r}")
    return Codec(name, int(level), bool(shuffle))


def refuse_other_codec(own: Codec | None, asked: Codec | None, path: str | os.PathLike) -> None:
    """ArchiveError where an append to the archive at ``path`` (codec ``own``) asks for another."""
    if asked is not None and own is not None and asked != own:
        raise ArchiveError(
            f"{path} is compressed with {own}; an append keeps the archive's codec (one codec per file), so "
            f"{asked} cannot be appended: omit the compression options, or write a new archive"
        )


def codec_of(nc: netCDF4.Dataset) -> Codec | None:
    """The codec of an open archive's chunked variables (None if it has none).

    Raises
    ------
    ArchiveError
        If its variables use different codecs (fabric never writes such a file) or a
        filter fabric does not write (szip, bzip2, blosc).
    """
    found = {}
    for name, v in nc.variables.items():
        if not v.dimensions or v.dtype is str or v.dtype == np.dtype("S1") or v.chunking() == "contiguous":
            continue  # scalars and strings are stored uncompressed
        f = v.filters() or {}
        other = [k for k in ("szip", "bzip2", "blosc") if f.get(k)]
        if other:
            raise ArchiveError(f"variable {name!r} of {nc.filepath()} uses the {other[0]} filter, which "
                               "fabric does not write")
        if f.get("zstd"):
            codec = Codec("zstd", int(f["complevel"]), bool(f.get("shuffle")))
        elif f.get("zlib"):
            codec = Codec("zlib", int(f["complevel"]), bool(f.get("shuffle")))
        else:
            codec = Codec("none")
        found.setdefault(codec, name)
    if len(found) > 1:
        listed = "; ".join(f"{c} ({n!r}, ...)" for c, n in found.items())
        raise ArchiveError(f"{nc.filepath()} mixes codecs: {listed}")
    return next(iter(found), None)
