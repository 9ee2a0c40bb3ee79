"""Timing helpers shared by the benchmarks (wall time: they time what a user waits for)."""

from __future__ import annotations

import time
from pathlib import Path


def interleaved_best(funcs: dict, rounds: int, warm_up: bool = True) -> dict[str, float]:
    """Best wall time [s] of each function, the functions taking turns ``rounds`` times
    (after one warm-up call each, unless ``warm_up=False``): on a shared machine a burst of
    load then hits all of them alike."""
    best = dict.fromkeys(funcs, float("inf"))
    if warm_up:
        for f in funcs.values():
            f()
    for _ in range(rounds):
        for name, f in funcs.items():
            start = time.perf_counter()
            f()
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def raw_read(path: Path, names, chunks: dict[str, int] | None = None) -> float:
    """Wall time [s] to read ``names`` whole into memory with netCDF4 in blocks of ``chunks``
    (``time`` x ``contact``; default: slabs of 64 snapshots x all contacts), one thread: the
    floor a reading analysis is compared with."""
    import netCDF4
    import numpy as np

    chunks = chunks or {"time": 64, "contact": 1 << 62}
    start = time.perf_counter()
    with netCDF4.Dataset(path) as nc:
        for name in names:
            var = nc[name]
            var.set_auto_maskandscale(False)
            n_t, n_c = var.shape[:2]
            for t0 in range(0, n_t, chunks["time"]):
                for c0 in range(0, n_c, chunks["contact"]):
                    np.asarray(var[t0:t0 + chunks["time"], c0:c0 + chunks["contact"]])
    return time.perf_counter() - start
