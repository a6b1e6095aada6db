"""Motor-voltage optimisation by direct collocation, and the replay that checks it.

The way through::

    problem = load_problem("problems/figure_eight.yaml")
    opt = Optimizer(problem)            # builds the NLP and the IPOPT solver once
    result = opt.solve()                # OptimizeResult: IPOPT status, arrays, replay
    result.summary()["replay_max_deviation_m"]

:class:`Optimizer` builds a :class:`gaussopt.collocation.Transcription` of the problem
(the dynamics are the step QP's closed-form KKT solve, :attr:`gaussopt.model.Model.accel`)
and an IPOPT solver; :meth:`Optimizer.solve` makes the first guess, solves (twice by
default: first with a wider friction sign, see :data:`WARM_START_IPOPT`) and replays
the optimised voltages in the exact simulator (:class:`gaussopt.simulate.Simulator`,
dt = 1 ms, stick and breakaway included) from the same initial state.

The first guess is a kinematic inverse of the target: the speed, yaw rate and their rates
along the target (:meth:`gaussopt.targets.Target.reference`); the currents that give those
accelerations and the voltages that give those currents are solved from the same reduced
dynamics (they are affine in the currents and in the voltages). It is dynamically
consistent up to the discretisation, which is what lets IPOPT converge in a few
iterations. ``guess: simulation`` instead simulates these feedforward voltages open loop
and starts from the simulated states.

Problem file
------------
A problem with a ``target`` section (and optionally ``optimize``; ``robot`` and
``initial`` as for ``simulate``; no ``voltages``/``simulation`` needed)::

    target:
      kind: figure_eight        # line | circle | figure_eight | lane_change | waypoints
      amplitude: 2.0            # [m]
      duration: 20.0            # [s]
      ramp_up: 2.0              # [s] optional, C3 start from rest (ramp_down: stop)
    optimize:
      intervals: 100
      degree: 3
      scheme: legendre          # legendre | radau | hermite_simpson
      voltage_bound: 24.0
      current_bound: 20.0
      weights: {tracking: 100.0, effort: 0.0001}

``target`` keys (see :mod:`gaussopt.targets` for the paths):

====================  ======================================================  ============
key                   meaning                                                 default
====================  ======================================================  ============
kind                  line, circle, figure_eight, lane_change, waypoints      waypoints if
                                                                              given
timing                fixed (a time law) or free (the solver picks s(t), T)   fixed
duration              T [s] (fixed: required for shapes; free: first guess)   -
ramp_up, ramp_down    C3 ramps of the progress at the start / end [s]         0
origin, rotation      rigid placement of a shape: [x, y] [m], angle [rad]     [0, 0], 0
length                line, lane_change: length along x [m]                   required
radius, direction     circle: radius [m], left or right                       -, left
turns                 circle, figure_eight: number of turns / loops           1
amplitude             figure_eight: A [m]                                     required
offset, transition    lane_change: lateral offset [m] (+ left), length of     required
                      the move [m]
waypoints             fixed: [[t, x, y], ...] (t from 0, increasing);         -
                      free: [[x, y], ...]
min_duration,         free timing: bounds of T [s]                            T/20, 20 T
max_duration
====================  ======================================================  ============

``optimize`` keys:

====================  ======================================================  ============
key                   meaning                                                 default
====================  ======================================================  ============
intervals             N                                                       100
degree                collocation degree (Legendre, Radau; HS is cubic)       3
scheme                legendre, radau, hermite_simpson                        legendre
voltage_hold          linear (continuous, piecewise linear) or zero_order     linear
voltage_bound         |U_k| <= [V] at every knot                            24
current_bound         |i_k| <= [A] at every collocation point               20
weights.tracking      int |p - p_ref|^2 dt  [1/(m^2 s)]                      100
weights.effort        int |U|^2 dt  [1/(V^2 s)]                               1e-4
weights.energy        int (U1 i1 + U2 i2) dt  [1/J]                           0
weights.final_time    T [1/s] (free timing only)                              1 if free
final                 final-state equalities, a subset of x, y, psi, V,       {}
                      Omega, i1, i2 (free timing also ends at the path's end)
lateral_friction      mu: |F_lat| <= mu (N1 + N2) at every collocated point   none
                      (no skid; F_lat is lam[8] of the step QP)
friction_smoothing    eps [rad/s] of the friction sign tanh(phi'/eps)         0.01
friction_smoothing_   eps [rad/s] of a first solve (continuation): the solve  10 x
start                 at friction_smoothing starts from its solution and      friction_
                      multipliers; not above friction_smoothing: one solve    smoothing
guess                 target (kinematic inverse) or simulation                target
max_iterations        IPOPT max_iter                                          500
tolerance             IPOPT tol                                               1e-6
ipopt                 further IPOPT options, passed as they are               {}
====================  ======================================================  ============

With a linear hold the first voltage knot is fixed to the value that keeps the currents
steady at t = 0 (di/dt = 0 from the initial state); any other value would start a 5 ms
current transient that the collocation cannot represent. The caster load is static in
this model (m1 g a / b > 0 whenever a < b, which the loader checks), so it needs no
constraint.

Outputs (``gaussopt optimize PROBLEM --out DIR``): ``voltages.csv`` (``t, U1, U2``, the
knots, full precision), ``trajectory.csv`` (the simulate columns on the collocation grid,
plus ``phi1dot, phi2dot``, the target ``x_ref, y_ref`` and, for free timing, ``s``),
``summary.json`` (:meth:`OptimizeResult.summary`) and the figures ``path.png``,
``voltages.png``, ``currents.png`` (``lateral_force.png`` with a no-skid constraint).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import casadi as ca
import numpy as np

from .collocation import (
    PROGRESS, SCHEMES, STATE_NAMES, Scaling, Transcription, build_reduced_dynamics,
    make_scheme,
)
from .model import Model, build_model
from .problem import Problem, VoltageSchedule
from .simulate import Simulator
from .targets import Target

HOLDS = ("linear", "zero_order")
GUESSES = ("target", "simulation")

DEFAULT_IPOPT: dict[str, Any] = {
    "linear_solver": "mumps",
    "mumps_permuting_scaling": 0,
    "mumps_pivot_order": 2,
    "mu_strategy": "adaptive",
    "nlp_scaling_method": "none",
    "tol": 1e-6,
    "acceptable_tol": 1e-4,
    "max_iter": 500,
    "print_level": 0,
    "sb": "yes",
}
"""IPOPT options (chosen and measured in ``scripts/bench_optimize.py``):

- ``linear_solver mumps``: the one bundled with CasADi;
- ``mumps_permuting_scaling 0``: no MC64 permutation in MUMPS's analysis. Its automatic
  choice makes the analysis superlinear in N (figure eight, N = 800: 1.17 s of a 2.8 s
  solve, against 0.18 s without); the KKT matrices here need no such permutation, and the
  optima do not change (turning MUMPS's scaling off as well, ``mumps_scaling 0``, moves the
  free-timing example to another local optimum, 0.5 % worse);
