"""One simulation run from a problem to its output folder, streamed.

Rows go to the ``trajectory`` and ``reactions`` tables (CSV or Parquet) in blocks as they
are computed (memory stays flat however long the run), each file written to a temporary
name and renamed when it is complete. A run that fails or is interrupted keeps the rows
computed so far: its files are finished, and ``summary.json`` says ``"complete": false``
with the status. A run whose tables cannot be written (a full disk) stops, removes them and
says so in ``summary.json``.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..output.figure_process import figures_forked
from ..output.tables import import_writers, threads_allowed
from ..problem.specs import Problem
from .result import RunWriter, SimulationResult, output_settings
from .simulator import make_simulator


@dataclass
class RunOutcome:
    """What :func:`run_problem` did."""

    result: SimulationResult
    """The run's status and events; its arrays are the last block of rows."""
    summary: dict
    """``summary.json``: its ``status`` is the run's (``failed`` also when the outputs
    could not be written)."""
    out: Path
    files: list[Path] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return bool(self.summary.get("success", self.result.success))

    @property
    def status(self) -> str:
        return str(self.summary.get("status", self.result.status))


class SignalsDeferred:
    """While active (in the main thread), SIGINT and SIGTERM only count: the run polls
    :meth:`__call__` between steps and stops, and the files being written are finished.
    No ``KeyboardInterrupt`` is raised in the middle of a write, so a run folder always
    gets its summary, whenever the signal lands (during the stepping, the reactions, the
    tables, the figures or the summary itself). The previous handlers are restored on
    exit."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self.count = 0
        """Signals received."""
        self._old: dict = {}

    def __call__(self) -> bool:
        return self.count > 0

    def _handler(self, signum, frame):  # noqa: ARG002
        self.count += 1

    def __enter__(self) -> "SignalsDeferred":
        if self.enabled and threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.getsignal(sig)
                signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc) -> bool:
        for sig, old in self._old.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        self._old.clear()
        return False


def run_problem(
    problem: Problem,
    out: Path,
    plots: bool = True,
    progress: Callable[[float], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    seed: int | None = None,
    block_rows: int = 8192,
    fmt: str | None = None,
    every: int | None = None,
    catch_signals: bool = True,
    figures: Any = None,
) -> RunOutcome:
    """Simulate ``problem`` (with its disturbances from ``seed``) and write its outputs.

    Parameters
    ----------
    out : Path
        Output folder (created).
    should_stop : callable, optional
        Polled at every step; when it returns True the run stops as interrupted.
    fmt : str, optional
        Table format, ``csv`` or ``parquet`` (default: the problem's ``output.format``,
        else csv).
    every : int, optional
        Keep every K-th row (and the last) in the tables (default: the problem's
        ``output.every``, else 1). The peaks, the drift and the energy balance in
        ``summary.json`` are taken from every step.
    catch_signals : bool, optional
        In the main thread, take SIGINT and SIGTERM for the duration of the run
        (:class:`SignalsDeferred`): they stop it as interrupted, with its files finished.
    figures : gaussopt.output.figure_process.FigureProcess, optional
        The process that draws the figures (started early by the caller, so that it has
        imported matplotlib by the run's end); by default one is started here, or, where
        that is not possible, the figures are drawn in this process.
    """
    fmt, every = output_settings(problem, fmt, every)
    # started before the thread below (a fork wants one thread); reaped whatever happens
    with figures_forked(plots, figures) as figures:
        if threads_allowed():  # pyarrow is imported while the model is built
            threading.Thread(target=import_writers, args=(fmt,), name="import-pyarrow", daemon=True).start()
        with SignalsDeferred(catch_signals) as signals:
            def asked() -> bool:
                return signals() or (should_stop is not None and bool(should_stop()))

            t0 = time.perf_counter()
            sim, change = make_simulator(problem, seed)
            setup_s = time.perf_counter() - t0
            steps = int(math.ceil(problem.simulation.duration / problem.simulation.dt - 1e-9))
            used_seed = seed if seed is not None else (problem.seed if problem.seed is not None else 0)
            writer = RunWriter(problem, sim, out, used_seed, steps, plots=plots, fmt=fmt, every=every,
                               background=True, figures=figures)

            def stop() -> bool:
                return writer.error is not None or asked()

            try:
                result = sim.run(
                    problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
                    name=problem.name, progress=progress, load_change=change, on_block=writer.add,
                    block_rows=block_rows, should_stop=stop,
                    # the tables keep every K-th row: the other rows' reactions are not needed
                    # (load spectra count every row's)
                    rows_every=every if every > 1 and problem.spectra is None else 0,
                )
            except BaseException:
                writer.discard()
                raise
            if writer.error is not None and result.status == "interrupted" and not asked():
                # stopped by its own table's write failure (a full disk), not by a signal
                result.success, result.status, result.message = False, "failed", str(writer.error)
            info, files = writer.finish(result, setup_s, stopped=asked)
    return RunOutcome(result=result, summary=info, out=Path(out), files=files)
