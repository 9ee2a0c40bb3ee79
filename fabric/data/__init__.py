"""The embedded samples: small real DEM histories shipped with the package.

``yade-shear/``: YADE 2023.02a, 150 spheres (radii 0.8-1.2 mm) in a periodic cell under
simple shear (``O.cell.velGrad[0, 1] = 2 s-1``) after isotropic compression, with rolling
and twisting resistance (``Law2_ScGeom6D_CohFrictPhys_CohesionMoment``); 20 snapshots over
a shear strain of 0.04, written by ``fabric/io/yade_recorder.py`` (version 3: with the spheres'
orientations, so increments between its snapshots, 508 steps apart, are read from the two
configurations: ``fabric.analyses.configuration_increments``). Made by
``fixtures/yade/make.sh`` in the source repository (see ``fixtures/README.md``). Homogeneous:
no shear band.

``lammps-band/``: LAMMPS 20220106, a linear split-bottom cell (Fenistein & van Hecke 2003)
where a shear band forms: 704 grains (diameters 1.6-2.4 mm) on a floor split at x = 20 mm
whose half x > 20 mm slides along y at 0.03 m/s; walls in x and z, periodic in y. 7 of the
14 snapshots of the repository's split-bottom fixture (steps 0, 1491, 3310, 7351, 16326,
36257, 120000: the floor slid 0 to 18 mm), with ``log.lammps.gz`` (the dump columns); the
other 7 are in the repository's ``tests/data/lammps/band`` (no file in both). Made by
``fixtures/lammps/make_band.sh`` (``fixtures/README.md``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # (xarray is imported when a sample loads)
    import xarray as xr

HERE = Path(__file__).parent

SAMPLES = ("yade-shear", "lammps-band")


def sample_path(name: str = "yade-shear") -> Path:
    """Folder of an embedded sample history."""
    path = HERE / name
    if not path.is_dir():
        raise FileNotFoundError(f"no embedded sample {name!r}; available: {[p.name for p in HERE.iterdir() if p.is_dir()]}")
    return path


def load_sample(name: str = "yade-shear") -> xr.Dataset:
    """An embedded sample as a labelled dataset.

    ``"yade-shear"``: :func:`fabric.io.read_yade`. ``"lammps-band"``:
    :func:`fabric.io.read_lammps` of the atom and pair dumps with the log, plus
    ``contact_point`` (time, contact, i) [m], p's centre plus its arm ``arm_p``
    (:func:`fabric.contacts.contact_point`; LAMMPS dumps no contact point: the point dividing
    the centre distance in the ratio R^p : R^q), which the fields of
    :mod:`fabric.analyses.fields` are gridded by (they would make it where it is missing).
    """
    from ..contacts import contact_point
    from ..io import read_lammps, read_yade

    path = sample_path(name)
    if name == "lammps-band":
        ds = read_lammps(atoms=sorted(path.glob("atoms_*.dump.gz")), contacts=sorted(path.glob("pairs_*.dump.gz")),
                         log=path / "log.lammps.gz")
        return ds.assign(contact_point=contact_point(ds))
    return read_yade(str(path / "*.npz"))
