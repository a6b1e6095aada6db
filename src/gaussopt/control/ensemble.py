"""Closed-loop runs over many seeded disturbance realisations, the open loop beside each.

Realisation k of an ensemble with seed S is the seed :func:`gaussopt.simulation.jobs.
realisation_seed` (S, k), as for ``gaussopt simulate --runs``: its road, payload and state
noise depend on (S, k) alone, not on the number of workers or the order in which the runs
finish. The plan is made once (or read) and sent to the workers with the problem; each
worker process builds the controller once (:class:`gaussopt.control.closed_loop.Tracker`)
and runs its realisations with the statistics only (no rows kept).

The runs go to the worker processes of :class:`gaussopt.runtime.pool.ProcessPool` (or run here
with one worker). SIGINT and SIGTERM in the parent stop the ensemble: the workers ignore the
signals themselves and are told through the pool's event
(:func:`gaussopt.runtime.pool.stop_requested`), so that their current runs end as
``interrupted`` with what they computed; the runs not started are left out, the workers are
joined and the outputs say ``"complete": false``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..model.cache import process_cache
from ..output.json_file import write_json
from ..output.tables import write_rows
from ..problem.specs import ControlSpec, Problem
from ..runtime.memory import available_cpus
from ..runtime.pool import ProcessPool, stop_requested
from ..runtime.tasks import Batcher, SetupError, Stopped, run_in_process
from ..simulation.jobs import realisation_seed
from ..simulation.reduction import distribution
from .closed_loop import Tracker
from .plan import NominalModel, Plan

RUN_COLUMNS = (
    "run", "seed", "success", "status", "rms_m", "max_m", "final_m", "open_loop_rms_m",
    "open_loop_max_m", "open_loop_final_m", "solve_mean_s", "solve_p95_s", "solve_max_s",
    "deadline_misses", "failed_solves", "wall_time_s",
)
"""Columns of ``runs.csv``: the closed loop's rms, max and final tracking error [m], the open
loop's, the controller's solve times [s] and deadline misses, the run's wall time [s]."""

STAT_KEYS = ("rms_m", "max_m", "final_m", "open_loop_rms_m", "open_loop_max_m", "open_loop_final_m",
             "solve_p95_s", "solve_max_s")
"""The per-run quantities whose distributions ``ensemble.json`` gives."""


class TrackEnsembleError(SetupError, ValueError):
    """Bad ensemble arguments (one line); ``argument`` names the parameter of
    :func:`run_track_ensemble` at fault."""


@dataclass
class TrackOutcome:
    """What one realisation sends back."""

    index: int
    seed: int
    success: bool
    status: str
    message: str = ""
    values: dict[str, float] = field(default_factory=dict)
    """The numeric columns of :data:`RUN_COLUMNS` (errors, solve times, counts)."""
    wall_time_s: float = 0.0


# ---- in the worker -------------------------------------------------------------------------

_WORKER: dict[str, Any] = process_cache("control.ensemble.worker")
"""What a worker's runs share: the problem, the plan, the control section, the solver, the
stop poll and (once built) the tracker."""


def _init_worker(problem: Problem, plan: Plan, control: ControlSpec | None, solver: str | None) -> None:
    """Worker set-up: keep what the runs need (the tracker is built on the first run, once
    per process); the runs poll the pool's stop event."""
    _WORKER.clear()
    _WORKER.update(problem=problem, plan=plan, control=control, solver=solver, stop=stop_requested)


def _tracker() -> Tracker:
    if "tracker" not in _WORKER:
        w = _WORKER
        _WORKER["tracker"] = Tracker(w["problem"], plan=w["plan"], control=w["control"], solver=w["solver"])
    return _WORKER["tracker"]


def run_track_realisation(index: int, seed: int) -> TrackOutcome:
    """One realisation with the worker's tracker, reduced to a :class:`TrackOutcome`. Never
    raises for a failed run: it is reported in the outcome."""
    wall0 = time.perf_counter()
    out = TrackOutcome(index=index, seed=seed, success=False, status="error")
    try:
        tracker = _tracker()
        res = tracker.run(seed, keep=False, should_stop=_WORKER.get("stop"))
        times, misses = res.log.solve_times(tracker.control.period)
        failed, _ = res.log.failures()
        out.success = res.success and res.open_status == "completed"
        out.status = res.status if res.status != "completed" else res.open_status
        out.message = res.message or res.open_message
        out.values = {
            "rms_m": res.closed.rms, "max_m": res.closed.max, "final_m": res.closed.final,
            "open_loop_rms_m": res.open.rms, "open_loop_max_m": res.open.max, "open_loop_final_m": res.open.final,
            "solve_mean_s": times["mean"], "solve_p95_s": times["p95"], "solve_max_s": times["max"],
            "deadline_misses": misses, "failed_solves": failed,
        }
    except Exception as exc:  # noqa: BLE001 - one broken run must not end the ensemble
        out.success, out.status = False, "error"
        out.message = f"{type(exc).__name__}: {exc}".splitlines()[0]
    out.wall_time_s = time.perf_counter() - wall0
    return out


