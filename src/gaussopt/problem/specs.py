"""The problem as plain data: frozen dataclasses that the loader builds and the computing
stages consume (the robot's own parameters are in :mod:`gaussopt.problem.robot`).

Nothing here computes a motion or builds a CasADi graph: a spec is what a problem file says,
validated (:mod:`gaussopt.problem.sections`), with the units of every field. The stages turn
specs into their own objects: :mod:`gaussopt.simulation.disturbances` draws a road from a
:class:`RoadSpec`, :mod:`gaussopt.optimal.targets` builds the path Functions of a
:class:`TargetSpec`, :mod:`gaussopt.optimal.optimizer` reads :class:`OptimizeSettings`.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import field, replace
from typing import Any

import numpy as np

from .frozen import frozen
from .robot import Robot


@frozen
class InitialState:
    """Initial state, SI units and radians."""

    x: float = 0.0
    """x [m]: world x of A."""
    y: float = 0.0
    """y [m]: world y of A."""
    psi: float = 0.0
    """psi [rad]: heading, counter-clockwise from the world x axis."""
    V: float = 0.0
    """V [m/s]: speed of A along the heading."""
    Omega: float = 0.0
    """Omega [rad/s]: yaw rate."""
    i1: float = 0.0
    """i1 [A]: armature current of motor 1 (the wheel at y1 = -l)."""
    i2: float = 0.0
    """i2 [A]: armature current of motor 2 (the wheel at y1 = +l)."""
    phi1: float = 0.0
    """phi1 [rad]: spin angle of wheel 1."""
    phi2: float = 0.0
    """phi2 [rad]: spin angle of wheel 2."""


@frozen
class VoltageSchedule:
    """Motor voltages through time, from knots ``(times[k], U1[k], U2[k])``.

    ``hold = "zero_order"`` (problem files): each knot's voltages hold from ``times[k]``
    until ``times[k+1]``, the last one until the end. ``hold = "linear"`` (optimised
    voltages): the voltages are interpolated linearly between the knots and hold the last
    knot's value after it. ``times[0] == 0`` and ``times`` increases strictly."""

    times: tuple[float, ...]
    """Knot times [s]."""
    U1: tuple[float, ...]
    """Voltage of motor 1 [V] at each knot."""
    U2: tuple[float, ...]
    """Voltage of motor 2 [V] at each knot."""
    hold: str = "zero_order"
    """``zero_order`` or ``linear``."""

    def _segment(self, t: float) -> int:
        return max(bisect.bisect_right(self.times, t) - 1, 0)

    def at(self, t: float) -> tuple[float, float]:
        """The voltages (U1, U2) [V] at time t [s] (right-continuous at the knots)."""
        k = self._segment(t)
        if self.hold == "linear" and k + 1 < len(self.times):
            w = (t - self.times[k]) / (self.times[k + 1] - self.times[k])
            return (
                self.U1[k] + w * (self.U1[k + 1] - self.U1[k]),
                self.U2[k] + w * (self.U2[k + 1] - self.U2[k]),
            )
        return self.U1[k], self.U2[k]

    def slope(self, t: float) -> tuple[float, float]:
        """dU/dt [V/s] on the segment that starts at or before t (zero for zero-order hold)."""
        k = self._segment(t)
        if self.hold != "linear" or k + 1 >= len(self.times):
            return 0.0, 0.0
        dt = self.times[k + 1] - self.times[k]
        return (self.U1[k + 1] - self.U1[k]) / dt, (self.U2[k + 1] - self.U2[k]) / dt

    def at_many(self, t: np.ndarray) -> np.ndarray:
        """:meth:`at` for an array of times: (n, 2) [V]."""
        times = np.asarray(self.times)
        k = np.maximum(np.searchsorted(times, t, side="right") - 1, 0)
        U = np.column_stack([np.asarray(self.U1)[k], np.asarray(self.U2)[k]])
        if self.hold == "linear" and len(times) > 1:
            inner = k + 1 < len(times)
            kk = np.minimum(k + 1, len(times) - 1)
            w = np.where(inner, (t - times[k]) / np.where(inner, times[kk] - times[k], 1.0), 0.0)
            U1, U2 = np.asarray(self.U1), np.asarray(self.U2)
            U = np.column_stack([U1[k] + w * (U1[kk] - U1[k]), U2[k] + w * (U2[kk] - U2[k])])
        return U

    def slope_many(self, t: np.ndarray) -> np.ndarray:
        """:meth:`slope` for an array of times: (n, 2) [V/s]."""
        n = np.size(t)
        if self.hold != "linear" or len(self.times) < 2:
            return np.zeros((n, 2))
        times = np.asarray(self.times)
        k = np.maximum(np.searchsorted(times, t, side="right") - 1, 0)
        inner = k + 1 < len(times)
        kk = np.minimum(k + 1, len(times) - 1)
        span = np.where(inner, times[kk] - times[k], 1.0)
        U1, U2 = np.asarray(self.U1), np.asarray(self.U2)
        return np.column_stack([np.where(inner, (U1[kk] - U1[k]) / span, 0.0),
                                np.where(inner, (U2[kk] - U2[k]) / span, 0.0)])

    def breakpoints(self) -> tuple[float, ...]:
        """Times [s] at which the voltages (or their slopes) jump: all knots but the first."""
        return tuple(self.times[1:])


