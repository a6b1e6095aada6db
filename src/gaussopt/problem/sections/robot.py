"""The ``robot`` section of a problem file: the platform, the wheels, the motors (or their
datasheet), the road resistance, and the checks of what follows from them.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from ..robot import Motors, Platform, Robot, Wheels, motor_constant_from_datasheet
from ..schema import ABSENT, EMPTY, Ctx, Number, ProblemError, Record, missing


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