@dataclass(frozen=True)
class TrackBatch:
    """Consecutive realisations sent to a worker in one message."""

    runs: tuple[tuple[int, int], ...]
    """(index, seed) of each run."""

    @property
    def items(self) -> tuple[tuple[int, int], ...]:
        """The batch's items (:class:`gaussopt.runtime.tasks.Batcher`): its runs."""
        return self.runs


def run_track_batch(batch: TrackBatch) -> list[TrackOutcome]:
    """:func:`run_track_realisation` of each run of a batch, in order (what a worker does)."""
    return [run_track_realisation(k, s) for k, s in batch.runs]


def _run_here(batch: TrackBatch, should_stop: Callable[[], bool]) -> Iterator[TrackOutcome]:  # noqa: ARG001
    """The runs of a batch in this process (they poll the stop of :func:`_init_local`)."""
    for k, s in batch.runs:
        yield run_track_realisation(k, s)


def _lost(run: tuple[int, int], message: str) -> TrackOutcome:
    return TrackOutcome(index=run[0], seed=run[1], success=False, status="error", message=message)


# ---- the ensemble ---------------------------------------------------------------------------


@dataclass
class TrackEnsemble:
    """The outcome of :func:`run_track_ensemble`, runs in index order."""

    name: str
    source: str
    controller: str
    solver: str | None
    seed: int
    workers: int
    runs: list[TrackOutcome]
    requested: int
    wall_time_s: float = 0.0
    interrupted: bool = False
    plan_info: dict[str, Any] = field(default_factory=dict)
    status: str = "completed"
    """``completed``, ``interrupted`` (a signal, or ``should_stop``) or ``workers_failed``
    (the worker processes kept dying)."""

    @property
    def complete(self) -> bool:
        return not self.interrupted and len(self.runs) == self.requested and all(
            r.status != "interrupted" for r in self.runs)

    @property
    def succeeded(self) -> list[TrackOutcome]:
        return [r for r in self.runs if r.success]

    def column(self, key: str, ok_only: bool = True) -> np.ndarray:
        """One value per run: with ``ok_only``, of the runs that ran to their end (the
        succeeded and the diverged ones)."""
        rows = [r for r in self.runs if r.success or r.status == "diverged"] if ok_only else self.runs
        return np.array([r.values.get(key, math.nan) for r in rows], dtype=float)

    def summary(self) -> dict[str, Any]:
        """The content of ``ensemble.json``."""
        rms, open_rms = self.column("rms_m"), self.column("open_loop_rms_m")
        ratio = open_rms / np.where(rms > 0, rms, math.nan)
        return {
            "kind": "track_ensemble",
            "name": self.name,
            "source": self.source,
            "controller": self.controller,
            "solver": self.solver,
            "runs": len(self.runs),
            "requested": self.requested,
            "complete": self.complete,
            "seed": self.seed,
            "realisation_seeds": "run k uses numpy.random.SeedSequence(seed, spawn_key=(k,)).generate_state(1)[0]",
            "workers": self.workers,
            "succeeded": len(self.succeeded),
            "failed": len(self.runs) - len(self.succeeded),
            "diverged": sum(r.status == "diverged" for r in self.runs),
            "failed_runs": [{"run": r.index, "seed": r.seed, "status": r.status, "message": r.message}
                            for r in self.runs if not r.success],
            "wall_time_s": self.wall_time_s,
            "runs_per_s": len(self.runs) / self.wall_time_s if self.wall_time_s > 0 else None,
            "distributions": {k: distribution(self.column(k)) for k in STAT_KEYS},
            "improvement_rms": distribution(ratio),
            "deadline_misses": int(np.nansum(self.column("deadline_misses"))),
            "failed_solves": int(np.nansum(self.column("failed_solves"))),
            "plan": self.plan_info,
        }

    def rows(self) -> Iterator[list[Any]]:
        """The rows of ``runs.csv``, cells in the order of :data:`RUN_COLUMNS`."""
        for r in self.runs:
            vals = {"run": r.index, "seed": r.seed, "success": r.success, "status": r.status,
                    "wall_time_s": r.wall_time_s}
            row = []
            for k in RUN_COLUMNS:
                v = vals[k] if k in vals else r.values.get(k, math.nan)
                if k in ("deadline_misses", "failed_solves") and isinstance(v, float) and math.isfinite(v):
                    v = int(v)
                row.append(v)
            yield row

    def write(self, outdir: str | Path, plots: bool = True) -> list[Path]:
        """``runs.csv``, (with ``plots``) ``ensemble_errors.png`` and ``ensemble.json``, last."""
        out = Path(outdir)
        paths = [write_rows(out / "runs.csv", RUN_COLUMNS, self.rows())]
        if plots and self.column("rms_m").size:
            from ..output.figures.tracking import plot_track_ensemble  # matplotlib only when plotting

            paths.append(plot_track_ensemble(
                {k: self.column(k) for k in ("rms_m", "max_m", "open_loop_rms_m", "open_loop_max_m")},
                out / "ensemble_errors.png", title=self.name, controller=self.controller))
        paths.append(write_json(out / "ensemble.json", self.summary()))  # last: it says what is complete
        return paths


