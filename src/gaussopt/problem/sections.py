"""The sections of a problem file, declared as schema nodes (:mod:`gaussopt.problem.schema`)
that validate each key and build the specs, and the checks across sections.

:data:`PROBLEM` is the whole file: :func:`parse_problem` validates with it, and
:func:`json_schema` exports it for editors (``gaussopt schema``). Every error is a one-line
:class:`ProblemError` naming the file and the key path.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .robot import (
    Motors,
    Platform,
    Robot,
    Wheels,
    check_platform,
    motor_constant_from_datasheet,
    robot_value,
    with_payload,
)
from .schema import (
    ABSENT,
    EMPTY,
    MAX_STEPS,
    Build,
    Choice,
    Ctx,
    Custom,
    Integer,
    ListOf,
    Node,
    Number,
    Numbers,
    Options,
    Pair,
    ProblemError,
    Record,
    Seed,
    Text,
    Variant,
    expected,
    join,
    mapping,
    missing,
    number,
)
from .specs import (
    CONTROL_KINDS,
    FINAL_KEYS,
    GUESSES,
    HOLDS,
    IDENTIFIABLE,
    INITIAL_STATE_MODES,
    ISO8608_GD0,
    LOG_HOLDS,
    LOG_MEASURABLE,
    MPC_SOLVERS,
    NOISE_KEYS,
    OUTPUT_FORMATS,
    SCHEMES,
    TARGET_KINDS,
    TIMINGS,
    BumpsSpec,
    ControlSpec,
    Disturbances,
    IdentifySpec,
    InitialState,
    Iso8608Spec,
    MovingPayloadSpec,
    OptimizeSettings,
    OutputSpec,
    PayloadSpec,
    Problem,
    RoadSpec,
    SimulationSettings,
    TableSpec,
    TargetSpec,
    VoltageSchedule,
    Weights,
)  # (two statements: the identify section came later)

# ==================================================================================

def _platform(v: dict[str, Any], ctx: Ctx) -> Platform:
    if not v["com_offset"] < v["wheelbase"]:
        raise ctx.expected(
            "com_offset",
            f"a value in [0, wheelbase = {v['wheelbase']!r}) (with a >= b the casters carry "
            "no or negative load and the robot tips over the driving axle)",
        )
    return Platform(**v)


PLATFORM = Record({
    "mass": Number("positive", "m1 [kg]", doc="platform mass, without the driving wheels"),
    "yaw_inertia": Number("positive", "J1 [kg m^2]", doc="platform yaw inertia about its centre of mass C1"),
    "com_offset": Number("nonnegative", "a [m]", doc="distance from A (axle midpoint) to C1, along the heading; below the wheelbase"),
    "wheelbase": Number("positive", "b [m]", doc="distance from A to the front casters' axle"),
}, build=_platform, doc="the platform (body 1) without its driving wheels")

WHEELS = Record({
    "half_track": Number("positive", "l [m]", doc="half the distance between the driving wheels"),
    "radius": Number("positive", "r [m]", doc="wheel radius"),
    "mass": Number("nonnegative", "mk [kg]", doc="mass of one driving wheel"),
    "spin_inertia": Number("positive", "Jy [kg m^2]", doc="inertia of one wheel about its axle"),
    "yaw_inertia": Number("nonnegative", "Jz [kg m^2]", default=0.0, doc="inertia of one wheel about the vertical"),
}, build=lambda v, ctx: Wheels(**v), doc="the two driving wheels (identical)")


def _datasheet(v: dict[str, Any], ctx: Ctx) -> float:
    if not v["starting_torque"] > v["rated_torque"]:
        raise ctx.expected(
            "starting_torque",
            f"a value greater than rated_torque = {v['rated_torque']!r} "
            "(else the motor constant of eq. 15 is <= 0)",
        )
    c = motor_constant_from_datasheet(**v)
    if not (math.isfinite(c) and c > 0.0):
        raise ctx.expected("", "a datasheet giving a positive, finite motor constant (eq. 15)", c)
    return c


DATASHEET = Record({
    "starting_torque": Number("positive", "M1 [N m]", doc="stall torque at the rated voltage"),
    "rated_torque": Number("positive", "M2 [N m]", doc="torque at the rated point"),
    "rated_speed": Number("positive", "gamma_H [rad/s]", doc="motor shaft speed at the rated point"),
    "rated_voltage": Number("positive", "U_H [V]", doc="rated voltage"),
}, build=_datasheet, default=ABSENT, doc="datasheet values giving the motor constant by eq. 15: "
   "c = (M1 - M2) U_H / (gamma_H M1); give either this or 'constant'")


def _motors(v: dict[str, Any], ctx: Ctx) -> Motors:
    has_c, has_ds = "constant" in ctx.node, "datasheet" in ctx.node
    if has_c and has_ds:
        raise ProblemError(f"{ctx.src}: {ctx.path}: expected exactly one of 'constant' or 'datasheet', got both")
    if not has_c and not has_ds:
        raise missing(ctx.src, ctx.at("constant"), " (give either 'constant' or 'datasheet')")
    c = v["constant"] if has_c else v["datasheet"]
    return Motors(gear_ratio=v["gear_ratio"], constant=c, resistance=v["resistance"], inductance=v["inductance"])


MOTORS = Record({
    "gear_ratio": Number("positive", "n [-]", doc="gear ratio: the wheel torque is n c i"),
    "constant": Number("positive", "c [V s/rad]", default=ABSENT,
                       doc="motor constant (eq. 14-16), V s/rad = N m/A; give either this or 'datasheet'"),
    "datasheet": DATASHEET,
    "resistance": Number("positive", "R [ohm]", doc="armature resistance"),
    "inductance": Number("positive", "L [H]", doc="armature inductance"),
}, build=_motors, doc="the two DC motors (identical), eq. 14-15")

ROAD_RESISTANCE = Record({
    "linear": Number("nonnegative", "mu_n [N s/m]", default=0.0, doc="linear road resistance: force -mu_n V at A"),
    "angular": Number("nonnegative", "mu_b [N m s]", default=0.0, doc="angular road resistance: moment -mu_b Omega"),
}, default=EMPTY, doc="road resistance")


def _finite(value: Any) -> bool:
    return isinstance(value, float) and math.isfinite(value)


def _check_derived(robot: Robot, ctx: Ctx) -> None:
    """The quantities that follow from the parameters (eq. 14's m and J, the static loads,
    the friction bounds and breakaway voltages, n c and L/R) must be finite, and those the
    model divides by must be normal positive numbers: values each plausible on its own can
    still underflow or overflow together (a radius of 1e-170 squares to 0)."""
    w, mo = robot.wheels, robot.motors
    checks: list[tuple[str, str, Callable[[], float], bool]] = [
        ("wheels.radius", "r^2", lambda: w.radius * w.radius, True),
        ("wheels.half_track", "l^2", lambda: w.half_track * w.half_track, True),
        ("motors.gear_ratio", "n c", lambda: mo.gear_ratio * mo.constant, True),
        ("motors.inductance", "L/R", lambda: mo.inductance / mo.resistance, True),
        ("platform.mass", "m (eq. 14)", lambda: robot.m, True),
        ("platform.yaw_inertia", "J (eq. 14)", lambda: robot.J, True),
        ("platform.mass", "the static loads", lambda: sum(robot.static_loads()), False),
        ("rolling_friction", "the friction bounds delta N_k", lambda: float(robot.friction_bounds().sum()), False),
        ("motors.resistance", "the breakaway voltage R delta N / (n c)",
         lambda: mo.resistance * float(robot.friction_bounds().max()) / (mo.gear_ratio * mo.constant), False),
    ]
    with np.errstate(all="ignore"):
        for key, name, fn, positive in checks:
            try:
                value = float(fn())
            except (ZeroDivisionError, OverflowError):
                value = math.nan
            if not math.isfinite(value) or (positive and not value >= sys.float_info.min):
                raw = ctx.node
                for part in key.split("."):
                    raw = raw.get(part) if isinstance(raw, dict) else None
                raise ctx.expected(key, f"a value that keeps the derived quantities finite (with it {name} = "
                                   f"{value:.3g})", raw)


def _robot(v: dict[str, Any], ctx: Ctx) -> Robot:
    robot = Robot(
        platform=v["platform"], wheels=v["wheels"], motors=v["motors"],
        resistance_linear=v["resistance"]["linear"], resistance_angular=v["resistance"]["angular"],
        rolling_friction=v["rolling_friction"], gravity=v["gravity"], slip_friction=v["slip_friction"],
    )
    _check_derived(robot, ctx)
    return robot


ROBOT = Record({
    "platform": PLATFORM,
    "wheels": WHEELS,
    "motors": MOTORS,
    "resistance": ROAD_RESISTANCE,
    "rolling_friction": Number("nonnegative", "delta [m]", default=0.0,
                               doc="rolling friction coefficient of eq. 16: |M_fr,k| <= delta N_k"),
    "gravity": Number("nonnegative", "g [m/s^2]", default=9.81, doc="gravitational acceleration"),
    "slip_friction": Number("nonnegative", "mu [-], 0 for no slip", default=0.0,
                            doc="tyre-road friction coefficient; 0: rolling without slip (eq. 2)"),
}, build=_robot, doc="the robot: platform, two driving wheels, two DC motors, massless casters")

# =========================================================================================
# initial state, voltages, simulation, seed, name
# =========================================================================================

INITIAL = Record({
    "x": Number("any", "x [m]", 0.0, doc="world x of A, the axle midpoint"),
    "y": Number("any", "y [m]", 0.0, doc="world y of A"),
    "psi": Number("any", "psi [rad]", 0.0, doc="heading, counter-clockwise from the world x axis"),
    "V": Number("any", "V [m/s]", 0.0, doc="speed of A along the heading (eq. 4)"),
    "Omega": Number("any", "Omega [rad/s]", 0.0, doc="yaw rate (eq. 4)"),
    "i1": Number("any", "i1 [A]", 0.0, doc="armature current of motor 1 (the right-hand wheel)"),
    "i2": Number("any", "i2 [A]", 0.0, doc="armature current of motor 2 (the left-hand wheel)"),
    "phi1": Number("any", "phi1 [rad]", 0.0, doc="spin angle of wheel 1"),
    "phi2": Number("any", "phi2 [rad]", 0.0, doc="spin angle of wheel 2"),
}, build=lambda v, ctx: InitialState(**v), default=ABSENT, doc="the initial state (at rest at the origin by default)")

VOLTAGE_KNOT = Record({
    "t": Number("nonnegative", "t [s]", doc="from this time on (the first is 0, then increasing)"),
    "U1": Number("any", "U1 [V]", doc="voltage of motor 1"),
    "U2": Number("any", "U2 [V]", doc="voltage of motor 2"),
})


def _voltages(knots: list[dict[str, float]], ctx: Ctx) -> VoltageSchedule:
    times: list[float] = []
    for k, v in enumerate(knots):
        if k == 0 and v["t"] != 0.0:
            raise expected(ctx.src, f"{ctx.path}[0].t", "0 (the schedule starts at t = 0)", ctx.node[0]["t"])
        if k > 0 and not v["t"] > times[-1]:
            raise expected(ctx.src, f"{ctx.path}[{k}].t",
                           f"a time greater than {ctx.path}[{k - 1}].t = {times[-1]!r}", ctx.node[k]["t"])
        times.append(v["t"])
    return VoltageSchedule(times=tuple(times), U1=tuple(v["U1"] for v in knots), U2=tuple(v["U2"] for v in knots))


VOLTAGES = ListOf(VOLTAGE_KNOT, what="a non-empty list of {t, U1, U2} mappings", build=_voltages,
                  default=ABSENT, doc="the voltage schedule: each knot holds from its t until the next")


def _simulation(v: dict[str, float], ctx: Ctx) -> SimulationSettings:
    if v["duration"] is None:  # only a problem with a control section may leave it out (_check_control)
        return SimulationSettings(duration=None, dt=v["dt"])
    if v["dt"] > v["duration"]:
        raise ctx.expected("dt", f"a step no longer than duration = {v['duration']!r}")
    if v["duration"] / v["dt"] > MAX_STEPS:
        raise ctx.expected("dt", f"at most {MAX_STEPS:g} steps (duration / dt = {v['duration'] / v['dt']:.3g})")
    return SimulationSettings(**v)


SIMULATION = Record({
    "duration": Number("positive", "duration [s]", ABSENT,
                       doc="simulated time (required, but in a tracking problem: there the target sets it)"),
    "dt": Number("positive", "dt [s]", default=1e-3, doc="fixed step of the integration and the output"),
}, build=_simulation, default=ABSENT, doc="the simulated time and step (with 'voltages')")

NAME = Text(default=ABSENT, doc="the problem's name (default: the file name without .yaml)")
SEED = Seed(default=ABSENT, doc="seed of the random disturbances (default 0)")

# =========================================================================================
# disturbances (eq. 17, Fig. 4)
# =========================================================================================

ROAD_MIN_STEP = 1e-4
"""The finest table spacing of a generated road [m] (a bump's width / 10, an ISO 8608 road's
step): the simulator's road windows then cover at least 2.5 cm around the robot in a step."""
ROAD_MAX_BUMPS = 1e7
"""Most bumps over a bumps road's length (drawn as the robot reaches them, 16 bytes each)."""
ROAD_MAX_HARMONICS = 1e6
"""Most harmonics of an ISO 8608 road, (1/wavelength.min - 1/wavelength.max) x length: its
spectrum and the transform that samples it hold a few times as many complex numbers."""


