"""``fabric demo``: the whole pipeline on the embedded sample, written to ``./fabric-demo/``.

Loads the embedded YADE simple-shear history (``fabric.data``), decomposes every contact's
motion (Kuhn & Bagi 2005), keeps the result as a chunked, compressed netCDF archive and
writes a short text summary.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np


def _step(message: str):
    print(f"[fabric demo] {message}", file=sys.stderr, flush=True)


def run(out: str | Path = "fabric-demo") -> Path:
    """Run the demo; returns the output folder (``history.nc``, ``summary.txt``)."""
    import fabric
    from fabric.data import load_sample

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    _step("1/3 loading the embedded YADE sample (periodic simple shear, 150 spheres)")
    ds = load_sample()
    _step(f"2/3 decomposing {int(ds['active'].sum())} contact-snapshots into rigid motion, "
          "deformation, sliding, three rollings and twisting")
    motions = fabric.decompose(ds)
    _step("3/3 writing the netCDF archive and the summary")
    archive = fabric.io.to_archive(motions, out / "history.nc", mode="w")
    summary = summarize(motions)
    (out / "summary.txt").write_text(summary)
    print(summary)
    _step(f"done in {time.perf_counter() - start:.1f} s: {archive} and {out / 'summary.txt'}")
    return out


def summarize(out) -> str:
    """A few lines on the decomposed history: sizes, and typical rates of each motion."""
    active = out["active"]
    lines = [
        f"granular-fabric demo: {out.attrs.get('engine', 'unknown engine')} "
        f"{out.attrs.get('engine_version', '')}".rstrip(),
        f"snapshots: {out.sizes['time']}, particles: {out.sizes.get('particle', 0)}, "
        f"contacts (pairs ever touching): {out.sizes['contact']}, "
        f"active contact-snapshots: {int(active.sum())}",
        "median magnitude over active contacts (Kuhn & Bagi 2005):",
    ]
    for name in ("normal_deformation", "sliding", "rolling_1", "twisting", "rolling_3"):
        if name not in out:
            continue
        value = out[name]
        magnitude = np.abs(value) if "i" not in value.dims else np.sqrt((value**2).sum("i", skipna=False))
        median = float(magnitude.where(active).median())
        lines.append(f"  {name:20s} {median:.3e} {value.attrs.get('units', '')}   ({value.attrs.get('reference', '')})")
    return "\n".join(lines) + "\n"


def register(subparsers) -> None:
    parser = subparsers.add_parser("demo", help="run the whole pipeline on the embedded sample")
    parser.add_argument("--out", default="fabric-demo", help="output folder (default: ./fabric-demo)")
    parser.set_defaults(func=lambda args: run(args.out) and 0)
