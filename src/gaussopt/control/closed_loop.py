"""Closed-loop tracking in the exact simulator, with the plan's open loop beside it.

One run (:meth:`Tracker.run`) of one disturbance realisation (seed):

1. the open loop: the plan's voltages in the exact simulator (the step QP with the
   problem's road, payload landing or drop, moving payload and slip, drawn from the seed);
2. the closed loop: the same realisation, with the controller called every control period
   through :meth:`gaussopt.simulation.simulator.Simulator.run`'s hook. At the control
   instant t it reads the simulator's state (reduced to z = (x, y, psi, V, Omega, i1, i2),
   plus the ``control.noise``, drawn from the seed), predicts it over the computation delay
   d with its model and the command in force, and sets the voltages from t + d on.

The voltages are **ramped**: the command is continuous and linear between its knots. The
MPC's first knot is the voltage in force at t + d and its next knots follow its
collocation's linear hold; the LQR ramps from the voltage in force to its new value at
t + d + P. So no command has a jump, whose 5 ms current transient the controller's
collocation could not represent.

If a solve fails, the command in force (the last good plan, shifted by the time that has
passed) goes on, and the failure is recorded in ``control.csv``; after
``control.max_failures`` failures in a row the run stops (status ``failed``) and keeps its
rows.

The tracking error is the distance of A from the target at the plan's timing,
``e = |(x, y) - (x_ref, y_ref)|`` [m], on every simulator row; its rms is the root of the
mean over the rows (a uniform grid).
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..output.atomic import atomic_write
from ..output.json_file import write_json
from ..output.tables import FLOAT_FORMAT, CsvStream
from ..problem.specs import (
    NOISE_KEYS, ControlSpec, OptimizeSettings, Problem, SimulationSettings, VoltageSchedule,
    nominal_problem, perturbed_sections,
)
from ..simulation.reactions import energy_balance, reaction_columns
from ..simulation.result import PLOT_ROWS, RowKeeper, SimulationResult, constraint_drift, summary
from ..simulation.simulator import Simulator, make_simulator
from .judgement import at_bound_rows, judge, plan_miss
from .lqr import LQR
from .mpc import MPC, MPCStep
from .plan import NominalModel, Plan, horizon_tail, make_plan, nominal_trajectory, reduced_state

NOISE_STREAM = 1
"""The state noise of a run with seed S is drawn from
``numpy.random.default_rng(numpy.random.SeedSequence(S, spawn_key=(NOISE_STREAM,)))``: a
stream apart from the road's ``default_rng(S)``, so that noise does not change the road."""

CONTROL_COLUMNS = ("t", "U1", "U2", "solve_time_s", "iterations", "status")
"""Columns of ``control.csv``, one row per control period: the control instant t [s], the
voltages [V] the command reaches at the end of the period's ramp (t + delay + period), the
controller's wall time [s] (reading the state to returning the voltages: noise,
prediction over the delay, warm start, solve), the solver's iterations, its status."""

OPEN_LOOP_COLUMNS = ("t", "x", "y", "psi", "V", "Omega", "i1", "i2", "U1", "U2", "x_ref", "y_ref")
"""Columns of ``open_loop.csv``: the plan's voltages under the same realisation."""