SUSPENSION = Record({
    "stiffness": Number("positive", "c of eq. 17 [N/m]", doc="vertical stiffness under the body (not the motor constant)"),
    "damping": Number("nonnegative", "alpha of eq. 17 [N s/m]", doc="vertical damping"),
}, doc="the body's suspension on the road (eq. 17)")
_LENGTH = Number("positive", "[m]", 100.0, doc="length of road generated; flat beyond it")


def _road(profile: Callable[[dict[str, Any], Ctx], Any]) -> Build:
    def build(v: dict[str, Any], ctx: Ctx) -> RoadSpec:
        susp = v["suspension"]
        return RoadSpec(susp["stiffness"], susp["damping"], profile(v, ctx))
    return build


def _bumps(v: dict[str, Any], ctx: Ctx) -> BumpsSpec:
    amp, spc, width, length = v["amplitude"], v["spacing"], v["width"], v["length"]
    if width / 10.0 < ROAD_MIN_STEP:
        raise ctx.expected("width", f"a bump width of at least {10 * ROAD_MIN_STEP:g} m (the road is sampled at width / 10)")
    if abs(amp["mean"]) + 3 * amp["std"] > 1.0:
        raise ctx.expected("amplitude", "bump heights below 1 m")
    if length / max(spc["mean"], width) > ROAD_MAX_BUMPS:
        raise ctx.expected("spacing", f"at most {ROAD_MAX_BUMPS:g} bumps over the length "
                           f"(length / spacing.mean = {length / max(spc['mean'], width):.3g})")
    return BumpsSpec(amp["mean"], amp["std"], spc["mean"], spc["std"], width, length, v["start"])


