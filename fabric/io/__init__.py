"""Readers of simulation output, and the netCDF archive.

Every reader returns a labelled dataset that passes ``fabric.validate``:

- ``read_yade``: snapshots written inside YADE by ``fabric/io/yade_recorder.py``;
- ``read_lammps``, ``read_liggghts``: ``dump custom`` particle files with ``dump local``
  contact files (plain or gzip, glob patterns, one or many snapshots per file);
- ``read_mercury``: MercuryDPM ``.data`` with ``.fstat`` (format-tested: MercuryDPM does
  not install here, so there is no real MercuryDPM output among the fixtures);
- ``from_frames``: any other engine through pandas frames.

``iter_yade``, ``iter_lammps``, ``iter_liggghts`` yield the same in blocks of snapshots
(bounded memory); ``to_archive`` / ``open_archive`` keep a history as one chunked,
compressed netCDF file that opens lazily; ``fabric convert`` (``fabric.io.convert``) does
both from the command line.
"""

from ..errors import (ArchiveBusy, ArchiveError, DumpError, DumpWarning, ExportError, FrameError, LogError,
                      MercuryError, YadeError)
from ..lazy import attach, submodules_of

# Imported on first use (netCDF4, numba, dask are not imported with fabric): each name, by
# the module that defines it.
_DEFINED_IN = {
    **dict.fromkeys(["open_archive", "to_archive"], "archive"),
    "from_frames": "frames",
    "read_mercury": "mercury",
    **dict.fromkeys(["iter_lammps", "read_lammps"], "lammps"),
    **dict.fromkeys(["iter_liggghts", "read_liggghts"], "liggghts"),
    **dict.fromkeys(["iter_yade", "read_yade"], "yade"),
    "to_vtk": "vtk",  # ParaView export; meshio is imported when it writes
}
__getattr__, __dir__ = attach(__name__, _DEFINED_IN, submodules=submodules_of(__path__))
del attach, submodules_of

__all__ = [
    "from_frames",
    "FrameError",
    "read_yade",
    "read_lammps",
    "read_liggghts",
    "read_mercury",
    "MercuryError",
    "iter_yade",
    "iter_lammps",
    "iter_liggghts",
    "to_archive",
    "open_archive",
    "ArchiveError",
    "ArchiveBusy",
    "DumpError",
    "DumpWarning",
    "LogError",
    "YadeError",
    "ExportError",
    "to_vtk",
]
