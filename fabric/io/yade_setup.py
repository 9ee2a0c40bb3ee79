"""``fabric yade-recorder``: what a YADE script needs to record snapshots fabric reads.

YADE runs its own Python, without xarray or netCDF4, so the recorder
(:mod:`fabric.io.yade_recorder`, standard library and numpy only) is loaded there by file
path. This command prints that path, for this installation, inside the lines to paste
into a YADE script: loading the recorder, and the ``PyRunner`` placed where the recorded
state is one instant (after ``InteractionLoop``, before ``NewtonIntegrator``; README,
"Exact boundary contacts").
"""

from __future__ import annotations

from pathlib import Path

from . import yade_recorder


def recorder_path() -> Path:
    """The recorder module's file in this installation (what a YADE script loads)."""
    return Path(yade_recorder.__file__).resolve()


def snippet(outdir: str = "out", prefix: str = "snap", every: int = 100, fields: str = "full") -> str:
    """The lines of a YADE script that record every ``every`` iterations into ``outdir``.

    Parameters
    ----------
    outdir : str
        Directory of the snapshots, ``<outdir>/<prefix>_<iter:08d>.npz``.
    prefix : str
        File name prefix.
    every : int
        ``iterPeriod`` of the ``PyRunner``: snapshots every this many steps (increments
        over snapshots break down beyond ~16 steps; rates do not: README, "Stride").
    fields : {"full", "extra", "kinematics"}
        The recorder's field set (:class:`fabric.io.yade_recorder.Recorder`).
    """
    if fields not in yade_recorder.FIELD_SETS:
        raise ValueError(f"--fields must be one of {', '.join(yade_recorder.FIELD_SETS)}, not {fields!r}")
    if int(every) < 1:
        raise ValueError(f"--every must be at least 1 step, not {every}")
    return f"""\
# --- granular-fabric recorder (fabric yade-recorder) ---
import importlib.util
_spec = importlib.util.spec_from_file_location("yade_recorder", {str(recorder_path())!r})
yade_recorder = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(yade_recorder)
rec = yade_recorder.Recorder({outdir!r}, prefix={prefix!r}, fields={fields!r})
# Record one instant: after InteractionLoop (forces, geometry), before NewtonIntegrator.
# PyRunner evaluates its command in __main__, so `rec` must stay a global of the script:
#   O.engines = [ForceResetter(), InsertionSortCollider([...]), InteractionLoop([...], [...], [...]),
#                PyRunner(command="rec()", iterPeriod={int(every)}), NewtonIntegrator(...)]
# Then, outside YADE:  fabric convert yade {outdir}/{prefix}_*.npz -o history.nc
"""