@frozen
class SimulationSettings:
    duration: float | None
    """Simulated time [s]. None only in a problem with a ``control`` section, whose run
    lasts as long as its plan (``gaussopt track``)."""
    dt: float = 1e-3
    """Fixed output/integration step [s]."""


@frozen
class Problem:
    """One problem file, validated."""

    name: str
    robot: Robot
    initial: InitialState
    voltages: VoltageSchedule | None
    simulation: SimulationSettings | None
    source: str = "<memory>"
    """The file it came from (for messages)."""
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    """The parsed YAML mapping, for sections that later stages interpret."""
    target: TargetSpec | None = None
    """The ``target`` section, or None."""
    optimize: OptimizeSettings | None = None
    """The ``optimize`` section, or None (an optimisation with a target but no ``optimize``
    section uses the defaults)."""
    disturbances: Disturbances | None = None
    """The ``disturbances`` section, or None."""
    seed: int | None = None
    """Seed of the random disturbances (None: fresh entropy)."""
    output: OutputSpec | None = None
    """The ``output`` section (table format and decimation), or None (csv, every row)."""
    identify: IdentifySpec | None = None
    """The ``identify`` section (identification from a measured log), or None."""
    control: ControlSpec | None = None
    """The ``control`` section (closed-loop tracking, ``gaussopt track``), or None."""
    spectra: "SpectraSpec | None" = None
    """The ``spectra`` section (load spectra of the reactions), or None."""


# ---- disturbances (eq. 17, Fig. 4) -------------------------------------------------------

ISO8608_GD0 = {c: 16e-6 * 4**k for k, c in enumerate("ABCDEFGH")}
"""ISO 8608 road classes: the geometric mean of the displacement PSD Gd(n0) [m^3] at the
reference spatial frequency n0 = 0.1 cycles/m (class A 16e-6 ... class H 262144e-6)."""
ISO8608_N0 = 0.1
"""Reference spatial frequency [cycles/m]."""


@frozen
class BumpsSpec:
    """Bumps of random height and spacing (the paper's case): raised-cosine bumps
    h = A (1 - cos(2 pi (s - s0) / w)) / 2 over s0 <= s <= s0 + w."""

    amplitude_mean: float
    """[m]"""
    amplitude_std: float
    """[m]"""
    spacing_mean: float
    """Distance from one bump's start to the next [m]."""
    spacing_std: float
    """[m]"""
    width: float
    """Length of one bump [m]."""
    length: float = 100.0
    """Length of road generated [m]; beyond it the road is flat."""
    start: float | None = None
    """Start of the first bump [m] (default: one mean spacing)."""


@frozen
class TableSpec:
    s: tuple[float, ...]
    """Distance travelled [m], strictly increasing."""
    h: tuple[float, ...]
    """Road height [m]."""


@frozen
class Iso8608Spec:
    """A random profile with the displacement PSD Gd(n) = Gd(n0) (n / n0)^-2 of ISO 8608."""

    road_class: str
    """A ... H."""
    wavelength_min: float = 0.35
    """Shortest wavelength [m] (the standard's range is 0.35 ... 90 m: n up to 2.83 /m)."""
    wavelength_max: float = 90.0
    """Longest wavelength [m]."""
    length: float = 100.0
    """[m]"""
    step: float = 0.05
    """Spacing of the table [m]."""


