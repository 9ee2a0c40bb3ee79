"""SIGKILL a fabric command at a given moment, then check what it left and that a resume
equals a clean run (issue 12's kill harness; ``benchmarks/kill_harness.py`` runs 50 kills,
``tests/test_kill_harness.py`` a few).

A *kind* is one command on the committed fixtures (:func:`kinds`). :func:`clean` runs it
uninterrupted in a subprocess (its duration and first write spread the kill moments; its
outputs are the reference), :func:`kill_and_check` runs it again in a subprocess killed (SIGKILL to its
process group, workers included) after ``delay`` seconds, checks the outputs it left, resumes
(the same command with ``--append``; decompose and summarize run again) in this process,
and compares the resumed outputs with the reference.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from fabric.cli import main
from fabric.io import open_archive
from fabric.io.parts import is_parts_archive, part_count
from fabric.testing import assert_summaries_agree

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"
SERVO = DATA / "lammps" / "servo"
ATOMS = sorted(map(str, SERVO.glob("atoms_*.dump.gz")), key=lambda f: int(Path(f).name.split("_")[1].split(".")[0]))
LAMMPS = ["lammps", "--atoms", *ATOMS, "--contacts", str(SERVO / "pairs_*.dump.gz"),
          "--keywords", "patom1,patom2,dist,force,fx,fy,fz,p1,p2,p3,p10,p11,p12", "--dt", "2e-6"]
LAMMPS_STEPS = [int(Path(f).name.split("_")[1].split(".")[0]) for f in ATOMS]
YADE = ["yade", "--snapshots", str(DATA / "yade" / "servo" / "*.npz")]
YADE_STEPS = sorted(int(p.stem.split("_")[1]) for p in (DATA / "yade" / "servo").glob("*.npz"))
#: small blocks and checkpoints: commits happen during the run
SMALL = ["--block", "2", "--checkpoint", "2", "--workers", "1", "--no-progress"]


@dataclass(frozen=True)
class Kind:
    """One command: ``argv`` with ``{work}`` and ``{input}`` to fill in, its outputs (the
    first the archive or result), how they compare, and the series its archive must hold."""
    name: str
    argv: tuple[str, ...]
    outputs: tuple[str, ...]
    steps: tuple[int, ...] = ()       # the series (convert kinds)
    base: int = 0                     # snapshots archived before the run (--append kind)
    parts: bool = False
    atomic: bool = False              # decompose/summarize: the output appears complete or not at all
    summaries: tuple[str, ...] = ()   # outputs compared as summaries (to rounding of sums)


def kinds(yade_only: bool = False) -> dict[str, Kind]:
    """The commands of the harness (``yade_only``: the fast YADE fixture for the test suite)."""
    if yade_only:
        series, steps, small = YADE, YADE_STEPS, ["--block", "1", "--checkpoint", "1", "--workers", "1", "--no-progress"]
    else:
        series, steps, small = LAMMPS, LAMMPS_STEPS, SMALL
    found = {
        "convert": Kind("convert", ("convert", *series, "-o", "{work}/a.nc", *small), ("a.nc",), tuple(steps)),
        "append": Kind("append", ("convert", *series, "-o", "{work}/a.nc", "--append", *small), ("a.nc",),
                       tuple(steps), base=len(steps) // 2),
        "summary": Kind("summary", ("convert", *series, "-o", "{work}/a.nc", "--summary", "{work}/s.nc", *small),
                        ("a.nc", "s.nc"), tuple(steps), summaries=("s.nc",)),
        "parts": Kind("parts", ("convert", *series, "-o", "{work}/a.d", "--parts", *_workers(small, 2)),
                      ("a.d",), tuple(steps), parts=True),
        # the summary on the checkpoint schedule, a part each range: a kill may fall between (the
        # archive ahead of its summary); compared bit for bit (the resume reads the same blocks)
        "parts_summary": Kind("parts_summary", ("convert", *series, "-o", "{work}/a.d", "--parts", "--summary",
                                                "{work}/s.nc", *_option(small, "--checkpoint", 3)), ("a.d", "s.nc"),
                              tuple(steps), parts=True),
        "decompose": Kind("decompose", ("decompose", "{input}", "-o", "{work}/d.nc", "--no-progress"), ("d.nc",),
                          atomic=True),
        "summarize": Kind("summarize", ("summarize", "{input}", "-o", "{work}/s.nc", "--no-progress"), ("s.nc",),
                          atomic=True),
    }
    if not yade_only:
        found["yade"] = Kind("yade", ("convert", *YADE, "-o", "{work}/a.nc", "--block", "1", "--checkpoint", "1",
                                      "--workers", "1", "--no-progress"), ("a.nc",), tuple(YADE_STEPS))
    return found


def _workers(options: list[str], n: int) -> list[str]:
    """``options`` with ``--workers n``."""
    return _option(options, "--workers", n)


def _option(options: list[str], flag: str, value) -> list[str]:
    """``options`` with ``flag value``."""
    i = options.index(flag)
    return [*options[:i + 1], str(value), *options[i + 2:]]


def _argv(kind: Kind, work: Path, source: Path) -> list[str]:
    return [a.replace("{work}", str(work)).replace("{input}", str(source)) for a in kind.argv]


def _resume_argv(kind: Kind, work: Path, source: Path) -> list[str]:
    argv = _argv(kind, work, source)
    return argv + ["--append"] if argv[0] == "convert" and "--append" not in argv else argv


def prepare(kind: Kind, work: Path, source: Path) -> None:
    """A fresh directory; for the --append kind, the first half of the series archived (the
    first snapshots' files of ``kind.argv``, converted in this process)."""
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    if kind.base:
        argv = _argv(kind, work, source)
        argv.remove("--append")
        if argv[1] == "lammps":
            i = argv.index("--atoms")
            argv[i + 1:i + 1 + len(ATOMS)] = ATOMS[:kind.base]
        else:
            i = argv.index("--snapshots")
            argv[i + 1:i + 2] = [str(DATA / "yade" / "servo" / f"servo_{s:08d}.npz") for s in YADE_STEPS[:kind.base]]
        _run_here(argv)


def _run_here(argv: list[str]) -> None:
    """A fabric command in this process (compiled kernels reused), its output swallowed."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    if code != 0:
        raise RuntimeError(f"fabric {' '.join(argv)} exited {code}: {err.getvalue()[-2000:]}")


def _command(argv: list[str]) -> list[str]:
    return [sys.executable, "-c", "import sys; from fabric.cli import main; sys.exit(main(sys.argv[1:]))", *argv]


def _environment() -> dict[str, str]:
    root = str(Path(__file__).resolve().parent.parent)
    return {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}


def _listing(work: Path) -> set[tuple[str, int]]:
    """Every path under ``work`` with its modification time [ns]: what a write changes."""
    return {(str(p), p.stat().st_mtime_ns) for p in work.rglob("*") if p.exists()}


def clean(kind: Kind, work: Path, source: Path, here: bool = False) -> tuple[float, float]:
    """Run ``kind`` uninterrupted in ``work``, in a subprocess (or ``here``: in this process,
    faster, for the test suite): its duration and the moment it first wrote to ``work`` [s]
    (polled every 10 ms; 0 ``here``)."""
    prepare(kind, work, source)
    start = time.perf_counter()
    if here:
        _run_here(_argv(kind, work, source))
        return time.perf_counter() - start, 0.0
    before, first_write = _listing(work), None
    process = subprocess.Popen(_command(_argv(kind, work, source)), env=_environment(),
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    while process.poll() is None:
        if first_write is None:
            with contextlib.suppress(FileNotFoundError):  # a temporary renamed while listed
                if _listing(work) != before:
                    first_write = time.perf_counter() - start
        time.sleep(0.01)
    elapsed = time.perf_counter() - start
    if process.returncode != 0:
        raise RuntimeError(f"clean {kind.name} exited {process.returncode}: {process.stderr.read()[-2000:]}")
    return elapsed, elapsed if first_write is None else first_write


def load(path: Path) -> xr.Dataset:
    """An output in memory, without its history line (and a summary's name of its archive),
    contacts ordered by (p, q) (blocks append pairs as they first appear)."""
    with open_archive(path) as ds:
        ds = ds.load()
    ds.attrs.pop("history", None)
    ds.attrs.pop("fabric_pipeline", None)
    if "contact" in ds.dims and "p" in ds and "q" in ds:
        ds = ds.isel(contact=np.lexsort((ds["q"].values, ds["p"].values)))
    return ds


@dataclass
class Outcome:
    """What one kill left: ``state`` is ``finished`` (the run ended before the kill),
    ``before-commit`` (the outputs hold what they held before the run), ``mid-run``
    (some, not all, new snapshots) or ``complete``; problems are listed, one a line."""
    kind: str
    delay: float
    state: str = ""
    held: int = 0
    corrupted: list[str] = field(default_factory=list)
    lost_or_duplicated: list[str] = field(default_factory=list)
    resume_differs: list[str] = field(default_factory=list)
    leftovers: list[str] = field(default_factory=list)

    @property
    def problems(self) -> list[str]:
        return self.corrupted + self.lost_or_duplicated + self.resume_differs


def _steps_held(kind: Kind, path: Path, outcome: Outcome) -> list[int] | None:
    """The steps an output holds after the kill (None: absent), checked: it opens and loads,
    its steps are unique, of the series, a prefix of it for a single file, and keep the
    snapshots archived before the run."""
    if not path.exists():
        return None
    try:
        if is_parts_archive(path) and not part_count(path):
            return []  # created, nothing committed: open_archive refuses it (no parts), a resume fills it
        held = load(path)["step"].values.tolist()
    except Exception as error:  # what a corrupted file raises is not known in advance
        outcome.corrupted.append(f"{path.name}: {type(error).__name__}: {error}")
        return None
    series = list(kind.steps)
    if len(set(held)) != len(held):
        outcome.lost_or_duplicated.append(f"{path.name}: duplicated steps {held}")
    if not set(held) <= set(series):
        outcome.lost_or_duplicated.append(f"{path.name}: steps not of the series {sorted(set(held) - set(series))}")
    if not kind.parts and held != series[:len(held)]:
        outcome.lost_or_duplicated.append(f"{path.name}: steps {held} are not a prefix of the series")
    if not set(series[:kind.base]) <= set(held):
        outcome.lost_or_duplicated.append(f"{path.name}: lost archived steps {sorted(set(series[:kind.base]) - set(held))}")
    return held


def _compare(kind: Kind, name: str, got: Path, expected: Path) -> str | None:
    try:
        if name in kind.summaries:
            assert_summaries_agree(load(got), load(expected))
        else:
            xr.testing.assert_identical(load(got), load(expected))
    except AssertionError as error:
        return f"{name}: {str(error)[:600]}"
    return None


def leftovers(kind: Kind, work: Path) -> list[str]:
    """Files in ``work`` besides the outputs and their lock files (a killed writer's
    temporaries that the resume did not remove), and a parts archive's staged parts."""
    expected = {*kind.outputs, *(f".{n}.fabric-lock" for n in kind.outputs)}
    found = [p.name for p in work.iterdir() if p.name not in expected]
    if kind.parts:
        found += [f"{kind.outputs[0]}/.staging/{p.name}" for p in (work / kind.outputs[0] / ".staging").glob("*")]
    return sorted(found)


def _first_write(process: subprocess.Popen, work: Path) -> None:
    """Wait until ``process`` writes to ``work`` (or ends)."""
    before = _listing(work)
    while process.poll() is None:
        with contextlib.suppress(FileNotFoundError):
            if _listing(work) != before:
                return
        time.sleep(0.01)


def kill_and_check(kind: Kind, work: Path, reference: Path, source: Path, delay: float,
                   after_first_write: bool = False) -> Outcome:
    """SIGKILL ``kind`` after ``delay`` seconds (``after_first_write``: counted from its first
    write to ``work``, for the test suite), check what it left, resume, compare with the
    clean run's outputs in ``reference``."""
    outcome = Outcome(kind.name, delay)
    prepare(kind, work, source)
    process = subprocess.Popen(_command(_argv(kind, work, source)), env=_environment(), start_new_session=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if after_first_write:
        _first_write(process, work)
    try:
        process.wait(timeout=delay)
        outcome.state = "finished"
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)  # the command and its worker processes, as a kill -9 of the job
        process.wait()
    if kind.atomic:
        out = work / kind.outputs[0]
        if out.exists():
            problem = _compare(kind, kind.outputs[0], out, reference / kind.outputs[0])
            if problem:
                outcome.corrupted.append(f"left a complete-looking output that differs: {problem}")
            outcome.state = outcome.state or "complete"
        else:
            outcome.state = outcome.state or "before-commit"
    else:
        held = [_steps_held(kind, work / name, outcome) for name in kind.outputs]
        archived = held[0] or []
        outcome.held = len(archived)
        if not outcome.state:
            outcome.state = ("before-commit" if len(archived) <= kind.base
                             else "complete" if len(archived) == len(kind.steps) else "mid-run")
    try:
        _run_here(_resume_argv(kind, work, source))
    except RuntimeError as error:
        outcome.resume_differs.append(f"resume failed: {error}")
        return outcome
    outcome.leftovers = leftovers(kind, work)
    for name in kind.outputs:
        problem = _compare(kind, name, work / name, reference / name)
        if problem:
            outcome.resume_differs.append(problem)
    return outcome
