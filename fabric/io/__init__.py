"""Readers of simulation output, and the netCDF archive.

Every reader returns a labelled dataset that passes ``fabric.validate``:

- ``read_yade``: snapshots written inside YADE by ``fabric/io/yade_recorder.py``;
- ``read_lammps``, ``read_liggghts``: ``dump custom`` particle files with ``dump local``
  contact files (plain or gzip, glob patterns, one or many snapshots per file);
- ``from_frames``: any other engine through pandas frames.

``to_archive`` / ``open_archive`` keep a history as one chunked, compressed netCDF file
that opens lazily.
"""

from .archive import ArchiveError, open_archive, to_archive
from .frames import FrameError, from_frames
from .lammps import read_lammps, read_liggghts
from .yade import read_yade

__all__ = [
    "from_frames",
    "FrameError",
    "read_yade",
    "read_lammps",
    "read_liggghts",
    "to_archive",
    "open_archive",
    "ArchiveError",
]