def _table(v: dict[str, Any], ctx: Ctx) -> TableSpec:
    ss, hh = v["s"], v["h"]
    if len(ss) != len(hh):
        raise ctx.expected("h", f"as many heights as distances ({len(ss)})", len(hh))
    for k in range(1, len(ss)):
        if not ss[k] > ss[k - 1]:
            raise expected(ctx.src, f"{ctx.at('s')}[{k}]", f"a distance greater than {ss[k - 1]:g}", ss[k])
    return TableSpec(ss, hh)


def _iso8608(v: dict[str, Any], ctx: Ctx) -> Iso8608Spec:
    wl, step, length = v["wavelength"], v["step"], v["length"]
    if not wl["min"] < wl["max"]:
        raise expected(ctx.src, ctx.at("wavelength.max"), f"a wavelength above min = {wl['min']:g}", wl["max"])
    if step > wl["min"] / 2:
        raise ctx.expected("step", f"a step at most half the shortest wavelength ({wl['min'] / 2:g} m)", step)
    if step < ROAD_MIN_STEP:
        raise ctx.expected("step", f"a step of at least {ROAD_MIN_STEP:g} m", step)
    harmonics = (1.0 / wl["min"] - 1.0 / wl["max"]) * length
    if harmonics > ROAD_MAX_HARMONICS:
        raise ctx.expected("length", f"at most {ROAD_MAX_HARMONICS:g} harmonics, (1/wavelength.min - "
                           f"1/wavelength.max) x length (here {harmonics:.3g})", length)
    return Iso8608Spec(v["class"], wl["min"], wl["max"], length, step)


def _road_class(value: Any, src: str, path: str) -> str:
    if not isinstance(value, str) or value.upper() not in ISO8608_GD0:
        raise expected(src, path, "an ISO 8608 road class A ... H", value)
    return value.upper()


_MEAN_STD = {"std": Number("nonnegative", "[m]", 0.0, doc="standard deviation")}

ROAD = Variant("kind", {
    "bumps": Record({
        "kind": Choice(("bumps",)),
        "suspension": SUSPENSION,
        "length": _LENGTH,
        "amplitude": Record({"mean": Number("any", "[m]", doc="mean height"), **_MEAN_STD},
                            doc="height of each bump [m], normal distribution"),
        "spacing": Record({"mean": Number("positive", "[m]", doc="mean distance"), **_MEAN_STD},
                          doc="distance from one bump's start to the next [m] (at least one width)"),
        "width": Number("positive", "[m]", doc="length of one raised-cosine bump"),
        "start": Number("nonnegative", "[m]", ABSENT, doc="start of the first bump (default: one mean spacing)"),
    }, build=_road(_bumps), doc="raised-cosine bumps of random height and spacing"),
    "table": Record({
        "kind": Choice(("table",)),
        "suspension": SUSPENSION,
        "s": Numbers("distance travelled [m]", doc="distance travelled [m], increasing"),
        "h": Numbers("road height [m]", doc="road height [m] at each s, linear in between"),
    }, build=_road(_table), doc="a road given as a table"),
    "iso8608": Record({
        "kind": Choice(("iso8608",)),
        "suspension": SUSPENSION,
        "length": _LENGTH,
        "class": Custom(parse_fn=_road_class, schema={"type": "string", "pattern": "^[A-Ha-h]$"},
                        doc="ISO 8608 road class A ... H: displacement PSD Gd(n0) = 16e-6 m^3 (A) ... 262144e-6 m^3 (H)"),
        "wavelength": Record({"min": Number("positive", "[m]", 0.35), "max": Number("positive", "[m]", 90.0)},
                             default=EMPTY, doc="the band of the profile [m]"),
        "step": Number("positive", "[m]", 0.05, doc="spacing of the profile's samples"),
    }, build=_road(_iso8608), doc="a random profile of an ISO 8608 road class"),
}, what="one of bumps, table, iso8608", missing_note=" (bumps, table or iso8608)", default=ABSENT,
   doc="a rough road under the body (eq. 17)")

