"""Monte Carlo ensembles: many seeded realisations of a problem's random disturbances.

Realisation k of an ensemble with seed S draws its road and payload (:func:`gaussopt.
simulation.disturbances.realise`) from the seed :func:`realisation_seed` (S, k), so its
numbers depend on (S, k) alone: not on the number of workers, nor on where or in which order
the runs finish. The statistics are taken over the runs in index order.

Each run is the pure function :func:`gaussopt.simulation.realisation.run_realisation` of a
:class:`RunJob`: it loads the problem in the worker (CasADi objects cannot be pickled; the
model and its compiled Functions are built once per process and cached on disk), simulates,
and returns only a small :class:`RunOutcome`: the band quantities on the ensemble's common time
grid and the run's peak values. Runs travel in batches (:class:`RunBatch`) sized from the
measured run time, so that a batch takes about :data:`BATCH_SECONDS`.

Runs go to worker processes of this machine (``spawn``, fed over pipes; see
:class:`ProcessPool`), or to a Dask cluster when a scheduler address is given (Dask is an
optional extra, imported only then). Either way an ensemble stops cleanly: when asked to
(``should_stop``, which the command line ties to SIGINT and SIGTERM) it stops its workers and
returns the runs finished so far, marked ``interrupted``; when a Dask cluster has had no
worker for ``worker_timeout`` seconds it does the same, marked ``no_workers``.

Band quantities, on the grid :func:`band_times` (at most :data:`BAND_POINTS` instants):

- ``V`` [m/s], ``Omega`` [rad/s]: the pseudo-velocities (eq. 4);
- ``F_lat`` [N]: the ground's total lateral force on the axle, + to the left;
- ``R12`` [N]: the magnitude of R_12 (eq. 19), the resultant force of the wheels on the
  platform, hypot(R12_x, R12_y);
- ``N1``, ``N2`` [N]: the normal loads of the driving wheels, which follow the suspension
  force (eq. 16-17);
- ``z`` [m]: the body's vertical displacement (eq. 17);
- ``F_susp`` [N]: the suspension force on the body, -c (z - h) - alpha (z' - h') (eq. 17),
  + up.

Peaks per run, over its peak window (:class:`PeakWindow`; by default the part of the run
where its disturbance acts): max |.| of ``F_lat``, ``R12``, ``M12`` [N m] (eq. 19), the
currents ``i1``, ``i2`` [A], ``N1``, ``N2``, ``z`` and ``F_susp``, and the least normal loads
min ``N1``, min ``N2`` (how near a wheel comes to lifting). Names and sign conventions are
those of :mod:`gaussopt.simulation.reactions`.
"""

from __future__ import annotations

import contextlib
import csv
import math
import multiprocessing
import multiprocessing.connection
import os
import queue
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..output.atomic import atomic_write
from ..output.json_file import write_json
from ..output.tables import FLOAT_FORMAT, write_csv
from ..problem.files import load_problem
from ..problem.robot import Robot
from ..problem.specs import Problem
from .realisation import (
    BAND_QUANTITIES, FINAL_QUANTITIES, LEAST_QUANTITIES, PEAK_QUANTITIES, PEAK_UNITS, PeakWindow, ProblemFile,
    RunJob, RunOutcome, lost_outcome, run_realisation,
)

PERCENTILES = (5, 25, 50, 75, 95)
"""Percentiles of the bands and of the peak distributions [%]."""
BAND_POINTS = 501
"""Most instants on the common time grid of the bands."""
ROUNDING = 1e-9
"""A force smaller than ROUNDING times the robot's weight (a moment smaller than ROUNDING
times weight x half track) is rounding, not a signal (:func:`rounding_levels`). The
multipliers of the step QP carry errors of about 1e-16 of the forces in it (a lateral force
of 2.5e-14 N on a straight run of the shipped robot, which weighs 618 N); anything physical
is far above 6e-7 N."""
BATCH_SECONDS = 0.25
"""Target wall time of one batch of runs: short enough to stop quickly and to keep the
workers evenly loaded, long enough to make the cost of sending it negligible."""
MAX_BATCH = 64
"""Most runs in one batch."""


class EnsembleError(RuntimeError):
    """The ensemble cannot be set up (bad arguments, Dask missing or unreachable)."""