def noise_rng(seed: int) -> np.random.Generator:
    """The generator of a run's state noise (see :data:`NOISE_STREAM`)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(NOISE_STREAM,)))


# ---- the command in force ------------------------------------------------------------------


class Command:
    """The voltages in force: knots (times (n,), U (2, n)) [s, V], linear in between, the
    first and last values held outside them."""

    def __init__(self, times: np.ndarray, U: np.ndarray):
        self.times = np.asarray(times, dtype=float)
        self.U = np.asarray(U, dtype=float).reshape(2, -1)

    @classmethod
    def of(cls, schedule: VoltageSchedule) -> Command:
        """The command of a linear-hold schedule (a zero-order one is sampled at its knots
        and just before the next, which makes its steps steep ramps)."""
        t = np.asarray(schedule.times, dtype=float)
        U = np.vstack([schedule.U1, schedule.U2])
        if schedule.hold != "linear" and t.size > 1:
            eps = 1e-9 * max(1.0, float(t[-1]))
            t = np.sort(np.concatenate([t, t[1:] - eps]))
            U = schedule.at_many(t).T
        return cls(t, U)

    def at_many(self, t: np.ndarray) -> np.ndarray:
        """(n, 2) [V] at times t (n,)."""
        t = np.asarray(t, dtype=float)
        return np.column_stack([np.interp(t, self.times, self.U[0]), np.interp(t, self.times, self.U[1])])

    def at(self, t: float) -> np.ndarray:
        """(2,) [V] at time t."""
        return self.at_many(np.array([t]))[0]

    def splice(self, s: float, times: np.ndarray, U: np.ndarray) -> None:
        """From s on, the knots (times (m,), U (2, m)), the first at s."""
        keep = self.times < s
        self.times = np.concatenate([self.times[keep], times])
        self.U = np.hstack([self.U[:, keep], U])

    def trim(self, t: float) -> None:
        """Forget the knots before the last one at or before t (never read again)."""
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        if k > 0:
            self.times, self.U = self.times[k:], self.U[:, k:]

    def schedule(self, t: float) -> VoltageSchedule:
        """The simulator's schedule from t on (linear hold; a knot at 0 as the schedule
        needs, with the value at t)."""
        U_t = self.at(t)
        later = self.times > t
        times = [0.0] + ([t] if t > 0.0 else []) + self.times[later].tolist()
        U1 = [U_t[0]] * (2 if t > 0.0 else 1) + self.U[0, later].tolist()
        U2 = [U_t[1]] * (2 if t > 0.0 else 1) + self.U[1, later].tolist()
        return VoltageSchedule(tuple(times), tuple(U1), tuple(U2), hold="linear")


# ---- errors and the control log ------------------------------------------------------------


@dataclass
class ErrorStats:
    """Running tracking-error statistics over the rows of a run (fed block by block)."""

    rows: int = 0
    sum_sq: float = 0.0
    max: float = 0.0
    final: float = math.nan
    t_final: float = math.nan
    bound_rows: int = 0
    """The rows at which a voltage is at the bound (:func:`gaussopt.control.judgement.at_bound_rows`)."""

    def add(self, t: np.ndarray, e: np.ndarray, U: tuple[np.ndarray, np.ndarray, float] | None = None) -> None:
        """Add the rows at times t [s] with errors e [m]; ``U``: their (U1, U2) [V] and the bound [V]."""
        if len(t) == 0:
            return
        if U is not None:
            self.bound_rows += at_bound_rows(*U)
        self.rows += len(t)
        self.sum_sq += float(np.sum(e * e))
        self.max = max(self.max, float(np.max(e)))
        self.final, self.t_final = float(e[-1]), float(t[-1])

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_sq / self.rows) if self.rows else math.nan


def tracking_error(plan: Plan, t: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(e (n,), reference (n, 2)): the distance [m] of A from the target at the plan's
    timing."""
    ref = plan.reference(t)
    return np.hypot(x - ref[:, 0], y - ref[:, 1]), ref


