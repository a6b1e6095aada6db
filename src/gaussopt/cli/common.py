"""What the commands share: the exit codes, the bad-input error, stopping on a signal and
the progress lines."""

from __future__ import annotations

import sys

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_FAILURE = 3
EXIT_INTERRUPTED = 130


class BadInput(Exception):
    """Bad command-line input: printed as one line, exit code 2."""


def progress_printer(quiet: bool):
    if quiet or not sys.stderr.isatty():
        return None

    def show(frac: float) -> None:
        sys.stderr.write(f"\r  simulating {100 * frac:5.1f} %")
        if frac >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show


class LineInPlace:
    """The optimiser's progress on a terminal: each line (a stage, an IPOPT iteration)
    redrawn in place of the last one, and a newline at the end."""

    def __init__(self, stream):
        self.stream = stream
        self.width = 0
        self.stage = ""

    def __call__(self, line: str) -> None:
        words = line.split()
        if words and words[0] == "stage":  # kept in front of the iterations that follow
            self.stage = " ".join(words[:2]).rstrip(":") + ", "
        text = "optimizing: " + self.stage + " ".join(words)
        self.stream.write("\r  " + text.ljust(self.width))
        self.width = max(self.width, len(text))
        self.stream.flush()

    def close(self) -> None:
        if self.width:
            self.stream.write("\n")
            self.stream.flush()
            self.width = 0


class StopOnSignal:
    """While active, SIGINT and SIGTERM ask the run to stop between steps (it then keeps
    its rows and ends as interrupted) instead of raising inside a write."""

    def __init__(self):
        self.flag = False
        self._old = {}

    def __call__(self) -> bool:
        return self.flag

    def _handler(self, signum, frame):  # noqa: ARG002
        if self.flag:  # a second signal: stop at once
            raise KeyboardInterrupt
        self.flag = True

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False
