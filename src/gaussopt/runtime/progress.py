"""The progress of work made of many runs."""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable

PIPE_INTERVAL_S = 5.0
"""On a stream that is not a terminal, a progress line at least this often [s] (and at every
10 % of the runs), unless ``GAUSSOPT_PROGRESS_INTERVAL`` gives another positive number."""


def _pipe_interval() -> float:
    """:data:`PIPE_INTERVAL_S`, or ``GAUSSOPT_PROGRESS_INTERVAL`` when it is a positive number."""
    try:
        value = float(os.environ.get("GAUSSOPT_PROGRESS_INTERVAL", ""))
    except ValueError:
        return PIPE_INTERVAL_S
    return value if math.isfinite(value) and value > 0.0 else PIPE_INTERVAL_S


def time_left_text(seconds: float) -> str:
    """``about 12 s left``, ``about 3.5 min left``, ``about 2.1 h left``."""
    if seconds < 60.0:
        return f"about {seconds:.0f} s left"
    if seconds < 3600.0:
        return f"about {seconds / 60.0:.1f} min left"
    return f"about {seconds / 3600.0:.1f} h left"


class TextProgress:
    """A progress bar on a stream (stderr by default), called as ``progress(done, total)``:
    redrawn in place on a terminal, otherwise one line at every 10 % of the runs and at
    least every ``interval`` seconds (default :data:`PIPE_INTERVAL_S`) while runs finish.
    Each shows the runs done, the time elapsed, the rate and, until the end, the time left at
    that rate."""

    def __init__(self, stream=None, width: int = 30, interval: float | None = None,
                 clock: Callable[[], float] = time.perf_counter):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.width = width
        self.interval = _pipe_interval() if interval is None else interval
        self.clock = clock
        self.t0 = clock()
        self._next_decile = 1
        self._last_line = self.t0
        self.drawn = False

    def _left(self, done: int, total: int, rate: float) -> str:
        """``, about N s left`` while runs remain and a rate is known, else ``""``."""
        if done >= total or rate <= 0.0:
            return ""
        return ", " + time_left_text((total - done) / rate)

    def __call__(self, done: int, total: int) -> None:
        now = self.clock()
        elapsed = now - self.t0
        rate = done / elapsed if elapsed > 0 else 0.0
        left = self._left(done, total, rate)
        if self.tty:
            fill = int(self.width * done / total)
            bar = "#" * fill + "." * (self.width - fill)
            self.stream.write(f"\r  [{bar}] {done}/{total} runs, {elapsed:.1f} s, {rate:.2f} runs/s{left}  ")
            self.drawn = done < total
            if done >= total:
                self.stream.write("\n")
        else:
            decile = 10 * done >= self._next_decile * total
            if done < total and not decile and now - self._last_line < self.interval:
                return
            while 10 * done >= self._next_decile * total:
                self._next_decile += 1
            self._last_line = now
            self.stream.write(f"  {done}/{total} runs ({100 * done // total} %), {elapsed:.1f} s, "
                              f"{rate:.2f} runs/s{left}\n")
        self.stream.flush()

    def end(self) -> None:
        """End a bar left half drawn (interrupted work), so the next line starts clean."""
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = False