def check_track_arguments(runs: int, seed: int, workers: int) -> None:
    """Raise :class:`TrackEnsembleError` (``argument`` names the parameter) for arguments of
    :func:`run_track_ensemble` that cannot be right."""
    if runs < 1:
        raise TrackEnsembleError(f"expected a positive integer, got {runs}", "runs")
    if seed < 0:
        raise TrackEnsembleError(f"expected a non-negative integer, got {seed}", "seed")
    if workers < 1:
        raise TrackEnsembleError(f"expected a positive integer, got {workers}", "workers")


def run_track_ensemble(problem: Problem, plan: Plan, runs: int, seed: int | None = None,
                       workers: int | None = None, control: ControlSpec | None = None,
                       solver: str | None = None, should_stop: Callable[[], bool] | None = None,
                       progress: Callable[[int, int], None] | None = None,
                       nominal: NominalModel | None = None) -> TrackEnsemble:
    """Run ``runs`` realisations of the closed loop (and open loop) of ``problem``.

    Parameters
    ----------
    problem, plan : the problem and its plan (made once by the caller).
    runs : N >= 1.
    seed : S >= 0 (default: the problem's ``seed``, else 0).
    workers : processes (default: the CPUs, at most N); 1 runs here.
    control, solver : replace the problem's ``control`` section or its solver.
    should_stop : polled; when it returns True the ensemble stops (see the module docstring).
    progress : ``progress(done, total)`` after each run.
    nominal : the controller's nominal model, if made already (used by a run here).

    Raises
    ------
    TrackEnsembleError
        On bad arguments.
    """
    if seed is None:
        seed = problem.seed if problem.seed is not None else 0
    if workers is None:
        workers = available_cpus()
    check_track_arguments(runs, seed, workers)
    workers = min(workers, runs)
    batcher = Batcher([(k, realisation_seed(seed, k)) for k in range(runs)], TrackBatch, _lost)
    ctl = control or problem.control or ControlSpec()
    wall0 = time.perf_counter()
    outcomes: list[TrackOutcome] = []
    status = "completed"
    stopped = should_stop if should_stop is not None else (lambda: False)
    pool = None
    try:
        if workers == 1:
            _init_local(problem, plan, control, solver, stopped, nominal)
            stream = run_in_process(batcher, _run_here, stopped)
        else:
            pool = ProcessPool(workers, run_track_batch, setup=_init_worker, setup_args=(problem, plan, control, solver),
                               drain=True, prefetch=1, name="gaussopt-track-worker")
            stream = pool.run(batcher, stopped)
        for outcome in stream:
            outcomes.append(outcome)
            if progress is not None:
                progress(len(outcomes), runs)
    except Stopped as stop:
        status = stop.status
    except KeyboardInterrupt:  # a second signal while stopping
        status = "interrupted"
    finally:
        _WORKER.clear()
        if pool is not None:
            pool.close()
    outcomes.sort(key=lambda r: r.index)
    interrupted = status != "completed" or any(r.status == "interrupted" for r in outcomes)
    return TrackEnsemble(
        name=problem.name, source=problem.source, controller=ctl.kind,
        solver=(solver or ctl.solver) if ctl.kind == "mpc" else None, seed=seed, workers=workers,
        runs=outcomes, requested=runs, wall_time_s=time.perf_counter() - wall0, interrupted=interrupted,
        plan_info=dict(plan.info), status=status,
    )


def _init_local(problem, plan, control, solver, stopped, nominal) -> None:
    """The set-up of runs in this process: as a worker's (:func:`_init_worker`), polling
    ``stopped``, and with the caller's nominal model if given."""
    _WORKER.clear()
    _WORKER.update(problem=problem, plan=plan, control=control, solver=solver, stop=stopped)
    if nominal is not None:
        _WORKER["tracker"] = Tracker(problem, plan=plan, control=control, solver=solver, nominal=nominal)