@frozen
class RoadSpec:
    stiffness: float
    """Suspension stiffness (eq. 17's c) [N/m]."""
    damping: float
    """Suspension damping (eq. 17's alpha) [N s/m]."""
    profile: BumpsSpec | TableSpec | Iso8608Spec


@frozen
class PayloadSpec:
    mass: float
    """[kg]"""
    time: float
    """When it lands [s]."""
    position: tuple[float, float]
    """Where it lands, platform frame from A (x1 forward, y1 left) [m]."""
    mode: str = "continuous"
    """``continuous`` or ``drop``."""
    yaw_inertia: float = 0.0
    """The payload's own yaw inertia about its centre [kg m^2]."""


@frozen
class MovingPayloadSpec:
    """A payload that moves on the platform along a prescribed path: a body of the QP whose
    position in the platform frame is r(t) (a rheonomic constraint). The path goes from
    ``start_at`` to ``end_at`` and back, r(t) = r0 + (r1 - r0) (1 - cos(2 pi t / T)) / 2."""

    mass: float
    """[kg]"""
    start_at: tuple[float, float]
    """r0: platform frame from A (x1 forward, y1 left) [m]."""
    end_at: tuple[float, float]
    """r1 [m]"""
    period: float
    """T [s]"""
    yaw_inertia: float = 0.0
    """[kg m^2] about its centre."""

    def __call__(self, t: float) -> np.ndarray:
        """(r, r', r'') (6,) at time t [m, m/s, m/s^2]."""
        r0, r1 = np.asarray(self.start_at, dtype=float), np.asarray(self.end_at, dtype=float)
        w = 2.0 * np.pi / self.period
        d = r1 - r0
        return np.concatenate([
            r0 + d * 0.5 * (1.0 - np.cos(w * t)),
            d * 0.5 * w * np.sin(w * t),
            d * 0.5 * w * w * np.cos(w * t),
        ])


@frozen
class Disturbances:
    road: RoadSpec | None = None
    payload: PayloadSpec | None = None
    moving_payload: MovingPayloadSpec | None = None


# ---- targets of the voltage optimiser -------------------------------------------------------

TARGET_KINDS = ("line", "circle", "figure_eight", "lane_change", "waypoints")
TIMINGS = ("fixed", "free")


@frozen
class TargetSpec:
    """The ``target`` section: a planar path P(s), s in [0, 1], of the axle midpoint A, and
    a time law (see :mod:`gaussopt.optimal.targets`, which builds the path Functions)."""

    kind: str
    """One of :data:`TARGET_KINDS`."""
    params: dict[str, Any]
    """The kind's parameters (lengths [m], angles [rad]); for waypoints ``points`` (n rows
    of (x, y)) and, with fixed timing, ``times`` (n,), as tuples."""
    duration: float | None
    """T [s] of a fixed time law; for free timing the first guess, or None."""
    timing: str = "fixed"
    """``fixed`` (a time law) or ``free`` (the optimiser picks s(t) and T)."""
    ramp_up: float = 0.0
    """[s]"""
    ramp_down: float = 0.0
    """[s]"""
    origin: tuple[float, float] = (0.0, 0.0)
    """[m]"""
    rotation: float = 0.0
    """[rad]"""
    min_duration: float | None = None
    """Lower bound of the final time [s] (free timing)."""
    max_duration: float | None = None
    """Upper bound of the final time [s] (free timing)."""

    @property
    def free(self) -> bool:
        return self.timing == "free"

    def describe(self) -> dict[str, Any]:
        """A JSON-friendly description."""
        params = {k: (np.asarray(v).tolist() if isinstance(v, (list, tuple, np.ndarray)) else v)
                  for k, v in self.params.items()}
        return {"kind": self.kind, "timing": self.timing, "duration": self.duration,
                "ramp_up": self.ramp_up, "ramp_down": self.ramp_down,
                "origin": list(self.origin), "rotation": self.rotation, **params}


# ---- settings of the voltage optimiser ------------------------------------------------------

SCHEMES = ("legendre", "radau", "hermite_simpson")
"""Collocation schemes (:mod:`gaussopt.optimal.schemes`)."""
HOLDS = ("linear", "zero_order")
GUESSES = ("target", "simulation")


@frozen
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


@frozen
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
    target_tolerance: float = 0.25
    """[m] the largest distance from the target that the replay (else the collocation
    trajectory) may keep for the target to count as reached."""


# ---- what was understood ---------------------------------------------------------------

