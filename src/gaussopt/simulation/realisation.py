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

import numpy as np

from ..model.calls import BufferedFunction
from ..model.compiled import compiled_by_source
from ..problem.files import load_problem
from ..problem.robot import PARAM_NAMES
from ..problem.specs import Problem
from .disturbances import LoadChange, eval_pieces, realise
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


_PROBLEMS: dict[tuple[str, str], Problem] = {}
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


_QP: dict = {}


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


class RowReactions:
    """What the ensemble keeps of the reactions, at every row of a run: ``F_lat``, ``R12``
    (= hypot(R12_x, R12_y)) and ``M12`` (eq. 19), the normal loads ``N1``, ``N2`` and the
    suspension force ``F_susp`` (eq. 17).

    They come from the model's own Functions, the normal loads
    (:attr:`gaussopt.model.Model.loads`) and the closed-form KKT solve
    (:attr:`gaussopt.model.Model.kkt_slip`), mapped over blocks of :data:`BLOCK` rows and
    compiled (loaded from the disk cache without building the maps); the multipliers are
    turned into reactions by the formulas of
    :func:`gaussopt.simulation.reactions.reaction_columns`, so the numbers are the same as
    in a run's ``reactions.csv`` (tested). Nothing else (Z, eq. 18, powers, energies) is
    computed.

    The road: a road model's loads take the road piece under each row
    (:meth:`gaussopt.simulation.disturbances.SampledRoad.pieces_at`), a row-wise input, as
    the report rows do; the flat model's two-point table is one shared input.
    """

    BLOCK = 1024

    def __init__(self, sim: Simulator):
        kind = sim.kind
        names = ["ensemble_loads", "ensemble_kkt", "ensemble_kkt_rolling"]
        self.flat = not kind.has_road
        self.payload = kind.payload

        def build():
            from ..model.graph import rolling_multipliers

            loads, kkt = sim.model.loads, sim.model.kkt_slip
            rolling = rolling_multipliers(kkt, kind.payload)
            inputs = loads.name_in()
            shared = [inputs.index("grid"), inputs.index("heights")] if "grid" in inputs else []
            lm = loads.map(names[0], "serial", self.BLOCK, shared, [])
            km = kkt.map(names[1], "serial", self.BLOCK, [], [])
            rm = rolling.map(names[2], "serial", self.BLOCK, [], [])
            return [loads, kkt, rolling, lm, km, rm]  # the maps' code calls the row Functions by name

        lib = compiled_by_source(f"gaussopt_ensemble{kind.tag}", f"ensemble rows v4: kind {kind}, map {self.BLOCK}, "
                                 "the flat model's grid and heights shared, rolling multipliers", names, build)
        self._loads, self._kkt = BufferedFunction(lib[names[0]]), BufferedFunction(lib[names[1]])
        self._rolling = BufferedFunction(lib[names[2]])

    def __call__(self, sim: Simulator, result, pieces: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The row reactions of ``result`` (made by ``sim``): dict of (n,) arrays [N, N m].
        ``pieces``: the road pieces under its rows (``sim.road.pieces_at(result.xr[:, 2])``),
        if the caller has them already.
        A block of rows in which both wheels roll and no contact slides (nearly all of
        them) takes its multipliers from the rolling specialisation of the KKT solve
        (:func:`gaussopt.model.graph.rolling_multipliers`: the same numbers, fewer
        operations); any other block from the general one."""
        n, B = len(result.t), self.BLOCK
        rp = result.rp if result.rp is not None else np.zeros((n, 6))
        rolls = ~(result.stuck.any(axis=1) | result.slip.any(axis=1))
        rows = [result.x, result.xr, result.params, rp, result.stuck.astype(float), result.sign,
                result.slip.astype(float), result.slip_sign]
        if not self.flat:
            rows.append(sim.road.pieces_at(result.xr[:, 2]) if pieces is None else pieces)
        N, F_b, lam = np.empty((2, n)), np.empty(n), np.empty((9, n))
        for a in range(0, n, B):
            b = min(a + B, n)
            x, xr, p, r, sigma, s, slip, vs, *piece = (_padded(c[a:b], B).T for c in rows)
            road = piece if piece else [sim.grid, sim.heights]
            Nb, Fb = self._loads(x, xr, p, *road, r)[0:2]
            if rolls[a:b].all():
                lam_b = self._rolling(x, p, Nb, s, vs, *([r] if self.payload else []))[0]
            else:
                lam_b = self._kkt(x, p, Nb, sigma, s, slip, vs, r)[1]
            N[:, a:b], F_b[a:b], lam[:, a:b] = Nb[:, : b - a], Fb.ravel()[: b - a], lam_b[:9, : b - a]
        # the formulas of reaction_columns (same order of operations: the same numbers)
        P = result.params.T
        l, mu = P[PARAM_NAMES.index("l")], P[PARAM_NAMES.index("mu")]
        psi = result.x[:, 2]
        c, sn = np.cos(psi), np.sin(psi)
        f1x, f1y, tau1, f2x, f2y, tau2 = lam[0], lam[1], lam[2], lam[3], lam[4], lam[5]
        R12_wx, R12_wy = -(f1x + f2x), -(f1y + f2y)
        ey_x, ey_y = -sn, c
        M12 = ((-l * ey_x) * (-f1y) - (-l * ey_y) * (-f1x)) + ((l * ey_x) * (-f2y) - (l * ey_y) * (-f2x)) - tau1 - tau2
        R12_x, R12_y = c * R12_wx + sn * R12_wy, -sn * R12_wx + c * R12_wy
        sliding = result.slip[:, 2]
        F_lat = np.where(sliding, -(mu * (N[0] + N[1])) * result.slip_sign[:, 2], lam[8])
        out = {"F_lat": F_lat, "R12": np.hypot(R12_x, R12_y), "M12": M12, "N1": N[0], "N2": N[1], "F_susp": F_b}
        return {k: v + 0.0 for k, v in out.items()}  # no negative zeros


def _padded(a: np.ndarray, rows: int) -> np.ndarray:
    """``a`` (m, k) with its last row repeated up to ``rows`` rows."""
    if len(a) == rows:
        return a
    return np.concatenate([a, np.repeat(a[-1:], rows - len(a), axis=0)])


_ROW_REACTIONS: dict = {}


def row_reactions(sim: Simulator, result, pieces: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """:class:`RowReactions` of ``result``, with the compiled maps of ``sim``'s model kind
    made once per process (``pieces``: see :meth:`RowReactions.__call__`)."""
    if sim.kind not in _ROW_REACTIONS:
        _ROW_REACTIONS[sim.kind] = RowReactions(sim)
    return _ROW_REACTIONS[sim.kind](sim, result, pieces)


ROAD_ONSET_M = 1e-6
"""A road acts once it is this far off its height at the start [m] (a micrometre: far above
the ringing of the smooth reading of its samples ahead of the first bump, far below any
road worth the name)."""

BLOCK_ROWS = 8192
"""Rows a run hands over at a time (``Simulator.run(on_block=...)``): a run's memory is
that of one block, however long the run."""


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

    def _disturbed(self, t: np.ndarray, series: dict[str, np.ndarray]) -> float | None:
        """Where the disturbance first acts, if it does in these rows (see
        :class:`PeakWindow`)."""
        dist = self.problem.disturbances
        if dist is None or dist.moving_payload is not None:
            return float(t[0])
        found = []
        if dist.road is not None and "h" in series:
            h = series["h"]
            self.h0 = float(h[0]) if self.h0 is None else self.h0
            moved = np.flatnonzero(np.abs(h - self.h0) > ROAD_ONSET_M)
            if len(moved):
                found.append(float(t[max(moved[0] - 1, 0)]))
        if dist.payload is not None and dist.payload.time <= t[-1] + self.tol:
            found.append(float(dist.payload.time))
        return min(found) if found else None

    def _series(self, block, pieces: np.ndarray | None) -> dict[str, np.ndarray]:
        """The columns of ``block.columns()`` that the reduction reads, the same numbers:
        the final state's, the bands' and the peaks', and ``z`` (also on a flat road, where
        ``columns()`` leaves it out: a payload-only ensemble reports it, 0), with a road
        ``h`` while the disturbance's start is still looked for, from ``pieces`` when given
        (those under the rows, which the row reactions read too)."""
        x = block.x + 0.0  # as columns(): no negative zeros
        psi = x[:, 2]
        V = x[:, 5] * np.cos(psi) + x[:, 6] * np.sin(psi)
        out = {"x": x[:, 0], "y": x[:, 1], "psi": psi, "V": V, "Omega": x[:, 7], "i1": x[:, 10], "i2": x[:, 11]}
        if block.xr is not None:  # (on a flat road the body stays at z = 0)
            xr = block.xr + 0.0
            out["z"] = xr[:, 0]
            if block.road is not None and self.start is None:
                s = xr[:, 2]
                out["h"] = eval_pieces(pieces, s)[0] if pieces is not None else block.road.height(s)
        return out

    def add(self, block, reactions: dict[str, np.ndarray] | None = None) -> None:
        """Take a block of rows (a :class:`gaussopt.simulation.result.SimulationResult`),
        with its :func:`row_reactions` if they are at hand."""
        if not len(block.t):
            return
        pieces = None
        if reactions is None:
            road = self.sim.road
            pieces = road.pieces_at(block.xr[:, 2]) if road is not None else None
            reactions = row_reactions(self.sim, block, pieces)
        series = {**self._series(block, pieces), **reactions}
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
        self.tail = (t[-1:], {q: v[-1:] for q, v in series.items()})

    def outcome(self, out: RunOutcome, result) -> RunOutcome:
        """Fill ``out`` with the run's status (from its ``result``) and what was kept."""
        out.success, out.status, out.message = result.success, result.status, result.message
        out.t_final, out.peak_from, out.peak_to = self.t_final, self.peak_from, self.peak_to
        if math.isfinite(self.t_final):
            out.bands = self.bands
        out.peaks, out.least, out.final = dict(self.peaks), dict(self.least), dict(self.final)
        return out


def run_realisation(job: RunJob, should_stop: Callable[[], bool] | None = None) -> RunOutcome:
    """Simulate realisation ``job.index`` (seed ``job.seed``) and reduce it to a
    :class:`RunOutcome`, block by block (:class:`RunReducer`). Never raises for a failed
    run: it is reported in the outcome (an interrupted run has the status ``interrupted``)."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    out = RunOutcome(index=job.index, seed=job.seed, success=False, status="error")
    try:
        with _LOCK:
            problem = _problem(job.problem)
            sim, change = make_realisation(problem, job.seed)
            reducer = RunReducer(job, problem, sim)
            sim_spec = problem.simulation
            result = sim.run(problem.initial, problem.voltages, sim_spec.duration, sim_spec.dt, name=problem.name,
                             load_change=change, should_stop=should_stop, on_block=reducer.add,
                             block_rows=BLOCK_ROWS)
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
