"""Issue 12's kill harness: SIGKILL fabric commands at random moments on the committed
fixtures, then check the archive and that a resume equals a clean run (``benchmarks/_kill.py``).

    PYTHONPATH=. python benchmarks/kill_harness.py --kills 50 --seed 1

Kinds (round robin): ``fabric convert`` (LAMMPS servo, new archive, ``--block 2
--checkpoint 2``), the same with ``--append`` onto the first half, with ``--summary``, with
``--parts --workers 2``, YADE servo (``--block 1 --checkpoint 1``), ``fabric decompose`` and
``fabric summarize`` of the clean LAMMPS archive. Each kind runs clean once (the reference and
its duration); each kill waits a seeded uniform delay over that duration. Writes
benchmarks/results/kill_harness.md (rewritten after every kill).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks import _kill  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "kill_harness.md"


def report(outcomes, durations, first_writes, args, elapsed) -> str:
    lines = [
        "# Kill harness (issue 12)",
        "",
        f"`PYTHONPATH=. python benchmarks/kill_harness.py --kills {args.kills} --seed {args.seed}"
        + " --from-start" * args.from_start + (f" --kinds {' '.join(args.kinds)}" if args.kinds else "") + "`: "
        f"{len(outcomes)} SIGKILLs (to the command's process group, workers included) at seeded uniform "
        + ("delays over each command's clean run" if args.from_start else
           "delays between the moment each command's clean run first wrote to its directory (after "
           "imports and parsing) and its end") + "; after each, the outputs are opened and loaded "
        "(`fabric.open_archive`), their steps checked (unique, of the series, a prefix of it for a "
        "single file, the snapshots archived before the run kept), then the command is resumed "
        "(convert: the same command with `--append`; decompose/summarize: run again) and compared "
        "with the clean run (`xr.testing.assert_identical` after ordering contacts by (p, q); "
        "summaries from different cuts to 1e-15 relative, `fabric.testing.assert_summaries_agree`). "
        f"Shared 2-core machine, other engineers' jobs beside it: {elapsed / 60:.1f} min.",
        "",
        "Kinds: `convert` LAMMPS servo into a new archive (`--block 2 --checkpoint 2 --workers 1`), "
        "`append` the same with `--append` onto its first 6 snapshots, `summary` with `--summary`, "
        "`parts` with `--parts --workers 2`, `yade` the YADE servo (`--block 1 --checkpoint 1`), "
        "`decompose` and `summarize` of the clean `convert` archive.",
        "",
        "| command | clean run [s] | first write [s] | kills | before any commit | mid-run | complete | finished first "
        "| corrupted | lost or duplicated | resumes that differ | leftover files |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    total = np.zeros(9, int)
    for name, duration in durations.items():
        mine = [o for o in outcomes if o.kind == name]
        row = np.array([len(mine), *(sum(o.state == s for o in mine) for s in ("before-commit", "mid-run", "complete", "finished")),
                        sum(bool(o.corrupted) for o in mine), sum(bool(o.lost_or_duplicated) for o in mine),
                        sum(bool(o.resume_differs) for o in mine), sum(bool(o.leftovers) for o in mine)])
        total += row
        lines.append(f"| {name} | {duration:.1f} | {first_writes[name]:.1f} | " + " | ".join(map(str, row)) + " |")
    lines.append("| **all** | | | " + " | ".join(f"**{n}**" for n in total) + " |")
    lines += ["", "Before any commit: the outputs held what they held before the run (none, or the "
              "first half for `--append`; decompose/summarize: no output). Finished first: the run "
              "ended before its kill moment. Leftover files: anything in the directory after the resume "
              "besides the outputs and their lock files (a killed writer's temporaries not removed), "
              "and staged parts left in a parts archive.", ""]
    problems = [o for o in outcomes if o.problems or o.leftovers]
    lines += ["## Problems", ""] + ([f"- {o.kind} killed at {o.delay:.2f} s ({o.state}, {o.held} held): "
                                     + "; ".join(o.problems + [f"leftovers {o.leftovers}"] * bool(o.leftovers))
                                     for o in problems] or ["None."])
    lines += ["", "## Every kill", "", "| # | command | delay [s] | state | snapshots held |", "|---:|---|---:|---|---:|"]
    lines += [f"| {i} | {o.kind} | {o.delay:.2f} | {o.state} | {o.held} |" for i, o in enumerate(outcomes)]
    return "\n".join(lines) + "\n"


def run(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--from-start", action="store_true", help="kill moments over the whole run")
    parser.add_argument("--kinds", nargs="+", help="only these commands (default: all)")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")  # the servo's rate warnings, printed by each command
    kinds = _kill.kinds()
    if args.kinds:
        kinds = {name: kind for name, kind in kinds.items() if name in args.kinds}
    rng = np.random.default_rng(args.seed)
    start = time.perf_counter()
    root = Path(tempfile.mkdtemp(prefix="kill-harness-"))
    try:
        source = root / "input.nc"
        durations, first_writes = {}, {}
        for name, kind in kinds.items():  # "convert" first: its archive is decompose's and summarize's input
            if not source.exists() and kind.atomic:  # decompose/summarize without convert: make their input
                _kill.clean(_kill.kinds()["convert"], root / "clean" / "convert", source)
                shutil.copy(root / "clean" / "convert" / "a.nc", source)
            durations[name], first_writes[name] = _kill.clean(kind, root / "clean" / name, source)
            if args.from_start:
                first_writes[name] = 0.0
            if name == "convert":
                shutil.copy(root / "clean" / name / "a.nc", source)
            print(f"clean {name}: {durations[name]:.1f} s, first write at {first_writes[name]:.1f} s", flush=True)
        names = list(kinds)
        outcomes = []
        for i in range(args.kills):
            name = names[i % len(names)]
            delay = float(rng.uniform(first_writes[name], durations[name]))
            outcome = _kill.kill_and_check(kinds[name], root / "kill", root / "clean" / name, source, delay)
            outcomes.append(outcome)
            print(f"{i:2d} {name:10s} {delay:6.2f} s {outcome.state:13s} held {outcome.held:2d} "
                  f"{'; '.join(outcome.problems) or 'ok'} {outcome.leftovers or ''}", flush=True)
            args.out.write_text(report(outcomes, durations, first_writes, args, time.perf_counter() - start))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return 1 if any(o.problems for o in outcomes) else 0


if __name__ == "__main__":
    sys.exit(run())