DESCRIBE_UNITS: dict[str, str] = {
    "m": "kg",
    "J": "kg m^2",
    "c": "V s/rad",
    "electrical_time_constant": "s",
    "N1": "N",
    "N2": "N",
    "N_casters": "N",
    "friction_bound_1": "N m",
    "friction_bound_2": "N m",
    "breakaway_voltage_1": "V",
    "breakaway_voltage_2": "V",
    "duration": "s",
    "dt": "s",
}
"""Units of the numeric entries of :func:`describe`."""


def describe(problem: Problem) -> dict[str, Any]:
    """What was understood from a problem: derived quantities, for a ``validate`` command.

    Returns a flat dict: ``name``, ``source``, ``m``, ``J`` (eq. 14), ``c`` and
    ``c_from_datasheet`` (eq. 15), ``electrical_time_constant`` (L/R), the static loads
    ``N1``, ``N2``, ``N_casters``, ``friction_bound_k`` = delta N_k, the stall voltage
    ``breakaway_voltage_k`` = R delta N_k / (n c) that a stuck wheel k needs to start
    turning, and ``voltage_segments``, ``duration``, ``dt``, ``steps`` (None without a
    simulation section). Units in :data:`DESCRIBE_UNITS`.
    """
    rb = problem.robot
    mo = rb.motors
    n1, n2, nc = rb.static_loads()
    fb = rb.friction_bounds()
    robot_raw = problem.raw.get("robot") if isinstance(problem.raw, dict) else None
    motors_raw = robot_raw.get("motors") if isinstance(robot_raw, dict) else None
    sim = problem.simulation
    steps: int | None = None
    if sim is not None and sim.duration is not None:
        ratio = sim.duration / sim.dt
        # duration / dt, rounded when it is an integer up to round-off (5.0 / 0.001)
        near = round(ratio)
        steps = int(near) if abs(ratio - near) <= 1e-9 * max(1.0, ratio) else math.ceil(ratio)
    return {
        "name": problem.name,
        "source": problem.source,
        "m": rb.m,
        "J": rb.J,
        "c": mo.constant,
        "c_from_datasheet": isinstance(motors_raw, dict) and "datasheet" in motors_raw,
        "electrical_time_constant": rb.electrical_time_constant,
        "N1": n1,
        "N2": n2,
        "N_casters": nc,
        "friction_bound_1": float(fb[0]),
        "friction_bound_2": float(fb[1]),
        "breakaway_voltage_1": mo.resistance * float(fb[0]) / (mo.gear_ratio * mo.constant),
        "breakaway_voltage_2": mo.resistance * float(fb[1]) / (mo.gear_ratio * mo.constant),
        "voltage_segments": None if problem.voltages is None else len(problem.voltages.times),
        "duration": None if sim is None else sim.duration,
        "dt": None if sim is None else sim.dt,
        "steps": steps,
    }


# ---- outputs: the format and decimation of a run's tables ----------------------------------

OUTPUT_FORMATS = ("csv", "parquet")
"""Formats of the run tables (``output.format``)."""


@frozen
class OutputSpec:
    """The ``output`` section: how a run's ``trajectory`` and ``reactions`` tables are
    written."""

    format: str = "csv"
    """``csv`` (text, every double in its shortest round-trip form) or ``parquet``
    (columnar binary, the same columns)."""
    every: int = 1
    """Keep every K-th row (rows 0, K, 2K, ... and the last) [-]. The peaks, the drift and
    the energy balance of ``summary.json`` still come from every step."""


# ---- identification from a measured log ---------------------------------------

IDENTIFIABLE: dict[str, str] = {
    "robot.platform.mass": "m1",
    "robot.platform.yaw_inertia": "J1",
    "robot.platform.com_offset": "a",
    "robot.platform.wheelbase": "b",
    "robot.wheels.half_track": "l",
    "robot.wheels.radius": "r",
    "robot.wheels.mass": "mk",
    "robot.wheels.spin_inertia": "Jy",
    "robot.wheels.yaw_inertia": "Jz",
    "robot.motors.gear_ratio": "n",
    "robot.motors.constant": "c",
    "robot.motors.resistance": "R",
    "robot.motors.inductance": "L",
    "robot.resistance.linear": "mu_n",
    "robot.resistance.angular": "mu_b",
    "robot.rolling_friction": "delta",
    "robot.gravity": "g",
}
"""The numeric robot keys that ``identify.parameters`` may name, and their symbols in
:data:`gaussopt.problem.robot.PARAM_NAMES` (the entries of the parameter vector p)."""

