"""A dump file's text: read plain, memory-mapped or decompressed (gzip, bzip2, xz, told apart
by their first bytes), and checked to be text."""

from __future__ import annotations

import bz2
import gzip
import lzma
import mmap
import os
import zlib

from ..errors import DumpError


COMPRESSION_MAGIC = ((b"\x1f\x8b", "gzip"), (b"BZh", "bz2"), (b"\xfd7zXZ\x00", "xz"))


def open_stream(path: str | os.PathLike):
    """``path`` opened for reading in binary, decompressed as it is read where its first
    bytes say gzip, bzip2 or xz: for the first lines of a file without reading all of it."""
    with open(path, "rb") as f:
        head = f.read(8)
    kind = next((name for magic, name in COMPRESSION_MAGIC if head.startswith(magic)), "plain")
    return {"gzip": gzip.open, "bz2": bz2.open, "xz": lzma.open}.get(kind, open)(path, "rb")


def read_text(path: str | os.PathLike) -> tuple[bytes, str, bool]:
    """The (decompressed) bytes of a file, its compression, and whether the stream ended early.

    Compression is told by the magic bytes (gzip ``1f 8b``, bzip2 ``BZh``, xz
    ``fd 37 7a 58 5a 00``), not by the name. A truncated compressed stream yields what
    could be decompressed and ``True``; corrupt compressed data (a flipped byte, a bad
    CRC) raise :class:`CorruptStream` naming the byte where the corrupt member starts.

    Plain files of ``_MAP_BYTES`` or more are memory-mapped (read-only) rather than
    read: the parser then reads the page cache in place, without a copy into fresh,
    page-faulting memory (about 0.5 s per GB here). The map supports what the parser
    needs of ``bytes`` (``find``, slicing, the buffer protocol); it closes when the last
    reference goes.
    """
    with open(path, "rb") as f:
        head = f.read(8)
        kind = next((name for magic, name in COMPRESSION_MAGIC if head.startswith(magic)), "plain")
        size = os.fstat(f.fileno()).st_size
        if kind == "plain" and size >= max(_MAP_BYTES, 1):  # (an empty file cannot be mapped)
            return mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ), kind, False
        raw = head + f.read()
    if kind == "plain":
        return raw, kind, False
    if kind == "gzip":
        return _gunzip(raw, path)
    opener = bz2.BZ2Decompressor if kind == "bz2" else lzma.LZMADecompressor
    parts, rest = [], raw
    while rest:  # concatenated streams, as gzip allows
        d = opener()
        try:
            parts.append(d.decompress(rest))
        except (OSError, EOFError, lzma.LZMAError) as err:
            raise CorruptStream(f"{path}: corrupt {kind} stream at byte {len(raw) - len(rest)} ({err})",
                                b"".join(parts), kind) from None
        if not d.eof:
            return b"".join(parts), kind, True
        rest = d.unused_data
    return b"".join(parts), kind, False


_MAP_BYTES = 1 << 24  # plain files from 16 MB on are mapped, not read


class CorruptStream(DumpError):
    """Compressed data that fail their own checks (a flipped byte, a bad CRC); ``intact``
    holds what the members before the corrupt one decompressed to."""

    def __init__(self, message: str, intact: bytes, compression: str):
        super().__init__(message)
        self.intact, self.compression = intact, compression


def _gunzip(raw: bytes, path="") -> tuple[bytes, str, bool]:
    parts, rest = [], raw
    while rest[:2] == b"\x1f\x8b":  # members of a concatenated gzip file
        d = zlib.decompressobj(wbits=31)
        try:
            parts.append(d.decompress(rest))
        except zlib.error as err:  # a truncation is not an error of zlib's: only corrupt data are
            raise CorruptStream(f"{path}: corrupt gzip member at byte {len(raw) - len(rest)} ({err})",
                                b"".join(parts), "gzip") from None
        if not d.eof:
            return b"".join(parts), "gzip", True
        rest = d.unused_data
    return b"".join(parts), "gzip", False


def is_blank(data: bytes) -> bool:
    return not data[:4096].strip() and not bytes(data).strip()


def check_text(data: bytes, path: str) -> None:
    """Clear errors for files that are not text dumps at all."""
    if is_blank(data):
        raise DumpError(f"{path}: the file is empty")
    if b"ITEM: TIMESTEP".startswith(bytes(data[:14]).lstrip()):  # cut inside its first header line
        return
    if data[:4] == b"PK\x03\x04":
        raise DumpError(
            f"{path}: a zip archive (a NumPy .npz such as YADE recorder output? read those with "
            "fabric.io.read_yade), not a LAMMPS-style text dump"
        )
    if b"\x00" in data[:4096]:
        raise DumpError(
            f"{path}: a binary file, not a LAMMPS-style text dump (LAMMPS binary dumps can be "
            "converted with its tools/binary2txt)"
        )
    newline = data.find(b"\n")
    first = data[: newline if newline >= 0 else 80].decode("ascii", "replace").strip()
    if not first.startswith("ITEM:"):
        raise DumpError(
            f"{path}:1: not a LAMMPS-style text dump: expected 'ITEM: TIMESTEP' "
            f"(or 'ITEM: UNITS' / 'ITEM: TIME'), found {first[:80]!r}"
        )
