"""One realisation of an ensemble, in its worker: the job that names it, the simulation of
its disturbances, the reduction of its rows to the ensemble's quantities, and its outcome.

A run is the pure function :func:`run_realisation` of a :class:`RunJob`: it loads the problem
(cached per process), simulates realisation ``job.seed`` and reduces its rows block by block
(:class:`RunReducer`) to a small :class:`RunOutcome`: the band quantities on the ensemble's
common time grid, the peaks, least values and final state. Names and sign conventions of the
quantities are those of :mod:`gaussopt.simulation.reactions`.
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..model.cache import process_cache
from ..problem.files import load_problem
from ..problem.specs import Problem
from .disturbances import LoadChange, realise
from .reactions import ENSEMBLE_COLUMNS, ensemble_columns, reaction_columns
from .shared_start import run_realisation_rows
from .simulator import Simulator

BAND_QUANTITIES = ("V", "Omega", "F_lat", "R12", "N1", "N2", "z", "F_susp")
"""Time series of which the ensemble reports bands."""
BAND_UNITS = {"V": "m/s", "Omega": "rad/s", "F_lat": "N", "R12": "N", "N1": "N", "N2": "N", "z": "m",
              "F_susp": "N"}
PEAK_QUANTITIES = ("F_lat", "R12", "M12", "i1", "i2", "N1", "N2", "z", "F_susp")
"""Peak absolute values per run (over its peak window)."""
PEAK_UNITS = {"F_lat": "N", "R12": "N", "M12": "N m", "i1": "A", "i2": "A", "N1": "N", "N2": "N", "z": "m",
              "F_susp": "N"}
LEAST_QUANTITIES = ("N1", "N2")
"""Least values per run (over its peak window): the normal loads, whose minimum says how
near a wheel comes to lifting off."""
FINAL_QUANTITIES = ("x", "y", "psi", "V")
"""Final state per run (units of ``trajectory.csv``)."""


@dataclass(frozen=True)
class PeakWindow:
    """The part of each run over which its peaks are taken.

    ``start`` None (the default) is the instant at which the run's disturbance first acts:
    the last output step before the road height under A first departs from its height at the
    start, or the landing of a payload (a moving payload acts from t = 0; a problem without
    disturbances is taken whole). A run that its disturbance never reaches has an empty
    window and NaN peaks. ``end`` None is the end of the run.
    """

    start: float | None = None
    """[s]"""
    end: float | None = None
    """[s]"""

    @classmethod
    def parse(cls, text: str) -> PeakWindow:
        """``disturbed`` (the default), ``all`` (the whole run) or ``T0:T1`` [s], 0 <= T0 < T1.

        Raises
        ------
        ValueError
            With the message of a one-line error.
        """
        word = text.strip()
        if word == "disturbed":
            return cls()
        if word == "all":
            return cls(0.0, math.inf)
        parts = word.split(":")
        try:
            t0, t1 = (float(v) for v in parts)
        except ValueError:
            t0 = t1 = math.nan
        if len(parts) != 2 or not (math.isfinite(t0) and 0.0 <= t0 < t1):
            raise ValueError(f"expected disturbed, all or T0:T1 with 0 <= T0 < T1 [s], got {text!r}")
        return cls(t0, t1)

    def describe(self) -> str:
        if self.start is None:
            end = "the end of the run" if self.end is None or math.isinf(self.end) else f"t = {self.end:g} s"
            return f"from where the run's disturbance first acts to {end}"
        if math.isinf(self.end if self.end is not None else math.inf):
            return f"from t = {self.start:g} s to the end of the run"
        return f"from t = {self.start:g} s to t = {self.end:g} s"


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
    window: PeakWindow = PeakWindow()



@dataclass
class RunOutcome:
    """What one run sends back: small arrays only."""

    index: int
    seed: int
    success: bool
    status: str
    """``completed``, ``failed`` (the simulation stopped), ``error`` (an unexpected
    exception in the worker, or its death) or ``interrupted``."""
    message: str = ""
    t_final: float = math.nan
    """Time of the last computed step [s]."""
    bands: dict[str, np.ndarray] = field(default_factory=dict)
    """Band quantity -> (m,) values on the common grid (NaN after the run's last step)."""
    peaks: dict[str, float] = field(default_factory=dict)
    """Peak quantity -> max |value| over the run's peak window."""
    least: dict[str, float] = field(default_factory=dict)
    """Least quantity -> min value over the run's peak window."""
    final: dict[str, float] = field(default_factory=dict)
    """Final quantity -> value at the last step."""
    peak_from: float = math.nan
    """Start of the run's peak window [s] (NaN: empty)."""
    peak_to: float = math.nan
    """End of the run's peak window [s] (NaN: empty)."""
    wall_time_s: float = 0.0
    """Wall-clock time of the run in its worker (loading, simulation and reactions) [s]."""
    cpu_time_s: float = 0.0
    """CPU time of the worker process over the run [s] (unlike the wall time, not
    stretched by other processes on the machine)."""
    start: str = ""
    """``reused``: the run resumed from the start its ensemble's realisations share
    (:mod:`gaussopt.simulation.shared_start`); ``fallback``: it was computed from its own
    start; empty: it did not get that far."""
    spectra: Any = None
    """The run's load spectra as pooling needs them (:class:`gaussopt.fatigue.RunCounts`:
    its DELs, binned cycles and damage sums, no PSDs) with a ``spectra`` section, else None
    (also for a run that ended before ``spectra.from``). Once the ensemble has pooled the
    run, only its DELs are kept (:class:`gaussopt.fatigue.RunDels`)."""

    @property
    def spectra_dels(self) -> dict[str, float]:
        """The run's DELs as ``runs.csv`` columns ``del_REACTION_mM`` (empty without spectra)."""
        if self.spectra is None:
            return {}
        from ..fatigue import run_columns

        return run_columns(self.spectra)


_PROBLEMS: dict[tuple[str, str], Problem] = process_cache("realisation.problems")
_LOCK = threading.Lock()
"""One run at a time per process: the compiled Functions are called through buffers that
are shared within a process (a Dask worker with several threads runs its runs in turn)."""


def _problem(pf: ProblemFile) -> Problem:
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


_QP: dict = process_cache("realisation.qp")


def make_realisation(problem: Problem, seed: int) -> tuple[Simulator, LoadChange | None]:
    """The simulator of one realisation of a problem's disturbances and its load change
    (:func:`gaussopt.simulation.simulator.make_simulator`), reusing this process's step QP
    solver for the model's kind (a :class:`gaussopt.model.qp.GaussQP` holds no state of a
    run; building one costs more than a 5 s run's other set-up)."""
    robot, road, change = realise(problem.disturbances, problem.robot, seed)
    path = problem.disturbances.moving_payload if problem.disturbances is not None else None
    sim = Simulator(robot, road=road, payload_path=path)
    if sim.kind in _QP:
        sim.qp = _QP[sim.kind]
    else:
        _QP[sim.kind] = sim.qp
    return sim, change


def simulate_realisation(problem: Problem, seed: int, should_stop: Callable[[], bool] | None = None):
    """Simulate realisation ``seed`` of a problem (as :func:`gaussopt.simulation.simulate`
    does, and polling ``should_stop`` between steps); return (simulator, result)."""
    sim, change = make_realisation(problem, seed)
    result = sim.run(problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
                     name=problem.name, load_change=change, should_stop=should_stop)
    return sim, result


ROAD_ONSET_M = 1e-6
"""A road acts once it is this far off its height at the start [m] (a micrometre: far above
the ringing of the smooth reading of its samples ahead of the first bump, far below any
road worth the name)."""

BLOCK_ROWS = 8192
"""Rows a run hands over at a time (``Simulator.run(on_block=...)``): a run's memory is
that of one block, however long the run."""


REDUCED_COLUMNS = tuple(q for q in ENSEMBLE_COLUMNS if q in BAND_QUANTITIES + PEAK_QUANTITIES + LEAST_QUANTITIES)
"""The row reactions that the reduction reads (:func:`ensemble_columns` of these names)."""


def _load_spectra(problem: Problem):
    """(a :class:`gaussopt.fatigue.LoadSpectra` of the problem's ``spectra`` section, whether
    its reactions need the full :func:`reaction_columns`, the :func:`ensemble_columns` a run
    needs), or (None, False, :data:`REDUCED_COLUMNS`) without one. The default reactions
    are those of a single run's ``reactions.csv``."""
    spec = problem.spectra
    if spec is None:
        return None, False, REDUCED_COLUMNS
    from ..fatigue import LoadSpectra, rounding_gates
    from .result import table_columns

    road = problem.disturbances is not None and problem.disturbances.road is not None
    reactions = spec.reactions_for(road, table_columns(problem)[1])
    full = not set(reactions) <= set(ENSEMBLE_COLUMNS)
    gates = rounding_gates(sum(problem.robot.static_loads()), reactions)
    names = REDUCED_COLUMNS if full else tuple(q for q in ENSEMBLE_COLUMNS if q in REDUCED_COLUMNS or q in reactions)
    return LoadSpectra(spec, reactions, psd=False, gates=gates), full, names


def spectra_del_columns(problem: Problem) -> list[str]:
    """The ``del_REACTION_mM`` columns of ``runs.csv`` for a problem's ``spectra`` section
    (in the order :func:`gaussopt.fatigue.run_columns` gives them), none without one."""
    spec = problem.spectra
    if spec is None:
        return []
    from ..fatigue import exponent_key
    from .result import table_columns

    road = problem.disturbances is not None and problem.disturbances.road is not None
    reactions = spec.reactions_for(road, table_columns(problem)[1])
    return [f"del_{r}_m{exponent_key(m)}" for r in reactions for m in spec.wohler_exponents]


class RunReducer:
    """Reduces a run to its :class:`RunOutcome` block by block, as the simulator hands its
    rows over: the row reactions of each block, the bands on the common grid, and the
    peaks, least values and final state, kept as the blocks come.

    The last row of each block is kept and put in front of the next one, so that a grid
    instant or the start of the peak window that falls on it is seen as in one array; a
    row seen twice changes no maximum or minimum, so the numbers are those of the whole run
    at once.
    """

    def __init__(self, job: RunJob, problem: Problem, sim: Simulator):
        self.job, self.problem, self.sim = job, problem, sim
        self.bands = {q: np.full(len(job.t_band), math.nan) for q in BAND_QUANTITIES}
        self.peaks: dict[str, float] = {}
        self.least: dict[str, float] = {}
        self.final: dict[str, float] = {}
        self.t_final = self.peak_from = self.peak_to = math.nan
        self.start = job.window.start
        """Start of the peak window [s]; None until the disturbance is found to act."""
        self.end = math.inf if job.window.end is None else job.window.end
        self.tol = 1e-9 * problem.simulation.dt
        self.h0: float | None = None
        self.tail: tuple[np.ndarray, dict[str, np.ndarray]] | None = None
        self.spectra, self.spectra_full, self.columns = _load_spectra(problem)
        """The run's :class:`gaussopt.fatigue.LoadSpectra` (None without a ``spectra``
        section), whether it needs more than :func:`ensemble_columns`, and the
        :func:`ensemble_columns` that the reduction and the spectra read."""

    def _disturbed(self, t: np.ndarray, series: dict[str, np.ndarray]) -> float | None:
        """Where the disturbance first acts, if it does in these rows (see
        :class:`PeakWindow`)."""
        dist = self.problem.disturbances
        if dist is None or dist.moving_payload is not None:
            return float(t[0])
        found = []
        if dist.road is not None and "s" in series:
            moved = self._road_onset(series["s"])
            if moved is not None:
                found.append(float(t[max(moved - 1, 0)]))
        if dist.payload is not None and dist.payload.time <= t[-1] + self.tol:
            found.append(float(dist.payload.time))
        return min(found) if found else None

    def _road_onset(self, s: np.ndarray) -> int | None:
        """The first of the distances ``s`` at which the road is :data:`ROAD_ONSET_M` off its
        height at the start, if one is: the heights are read in growing spans from the
        first, as far as that (each height is the road's under its own distance)."""
        road, a, span = self.sim.road, 0, 512
        while a < len(s):
            h = road.height(s[a : a + span])
            self.h0 = float(h[0]) if self.h0 is None else self.h0
            moved = np.flatnonzero(np.abs(h - self.h0) > ROAD_ONSET_M)
            if len(moved):
                return a + int(moved[0])
            a, span = a + span, 2 * span
        return None

    def _series(self, block) -> dict[str, np.ndarray]:
        """The columns of ``block.columns()`` that the reduction reads, the same numbers:
        the final state's, the bands' and the peaks', and ``z`` (also on a flat road, where
        ``columns()`` leaves it out: a payload-only ensemble reports it, 0), with the road
        state's ``s`` while the disturbance's start is still looked for. Of x and y only the
        last row (the final state's); the currents as they are (only their magnitudes are
        read)."""
        x = block.x
        col = lambda j: x[:, j] + 0.0  # noqa: E731 - as columns(): no negative zeros
        psi = col(2)
        V = col(5) * np.cos(psi) + col(6) * np.sin(psi)
        out = {"x": x[-1:, 0] + 0.0, "y": x[-1:, 1] + 0.0, "psi": psi, "V": V, "Omega": col(7),
               "i1": x[:, 10], "i2": x[:, 11]}
        if block.xr is not None:  # (on a flat road the body stays at z = 0)
            out["z"] = block.xr[:, 0] + 0.0
            if block.road is not None and self.start is None:
                out["s"] = block.xr[:, 2] + 0.0
        return out

    def add(self, block, reactions: dict[str, np.ndarray] | None = None) -> None:
        """Take a block of rows (a :class:`gaussopt.simulation.result.SimulationResult`),
        with its :func:`gaussopt.simulation.reactions.ensemble_columns` if they are at hand."""
        if not len(block.t):
            return
        if reactions is None:
            reactions = ensemble_columns(self.sim, block, self.columns)
        if self.spectra is not None:
            rows = reaction_columns(self.sim, block) if self.spectra_full else reactions
            self.spectra.feed({"t": block.t, **rows})
        series = {**self._series(block), **reactions}
        t = block.t
        if self.tail is not None:  # the previous block's last row in front
            t = np.concatenate([self.tail[0], t])
            series = {q: np.concatenate([self.tail[1][q], v]) for q, v in series.items()}
        tb, tol = self.job.t_band, self.tol
        sel = (tb >= t[0] - tol) & (tb <= t[-1] + tol)
        for q in BAND_QUANTITIES:
            self.bands[q][sel] = np.interp(tb[sel], t, series[q])
        if self.start is None:
            self.start = self._disturbed(t, series)
        if self.start is not None:
            inside = np.flatnonzero((t >= self.start - tol) & (t <= self.end + tol))
            if len(inside):
                a, b = inside[0], inside[-1] + 1
                if not math.isfinite(self.peak_from):
                    self.peak_from = float(t[a])
                self.peak_to = float(t[b - 1])
                for q in PEAK_QUANTITIES:
                    self.peaks[q] = max(self.peaks.get(q, -math.inf), float(np.max(np.abs(series[q][a:b]))))
                for q in LEAST_QUANTITIES:
                    self.least[q] = min(self.least.get(q, math.inf), float(np.min(series[q][a:b])))
        self.final = {q: float(series[q][-1]) for q in FINAL_QUANTITIES}
        self.t_final = float(t[-1])
        self.tail = (t[-1:].copy(), {q: v[-1:].copy() for q, v in series.items()})  # (a block may be a view)

    def outcome(self, out: RunOutcome, result) -> RunOutcome:
        """Fill ``out`` with the run's status (from its ``result``) and what was kept."""
        out.success, out.status, out.message = result.success, result.status, result.message
        out.t_final, out.peak_from, out.peak_to = self.t_final, self.peak_from, self.peak_to
        if math.isfinite(self.t_final):
            out.bands = self.bands
        out.peaks, out.least, out.final = dict(self.peaks), dict(self.least), dict(self.final)
        if self.spectra is not None:
            from ..fatigue import SpectraError

            try:
                out.spectra = self.spectra.finish().counts()
            except SpectraError:
                out.spectra = None  # it ended before spectra.from
        return out


def run_realisation(job: RunJob, should_stop: Callable[[], bool] | None = None,
                    share_start: bool = True) -> RunOutcome:
    """Simulate realisation ``job.index`` (seed ``job.seed``) and reduce it to a
    :class:`RunOutcome`, block by block (:class:`RunReducer`), resuming from the start that
    the realisations share where it is the run's own (:mod:`gaussopt.simulation.shared_start`;
    ``share_start`` False: never). Never raises for a failed run: it is reported in the
    outcome (an interrupted run has the status ``interrupted``)."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    out = RunOutcome(index=job.index, seed=job.seed, success=False, status="error")
    try:
        with _LOCK:
            problem = _problem(job.problem)
            sim, change = make_realisation(problem, job.seed)
            reducer = RunReducer(job, problem, sim)
            # the reducer reads each block during its call and keeps nothing of it, nor do the
            # spectra (LoadSpectra.feed copies what it keeps): views
            result, shared = run_realisation_rows(problem, sim, change, (job.problem.path, job.problem.digest),
                                                  BLOCK_ROWS, share_start, should_stop=should_stop,
                                                  on_block=reducer.add, block_views=True)
            out.start = "reused" if shared else "fallback"
            reducer.outcome(out, result)
    except Exception as exc:  # noqa: BLE001 - one broken run must not end the ensemble
        out.success, out.status = False, "error"
        out.message = f"{type(exc).__name__}: {exc}".splitlines()[0]
    _fill(out, job)
    out.wall_time_s = time.perf_counter() - wall0
    out.cpu_time_s = time.process_time() - cpu0
    return out


def _fill(out: RunOutcome, job: RunJob) -> None:
    """NaN for every value a run did not produce."""
    if not out.bands:
        out.bands = {q: np.full(len(job.t_band), math.nan) for q in BAND_QUANTITIES}
    for q in PEAK_QUANTITIES:
        out.peaks.setdefault(q, math.nan)
    for q in LEAST_QUANTITIES:
        out.least.setdefault(q, math.nan)
    for q in FINAL_QUANTITIES:
        out.final.setdefault(q, math.nan)


def lost_outcome(job: RunJob, message: str) -> RunOutcome:
    """The outcome of a run that its worker did not return (the worker died)."""
    out = RunOutcome(index=job.index, seed=job.seed, success=False, status="error", message=message)
    _fill(out, job)
    return out
