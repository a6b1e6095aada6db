"""Monte Carlo ensembles: many seeded realisations of a problem's random disturbances.

Realisation k of an ensemble with seed S draws its road and payload (:func:`gaussopt.
disturbances.realise`) from the seed :func:`realisation_seed` (S, k), so its numbers depend
on (S, k) alone: not on the number of workers, nor on where or in which order the runs
finish. The statistics are taken over the runs in index order.

Each run is the pure function :func:`run_realisation` of a :class:`RunJob`: it loads the
problem in the worker (CasADi objects cannot be pickled; the model and its compiled step
are built once per process, the compiled step cached on disk by :mod:`gaussopt.compiled`),
simulates, computes the reactions and returns only a small :class:`RunOutcome`: the band
quantities on the ensemble's common time grid and the run's peak values.

Runs go to a pool of processes (``spawn``), or to a Dask cluster when a scheduler address is
given (Dask is an optional extra, imported only then).

Band quantities, on the grid :func:`band_times` (at most :data:`BAND_POINTS` instants):

- ``V`` [m/s], ``Omega`` [rad/s]: the pseudo-velocities (eq. 4);
- ``F_lat`` [N]: the ground's total lateral force on the axle, + to the left;
- ``R12`` [N]: the magnitude of R_12 (eq. 19), the resultant force of the wheels on the
  platform, hypot(R12_x, R12_y).

Peaks per run (over every output step): ``|F_lat|``, ``|R12|`` [N], ``|M12|`` [N m] (eq. 19)
and the currents ``|i1|``, ``|i2|`` [A]. Names and sign conventions are those of
:mod:`gaussopt.reactions`.
"""

from __future__ import annotations

import csv
import hashlib
import math
import multiprocessing
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..output.files import FLOAT_FORMAT, atomic_write, write_csv, write_json
from ..problem.files import load_problem
from .reactions import reaction_columns
from .simulator import make_simulator, simulate

BAND_QUANTITIES = ("V", "Omega", "F_lat", "R12")
"""Time series of which the ensemble reports bands."""
BAND_UNITS = {"V": "m/s", "Omega": "rad/s", "F_lat": "N", "R12": "N"}
PEAK_QUANTITIES = ("F_lat", "R12", "M12", "i1", "i2")
"""Peak absolute values per run."""
PEAK_UNITS = {"F_lat": "N", "R12": "N", "M12": "N m", "i1": "A", "i2": "A"}
FINAL_QUANTITIES = ("x", "y", "psi", "V")
"""Final state per run (units of ``trajectory.csv``)."""
PERCENTILES = (5, 25, 50, 75, 95)
"""Percentiles of the bands and of the peak distributions [%]."""
BAND_POINTS = 501
"""Most instants on the common time grid of the bands."""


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


# ---- one run (in the worker) ----------------------------------------------------------------


@dataclass(frozen=True)
class ProblemFile:
    """A problem file carried to the workers by content, so that a worker on another
    machine needs no shared file system."""

    path: str
    """The file as the user named it (for messages)."""
    text: bytes
    """Its content."""

    @classmethod
    def read(cls, path: str | os.PathLike[str]) -> ProblemFile:
        return cls(str(path), Path(path).read_bytes())

    @property
    def digest(self) -> str:
        return hashlib.sha256(self.text).hexdigest()


@dataclass(frozen=True)
class RunJob:
    problem: ProblemFile
    index: int
    """k, the run's index in the ensemble."""
    seed: int
    """The realisation's seed (:func:`realisation_seed`)."""
    t_band: np.ndarray
    """The common time grid (m,) [s]."""


@dataclass
class RunOutcome:
    """What one run sends back: small arrays only."""

    index: int
    seed: int
    success: bool
    status: str
    """``completed``, ``failed`` (the simulation stopped), ``error`` (an unexpected
    exception in the worker) or ``interrupted``."""
    message: str = ""
    t_final: float = math.nan
    """Time of the last computed step [s]."""
    bands: dict[str, np.ndarray] = field(default_factory=dict)
    """Band quantity -> (m,) values on the common grid (NaN after the run's last step)."""
    peaks: dict[str, float] = field(default_factory=dict)
    """Peak quantity -> max |value| over the run's steps."""
    final: dict[str, float] = field(default_factory=dict)
    """Final quantity -> value at the last step."""
    wall_time_s: float = 0.0
    """Wall-clock time of the run in its worker (loading, simulation and reactions) [s]."""
    cpu_time_s: float = 0.0
    """CPU time of the worker process over the run [s] (unlike the wall time, not
    stretched by other processes on the machine)."""


_PROBLEMS: dict[tuple[str, str], object] = {}


def _problem(pf: ProblemFile):
    """The parsed problem, cached per process by (name, content). A worker that cannot
    see the file (another machine) loads a private copy of its content."""
    key = (pf.path, pf.digest)
    if key not in _PROBLEMS:
        p = Path(pf.path)
        try:
            same = p.is_file() and p.read_bytes() == pf.text
        except OSError:
            same = False
        if not same:
            folder = Path(tempfile.mkdtemp(prefix="gaussopt-ensemble-"))
            p = folder / (Path(pf.path).name or "problem.yaml")
            p.write_bytes(pf.text)
        _PROBLEMS[key] = load_problem(p)
    return _PROBLEMS[key]


