"""One simulation run from a problem to its output folder, streamed.

Rows go to ``trajectory.csv`` and ``reactions.csv`` in blocks as they are computed (memory
stays flat however long the run), each file written to a temporary name and renamed when
it is complete. A run that fails or is interrupted keeps the rows computed so far: its
files are finished, and ``summary.json`` says ``"complete": false`` with the status.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable


from ..problem.specs import Problem
from .result import RunWriter, SimulationResult
from .simulator import make_simulator


@dataclass
class RunOutcome:
    """What :func:`run_problem` did."""

    result: SimulationResult
    """The run's status and events; its arrays are the last block of rows."""
    summary: dict
    out: Path
    files: list[Path] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.result.success


def run_problem(
    problem: Problem,
    out: Path,
    plots: bool = True,
    progress: Callable[[float], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    seed: int | None = None,
    block_rows: int = 8192,
) -> RunOutcome:
    """Simulate ``problem`` (with its disturbances from ``seed``) and write its outputs.

    Parameters
    ----------
    out : Path
        Output folder (created).
    should_stop : callable, optional
        Polled at every step; when it returns True the run stops as interrupted.
    """
    t0 = time.perf_counter()
    sim, change = make_simulator(problem, seed)
    setup_s = time.perf_counter() - t0
    steps = int(math.ceil(problem.simulation.duration / problem.simulation.dt - 1e-9))
    used_seed = seed if seed is not None else (problem.seed if problem.seed is not None else 0)
    writer = RunWriter(problem, sim, out, used_seed, steps, plots=plots)
    try:
        result = sim.run(
            problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
            name=problem.name, progress=progress, load_change=change, on_block=writer.add,
            block_rows=block_rows, should_stop=should_stop,
        )
    except BaseException:
        writer.discard()
        raise
    info, files = writer.finish(result, setup_s)
    return RunOutcome(result=result, summary=info, out=Path(out), files=files)