- ``mu_strategy adaptive``: the barrier parameter follows the progress (fewer iterations
  than the monotone default from a good first guess);
- ``nlp_scaling_method none``: the transcription is scaled by hand; IPOPT's gradient-based
  scaling would rescale the rows from the first iterate's gradients;
- ``tol 1e-6``: the collocation equations (scaled to order one) then hold to about 1e-6 of
  their scales, far below the discretisation error (the replay deviation does not change
  from 1e-6 to 1e-8, and the figure-eight needs 6 iterations instead of 18: the last ones
  only polish the creeping start and stop, where the smooth friction sign is steep).
  The convergence-order tests use 1e-12.
"""

WARM_START_IPOPT: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "mu_strategy": "monotone",
    "mu_init": 1e-9,
    "warm_start_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
}
"""IPOPT options of the second stage of the friction-smoothing continuation (on top of
the others), which starts from the first stage's solution and multipliers: a barrier
parameter already at its end value, and no push of the start away from the bounds.

Why a continuation (measured in ``scripts/bench_optimize.py``): at eps = 0.01 rad/s the
friction sign tanh(phi'/eps) is steep where the robot starts and stops, the Hessian is
indefinite there, and the iterations grow with N as the mesh resolves the layer (figure
eight: 5 at N = 25, 13 at N = 400). At 10 eps they stay at 4 to 6 for every N, and the
warm solve at eps then takes 2 to 7 (13 at N = 50), so the solve time is linear in N. It also takes the shipped
free-timing and lane-change problems from 58 and 44 iterations to 19 and 18. The
second stage needs these options: from the same solution with IPOPT's adaptive barrier it
takes 10 to 20 iterations (the barrier restarts at mu = 0.1 and leaves the solution)."""

REPLAY_DT = 1e-3
"""Time step of the replay in the exact simulator [s]."""


class OptimizeError(RuntimeError):
    """The optimiser could not be set up or run (not an IPOPT failure, which is reported in
    the result)."""


# ---- settings: the `optimize` section of a problem file -----------------------------------


@dataclass(frozen=True)
class Weights:
    """Objective weights. J = tracking * int |p - p_ref|^2 dt + effort * int |U|^2 dt
    + energy * int (U1 i1 + U2 i2) dt + final_time * T."""

    tracking: float = 100.0
    """[1/(m^2 s)]"""
    effort: float = 1e-4
    """[1/(V^2 s)]"""
    energy: float = 0.0
    """[1/J]"""
    final_time: float | None = None
    """[1/s]; None: 1 for free timing, 0 for fixed timing."""

    def effective_final_time(self, free: bool) -> float:
        if self.final_time is None:
            return 1.0 if free else 0.0
        return self.final_time


FINAL_KEYS = ("x", "y", "psi", "V", "Omega", "i1", "i2")


@dataclass(frozen=True)
class OptimizeSettings:
    """The ``optimize`` section (see the README for each key)."""

    intervals: int = 100
    degree: int = 3
    scheme: str = "legendre"
    voltage_hold: str = "linear"
    voltage_bound: float = 24.0
    """|U_k| <= this [V]."""
    current_bound: float = 20.0
    """|i_k| <= this [A] at every point."""
    weights: Weights = field(default_factory=Weights)
    final: dict[str, float] = field(default_factory=dict)
    """Final-state equalities (a subset of :data:`FINAL_KEYS`) [SI]."""
    lateral_friction: float | None = None
    """mu: |F_lat| <= mu (N1 + N2) at every collocated point (no skid), or None."""
    friction_smoothing: float = 1e-2
    """eps [rad/s] of the smooth friction sign tanh(phi'/eps)."""
    friction_smoothing_start: float | None = None
    """eps [rad/s] of a first solve that the solve at ``friction_smoothing`` is warm-started
    from (continuation); None: 10 x ``friction_smoothing``. Not above it: one solve."""
    guess: str = "target"
    max_iterations: int = 500
    tolerance: float = 1e-6
    ipopt: dict[str, Any] = field(default_factory=dict)
    """Further IPOPT options, passed as they are."""


def parse_optimize(node: Any, src: str, path: str) -> OptimizeSettings:
    """Validate the ``optimize`` section of a problem file.

    Raises
    ------
    gaussopt.problem.ProblemError
        One line naming the file, the key and what was expected.
    """
    from .problem import _expected, _Field, _fields, _join, _mapping, _number

    keys = ("intervals", "degree", "scheme", "voltage_hold", "voltage_bound", "current_bound",
            "weights", "final", "lateral_friction", "friction_smoothing", "friction_smoothing_start", "guess",
            "max_iterations", "tolerance", "ipopt")
    _mapping(node, src, path, (), keys)

    def integer(key, lo, hi, default):
        if key not in node:
            return default
        v = node[key]
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise _expected(src, _join(path, key), f"an integer in [{lo}, {hi}]", v)
        return v

    def choice(key, options, default):
        v = node.get(key, default)
        if v not in options:
            raise _expected(src, _join(path, key), f"one of: {', '.join(options)}", v)
        return v

    num = _fields(
        {k: node[k] for k in ("voltage_bound", "current_bound", "friction_smoothing", "friction_smoothing_start",
                              "tolerance") if k in node},
        src, path,
        {"voltage_bound": _Field("positive", "[V]", 24.0), "current_bound": _Field("positive", "[A]", 20.0),
         "friction_smoothing": _Field("positive", "eps [rad/s]", 1e-2),
         "friction_smoothing_start": _Field("positive", "eps [rad/s]", -1.0),
         "tolerance": _Field("positive", "IPOPT tol [-]", 1e-6)},
    )
    scheme = choice("scheme", SCHEMES, "legendre")
    degree = integer("degree", 1, 9, 3)
    if scheme == "hermite_simpson" and "degree" in node and degree != 3:
        raise _expected(src, _join(path, "degree"), "3 or no degree (Hermite-Simpson is cubic)", node["degree"])
    w = _fields(node.get("weights", {}), src, _join(path, "weights"), {
        "tracking": _Field("nonnegative", "[1/(m^2 s)]", 100.0),
        "effort": _Field("nonnegative", "[1/(V^2 s)]", 1e-4),
        "energy": _Field("nonnegative", "[1/J]", 0.0),
        "final_time": _Field("nonnegative", "[1/s]", -1.0),
    })
    if w["final_time"] < 0.0:  # not given
        w["final_time"] = None
    final: dict[str, float] = {}
    if "final" in node:
        fpath = _join(path, "final")
        _mapping(node["final"], src, fpath, (), FINAL_KEYS)
        final = {k: _number(v, src, _join(fpath, k)) for k, v in node["final"].items()}
    mu = None
    if "lateral_friction" in node:
        mu = _fields({"lateral_friction": node["lateral_friction"]}, src, path,
                     {"lateral_friction": _Field("positive", "mu [-]")})["lateral_friction"]
    ipopt: dict[str, Any] = {}
    if "ipopt" in node:
        ipath = _join(path, "ipopt")
        _mapping(node["ipopt"], src, ipath, (), tuple(node["ipopt"]) if isinstance(node["ipopt"], dict) else ())
        for k, v in node["ipopt"].items():
            if isinstance(v, bool) or not isinstance(v, (int, float, str)):
                raise _expected(src, _join(ipath, k), "a number or a string (an IPOPT option)", v)
            ipopt[k] = v
    return OptimizeSettings(
        intervals=integer("intervals", 1, 100_000, 100),
        degree=degree if scheme != "hermite_simpson" else 3,
        scheme=scheme,
        voltage_hold=choice("voltage_hold", HOLDS, "linear"),
        voltage_bound=num["voltage_bound"],
        current_bound=num["current_bound"],
        weights=Weights(**w),
        final=final,
        lateral_friction=mu,
        friction_smoothing=num["friction_smoothing"],
        friction_smoothing_start=num["friction_smoothing_start"] if num["friction_smoothing_start"] > 0 else None,
        guess=choice("guess", GUESSES, "target"),
        max_iterations=integer("max_iterations", 1, 100_000, 500),
        tolerance=num["tolerance"],
        ipopt=ipopt,
    )


def check_problem(parsed: dict[str, Any], src: str) -> None:
    """Checks across the ``target``, ``optimize`` and ``initial`` sections."""
    from .problem import ProblemError

    target: Target | None = parsed.get("target")
    settings: OptimizeSettings | None = parsed.get("optimize")
    if target is None:
        return
    if parsed.get("disturbances") is not None:
        raise ProblemError(
            f"{src}: disturbances: expected no disturbances in a problem with a target (the "
            "optimiser plans for the nominal robot on a flat road), got a disturbances section"
        )
    robot = parsed.get("robot")
    if robot is not None and getattr(robot, "slip_friction", 0.0) > 0.0:
        raise ProblemError(
            f"{src}: robot.slip_friction: expected 0 in a problem with a target (the optimiser "
            f"assumes rolling without slip, eq. 2), got {robot.slip_friction!r}"
        )
    if settings is None:
        settings = OptimizeSettings()
    if (settings.weights.final_time or 0.0) > 0.0 and not target.free:
        raise ProblemError(
            f"{src}: optimize.weights.final_time: expected 0 for a target with fixed timing "
            f"(the final time is fixed), got {settings.weights.final_time!r}"
        )
    init = parsed.get("initial")
    for name, value in (("i1", getattr(init, "i1", 0.0)), ("i2", getattr(init, "i2", 0.0))):
        if abs(value) > settings.current_bound:
            raise ProblemError(
                f"{src}: initial.{name}: expected |{name}| <= optimize.current_bound = "
                f"{settings.current_bound!r}, got {value!r}"
            )
    for name in ("i1", "i2"):
        if name in settings.final and abs(settings.final[name]) > settings.current_bound:
            raise ProblemError(
                f"{src}: optimize.final.{name}: expected |{name}| <= optimize.current_bound = "
                f"{settings.current_bound!r}, got {settings.final[name]!r}"
            )


def settings_of(problem: Problem) -> OptimizeSettings:
    return getattr(problem, "optimize", None) or OptimizeSettings()


# ---- the result --------------------------------------------------------------------------


@dataclass
class Replay:
    """The optimised voltages run through the exact simulator."""

    success: bool
    message: str
    max_position_deviation_m: float
    max_heading_deviation_rad: float
    columns: dict[str, np.ndarray]
    """The simulator's columns (every REPLAY_DT)."""
    position_deviation: np.ndarray
    """(npts,) |p_sim - p_colloc| [m] on the collocation grid."""
    heading_deviation: np.ndarray
    """(npts,) |psi_sim - psi_colloc| [rad] on the collocation grid."""
    wall_time_s: float
    simulation: Any = None
    """The :class:`gaussopt.simulate.SimulationResult` of the replay."""


@dataclass
class OptimizeResult:
    """The outcome of :meth:`Optimizer.solve`.

    ``grid`` holds the collocation trajectory: ``t`` (n,) and the reduced state, wheel
    angles, voltages and the target at every point (see :meth:`columns`); ``knots`` the
    voltage knots ``t, U1, U2``. ``success`` is IPOPT's (Solve_Succeeded or
    Solved_To_Acceptable_Level).
    """

    name: str
    success: bool
    status: str
    iterations: int
    solve_time_s: float
    setup_time_s: float
    objective: float
    objective_terms: dict[str, float]
    grid: dict[str, np.ndarray]
    knots: dict[str, np.ndarray]
    hold: str
    duration: float
    settings: OptimizeSettings
    scheme: str
    degree: int
    intervals: int
    w: np.ndarray
    """The scaled decision vector (the best iterate)."""
    max_violation: float
    """Largest constraint violation at the returned point (scaled units)."""
    most_violated: dict[str, Any]
    hint: str = ""
    replay: Replay | None = None
    lateral: np.ndarray | None = None
    """F_lat [N] at the collocated points (when constrained)."""
    lateral_t: np.ndarray | None = None
    lateral_limit: float | None = None
    ipopt_options: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    stages: list[dict[str, Any]] = field(default_factory=list)
    """The IPOPT solves of the friction-smoothing continuation, in order: width, start,
    status and iterations of each (``iterations`` is their sum)."""

    def columns(self) -> dict[str, np.ndarray]:
        """The trajectory columns of ``trajectory.csv`` on the collocation grid."""
        keys = ("t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2", "U1", "U2",
                "phi1dot", "phi2dot", "x_ref", "y_ref")
        return {k: self.grid[k] for k in keys}

    def schedule(self) -> VoltageSchedule:
        k = self.knots
        return VoltageSchedule(tuple(k["t"]), tuple(k["U1"]), tuple(k["U2"]), hold=self.hold)

    def tracking_errors(self) -> tuple[float, float]:
        """(max, rms) position error from the target [m] on the collocation grid; the rms is
        the time average by the scheme's quadrature, sqrt(int |e|^2 dt / T)."""
        e = np.hypot(self.grid["x"] - self.grid["x_ref"], self.grid["y"] - self.grid["y_ref"])
        q = self.grid["quad_weight"]
        return float(e.max()), float(math.sqrt(np.sum(q * e**2) / max(np.sum(q), 1e-300)))

    def summary(self) -> dict[str, Any]:
        """The content of ``summary.json``."""
        emax, erms = self.tracking_errors()
        g = self.grid
        rp = self.replay
        out = {
            "name": self.name,
            "status": self.status,
            "success": self.success,
            "iterations": self.iterations,
            "solve_time_s": self.solve_time_s,
            "setup_time_s": self.setup_time_s,
            "objective": self.objective,
            "objective_terms": self.objective_terms,
            "max_tracking_error_m": emax,
            "rms_tracking_error_m": erms,
            "replay_max_deviation_m": rp.max_position_deviation_m if rp else None,
            "replay_max_heading_deviation_rad": rp.max_heading_deviation_rad if rp else None,
            "replay_success": rp.success if rp else None,
            "replay_message": rp.message if rp else None,
            "voltage_hold": self.hold,
            "scheme": self.scheme,
            "degree": self.degree,
            "intervals": self.intervals,
            "duration_s": self.duration,
            "voltage_knots": int(self.knots["t"].size),
            "max_abs_voltage_V": float(max(np.abs(self.knots["U1"]).max(), np.abs(self.knots["U2"]).max())),
            "max_abs_current_A": float(max(np.abs(g["i1"]).max(), np.abs(g["i2"]).max())),
            "voltage_bound_V": self.settings.voltage_bound,
            "current_bound_A": self.settings.current_bound,
            "electrical_energy_J": float(np.sum(g["quad_weight"] * (g["U1"] * g["i1"] + g["U2"] * g["i2"]))),
            "max_constraint_violation": self.max_violation,
            "most_violated_constraint": self.most_violated,
            "hint": self.hint,
            "final_state": {k: float(g[k][-1]) for k in ("t", "x", "y", "psi", "V", "Omega", "i1", "i2")},
            "friction_smoothing_rad_s": self.settings.friction_smoothing,
            "stages": self.stages,
            "ipopt_options": self.ipopt_options,
            "timings_s": self.timings,
        }
        if self.lateral is not None:
            out["max_abs_lateral_force_N"] = float(np.abs(self.lateral).max())
            out["lateral_force_limit_N"] = self.lateral_limit
        return out

    def plot(self, outdir, target_xy: np.ndarray | None = None) -> list:
        """Write the figures (path against target, voltages, currents, lateral force if
        constrained) into ``outdir``."""
        from . import plotting

        replay = self.replay.columns if self.replay is not None and self.replay.success else None
        lateral = None
        if self.lateral is not None:
            lateral = {"t": self.lateral_t, "F_lat": self.lateral, "limit": self.lateral_limit}
        return plotting.plot_optimization(
            self.columns(), self.knots, outdir, hold=self.hold, target_xy=target_xy,
            replay=replay, voltage_bound=self.settings.voltage_bound,
            current_bound=self.settings.current_bound, lateral=lateral,
        )


# ---- the optimiser -----------------------------------------------------------------------


class _Progress(ca.Callback):
    """IPOPT iteration callback: one short line per iteration."""

    def __init__(self, nx: int, ng: int, np_: int, write: Callable[[str], None]):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.np_ = nx, ng, np_
        self.write = write
        self.k = 0
        self.t0 = time.perf_counter()
        self.lbg = self.ubg = None
        self.construct("progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n in ("f",):
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity.dense(self.np_) if self.np_ else ca.Sparsity(0, 0)

    def eval(self, arg):
        g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
        viol = 0.0
        if self.lbg is not None and g.size:
            viol = float(np.max(np.maximum(self.lbg - g, 0.0) + np.maximum(g - self.ubg, 0.0)))
        f = float(arg[ca.nlpsol_out().index("f")])
        self.write(f"  iter {self.k:4d}  objective {f: .6e}  max violation {viol:.2e}  "
                   f"{time.perf_counter() - self.t0:7.2f} s")
        self.k += 1
        return [0]


class Optimizer:
    """Build once for a problem (and optional overrides of its ``optimize`` section), then
    :meth:`solve`.

    Parameters
    ----------
    problem : Problem
        With a ``target``; ``optimize`` is optional (defaults).
    model : Model, optional
        Reuse a built model.
    overrides : dict, optional
        Fields of :class:`OptimizeSettings` to replace (``intervals``, ``scheme``, ...).
    ipopt : dict, optional
        IPOPT options that replace :data:`DEFAULT_IPOPT` entries (and the file's).
    expand, map_mode : transcription options (see :class:`Transcription`).
    progress : callable, optional
        Called with one line of text per IPOPT iteration.
    scaled, at_origin : bool
        For the benchmark only: ``scaled=False`` uses SI decision variables and unscaled
        rows; ``at_origin=False`` evaluates ``accel`` at the true pose.
    """

    def __init__(self, problem: Problem, model: Model | None = None, overrides: dict | None = None,
                 ipopt: dict | None = None, expand: bool = False, map_mode: str = "serial",
                 progress: Callable[[str], None] | None = None, scaled: bool = True,
                 at_origin: bool = True):
        t0 = time.perf_counter()
        target = getattr(problem, "target", None)
        if target is None:
            raise OptimizeError(f"{problem.source}: target: missing: `optimize` needs a target section")
        self.problem, self.target = problem, target
        st = settings_of(problem)
        if overrides:
            fields = dict(st.__dict__)
            fields.update(overrides)
            if fields["scheme"] == "hermite_simpson":
                fields["degree"] = 3
            st = OptimizeSettings(**fields)
        self.settings = st
        self.robot = problem.robot
        self.model = model if model is not None else build_model()
        self.scheme = make_scheme(st.scheme, st.degree)
        self.dyn = build_reduced_dynamics(self.model, self.robot, at_origin=at_origin)
        N = st.intervals
        extent = max(1.0, float(np.abs(target.sample_path(np.linspace(0, 1, 201))).max()))
        nz = 8 if target.free else 7
        zs = np.array([extent, extent, 1.0, 1.0, 1.0, 0.5 * st.current_bound, 0.5 * st.current_bound, 1.0][:nz])
        T0 = target.nominal_duration()
        us = np.array([0.5 * st.voltage_bound, 0.5 * st.voltage_bound, 1.0 / T0][: 3 if target.free else 2])
        self.scaling = Scaling(z=zs, u=us, T=T0, tau_e=self.robot.electrical_time_constant)
        if not scaled:  # for the benchmark: SI variables, unscaled rows
            self.scaling = Scaling(z=np.ones(nz), u=np.ones(us.size), T=1.0, tau_e=None)
        n1, n2, _ = self.robot.static_loads()
        self.lateral_limit = None if st.lateral_friction is None else st.lateral_friction * (n1 + n2)
        self.tr = Transcription(
            self.dyn, self.scheme, N, hold=st.voltage_hold, free=target.free, scaling=self.scaling,
            path=target.path if target.free else None, lateral_bound=self.lateral_limit,
            expand=expand, map_mode=map_mode,
        )
        opts = dict(DEFAULT_IPOPT)
        opts.update({"tol": st.tolerance, "max_iter": st.max_iterations})
        opts.update(st.ipopt)
        opts.update(ipopt or {})
        self.ipopt_options = opts
        nlp_opts: dict[str, Any] = {"ipopt": opts, "print_time": False, "error_on_fail": False}
        self._progress = None
        if progress is not None:
            lay = self.tr.layout
            self._progress = _Progress(lay.nw, lay.rows * lay.N, self.tr.npar, progress)
            nlp_opts["iteration_callback"] = self._progress
        try:
            self.solver = self.tr.solver(nlp_opts)
            self.warm_solver = None
            if self.continuation_start() is not None:
                self.warm_solver = self.tr.solver({**nlp_opts, "ipopt": {**opts, **WARM_START_IPOPT}})
        except RuntimeError as exc:
            raise OptimizeError(f"{problem.source}: optimize.ipopt: the solver rejected the options "
                                f"({' '.join(str(exc).split())[:200]})") from None
        self.setup_time_s = time.perf_counter() - t0
        self._simulator: Simulator | None = None

    # ---- helpers -----------------------------------------------------------------------
    @property
    def simulator(self) -> Simulator:
        if self._simulator is None:
            self._simulator = Simulator(self.robot, model=self.model)
        return self._simulator

    def _point_times(self, T: float) -> np.ndarray:
        """(npts, N) times of the interval points [s]."""
        N = self.settings.intervals
        h = T / N
        return (np.arange(N)[None, :] + self.scheme.tau[:, None]) * h

    def _knot_times(self, T: float) -> np.ndarray:
        N = self.settings.intervals
        n = N + 1 if self.settings.voltage_hold == "linear" else N
        return np.arange(n) * (T / N)

    def _inverse(self):
        """Functions of the kinematic inverse: (z, (Vdot, Omegadot)) -> i and
        (z, di/dt) -> U, from the reduced dynamics (affine in i and in U)."""
        if not hasattr(self, "_inv"):
            z = ca.SX.sym("z", 7)
            acc = ca.SX.sym("acc", 2)
            U = ca.SX.sym("U", 2)
            eps = self.settings.friction_smoothing
            f = self.dyn.f(z, U, eps)
            Bi = ca.jacobian(f[3:5], z[5:7])
            zi0 = ca.vertcat(z[:5], 0, 0)
            i = ca.solve(Bi, acc - self.dyn.f(zi0, U, eps)[3:5])
            i = ca.substitute(i, U, ca.DM.zeros(2))
            Bu = ca.jacobian(f[5:7], U)
            u = ca.solve(Bu, acc - self.dyn.f(z, ca.DM.zeros(2), eps)[5:7])
            self._inv = (ca.Function("inv_i", [z, acc], [i]), ca.Function("inv_U", [z, acc], [u]))
        return self._inv

    def _feedforward(self, t: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference reduced states (7, n) and feedforward voltages (2, n) at times t."""
        inv_i, inv_U = self._inverse()
        delta = 1e-4 * T

        def states(tt):
            ref = self.target.reference(tt, T if self.target.free else None)
            z = np.vstack([ref["x"], ref["y"], ref["psi"], ref["V"], ref["Omega"], 0 * tt, 0 * tt])
            acc = np.vstack([ref["Vdot"], ref["Omegadot"]])
            n = tt.size
            z[5:7] = np.array(inv_i.map(n)(z, acc))
            return z, ref

        z, _ = states(t)
        zp, _ = states(np.clip(t + delta, 0.0, T))
        zm, _ = states(np.clip(t - delta, 0.0, T))
        span = np.clip(t + delta, 0.0, T) - np.clip(t - delta, 0.0, T)
        didt = (zp[5:7] - zm[5:7]) / span
        U = np.array(inv_U.map(t.size)(z, didt))
        return z, U

    def initial_guess(self, T: float | None = None) -> np.ndarray:
        """The scaled decision vector of the first guess (see the module docstring)."""
        st = self.settings
        T = self.target.nominal_duration() if T is None else T
        tp = self._point_times(T)
        N = st.intervals
        tk = self._knot_times(T)
        zpts, _ = self._feedforward(tp.T.ravel(), T)
        zend, _ = self._feedforward(np.array([T]), T)
        _, Uk = self._feedforward(tk, T)
        Uk = np.clip(Uk, -st.voltage_bound, st.voltage_bound)
        if st.voltage_hold == "zero_order":
            # the knot value that holds over the interval: the feedforward at its middle
            _, Uk = self._feedforward(tk + 0.5 * T / N, T)
            Uk = np.clip(Uk, -st.voltage_bound, st.voltage_bound)
        npts = self.scheme.npts
        Zp = zpts.reshape(7, N, npts)  # (7, N, npts) from the (N*npts,) ordering
        if self.target.free:
            law = self.target.time_law(T)
            s, sd, _, _ = law(tp.T.ravel())
            Zp = np.concatenate([Zp, s.reshape(1, N, npts)], axis=0)
            zend = np.vstack([zend, [[1.0]]])
            Uk = np.vstack([Uk, law(tk)[1][None, :]])
        init = self._initial_z()
        Zp[:, 0, 0] = init
        if st.guess == "simulation":
            Zp, zend = self._simulated_states(Uk, T, Zp, zend)
        elif st.guess == "zero":  # for the benchmark: the initial state everywhere, U = 0
            Zp[:] = init[:, None, None]
            zend = init[:, None].copy()
            Uk = np.zeros_like(Uk)
        return self._pack(Zp, zend, Uk, T)

    def _pack(self, Zp, zend, Uk, T):
        """Scaled w from the physical point states (nz, N, npts), the end state, knots."""
        lay, sc, S = self.tr.layout, self.scaling, self.scheme
        nz = lay.nz
        zs = sc.z[:, None]
        Zs = np.column_stack([Zp[:, :, 0], zend[:, 0]]) / zs
        if S.name == "hermite_simpson":
            Zi = Zp[:, :, 1] / zs
        else:
            # column k of Zi stacks the interior point states z_k1, z_k2, ... (point-major)
            Zi = (Zp[:, :, 1:] / zs[:, :, None]).transpose(2, 0, 1).reshape(nz * (S.npts - 1), -1)
        Ut = Uk / sc.u[:, None]
        return lay.join(Zs, Zi, Ut, T / sc.T if self.target.free else None)

    def _initial_z(self) -> np.ndarray:
        ini = self.problem.initial
        z = np.array([ini.x, ini.y, ini.psi, ini.V, ini.Omega, ini.i1, ini.i2])
        return np.append(z, 0.0) if self.target.free else z

    def _simulated_states(self, Uk, T, Zp, zend):
        sched = VoltageSchedule(tuple(self._knot_times(T)), tuple(Uk[0]), tuple(Uk[1]), hold=self.settings.voltage_hold)
        res = self.simulator.run(self.problem.initial, sched, T, REPLAY_DT)
        if not res.success:
            return Zp, zend
        c = res.columns()
        tp = self._point_times(T)
        out = Zp.copy()
        for k, name in enumerate(STATE_NAMES):
            out[k] = np.interp(tp, c["t"], c[name]).T
        zend = zend.copy()
        for k, name in enumerate(STATE_NAMES):
            zend[k, 0] = c[name][-1]
        return out, zend

    def guess_from_run(self, run: dict[str, Any]) -> np.ndarray:
        """A warm start from a previous run (:func:`read_warm_start`): its trajectory
        interpolated onto this grid, or, without one, the simulation of its voltages."""
        knots, hold = run["knots"], run["hold"]
        traj = run.get("trajectory")
        T = self.target.nominal_duration()
        if self.target.free and traj is not None:
            T = float(traj["t"][-1])
        sched = VoltageSchedule(tuple(knots["t"]), tuple(knots["U1"]), tuple(knots["U2"]), hold=hold)
        tk = self._knot_times(T)
        if self.settings.voltage_hold == "zero_order":
            tk = tk + 0.5 * T / self.settings.intervals
        Uk = np.array([sched.at(t) for t in tk]).T
        tp = self._point_times(T)
        N, npts = self.settings.intervals, self.scheme.npts
        nz = self.tr.layout.nz
        Zp = np.zeros((nz, N, npts))
        zend = np.zeros((nz, 1))
        if traj is not None and all(n in traj for n in STATE_NAMES) and (not self.target.free or "s" in traj):
            names = list(STATE_NAMES) + ([PROGRESS] if self.target.free else [])
            for k, n in enumerate(names):
                Zp[k] = np.interp(tp, traj["t"], traj[n]).T
                zend[k, 0] = np.interp(T, traj["t"], traj[n])
            if self.target.free:
                ds = np.gradient(traj["s"], traj["t"])
                Uk = np.vstack([Uk, np.interp(self._knot_times(T), traj["t"], ds)])
        else:
            if self.target.free:
                raise OptimizeError("a warm start of a free-timing problem needs the trajectory.csv (with its s column)")
            Zp, zend = self._simulated_states(Uk, T, Zp, zend)
        Zp[:, 0, 0] = self._initial_z()
        return self._pack(Zp, zend, Uk, T)

    def consistent_start_voltage(self) -> np.ndarray:
        """U(0) (2,) [V] with di/dt = 0 at t = 0 from the initial state: R i + n c phi'.

        With a linear hold the first knot is fixed to it. Any other value starts an
        L/R = 5 ms current transient at t = 0 that no collocation polynomial on an
        interval of a tenth of a second can represent (the replay would see it)."""
        z = self._initial_z()[:7]
        inv_U = self._inverse()[1]
        return np.array(inv_U(z, np.zeros(2))).ravel()

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lbx, ubx) of the scaled decision vector."""
        st, lay, sc, N = self.settings, self.tr.layout, self.scaling, self.settings.intervals
        nz = lay.nz
        inf = np.inf
        zlo = np.full(nz, -inf)
        zhi = np.full(nz, inf)
        zlo[5:7], zhi[5:7] = -st.current_bound, st.current_bound
        if self.target.free:
            zlo[7], zhi[7] = 0.0, 1.0
        ulo = np.array([-st.voltage_bound, -st.voltage_bound] + ([0.0] if self.target.free else []))
        uhi = np.array([st.voltage_bound, st.voltage_bound] + ([inf] if self.target.free else []))
        Zs_lo = np.tile((zlo / sc.z)[:, None], (1, N + 1))
        Zs_hi = np.tile((zhi / sc.z)[:, None], (1, N + 1))
        init = self._initial_z() / sc.z
        Zs_lo[:, 0] = Zs_hi[:, 0] = init
        for name, value in st.final.items():
            k = STATE_NAMES.index(name)
            Zs_lo[k, N] = Zs_hi[k, N] = value / sc.z[k]
        if self.target.free:
            Zs_lo[7, N] = Zs_hi[7, N] = 1.0
            # free timing ends at the end of the path unless the file says otherwise
            end = self.target.sample_path(np.array([1.0]))[0]
            for k, name in enumerate(("x", "y")):
                if name not in st.final:
                    Zs_lo[k, N] = Zs_hi[k, N] = end[k] / sc.z[k]
        Zi_lo = np.tile(np.tile(zlo / sc.z, lay.nint)[:, None], (1, N))
        Zi_hi = np.tile(np.tile(zhi / sc.z, lay.nint)[:, None], (1, N))
        nk = lay.nknots
        U_lo = np.tile((ulo / sc.u)[:, None], (1, nk))
        U_hi = np.tile((uhi / sc.u)[:, None], (1, nk))
        if st.voltage_hold == "linear":
            # a consistent start: di/dt = 0 at t = 0 (see consistent_start_voltage)
            U0 = self.consistent_start_voltage()
            U_lo[:2, 0] = U_hi[:2, 0] = U0 / sc.u[:2]
        Tlo = Thi = None
        if self.target.free:
            lo, hi = self.target.duration_bounds()
            Tlo, Thi = lo / sc.T, hi / sc.T
        return lay.join(Zs_lo, Zi_lo, U_lo, Tlo), lay.join(Zs_hi, Zi_hi, U_hi, Thi)

    def parameters(self, eps: float | None = None) -> np.ndarray:
        """The NLP parameters: the weights, the friction-sign width (default: the setting's
        ``friction_smoothing``), then (fixed timing) T and the target positions at the
        interval points (scaled)."""
        st = self.settings
        w = st.weights
        eps = st.friction_smoothing if eps is None else eps
        head = [w.tracking, w.effort, w.energy, w.effective_final_time(self.target.free), eps]
        if self.target.free:
            return np.array(head)
        T = self.target.nominal_duration()
        tp = self._point_times(T)  # (npts, N)
        P = self.target.position(tp.T.ravel()).T / self.scaling.z[:2, None]  # (2, N*npts)
        return np.concatenate([head, [T], P.T.ravel()])

    # ---- solve -------------------------------------------------------------------------
    def continuation_start(self) -> float | None:
        """The friction-sign width [rad/s] of the first solve of the continuation, or None
        for a single solve (see :data:`WARM_START_IPOPT`)."""
        st = self.settings
        start = st.friction_smoothing_start
        start = 10.0 * st.friction_smoothing if start is None else start
        return start if start > st.friction_smoothing else None

    def solve(self, w0: np.ndarray | None = None, replay: bool = True) -> OptimizeResult:
        """Solve from the first guess (or ``w0``, a scaled decision vector, e.g. a previous
        result's ``w``), then replay in the exact simulator.

        With a continuation (:meth:`continuation_start`) the NLP is solved first with the
        wider friction sign, then at ``friction_smoothing`` from that solution and its
        multipliers. If the first stage fails, the second is a plain solve from ``w0``; if
        the warm-started stage fails, it is solved again plainly from the first stage's
        solution. ``result.stages`` lists every solve."""
        t0 = time.perf_counter()
        if w0 is None:
            w0 = self.initial_guess()
        t_guess = time.perf_counter() - t0
        lbx, ubx = self.bounds()
        w0 = np.clip(w0, lbx, ubx)
        lbg, ubg = self.tr.g_bounds()
        par = self.parameters()
        if self._progress is not None:
            self._progress.lbg, self._progress.ubg = lbg, ubg
            self._progress.k = 0
            self._progress.t0 = time.perf_counter()
        bounds = {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        stages: list[dict[str, Any]] = []

        def run(solver, eps, how, **start):
            if self._progress is not None:
                self._progress.k = 0  # IPOPT's own iteration numbers, per solve
                if eps0 is not None:
                    self._progress.write(f"  stage {len(stages) + 1}: friction sign width {eps:g} rad/s, start: {how}")
            sol = solver(**bounds, **start, p=self.parameters(eps))
            stats = solver.stats()
            ok = bool(stats.get("success", False))
            stages.append({"friction_smoothing": eps, "start": how, "status": str(stats.get("return_status")),
                           "iterations": int(stats.get("iter_count", 0))})
            return sol, stats, ok

        t1, c1 = time.perf_counter(), time.process_time()
        eps, eps0 = self.settings.friction_smoothing, self.continuation_start()
        sol = None
        if eps0 is not None:
            first, _, ok = run(self.solver, eps0, "guess", x0=w0)
            if ok:
                sol, stats, ok = run(self.warm_solver, eps, "warm (primal and dual)", x0=first["x"],
                                     lam_x0=first["lam_x"], lam_g0=first["lam_g"])
                if not ok:
                    sol = None
                    w0 = np.array(first["x"]).ravel()
        if sol is None:
            sol, stats, _ = run(self.solver, eps, "guess" if not stages else "plain", x0=w0)
        solve_time, solve_cpu = time.perf_counter() - t1, time.process_time() - c1
        stats = dict(stats)
        stats["iter_count"] = sum(s["iterations"] for s in stages)
        w = np.array(sol["x"]).ravel()
        result = self._result(w, par, stats, solve_time, lbg, ubg, lbx, ubx)
        result.stages = stages
        result.timings = {"setup": self.setup_time_s, "guess": t_guess, "solve": solve_time, "solve_cpu": solve_cpu}
        if replay:
            t2 = time.perf_counter()
            result.replay = self.replay(result)
            result.timings["replay"] = time.perf_counter() - t2
        return result

    def _unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Physical (point states (nz, N, npts), interval-start states (nz, N + 1), knots
        (nu, nknots), T) of a scaled decision vector: the inverse of :meth:`_pack`."""
        lay, sc, S, N = self.tr.layout, self.scaling, self.scheme, self.settings.intervals
        Zs, Zi, Uk, Tv = lay.split(w)
        T = float(Tv * sc.T) if self.target.free else self.target.nominal_duration()
        Zs = Zs * sc.z[:, None]
        Uk = Uk * sc.u[:, None]
        if S.name == "hermite_simpson":
            Zp = np.stack([Zs[:, :N], Zi * sc.z[:, None], Zs[:, 1:]], axis=2)
        else:
            Zi3 = Zi.reshape(S.npts - 1, lay.nz, N)
            Zp = np.concatenate([Zs[:, :N, None], (Zi3 * sc.z[None, :, None]).transpose(1, 2, 0)], axis=2)
        return Zp, Zs, Uk, T

    def _result(self, w, par, stats, solve_time, lbg, ubg, lbx, ubx) -> OptimizeResult:
        st, lay, sc, S, N = self.settings, self.tr.layout, self.scaling, self.scheme, self.settings.intervals
        Zp, Zs, Uk, T = self._unpack(w)
        h = T / N
        nz = lay.nz
        # point states (nz, N, npts)
        tp = (np.arange(N)[:, None] + S.tau[None, :]) * h  # (N, npts)
        # voltages at the points
        if st.voltage_hold == "linear":
            Ua, Ub = Uk[:, :N], Uk[:, 1:]
            Up = Ua[:, :, None] + S.tau[None, None, :] * (Ub - Ua)[:, :, None]
        else:
            Up = np.repeat(Uk[:, :, None], S.npts, axis=2)
        # wheel angles by quadrature of the collocation polynomial
        l, r = self.robot.wheels.half_track, self.robot.wheels.radius
        V, Om = Zp[3], Zp[4]
        phid = np.stack([(V + l * Om) / r, (V - l * Om) / r])  # (2, N, npts)
        ini = self.problem.initial
        phi = np.zeros((2, N, S.npts))
        start = np.array([ini.phi1, ini.phi2])
        phi_end = np.zeros((2,))
        for k in range(N):
            phi[:, k, :] = start[:, None] + h * phid[:, k, :] @ S.Lint.T
            start = start + h * phid[:, k, :] @ S.B
        phi_end = start
        # rows: all points with tau < 1, then the final state
        keep = S.tau < 1.0
        t = np.append(tp[:, keep].ravel(), T)

        def rows(A, end):
            return np.append(A[:, keep].ravel(), end)

        z_end = Zs[:, N]
        grid = {"t": t}
        for k, name in enumerate(STATE_NAMES):
            grid[name] = rows(Zp[k], z_end[k])
        grid["phi1"] = rows(phi[0], phi_end[0])
        grid["phi2"] = rows(phi[1], phi_end[1])
        U_end = Uk[:, -1]
        grid["U1"] = rows(Up[0], U_end[0])
        grid["U2"] = rows(Up[1], U_end[1])
        grid["phi1dot"] = (grid["V"] + l * grid["Omega"]) / r
        grid["phi2dot"] = (grid["V"] - l * grid["Omega"]) / r
        if self.target.free:
            s_pts = np.append(Zp[7][:, keep].ravel(), z_end[7])
            grid["s"] = s_pts
            ref = self.target.sample_path(np.clip(s_pts, 0.0, 1.0))
        else:
            ref = self.target.position(t)
        grid["x_ref"], grid["y_ref"] = ref[:, 0], ref[:, 1]
        # quadrature weights of the rows (the time integral of a row quantity)
        qw = np.zeros((N, S.npts))
        qw[:] = h * S.B[None, :]
        qw_rows = qw[:, keep].ravel()
        end_w = 0.0
        if not keep[-1]:  # the tau = 1 point belongs to the next interval start
            add = h * S.B[-1]
            qw_rows = qw_rows.reshape(N, -1)
            qw_rows[1:, 0] += add
            end_w = add
            qw_rows = qw_rows.ravel()
        grid["quad_weight"] = np.append(qw_rows, end_w)
        knots = {"t": np.arange(Uk.shape[1]) * h, "U1": Uk[0].copy(), "U2": Uk[1].copy()}
        # objective terms and constraint violations
        g = np.array(self.tr.eval_g(w, par)).ravel()
        viol_g = np.maximum(lbg - g, 0.0) + np.maximum(g - ubg, 0.0)
        viol_x = np.maximum(lbx - w, 0.0) + np.maximum(w - ubx, 0.0)
        max_v = float(max(viol_g.max(initial=0.0), viol_x.max(initial=0.0)))
        most: dict[str, Any] = {}
        if viol_g.size and viol_g.max() >= viol_x.max(initial=0.0):
            i = int(np.argmax(viol_g))
            grp, k, comp = self.tr.row_names()[i]
            fac, units = self.tr.row_scale(h)
            most = {"group": grp, "interval": k, "component": comp, "violation": float(viol_g[i]),
                    "violation_si": float(viol_g[i] * fac[i]), "unit": units[i], "t_s": float(k * h)}
        elif viol_x.size:
            most = {"group": "variable bound", "index": int(np.argmax(viol_x)), "violation": float(viol_x.max())}
        wts = par[:4]
        terms = {
            "tracking": float(wts[0] * np.sum(grid["quad_weight"] * ((grid["x"] - grid["x_ref"]) ** 2 + (grid["y"] - grid["y_ref"]) ** 2))),
            "effort": float(wts[1] * np.sum(grid["quad_weight"] * (grid["U1"] ** 2 + grid["U2"] ** 2))),
            "energy": float(wts[2] * np.sum(grid["quad_weight"] * (grid["U1"] * grid["i1"] + grid["U2"] * grid["i2"]))),
            "final_time": float(wts[3] * T),
        }
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False)) or status == "Solved_To_Acceptable_Level"
        lat = lat_t = None
        if self.lateral_limit is not None:
            idx = list(S.collocated)
            zc = Zp[:7][:, :, idx].reshape(7, -1)
            uc = Up[:2, :, idx].reshape(2, -1)  # (free timing: row 2 is the progress rate)
            lat = np.array(self.dyn.lateral.map(zc.shape[1])(zc, uc, st.friction_smoothing)).ravel()
            lat_t = tp[:, idx].ravel()
        res = OptimizeResult(
            name=self.problem.name, success=success, status=status,
            iterations=int(stats.get("iter_count", -1)), solve_time_s=solve_time,
            setup_time_s=self.setup_time_s, objective=float(self.tr.eval_f(w, par)[0]),
            objective_terms=terms, grid=grid, knots=knots, hold=st.voltage_hold, duration=T,
            settings=st, scheme=S.name, degree=S.degree, intervals=N, w=w, max_violation=max_v,
            most_violated=most, lateral=lat, lateral_t=lat_t, lateral_limit=self.lateral_limit,
            ipopt_options=dict(self.ipopt_options),
        )
        if not success:
            res.hint = failure_hint(status, most, st)
        return res

    # ---- replay ------------------------------------------------------------------------
    def replay(self, result: OptimizeResult, dt: float = REPLAY_DT) -> Replay:
        """Run the optimised voltages in the exact simulator from the same initial state and
        compare with the collocation trajectory on its grid."""
        t0 = time.perf_counter()
        res = self.simulator.run(self.problem.initial, result.schedule(), result.duration, dt, name=self.problem.name)
        c = res.columns()
        g = result.grid
        if len(res.t) < 2 or c["t"][-1] < g["t"][-1] - 1e-9:
            return Replay(False, res.message or "replay incomplete", math.inf, math.inf, c,
                          np.array([]), np.array([]), time.perf_counter() - t0, res)
        xs, ys, ps = _hermite_sample(c, g["t"])
        dp = np.hypot(xs - g["x"], ys - g["y"])
        dpsi = np.abs(ps - g["psi"])
        return Replay(res.success, res.message, float(dp.max()), float(dpsi.max()), c, dp, dpsi,
                      time.perf_counter() - t0, res)


def _hermite_sample(c: dict[str, np.ndarray], t: np.ndarray):
    """x, y, psi of a simulation sampled at the times t by cubic Hermite interpolation with
    the simulated velocities (error O(dt^4), far below the replay tolerances)."""
    ts = c["t"]
    k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.size - 2)
    h = ts[k + 1] - ts[k]
    u = (t - ts[k]) / h
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    out = []
    vx = c["V"] * np.cos(c["psi"])
    vy = c["V"] * np.sin(c["psi"])
    for val, der in ((c["x"], vx), (c["y"], vy), (c["psi"], c["Omega"])):
        out.append(h00 * val[k] + h10 * h * der[k] + h01 * val[k + 1] + h11 * h * der[k + 1])
    return out


def failure_hint(status: str, most: dict[str, Any], st: OptimizeSettings) -> str:
    """A one-line hint for an IPOPT failure."""
    grp = most.get("group", "")
    if "lateral" in grp:
        return ("the no-skid limit cannot be met along the target: raise lateral_friction, "
                "or slow the target down (longer duration, wider turns)")
    if grp.startswith("collocation") or grp == "continuity":
        comp = most.get("component", "")
        if comp in ("i1", "i2"):
            return (f"the current dynamics cannot be met near t = {most.get('t_s', 0):.3g} s: the "
                    f"voltage ({st.voltage_bound:g} V) or current ({st.current_bound:g} A) bound "
                    "may be too tight for the target; raise them or slow the target down")
        return ("the dynamics cannot be met with the bounds: raise voltage_bound/current_bound, "
                "lengthen the duration, drop final-state constraints, or use more intervals")
    if status == "Maximum_Iterations_Exceeded":
        return "raise optimize.max_iterations, or warm-start from this result (--warm-start)"
    if "Infeasible" in status:
        return ("the constraints admit no solution: check the initial state against the target's "
                "start, the final-state constraints and the bounds")
    return "check the bounds and the target; try more intervals or a warm start"


# ---- files -------------------------------------------------------------------------------


def write_outputs(result: OptimizeResult, problem: Problem, outdir: str | Path, plots: bool = True) -> list[Path]:
    """Write ``voltages.csv``, ``trajectory.csv``, ``summary.json`` and (with ``plots``) the
    figures into ``outdir``. Returns the paths written."""
    from .io import write_csv, write_json

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [
        write_csv(out / "voltages.csv", result.knots),
        write_csv(out / "trajectory.csv", {**result.columns(), **({"s": result.grid["s"]} if "s" in result.grid else {})}),
    ]
    info = result.summary()
    info = {"name": problem.name, "source": problem.source, **info,
            "target": problem.target.describe() if problem.target is not None else None}
    if plots:
        t0 = time.perf_counter()
        target = problem.target
        s = np.linspace(0.0, 1.0, 2001)
        paths += result.plot(out, target_xy=target.sample_path(s))
        info["timings_s"]["plots"] = time.perf_counter() - t0
    paths.append(write_json(out / "summary.json", info))
    return paths


def read_warm_start(path: str | Path) -> dict[str, Any]:
    """Read a previous ``gaussopt optimize`` output folder (or its ``voltages.csv``) for a
    warm start: ``knots`` (t, U1, U2), ``hold``, and ``trajectory`` if present.

    Raises
    ------
    OptimizeError
        If the files are missing or malformed.
    """
    from .io import read_csv

    p = Path(path)
    folder = p if p.is_dir() else p.parent
    vfile = p if p.is_file() else folder / "voltages.csv"
    try:
        knots = read_csv(vfile)
    except (OSError, ValueError) as exc:
        raise OptimizeError(f"{vfile}: expected a voltages.csv of a previous run ({exc})") from None
    if not {"t", "U1", "U2"} <= set(knots) or knots["t"].size < 1:
        raise OptimizeError(f"{vfile}: expected columns t, U1, U2 and at least one row")
    hold = "linear"
    summary = folder / "summary.json"
    if summary.is_file():
        try:
            hold = json.loads(summary.read_text(encoding="utf-8")).get("voltage_hold", "linear")
        except (OSError, ValueError):
            pass
    traj = None
    tfile = folder / "trajectory.csv"
    if tfile.is_file():
        try:
            traj = read_csv(tfile)
        except (OSError, ValueError):
            traj = None
    return {"knots": knots, "hold": hold if hold in HOLDS else "linear", "trajectory": traj}
