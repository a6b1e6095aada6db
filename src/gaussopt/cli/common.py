"""What the commands share: the exit codes, the bad-input error and the flag names in a
library error's message, stopping on a signal, the progress lines and the "did you mean" of
a mistyped problem name."""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path
from typing import Callable

from ..runtime import signals

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_FAILURE = 3
EXIT_DIVERGED = 4
EXIT_UNTRUSTED = EXIT_DIVERGED
"""The work ran to its end, but its answer misses its target or is not to be trusted (a
tracked run that diverged, a plan that misses its target, fits whose starts disagree: the
summary's ``warnings`` say why)."""
EXIT_INTERRUPTED = 130


class BadInput(Exception):
    """Bad command-line input: printed as one line, exit code 2."""


def flag_message(exc: Exception) -> str:
    """The one-line message of a library error in the words of the command line: an error
    that names the parameter at fault (``argument``, as
    :class:`gaussopt.runtime.tasks.SetupError` does) names its flag instead
    (``worker_timeout`` -> ``--worker-timeout``), with the ``value`` it quotes."""
    argument = getattr(exc, "argument", None)
    if not argument:
        return str(exc)
    value = getattr(exc, "value", None)
    flag = "--" + argument.replace("_", "-")
    return f"{flag}{'' if value is None else f' {value}'}: {getattr(exc, 'reason', exc)}"


# ---- progress lines ---------------------------------------------------------------------

PIPE_INTERVAL_S = 5.0
"""On a stderr that is not a terminal (a pipe, a log file), a progress line is written at
most this often [s] (a terminal gets one line redrawn in place instead), unless the
environment variable ``GAUSSOPT_PROGRESS_INTERVAL`` gives another positive number of
seconds."""


def pipe_interval() -> float:
    """Seconds between progress lines on a pipe (:data:`PIPE_INTERVAL_S`, or
    ``GAUSSOPT_PROGRESS_INTERVAL`` when it is a positive number)."""
    try:
        value = float(os.environ.get("GAUSSOPT_PROGRESS_INTERVAL", ""))
    except ValueError:
        return PIPE_INTERVAL_S
    return value if math.isfinite(value) and value > 0.0 else PIPE_INTERVAL_S


ETA_AFTER = 0.02
"""Fraction done before an ETA is shown (earlier rates mostly measure the start-up)."""

_OPEN: set = set()
"""The progress lines not yet closed that have shown something (drawn in place, or a line
on a pipe). Held strongly: a command hands its line to the run and keeps no reference, and
the line must still be closed when the run has ended."""


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def duration_text(seconds: float) -> str:
    """A wall time for a progress line: ``0.4 s``, ``12 s``, ``3 min 05 s``, ``2 h 03 min``."""
    if not seconds >= 0.0:  # NaN
        return "?"
    if seconds < 10.0:
        return f"{seconds:.1f} s"
    if seconds < 60.0:
        return f"{seconds:.0f} s"
    minutes, sec = divmod(int(round(seconds)), 60)
    if minutes < 60:
        return f"{minutes} min {sec:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


