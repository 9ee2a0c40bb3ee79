"""A pytest plugin that records each test's CPU time, for ranking the suite on a shared machine.

Wall time on a loaded machine measures the load; CPU time (user + system) measures the test.
Counted: this process, and every process below it, living (notebook kernels, cluster workers,
pool workers: read with psutil) or ended and waited for (subprocesses: ``os.times``); a
process's CPU is counted in the test it was spent in. Opt in with ``-p tests.cputime`` and
name the output with ``FABRIC_CPU_TIMES=FILE``; one tab-separated line per test is appended as
it finishes (``nodeid``, CPU seconds of this process, CPU seconds of the processes below it,
wall seconds), so a run that crashes keeps what it measured. Setup and teardown count towards
the test they run in (a module- or session-scoped fixture towards the first or last test that
uses it)::

    FABRIC_CPU_TIMES=/tmp/cpu.tsv python -m pytest -q -p no:cacheprovider -p tests.cputime
    python -m tests.cputime /tmp/cpu.tsv        # per-file totals, the slowest first
"""

from __future__ import annotations

import os
import sys
import time
from collections import defaultdict

import pytest


def _cpu() -> tuple[float, float, float]:
    """CPU seconds of this process, of the processes below it (living or waited for), and the clock."""
    t = os.times()
    below = t.children_user + t.children_system
    try:
        import psutil
    except ImportError:  # only what was waited for
        return t.user + t.system, below, time.perf_counter()
    for child in psutil.Process().children(recursive=True):
        try:  # its own time and that of the processes it waited for (zombies too)
            c = child.cpu_times()
            below += c.user + c.system + c.children_user + c.children_system
        except psutil.Error:  # ended between the listing and the reading
            pass
    return t.user + t.system, below, time.perf_counter()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    path = os.environ.get("FABRIC_CPU_TIMES")
    if not path:  # off: no process walk
        yield
        return
    before = _cpu()
    yield
    own, children, wall = (a - b for a, b in zip(_cpu(), before))
    with open(path, "a") as out:
        out.write(f"{item.nodeid}\t{own:.2f}\t{children:.2f}\t{wall:.2f}\n")


def summarize(path: str, top: int = 40) -> None:
    """Print per-file CPU totals (own + children) and the slowest tests of a recorded run."""
    files: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0, 0])
    tests = []
    with open(path) as lines:
        for line in lines:
            nodeid, own, children, wall = line.rstrip("\n").split("\t")
            row = files[nodeid.split("::")[0]]
            for k, v in enumerate((float(own), float(children), float(wall))):
                row[k] += v
            row[3] += 1
            tests.append((float(own) + float(children), float(wall), nodeid))
    total = [sum(r[k] for r in files.values()) for k in range(4)]
    print(f"{'file':42s} {'tests':>5s} {'cpu':>8s} {'own':>8s} {'child':>8s} {'wall':>8s}")
    for name, (own, children, wall, n) in sorted(files.items(), key=lambda kv: -(kv[1][0] + kv[1][1])):
        print(f"{name:42s} {n:5d} {own + children:8.1f} {own:8.1f} {children:8.1f} {wall:8.1f}")
    print(f"{'total':42s} {total[3]:5d} {total[0] + total[1]:8.1f} {total[0]:8.1f} {total[1]:8.1f} {total[2]:8.1f}")
    print()
    for cpu, wall, nodeid in sorted(tests, reverse=True)[:top]:
        print(f"{cpu:8.1f} {wall:8.1f}  {nodeid}")


if __name__ == "__main__":
    summarize(sys.argv[1], *(int(a) for a in sys.argv[2:]))
