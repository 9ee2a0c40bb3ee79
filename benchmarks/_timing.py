"""Timing helpers shared by the benchmarks (wall time: they time what a user waits for)."""

from __future__ import annotations

import time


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
