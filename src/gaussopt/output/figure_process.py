"""The figures of a run (``simulate``) or an optimisation (``optimize``) drawn by child
processes, beside the work.

matplotlib's import (about 0.3 to 0.45 s) and the drawing of the figures (0.1 to 0.3 s
each) used to come after the work, in the same process, and added most of a short run's
time again (and 1 s of a 2.2 s optimisation). A :class:`FigureProcess` is forked when a
command starts: it imports matplotlib and draws one small figure (fonts, the Agg canvas)
while the run steps and writes its tables (or IPOPT solves) on the other core. At the end
the command hands it what to draw
(:meth:`FigureProcess.draw`); it forks once more, and the two processes draw about half of
the work each, on the two cores that the run no longer uses. The figures are the ones of
:func:`gaussopt.output.plotting.figure_jobs` (a run's or an optimisation's), written
atomically as before, the same files.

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

import contextlib
import multiprocessing
import os
import pickle
import signal
import threading
from pathlib import Path
from typing import Any

from .files import threads_allowed

__all__ = ["FigureProcess", "figures_forked"]

FIGURE_COST = {
    "run": {"path.png": 1.0, "speeds.png": 1.3, "electrical.png": 2.7},
    "optimization": {"path.png": 2.3, "voltages.png": 1.3, "currents.png": 1.3},
}
"""What each figure of a kind costs to draw (others: 1), for sharing them out. Measured,
warm, in units of 0.1 s: a 60 s run's (20,000 rows) path 0.10 s, speeds 0.13 s, electrical
0.27 s (two axes, four lines, the voltages as steps); the figure eight's optimisation path
0.23 s (target, collocation and the replay's 20,001 points), voltages and currents 0.13 s."""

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

    def draw(self, kind: str, **inputs: Any) -> list[Path] | None:
        """Draw the figures of :func:`gaussopt.output.plotting.figure_jobs` (``kind``:
        ``run``, with ``columns`` and ``outdir``, or ``optimization``, with the arguments of
        :func:`gaussopt.output.plotting.plot_optimization`); return their paths, or None
        when the child could not do it (it died, or drawing raised something other than an
        OSError): the caller then draws them itself. An OSError of the child's (a file that
        cannot be written) is raised here."""
        try:
            self._conn.send((kind, inputs))
            answer = self._conn.recv()
        except (EOFError, OSError, BrokenPipeError):
            return None
        finally:
            self.close()
        status, value = answer
        if status == "ok":
            return [Path(p) for p in value]
        if status == "oserror":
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


@contextlib.contextmanager
def figures_forked(wanted: bool, given: "FigureProcess | None" = None):
    """``given``, else (when ``wanted``) a :meth:`FigureProcess.start`-ed one, or None; in
    every case closed and reaped when the block ends, however it ends."""
    figures = given if given is not None or not wanted else FigureProcess.start()
    try:
        yield figures
    finally:
        if figures is not None:
            figures.close()


def _serve(conn: Any, parents_end: Any) -> None:
    """The child: import and warm matplotlib, wait for one set of figures, draw it (with a
    forked helper drawing about half of it), answer, exit."""
    parents_end.close()  # so that the parent's exit ends our recv
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    from . import plotting

    plotting.warm_up()
    try:
        kind, inputs = conn.recv()
    except (EOFError, OSError):
        return
    try:
        jobs = plotting.figure_jobs(kind, **inputs)
        conn.send(("ok", [str(p) for p in _draw_in_two(jobs, FIGURE_COST.get(kind, {}))]))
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


def _draw_in_two(jobs: list[tuple[Path, Any]], cost: dict[str, float]) -> list[Path]:
    """Write the figures of ``jobs`` ((file, call) pairs), shared with a forked helper
    (:func:`_shares`, by ``cost``: file name -> cost); their paths in the jobs' order.
    The helper's error, if any, comes back through a pipe and is raised here (after the helper is reaped)."""
    ours, theirs = _shares(jobs, cost)
    if not theirs:
        for _, write in ours:
            write()
        return [path for path, _ in jobs]
    rd, wr = os.pipe()
    pid = os.fork()
    if pid == 0:  # the helper: its share, its error if any, then exit at once
        os.close(rd)
        report = b""
        try:
            for _, write in theirs:
                write()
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
        for _, write in ours:
            write()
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


def _shares(jobs: list[tuple[Path, Any]], cost: dict[str, float]) -> tuple[list, list]:
    """The jobs split in two of about equal cost (heaviest first, each to the lighter
    share; a figure not in ``cost`` costs 1): (ours, the helper's)."""
    shares: tuple[list, list] = ([], [])
    load = [0.0, 0.0]
    for job in sorted(jobs, key=lambda j: -cost.get(j[0].name, 1.0)):
        k = 0 if load[0] <= load[1] else 1
        shares[k].append(job)
        load[k] += cost.get(job[0].name, 1.0)
    return shares
