"""Progress on stderr that suits where it goes: a bar redrawn in place on a terminal,
plain lines in a file or a pipe (no carriage returns in a log), timed by a monotonic clock."""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from typing import TextIO

from dask.callbacks import Callback

__all__ = ["BlockProgress", "on_terminal"]


class BlockProgress(Callback):
    """Progress of a run of ``n_blocks`` block computations, on ``stream`` (stderr).

    On a terminal, one bar redrawn in place: the blocks done plus the fraction of the
    current block's dask tasks (local schedulers), never going back. Elsewhere (a file, a
    pipe) one plain line per block and no carriage return. The clock is the run's, from
    :func:`time.monotonic`: it does not restart with each computation. Blocks are counted
    by :meth:`advance` (each block computed), not by dask's computations, of which a block
    may take more than one.
    """

    def __init__(self, n_blocks: int, label: str, stream: TextIO | None = None, width: int = 30,
                 interval: float = 0.1) -> None:
        super().__init__()
        self.stream = stream if stream is not None else sys.stderr
        self.terminal = on_terminal(self.stream)
        self.n_blocks, self.label, self.width, self.interval = max(int(n_blocks), 1), label, width, interval
        self.done, self.shown = 0, 0.0
        self.t0 = time.monotonic()
        self._state = None
        self._stop = threading.Event()
        self._thread = None
        self._lock = threading.Lock()  # the redrawing thread and advance() write in turn

    def elapsed(self) -> float:
        """Seconds since the run started (monotonic)."""
        return time.monotonic() - self.t0

    def __enter__(self):
        super().__enter__()
        if self.terminal:
            self._thread = threading.Thread(target=self._redraw, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        super().__exit__(*exc)
        if self.terminal:
            self._draw()
            self._write("\n")

    def _start(self, dsk):
        self._state = None

    def _pretask(self, key, dsk, state):
        self._state = state

    def _fraction(self) -> float:
        state = self._state
        if not state:
            return 0.0
        n_done = len(state["finished"])
        n_tasks = n_done + sum(len(state[k]) for k in ("ready", "waiting", "running"))
        return n_done / n_tasks if n_tasks else 0.0

    def advance(self) -> None:
        """One more block computed."""
        self.done, self._state = self.done + 1, None
        if self.terminal:
            self._draw()
        else:
            self._write(f"{self.label}: block {self.done}/{self.n_blocks} computed ({self.elapsed():.1f} s)\n")

    def _redraw(self):
        while not self._stop.wait(self.interval):
            self._draw()

    def _draw(self):
        from dask.utils import format_time

        self.shown = max(self.shown, min(1.0, (self.done + self._fraction()) / self.n_blocks))
        bar = "#" * int(self.width * self.shown)
        self._write(f"\r[{bar:<{self.width}}] | {int(100 * self.shown):3d}% | {self.label}: block "
                    f"{min(self.done + 1, self.n_blocks)}/{self.n_blocks} | {format_time(self.elapsed())}")

    def _write(self, text: str) -> None:
        with self._lock, contextlib.suppress(ValueError):  # ValueError: a closed stream
            self.stream.write(text)
            self.stream.flush()


def on_terminal(stream: TextIO | None) -> bool:
    """Whether ``stream`` is a terminal (where a bar may redraw itself with ``\\r``)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False