@dataclass
class ControlLog:
    """The rows of ``control.csv`` (:data:`CONTROL_COLUMNS`)."""

    t: list[float] = field(default_factory=list)
    U1: list[float] = field(default_factory=list)
    U2: list[float] = field(default_factory=list)
    solve_time_s: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    success: list[bool] = field(default_factory=list)
    cpu_time_s: list[float] = field(default_factory=list)
    """The controller's CPU time per period [s] (not stretched by other processes)."""

    def add(self, t: float, U: np.ndarray, solve_time: float, iterations: int, status: str, ok: bool,
            cpu_time: float = math.nan) -> None:
        self.cpu_time_s.append(float(cpu_time))
        self.t.append(float(t))
        self.U1.append(float(U[0]))
        self.U2.append(float(U[1]))
        self.solve_time_s.append(float(solve_time))
        self.iterations.append(int(iterations))
        self.status.append(status)
        self.success.append(bool(ok))

    def __len__(self) -> int:
        return len(self.t)

    def columns(self) -> dict[str, np.ndarray]:
        """The numeric columns as arrays (``status`` as given)."""
        return {"t": np.array(self.t), "U1": np.array(self.U1), "U2": np.array(self.U2),
                "solve_time_s": np.array(self.solve_time_s),
                "iterations": np.array(self.iterations, dtype=int)}

    def solve_times(self, period: float, cpu: bool = False) -> tuple[dict[str, float], int]:
        """mean, p95 and max of the solve times [s] (wall, or with ``cpu`` the CPU times),
        and the deadline misses (periods whose solve took longer than the period)."""
        st = np.array(self.cpu_time_s if cpu else self.solve_time_s)
        if st.size == 0:
            return {"mean": math.nan, "p95": math.nan, "max": math.nan}, 0
        return ({"mean": float(st.mean()), "p95": float(np.percentile(st, 95)), "max": float(st.max())},
                int(np.sum(st > period)))

    def failures(self) -> tuple[int, int]:
        """(failed solves, longest run of failures in a row)."""
        worst = run = 0
        for ok in self.success:
            run = 0 if ok else run + 1
            worst = max(worst, run)
        return len(self.success) - sum(self.success), worst

    def write(self, path: Path) -> Path:
        """``control.csv``, atomically (floats at full precision)."""
        def write(fh) -> None:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(CONTROL_COLUMNS)
            for row in zip(self.t, self.U1, self.U2, self.solve_time_s, self.iterations, self.status):
                w.writerow([FLOAT_FORMAT % row[0], FLOAT_FORMAT % row[1], FLOAT_FORMAT % row[2],
                            FLOAT_FORMAT % row[3], str(row[4]), row[5]])

        return atomic_write(path, write)


# ---- the controller in the simulator's loop ------------------------------------------------


class ControlLoop:
    """The callable that :meth:`Simulator.run` calls every control period (see the module
    docstring): reads the state, adds the noise, predicts over the delay, asks the
    controller, splices its command, logs the period."""

    def __init__(self, controller, plan: Plan, nominal: NominalModel, control: ControlSpec,
                 rng: np.random.Generator | None):
        self.controller, self.plan, self.nominal, self.control = controller, plan, nominal, control
        self.rng = rng
        self.std = np.asarray(control.noise, dtype=float)
        self.command = Command.of(plan.schedule)
        self.log = ControlLog()
        self.fails = 0
        self.failure = ""
        """Why the run must stop (too many failed solves in a row), or empty."""

    def __call__(self, t: float, x: np.ndarray, xr: np.ndarray) -> VoltageSchedule:  # noqa: ARG002 - xr: the road is not known
        c0, p0 = time.perf_counter(), time.process_time()
        ctl, P, d = self.control, self.control.period, self.control.delay
        if self.controller is None:  # open loop: the plan's voltages
            self.log.add(t, self.plan.voltages(np.array([t + d + P]))[0], time.perf_counter() - c0, 0,
                         "open_loop", True, time.process_time() - p0)
            return self.plan.schedule
        z = reduced_state(x)
        if self.rng is not None and self.std.any():
            z = z + self.std * self.rng.standard_normal(7)
        s = t + d
        z_pred = self.nominal.predict(z, self.command.at_many, t, d)
        U_now = self.command.at(s)
        step: MPCStep = self.controller.step(s, z_pred, U_now)
        if step.success:
            self.command.splice(s, step.times, step.U)
            self.fails = 0
            status = step.status
        else:
            self.fails += 1
            status = f"failed: {step.status}"
        self.command.trim(t)
        sched = self.command.schedule(t)
        self.log.add(t, self.command.at(s + P), time.perf_counter() - c0, step.iterations, status, step.success,
                     time.process_time() - p0)
        if self.fails >= ctl.max_failures and not self.failure:
            # the run stops before its next step (this row is kept): see Tracker.run
            self.failure = (
                f"t = {t:.6g} s: {self.fails} {ctl.kind.upper()} solves in a row failed (the last: "
                f"{step.status}); the last good plan was kept until then (control.max_failures = "
                f"{ctl.max_failures})"
            )
        return sched


# ---- writing a track folder ------------------------------------------------------------------