def realisation_seed(seed: int, index: int) -> int:
    """The seed of realisation ``index`` of an ensemble seeded ``seed``: the first word of
    ``numpy.random.SeedSequence(seed, spawn_key=(index,))`` (that is,
    ``SeedSequence(seed).spawn(N)[index]`` for any N > index), an int in [0, 2**32)."""
    return int(np.random.SeedSequence(seed, spawn_key=(index,)).generate_state(1)[0])


def band_times(duration: float, dt: float, points: int = BAND_POINTS) -> np.ndarray:
    """The common time grid of the bands [s]: every ``stride``-th output step, with
    ``stride`` the smallest that gives at most ``points`` instants, and the last step."""
    nsteps = max(int(round(duration / dt)), 1)
    stride = max(int(math.ceil(nsteps / max(points - 1, 1))), 1)
    k = np.arange(0, nsteps + 1, stride)
    if k[-1] != nsteps:
        k = np.append(k, nsteps)
    return k * dt


def rounding_levels(robot: Robot) -> dict[str, float]:
    """The level below which a reaction is rounding (:data:`ROUNDING` times the weight
    (m1 + 2 mk) g [N], and times the half track l for a moment [N m]), per quantity."""
    force = ROUNDING * float(sum(robot.static_loads()))
    levels = {q: force for q in ("F_lat", "R12", "N1", "N2", "F_susp")}
    levels["M12"] = force * robot.wheels.half_track
    return levels




# ---- batches of runs -----------------------------------------------------------------------


@dataclass(frozen=True)
class RunBatch:
    """Consecutive runs sent to a worker in one message."""

    problem: ProblemFile
    runs: tuple[tuple[int, int], ...]
    """(index, seed) of each run."""
    t_band: np.ndarray
    window: PeakWindow = PeakWindow()

    def jobs(self) -> list[RunJob]:
        return [RunJob(self.problem, k, s, self.t_band, self.window) for k, s in self.runs]


def run_batch(batch: RunBatch) -> list[RunOutcome]:
    """:func:`run_realisation` of each run of a batch, in order (what a worker does)."""
    return [run_realisation(job) for job in batch.jobs()]


# ---- executors --------------------------------------------------------------------------------


class Stopped(Exception):
    """An executor stopped before the end: ``status`` is ``interrupted`` or ``no_workers``."""

    def __init__(self, status: str, message: str):
        super().__init__(message)
        self.status = status


class Batcher:
    """Hands out the runs in batches, in index order. A batch's size is chosen so that it
    takes about :data:`BATCH_SECONDS` at the median run time seen so far (one run at a time
    until a run has been timed)."""

    def __init__(self, problem: ProblemFile, runs: list[tuple[int, int]], t_band: np.ndarray, window: PeakWindow):
        self.problem, self.t_band, self.window = problem, t_band, window
        self.todo = deque(runs)
        self.times: list[float] = []
        self.lost: set[int] = set()

    def retry(self, batch: RunBatch) -> list[RunBatch]:
        """Take back the runs of a batch whose worker died, to be run again (first); return
        those lost before, which are not (as one-run batches)."""
        again = [(k, s) for k, s in batch.runs if k not in self.lost]
        self.lost.update(k for k, _ in again)
        self.todo.extendleft(reversed(again))
        return [RunBatch(self.problem, ((k, s),), self.t_band, self.window) for k, s in batch.runs if (k, s) not in again]

    def __bool__(self) -> bool:
        return bool(self.todo)

    def seen(self, outcomes: list[RunOutcome]) -> None:
        self.times.extend(o.wall_time_s for o in outcomes if o.success)

    def next(self) -> RunBatch:
        size = 1
        if self.times:
            size = int(min(max(BATCH_SECONDS / max(float(np.median(self.times[-200:])), 1e-6), 1), MAX_BATCH))
        runs = tuple(self.todo.popleft() for _ in range(min(size, len(self.todo))))
        return RunBatch(self.problem, runs, self.t_band, self.window)


def _in_process(batcher: Batcher, should_stop: Callable[[], bool]) -> Iterator[RunOutcome]:
    """The runs one by one in this process; ``should_stop`` is also polled inside a run."""
    while batcher:
        if should_stop():
            raise Stopped("interrupted", "interrupted")
        for job in batcher.next().jobs():
            try:
                out = run_realisation(job, should_stop)
            except KeyboardInterrupt:  # a second signal: at once
                raise Stopped("interrupted", "interrupted") from None
            if out.status == "interrupted":  # not finished: not kept
                raise Stopped("interrupted", "interrupted")
            batcher.seen([out])
            yield out


