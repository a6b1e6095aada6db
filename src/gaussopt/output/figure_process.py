"""The figures of a run (``simulate``), an ensemble (``simulate --runs``) or an
optimisation (``optimize``) drawn by child processes, beside the work.

matplotlib's import (about 0.3 to 0.45 s) and the drawing of the figures (0.1 to 0.3 s
each) would add most of a short run's time again (and 1 s of a 2.2 s optimisation) if they
came after the work in the same process. A :class:`FigureProcess` is forked when a
command starts: it imports matplotlib and draws one small figure (fonts, the Agg canvas)
while the run steps and writes its tables (or IPOPT solves) on the other core. When the rows
are complete the command hands it what to draw (:meth:`FigureProcess.submit`) and closes its
tables meanwhile; the figure process forks helpers, and each draws about a third of the work
(:data:`WAYS`; one figure each for a run), then the command collects the answer
(:meth:`FigureProcess.collect`). The figures are the ones of
:func:`gaussopt.output.figures.jobs.figure_jobs` (a run's, an optimisation's or an
ensemble's), written atomically: the same files as drawn in the command's own process.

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
import os
import pickle
import signal
import threading
from pathlib import Path
from typing import Any

from .tables import threads_allowed

__all__ = ["FigureProcess", "figures_forked"]

FIGURE_COST = {
    "run": {"path.png": 1.0, "speeds.png": 1.15, "electrical.png": 1.45},
    "optimization": {"path.png": 2.3, "voltages.png": 1.3, "currents.png": 1.3},
    "ensemble": {"ensemble_bands.png": 2.4, "ensemble_loads.png": 2.4, "ensemble_peaks.png": 2.2,
                 "spectra_exceedance.png": 5.0, "spectra_del.png": 5.0},
}
"""What each figure of a kind costs to draw (others: 1), for sharing them out. Measured,
warm, in units of 0.1 s: a 60 s run's (20,000 rows) path 0.10 s, speeds 0.115 s, electrical
0.145 s (two axes, four lines, the voltages as steps); the figure eight's optimisation path
0.23 s (target, collocation and the replay's 20,001 points), voltages and currents 0.13 s;
an ensemble's bands, loads (four panels each) and peaks (six) 0.22 to 0.24 s each, its
pooled spectra's exceedance and DELs (a panel per reaction, seven by default) 0.5 s each."""

WAYS = 3
"""Processes that draw a set of figures: the figure process and two forked helpers. A run's
three figures are then drawn at once, one each: on two cores that is their total CPU time
over two (about 0.2 s for a 60 s run) rather than the larger of two shares (0.26 s), and the
command meanwhile closes its tables."""

JOIN_S = 5.0
"""How long :meth:`FigureProcess.close` waits for a child before it terminates it [s]."""


class FigureProcess:
    """A forked process that imports matplotlib at once and draws a run's figures on
    request (see the module docstring). Make it with :meth:`start`."""

    def __init__(self, process: Any, conn: Any):
        self._process = process
        self._conn = conn
        self._pending = False

    @classmethod
    def start(cls) -> "FigureProcess | None":
        """Fork the process, or None where that is not safe (then draw in the process)."""
        import multiprocessing  # (only where figures are drawn: 9 ms of start-up)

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

    def submit(self, kind: str, **inputs: Any) -> bool:
        """Hand over what to draw (see :meth:`draw`) and return at once, so that the
        figures are drawn while this process goes on (closing its tables); the answer is
        :meth:`collect`-ed. False if the child is gone (then draw in the process)."""
        if self._pending:
            raise RuntimeError("FigureProcess.submit: the figures were handed over already")
        try:
            self._conn.send((kind, inputs))
        except (EOFError, OSError, BrokenPipeError):
            self.close()
            return False
        self._pending = True
        return True

    def collect(self) -> list[Path] | None:
        """The answer to :meth:`submit`: the figures' paths, or None when the child could
        not draw them (it died, or drawing raised something other than an OSError): the
        caller then draws them itself. An OSError of the child's (a file that cannot be
        written) is raised here. The child is reaped."""
        if not self._pending:
            return None
        self._pending = False
        try:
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

    def draw(self, kind: str, **inputs: Any) -> list[Path] | None:
        """Draw the figures of :func:`gaussopt.output.figures.jobs.figure_jobs` (``kind``:
        ``run``, with ``columns`` and ``outdir``; ``optimization`` or ``ensemble``, with
        the arguments of :func:`gaussopt.output.figures.optimization.plot_optimization` or
        :func:`gaussopt.output.figures.ensemble.plot_ensemble`) and wait for them: :meth:`submit`,
        then :meth:`collect`; if they were submitted already, :meth:`collect` only (the
        same figures: ``inputs`` are not sent again)."""
        if not self._pending and not self.submit(kind, **inputs):
            return None
        return self.collect()

    @property
    def pending(self) -> bool:
        """Whether figures were handed over and their answer not yet collected."""
        return self._pending

    def close(self) -> None:
        """End the child (if it still runs) and reap it. Figures handed over and not
        collected are waited for first (at most :data:`JOIN_S`), so that no figure is left
        half-written; collect them to know which were written."""
        if self._pending:
            self._pending = False
            try:
                if self._conn.poll(JOIN_S):
                    self._conn.recv()
            except (EOFError, OSError):
                pass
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
    from .figures.common import warm_up
    from .figures.jobs import figure_jobs

    warm_up()
    try:
        kind, inputs = conn.recv()
    except (EOFError, OSError):
        return
    try:
        jobs = figure_jobs(kind, **inputs)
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
    """Write the figures of ``jobs`` ((file, call) pairs), shared with forked helpers
    (:func:`_shares`, by ``cost``: file name -> cost; :data:`WAYS` processes in all, one
    figure each for a run's three): their paths in the jobs' order. A helper's error, if
    any, comes back through a pipe and is raised here (after every helper is reaped)."""
    ours, *theirs = _shares(jobs, cost, WAYS)
    helpers = []
    for share in theirs:
        if not share:
            continue
        rd, wr = os.pipe()
        pid = os.fork()
        if pid == 0:  # a helper: its share, its error if any, then exit at once
            os.close(rd)
            for other_rd, _ in helpers:
                os.close(other_rd)
            report = b""
            try:
                for _, write in share:
                    write()
            except OSError as err:
                report = pickle.dumps(("oserror", _portable(err)))
            except BaseException as exc:  # noqa: BLE001
                report = pickle.dumps(("error", f"{type(exc).__name__}: {exc}"))
            with os.fdopen(wr, "wb") as fh:
                fh.write(report)
            os._exit(0)
        os.close(wr)
        helpers.append((rd, pid))
    errors: list[BaseException] = []
    try:
        for _, write in ours:
            write()
    except BaseException as exc:  # noqa: BLE001 - reap the helpers first
        errors.append(exc)
    for rd, pid in helpers:
        with os.fdopen(rd, "rb") as fh:
            report = fh.read()
        os.waitpid(pid, 0)
        if report:
            kind, value = pickle.loads(report)
            errors.append(value if kind == "oserror" else RuntimeError(value))
    if errors:
        raise errors[0]
    return [path for path, _ in jobs]


def _shares(jobs: list[tuple[Path, Any]], cost: dict[str, float], ways: int = 2) -> tuple[list, ...]:
    """The jobs split in ``ways`` shares of about equal cost (heaviest first, each to the
    lightest share so far; a figure not in ``cost`` costs 1): (ours, the helpers'...)."""
    shares: tuple[list, ...] = tuple([] for _ in range(ways))
    load = [0.0] * ways
    for job in sorted(jobs, key=lambda j: -cost.get(j[0].name, 1.0)):
        k = load.index(min(load))
        shares[k].append(job)
        load[k] += cost.get(job[0].name, 1.0)
    return shares