class TrackWriter:
    """Streams a track run to its folder: ``trajectory.csv`` (the simulate columns and
    ``x_ref, y_ref``) and ``reactions.csv`` of the closed loop, ``open_loop.csv``, each to a
    hidden temporary file renamed when complete; then ``control.csv``, ``summary.json``
    and the figures (:meth:`finish`). Every k-th row is kept for the figures."""

    def __init__(self, out: str | Path, problem: Problem, sim: Simulator, plan: Plan, steps: int):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.problem, self.sim, self.plan = problem, sim, plan
        self.traj = CsvStream(self.out / "trajectory.csv")
        self.reac = CsvStream(self.out / "reactions.csv")
        self.open = CsvStream(self.out / "open_loop.csv")
        every = math.ceil((steps + 1) / PLOT_ROWS)
        self.keep_t, self.keep_r, self.keep_o = RowKeeper(every), RowKeeper(every), RowKeeper(every)
        self.drift = 0.0
        self.reaction_s = 0.0
        self.spectra = None
        """The closed loop's load spectra (:class:`gaussopt.simulation.run_spectra.RunSpectra`),
        fed every row, or None without a ``spectra`` section."""
        if problem.spectra is not None:
            from ..simulation.result import table_columns
            from ..simulation.run_spectra import RunSpectra

            self.spectra = RunSpectra(problem, table_columns(problem)[1])

    def add_closed(self, block: SimulationResult) -> None:
        cols = block.columns()
        _, ref = tracking_error(self.plan, cols["t"], cols["x"], cols["y"])
        cols["x_ref"], cols["y_ref"] = ref[:, 0], ref[:, 1]
        self.traj.append(cols)
        t1 = time.perf_counter()
        rc = reaction_columns(self.sim, block)
        self.reaction_s += time.perf_counter() - t1
        self.reac.append(rc)
        if self.spectra is not None:
            self.spectra.add(cols, rc)
        self.keep_t.add(cols)
        self.keep_r.add(rc)
        self.drift = max(self.drift, constraint_drift(self.sim, block))

    def add_open(self, block: SimulationResult) -> None:
        c = block.columns()
        _, ref = tracking_error(self.plan, c["t"], c["x"], c["y"])
        cols = {k: c[k] for k in OPEN_LOOP_COLUMNS[:-2]}
        cols["x_ref"], cols["y_ref"] = ref[:, 0], ref[:, 1]
        self.open.append(cols)
        self.keep_o.add(cols)

    def discard(self) -> None:
        for stream in (self.traj, self.reac, self.open):
            stream.discard()

    def _write_spectra(self, info: dict, figures: bool) -> list[Path]:
        """The closed loop's spectra files and ``info["spectra"]`` (a warning instead for a
        loop that ended before ``spectra.from``)."""
        from ..fatigue import SpectraError

        try:
            spectra = self.spectra.finish()
        except SpectraError as err:
            info.setdefault("warnings", []).append(f"no load spectra: {err}")
            return []
        info["spectra"], files = self.spectra.write(self.out, spectra, figures)
        return files

    def finish(self, result: "TrackResult", plots: bool = True) -> list[Path]:
        """Close the tables, write ``control.csv``, the figures and ``summary.json``; fill
        ``result.base`` (the simulate keys of the summary) and return the files."""
        closed = result.closed_run
        files = []
        for stream in (self.open, self.traj, self.reac):
            # stopped before the closed loop began: no table of it
            if stream.rows and (closed is not None or stream is self.open):
                files.append(stream.close())
            else:
                stream.discard()
        info = summary(self.problem, closed, self.sim) if closed is not None else {}
        info["max_constraint_residual"] = self.drift
        kt, kr = self.keep_t, self.keep_r
        info["t_end"] = kt.last["t"] if kt.last else 0.0
        if kt.last:
            info["final_state"] = {k: kt.last[k] for k in ("t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2")}
        if kr.first is not None and kr.last is not None and closed is not None and closed.rows_total > 1:
            ends = {k: np.array([kr.first[k], kr.last[k]]) for k in kr.first}
            info["energy_balance"] = energy_balance(ends, closed.load_energy)
        else:
            info["energy_balance"] = {}
        if self.spectra is not None and closed is not None:
            files += self._write_spectra(info, plots and closed.rows_total > 1)
        result.base = info
        result.timings["reactions"] = self.reaction_s
        files.append(result.log.write(self.out / "control.csv"))
        if plots and kt.last is not None and closed is not None and closed.rows_total > 1:
            t1 = time.perf_counter()
            files += result.plot(self.out, closed=kt.columns(), open_loop=self.keep_o.columns())
            from ..output.figures.run import plot_run  # matplotlib only when plotting

            files += plot_run(kt.columns(), self.out)
            result.timings["plots"] = time.perf_counter() - t1
        files.append(write_json(self.out / "summary.json", result.summary()))
        return files