def _die_with_parent(parent: int) -> None:
    """Make this worker end when its parent process does, however the parent ends (on
    Linux: the parent-death signal), so that no worker outlives a killed ensemble."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent ended before the signal was armed
        os._exit(0)


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def _signals_blocked():
    """SIGINT and SIGTERM held back (pending, not lost) in this thread while inside."""
    if not hasattr(signal, "pthread_sigmask"):  # not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _worker_main(conn, parent: int) -> None:
    """A worker process: runs the batches it receives and sends back their outcomes, until
    it receives None or its pipe closes. SIGINT is ignored (Ctrl-C reaches the whole process
    group; the parent decides what stops), SIGTERM ends it at once."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):  # started with both blocked (ProcessPool._start)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    _die_with_parent(parent)
    while True:
        try:
            batch = conn.recv()
        except (EOFError, OSError):
            return
        if batch is None:
            return
        try:
            conn.send(run_batch(batch))
        except (BrokenPipeError, OSError):
            return


@dataclass
class _Worker:
    proc: multiprocessing.process.BaseProcess
    conn: multiprocessing.connection.Connection
    batches: deque = field(default_factory=deque)


class ProcessPool:
    """Worker processes of this machine (``spawn``: a fresh interpreter each, as CasADi
    objects and threads do not survive a fork), each fed batches over its own pipe, two at a
    time so that it never waits for the next one.

    A worker that dies (a crash, the kernel's out-of-memory killer) loses its batches: a new
    worker takes its place and their runs are run again (a run lost twice is recorded as an
    error); workers that keep dying stop the ensemble (``workers_failed``). :meth:`close`
    ends and reaps every worker (terminating those still busy); a worker also ends with its
    parent."""

    PREFETCH = 2

    def __init__(self, workers: int):
        self.ctx = multiprocessing.get_context("spawn")
        self.workers: list[_Worker] = []
        for _ in range(workers):
            self.workers.append(self._start())

    def _start(self) -> _Worker:
        """A new worker. SIGINT and SIGTERM are blocked while it starts: it inherits the
        mask, so a Ctrl-C before it has set its own handling neither prints a traceback in
        it nor is lost for this process (it is delivered here once unblocked)."""
        parent, child = self.ctx.Pipe(duplex=True)
        proc = self.ctx.Process(target=_worker_main, args=(child, os.getpid()), daemon=True,
                                name="gaussopt-ensemble-worker")
        with _signals_blocked():
            proc.start()
        child.close()
        return _Worker(proc, parent)

    def _feed(self, w: _Worker, batcher: Batcher) -> None:
        while batcher and len(w.batches) < self.PREFETCH and w.proc.is_alive():
            batch = batcher.next()
            w.batches.append(batch)  # (a worker that has just died gets it back: _replace)
            try:
                w.conn.send(batch)
            except (OSError, ValueError):
                return

    def run(self, batcher: Batcher, should_stop: Callable[[], bool]) -> Iterator[RunOutcome]:
        self.batcher = batcher
        deaths = 0  # since the last batch came back
        while batcher or any(w.batches for w in self.workers):
            for w in self.workers:
                self._feed(w, batcher)
            watch = [w.conn for w in self.workers if w.batches] + [w.proc.sentinel for w in self.workers]
            ready = multiprocessing.connection.wait(watch, 0.1)
            if should_stop():
                raise Stopped("interrupted", "interrupted")
            for k, w in enumerate(list(self.workers)):
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                outcomes = None
                if w.batches:
                    try:
                        outcomes = w.conn.recv() if w.conn.poll() else None
                    except (EOFError, OSError):
                        outcomes = None
                if outcomes is not None:
                    deaths = 0
                    w.batches.popleft()
                    batcher.seen(outcomes)
                    yield from outcomes
                elif w.proc.sentinel in ready or not w.proc.is_alive():
                    deaths += 1
                    how = yield from self._replace(k, w, should_stop)
                    if deaths > 2 * len(self.workers):
                        raise Stopped("workers_failed", f"the worker processes keep dying ({how})")

    def _replace(self, k: int, w: _Worker, should_stop):
        """A worker died: its batches' runs as errors, and a new worker in its place.
        Returns how it died."""
        w.proc.join(1.0)
        code = w.proc.exitcode
        if code is not None and code < 0 and -code in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            time.sleep(0.2)  # a signal to the whole group reaches the parent too
            if should_stop():
                raise Stopped("interrupted", "interrupted")
        how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
        for batch in w.batches:
            for twice in self.batcher.retry(batch):
                yield lost_outcome(twice.jobs()[0], f"the worker process died twice running it ({how})")
        w.conn.close()
        self.workers[k] = self._start()
        return how

    def close(self) -> None:
        """End and reap every worker: idle ones are told to stop, busy ones terminated."""
        for w in self.workers:
            if w.batches:
                w.proc.terminate()
            else:
                try:
                    w.conn.send(None)
                except (OSError, ValueError):
                    w.proc.terminate()
        for w in self.workers:
            w.proc.join(2.0)
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join()
            w.conn.close()
        stop_resource_tracker()