class Progress:
    """A progress line on a stream (stderr by default).

    On a terminal the line is redrawn in place; elsewhere (a pipe, a file) a line is
    written at most every :data:`PIPE_INTERVAL_S` seconds, and a last one at the end if any
    was written. Every line says how long the work has run and, once the rate is known,
    the rate and the time left. :meth:`close` ends the line; with an outcome (``"interrupted"``)
    it says so instead of leaving a line that reads like a success. A line still open when
    :class:`StopOnSignal` exits, or when the command is interrupted, is closed that way.

    Call it with the fraction done (``progress(0.43)``, the form :func:`gaussopt.simulation.
    run.run_problem` calls), or use :meth:`count` (``progress.count(48, 200)``, the form of
    an ensemble's ``progress(done, total)``) or :meth:`text` (a line of its own, e.g. an
    IPOPT iteration).

    Parameters
    ----------
    label : str
        What is being done (``simulating``, ``runs``, ``optimizing``).
    stream : text stream, optional
    tty : bool, optional
        Redraw in place (default: whether ``stream`` is a terminal).
    interval : float, optional
        Seconds between lines when not redrawing in place (default: :func:`pipe_interval`).
    duration : float, optional
        The simulated duration [s] behind a fraction: the line then shows the simulated
        time and the speed against real time.
    clock : callable
        The time source [s] (for tests).
    """

    def __init__(self, label: str, stream=None, *, tty: bool | None = None,
                 interval: float | None = None, duration: float | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = _isatty(self.stream) if tty is None else tty
        self.label = label
        self.interval = pipe_interval() if interval is None else interval
        self.duration = duration
        self.clock = clock
        self.t0 = clock()
        self.width = 0
        self.lines = 0
        """Lines written (not counting redraws in place)."""
        self.closed = False
        self._last_emit = -float("inf")
        self._where = ""
        """Where the work stands, for the closing line (``43.2 %``, ``48/200 runs``)."""

    @property
    def elapsed(self) -> float:
        return self.clock() - self.t0

    # ---- the forms of an update -----------------------------------------------------------
    def __call__(self, frac: float) -> None:
        frac = min(max(float(frac), 0.0), 1.0)
        elapsed = self.elapsed
        self._where = f"{100.0 * frac:.1f} %"
        parts = [f"{100.0 * frac:5.1f} %"]
        if self.duration:
            parts.append(f"t = {frac * self.duration:.4g} of {self.duration:.4g} s")
        parts.append(f"{duration_text(elapsed)} elapsed")
        if frac >= ETA_AFTER and elapsed > 0.0:
            if self.duration:
                parts.append(f"{frac * self.duration / elapsed:.3g}x real time")
            if frac < 1.0:
                parts.append(f"about {duration_text(elapsed * (1.0 - frac) / frac)} left")
        self._show(f"  {self.label} " + ", ".join(parts), final=frac >= 1.0)

    def count(self, done: int, total: int, unit: str = "") -> None:
        """``done`` of ``total`` items (runs) finished."""
        elapsed = self.elapsed
        frac = done / total if total > 0 else 1.0
        unit = f" {unit}" if unit else ""
        self._where = f"{done}/{total}{unit}"
        parts = [f"{done}/{total}{unit} ({int(100.0 * frac)} %)", f"{duration_text(elapsed)} elapsed"]
        if done > 0 and elapsed > 0.0:
            parts.append(f"{done / elapsed:.3g}{unit or ' items'}/s")
            if done < total:
                parts.append(f"about {duration_text(elapsed * (total - done) / done)} left")
        self._show(f"  {self.label} " + ", ".join(parts), final=done >= total)

    def text(self, line: str, force: bool = False, where: str | None = None) -> None:
        """A line of its own (shown with the label and the elapsed time); ``force`` writes it
        on a pipe even within the interval (e.g. a new stage); ``where`` is what the closing
        line says the work had reached (default: the line)."""
        self._where = line.strip() if where is None else where
        self._show(f"  {self.label}: {line.strip()} ({duration_text(self.elapsed)})", force=force)

    # ---- drawing --------------------------------------------------------------------------
    def _show(self, text: str, final: bool = False, force: bool = False) -> None:
        if self.closed:
            return
        if self.tty:
            self.stream.write("\r" + text.ljust(self.width))
            self.width = max(self.width, len(text))
            _OPEN.add(self)
            if final:
                self.stream.write("\n")
                self._end()
        else:
            now = self.clock()
            due = now - max(self._last_emit, self.t0) >= self.interval
            # a forced line (a new stage) only once the work has run long enough to show lines
            if due or (force and (self.lines or now - self.t0 >= self.interval)) or (final and self.lines):
                self.stream.write(text + "\n")
                self.lines += 1
                self._last_emit = now
                _OPEN.add(self)  # a run that shows lines is told how it ended
            if final:
                self._end()
        self.stream.flush()

    def _end(self) -> None:
        self.closed = True
        _OPEN.discard(self)

    def close(self, outcome: str | None = None) -> None:
        """End the line. With ``outcome`` (e.g. ``"interrupted"``) the last line says so,
        where the work stood and after how long; without, a line drawn in place is just
        ended."""
        if self.closed:
            return
        if outcome:
            where = f" at {self._where}" if self._where else ""
            text = f"  {self.label}: {outcome}{where} after {duration_text(self.elapsed)}"
            if self.tty:
                # the redraw also covers the ^C that the terminal echoed after the line
                self.stream.write("\r" + text.ljust(self.width + 2) + "\n")
            else:
                self.stream.write(text + "\n")
        elif self.tty and self.width:
            self.stream.write("\n")
        self.stream.flush()
        self._end()


def close_open_lines(outcome: str | None = None) -> None:
    """Close every progress line that has shown something and is not closed yet (see
    :meth:`Progress.close`)."""
    for line in list(_OPEN):
        line.close(outcome)


def progress_printer(quiet: bool, label: str = "simulating", duration: float | None = None,
                     stream=None) -> Progress | None:
    """The progress line of a run (``simulate``): None with ``quiet``, else a
    :class:`Progress` to call with the fraction done."""
    if quiet:
        return None
    return Progress(label, stream, duration=duration)


class LineInPlace:
    """The optimiser's progress: the current stage and IPOPT iteration on one line, redrawn
    in place (``tty=None``: only if the stream is a terminal; elsewhere a line every few
    seconds), and a newline at the end. Call it with the optimiser's progress lines
    (``"  stage 1: friction sign width ..."``, ``"  iter    3  objective ..."``)."""

    def __init__(self, stream=None, tty: bool | None = True, **kw):
        self.line = Progress("optimizing", stream, tty=tty, **kw)
        self.stage = ""

    @property
    def stream(self):
        """The text stream the progress lines go to."""
        return self.line.stream

    def __call__(self, line: str) -> None:
        words = line.split()
        if words and words[0] == "stage":  # "stage 1: ...": kept in front of its iterations
            self.stage = " ".join(words[:2]).rstrip(":")
            self.line.text(" ".join(words), force=True, where=self.stage)
        else:
            where = " ".join(words[:2]) if words[:1] == ["iter"] else None
            self.line.text(", ".join(filter(None, (self.stage, " ".join(words)))),
                           where=", ".join(filter(None, (self.stage, where))) or None)

    def close(self, outcome: str | None = None) -> None:
        """End the line in place, with ``outcome`` (e.g. ``done``) appended if given."""
        self.line.close(outcome)


# ---- signals ----------------------------------------------------------------------------------


class StopOnSignal(signals.StopOnSignal):
    """While active, SIGINT and SIGTERM ask the run to stop between steps (it then keeps
    its rows and ends as interrupted) instead of raising inside a write; a second signal
    raises KeyboardInterrupt at once (:class:`gaussopt.runtime.signals.StopOnSignal`). On
    exit, a progress line still open is closed (saying ``interrupted`` if a signal came:
    see :func:`close_open_lines`)."""

    def __exit__(self, *exc):
        super().__exit__(*exc)
        close_open_lines("interrupted" if self.flag or (exc and exc[0] is KeyboardInterrupt) else None)
        return False


class InterruptOnSigterm:
    """While active, SIGTERM raises KeyboardInterrupt as Ctrl-C does, so that a command
    that does not poll for a stop (report, animate) ends as interrupted, with no
    half-written file (the atomic writes remove their temporary files), instead of being
    killed. Once the command's complete result is in place
    (:func:`gaussopt.runtime.signals.result_in_place`) both signals are ignored."""

    def __init__(self):
        self._old = None

    @staticmethod
    def _handler(signum, frame):  # noqa: ARG004
        from ..runtime.signals import result_in_place

        if not result_in_place():  # once the complete result is in place, it is ignored
            raise KeyboardInterrupt

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._old = {sig: signal.signal(sig, self._handler) for sig in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc):
        import signal

        if self._old is not None:
            for sig, old in self._old.items():
                signal.signal(sig, old)
            self._old = None
        return False


# ---- problem names ----------------------------------------------------------------------------


def output_folder(out: str | None, name: str) -> Path:
    """The output folder of a command: ``--out`` as given, else ``runs/<folder>`` where the
    folder is the problem's ``name`` made one safe path component
    (:func:`gaussopt.problem.names.folder_name`): a name never writes outside ``runs/``."""
    from ..problem.names import folder_name

    return Path(out) if out else Path("runs") / folder_name(name)


def did_you_mean(name: str) -> str | None:
    """The shipped problem whose name is closest to a mistyped one (``seed_trun`` ->
    ``seed_turn``), or None: only for a bare name (no folder in it) that is not a file."""
    from pathlib import Path

    from ..problem import shipped_problems

    text = str(name)
    if not text or "/" in text or "\\" in text or Path(text).exists():
        return None
    stem = text[: -len(".yaml")] if text.endswith(".yaml") else text
    names = [p.stem for p in shipped_problems()]
    if stem in names:
        return None
    import difflib  # (only for a name not found: 12 ms of start-up)

    close = difflib.get_close_matches(stem, names, n=1, cutoff=0.6)
    return close[0] if close else None


def problem_message(message: str, names) -> str:
    """A problem error's one line, with "did you mean `seed_turn`?" added when it is about
    one of ``names`` (the command's problem arguments) not being found and a shipped
    problem's name is close to it."""
    for name in names:
        if name is None:
            continue
        hint = did_you_mean(str(name))
        if hint and message.startswith(f"{name}:") and message.endswith("got no such file"):
            return f"{message}; did you mean `{hint}`?"
    return message


def missing_folders(path: str | os.PathLike[str]) -> list[Path]:
    """``path`` and those of its parents that do not exist yet, deepest first: the folders
    that making ``path`` creates (for :func:`remove_empty_folders`)."""
    missing = []
    folder = Path(path).absolute()
    while not folder.exists() and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    return missing


def remove_empty_folders(folders: list[Path]) -> None:
    """Remove ``folders`` (deepest first, as :func:`missing_folders` lists them) while they
    are empty: a command refused after making its output folder leaves none behind."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:  # not empty, or gone: what is left is not ours to remove
            return


def example_epilog(*examples: tuple[str, str]) -> str:
    """A command's help epilog: its ``(command line, what it does)`` examples in two columns
    (for a parser with ``argparse.RawDescriptionHelpFormatter``)."""
    width = max(len(cmd) for cmd, _ in examples)
    return "examples:\n" + "\n".join(f"  {cmd.ljust(width)}  {what}" for cmd, what in examples)