# ---- the result -------------------------------------------------------------------------------


@dataclass
class TrackResult:
    """The outcome of one closed-loop run and its open loop (:meth:`Tracker.run`).

    ``closed``, ``open`` are the tracking-error statistics; ``log`` the control periods;
    ``closed_run``, ``open_run`` the simulations (all their rows when the run was kept in
    memory, the last block when it was streamed to ``folder``).
    """

    name: str
    source: str
    controller: str
    solver: str | None
    control: ControlSpec
    seed: int
    status: str
    success: bool
    message: str
    closed: ErrorStats
    open: ErrorStats
    log: ControlLog
    plan_info: dict[str, Any]
    duration: float
    dt: float
    open_status: str = "completed"
    open_message: str = ""
    closed_run: SimulationResult | None = field(default=None, repr=False)
    open_run: SimulationResult | None = field(default=None, repr=False)
    folder: Path | None = None
    """Where the run was streamed (None: kept in memory, :meth:`save` writes it)."""
    streamed: bool = False
    timings: dict[str, float] = field(default_factory=dict)
    base: dict[str, Any] = field(default_factory=dict, repr=False)
    """The keys ``gaussopt simulate`` writes (problem, derived, energy balance, ...), filled
    when the folder is written."""
    nominal: list[str] = field(default_factory=list)
    """The sections the plan left out (the nominal robot): ``disturbances``, ..."""
    problem: Problem | None = field(default=None, repr=False)
    simulator: Simulator | None = field(default=None, repr=False)
    plan: Plan | None = field(default=None, repr=False)
    plan_miss_m: float = math.nan
    """The plan's largest distance from its target [m] (:func:`gaussopt.control.judgement.plan_miss`)."""

    @property
    def complete(self) -> bool:
        """Both loops ran to their end (a diverged closed loop did)."""
        return self.status in ("completed", "diverged") and self.open_status == "completed"

    def summary(self) -> dict[str, Any]:
        """The content of ``summary.json``: the simulate keys of the closed loop (when the
        folder was written), then the tracking keys."""
        times, misses = self.log.solve_times(self.control.period)
        failed, in_a_row = self.log.failures()
        ratio = self.open.rms / self.closed.rms if self.closed.rms and self.closed.rms > 0 else math.nan
        ctl = self.control
        track = {
            "kind": "track",
            "name": self.name,
            "source": self.source,
            "status": self.status,
            "success": self.success,
            "message": self.message,
            "complete": self.complete,
            "controller": self.controller,
            "solver": self.solver,
            "seed": self.seed,
            "noise_seed": f"numpy.random.SeedSequence({self.seed}, spawn_key=({NOISE_STREAM},))",
            "rms_tracking_error_m": self.closed.rms,
            "max_tracking_error_m": self.closed.max,
            "final_error_m": self.closed.final,
            "open_loop_rms_tracking_error_m": self.open.rms,
            "open_loop_max_tracking_error_m": self.open.max,
            "open_loop_final_error_m": self.open.final,
            "improvement_rms": ratio,
            "solve_time_s": times,
            "solve_cpu_time_s": self.log.solve_times(self.control.period, cpu=True)[0],
            "deadline_misses": misses,
            "control_periods": len(self.log),
            "failed_solves": failed,
            "most_failed_in_a_row": in_a_row,
            "judgement": judge(self).as_dict(),
            "open_loop_status": self.open_status,
            "open_loop_message": self.open_message,
            "control": {
                "kind": ctl.kind, "period_s": ctl.period, "horizon_s": ctl.horizon,
                "intervals": ctl.intervals, "delay_s": ctl.delay,
                "noise": dict(zip(NOISE_KEYS, ctl.noise)), "solver": self.solver,
                "weights": None if ctl.weights is None else {"tracking": ctl.weights.tracking, "effort": ctl.weights.effort},
                "max_failures": ctl.max_failures,
                "voltages": "ramped: continuous, linear over each period from the value in force at t + delay",
            },
            "plan": self.plan_info,
            "planned_for": "the nominal robot" + (f" (without {', '.join(self.nominal)})" if self.nominal else ""),
            "duration": self.duration,
            "dt": self.dt,
            "timings_s": self.timings,
        }
        return {**self.base, **track}

    def columns(self) -> dict[str, np.ndarray]:
        """The closed loop's ``trajectory.csv`` columns (every row of an in-memory run)."""
        if self.closed_run is None or self.plan is None:
            raise ValueError("columns(): the result holds no closed-loop rows")
        cols = self.closed_run.columns()
        _, ref = tracking_error(self.plan, cols["t"], cols["x"], cols["y"])
        cols["x_ref"], cols["y_ref"] = ref[:, 0], ref[:, 1]
        return cols

    def plot(self, outdir, closed: dict | None = None, open_loop: dict | None = None) -> list[Path]:
        """Write the tracking figures into ``outdir``: ``tracking_path.png`` (closed and open
        loop against the target), ``tracking_error.png``, ``control_voltages.png`` and
        ``solve_times.png``."""
        from ..output.figures.tracking import plot_tracking  # matplotlib only when plotting

        if closed is None:
            closed = self.columns()
        if open_loop is None and self.open_run is not None and self.plan is not None:
            c = self.open_run.columns()
            _, ref = tracking_error(self.plan, c["t"], c["x"], c["y"])
            open_loop = {**{k: c[k] for k in OPEN_LOOP_COLUMNS[:-2]}, "x_ref": ref[:, 0], "y_ref": ref[:, 1]}
        target = None
        if self.plan is not None:
            tt = np.linspace(0.0, self.plan.duration, 2001)
            target = self.plan.reference(tt)
        return plot_tracking(
            closed, open_loop, {**self.log.columns(), "success": np.array(self.log.success)}, outdir,
            target_xy=target, period=self.control.period, controller=self.controller,
            voltage_bound=self.plan.voltage_bound if self.plan is not None else None,
        )

    def save(self, outdir: str | Path, plots: bool = True) -> list[Path]:
        """Write the track folder (the files ``gaussopt track --out`` writes) of a run kept
        in memory."""
        if self.streamed:
            raise ValueError(f"save(): this run was streamed to {self.folder}; its files are there")
        if self.closed_run is None or self.simulator is None or self.problem is None or self.plan is None:
            raise ValueError("save(): the result holds no rows")
        writer = TrackWriter(outdir, self.problem, self.simulator, self.plan, self.closed_run.steps)
        try:
            if self.open_run is not None:
                writer.add_open(self.open_run)
            writer.add_closed(self.closed_run)
        except BaseException:
            writer.discard()
            raise
        self.folder = Path(outdir)
        return writer.finish(self, plots=plots)


