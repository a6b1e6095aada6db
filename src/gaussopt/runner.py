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

import numpy as np

from .io import CsvStream, write_json
from .problem import Problem
from .reactions import energy_balance, reaction_columns
from .simulate import SimulationResult, constraint_drift, make_simulator, summary

PLOT_ROWS = 20000
"""At most this many rows (evenly subsampled) are kept for the plots."""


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


class _Keeper:
    """Every k-th row of a stream of blocks (and the last one), for plots and summaries."""

    def __init__(self, every: int):
        self.every = max(every, 1)
        self.parts: dict[str, list[np.ndarray]] = {}
        self.first: dict[str, float] | None = None
        self.last: dict[str, float] | None = None
        self.seen = 0

    def add(self, columns: dict[str, np.ndarray]) -> None:
        n = len(columns["t"])
        if n == 0:
            return
        idx = np.flatnonzero((self.seen + np.arange(n)) % self.every == 0)
        for k, v in columns.items():
            self.parts.setdefault(k, []).append(np.asarray(v)[idx])
        if self.first is None:
            self.first = {k: float(v[0]) for k, v in columns.items()}
        self.last = {k: float(v[-1]) for k, v in columns.items()}
        self.seen += n

    def columns(self) -> dict[str, np.ndarray]:
        out = {k: np.concatenate(v) for k, v in self.parts.items()}
        if self.last is not None and len(out.get("t", [])) and out["t"][-1] != self.last["t"]:
            out = {k: np.append(v, self.last[k]) for k, v in out.items()}
        return out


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
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    sim, change = make_simulator(problem, seed)
    setup_s = time.perf_counter() - t0
    steps = int(math.ceil(problem.simulation.duration / problem.simulation.dt - 1e-9))
    traj = CsvStream(out / "trajectory.csv")
    reac = CsvStream(out / "reactions.csv")
    keep_t = _Keeper(math.ceil((steps + 1) / PLOT_ROWS))
    keep_r = _Keeper(math.ceil((steps + 1) / PLOT_ROWS))
    drift = [0.0]
    reaction_s = [0.0]

    def on_block(block: SimulationResult) -> None:
        cols = block.columns()
        traj.append(cols)
        t1 = time.perf_counter()
        rc = reaction_columns(sim, block)
        reaction_s[0] += time.perf_counter() - t1
        reac.append(rc)
        keep_t.add(cols)
        keep_r.add(rc)
        drift[0] = max(drift[0], constraint_drift(sim, block))

    try:
        result = sim.run(
            problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
            name=problem.name, progress=progress, load_change=change, on_block=on_block,
            block_rows=block_rows, should_stop=should_stop,
        )
    except BaseException:
        traj.discard()
        reac.discard()
        raise
    files = [traj.close(), reac.close()]
    info = summary(problem, result, sim)
    info["seed"] = seed if seed is not None else (problem.seed if problem.seed is not None else 0)
    info["steps"] = result.steps
    info["t_end"] = keep_t.last["t"] if keep_t.last else 0.0
    if keep_t.last:
        info["final_state"] = {k: keep_t.last[k] for k in ("t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2")}
    info["max_constraint_residual"] = drift[0]
    if keep_r.first is not None and keep_r.last is not None and result.rows_total > 1:
        ends = {k: np.array([keep_r.first[k], keep_r.last[k]]) for k in keep_r.first}
        info["energy_balance"] = energy_balance(ends, result.load_energy)
    else:
        info["energy_balance"] = {}
    info["timings_s"] = {"setup": setup_s, "stepping": result.wall_time_s - reaction_s[0], "reactions": reaction_s[0]}
    if plots and result.rows_total > 1:
        t1 = time.perf_counter()
        from . import plotting

        files += plotting.plot_run(keep_t.columns(), out)
        info["timings_s"]["plots"] = time.perf_counter() - t1
    files.append(write_json(out / "summary.json", info))
    return RunOutcome(result=result, summary=info, out=out, files=files)