LOG_MEASURABLE = ("x", "y", "psi", "V", "Omega", "phi1", "phi2", "phi1dot", "phi2dot", "i1", "i2")
"""Columns of a measured log that a fit may use, named as in ``trajectory.csv``."""
LOG_UNITS = {"x": "m", "y": "m", "psi": "rad", "V": "m/s", "Omega": "rad/s", "phi1": "rad",
             "phi2": "rad", "phi1dot": "rad/s", "phi2dot": "rad/s", "i1": "A", "i2": "A"}
INITIAL_STATE_MODES = ("free", "given")
LOG_HOLDS = ("zero_order", "linear")


@frozen
class IdentifySpec:
    """The ``identify`` section: which robot parameters a measured log is to identify,
    from which of its columns, weighted how (see the README for each key). The initial
    guesses of the parameters are the robot's values in the same problem file."""

    parameters: tuple[str, ...]
    """Keys of :data:`IDENTIFIABLE`, in the order given."""
    measured: tuple[str, ...]
    """Columns of the log the fit uses (:data:`LOG_MEASURABLE`)."""
    noise: dict[str, float]
    """Standard deviation of each measured column [its unit]: residual r = (model -
    measured) / std."""
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    """(lower, upper) of some parameters [their unit]; the others are bounded below by 0."""
    initial_state: str = "free"
    """``free`` (the initial state is fitted) or ``given`` (the problem's ``initial``)."""
    voltage_hold: str = "zero_order"
    """``zero_order`` (each logged voltage holds until the next row) or ``linear``."""
    log: str | None = None
    """The log file, relative to the problem file (``--log`` overrides it)."""
    scheme: str = "legendre"
    degree: int = 3
    max_step: float | None = None
    """Longest collocation interval [s]: longer log intervals are split; None: one
    interval per log row."""
    friction_smoothing: float = 1e-2
    """eps [rad/s] of the smooth friction sign tanh(phi'/eps), as for ``optimize``."""
    max_iterations: int = 200
    tolerance: float = 1e-8
    starts: int = 3
    """IPOPT solves: from the first guess, and ``starts - 1`` spread ones (seeded); the
    lowest cost is kept and disagreeing starts are reported."""
    loss: str = "squared"
    """``squared`` (least squares) or ``soft_l1`` (robust: linear beyond ``loss_scale``)."""
    loss_scale: float = 3.0
    """k of the soft L1 loss [standard deviations of the weighted residual]."""
    bootstrap: int = 0
    """Resamples of the residual bootstrap of the stds (0: none)."""
    """IPOPT tol."""


# ---- closed-loop tracking (gaussopt track) ------------------------------------------------

CONTROL_KINDS = ("mpc", "lqr", "open_loop")
"""Controllers of a ``control`` section (:mod:`gaussopt.control`)."""
MPC_SOLVERS = ("rti", "sqp", "ipopt")
"""How the MPC's NLP is solved each period: one SQP iteration (real-time iteration),
SQP to convergence, or IPOPT (:mod:`gaussopt.control.mpc`)."""
NOISE_KEYS = ("x", "y", "psi", "V", "Omega", "i1", "i2")
"""The reduced state the controller reads, in order (units m, m, rad, m/s, rad/s, A, A)."""


@frozen
class ControlSpec:
    """The ``control`` section: a controller that re-plans from the measured state every
    ``period`` in the exact simulator (see the README, "Closed-loop tracking")."""

    kind: str = "mpc"
    """One of :data:`CONTROL_KINDS`."""
    period: float = 0.05
    """Control period [s], a multiple of ``simulation.dt``. The voltages are ramped: the
    command is continuous and linear in t between knots, each period fixing it from the
    control instant + ``delay`` on."""
    horizon: float = 1.0
    """MPC horizon [s], at least one period."""
    intervals: int = 10
    """Collocation intervals over the horizon (MPC)."""
    weights: Weights | None = None
    """Tracking and effort weights (None: the ``optimize`` section's)."""
    delay: float = 0.0
    """Computation delay [s]: voltages computed from the state at t act from t + delay."""
    noise: tuple[float, ...] = (0.0,) * 7
    """(7,) standard deviations of the state the controller reads, in the order of
    :data:`NOISE_KEYS` [m, m, rad, m/s, rad/s, A, A]; drawn from the run's seed."""
    solver: str = "rti"
    """One of :data:`MPC_SOLVERS`."""
    max_failures: int = 5
    """Failed solves in a row that stop the run (exit 3)."""

    def weights_or(self, settings: OptimizeSettings) -> Weights:
        """The weights in force: this section's, else the ``optimize`` section's."""
        return self.weights if self.weights is not None else settings.weights