# ---- build once, run many ------------------------------------------------------------------


class Tracker:
    """A problem's closed loop, built once: the controller's model, the plan (made or
    given), the controller (its NLP or gains); then :meth:`run` per disturbance seed.

    Parameters
    ----------
    problem : Problem
        With a ``target``; ``control`` (default: the defaults of every key), ``optimize``,
        ``disturbances``, ``simulation.dt`` and ``seed`` are read.
    plan : Plan, optional
        A plan made before (:func:`gaussopt.control.plan.make_plan` or
        :func:`gaussopt.control.plan.plan_from_folder`); by default the optimize solve.
    control : ControlSpec, optional
        Replaces the problem's ``control`` section (the benchmark's variations).
    solver : str, optional
        Overrides ``control.solver``.
    plan_progress : callable, optional
        IPOPT's progress lines while planning.
    """

    def __init__(self, problem: Problem, plan: Plan | None = None, control: ControlSpec | None = None,
                 solver: str | None = None, plan_progress: Callable[[str], None] | None = None,
                 nominal: NominalModel | None = None):
        t0 = time.perf_counter()
        if problem.target is None:
            raise ValueError(f"{problem.source}: target: missing: `track` needs a target section")
        self.problem = problem
        self.control = control or problem.control or ControlSpec()
        self.settings = problem.optimize or OptimizeSettings()
        self.solver = (solver or self.control.solver) if self.control.kind == "mpc" else None
        nominal_robot = nominal_problem(problem).robot
        self.nominal = nominal if nominal is not None else NominalModel(nominal_robot, self.settings)
        tail = horizon_tail(self.control.period, self.control.horizon, self.control.delay)
        self.plan_result = None
        if plan is None:
            plan, self.plan_result = make_plan(problem, self.nominal, tail, progress=plan_progress)
        elif plan.t[-1] < plan.duration + tail - 1e-9:
            t, z = nominal_trajectory(self.nominal, plan.schedule, plan.z0, plan.duration + tail,
                                      float(plan.t[1] - plan.t[0]))
            plan = replace(plan, t=t, z=z)
        self.plan = plan
        self.plan_miss = plan_miss(plan)
        """The plan's largest distance from its target [m] (:func:`gaussopt.control.judgement.plan_miss`)."""
        self.dt = problem.simulation.dt if problem.simulation is not None else 1e-3
        self.duration = (problem.simulation.duration if problem.simulation is not None
                         and problem.simulation.duration is not None else plan.duration)
        self.control_steps = int(round(self.control.period / self.dt))
        self.timings = {"plan": time.perf_counter() - t0}
        t1 = time.perf_counter()
        self.controller = None
        if plan.info.get("success", True):
            self.controller = self._controller(self.control.kind)
        self.timings["controller_setup"] = time.perf_counter() - t1

    @property
    def plan_ok(self) -> bool:
        """Whether the plan's optimisation succeeded (its ``success``; True when it says nothing)."""
        return bool(self.plan.info.get("success", True))

    def _controller(self, kind: str):
        if kind == "mpc":
            return MPC(self.nominal, self.plan, self.control, self.settings, solver=self.solver)
        if kind == "lqr":
            return LQR(self.nominal, self.plan, self.control, self.settings)
        return None

    def run_problem(self) -> Problem:
        """The problem with its simulation section filled in (dt, the run's duration): the
        one the folder's summary describes."""
        return replace(self.problem, simulation=SimulationSettings(duration=self.duration, dt=self.dt))

    def run(self, seed: int | None = None, out: str | Path | None = None, plots: bool = True,
            keep: bool = True, should_stop: Callable[[], bool] | None = None,
            progress: Callable[[float], None] | None = None) -> TrackResult:
        """One realisation (``seed``, default the problem's, else 0): the open loop, then the
        closed loop.

        ``out``: stream the folder there while running (memory stays flat); else with
        ``keep`` the rows stay in memory (:meth:`TrackResult.save`), without it only the
        statistics (an ensemble's runs). ``should_stop`` is polled between steps; a stop
        ends the run as ``interrupted`` with what was computed."""
        if not self.plan_ok:
            raise ValueError("run(): the plan failed; see plan.info")
        wall0 = time.perf_counter()
        problem = self.problem
        seed = seed if seed is not None else (problem.seed if problem.seed is not None else 0)
        sim, change = make_simulator(problem, seed)
        steps = int(round(self.duration / self.dt))
        run_problem = self.run_problem()
        writer = TrackWriter(out, run_problem, sim, self.plan, steps) if out is not None else None
        stream = writer is not None or not keep
        closed, opened = ErrorStats(), ErrorStats()
        plan = self.plan

        def feeder(stats: ErrorStats, add: Callable | None):
            def on_block(block: SimulationResult) -> None:
                c = block.columns()
                e, _ = tracking_error(plan, c["t"], c["x"], c["y"])
                stats.add(c["t"], e, (c["U1"], c["U2"], plan.voltage_bound))
                if add is not None:
                    add(block)
            return on_block

        if self.controller is not None:
            self.controller.reset()  # a fresh start from the plan
        loop = ControlLoop(self.controller, plan, self.nominal, self.control, noise_rng(seed))

        def stop_closed() -> bool:  # the user's stop, or the controller's failures
            return bool(loop.failure) or (should_stop is not None and should_stop())

        timings = dict(self.timings)
        try:
            t1 = time.perf_counter()
            res_open = sim.run(problem.initial, plan.schedule, self.duration, self.dt, name=problem.name,
                               load_change=change, should_stop=should_stop,
                               on_block=feeder(opened, writer.add_open if writer else None) if stream else None)
            timings["open_loop"] = time.perf_counter() - t1
            if not stream:
                feeder(opened, None)(res_open)
            res_closed = None
            if res_open.status != "interrupted":
                t1 = time.perf_counter()
                res_closed = sim.run(problem.initial, plan.schedule, self.duration, self.dt, name=problem.name,
                                     load_change=change, should_stop=stop_closed, progress=progress,
                                     controller=loop, control_steps=self.control_steps,
                                     on_block=feeder(closed, writer.add_closed if writer else None) if stream else None)
                timings["closed_loop"] = time.perf_counter() - t1
                if not stream:
                    feeder(closed, None)(res_closed)
        except BaseException:
            if writer is not None:
                writer.discard()
            raise
        if res_closed is None:
            status, success, message = "interrupted", False, "interrupted by the user (during the open loop)"
        elif loop.failure and res_closed.status == "interrupted":
            status, success, message = "failed", False, loop.failure
            res_closed.status, res_closed.message = status, message
        else:
            status, success, message = res_closed.status, res_closed.success, res_closed.message
        timings["total"] = time.perf_counter() - wall0
        result = TrackResult(
            name=problem.name, source=problem.source, controller=self.control.kind, solver=self.solver,
            control=self.control, seed=seed, status=status, success=success, message=message,
            closed=closed, open=opened, log=loop.log, plan_info=dict(plan.info), duration=self.duration,
            dt=self.dt, open_status=res_open.status, open_message=res_open.message,
            closed_run=res_closed, open_run=res_open, folder=Path(out) if out is not None else None,
            streamed=writer is not None, timings=timings, nominal=list(perturbed_sections(problem)),
            problem=run_problem, simulator=sim, plan=plan, plan_miss_m=self.plan_miss,
        )
        verdict = judge(result)
        if verdict.diverged:
            result.status, result.success, result.message = "diverged", False, verdict.message
        if writer is not None:
            if res_closed is None:  # interrupted before the closed loop: an empty closed loop
                result.closed_run = None
            writer.finish(result, plots=plots)
        elif not keep:
            result.closed_run = result.open_run = None
            result.simulator = None
        return result


