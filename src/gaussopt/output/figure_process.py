"""A run's figures drawn by child processes, beside the run.

matplotlib's import (about 0.3 to 0.45 s) and the drawing of a run's figures (about 0.1 s
each) used to come after the run, in the same process, and added most of a short run's
time again. A :class:`FigureProcess` is forked when a command starts: it imports
matplotlib and draws one small figure (fonts, the Agg canvas) while the run steps and
writes its tables on the other core. At the end the run hands it the rows to draw
(:meth:`FigureProcess.draw`); it forks once more, and the two processes draw about half of
the work each, on the two cores that the run no longer uses. The figures are the ones of
:func:`gaussopt.output.plotting.run_figures`, written atomically as before, the same
files.

Where a fork is not safe or not possible (no ``fork`` start method, other threads running
in the process, an address space limited with ``ulimit -v``), :meth:`FigureProcess.start`
returns None and the caller draws in its own process. A child that dies, or a drawing
error other than a file's, is answered by drawing in the process itself; a file that
cannot be written comes back as the :class:`OSError` it was in the child.

The children ignore SIGINT (Ctrl-C reaches the whole process group: the run itself
decides what to do with it) and die with SIGTERM; :meth:`FigureProcess.close` ends and
reaps them, and so does the interpreter's exit (they are daemons).
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .files import threads_allowed

__all__ = ["FigureProcess"]

HELPER_FIGURES = ("electrical.png", "slip.png")
"""The figures the forked helper draws; the child draws the others. Measured on a 60 s run
(20,000 rows): path 0.10 s, speeds 0.13 s, electrical 0.27 s (two axes, four lines, the
voltages as steps), so the two halves take about as long."""

JOIN_S = 5.0
"""How long :meth:`FigureProcess.close` waits for a child before it terminates it [s]."""


class FigureProcess:
    """A forked process that imports matplotlib at once and draws a run's figures on
    request (see the module docstring). Make it with :meth:`start`."""

    def __init__(self, process: Any, conn: Any):
        self._process = process
        self._conn = conn

    @classmethod
    def start(cls) -> "FigureProcess | None":
        """Fork the process, or None where that is not safe (then draw in the process)."""
        if "fork" not in multiprocessing.get_all_start_methods():
            return None
        if threading.active_count() > 1 or not threads_allowed():
            return None
        ctx = multiprocessing.get_context("fork")
        ours, theirs = ctx.Pipe()
        process = ctx.Process(target=_serve, args=(theirs, ours), name="gaussopt-figures", daemon=True)
        try:
            process.start()
        except OSError:  # no more processes, no memory for the fork
            ours.close()
            theirs.close()
            return None
        theirs.close()
        return cls(process, ours)

    def draw(self, columns: Mapping[str, Any], outdir: str | os.PathLike[str]) -> list[Path] | None:
        """Draw the figures of ``columns`` into ``outdir``; return their paths, or None when
        the child could not do it (it died, or drawing raised something other than an
        OSError): the caller then draws them itself. An OSError of the child's (a file that
        cannot be written) is raised here."""
        try:
            self._conn.send((dict(columns), str(outdir)))
            answer = self._conn.recv()
        except (EOFError, OSError, BrokenPipeError):
            return None
        finally:
            self.close()
        kind, value = answer
        if kind == "ok":
            return [Path(p) for p in value]
        if kind == "oserror":
            raise value
        return None

    def close(self) -> None:
        """End the child (if it still runs) and reap it."""
        try:
            self._conn.close()
        except OSError:
            pass
        process = self._process
        if process is None:
            return
        self._process = None
        process.join(JOIN_S)
        if process.is_alive():
            process.terminate()
            process.join()


def _serve(conn: Any, parents_end: Any) -> None:
    """The child: import and warm matplotlib, wait for one job, draw it (with a forked
    helper drawing half of it), answer, exit."""
    parents_end.close()  # so that the parent's exit ends our recv
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    from . import plotting

    plotting.warm_up()
    try:
        columns, outdir = conn.recv()
    except (EOFError, OSError):
        return
    try:
        conn.send(("ok", [str(p) for p in _draw_in_two(plotting, columns, Path(outdir))]))
    except OSError as err:
        conn.send(("oserror", _portable(err)))
    except Exception as exc:  # noqa: BLE001 - the parent draws them itself
        conn.send(("error", f"{type(exc).__name__}: {exc}"))


def _portable(err: OSError) -> OSError:
    """``err`` if it survives pickling (an OutputError keeps its message and attributes),
    else a plain OSError with its errno, text and file."""
    try:
        pickle.loads(pickle.dumps(err))
        return err
    except Exception:  # noqa: BLE001
        return OSError(err.errno, str(err), err.filename)


def _draw_in_two(plotting: Any, columns: Mapping[str, Any], outdir: Path) -> list[Path]:
    """The run's figures, those of :data:`HELPER_FIGURES` drawn by a forked helper; their paths in
    :func:`gaussopt.output.plotting.run_figures` order. The helper's error, if any, comes
    back through a pipe and is raised here (after the helper is reaped)."""
    jobs = plotting.run_figures(columns, outdir)
    theirs = [job for job in jobs if job[0].name in HELPER_FIGURES]
    ours = [job for job in jobs if job[0].name not in HELPER_FIGURES]
    if not theirs or not ours:
        for path, draw in jobs:
            draw(columns, path)
        return [path for path, _ in jobs]
    rd, wr = os.pipe()
    pid = os.fork()
    if pid == 0:  # the helper: its half, its error if any, then exit at once
        os.close(rd)
        report = b""
        try:
            for path, draw in theirs:
                draw(columns, path)
        except OSError as err:
            report = pickle.dumps(("oserror", _portable(err)))
        except BaseException as exc:  # noqa: BLE001
            report = pickle.dumps(("error", f"{type(exc).__name__}: {exc}"))
        with os.fdopen(wr, "wb") as fh:
            fh.write(report)
        os._exit(0)
    os.close(wr)
    errors: list[BaseException] = []
    try:
        for path, draw in ours:
            draw(columns, path)
    except BaseException as exc:  # noqa: BLE001 - reap the helper first
        errors.append(exc)
    with os.fdopen(rd, "rb") as fh:
        report = fh.read()
    os.waitpid(pid, 0)
    if report and not errors:
        kind, value = pickle.loads(report)
        errors.append(value if kind == "oserror" else RuntimeError(value))
    if errors:
        raise errors[0]
    return [path for path, _ in jobs]
