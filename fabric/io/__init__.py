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

from ..errors import ArchiveBusy, DumpError, DumpWarning, ExportError, LogError, YadeError
from .archive import ArchiveError, open_archive, to_archive
from .frames import FrameError, from_frames
from .mercury import MercuryError, read_mercury
from .lammps import iter_lammps, iter_liggghts, read_lammps, read_liggghts
from .yade import iter_yade, read_yade
from .vtk import to_vtk  # ParaView export; meshio is imported when it writes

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