def track(problem: Problem | str | Path, *, plan: Plan | str | Path | None = None, seed: int | None = None,
          out: str | Path | None = None, plots: bool = True, control: ControlSpec | None = None,
          solver: str | None = None, should_stop: Callable[[], bool] | None = None,
          progress: Callable[[float], None] | None = None) -> TrackResult:
    """Plan (or read ``plan``), then run the closed loop and the open loop of one
    disturbance realisation.

    Parameters
    ----------
    problem : Problem, or a problem file or the name of a shipped problem
        With a ``target`` (and usually ``control`` and ``disturbances``) section.
    plan : Plan or a path, optional
        A plan, or the folder of a previous ``gaussopt optimize`` of the problem.
    seed : int, optional
        The realisation (default: the problem's ``seed``, else 0).
    out : path, optional
        Stream the folder there; else the rows stay in memory (:meth:`TrackResult.save`).
    control, solver : optional
        Replace the problem's ``control`` section, or its ``solver``.

    Returns
    -------
    TrackResult

    Raises
    ------
    gaussopt.control.plan.PlanError
        On a plan folder that does not fit the problem.
    """
    from ..problem.files import load_problem

    from .plan import plan_from_folder

    if not isinstance(problem, Problem):
        problem = load_problem(problem)
    ctl = control or problem.control or ControlSpec()
    settings = problem.optimize or OptimizeSettings()
    nominal = NominalModel(nominal_problem(problem).robot, settings)
    if plan is not None and not isinstance(plan, Plan):
        plan = plan_from_folder(plan, problem, nominal, horizon_tail(ctl.period, ctl.horizon, ctl.delay))
    tracker = Tracker(problem, plan=plan, control=control, solver=solver, nominal=nominal)
    if not tracker.plan_ok:
        raise ValueError(f"{problem.source}: the plan failed ({tracker.plan.info.get('status')})")
    return tracker.run(seed, out=out, plots=plots, should_stop=should_stop, progress=progress)