PAYLOAD = Record({
    "mass": Number("positive", "payload mass [kg]"),
    "time": Number("nonnegative", "landing time [s]"),
    "position": Pair(doc="where it lands, [x1, y1] in the platform frame from A [m]"),
    "mode": Choice(("continuous", "drop"), default="continuous", what="continuous or drop",
                   doc="continuous: velocities continuous (Fig. 4b); drop: a plastic impact"),
    "yaw_inertia": Number("nonnegative", "payload yaw inertia [kg m^2]", default=0.0),
}, build=lambda v, ctx: PayloadSpec(v["mass"], v["time"], v["position"], v["mode"], v["yaw_inertia"]),
   default=ABSENT, doc="a payload that lands on the platform at a given time (Fig. 4b)")

MOVING_PAYLOAD = Record({
    "mass": Number("positive", "moving payload mass [kg]"),
    "from": Pair(doc="r0: one end of its path, platform frame from A [m]"),
    "to": Pair(doc="r1: the other end [m]"),
    "period": Number("positive", "period of the path [s]"),
    "yaw_inertia": Number("nonnegative", "payload yaw inertia [kg m^2]", default=0.0),
}, build=lambda v, ctx: MovingPayloadSpec(v["mass"], v["from"], v["to"], v["period"], v["yaw_inertia"]),
   default=ABSENT, doc="a payload moving on the platform along r(t) = r0 + (r1 - r0)(1 - cos(2 pi t / T))/2")

DISTURBANCES = Record({
    "road": ROAD,
    "payload": PAYLOAD,
    "moving_payload": MOVING_PAYLOAD,
}, build=lambda v, ctx: Disturbances(road=v["road"], payload=v["payload"], moving_payload=v["moving_payload"]),
   default=ABSENT, doc="random and abrupt disturbing forces")


def _check_disturbances(parsed: dict[str, Any], src: str) -> None:
    dist = parsed.get("disturbances")
    if dist is None:
        return
    mp = dist.moving_payload
    if mp is not None:
        plat, l = parsed["robot"].platform, parsed["robot"].wheels.half_track
        for key, (px, py) in (("from", mp.start_at), ("to", mp.end_at)):
            if not (0.0 <= px < plat.wheelbase and abs(py) < l):
                raise expected(src, f"disturbances.moving_payload.{key}",
                               "a point over the platform, 0 <= x1 < wheelbase and |y1| < half_track", [px, py])
    if dist.payload is None:
        return
    loaded = with_payload(parsed["robot"], dist.payload)
    why = check_platform(loaded.platform, loaded.wheels.half_track)
    if why:
        raise expected(src, "disturbances.payload.position", f"a position where the robot stands ({why})",
                       list(dist.payload.position))

# =========================================================================================
# target
# =========================================================================================

_TIMING = Choice(TIMINGS, default="fixed", what="fixed or free",
                 doc="fixed: a time law over 'duration'; free: the optimiser picks s(t) and T")
_BOUNDS_T = {
    "min_duration": Number("positive", "[s]", ABSENT, doc="free timing: lower bound of T (default T/20)"),
    "max_duration": Number("positive", "[s]", ABSENT, doc="free timing: upper bound of T (default 20 T)"),
}
_SHAPE_COMMON = {
    "timing": _TIMING,
    "duration": Number("positive", "[s]", ABSENT, doc="T (fixed timing: required; free: the first guess)"),
    "ramp_up": Number("nonnegative", "[s]", 0.0, doc="C3 ramp of the progress at the start"),
    "ramp_down": Number("nonnegative", "[s]", 0.0, doc="C3 ramp of the progress at the end"),
    "origin": Pair(what="a pair [x, y] [m]", meaning="", default=(0.0, 0.0), doc="placement of the shape [m]"),
    "rotation": Number("any", "[rad]", 0.0, doc="rotation of the shape [rad]"),
    **_BOUNDS_T,
}
_SHAPES: dict[str, dict[str, Node]] = {
    "line": {"length": Number("positive", "length [m]")},
    "circle": {"radius": Number("positive", "radius [m]"), "turns": Number("positive", "turns [-]", 1.0),
               "direction": Choice(("left", "right"), default="left", what="left or right")},
    "figure_eight": {"amplitude": Number("positive", "amplitude A [m]"), "turns": Number("positive", "turns [-]", 1.0)},
    "lane_change": {"offset": Number("any", "lateral offset [m], + to the left"),
                    "length": Number("positive", "length of the run along x [m]"),
                    "transition": Number("positive", "length of the lateral move [m]")},
}


def _timing_keys(v: dict[str, Any], ctx: Ctx, allowed_fixed: tuple[str, ...]) -> None:
    """With fixed timing the bounds of T are not keys of the section."""
    if v["timing"] == "fixed":
        for key in ("min_duration", "max_duration"):
            if key in ctx.node:
                raise ProblemError(f"{ctx.src}: {ctx.at(key)}: unknown key (expected one of: "
                                   f"{', '.join(sorted(allowed_fixed))})")


def _duration_bounds(v: dict[str, Any], ctx: Ctx, duration: float | None) -> None:
    lo, hi = v["min_duration"], v["max_duration"]
    if lo is not None and hi is not None and not lo < hi:
        raise ctx.expected("max_duration", f"a value greater than min_duration = {lo!r}")
    if v["timing"] == "free" and duration is not None:
        if (lo is not None and duration < lo) or (hi is not None and duration > hi):
            raise ctx.expected("duration", "a first guess within [min_duration, max_duration]")


def _shape(kind: str) -> Callable[[dict[str, Any], Ctx], TargetSpec]:
    def build(v: dict[str, Any], ctx: Ctx) -> TargetSpec:
        allowed = tuple(k for k in ("kind", *_SHAPES[kind], *_SHAPE_COMMON) if not k.endswith("_duration"))
        _timing_keys(v, ctx, allowed)
        if v["timing"] == "fixed" and v["duration"] is None:
            raise missing(ctx.src, ctx.at("duration"))
        params = {k: v[k] for k in _SHAPES[kind]}
        if kind == "lane_change" and not params["transition"] <= params["length"]:
            raise ctx.expected("transition", f"at most length = {params['length']!r}")
        duration = v["duration"]
        if duration is not None and not v["ramp_up"] + v["ramp_down"] < duration:
            raise ctx.expected("ramp_up", f"ramp_up + ramp_down < duration = {duration!r}", ctx.node.get("ramp_up", 0.0))
        _duration_bounds(v, ctx, duration)
        return TargetSpec(kind=kind, params=params, duration=duration, timing=v["timing"], ramp_up=v["ramp_up"],
                          ramp_down=v["ramp_down"], origin=v["origin"], rotation=v["rotation"],
                          min_duration=v["min_duration"], max_duration=v["max_duration"])
    return build


