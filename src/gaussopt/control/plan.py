"""The plan a closed loop tracks, and the controller's model of the robot.

The plan is the ``optimize`` solve of the problem's ``target`` and ``optimize`` sections for
the nominal robot (:func:`gaussopt.problem.specs.nominal_problem`: no road, no payload, no
slip), or a previous ``optimize`` folder (``gaussopt track --plan DIR``). Besides its
voltages it carries

- the **nominal trajectory**: the reduced state z = (x, y, psi, V, Omega, i1, i2) that the
  controller's model (:class:`NominalModel`) predicts under the plan's voltages from the
  initial state, on a grid of at most :data:`NOMINAL_STEP`, continued past the plan's end
  with its last voltages (a horizon reaches beyond it). The MPC tracks its positions and
  the LQR is linearised along it, so that without disturbances both reproduce the plan;
- the **reference**: the target's position at the plan's timing (the target's time law, or
  the plan's progress s(t) for free timing), against which the tracking errors of every
  run are measured (``x_ref, y_ref``).

The controller knows the nominal model only: the robot's parameters of the problem file,
without the road, the payload, the seed or wheel slip.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..model.graph import Model, build_model
from ..optimal.dynamics import ReducedDynamics, build_reduced_dynamics
from ..optimal.flow import Flow, build_flow
from ..optimal.optimizer import Optimizer
from ..optimal.result import OptimizeResult
from ..optimal.targets import Target
from ..output.folders import FolderError, read_warm_start
from ..problem.robot import Robot
from ..problem.specs import (
    NOISE_KEYS, OptimizeSettings, Problem, TargetSpec, VoltageSchedule, nominal_problem,
)

NOMINAL_STEP = 5e-3
"""Largest step of the nominal trajectory's grid [s] (states between grid points are
interpolated linearly: an error of order step^2 |a| / 8, about 3 um at 1 m/s^2)."""
RK4_SUBSTEP = 2.5e-3
"""Largest RK4 substep of the controller's model [s]: half the electrical time constant
L/R = 5 ms of the shipped robot, where RK4 is accurate to a few 1e-3 of a current
transient's size (the flow's voltages are ramps, which excite none)."""
CHAIN = 256
"""Steps of the nominal trajectory per call of the accumulated flow."""
STATE_NAMES = NOISE_KEYS
"""The reduced state, in order: x, y [m], psi [rad], V [m/s], Omega [rad/s], i1, i2 [A]."""


class PlanError(ValueError):
    """A plan cannot be made or read: the one-line message names the file or section."""


# ---- the controller's model ------------------------------------------------------------


class NominalModel:
    """The nominal robot as the controller knows it: the reduced dynamics of
    :func:`gaussopt.optimal.dynamics.build_reduced_dynamics` (the step QP's KKT solve,
    with the smooth friction sign of width ``eps``), and RK4 flows of it built once per
    number of substeps.

    Parameters
    ----------
    robot : Robot
        The nominal robot (the problem file's parameters, no road, payload or slip).
    settings : OptimizeSettings
        The ``optimize`` section: its friction smoothing is the model's ``eps``.
    model : Model, optional
        The step QP's CasADi Functions (default: :func:`gaussopt.model.graph.build_model`).
    dyn : ReducedDynamics, optional
        The reduced dynamics of ``robot`` on ``model`` (default: built here).
    """

    def __init__(self, robot: Robot, settings: OptimizeSettings, model: Model | None = None,
                 dyn: ReducedDynamics | None = None):
        self.robot = robot
        self.settings = settings
        self.model = model if model is not None else build_model()
        self.dyn = dyn if dyn is not None else build_reduced_dynamics(self.model, robot)
        self.eps = settings.friction_smoothing
        """Width of the smooth friction sign [rad/s] (the ``optimize`` section's)."""
        self._flows: dict[int, Flow] = {}
        self._chains: dict[int, Any] = {}

    def flow(self, steps: int) -> Flow:
        """The RK4 flow with ``steps`` substeps (built on first use)."""
        if steps not in self._flows:
            self._flows[steps] = build_flow(self.dyn, steps)
        return self._flows[steps]

    def chain(self, steps: int):
        """:attr:`Flow.step` accumulated over :data:`CHAIN` steps (``mapaccum``), built on
        first use: a long trajectory is integrated chain by chain, so that no Function's
        size grows with the run's length."""
        if steps not in self._chains:
            self._chains[steps] = self.flow(steps).step.mapaccum(CHAIN)
        return self._chains[steps]

    @staticmethod
    def substeps(span: float) -> int:
        """RK4 substeps for a time span [s]: the fewest of at most :data:`RK4_SUBSTEP`."""
        return max(int(math.ceil(span / RK4_SUBSTEP - 1e-9)), 1)

    def predict(self, z: np.ndarray, voltages: Callable[[np.ndarray], np.ndarray], t0: float,
                span: float) -> np.ndarray:
        """The reduced state after ``span`` from ``z``, by one RK4 flow.

        Parameters
        ----------
        z : numpy.ndarray
            (7,) the reduced state at ``t0``.
        voltages : callable
            ``voltages(t) -> (n, 2)`` [V] at times t (n,) [s]; sampled at the substep
            nodes and taken linear in between.
        t0 : float
            Start time [s].
        span : float
            Time span [s]; ``z`` itself (a copy) when not positive.

        Returns
        -------
        numpy.ndarray
            (7,) the reduced state at ``t0 + span``.
        """
        if span <= 0.0:
            return np.asarray(z, dtype=float).copy()
        m = self.substeps(span)
        U = voltages(t0 + span * np.arange(m + 1) / m).T
        return np.array(self.flow(m).step(z, U, span, self.eps)).ravel()


def reduced_state(x: np.ndarray) -> np.ndarray:
    """The reduced state (7,) of a simulator state (eq. 4).

    Parameters
    ----------
    x : numpy.ndarray
        (12,) the simulator state (q, qdot, i1, i2): x, y [m], psi [rad], phi1, phi2
        [rad], their rates, i1, i2 [A].

    Returns
    -------
    numpy.ndarray
        (7,) (x, y, psi, V, Omega, i1, i2) with V = xdot cos psi + ydot sin psi [m/s] and
        Omega = psidot [rad/s].
    """
    c, s = math.cos(x[2]), math.sin(x[2])
    return np.array([x[0], x[1], x[2], x[5] * c + x[6] * s, x[7], x[10], x[11]])


def reduced_states(X: np.ndarray) -> np.ndarray:
    """:func:`reduced_state` of rows of states (n, 12): (7, n)."""
    c, s = np.cos(X[:, 2]), np.sin(X[:, 2])
    return np.vstack([X[:, 0], X[:, 1], X[:, 2], X[:, 5] * c + X[:, 6] * s, X[:, 7], X[:, 10], X[:, 11]])


# ---- the plan ----------------------------------------------------------------------------


@dataclass
class Plan:
    """The voltages a closed loop starts from, their nominal trajectory and the reference.
    Plain arrays (it is sent to the processes of an ensemble)."""

    schedule: VoltageSchedule
    """The plan's voltages (knots and hold)."""
    duration: float
    """T [s]: the plan's end, and the closed loop's length."""
    z0: np.ndarray
    """(7,) the initial reduced state."""
    t: np.ndarray
    """(n,) [s] the grid of the nominal trajectory, from 0 past T, uniform
    (:func:`nominal_trajectory`)."""
    z: np.ndarray
    """(7, n) the nominal trajectory on ``t``."""
    target: TargetSpec
    progress: tuple[np.ndarray, np.ndarray] | None = None
    """Free timing: (t (m,), s (m,)), the plan's progress along the path."""
    voltage_bound: float = 24.0
    """|U_k| <= this [V] (the ``optimize`` section's)."""
    current_bound: float = 20.0
    """|i_k| <= this [A]."""
    info: dict[str, Any] = field(default_factory=dict)
    """What the plan is: where from, IPOPT's status, iterations, solve time, its own tracking
    errors and its replay's deviation."""
    _target: Target | None = field(default=None, repr=False, compare=False)

    def __getstate__(self):
        """The plan's fields for pickling, without the target's CasADi Functions (rebuilt
        on first use where the plan is unpickled)."""
        state = dict(self.__dict__)
        state["_target"] = None
        return state

    def voltages(self, t: np.ndarray) -> np.ndarray:
        """The plan's voltages (n, 2) [V] at times t (n,) [s] (the last knot's after it)."""
        return self.schedule.at_many(np.asarray(t, dtype=float))

    def state(self, t: np.ndarray) -> np.ndarray:
        """The nominal trajectory (7, n) at times t (n,) [s], linear between grid points
        (held beyond the grid). The grid is uniform, so a time's interval is found by
        arithmetic: the cost does not grow with the plan's length."""
        t = np.asarray(t, dtype=float)
        n = self.t.size
        step = (self.t[-1] - self.t[0]) / (n - 1)
        u = np.clip((t - self.t[0]) / step, 0.0, n - 1.0)
        k = np.minimum(u.astype(int), n - 2)
        w = u - k
        return self.z[:, k] * (1.0 - w) + self.z[:, k + 1] * w

    def reference(self, t: np.ndarray) -> np.ndarray:
        """The target's position (n, 2) [m] at times t (n,) [s], at the plan's timing (at
        its end after T)."""
        if self._target is None:
            self._target = Target(self.target)
        t = np.asarray(t, dtype=float)
        if self.progress is None:
            return self._target.position(np.clip(t, 0.0, self.duration), self.duration)
        s = np.clip(np.interp(t, *self.progress), 0.0, 1.0)
        return self._target.sample_path(s)


def nominal_trajectory(nominal: NominalModel, schedule: VoltageSchedule, z0: np.ndarray,
                       t_end: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """The controller's model run under ``schedule`` on a uniform grid.

    The RK4 flow accumulated over :data:`CHAIN` grid steps (``mapaccum``), called chain by
    chain.

    Parameters
    ----------
    nominal : NominalModel
        The controller's model.
    schedule : VoltageSchedule
        The voltages [V].
    z0 : numpy.ndarray
        (7,) the reduced state at t = 0.
    t_end : float
        Where the grid reaches at least [s].
    step : float
        The grid's step [s].

    Returns
    -------
    t : numpy.ndarray
        (n,) the grid [s], from 0 to the first multiple of ``step`` at or past ``t_end``.
    z : numpy.ndarray
        (7, n) the reduced state on ``t``.
    """
    n = max(int(math.ceil(t_end / step - 1e-9)), 1)
    check_plan_size(n + 1, t_end, step)
    t = np.linspace(0.0, n * step, n + 1)
    sub = nominal.substeps(step)
    acc = nominal.chain(sub)
    frac = np.arange(sub + 1) / sub
    Z = np.empty((7, n + 1))
    Z[:, 0] = z0
    h, eps = np.full((1, CHAIN), step), np.full((1, CHAIN), nominal.eps)
    for a in range(0, n, CHAIN):
        b = min(a + CHAIN, n)
        tt = t[a] + step * np.arange(CHAIN + 1)  # a whole chain (the last one runs past t_end)
        U = schedule.at_many(tt).T  # (2, CHAIN + 1)
        # the voltages of each step at its substep nodes, side by side: (2, (sub + 1) CHAIN)
        nodes = U[:, :-1, None] + frac[None, None, :] * (U[:, 1:] - U[:, :-1])[:, :, None]
        out = np.array(acc(Z[:, a], nodes.reshape(2, -1), h, eps))
        Z[:, a + 1: b + 1] = out[:, : b - a]
    return t, Z


def check_plan_size(points: int, t_end: float, step: float) -> None:
    """Refuse a nominal trajectory of ``points`` points (to ``t_end`` [s], every ``step``
    [s]) that would take more than half the memory available, before any of it is made.

    Raises
    ------
    PlanError
        One line naming ``control.horizon`` (the trajectory reaches the last horizon past
        the plan's end) with the size it would take.
    """
    from ..runtime.memory import memory_available

    size = 8.0 * 7.0 * points  # the states; with their chain's nodes and a copy, three times that
    if 3.0 * size > 0.5 * memory_available():
        raise PlanError(f"control.horizon: expected a horizon (and delay) that the plan's nominal trajectory "
                        f"can hold in memory: to {t_end:.6g} s every {step:g} s it takes {points:,} points, "
                        f"{size / 1e9:.3g} GB")


def horizon_tail(period: float, horizon: float, delay: float) -> float:
    """How far past the plan's end the nominal trajectory must reach [s]: a horizon
    planned at the last control instant, plus the delay and a period.

    Parameters
    ----------
    period, horizon, delay : float
        The ``control`` section's period, horizon and delay [s].
    """
    return horizon + delay + 2.0 * period


def make_plan(problem: Problem, nominal: NominalModel, tail: float,
              progress: Callable[[str], None] | None = None) -> tuple[Plan, OptimizeResult]:
    """The optimize solve of ``problem`` for the nominal robot, and its :class:`Plan`.

    Parameters
    ----------
    problem : Problem
        A problem with a ``target`` section (its disturbances are left out:
        :func:`gaussopt.problem.specs.nominal_problem`).
    nominal : NominalModel
        The controller's model (its CasADi model is shared with the optimiser).
    tail : float
        How far past the plan's end the nominal trajectory goes [s] (:func:`horizon_tail`).
    progress : callable, optional
        Receives IPOPT's progress lines.

    Returns
    -------
    plan : Plan
        The plan; IPOPT's failure is reported in ``plan.info["success"]`` (the caller
        decides what to do with it).
    result : OptimizeResult
        The solve, with its replay in the exact simulator.
    """
    opt = Optimizer(nominal_problem(problem), model=nominal.model, progress=progress)
    result = opt.solve()  # with its replay (streamed when long: Optimizer.replay)
    deviation = result.replay.max_position_deviation_m if result.replay is not None else math.inf
    replay_deviation = deviation if math.isfinite(deviation) else None
    plan = _plan(problem, nominal, result.schedule(), result.duration, tail, _progress_of(result.grid),
                 opt.settings)
    emax, erms = result.tracking_errors()
    plan.info = {
        "source": "optimize",
        "success": result.success,
        "status": result.status,
        "iterations": result.iterations,
        "solve_time_s": result.solve_time_s,
        "duration_s": result.duration,
        "max_tracking_error_m": emax,
        "rms_tracking_error_m": erms,
        "replay_max_deviation_m": replay_deviation,
        "voltage_hold": result.hold,
        "voltage_knots": int(result.knots["t"].size),
    }
    return plan, result


def _progress_of(grid: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
    """The progress (t [s], s) of a free-timing solve's grid, or None for a fixed time law."""
    if "s" not in grid:
        return None
    return np.asarray(grid["t"], dtype=float), np.asarray(grid["s"], dtype=float)


def _plan(problem: Problem, nominal: NominalModel, schedule: VoltageSchedule, duration: float,
          tail: float, progress, settings: OptimizeSettings) -> Plan:
    """The :class:`Plan` of ``schedule``: its nominal trajectory from the problem's initial
    state to ``duration + tail`` [s], on the grid of :data:`NOMINAL_STEP`."""
    ini = problem.initial
    z0 = np.array([ini.x, ini.y, ini.psi, ini.V, ini.Omega, ini.i1, ini.i2], dtype=float)
    step = NOMINAL_STEP
    t, z = nominal_trajectory(nominal, schedule, z0, duration + tail, step)
    return Plan(schedule=schedule, duration=duration, z0=z0, t=t, z=z, target=problem.target,
                progress=progress, voltage_bound=settings.voltage_bound,
                current_bound=settings.current_bound)


PLAN_START_TOL = 1e-9
"""Largest difference [SI] between a plan folder's first state and the problem's initial
state (the folder's CSV holds every double exactly)."""


def plan_from_folder(folder: str | Path, problem: Problem, nominal: NominalModel, tail: float) -> Plan:
    """The :class:`Plan` of a previous ``gaussopt optimize`` folder for ``problem``.

    Parameters
    ----------
    folder : str or Path
        The folder: its ``voltages.csv``, ``trajectory.csv`` and ``summary.json`` are read.
    problem : Problem
        The problem the plan is for (its initial state must be the folder's first state,
        to :data:`PLAN_START_TOL`).
    nominal : NominalModel
        The controller's model, which gives the nominal trajectory.
    tail : float
        How far past the plan's end the nominal trajectory goes [s] (:func:`horizon_tail`).

    Returns
    -------
    Plan
        The plan, with ``info`` from the folder's ``summary.json``.

    Raises
    ------
    PlanError
        If the folder is not an optimize folder, its solve failed, or it starts elsewhere
        than the problem's initial state.
    """
    folder = Path(folder)
    try:
        run = read_warm_start(folder)
    except FolderError as exc:
        raise PlanError(f"--plan: {exc}") from None
    spath = folder / "summary.json"
    try:
        summary = json.loads(spath.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise PlanError(f"{spath}: expected the summary.json of a `gaussopt optimize` folder ({exc})") from None
    if not isinstance(summary, dict) or "voltage_hold" not in summary or "duration_s" not in summary:
        raise PlanError(f"{spath}: expected the summary.json of a `gaussopt optimize` folder (voltage_hold, duration_s)")
    if not summary.get("success", False):
        raise PlanError(f"{spath}: expected a successful optimisation, got status {summary.get('status')!r}")
    traj = run["trajectory"]
    if traj is None or not all(k in traj for k in ("t", *STATE_NAMES)):
        raise PlanError(f"{folder / 'trajectory.csv'}: expected the trajectory of a `gaussopt optimize` folder")
    knots = run["knots"]
    schedule = VoltageSchedule(tuple(map(float, knots["t"])), tuple(map(float, knots["U1"])),
                               tuple(map(float, knots["U2"])), hold=run["hold"])
    duration = float(summary["duration_s"])
    if not (math.isfinite(duration) and duration > 0.0):
        raise PlanError(f"{spath}: duration_s: expected a positive duration, got {summary['duration_s']!r}")
    ini = problem.initial
    for name in STATE_NAMES:
        want = getattr(ini, name)
        got = float(traj[name][0])
        if abs(got - want) > PLAN_START_TOL * max(1.0, abs(want)):
            raise PlanError(f"{folder / 'trajectory.csv'}: {name}: expected a plan from the problem's initial "
                            f"state ({problem.source}: initial.{name} = {want!r}), got {got!r}")
    settings = problem.optimize or OptimizeSettings()
    progress = (np.asarray(traj["t"]), np.asarray(traj["s"])) if "s" in traj else None
    plan = _plan(problem, nominal, schedule, duration, tail, progress, settings)
    plan.info = {
        "source": str(folder),
        "success": bool(summary.get("success")),
        "status": summary.get("status"),
        "iterations": summary.get("iterations"),
        "solve_time_s": summary.get("solve_time_s"),
        "duration_s": duration,
        "max_tracking_error_m": summary.get("max_tracking_error_m"),
        "rms_tracking_error_m": summary.get("rms_tracking_error_m"),
        "replay_max_deviation_m": summary.get("replay_max_deviation_m"),
        "voltage_hold": run["hold"],
        "voltage_knots": int(knots["t"].size),
    }
    return plan