def nominal_problem(problem: Problem) -> Problem:
    """The problem for the nominal robot that a plan is made for: no disturbances (road,
    payloads) and rolling without slip (``slip_friction`` 0); the rest as it is."""
    robot = replace(problem.robot, slip_friction=0.0)
    return replace(problem, disturbances=None, robot=robot)


def perturbed_sections(problem: Problem) -> tuple[str, ...]:
    """The keys of a problem that the nominal robot leaves out (:func:`nominal_problem`):
    ``disturbances`` and ``robot.slip_friction`` when they are given."""
    out = []
    if problem.disturbances is not None:
        out.append("disturbances")
    if problem.robot.slip_friction > 0.0:
        out.append("robot.slip_friction")
    return tuple(out)


# ---- load spectra of the reactions (gaussopt.fatigue) ----------------------------------

SPECTRA_REACTIONS = (
    "R12", "M12", "F_lat", "N1", "N2", "F_susp", "N_casters",
    "R12_x", "R12_y", "F_lat1", "F_lat2", "F_trac1", "F_trac2", "M_fr1", "M_fr2",
    "Rw1_x", "Rw1_y", "Mw1", "Rw2_x", "Rw2_y", "Mw2", "Fg1_wx", "Fg1_wy", "Fg2_wx", "Fg2_wy",
)
"""The reactions a spectrum may name: columns of ``reactions.csv``, and ``R12``, which is
hypot(R12_x, R12_y) [N]."""
SPECTRA_DEFAULT_REACTIONS = ("R12", "M12", "F_lat", "N1", "N2", "F_susp", "N_casters")
"""The reactions of a spectrum by default: ``F_susp`` only for a run on a road (eq. 17),
``N_casters`` where the table has the casters' load (:meth:`SpectraSpec.reactions_for`)."""
SPECTRA_DEFAULT_EXPONENTS = (3.0, 5.0, 10.0)
"""Wöhler (S-N) exponents M of the damage-equivalent loads by default."""


@frozen
class SpectraSpec:
    """The ``spectra`` section: load spectra of the constraint reactions (rainflow counting
    after ASTM E1049-85, damage-equivalent loads, range-mean matrices, PSDs).

    The damage-equivalent load of a reaction for exponent M is DEL = (sum n_i S_i^M /
    N_ref)^(1/M) over its rainflow cycles (ranges S_i, n_i = 1 for a full cycle, 0.5 for a
    half cycle), with N_ref = ``reference_cycles``, or, with ``reference_distance`` D,
    N_ref = (distance travelled) / D: the range that, once every D metres, does the same
    damage."""

    reactions: tuple[str, ...] | None = None
    """Names of :data:`SPECTRA_REACTIONS`, in order; None: :data:`SPECTRA_DEFAULT_REACTIONS`
    as the run has them."""
    wohler_exponents: tuple[float, ...] = SPECTRA_DEFAULT_EXPONENTS
    """M > 0 of each damage-equivalent load."""
    reference_cycles: float | None = 1e6
    """N_ref; None when ``reference_distance`` is given."""
    reference_distance: float | None = None
    """D [m]: N_ref = distance travelled / D (instead of ``reference_cycles``)."""
    bins: int = 64
    """Range bins of the spectrum (and of each axis of the range-mean matrix)."""
    start: float = 0.0
    """t [s] of the first row counted (the key ``from``): the run-up before it is left out."""

    def reactions_for(self, road: bool, available=("N_casters",)) -> tuple[str, ...]:
        """The reactions in force: the named ones, or the defaults: ``F_susp`` for a run on
        a road (``road``), ``N_casters`` where ``available`` (the names a table has) holds
        it."""
        if self.reactions is not None:
            return self.reactions
        skip = {"F_susp"} if not road else set()
        if "N_casters" not in available:
            skip.add("N_casters")
        return tuple(r for r in SPECTRA_DEFAULT_REACTIONS if r not in skip)
