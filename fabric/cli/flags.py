"""Flags shared by several commands, declared once, and the parsers of their values."""

from __future__ import annotations

import argparse
from typing import Any

from ..io.archive import CODECS


def codec_options(p: argparse.ArgumentParser, legacy: bool = True) -> None:
    """``--compression``, ``--level``, ``--shuffle`` (and the legacy ``--complevel``)."""
    p.add_argument("--compression", choices=tuple(CODECS), metavar="{" + ",".join(CODECS) + "}",
                   help="codec of the archive (default zstd: netCDF-C >= 4.9 reads it; zlib for older readers; "
                        "on --append the archive keeps its own)")
    p.add_argument("--level", type=int, metavar="N", help="codec level: zstd 1-22 (default 1), zlib 1-9 (default 4)")
    p.add_argument("--shuffle", action=argparse.BooleanOptionalAction, default=None,
                   help="the HDF5 shuffle filter, zlib only (default off: slower, for a ratio a few per cent either way)")
    if legacy:
        p.add_argument("--complevel", type=int, metavar="N",
                       help="legacy: zlib level N with shuffle, 0 none (= --compression zlib --level N --shuffle)")


def codec_arguments(args: argparse.Namespace) -> dict[str, Any]:
    """The codec keywords of ``to_archive`` from :func:`codec_options`' arguments."""
    return {k: getattr(args, k, None) for k in ("compression", "level", "shuffle", "complevel")}


def classify_options(p, increments: bool = False) -> None:
    """The classification flags of ``fabric summarize``, shared with ``fabric convert --summary``
    (one declaration: the two cannot drift apart)."""
    p.add_argument("--rolling", default="rolling_3", choices=("rolling_1", "rolling_2", "rolling_3"),
                   help="rolling measure compared with sliding (default rolling_3)")
    p.add_argument("--threshold", type=float, default=0.1, help="quiescence threshold (default 0.1)")
    p.add_argument("--relative-to", choices=("median_sliding", "median_motion", "strain_rate", "none"),
                   help="what the threshold is relative to (default median_sliding; none: absolute, m s-1)")
    if increments:
        p.add_argument("--increments", action="store_true", help="classify increments between snapshots")
    p.add_argument("--histograms", action="store_true", help="add the |rolling|/|sliding| distribution")


def motion_list(values: list[str] | None) -> list[str] | None:
    """Motions given space- or comma-separated (``--motions a b`` or ``--motions a,b``); None if none."""
    if not values:
        return None
    return [m.strip() for v in values for m in v.split(",") if m.strip()]


def names(text: str) -> list[str]:
    """``KEY,KEY,...`` as a list."""
    return [t.strip() for t in text.split(",") if t.strip()]


def chunk_lengths(text: str) -> dict[str, int]:
    """``time=N,contact=N`` as a dict."""
    out = {}
    for item in text.split(","):
        key, _, value = item.partition("=")
        if key.strip() not in ("time", "contact") or not value.strip().isdigit():
            raise argparse.ArgumentTypeError(f"expected time=N,contact=N, got {text!r}")
        out[key.strip()] = int(value)
    return out


def rates(text: str) -> dict[str, float]:
    """``x=RATE,y=RATE,...`` (fix deform erate) as a dict."""
    out = {}
    for item in names(text):
        key, sep, value = item.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected x=RATE,y=RATE,... (e.g. x=2.5,y=2.5,z=-5), got {text!r}") from None
        if not sep:
            raise argparse.ArgumentTypeError(f"expected x=RATE,y=RATE,... (e.g. x=2.5,y=2.5,z=-5), got {text!r}")
    return out
