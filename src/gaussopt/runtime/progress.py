"""The progress of work made of many runs."""

from __future__ import annotations

import sys
import time


class TextProgress:
    """A progress bar on a stream (stderr by default), called as ``progress(done, total)``:
    redrawn in place on a terminal, otherwise one line at every 10 % of the runs."""

    def __init__(self, stream=None, width: int = 30):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.width = width
        self.t0 = time.perf_counter()
        self._next_decile = 1
        self.drawn = False

    def __call__(self, done: int, total: int) -> None:
        elapsed = time.perf_counter() - self.t0
        rate = done / elapsed if elapsed > 0 else 0.0
        if self.tty:
            fill = int(self.width * done / total)
            bar = "#" * fill + "." * (self.width - fill)
            self.stream.write(f"\r  [{bar}] {done}/{total} runs, {elapsed:.1f} s, {rate:.2f} runs/s")
            self.drawn = done < total
            if done >= total:
                self.stream.write("\n")
        else:
            if done < total and 10 * done < self._next_decile * total:
                return
            while 10 * done >= self._next_decile * total:
                self._next_decile += 1
            self.stream.write(f"  {done}/{total} runs ({100 * done // total} %), {elapsed:.1f} s, {rate:.2f} runs/s\n")
        self.stream.flush()

    def end(self) -> None:
        """End a bar left half drawn (interrupted work), so the next line starts clean."""
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = False
