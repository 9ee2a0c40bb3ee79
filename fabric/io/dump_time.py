"""Time and box of a LAMMPS/LIGGGHTS run: each snapshot's time and the box rate dH/dt.

The time comes from ``time=``, ``dt=`` or the dump's ``ITEM: TIME``
(:func:`snapshot_times`); the box rate from the LAMMPS log's fix deform history, or
``cell_rate=``, or ``erate=`` (``fix deform ... erate``, an engineering rate: L(t) =
L0 (1 + erate (t - t0)), so dL/dt = erate L0 with L0 the box at the start of the run that
defined the fix, ``erate_start``), else none (``from_frames`` takes box differences):
:func:`box_frame`.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping

import numpy as np

from .dump import AXES, DumpError, DumpWarning, cells
from .dump_text import open_stream


def snapshot_times(snaps, dt, time_origin, time, dump):
    steps = snaps["step"].to_numpy()
    if time is not None:
        values = np.array([time(int(s)) for s in steps] if callable(time) else time, dtype=np.float64)
        if values.shape != steps.shape:
            raise ValueError(f"time= gives {values.size} times for {steps.size} snapshots (steps {steps[:5].tolist()}...)")
        return values, "given by the user (time=)"
    if dt is not None:
        return time_origin + steps * float(dt), f"time_origin + step * dt (dt = {dt!r} s, time_origin = {time_origin!r} s)"
    written = snaps["time"].to_numpy()
    if np.isfinite(written).all():
        return written, "ITEM: TIME of the atoms dump"
    raise DumpError(
        f"{dump.files[0]}: the dump has no ITEM: TIME (dump_modify time yes); give the timestep dt= "
        "(and time_origin= for the time at step 0) or time="
    )


def box_frame(snaps, times, *, cell_rate, erate, erate_start, dt, time_origin, to_time, log=None):
    """The box rows for ``from_frames``, with ``cell_rate_*`` where the rate is known.

    Preference: the log's fix deform history (``log=``), then ``cell_rate=``/``erate=``,
    then nothing (``from_frames`` takes box differences and warns where they mislead).
    """
    cols = [f"cell_{a}{b}" for a in AXES for b in AXES]
    if not all(c in snaps for c in cols):
        return None, None
    box = snaps[[f"origin_{a}" for a in AXES] + cols + [f"periodic_{a}" for a in AXES]].copy()
    box.insert(0, "time", times)
    cell = cells(snaps)
    if cell_rate is not None and erate is not None:
        raise ValueError("give cell_rate= or erate=, not both")
    from_log = _log_rate(log, snaps, cell, dt, user=cell_rate is not None or erate is not None)
    if from_log is not None:
        rate, source = from_log
    elif cell_rate is not None:
        rate = np.broadcast_to(np.asarray(cell_rate, dtype=np.float64), cell.shape)
        source = "given by the user (cell_rate=)"
    elif erate is not None:
        rate, source = erate_rate(erate, erate_start, snaps, cell, times, dt, time_origin, to_time)
    else:
        return box, None  # from_frames derives it from the box history and says so
    for r, a in enumerate(AXES):
        for c, b in enumerate(AXES):
            box[f"cell_rate_{a}{b}"] = rate[:, r, c]
    return box, source


def log_timestep(log):
    """The timestep [s] of the log's runs with a dump, if it has one and only one (else None)."""
    if log is None:
        return None
    from .lammps_log import LogError, read_log_cached

    try:
        used = {r.dt for r in read_log_cached(log).runs if r.dumps}
    except LogError:
        return None
    return used.pop() if len(used) == 1 else None


def _log_rate(log, snaps, cell, dt, *, user: bool):
    """``(dH/dt (n, 3, 3), source)`` from the log's fix deform history, or None (no log, or
    one that does not give it: warned, and the next source is used)."""
    if log is None:
        return None
    from .lammps_log import LogError, read_log_cached

    try:
        history = read_log_cached(log)
        if dt is not None:
            history.check_timestep(float(dt))
        rate, source = history.cell_rate(snaps["step"].to_numpy(), cell, source="dumps' full-precision boxes")
    except LogError as err:
        fallback = "cell_rate=/erate=" if user else "box differences"
        warnings.warn(f"the log does not give the box rate ({err}); using {fallback}", DumpWarning, stacklevel=5)
        return None
    if user:
        warnings.warn(f"cell_rate=/erate= not used: the box rate comes from the log {os.fspath(log)}", DumpWarning,
                      stacklevel=5)
    return rate, source


_ERATE = {"x": (0, 0, 0), "y": (1, 1, 1), "z": (2, 2, 2), "xy": (0, 1, 1), "xz": (0, 2, 2), "yz": (1, 2, 2)}


def erate_rate(erate, erate_start, snaps, cell, times, dt, time_origin, to_time):
    """dH/dt of ``fix deform ... erate``: entry (r, c) = erate * L0 of the reference length."""
    if not isinstance(erate, Mapping):
        erate = dict(zip(("x", "y", "z"), erate))
    unknown = [k for k in erate if k not in _ERATE]
    if unknown:
        raise ValueError(f"erate keys {unknown} are not fix deform dimensions {list(_ERATE)}")
    steps = snaps["step"].to_numpy()
    start = int(steps[0]) if erate_start is None else int(erate_start)
    if start in to_time:
        t0 = to_time[start]
    elif dt is not None:
        t0 = time_origin + start * dt
    else:
        raise DumpError(f"erate_start={start} is not a dumped step; give dt= to place it in time")
    # L0 from the first snapshot: L(t) = L0 (1 + e (t - t0)) for the stretched lengths
    lengths = np.diagonal(cell[0]).copy()
    for axis, k in (("x", 0), ("y", 1), ("z", 2)):
        if axis in erate:
            lengths[k] /= 1.0 + erate[axis] * (times[0] - t0)
    rate = np.zeros_like(cell)
    for key, value in erate.items():
        r, c, ref = _ERATE[key]
        rate[:, r, c] = value * lengths[ref]
    rates = ", ".join(f"{k} {v:g}" for k, v in erate.items())
    return rate, (f"fix deform erate ({rates} s-1, engineering: dL/dt = erate L0 with L0 the box at step "
                  f"{start}); given by the user (erate=)")


def erate_constant(snapshots, erate, erate_start, dt, time_origin, time):
    """``(dH/dt (3, 3), source)`` of ``fix deform ... erate`` with L0 from the first dumped snapshot."""
    first = snapshots.iloc[:1].reset_index(drop=True)
    times, _ = snapshot_times(first, dt, time_origin, time if callable(time) or time is None else time[:1], None)
    start = int(first["step"].iloc[0]) if erate_start is None else int(erate_start)
    rate, source = erate_rate(erate, start, first, cells(first), times, dt, time_origin,
                               dict(zip(first["step"].tolist(), times.tolist())))
    return rate[0], source


def engine_version(log):
    if log is None:
        return None
    with open_stream(log) as f:  # its first line only: the log is read whole once, by fabric.io.lammps_log
        first = f.readline().decode("ascii", "replace").strip()
    # "LAMMPS (29 Sep 2021 - Update 2)": the version is what the parentheses hold (the
    # engine's name is attrs["engine"] already; "source" joins the two)
    for engine in ("LAMMPS", "LIGGGHTS"):
        if first.startswith(f"{engine} (") and first.endswith(")"):
            return first[len(engine) + 2:-1].strip() or None
    return first or None