def _waypoint_rows(value: Any, src: str, path: str) -> list:
    """The rows as given (their width is checked with the timing, in the build)."""
    if not isinstance(value, list) or len(value) < 2:
        raise expected(src, path, "a list of at least two [t, x, y] (or, free timing, [x, y]) rows", value)
    return value


def _waypoints(v: dict[str, Any], ctx: Ctx) -> TargetSpec:
    free = v["timing"] == "free"
    _timing_keys(v, ctx, ("kind", "timing", "duration", "waypoints"))
    src, wpath, wp = ctx.src, ctx.at("waypoints"), v["waypoints"]
    if not free and v["duration"] is not None:
        raise ctx.expected("duration", "no duration (it is the last waypoint's t)")
    width, form = (2, "[x, y]") if free else (3, "[t, x, y]")
    rows = []
    for k, row in enumerate(wp):
        rpath = f"{wpath}[{k}]"
        if not isinstance(row, list) or len(row) != width:
            hint = " (timing: free takes [x, y] rows, timed waypoints [t, x, y])"
            raise expected(src, rpath, f"a row {form}{hint}", row)
        rows.append([number(c, src, f"{rpath}[{j}]") for j, c in enumerate(row)])
    rows_a = np.array(rows)
    if free:
        seg = np.hypot(*np.diff(rows_a, axis=0).T)
        bad = np.flatnonzero(seg <= 0.0)
        if bad.size:
            raise expected(src, f"{wpath}[{bad[0] + 1}]", f"a point different from {wpath}[{bad[0]}]", wp[bad[0] + 1])
        params = {"points": tuple(map(tuple, rows_a.tolist()))}
        duration = v["duration"]
    else:
        times, points = rows_a[:, 0], rows_a[:, 1:]
        if times[0] != 0.0:
            raise expected(src, f"{wpath}[0][0]", "t = 0 (the target starts at t = 0)", wp[0][0])
        for k in range(1, len(times)):
            if not times[k] > times[k - 1]:
                raise expected(src, f"{wpath}[{k}][0]", f"a time greater than {wpath}[{k - 1}][0] = {times[k - 1]!r}", wp[k][0])
        params = {"points": tuple(map(tuple, points.tolist())), "times": tuple(times.tolist())}
        duration = float(times[-1])
    _duration_bounds(v, ctx, duration)
    return TargetSpec(kind="waypoints", params=params, duration=duration, timing=v["timing"],
                      min_duration=v["min_duration"], max_duration=v["max_duration"])


TARGET = Variant("kind", {
    **{kind: Record({"kind": Choice((kind,)), **keys, **_SHAPE_COMMON}, build=_shape(kind))
       for kind, keys in _SHAPES.items()},
    "waypoints": Record({
        "kind": Choice(("waypoints",), default="waypoints"),
        "timing": _TIMING,
        "duration": Number("positive", "[s]", ABSENT, doc="free timing: the first guess of T"),
        "waypoints": Custom(parse_fn=_waypoint_rows, schema={
            "type": "array", "minItems": 2,
            "items": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 3}},
            doc="fixed timing: [[t, x, y], ...] (t from 0, increasing); free: [[x, y], ...]"),
        **_BOUNDS_T,
    }, build=_waypoints),
}, what=f"one of: {', '.join(TARGET_KINDS)}", missing_note=f" (one of: {', '.join(TARGET_KINDS)})",
   infer=lambda node: "waypoints" if "waypoints" in node else None,
   infer_schema=("waypoints", {"required": ["waypoints"]}), default=ABSENT,
   doc="the target path of the voltage optimiser: a shape with a time law, or waypoints")


def parse_target(node: Any, src: str, path: str) -> TargetSpec:
    """Validate a ``target`` section (:data:`TARGET`)."""
    if not isinstance(node, dict):
        raise expected(src, path, "a mapping (kind: figure_eight, ... or waypoints: [...])", node)
    return TARGET.parse(node, src, path)

# =========================================================================================
# optimize
# =========================================================================================


def _optimize(v: dict[str, Any], ctx: Ctx) -> OptimizeSettings:
    if v["scheme"] == "hermite_simpson" and "degree" in ctx.node and v["degree"] != 3:
        raise ctx.expected("degree", "3 or no degree (Hermite-Simpson is cubic)")
    return OptimizeSettings(
        intervals=v["intervals"], degree=v["degree"] if v["scheme"] != "hermite_simpson" else 3,
        scheme=v["scheme"], voltage_hold=v["voltage_hold"], voltage_bound=v["voltage_bound"],
        current_bound=v["current_bound"], weights=v["weights"], final=v["final"],
        lateral_friction=v["lateral_friction"], friction_smoothing=v["friction_smoothing"],
        friction_smoothing_start=v["friction_smoothing_start"], guess=v["guess"],
        max_iterations=v["max_iterations"], tolerance=v["tolerance"], ipopt=v["ipopt"],
    )


WEIGHTS = Record({
    "tracking": Number("nonnegative", "[1/(m^2 s)]", 100.0, doc="weight of int |p - p_ref|^2 dt"),
    "effort": Number("nonnegative", "[1/(V^2 s)]", 1e-4, doc="weight of int |U|^2 dt"),
    "energy": Number("nonnegative", "[1/J]", 0.0, doc="weight of int (U1 i1 + U2 i2) dt"),
    "final_time": Number("nonnegative", "[1/s]", ABSENT, doc="weight of T (free timing only; default 1 if free)"),
}, build=lambda v, ctx: Weights(**v), default=EMPTY, doc="objective weights")

FINAL = Record({k: Number("any", "", ABSENT) for k in FINAL_KEYS},
               build=lambda v, ctx: {k: x for k, x in v.items() if x is not None}, default=EMPTY,
               doc="final-state equalities, a subset of x, y, psi, V, Omega, i1, i2 [SI]")