def reaction_series(sim, result) -> dict[str, np.ndarray]:
    """``F_lat``, ``R12`` (= hypot(R12_x, R12_y)) and ``M12`` at every row of a run [N, N,
    N m], from :func:`gaussopt.reactions.reaction_columns` (compiled, about 0.1 s for a
    5 s run).

    Returns
    -------
    dict of (n,) arrays.
    """
    c = reaction_columns(sim, result)
    return {"F_lat": c["F_lat"], "R12": np.hypot(c["R12_x"], c["R12_y"]), "M12": c["M12"]}


def _peak(values: np.ndarray) -> float:
    return float(np.max(np.abs(values))) if len(values) else math.nan


def _on_grid(t_band: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Values at the grid's instants (linear between steps; NaN after the run's end)."""
    if len(t) == 0:
        return np.full(len(t_band), math.nan)
    out = np.interp(t_band, t, values)
    out[t_band > t[-1] * (1 + 1e-12) + 1e-12] = math.nan
    return out


def run_realisation(job: RunJob) -> RunOutcome:
    """Simulate realisation ``job.index`` (seed ``job.seed``) and reduce it to a
    :class:`RunOutcome`. Never raises for a failed run: it is reported in the outcome."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    out = RunOutcome(index=job.index, seed=job.seed, success=False, status="error")
    try:
        problem = _problem(job.problem)
        sim, _ = make_simulator(problem, job.seed)
        result = simulate(problem, sim, seed=job.seed)
        out.success, out.status, out.message = result.success, result.status, result.message
        columns = result.columns()
        reactions = reaction_series(sim, result)
        t = result.t
        out.t_final = float(t[-1]) if len(t) else math.nan
        out.bands = {q: _on_grid(job.t_band, t, (columns if q in columns else reactions)[q])
                     for q in BAND_QUANTITIES}
        out.peaks = {q: _peak((columns if q in columns else reactions)[q]) for q in PEAK_QUANTITIES}
        out.final = {q: float(columns[q][-1]) if len(t) else math.nan for q in FINAL_QUANTITIES}
    except Exception as exc:  # noqa: BLE001 - one broken run must not end the ensemble
        out.success, out.status = False, "error"
        out.message = f"{type(exc).__name__}: {exc}".splitlines()[0]
    if not out.bands:
        out.bands = {q: np.full(len(job.t_band), math.nan) for q in BAND_QUANTITIES}
    for q in PEAK_QUANTITIES:
        out.peaks.setdefault(q, math.nan)
    for q in FINAL_QUANTITIES:
        out.final.setdefault(q, math.nan)
    out.wall_time_s = time.perf_counter() - wall0
    out.cpu_time_s = time.process_time() - cpu0
    return out


# ---- executors --------------------------------------------------------------------------------


def _in_process(jobs: list[RunJob]) -> Iterator[RunOutcome]:
    for job in jobs:
        yield run_realisation(job)


def _process_pool(jobs: list[RunJob], workers: int) -> Iterator[RunOutcome]:
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending = {pool.submit(run_realisation, job) for job in jobs}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
        finally:
            for fut in pending:
                fut.cancel()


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


def _dask(jobs: list[RunJob], client) -> Iterator[RunOutcome]:
    from dask.distributed import as_completed

    futures = [client.submit(run_realisation, job, pure=False) for job in jobs]
    try:
        for fut in as_completed(futures, loop=client.loop):
            yield fut.result()
    finally:
        client.cancel([f for f in futures if not f.done()])


# ---- the ensemble -------------------------------------------------------------------------------


