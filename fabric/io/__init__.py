"""Readers of simulation output, and the netCDF archive.

Every reader returns a labelled dataset that passes ``fabric.validate``:
``read_yade`` (snapshots of ``fabric/io/yade_recorder.py``), ``from_frames`` (any
engine through pandas frames).
"""

from .frames import FrameError, from_frames
from .yade import read_yade

__all__ = ["from_frames", "FrameError", "read_yade"]
