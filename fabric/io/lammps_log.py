"""The box deformation history of a LAMMPS (or LIGGGHTS) run, from its ``log.lammps``.

The log echoes every input command, after variable substitution, and prints the thermo
output of every run. :func:`read_log` collects what fixes the box rate dH/dt:
``timestep``, ``reset_timestep``, ``fix ID group deform N ...`` (the last, fully
expanded echo of the command), ``unfix``, ``dump``/``undump`` (which runs wrote a
snapshot), every ``run N`` with its first and last step, and the thermo row at each run
start (the box where thermo prints ``lx ly lz`` or ``xlo xhi ...``, with its printed
digits). :meth:`DeformationHistory.cell_rate` then gives dH/dt at dumped steps.

Fix deform semantics (LAMMPS ``src/fix_deform.cpp``, 2021-2022: ``FixDeform::init`` and
``end_of_step``; the LIGGGHTS 3.8 copy is the same for these styles):

* ``init()`` runs at every ``run``: the start box is the box at that run's first step,
  unless ``run N start S stop T`` spans several runs (then the box when the fix was
  issued). The elapsed time is ``delt = (endstep - beginstep) dt`` (the run's steps, or
  ``T - S``).
* ``h_rate`` (what ``remap v`` adds to ghost velocities) is constant over a run for
  ``final``, ``delta``, ``scale``, ``vel``, ``erate``: ``(stop - start) / delt``, i.e. for a
  length ``erate L0``, ``vel``, ``(hi - lo - L0) / delt`` (final), ``(dhi - dlo) / delt``
  (delta), ``(scale - 1) L0 / delt`` (scale); for a tilt ``erate L0_perp`` (xy: the y
  length, xz and yz: the z length, at the run start), ``vel``, ``(final - T0) / delt``,
  ``dtilt / delt``. A run of 0 steps has ``h_rate = 0``.
* ``trate``: ``h_rate = rate H`` set in ``end_of_step`` with the box before its update
  (0 until the run's first box update).
* The box at a step m where ``end_of_step`` ran (m a multiple of N) is
  ``start + (m - beginstep) / (endstep - beginstep) (stop - start)`` (``trate``:
  ``L0 exp(rate (m - beginstep) dt)``): the dumped box inverts this for the start box.
* ``volume``, ``wiggle``, ``variable`` and the later pressure styles are not derived:
  :class:`LogError`.
"""

from __future__ import annotations

import functools
import math
import os
import re
import shlex
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import LogError
from ..errors import DumpWarning
from .dump_text import read_text