@dataclass
class EnsembleResult:
    """The outcome of :func:`run_ensemble`: the runs in index order and their statistics."""

    name: str
    source: str
    seed: int
    workers: int
    scheduler: str | None
    t: np.ndarray
    """The common time grid (m,) [s]."""
    runs: list[RunOutcome]
    """Ordered by index."""
    wall_time_s: float = 0.0
    random: bool = True
    """False if the problem has no random disturbances (every run is the same)."""

    @property
    def succeeded(self) -> list[RunOutcome]:
        return [r for r in self.runs if r.success]

    @property
    def success(self) -> bool:
        return all(r.success for r in self.runs)

    def runs_columns(self) -> dict[str, list]:
        """The rows of ``runs.csv`` as columns (``status`` is text)."""
        cols: dict[str, list] = {"run": [], "seed": [], "success": [], "status": []}
        for q in PEAK_QUANTITIES:
            cols[f"{q}_peak"] = []
        for q in FINAL_QUANTITIES:
            cols[f"{q}_final"] = []
        cols["t_final"] = []
        cols["wall_time_s"] = []
        for r in self.runs:
            cols["run"].append(r.index)
            cols["seed"].append(r.seed)
            cols["success"].append(int(r.success))
            cols["status"].append(r.status)
            for q in PEAK_QUANTITIES:
                cols[f"{q}_peak"].append(r.peaks[q])
            for q in FINAL_QUANTITIES:
                cols[f"{q}_final"].append(r.final[q])
            cols["t_final"].append(r.t_final)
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

    def summary(self) -> dict:
        """The content of ``ensemble.json``."""
        peaks = self.peaks()
        finals = {q: np.array([r.final[q] for r in self.succeeded], dtype=float) for q in FINAL_QUANTITIES}
        return {
            "name": self.name,
            "source": self.source,
            "runs": len(self.runs),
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
            "wall_time_s": self.wall_time_s,
            "runs_per_s": len(self.runs) / self.wall_time_s if self.wall_time_s > 0 else None,
            "run_wall_time_s": distribution(np.array([r.wall_time_s for r in self.runs])),
            "run_cpu_time_s": distribution(np.array([r.cpu_time_s for r in self.runs])),
            "band_points": len(self.t),
            "peaks": {q: {"unit": PEAK_UNITS[q], **distribution(v)} for q, v in peaks.items()},
            "final": {q: distribution(v) for q, v in finals.items()},
        }

    def plot(self, outdir) -> list:
        """Write ``ensemble_bands.png`` and ``ensemble_peaks.png`` into ``outdir``."""
        from ..output import plotting  # matplotlib only when plotting

        return plotting.plot_ensemble(self.band_columns(), self.peaks(), outdir, title=self.name,
                                      runs=len(self.succeeded))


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


def run_ensemble(
    problem_path: str | os.PathLike[str],
    runs: int,
    seed: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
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

    Raises
    ------
    EnsembleError
        On bad arguments, or when Dask is missing or the scheduler unreachable.
    gaussopt.problem.ProblemError
        On a bad problem file.
    KeyboardInterrupt
        When interrupted (the outstanding runs are cancelled).
    """
    if runs < 1:
        raise EnsembleError(f"--runs: expected a positive integer, got {runs}")
    problem = load_problem(problem_path)
    if problem.voltages is None or problem.simulation is None:
        raise EnsembleError(f"{problem.source}: voltages: missing: an ensemble needs a voltage schedule and a simulation section")
    if seed is None:
        seed = problem.seed if problem.seed is not None else 0
    if seed < 0:
        raise EnsembleError(f"--seed: expected a non-negative integer, got {seed}")
    if workers is None:
        workers = available_cpus()
    if workers < 1:
        raise EnsembleError(f"--workers: expected a positive integer, got {workers}")
    workers = min(workers, runs)
    pf = ProblemFile.read(problem_path)
    t_band = band_times(problem.simulation.duration, problem.simulation.dt)
    jobs = [RunJob(pf, k, realisation_seed(seed, k), t_band) for k in range(runs)]

    wall0 = time.perf_counter()
    client = None
    if scheduler is not None:
        client = _dask_client(scheduler)
        workers = max(len(client.scheduler_info().get("workers", {})), 1)
        stream: Iterable[RunOutcome] = _dask(jobs, client)
    elif workers == 1:
        stream = _in_process(jobs)
    else:
        stream = _process_pool(jobs, workers)
    outcomes: list[RunOutcome] = []
    try:
        for outcome in stream:
            if outcome.status == "interrupted":
                raise KeyboardInterrupt
            outcomes.append(outcome)
            if progress is not None:
                progress(len(outcomes), runs)
    finally:
        close = getattr(stream, "close", None)
        if close is not None:
            close()
        if client is not None:
            client.close()
    outcomes.sort(key=lambda r: r.index)
    return EnsembleResult(
        name=problem.name, source=str(problem_path), seed=seed, workers=workers,
        scheduler=scheduler, t=t_band, runs=outcomes, wall_time_s=time.perf_counter() - wall0,
        random=problem.disturbances is not None,
    )


def write_outputs(ens: EnsembleResult, outdir: str | os.PathLike[str], plots: bool = True) -> list[Path]:
    """Write ``runs.csv``, ``ensemble.csv``, ``ensemble.json`` and (with ``plots``) the
    figures into ``outdir``, each atomically."""
    out = Path(outdir)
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
        write_csv(out / "ensemble.csv", ens.band_columns()),
        write_json(out / "ensemble.json", ens.summary()),
    ]
    if plots and ens.succeeded:
        paths += ens.plot(out)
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

    def __call__(self, done: int, total: int) -> None:
        elapsed = time.perf_counter() - self.t0
        rate = done / elapsed if elapsed > 0 else 0.0
        if self.tty:
            fill = int(self.width * done / total)
            bar = "#" * fill + "." * (self.width - fill)
            self.stream.write(f"\r  [{bar}] {done}/{total} runs, {elapsed:.1f} s, {rate:.2f} runs/s")
            if done >= total:
                self.stream.write("\n")
        else:
            if done < total and 10 * done < self._next_decile * total:
                return
            while 10 * done >= self._next_decile * total:
                self._next_decile += 1
            self.stream.write(f"  {done}/{total} runs ({100 * done // total} %), {elapsed:.1f} s, {rate:.2f} runs/s\n")
        self.stream.flush()