OPTIMIZE = Record({
    "intervals": Integer(1, 100_000, 100, doc="N, the collocation intervals"),
    "degree": Integer(1, 9, 3, doc="collocation degree (Legendre, Radau; Hermite-Simpson is cubic)"),
    "scheme": Choice(SCHEMES, default="legendre"),
    "voltage_hold": Choice(HOLDS, default="linear", doc="linear (piecewise linear, continuous) or zero_order"),
    "voltage_bound": Number("positive", "[V]", 24.0, doc="|U_k| <= bound at every knot"),
    "current_bound": Number("positive", "[A]", 20.0, doc="|i_k| <= bound at every collocation point"),
    "weights": WEIGHTS,
    "final": FINAL,
    "lateral_friction": Number("positive", "mu [-]", ABSENT, doc="no skid: |F_lat| <= mu (N1 + N2) at every point"),
    "friction_smoothing": Number("positive", "eps [rad/s]", 1e-2, doc="width of the friction sign tanh(phi'/eps)"),
    "friction_smoothing_start": Number("positive", "eps [rad/s]", ABSENT,
                                       doc="width of a first solve of the continuation (default 10 x friction_smoothing)"),
    "guess": Choice(GUESSES, default="target", doc="target (kinematic inverse) or simulation"),
    "max_iterations": Integer(1, 100_000, 500, doc="IPOPT max_iter"),
    "tolerance": Number("positive", "IPOPT tol [-]", 1e-6, doc="IPOPT tol"),
    "ipopt": Options(doc="further IPOPT options, passed as they are"),
}, build=_optimize, default=ABSENT, doc="settings of the voltage optimiser (with 'target')")


def parse_optimize(node: Any, src: str, path: str) -> OptimizeSettings:
    """Validate an ``optimize`` section (:data:`OPTIMIZE`)."""
    return OPTIMIZE.parse(node, src, path)


def check_problem(parsed: dict[str, Any], src: str) -> None:
    """Checks across the ``target``, ``optimize`` and ``initial`` sections."""
    target: TargetSpec | None = parsed.get("target")
    settings: OptimizeSettings | None = parsed.get("optimize")
    if target is None:
        return
    tracking = parsed.get("control") is not None  # gaussopt track: disturbances are the point
    if parsed.get("disturbances") is not None and not tracking:
        raise ProblemError(
            f"{src}: disturbances: expected no disturbances in a problem with a target (the "
            "optimiser plans for the nominal robot on a flat road), got a disturbances section"
        )
    robot = parsed.get("robot")
    if robot is not None and getattr(robot, "slip_friction", 0.0) > 0.0 and not tracking:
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




def _check_optimization(parsed: dict[str, Any], src: str) -> None:
    if "target" in parsed:
        check_problem(parsed, src)

# =========================================================================================
# outputs: the format and decimation of a run's tables
# =========================================================================================

OUTPUT = Record({
    "format": Choice(OUTPUT_FORMATS, default="csv", doc="csv (full precision, shortest round-trip) or parquet"),
    "every": Integer(1, int(MAX_STEPS), 1, what=f"an integer K in [1, {MAX_STEPS:g}] (keep every K-th row)",
                     doc="keep every K-th row of the tables (the summary's peaks still come from every step)"),
}, build=lambda v, ctx: OutputSpec(format=v["format"], every=v["every"]), default=ABSENT,
   doc="how a run's tables are written")

# =========================================================================================
# identify: identification from a measured log
# =========================================================================================


def _names(allowed: tuple[str, ...], what: str) -> Custom:
    """A non-empty list of distinct names, each one of ``allowed``."""
    one = what[:-1] if what.endswith("s") else what

    def parse(node: Any, src: str, path: str) -> tuple[str, ...]:
        if not isinstance(node, list) or not node:
            raise expected(src, path, f"a non-empty list of {what}", node)
        out: list[str] = []
        for k, item in enumerate(node):
            if not isinstance(item, str) or item not in allowed:
                raise expected(src, f"{path}[{k}]", f"{one} (one of: {', '.join(allowed)})", item)
            if item in out:
                raise expected(src, f"{path}[{k}]", f"a name not already listed ({path}[{out.index(item)}])", item)
            out.append(item)
        return tuple(out)

    return Custom(parse_fn=parse, schema={"type": "array", "items": {"enum": list(allowed)}, "minItems": 1,
                                          "uniqueItems": True})


def _log_file(node: Any, src: str, path: str) -> str:
    if not isinstance(node, str) or not node.strip() or not node.isprintable():
        raise expected(src, path, "a file name (relative to the problem file)", node)
    return node.strip()


def _bound_pairs(node: Any, src: str, path: str) -> dict[str, tuple[float, float]]:
    """``{key: [lower, upper]}`` (the keys are checked against ``parameters`` in the build)."""
    if not isinstance(node, dict):
        raise expected(src, path, "a mapping", node)
    out: dict[str, tuple[float, float]] = {}
    for key, pair in node.items():
        kpath = join(path, key)
        if not isinstance(pair, list) or len(pair) != 2:
            raise expected(src, kpath, "[lower, upper]", pair)
        lo = number(pair[0], src, f"{kpath}[0]", "", "lower bound")
        hi = number(pair[1], src, f"{kpath}[1]", "", "upper bound")
        if not lo >= 0.0:
            raise expected(src, f"{kpath}[0]", "a lower bound >= 0 (robot parameters are not negative)", pair[0])
        if not hi > lo:
            raise expected(src, f"{kpath}[1]", f"an upper bound above the lower bound {lo!r}", pair[1])
        out[key] = (lo, hi)
    return out


def _identify(v: dict[str, Any], ctx: Ctx) -> IdentifySpec:
    npath = ctx.at("noise")
    mapping(ctx.node["noise"], ctx.src, npath, v["measured"])  # a std for each measured column
    noise = {k: Number("positive", f"std of {k}").parse(ctx.node["noise"][k], ctx.src, join(npath, k))
             for k in v["measured"]}
    if v["bounds"]:
        mapping(ctx.node["bounds"], ctx.src, ctx.at("bounds"), (), v["parameters"])
    if v["scheme"] == "hermite_simpson" and "degree" in ctx.node and v["degree"] != 3:
        raise ctx.expected("degree", "3 or no degree (Hermite-Simpson is cubic)")
    return IdentifySpec(
        parameters=v["parameters"], measured=v["measured"], noise=noise, bounds=v["bounds"] or {},
        initial_state=v["initial_state"], voltage_hold=v["voltage_hold"], log=v["log"], scheme=v["scheme"],
        degree=v["degree"] if v["scheme"] != "hermite_simpson" else 3, max_step=v["max_step"],
        friction_smoothing=v["friction_smoothing"], max_iterations=v["max_iterations"], tolerance=v["tolerance"],
    )