#: Fix deform dimensions -> (row, column) of H (columns a, b, c of a restricted
#: triclinic box: a = (lx, 0, 0), b = (xy, ly, 0), c = (xz, yz, lz)).
DIMENSIONS = {"x": (0, 0), "y": (1, 1), "z": (2, 2), "xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}
#: The length an ``erate`` tilt is relative to (LAMMPS: xy -> y, xz and yz -> z).
TILT_REFERENCE = {"xy": 1, "xz": 2, "yz": 2}
#: Number of values each style takes (lengths, tilts).
_LENGTH_STYLES = {"final": 2, "delta": 2, "scale": 1, "vel": 1, "erate": 1, "trate": 1}
_TILT_STYLES = {"final": 1, "delta": 1, "vel": 1, "erate": 1, "trate": 1}
_NOT_DERIVED = ("volume", "wiggle", "variable", "pressure", "pressure/mean")


@dataclass(frozen=True)
class DeformFix:
    """One ``fix ID group deform N ...`` command as LAMMPS parsed it.

    ``settings`` maps a dimension (``x``, ``y``, ``z``, ``xy``, ``xz``, ``yz``) to its
    style and values, e.g. ``{"x": ("erate", (2.5,))}``.
    """

    fix_id: str
    nevery: int
    settings: dict
    remap: str
    units: str
    line: int
    text: str


@dataclass
class Run:
    """One ``run`` command: steps ``first`` .. ``last``; fix deform's ``beginstep``/``endstep``."""

    line: int
    first: int
    last: int
    begin: int
    end: int
    dt: float
    deform: DeformFix | None
    epoch: int
    dumps: tuple
    thermo: dict = field(default_factory=dict)  # setup row: keyword -> (value, significant digits)


@dataclass
class DeformationHistory:
    """What a log says about the box: its runs, in order, with the fix deform of each."""

    file: str
    runs: list
    units: str | None

    def cell_rate(self, steps, cells, *, source: str = "dumps") -> tuple[np.ndarray, str]:
        """dH/dt [m s-1] at dumped steps, ``(n, 3, 3)``, and a sentence saying how.

        Parameters
        ----------
        steps : (n,) int
            Dumped steps (after the last ``reset_timestep`` that precedes their dump).
        cells : (n, 3, 3) float
            Their full-precision boxes ``H`` (columns a, b, c) [m]: they give each
            run's start box (``end_of_step`` inverted), where no dump shows it directly.

        Notes
        -----
        A snapshot at step n is the one written by the first run, in log order, with a
        dump defined, whose steps hold it: a run ``(first, last]`` writes it at its end,
        or a run starting at n writes it in its set-up. Its rate is that run's ``h_rate``
        as LAMMPS holds it then (``trate``: after the box update of step n).
        """
        steps = np.asarray(steps, dtype=np.int64)
        cells = np.asarray(cells, dtype=np.float64)
        writers = [self._writer(int(s)) for s in steps]
        rate = np.zeros((len(steps), 3, 3))
        estimated, starts = [], {}
        for k, run in enumerate(writers):
            if run.deform is None or run.end == run.begin:
                continue  # no fix deform, or a run of 0 steps: h_rate = 0
            if id(run) not in starts:
                group = [j for j, w in enumerate(writers) if _same_segment(w, run)]
                starts[id(run)] = self._start_box(run, steps[group], cells[group])
            start, how = starts[id(run)]
            if how:
                estimated.append(how)
            rate[k] = _h_rate(run, start, int(steps[k]))
        # the same words for every block of a series: what the log holds, not what this block used
        dumped = [r for r in self.runs if r.dumps]
        styles = sorted({f"{d} {s[0]}" for r in dumped if r.deform for d, s in r.deform.settings.items()})
        remaps = sorted({r.deform.remap for r in dumped if r.deform})
        text = (f"fix deform history of {self.file} ({len(dumped)} runs with dumps; styles "
                f"{', '.join(styles) or 'none: box fixed'}; remap {', '.join(remaps) or '-'}): LAMMPS h_rate of "
                f"the run that wrote each snapshot, start boxes from the {source}")
        if any(m != "v" for m in remaps):
            text += " (with remap x or none LAMMPS gave ghosts no image velocity; this is the box's rate)"
        for how in sorted(set(estimated)):
            warnings.warn(how, DumpWarning, stacklevel=3)
        if estimated:
            text += "; " + "; ".join(sorted(set(estimated)))
        return rate, text

    def set_up(self, steps) -> np.ndarray:
        """(n,) bool: the dumped ``steps`` written in a run's set-up (the run's first step), not at
        the end of a step (:meth:`cell_rate`'s Notes say which run wrote a snapshot)."""
        return np.array([self._writer(int(s)).first == int(s) for s in steps], dtype=bool)

    def check_timestep(self, dt: float) -> None:
        """Raise :class:`LogError` if the runs with a dump used another timestep than ``dt`` [s]."""
        used = sorted({r.dt for r in self.runs if r.dumps})
        if used and any(abs(u - dt) > 1e-12 * abs(dt) for u in used):
            raise LogError(f"{self.file}: the runs with dumps use timestep {used} s but dt={dt!r} was given")

    def _writer(self, step: int) -> Run:
        found = [r for r in self.runs if r.dumps and (r.first < step <= r.last or r.first == step)]
        if not found:
            raise LogError(f"{self.file}: no run with a dump defined holds step {step}: is this the log of the "
                           "dumps' run?")
        epochs = {r.epoch for r in found}
        if len(epochs) > 1:
            lines = [r.line for r in found]
            raise LogError(f"{self.file}: step {step} is in runs of different reset_timestep epochs (lines "
                           f"{lines}) with dumps defined: which one wrote it is ambiguous")
        return found[0]

    def _start_box(self, run: Run, steps, cells) -> tuple[np.ndarray, str]:
        """Box lengths and tilts at ``run``'s ``beginstep`` [m]: ``[lx, ly, lz, xy, xz, yz]``."""
        at = [k for k, s in enumerate(steps) if run.begin <= s <= run.end]
        if at:  # a full-precision dumped box of the same run (or start/stop span), end_of_step inverted
            k = at[0]
            start = _invert_box(run, int(steps[k]), cells[k])
            self._check_thermo(run, start)
            return start, ""
        box = _thermo_box(run)
        if box is None:
            raise LogError(f"{self.file}:{run.line}: no dumped step is in this run (steps {run.first}-{run.last}) "
                           "and its thermo does not print the box (lx ly lz or xlo xhi ...): the start box of "
                           "its fix deform is unknown")
        values, digits = box
        bound = 0.5 * 10.0 ** (1 - digits)
        if digits >= 16:
            return values, ""
        return values, (f"the box at the start of the run at {self.file}:{run.line} (step {run.first}) is the thermo's, "
                        f"printed to {digits} significant digits: its rate is known to {bound:.1g} relative")


    def _check_thermo(self, run: Run, start) -> None:
        """The start box from the dumps must be the thermo's at the run start, to its digits."""
        box = _thermo_box(run)
        if box is None or run.begin != run.first:
            return
        values, digits = box
        scale = np.abs(start[:3]).max()
        off = np.abs(values - start) > 10.0 ** (1 - digits) * np.maximum(np.abs(values), scale * 1e-3) + 1e-300
        if off[:3].any():
            k = int(np.flatnonzero(off)[0])
            raise LogError(f"{self.file}:{run.line}: the box at the start of this run (step {run.first}) is "
                           f"{float(values[k])!r} in the thermo but {float(start[k])!r} from the dumps "
                           f"({['lx', 'ly', 'lz'][k]}): "
                           "is this the log of the dumps' run?")


def _same_segment(a: Run, b: Run) -> bool:
    return a is b or (a.deform is b.deform and a.begin == b.begin and a.end == b.end and a.epoch == b.epoch)


def _last_update(run: Run, step: int) -> int:
    """The last step <= ``step`` at which fix deform updated the box (``beginstep`` if none)."""
    n = run.deform.nevery
    m = step - step % n
    return m if m > run.begin else run.begin


def _fraction(run: Run, m: int) -> float:
    return (m - run.begin) / (run.end - run.begin) if run.end != run.begin else 0.0


def _invert_box(run: Run, step: int, cell) -> np.ndarray:
    """The start box ``[lx, ly, lz, xy, xz, yz]`` from the box at a step of the run."""
    now = np.array([cell[0, 0], cell[1, 1], cell[2, 2], cell[0, 1], cell[0, 2], cell[1, 2]])
    start = now.copy()
    m = _last_update(run, step)
    d = _fraction(run, m)
    delt = (run.end - run.begin) * run.dt
    elapsed = (m - run.begin) * run.dt
    for k, dim in enumerate(("x", "y", "z")):
        if dim not in run.deform.settings:
            continue
        style, v = run.deform.settings[dim]
        if style == "erate":
            start[k] = now[k] / (1.0 + v[0] * elapsed)
        elif style == "vel":
            start[k] = now[k] - d * delt * v[0]
        elif style == "delta":
            start[k] = now[k] - d * (v[1] - v[0])
        elif style == "scale":
            start[k] = now[k] / (1.0 + d * (v[0] - 1.0))
        elif style == "final":
            if d >= 1.0:
                raise LogError(f"fix deform ... {dim} final at line {run.deform.line}: the box at the run's last "
                               "step does not give its start; dump an earlier step of the run")
            start[k] = (now[k] - d * (v[1] - v[0])) / (1.0 - d)
        elif style == "trate":
            start[k] = now[k] / math.exp(v[0] * elapsed)
    for k, dim in ((3, "xy"), (4, "xz"), (5, "yz")):
        if dim not in run.deform.settings:
            continue
        style, v = run.deform.settings[dim]
        if style == "erate":
            start[k] = now[k] - v[0] * elapsed * start[TILT_REFERENCE[dim]]
        elif style == "vel":
            start[k] = now[k] - d * delt * v[0]
        elif style == "delta":
            start[k] = now[k] - d * v[0]
        elif style == "final":
            if d >= 1.0:
                raise LogError(f"fix deform ... {dim} final at line {run.deform.line}: the box at the run's last "
                               "step does not give its start; dump an earlier step of the run")
            start[k] = (now[k] - d * v[0]) / (1.0 - d)
        elif style == "trate":
            start[k] = now[k] / math.exp(v[0] * elapsed)
    return start


def _h_rate(run: Run, start, step: int) -> np.ndarray:
    """LAMMPS's ``domain->h_rate`` as a (3, 3) dH/dt [m s-1] after the box update of ``step``."""
    delt = (run.end - run.begin) * run.dt
    rate = np.zeros((3, 3))
    for dim, (style, v) in run.deform.settings.items():
        r, c = DIMENSIONS[dim]
        k = {"x": 0, "y": 1, "z": 2, "xy": 3, "xz": 4, "yz": 5}[dim]
        tilt = k >= 3
        if style == "erate":
            rate[r, c] = v[0] * start[TILT_REFERENCE[dim] if tilt else k]
        elif style == "vel":
            rate[r, c] = v[0]
        elif style == "delta":
            rate[r, c] = (v[0] if tilt else v[1] - v[0]) / delt
        elif style == "scale":
            rate[r, c] = (v[0] - 1.0) * start[k] / delt
        elif style == "final":
            rate[r, c] = ((v[0] if tilt else v[1] - v[0]) - start[k]) / delt
        elif style == "trate":
            # set in end_of_step with the box before that step's update; 0 before the first update
            m = _last_update(run, step)
            if m > run.begin:
                before = max(m - run.deform.nevery, run.begin)
                rate[r, c] = v[0] * start[k] * math.exp(v[0] * (before - run.begin) * run.dt)
    return rate


def _thermo_box(run: Run):
    """``([lx, ly, lz, xy, xz, yz], fewest significant digits)`` of the run's set-up thermo row."""
    t = run.thermo
    values, digits = [], []
    for a in "xyz":
        if f"l{a}" in t:
            values.append(t[f"l{a}"][0])
            digits.append(t[f"l{a}"][1])
        elif f"{a}lo" in t and f"{a}hi" in t:
            values.append(t[f"{a}hi"][0] - t[f"{a}lo"][0])
            digits.append(min(t[f"{a}hi"][1], t[f"{a}lo"][1]))
        else:
            return None
    for name in ("xy", "xz", "yz"):
        if name in t:
            values.append(t[name][0])
            digits.append(t[name][1])
        else:
            values.append(0.0)
    return np.array(values), min(digits)


def significant_digits(token: str) -> int:
    """Significant digits of a printed number (``0.009525`` -> 4, ``-6.16117e-07`` -> 6)."""
    mantissa = re.split("[eE]", token.strip().lstrip("+-"))[0].replace(".", "").lstrip("0")
    return max(len(mantissa), 1)


# ----------------------------------------------------------------------------- parsing


_COMMANDS = ("timestep", "reset_timestep", "fix", "unfix", "run", "dump", "undump", "units", "clear",
             "minimize", "read_restart", "rerun", "echo", "log", "change_box")


@functools.lru_cache(maxsize=8)
def _read_log_at(path: str, mtime_ns: int, size: int) -> DeformationHistory:
    return read_log(path)


def read_log_cached(path: str | os.PathLike) -> DeformationHistory:
    """:func:`read_log`, parsed once per file version (the block readers call it per block)."""
    st = os.stat(path)
    return _read_log_at(os.fspath(path), st.st_mtime_ns, st.st_size)


def read_log(path: str | os.PathLike) -> DeformationHistory:
    """Parse a ``log.lammps`` (plain or compressed) into its :class:`DeformationHistory`.

    Raises
    ------
    LogError
        A command that moves the box or the step in a way the log does not tell
        (``change_box``, ``read_restart``, ``minimize`` during a fix deform, ``run ...
        every``, an underived fix deform style, ``units lattice`` with lengths), naming
        the file and line.
    """
    data, _, truncated = read_text(path)
    name = os.fspath(path)
    lines = bytes(data).decode("utf-8", "replace").splitlines()
    state = {"step": 0, "dt": None, "deform": None, "epoch": 0, "dumps": {}, "units": None}
    runs: list[Run] = []
    k = 0
    while k < len(lines):
        raw = lines[k]
        number = k + 1
        k += 1
        words = raw.split()
        if not words or words[0] not in _COMMANDS:
            continue
        text = raw.split("#", 1)[0].strip()
        while text.endswith("&") and k < len(lines):  # continuation lines, echoed as read
            text = text[:-1] + " " + lines[k].split("#", 1)[0].strip()
            k += 1
        if "$" in text:
            continue  # echoed before substitution; LAMMPS echoes the expanded line next
        try:
            args = shlex.split(text)
        except ValueError:
            args = text.split()
        if not args:
            continue
        where = f"{name}:{number}"
        k = _command(args, text, where, number, state, runs, lines, k)
    if state["dt"] is None and runs:
        raise LogError(f"{name}: no 'timestep' command in the log: the timestep of the fix deform runs is unknown")
    if truncated:
        warnings.warn(f"{name}: the compressed log ends early; read what it holds", DumpWarning, stacklevel=2)
    return DeformationHistory(file=name, runs=runs, units=state["units"])


def _command(args, text, where, number, state, runs, lines, k):
    """Apply one command to ``state``; returns the next line index (a run reads its thermo)."""
    cmd = args[0]
    if cmd == "timestep":
        state["dt"] = float(args[1])
    elif cmd == "units":
        state["units"] = args[1]
    elif cmd == "reset_timestep":
        state["step"] = int(float(args[1]))
        state["epoch"] += 1
    elif cmd == "clear":
        state.update(step=0, deform=None, dumps={}, epoch=state["epoch"] + 1)
    elif cmd == "fix" and len(args) >= 4 and args[3].split("/")[0] == "deform":
        state["deform"] = _parse_deform(args, text, where, number)
    elif cmd == "fix" and state["deform"] is not None and len(args) >= 2 and args[1] == state["deform"].fix_id:
        state["deform"] = None  # the ID re-used for another fix style replaces it
    elif cmd == "unfix" and state["deform"] is not None and args[1:2] == [state["deform"].fix_id]:
        state["deform"] = None
    elif cmd == "dump" and len(args) >= 5:
        state["dumps"][args[1]] = number
    elif cmd == "undump" and len(args) >= 2:
        state["dumps"].pop(args[1], None)
    elif cmd == "echo" and len(args) >= 2 and args[1] in ("none", "screen"):
        raise LogError(f"{where}: 'echo {args[1]}' stops the log from echoing commands: the fix deform history "
                       "after it is not in the log")
    elif cmd in ("read_restart", "change_box", "rerun"):
        if cmd == "read_restart" or state["deform"] is not None or cmd == "change_box":
            raise LogError(f"{where}: '{cmd}' changes the box or the step in a way the log does not state; the "
                           "fix deform history cannot be followed across it (give cell_rate= instead)")
    elif cmd == "minimize":
        k, steps = _loop_steps(lines, k, where)
        if state["deform"] is not None:
            raise LogError(f"{where}: minimize with a fix deform defined: not followed (give cell_rate=)")
        state["step"] += steps
    elif cmd == "run":
        k = _run(args, where, number, state, runs, lines, k)
    return k


def _parse_deform(args, text, where, number) -> DeformFix:
    try:
        nevery = int(args[4])
    except (IndexError, ValueError):
        raise LogError(f"{where}: 'fix ... deform' needs N (every N steps) after 'deform': {text!r}") from None
    settings, i = {}, 5
    while i < len(args) and args[i] in DIMENSIONS:
        dim = args[i]
        style = args[i + 1] if i + 1 < len(args) else ""
        table = _TILT_STYLES if dim in TILT_REFERENCE else _LENGTH_STYLES
        if style in _NOT_DERIVED or style not in table:
            raise LogError(f"{where}: fix deform style '{dim} {style}' is not derived here (supported: "
                           f"{', '.join(table)}); its rate is not a closed form of the log: give cell_rate=")
        n = table[style]
        try:
            values = tuple(float(v) for v in args[i + 2:i + 2 + n])
        except ValueError:
            raise LogError(f"{where}: fix deform '{dim} {style}' values {args[i + 2:i + 2 + n]} are not numbers") from None
        if len(values) != n:
            raise LogError(f"{where}: fix deform '{dim} {style}' needs {n} value(s): {text!r}")
        settings[dim] = (style, values)
        i += 2 + n
    options = dict(zip(args[i::2], args[i + 1::2]))
    units = options.get("units", "lattice")
    lengths = [d for d, (s, _) in settings.items() if s in ("final", "delta", "vel")]
    if units == "lattice" and lengths:
        raise LogError(f"{where}: fix deform {' '.join(lengths)} in lattice units (the default): the lattice "
                       "spacing is printed to 8 digits only; use 'units box' in the input")
    return DeformFix(fix_id=args[1], nevery=nevery, settings=settings, remap=options.get("remap", "x"),
                     units=units, line=number, text=text)


def _run(args, where, number, state, runs, lines, k):
    try:
        n = int(float(args[1]))
    except (IndexError, ValueError):
        raise LogError(f"{where}: 'run' needs a number of steps") from None
    options = dict(zip(args[2::2], args[3::2]))
    if "every" in args:
        raise LogError(f"{where}: 'run ... every' is not followed (one fix deform init per sub-run); "
                       "write the loop with run N in the input")
    upto = "upto" in args[2:]
    if upto:
        options = dict(zip([a for a in args[2:] if a != "upto"][::2], [a for a in args[2:] if a != "upto"][1::2]))
    if state["dt"] is None:
        raise LogError(f"{where}: a run before any 'timestep' command: the timestep is unknown")
    thermo, k, steps = _thermo(lines, k, where)
    first = state["step"]
    if "step" in thermo:
        at = int(thermo["step"][0])
        if at != first:  # e.g. a read_data/read_dump that set the step: trust the thermo
            first = at
    last = (n if upto else first + n)
    if steps is not None and steps != last - first:
        raise LogError(f"{where}: the log says {steps} steps for 'run {' '.join(args[1:])}' from step {first}")
    begin = int(options.get("start", first))
    end = int(options.get("stop", last))
    runs.append(Run(line=number, first=first, last=last, begin=begin, end=end, dt=state["dt"],
                    deform=state["deform"], epoch=state["epoch"], dumps=tuple(state["dumps"]), thermo=thermo))
    state["step"] = last
    return k


def _thermo(lines, k, where):
    """The set-up thermo row after a run command, the next line index and the run's step count."""
    header = None
    thermo = {}
    j = k
    while j < len(lines):
        words = lines[j].split()
        if lines[j].startswith("Loop time of"):
            m = re.search(r"for (\d+) steps", lines[j])
            return thermo, j + 1, int(m.group(1)) if m else None
        if words and words[0] in ("run", "fix", "unfix", "timestep", "reset_timestep") and header is None and \
                not lines[j].startswith(" "):
            break  # the log ended a run early (error): no Loop line
        if header is None and words and words[0] == "Step":
            header = [w.lower() for w in words]
        elif header is not None and not thermo and len(words) == len(header):
            try:
                values = [float(w) for w in words]
            except ValueError:
                values = None
            if values is not None:
                # %g drops trailing zeros (0.009525): the format's precision is the most digits printed
                floats = [significant_digits(w) for w in words if "." in w or "e" in w.lower()]
                digits = max(floats, default=17)
                thermo = {h: (v, digits) for h, v in zip(header, values)}
        j += 1
    return thermo, j, None


def _loop_steps(lines, k, where):
    for j in range(k, len(lines)):
        if lines[j].startswith("Loop time of"):
            m = re.search(r"for (\d+) steps", lines[j])
            return j + 1, int(m.group(1))
    raise LogError(f"{where}: no 'Loop time of ... for N steps' after this command")