def stop_resource_tracker() -> None:
    """End and reap the process that ``spawn`` starts beside its workers (multiprocessing's
    resource tracker), which would otherwise outlive the command by a moment and be left for
    init to reap; the next spawn starts it again. (Its ``_stop`` is private API: where it is
    missing, the tracker ends by itself when this process does.)"""
    import multiprocessing.resource_tracker as tracker

    stop = getattr(getattr(tracker, "_resource_tracker", None), "_stop", None)
    if stop is not None:
        with contextlib.suppress(Exception):
            stop()


def _dask_client(address: str):
    try:
        from dask.distributed import Client
    except ImportError:
        raise EnsembleError(
            "--scheduler needs dask.distributed, which is not installed (pip install 'gaussopt[dask]')"
        ) from None
    try:
        return Client(address, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise EnsembleError(f"--scheduler {address}: cannot connect to a Dask scheduler ({exc})") from None


def dask_workers(client) -> int:
    """Workers the scheduler knows now (0 if it cannot be asked)."""
    try:
        return len(client.nthreads())
    except (OSError, TimeoutError):
        return 0


def _outcomes(fut) -> list[RunOutcome] | None:
    """The outcomes of a finished task, or None when its result went with a worker that died
    between the task's end and the fetch (the scheduler then runs the task again)."""
    try:
        return fut.result(timeout=10)
    except Exception:  # noqa: BLE001 - lost data, a closed comm, a timeout: wait for the rerun
        return None


MAX_RESUBMITS = 5
"""Times a batch whose result was lost with its worker is submitted again."""


def _dask(batcher: Batcher, client, should_stop: Callable[[], bool], worker_timeout: float,
          poll: float = 0.25) -> Iterator[RunOutcome]:
    """The batches as tasks of a Dask cluster, at most two per worker in flight. A task
    whose worker dies is run again elsewhere by the scheduler (with the same numbers); one
    that kills several workers is recorded as errors. With no worker for ``worker_timeout``
    seconds, stop (``no_workers``)."""
    finished: queue.SimpleQueue = queue.SimpleQueue()  # filled from the client's thread
    inflight: dict = {}
    retries: dict = {}  # batch (its first run) -> times it was submitted again
    alone_since = None
    try:
        while batcher or inflight:
            if should_stop():
                raise Stopped("interrupted", "interrupted")
            nworkers = dask_workers(client)
            while batcher and len(inflight) < 2 * max(nworkers, 1):
                batch = batcher.next()
                fut = client.submit(run_batch, batch, pure=False)
                inflight[fut] = batch
                fut.add_done_callback(finished.put)
            done = []
            try:
                done.append(finished.get(timeout=poll))
                while True:
                    done.append(finished.get_nowait())
            except queue.Empty:
                pass
            for fut in done:
                batch = inflight.pop(fut, None)
                if batch is None:
                    continue
                outcomes = _outcomes(fut) if fut.status == "finished" else None
                if outcomes is not None:
                    batcher.seen(outcomes)
                    yield from outcomes
                elif fut.status in ("error", "cancelled"):
                    exc = fut.exception() if fut.status == "error" else None
                    msg = f"{type(exc).__name__}: {exc}".splitlines()[0] if exc else "the task was cancelled"
                    for job in batch.jobs():
                        yield lost_outcome(job, msg)
                elif retries.get(batch.runs[0][0], 0) < MAX_RESUBMITS:
                    # its result went with its worker: the same batch as a new task (the same
                    # numbers), rather than waiting on a future whose loss the client may not
                    # have heard of yet
                    retries[batch.runs[0][0]] = retries.get(batch.runs[0][0], 0) + 1
                    client.cancel([fut])
                    again = client.submit(run_batch, batch, pure=False)
                    inflight[again] = batch
                    again.add_done_callback(finished.put)
                else:
                    for job in batch.jobs():
                        yield lost_outcome(job, f"its result was lost with its worker {MAX_RESUBMITS + 1} times")
            if nworkers == 0 and inflight:
                alone_since = alone_since if alone_since is not None else time.monotonic()
                if time.monotonic() - alone_since >= worker_timeout:
                    raise Stopped("no_workers", f"the Dask cluster has had no worker for {worker_timeout:g} s")
            else:
                alone_since = None
    finally:
        if inflight:
            client.cancel(list(inflight))


# ---- the ensemble -------------------------------------------------------------------------------


@dataclass
class EnsembleResult:
    """The outcome of :func:`run_ensemble`: the runs finished, in index order, and their
    statistics."""

    name: str
    source: str
    seed: int
    workers: int
    """Worker processes (on a Dask cluster: the workers it had at the start)."""
    scheduler: str | None
    t: np.ndarray
    """The common time grid (m,) [s]."""
    runs: list[RunOutcome]
    """The runs that finished (successfully or not), ordered by index."""
    wall_time_s: float = 0.0
    random: bool = True
    """False if the problem has no random disturbances (every run is the same)."""
    requested: int = 0
    """N, the runs asked for."""
    status: str = "completed"
    """``completed`` (every run finished), ``interrupted`` (a signal, or ``should_stop``),
    ``no_workers`` (the Dask cluster lost its workers) or ``workers_failed`` (the worker
    processes of this machine kept dying)."""
    message: str = ""
    window: PeakWindow = PeakWindow()
    rounding: dict[str, float] = field(default_factory=dict)
    """Quantity -> the level below which it is rounding (:func:`rounding_levels`)."""
    steps_per_run: int = 0

    @property
    def complete(self) -> bool:
        return self.status == "completed" and len(self.runs) == self.requested

    @property
    def succeeded(self) -> list[RunOutcome]:
        return [r for r in self.runs if r.success]

    @property
    def success(self) -> bool:
        return self.complete and all(r.success for r in self.runs)

    def runs_columns(self) -> dict[str, list]:
        """The rows of ``runs.csv`` as columns (``status`` is text)."""
        cols: dict[str, list] = {"run": [], "seed": [], "success": [], "status": []}
        for q in PEAK_QUANTITIES:
            cols[f"{q}_peak"] = []
        for q in LEAST_QUANTITIES:
            cols[f"{q}_min"] = []
        for q in FINAL_QUANTITIES:
            cols[f"{q}_final"] = []
        cols["t_final"], cols["peak_from_s"], cols["peak_to_s"] = [], [], []
        cols["wall_time_s"] = []
        for r in self.runs:
            cols["run"].append(r.index)
            cols["seed"].append(r.seed)
            cols["success"].append(int(r.success))
            cols["status"].append(r.status)
            for q in PEAK_QUANTITIES:
                cols[f"{q}_peak"].append(r.peaks[q])
            for q in LEAST_QUANTITIES:
                cols[f"{q}_min"].append(r.least[q])
            for q in FINAL_QUANTITIES:
                cols[f"{q}_final"].append(r.final[q])
            cols["t_final"].append(r.t_final)
            cols["peak_from_s"].append(r.peak_from)
            cols["peak_to_s"].append(r.peak_to)
            cols["wall_time_s"].append(r.wall_time_s)
        return cols

    def band_columns(self) -> dict[str, np.ndarray]:
        """The columns of ``ensemble.csv``: ``t`` and, for each band quantity q,
        ``q_mean`` and ``q_p5 ... q_p95`` over the successful runs (NaN without any)."""
        ok = self.succeeded
        out: dict[str, np.ndarray] = {"t": self.t}
        for q in BAND_QUANTITIES:
            if ok:
                Y = np.stack([r.bands[q] for r in ok])  # (runs, m), in index order
                out[f"{q}_mean"] = Y.mean(axis=0)
                pct = np.percentile(Y, PERCENTILES, axis=0)
            else:
                out[f"{q}_mean"] = np.full(len(self.t), math.nan)
                pct = np.full((len(PERCENTILES), len(self.t)), math.nan)
            for p, row in zip(PERCENTILES, pct):
                out[f"{q}_p{p}"] = row
        return out

    def peaks(self) -> dict[str, np.ndarray]:
        """Peak quantity -> (runs,) peaks of the successful runs, in index order."""
        return {q: np.array([r.peaks[q] for r in self.succeeded], dtype=float) for q in PEAK_QUANTITIES}

    def least(self) -> dict[str, np.ndarray]:
        """Least quantity -> (runs,) minima of the successful runs, in index order."""
        return {q: np.array([r.least[q] for r in self.succeeded], dtype=float) for q in LEAST_QUANTITIES}

    def summary(self) -> dict:
        """The content of ``ensemble.json``."""
        peaks = self.peaks()
        finals = {q: np.array([r.final[q] for r in self.succeeded], dtype=float) for q in FINAL_QUANTITIES}
        wall = self.wall_time_s
        return {
            "name": self.name,
            "source": self.source,
            "complete": self.complete,
            "status": self.status,
            "message": self.message,
            "runs": len(self.runs),
            "requested_runs": self.requested,
            "seed": self.seed,
            "realisation_seeds": "run k uses numpy.random.SeedSequence(seed, spawn_key=(k,)).generate_state(1)[0]",
            "random": self.random,
            "workers": self.workers,
            "scheduler": self.scheduler,
            "succeeded": len(self.succeeded),
            "failed": len(self.runs) - len(self.succeeded),
            "failed_runs": [
                {"run": r.index, "seed": r.seed, "status": r.status, "message": r.message, "t_final": r.t_final}
                for r in self.runs if not r.success
            ],
            "wall_time_s": wall,
            "runs_per_s": len(self.runs) / wall if wall > 0 else None,
            "steps_per_run": self.steps_per_run,
            "steps_per_s": len(self.runs) * self.steps_per_run / wall if wall > 0 else None,
            "run_wall_time_s": distribution(np.array([r.wall_time_s for r in self.runs])),
            "run_cpu_time_s": distribution(np.array([r.cpu_time_s for r in self.runs])),
            "band_points": len(self.t),
            "peak_window": {
                "rule": self.window.describe(),
                "from_s": self.window.start, "to_s": self.window.end,
                "empty": sum(1 for r in self.succeeded if not math.isfinite(r.peak_from)),
            },
            "rounding_level": dict(self.rounding),
            "peaks": {q: {"unit": PEAK_UNITS[q], **distribution(v), **self._zero(q, v)} for q, v in peaks.items()},
            "least": {q: {"unit": PEAK_UNITS[q], **distribution(v)} for q, v in self.least().items()},
            "final": {q: distribution(v) for q, v in finals.items()},
        }

    def _zero(self, q: str, peaks: np.ndarray) -> dict:
        level = self.rounding.get(q)
        if level is None:
            return {}
        v = peaks[np.isfinite(peaks)]
        return {"zero_to_rounding": bool(v.size and v.max() < level)}

    def figure_inputs(self, outdir) -> dict:
        """The arguments of :func:`gaussopt.output.figures.ensemble.plot_ensemble` by name."""
        return {"band_columns": self.band_columns(), "peaks": self.peaks(), "outdir": str(outdir),
                "title": self.name, "runs": len(self.succeeded), "least": self.least(),
                "rounding": dict(self.rounding), "window": self.window.describe()}

    def plot(self, outdir, figures: Any = None, inputs: dict | None = None) -> list:
        """Write ``ensemble_bands.png``, ``ensemble_loads.png`` and ``ensemble_peaks.png``
        into ``outdir``: by ``figures`` (a
        :class:`gaussopt.output.figure_process.FigureProcess`, which draws them at once in
        three processes) if given and it answers, else here. ``inputs``: the
        :meth:`figure_inputs` of ``outdir``, if made already (the bands' percentiles take
        1.5 s at 10,000 runs)."""
        inputs = self.figure_inputs(outdir) if inputs is None else inputs
        if figures is not None:
            drawn = figures.draw("ensemble", **inputs)
            if drawn is not None:
                return drawn
        from ..output.figures.ensemble import plot_ensemble  # matplotlib only when plotting

        return plot_ensemble(**inputs)


def distribution(values: np.ndarray) -> dict[str, float | int]:
    """n, mean, std (ddof 1), standard error of the mean, min, max and the
    :data:`PERCENTILES` of the finite values."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = len(v)
    out: dict[str, float | int] = {"n": n}
    nan = math.nan
    out["mean"] = float(v.mean()) if n else nan
    out["std"] = float(v.std(ddof=1)) if n > 1 else nan
    out["sem"] = out["std"] / math.sqrt(n) if n > 1 else nan
    out["min"] = float(v.min()) if n else nan
    out["max"] = float(v.max()) if n else nan
    for p in PERCENTILES:
        out[f"p{p}"] = float(np.percentile(v, p)) if n else nan
    return out


def available_cpus() -> int:
    """CPUs this process may run on (its affinity where the OS tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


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


def memory_available() -> int | None:
    """Bytes this process may still allocate: the least of the memory the system has free
    (``MemAvailable``) and what its address-space limit (``ulimit -v``) leaves; None if
    neither is known."""
    limits = []
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    limits.append(int(line.split()[1]) * 1024)
    except OSError:
        pass
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            with open("/proc/self/status") as fh:
                used = next((int(ln.split()[1]) * 1024 for ln in fh if ln.startswith("VmSize:")), 0)
            limits.append(max(soft - used, 0))
    except (ImportError, OSError, ValueError):
        pass
    return min(limits) if limits else None


HEADROOM = 512 * 2**20
"""Memory [bytes] kept free for the process itself (its libraries, the figures)."""


def check_memory(runs: int, band_points: int) -> None:
    """Refuse (:class:`EnsembleError`) an ensemble whose runs this process could not keep:
    the bands of every run (:data:`BAND_QUANTITIES` x ``band_points`` numbers), twice more
    for one quantity while its percentiles are taken, and :data:`RUN_BYTES` each, within
    80 % of the memory available less :data:`HEADROOM`."""
    per_run = (len(BAND_QUANTITIES) + 2) * band_points * 8 + RUN_BYTES
    need = runs * per_run
    have = memory_available()
    room = None if have is None else 0.8 * max(have - HEADROOM, 0)
    if room is not None and need > room:
        most = int(room / per_run)
        raise EnsembleError(
            f"--runs {runs}: keeping {runs} runs' bands takes {need / 1e9:.3g} GB, more than the "
            f"{have / 1e9:.3g} GB of memory available; at most {most} runs fit here"
        )


def check_arguments(runs: int, seed: int | None = None, workers: int | None = None,
                    worker_timeout: float = 60.0) -> None:
    """Raise :class:`EnsembleError` (a one-line message naming the option) for arguments
    of :func:`run_ensemble` that cannot be right."""
    if runs < 1:
        raise EnsembleError(f"--runs: expected a positive integer, got {runs}")
    if seed is not None and seed < 0:
        raise EnsembleError(f"--seed: expected a non-negative integer, got {seed}")
    if workers is not None and workers < 1:
        raise EnsembleError(f"--workers: expected a positive integer, got {workers}")
    if not worker_timeout > 0:
        raise EnsembleError(f"--worker-timeout: expected a positive number of seconds, got {worker_timeout}")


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
) -> EnsembleResult:
    """Run ``runs`` seeded realisations of a problem file's disturbances.

    Parameters
    ----------
    problem_path : path of the problem file (it must have voltages and a simulation).
    runs : N >= 1.
    seed : S >= 0; default the problem's ``seed``, else 0. Run k uses
        :func:`realisation_seed` (S, k).
    workers : processes (default: the CPUs, at most N). 1 runs in this process.
        Ignored with ``scheduler``.
    scheduler : address of a Dask scheduler (``tcp://host:port``): run there instead.
    progress : called as ``progress(done, total)`` after each run.
    should_stop : polled while the runs go (about every 0.1 s, and between the steps of a
        run in this process); when it returns True the workers are stopped and the result
        holds the runs finished so far, with the status ``interrupted``.
    window : where in each run the peaks are taken (:class:`PeakWindow`).
    worker_timeout : with ``scheduler``: after this long [s] with no worker in the cluster,
        stop with the status ``no_workers`` (the runs finished so far are kept).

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
    batcher = Batcher(ProblemFile.read(problem_path), [(k, realisation_seed(seed, k)) for k in range(runs)],
                      t_band, window)

    wall0 = time.perf_counter()
    client = pool = None
    outcomes: list[RunOutcome] = []
    status, message = "completed", ""
    try:
        if scheduler is not None:
            client = _dask_client(scheduler)
            workers = dask_workers(client)
            stream = _dask(batcher, client, stop, worker_timeout)
        elif workers == 1:
            stream = _in_process(batcher, stop)
        else:
            pool = ProcessPool(workers)
            stream = pool.run(batcher, stop)
        for outcome in stream:
            outcomes.append(outcome)
            if progress is not None:
                progress(len(outcomes), runs)
    except Stopped as stopped:
        status, message = stopped.status, str(stopped)
    except KeyboardInterrupt:  # a second signal while stopping
        status, message = "interrupted", "interrupted"
    finally:
        if pool is not None:
            pool.close()
        if client is not None:
            client.close(timeout=5)
    outcomes.sort(key=lambda r: r.index)
    return EnsembleResult(
        name=problem.name, source=str(problem_path), seed=seed, workers=workers,
        scheduler=scheduler, t=t_band, runs=outcomes, wall_time_s=time.perf_counter() - wall0,
        random=problem.disturbances is not None, requested=runs, status=status, message=message,
        window=window, rounding=rounding_levels(problem.robot),
        steps_per_run=int(round(sim.duration / sim.dt)),
    )


def write_outputs(ens: EnsembleResult, outdir: str | os.PathLike[str], plots: bool = True,
                  figures: Any = None) -> list[Path]:
    """Write ``runs.csv``, ``ensemble.csv``, ``ensemble.json`` and (with ``plots``) the
    figures into ``outdir``, each atomically. An ensemble that did not finish writes the
    runs it finished, and ``ensemble.json`` says ``"complete": false``. ``figures``: the
    process that draws the figures (:class:`gaussopt.output.figure_process.FigureProcess`),
    handed them first so that they are drawn while the tables are written."""
    out = Path(outdir)
    inputs = ens.figure_inputs(out) if plots and ens.succeeded else None
    if figures is not None and inputs is not None:
        figures.submit("ensemble", **inputs)
    cols = ens.runs_columns()
    names = list(cols)

    def cell(v) -> str:
        if isinstance(v, (bool, int, np.integer, str)):
            return str(v)
        return FLOAT_FORMAT % v

    def write_runs(fh) -> None:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(names)
        for row in zip(*(cols[k] for k in names)):
            w.writerow([cell(v) for v in row])

    paths = [
        atomic_write(out / "runs.csv", write_runs),
        write_csv(out / "ensemble.csv", inputs["band_columns"] if inputs is not None else ens.band_columns()),
        write_json(out / "ensemble.json", ens.summary()),
    ]
    if inputs is not None:
        paths += ens.plot(out, figures, inputs)
    return paths


class TextProgress:
    """A progress bar on a stream: redrawn in place on a terminal, otherwise one line at
    every 10 % of the runs."""

    def __init__(self, stream=None, width: int = 30):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.width = width
        self.t0 = time.perf_counter()
        self._next_decile = 1
        self.drawn = False

    def __call__(self, done: int, total: int) -> None:
        elapsed = time.perf_counter() - self.t0
        rate = done / elapsed if elapsed > 0 else 0.0
        if self.tty:
            fill = int(self.width * done / total)
            bar = "#" * fill + "." * (self.width - fill)
            self.stream.write(f"\r  [{bar}] {done}/{total} runs, {elapsed:.1f} s, {rate:.2f} runs/s")
            self.drawn = done < total
            if done >= total:
                self.stream.write("\n")
        else:
            if done < total and 10 * done < self._next_decile * total:
                return
            while 10 * done >= self._next_decile * total:
                self._next_decile += 1
            self.stream.write(f"  {done}/{total} runs ({100 * done // total} %), {elapsed:.1f} s, {rate:.2f} runs/s\n")
        self.stream.flush()

    def end(self) -> None:
        """End a bar left half drawn (an interrupted ensemble), so the next line starts clean."""
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = False