IDENTIFY = Record({
    "parameters": _names(tuple(IDENTIFIABLE), "numeric robot keys"),
    "measured": _names(LOG_MEASURABLE, "log columns"),
    "noise": Custom(parse_fn=lambda node, src, path: node, schema={
        "type": "object", "additionalProperties": {"type": "number", "exclusiveMinimum": 0}},
        doc="standard deviation of each measured column [its unit]: it weights the residuals"),
    "bounds": Custom(parse_fn=_bound_pairs, default=ABSENT, schema={
        "type": "object", "additionalProperties": {"type": "array", "items": {"type": "number"},
                                                   "minItems": 2, "maxItems": 2}},
        doc="[lower, upper] of some parameters; the others are bounded below by 0"),
    "initial_state": Choice(INITIAL_STATE_MODES, default="free", doc="free (fitted) or given (the problem's initial)"),
    "voltage_hold": Choice(LOG_HOLDS, default="zero_order",
                           doc="zero_order: each logged voltage holds until the next row; or linear"),
    "log": Custom(parse_fn=_log_file, default=ABSENT, schema={"type": "string", "minLength": 1},
                  doc="the log file, relative to the problem file (--log overrides it)"),
    "scheme": Choice(SCHEMES, default="legendre"),
    "degree": Integer(1, 9, 3, doc="collocation degree"),
    "max_step": Number("positive", "[s]", ABSENT, doc="longest collocation interval: longer log intervals are split"),
    "friction_smoothing": Number("positive", "eps [rad/s]", 1e-2, doc="width of the friction sign tanh(phi'/eps)"),
    "max_iterations": Integer(1, 100_000, 200, doc="IPOPT max_iter"),
    "tolerance": Number("positive", "IPOPT tol [-]", 1e-8, doc="IPOPT tol"),
}, build=_identify, default=ABSENT, doc="identification of robot parameters from a measured log")


def _check_identify(parsed: dict[str, Any], src: str) -> None:
    spec: IdentifySpec | None = parsed.get("identify")
    if spec is None:
        return
    if parsed.get("disturbances") is not None:
        raise ProblemError(
            f"{src}: disturbances: expected no disturbances in a problem with an identify section "
            "(the fit models a flat road without payloads), got a disturbances section")
    robot = parsed["robot"]
    if robot.slip_friction > 0.0:
        raise ProblemError(
            f"{src}: robot.slip_friction: expected 0 in a problem with an identify section (the fit "
            f"assumes rolling without slip, eq. 2), got {robot.slip_friction!r}")
    for k, key in enumerate(spec.parameters):
        value = robot_value(robot, key)
        if not value > 0.0:
            raise ProblemError(
                f"{src}: identify.parameters[{k}]: expected a parameter with a positive initial guess "
                f"(the fit scales each parameter by its guess), got {key} = {value!r}")
        lo, hi = spec.bounds.get(key, (0.0, math.inf))
        if not lo <= value <= hi:
            raise expected(src, f"identify.bounds.{key}",
                           f"bounds around the initial guess {key} = {value!r}", [lo, hi])


# =========================================================================================
# control: closed-loop tracking (gaussopt track)
# =========================================================================================

_MAX_CONTROL_INTERVALS = 1000


def _control(v: dict[str, Any], ctx: Ctx) -> ControlSpec:
    """The checks against other sections (the period against ``simulation.dt``, the run's
    length) are :func:`_check_control`'s."""
    if not v["horizon"] >= v["period"]:
        raise ctx.expected("horizon", f"a horizon of at least one control period (period = {v['period']!r} s)",
                           ctx.node.get("horizon", v["horizon"]))
    if not v["delay"] <= v["horizon"]:
        raise ctx.expected("delay", f"a delay of at most the horizon ({v['horizon']!r} s)")
    w = v["weights"]
    return ControlSpec(
        kind=v["kind"], period=v["period"], horizon=v["horizon"], intervals=v["intervals"],
        weights=None if w is None else Weights(tracking=w["tracking"], effort=w["effort"]),
        delay=v["delay"], noise=tuple(v["noise"][k] for k in NOISE_KEYS), solver=v["solver"],
        max_failures=v["max_failures"],
    )


CONTROL = Record({
    "kind": Choice(CONTROL_KINDS, default="mpc", doc="mpc, lqr or open_loop (the plan's voltages)"),
    "period": Number("positive", "control period [s]", 0.05,
                     doc="every period the controller reads the state and sets the voltages (a ramp)"),
    "horizon": Number("positive", "MPC horizon [s]", 1.0, doc="the MPC's horizon"),
    "intervals": Integer(1, _MAX_CONTROL_INTERVALS, 10, doc="collocation intervals over the horizon (MPC)"),
    "weights": Record({
        "tracking": Number("nonnegative", "[1/(m^2 s)]", 100.0),
        "effort": Number("nonnegative", "[1/(V^2 s)]", 1e-4),
    }, default=ABSENT, doc="the MPC's (and LQR's) weights (default: the optimize weights)"),
    "delay": Number("nonnegative", "computation delay [s]", 0.0,
                    doc="voltages computed from the state at t act from t + delay"),
    "noise": Record({k: Number("nonnegative", f"std of {k} [{u}]", 0.0)
                     for k, u in zip(NOISE_KEYS, ("m", "m", "rad", "m/s", "rad/s", "A", "A"))},
                    default=EMPTY, doc="std of the state the controller reads (seeded)"),
    "solver": Choice(MPC_SOLVERS, default="rti", doc="rti (one SQP step per period), sqp or ipopt"),
    "max_failures": Integer(1, 1_000_000, 5, doc="failed solves in a row that stop the run (exit 3)"),
}, build=_control, default=ABSENT, doc="closed-loop tracking of the target under the disturbances")


