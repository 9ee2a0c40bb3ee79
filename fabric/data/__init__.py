"""The embedded sample: a small real DEM history shipped with the package.

``yade-shear/``: YADE 2023.02a, 150 spheres (radii 0.8-1.2 mm) in a periodic cell under
simple shear (``O.cell.velGrad[0, 1] = 2 s-1``) after isotropic compression, with rolling
and twisting resistance (``Law2_ScGeom6D_CohFrictPhys_CohesionMoment``); 20 snapshots over
a shear strain of 0.04, written by ``fabric/io/yade_recorder.py``. Made by
``fixtures/yade/make.sh`` in the source repository (see ``fixtures/README.md``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # (xarray is imported when a sample loads)
    import xarray as xr

HERE = Path(__file__).parent


def sample_path(name: str = "yade-shear") -> Path:
    """Folder of an embedded sample history."""
    path = HERE / name
    if not path.is_dir():
        raise FileNotFoundError(f"no embedded sample {name!r}; available: {[p.name for p in HERE.iterdir() if p.is_dir()]}")
    return path


def load_sample(name: str = "yade-shear") -> xr.Dataset:
    """The embedded sample as a labelled dataset (``fabric.io.read_yade``)."""
    from ..io import read_yade

    return read_yade(str(sample_path(name) / "*.npz"))
