"""Monte Carlo ensembles: many seeded realisations of a problem's random disturbances.

Realisation k of an ensemble with seed S draws its road and payload (:func:`gaussopt.
simulation.disturbances.realise`) from the seed :func:`gaussopt.simulation.jobs.
realisation_seed` (S, k), so its numbers depend on (S, k) alone: not on the number of
workers, nor on where or in which order the runs finish. The statistics are taken over the
runs in index order (:mod:`gaussopt.simulation.reduction`).

Each run is the pure function :func:`gaussopt.simulation.realisation.run_realisation` of a
:class:`gaussopt.simulation.realisation.RunJob`: it loads the problem in the worker (CasADi
objects cannot be pickled; the model and its compiled Functions are built once per process
and cached on disk), simulates, and returns only a small
:class:`gaussopt.simulation.realisation.RunOutcome`: the band quantities on the ensemble's
common time grid and the run's peak values. Runs travel in batches
(:class:`gaussopt.simulation.jobs.RunBatch`) sized from the measured run time, so that a
batch takes about :data:`gaussopt.runtime.tasks.BATCH_SECONDS`.

Runs go to worker processes of this machine (:class:`gaussopt.runtime.pool.ProcessPool`), or to
a Dask cluster when a scheduler address is given (:func:`gaussopt.runtime.cluster.run_on_dask`).
Either way an ensemble stops cleanly: when asked to (``should_stop``, which the command line
ties to SIGINT and SIGTERM) it stops its workers and returns the runs finished so far,
marked ``interrupted``; when a Dask cluster has had no worker for ``worker_timeout`` seconds
it does the same, marked ``no_workers``.

Band quantities, on the grid :func:`gaussopt.simulation.reduction.band_times` (at most
:data:`gaussopt.simulation.reduction.BAND_POINTS` instants):

- ``V`` [m/s], ``Omega`` [rad/s]: the pseudo-velocities (eq. 4);
- ``F_lat`` [N]: the ground's total lateral force on the axle, + to the left;
- ``R12`` [N]: the magnitude of R_12 (eq. 19), the resultant force of the wheels on the
  platform, hypot(R12_x, R12_y);
- ``N1``, ``N2`` [N]: the normal loads of the driving wheels, which follow the suspension
  force (eq. 16-17);
- ``z`` [m]: the body's vertical displacement (eq. 17);
- ``F_susp`` [N]: the suspension force on the body, -c (z - h) - alpha (z' - h') (eq. 17),
  + up.

Peaks per run, over its peak window (:class:`gaussopt.simulation.realisation.PeakWindow`; by
default the part of the run where its disturbance acts): max |.| of ``F_lat``, ``R12``,
``M12`` [N m] (eq. 19), the currents ``i1``, ``i2`` [A], ``N1``, ``N2``, ``z`` and
``F_susp``, and the least normal loads min ``N1``, min ``N2`` (how near a wheel comes to
lifting). Names and sign conventions are those of :mod:`gaussopt.simulation.reactions`.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator

from ..problem.files import load_problem
from ..problem.specs import Problem
from ..runtime.cluster import dask_client, dask_workers, run_on_dask
from ..runtime.memory import available_cpus, memory_available
from ..runtime.pool import ProcessPool
from ..runtime.tasks import Batcher, SetupError, Stopped, run_in_process
from .ensemble_result import EnsembleResult
from .jobs import realisation_seed, run_batch, run_batcher, run_here, unfinished
from .realisation import BAND_QUANTITIES, PeakWindow, ProblemFile, RunOutcome
from .reduction import band_times, rounding_levels


class EnsembleError(SetupError):
    """The ensemble cannot be set up (bad arguments, Dask missing or unreachable);
    ``argument`` names the parameter of :func:`run_ensemble` at fault, if one is."""


def load_ensemble_problem(problem_path: str | os.PathLike[str]) -> Problem:
    """The problem of an ensemble (it must have voltages and a simulation section).

    Raises
    ------
    gaussopt.problem.ProblemError, EnsembleError
    """
    problem = load_problem(problem_path)
    if problem.voltages is None or problem.simulation is None:
        raise EnsembleError(f"{problem.source}: voltages: missing: an ensemble needs a voltage schedule and a simulation section")
    return problem


RUN_BYTES = 4096
"""Memory [bytes] a finished run takes in the collecting process besides its bands (its
peaks, final state and record, as Python objects)."""
HEADROOM = 512 * 2**20
"""Memory [bytes] kept free for the process itself (its libraries, the figures)."""


def check_memory(runs: int, band_points: int) -> None:
    """Refuse (:class:`EnsembleError`, argument ``runs``) an ensemble whose runs this
    process could not keep: the bands of every run (the band quantities x ``band_points``
    numbers), twice more for one quantity while its percentiles are taken, and
    :data:`RUN_BYTES` each, within 80 % of the memory available
    (:func:`gaussopt.runtime.memory.memory_available`) less :data:`HEADROOM`."""
    per_run = (len(BAND_QUANTITIES) + 2) * band_points * 8 + RUN_BYTES
    need = runs * per_run
    have = memory_available()
    room = 0.8 * max(have - HEADROOM, 0)
    if need > room:
        most = int(room / per_run)
        raise EnsembleError(
            f"keeping {runs} runs' bands takes {need / 1e9:.3g} GB, more than the {have / 1e9:.3g} GB of memory "
            f"available; at most {most} runs fit here", "runs", runs)


def check_arguments(runs: int, seed: int | None = None, workers: int | None = None,
                    worker_timeout: float = 60.0) -> None:
    """Raise :class:`EnsembleError` (a one-line message; ``argument`` names the parameter)
    for arguments of :func:`run_ensemble` that cannot be right."""
    if runs < 1:
        raise EnsembleError(f"expected a positive integer, got {runs}", "runs")
    if seed is not None and seed < 0:
        raise EnsembleError(f"expected a non-negative integer, got {seed}", "seed")
    if workers is not None and workers < 1:
        raise EnsembleError(f"expected a positive integer, got {workers}", "workers")
    if not worker_timeout > 0:
        raise EnsembleError(f"expected a positive number of seconds, got {worker_timeout}", "worker_timeout")


@contextlib.contextmanager
def _executor(batcher: Batcher, scheduler: str | None, workers: int, stop: Callable[[], bool],
              worker_timeout: float) -> Iterator[tuple[Iterator[RunOutcome], int]]:
    """The outcomes of the batcher's runs as they come, and the number of workers: on the
    Dask cluster at ``scheduler``, in this process (one worker) or in a pool of worker
    processes; the cluster's client or the pool is closed on exit.

    Raises
    ------
    EnsembleError
        When Dask is missing or the scheduler unreachable.
    """
    if scheduler is not None:
        try:
            client = dask_client(scheduler)
        except SetupError as exc:
            raise EnsembleError(exc.reason, exc.argument, exc.value) from None
        try:
            yield run_on_dask(batcher, client, run_batch, stop, worker_timeout), dask_workers(client)
        finally:
            with contextlib.suppress(OSError, RuntimeError, TimeoutError):  # a lost scheduler
                client.close(timeout=5)
    elif workers == 1:
        yield run_in_process(batcher, run_here, stop, unfinished), 1
    else:
        pool = ProcessPool(workers, run_batch, name="gaussopt-ensemble-worker")
        try:
            yield pool.run(batcher, stop), workers
        finally:
            pool.close()


def run_ensemble(
    problem_path: str | os.PathLike[str],
    runs: int,
    seed: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    window: PeakWindow = PeakWindow(),
    worker_timeout: float = 60.0,
    on_run: Callable[[RunOutcome], None] | None = None,
) -> EnsembleResult:
    """Run ``runs`` seeded realisations of a problem file's disturbances.

    Parameters
    ----------
    problem_path : path of the problem file (it must have voltages and a simulation).
    runs : N >= 1.
    seed : S >= 0; default the problem's ``seed``, else 0. Run k uses
        :func:`gaussopt.simulation.jobs.realisation_seed` (S, k).
    workers : processes (default: the CPUs, at most N). 1 runs in this process.
        Ignored with ``scheduler``.
    scheduler : address of a Dask scheduler (``tcp://host:port``): run there instead.
    progress : called as ``progress(done, total)`` after each run.
    should_stop : polled while the runs go (about every 0.1 s, and between the steps of a
        run in this process); when it returns True the workers are stopped and the result
        holds the runs finished so far, with the status ``interrupted``.
    window : where in each run the peaks are taken.
    worker_timeout : with ``scheduler``: after this long [s] with no worker in the cluster,
        stop with the status ``no_workers`` (the runs finished so far are kept).
    on_run : called with each finished run as it arrives, before ``progress`` (the
        command line's :class:`gaussopt.simulation.ensemble_journal.RunJournal`).

    Returns
    -------
    EnsembleResult
        Complete, or with the runs finished before an interruption or the loss of the
        cluster's workers (see its ``status``).

    Raises
    ------
    EnsembleError
        On bad arguments, or when Dask is missing or the scheduler unreachable.
    gaussopt.problem.ProblemError
        On a bad problem file.
    """
    check_arguments(runs, seed, workers, worker_timeout)
    problem = load_ensemble_problem(problem_path)
    if seed is None:
        seed = problem.seed if problem.seed is not None else 0
    workers = min(available_cpus() if workers is None else workers, runs)
    stop = should_stop if should_stop is not None else (lambda: False)
    sim = problem.simulation
    t_band = band_times(sim.duration, sim.dt)
    check_memory(runs, len(t_band))
    batcher = run_batcher(ProblemFile.read(problem_path), [(k, realisation_seed(seed, k)) for k in range(runs)],
                          t_band, window)

    wall0 = time.perf_counter()
    outcomes: list[RunOutcome] = []
    status, message = "completed", ""
    pool = _spectra_pool(problem)
    try:
        with _executor(batcher, scheduler, workers, stop, worker_timeout) as (stream, workers):
            for outcome in stream:
                outcomes.append(outcome)
                if on_run is not None:
                    on_run(outcome)
                if pool is not None:
                    _pool_run(pool, outcome)
                if progress is not None:
                    progress(len(outcomes), runs)
    except Stopped as stopped:
        status, message = stopped.status, str(stopped)
    except KeyboardInterrupt:  # a second signal while stopping
        status, message = "interrupted", "interrupted"
    outcomes.sort(key=lambda r: r.index)
    if pool is not None:
        pool.drain()
    return EnsembleResult(
        name=problem.name, source=str(problem_path), seed=seed, workers=workers,
        scheduler=scheduler, t=t_band, runs=outcomes, wall_time_s=time.perf_counter() - wall0,
        random=problem.disturbances is not None, requested=runs, status=status, message=message,
        window=window, rounding=rounding_levels(problem.robot),
        steps_per_run=int(round(sim.duration / sim.dt)), spectra_pool=pool if pool is not None and pool.runs else None,
    )


def _spectra_pool(problem: Problem):
    """A :class:`gaussopt.fatigue.PooledSpectra` for a problem with a ``spectra`` section
    (else None): the runs' spectra are pooled as they arrive."""
    if problem.spectra is None:
        return None
    from ..fatigue import PooledSpectra

    return PooledSpectra()


def _pool_run(pool, outcome: RunOutcome) -> None:
    """Offer a finished run's spectra to the pool (a failed run's as none; the pool adds
    them in run order) and keep only their DELs in the outcome
    (:class:`gaussopt.fatigue.RunDels`): the parent's memory does not grow with the runs'
    bins."""
    spectra = outcome.spectra
    pool.offer(outcome.index, spectra if outcome.success else None)
    if spectra is not None:
        outcome.spectra = pool.kept(spectra)