def _check_control(parsed: dict[str, Any], src: str) -> None:
    """The ``control`` section against ``simulation`` and ``target``: the period is a whole
    number of steps, the run is not too long, an LQR has a positive effort weight; and a
    ``simulation.duration`` may only be left out in a problem with a control section."""
    sim: SimulationSettings | None = parsed.get("simulation")
    control: ControlSpec | None = parsed.get("control")
    if control is None:
        if sim is not None and sim.duration is None:
            raise missing(src, "simulation.duration")
        return
    if sim is not None and sim.duration is None and parsed.get("voltages") is not None:
        raise missing(src, "simulation.duration", " (required when 'voltages' is given)")
    dt = sim.dt if sim is not None else SIMULATION.fields["dt"].default
    raw = "simulation.dt" if sim is not None else "the default simulation.dt"
    ratio = control.period / dt
    if control.period < dt * (1.0 - 1e-9):
        raise expected(src, "control.period", f"a period of at least {raw} = {dt!r} s", control.period)
    if abs(ratio - round(ratio)) > 1e-9 * max(ratio, 1.0):
        raise expected(src, "control.period", f"a whole multiple of {raw} = {dt!r} s", control.period)
    target: TargetSpec = parsed["target"]
    duration = sim.duration if sim is not None and sim.duration is not None else target.duration
    if duration is not None and not target.free:
        if duration / dt > MAX_STEPS:
            raise expected(src, "simulation.dt", f"at most {MAX_STEPS:g} steps (duration / dt = "
                           f"{duration / dt:.3g})", dt)
        if control.period > duration:
            raise expected(src, "control.period", f"a period of at most the run's duration ({duration!r} s)",
                           control.period)
    if control.kind == "lqr":
        settings = parsed.get("optimize") or OptimizeSettings()
        if not control.weights_or(settings).effort > 0.0:
            where = "control.weights.effort" if control.weights is not None else "optimize.weights.effort"
            raise expected(src, where, "a positive effort weight for an LQR (its R must be positive "
                           "definite)", control.weights_or(settings).effort)


# =========================================================================================
# the whole file
# =========================================================================================


@dataclass(frozen=True)
class _Section:
    """A top-level section: its node (or a parser ``(node, src, path) -> value``)."""

    parse: Node | Callable[[Any, str, str], Any]
    required: bool = False

    @property
    def node(self) -> Node:
        if isinstance(self.parse, Node):
            return self.parse
        return Custom(parse_fn=self.parse, schema={}, default=ABSENT)


_SECTIONS: dict[str, _Section] = {
    "name": _Section(NAME),
    "robot": _Section(ROBOT, required=True),
    "initial": _Section(INITIAL),
    "voltages": _Section(VOLTAGES),
    "simulation": _Section(SIMULATION),
    "target": _Section(TARGET),
    "optimize": _Section(OPTIMIZE),
    "disturbances": _Section(DISTURBANCES),
    "seed": _Section(SEED),
    "output": _Section(OUTPUT),
    "identify": _Section(IDENTIFY),
    "control": _Section(CONTROL),
}
"""The top-level sections and their nodes. To add a section: declare its node (or write a
parser ``(node, src, path) -> value``) and add an entry here; its value is then available to
:func:`parse_problem` as ``parsed[key]`` (the node itself stays in ``Problem.raw``)."""

_REQUIRED_TOGETHER: tuple[tuple[str, str], ...] = (
    ("voltages", "simulation"),
    ("simulation", "voltages"),
    ("optimize", "target"),
    ("control", "target"),
)
"""(a, b): if section a is present, section b must be too."""

_TOGETHER_UNLESS: dict[tuple[str, str], str] = {("simulation", "voltages"): "control"}
"""Rules of :data:`_REQUIRED_TOGETHER` waived when the named section is present (a track
problem has a simulation section for its dt, and no voltages)."""

_CROSS_CHECKS: tuple[Callable[[dict[str, Any], str], None], ...] = (
    _check_optimization, _check_disturbances, _check_identify, _check_control)
"""Checks across parsed sections, ``(parsed, src) -> None``, raising ProblemError."""

JSON_SCHEMA_ID = "https://gaussopt.invalid/problem.schema.json"


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a problem file, from the same nodes that validate
    it: types, ranges, required and unknown keys, choices, defaults and a description of
    every key. The checks across keys (a < b, increasing times, ...) are the loader's."""
    props = {key: sec.node.json_schema() for key, sec in _SECTIONS.items()}
    deps: dict[str, list[str]] = {}
    waived: dict[str, dict[str, Any]] = {}
    for a, b in _REQUIRED_TOGETHER:
        unless = _TOGETHER_UNLESS.get((a, b))
        if unless is None:
            deps.setdefault(a, []).append(b)
        else:
            waived[a] = {"anyOf": [{"required": [b]}, {"required": [unless]}]}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": JSON_SCHEMA_ID,
        "title": "gaussopt problem file",
        "description": "A wheeled mobile robot, its initial state, and what to do with it: a "
                       "voltage schedule to simulate, a target to optimise for, disturbances.",
        "type": "object",
        "properties": props,
        "required": [k for k, s in _SECTIONS.items() if s.required],
        "additionalProperties": False,
        "dependentRequired": deps,
        "dependentSchemas": waived,
    }


def parse_problem(data: Any, source: str) -> Problem:
    """Validate an already-parsed YAML object and build the :class:`Problem`.

    Parameters
    ----------
    data : Any
        The result of parsing the file (must be a mapping of sections).
    source : str
        Name of the file, used in messages and as ``Problem.source``; its stem is the
        default ``name``.

    Raises
    ------
    ProblemError
        On any malformed, missing, unknown, non-finite or non-physical entry.
    """
    src = str(source)
    if data is None:
        raise ProblemError(f"{src}: expected a mapping of sections (robot, ...), got an empty file")
    if not isinstance(data, dict):
        raise expected(src, "", "a mapping of sections (robot, ...) at top level", data)
    required = tuple(k for k, s in _SECTIONS.items() if s.required)
    optional = tuple(k for k, s in _SECTIONS.items() if not s.required)
    mapping(data, src, "", required, optional)
    for a, b in _REQUIRED_TOGETHER:
        if a in data and b not in data and _TOGETHER_UNLESS.get((a, b)) not in data:
            raise missing(src, b, f" (required when '{a}' is given)")
    parsed = {key: _SECTIONS[key].node.parse(data[key], src, key) for key in _SECTIONS if key in data}
    for check in _CROSS_CHECKS:
        check(parsed, src)
    return Problem(
        name=parsed.get("name") or Path(src).stem,
        robot=parsed["robot"],
        initial=parsed.get("initial") or InitialState(),
        voltages=parsed.get("voltages"),
        simulation=parsed.get("simulation"),
        source=src,
        raw=data,
        target=parsed.get("target"),
        optimize=parsed.get("optimize"),
        disturbances=parsed.get("disturbances"),
        seed=parsed.get("seed"),
        output=parsed.get("output"),
        identify=parsed.get("identify"),
        control=parsed.get("control"),
    )
