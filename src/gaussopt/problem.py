"""Problem files (YAML): loading, validation and the :class:`Problem` they describe.

The loader validates at the edge: every error is a :class:`ProblemError` whose message
names the file, the key path and what was expected. Nothing downstream re-checks user input.
"""

from __future__ import annotations

import bisect
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .params import Motors, Platform, Robot, Wheels, motor_constant_from_datasheet


class ProblemError(ValueError):
    """A problem file is malformed: the message names the file, the key path and what was
    expected, on one line."""


@dataclass(frozen=True)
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


@dataclass(frozen=True)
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


@dataclass(frozen=True)
class SimulationSettings:
    duration: float
    """Simulated time [s]."""
    dt: float = 1e-3
    """Fixed output/integration step [s]."""


@dataclass(frozen=True)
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
    target: Any = None
    """:class:`gaussopt.targets.Target` of the ``target`` section, or None."""
    optimize: Any = None
    """:class:`gaussopt.optimize.OptimizeSettings` of the ``optimize`` section, or None
    (an optimisation with a target but no ``optimize`` section uses the defaults)."""
    disturbances: Any = None
    """:class:`gaussopt.disturbances.Disturbances` of the ``disturbances`` section, or None."""
    seed: int | None = None
    """Seed of the random disturbances (None: fresh entropy)."""


# =======================================================================================
# Loading and validation
# =======================================================================================
#
# Every check raises ProblemError with a one-line message
#     "<file>: <key.path>: expected <what>, got <repr of what was found>"
# The top-level sections are a table (_SECTIONS: key -> parser); adding a section such as
# `target` or `optimize` is one parser function and one table entry (plus, if it must come
# with another section, one entry in _REQUIRED_TOGETHER).

MAX_MAGNITUDE = 1e9
"""Any number with a larger absolute value is rejected as implausible."""
MAX_STEPS = 1e8
"""duration / dt above this is rejected."""
MAX_FILE_BYTES = 10_000_000
"""Problem files larger than this are rejected before parsing."""

_MAX_REPR = 80


def _got(value: Any) -> str:
    """A short one-line repr of a found value."""
    text = repr(value)
    text = text.replace("\n", "\\n").replace("\r", "\\r")
    if len(text) > _MAX_REPR:
        text = text[: _MAX_REPR - 3] + "..."
    return text


def _one_line(text: str) -> str:
    """Guarantee a one-line message (reprs are already escaped; this is a safety net)."""
    return " ".join(str(text).splitlines())


def _where(src: str, path: str) -> str:
    return f"{src}: {path}: " if path else f"{src}: "


def _expected(src: str, path: str, what: str, got: Any) -> ProblemError:
    return ProblemError(_one_line(f"{_where(src, path)}expected {what}, got {_got(got)}"))


def _missing(src: str, path: str, note: str = "") -> ProblemError:
    return ProblemError(_one_line(f"{_where(src, path)}missing required key{note}"))


def _key_text(key: Any) -> str:
    if isinstance(key, str) and key and key.isprintable() and len(key) <= _MAX_REPR:
        return key
    return _got(key)


def _join(path: str, key: Any) -> str:
    return f"{path}.{_key_text(key)}" if path else _key_text(key)


def _mapping(
    node: Any, src: str, path: str, required: tuple[str, ...], optional: tuple[str, ...] = ()
) -> dict[str, Any]:
    """Check that ``node`` is a mapping with only the allowed keys and all required ones
    (unknown keys are reported first: a misspelt key is both unknown and missing)."""
    if not isinstance(node, dict):
        raise _expected(src, path, "a mapping", node)
    allowed = set(required) | set(optional)
    for key in node:
        if not isinstance(key, str) or key not in allowed:
            raise ProblemError(
                _one_line(
                    f"{_where(src, _join(path, key))}unknown key "
                    f"(expected one of: {', '.join(sorted(allowed))})"
                )
            )
    for key in required:
        if key not in node:
            raise _missing(src, _join(path, key))
    return node




def _number(value: Any, src: str, path: str, adjective: str = "", meaning: str = "") -> float:
    """A finite number of plausible magnitude (int accepted, bool rejected) as float.

    ``adjective`` ("positive", ...) and ``meaning`` ("m1 [kg]") only shape the message."""
    adj = f"{adjective} " if adjective else ""
    tail = f" ({meaning})" if meaning else ""
    what = f"a {adj}number{tail}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _expected(src, path, what, value)
    if isinstance(value, float) and not math.isfinite(value):
        raise _expected(src, path, f"a finite {adj}number{tail}", value)
    if abs(value) > MAX_MAGNITUDE:
        raise _expected(
            src, path, f"a number of plausible magnitude (|value| <= {MAX_MAGNITUDE:g}){tail}",
            value,
        )
    return float(value)


# ---- field specifications ------------------------------------------------------------
# kind: "positive" (> 0), "nonnegative" (>= 0) or "any" (finite).


@dataclass(frozen=True)
class _Field:
    kind: str
    meaning: str
    """Symbol and unit, used in messages."""
    default: float | None = None
    """None: required."""


def _check_field(value: Any, src: str, path: str, spec: _Field) -> float:
    adjective = {"positive": "positive", "nonnegative": "non-negative", "any": ""}[spec.kind]
    x = _number(value, src, path, adjective, spec.meaning)
    what = f"a {adjective} number ({spec.meaning})"
    if spec.kind == "positive" and not x > 0.0:
        raise _expected(src, path, what, value)
    if spec.kind == "nonnegative" and not x >= 0.0:
        raise _expected(src, path, what, value)
    return x


def _fields(node: Any, src: str, path: str, spec: dict[str, _Field]) -> dict[str, float]:
    """Validate a flat mapping of numbers against ``spec``; fill in defaults."""
    required = tuple(k for k, f in spec.items() if f.default is None)
    optional = tuple(k for k, f in spec.items() if f.default is not None)
    _mapping(node, src, path, required, optional)
    out: dict[str, float] = {}
    for key, f in spec.items():
        if key in node:
            out[key] = _check_field(node[key], src, _join(path, key), f)
        else:
            out[key] = float(f.default)  # type: ignore[arg-type]
    return out


_PLATFORM = {
    "mass": _Field("positive", "m1 [kg]"),
    "yaw_inertia": _Field("positive", "J1 [kg m^2]"),
    "com_offset": _Field("nonnegative", "a [m]"),
    "wheelbase": _Field("positive", "b [m]"),
}
_WHEELS = {
    "half_track": _Field("positive", "l [m]"),
    "radius": _Field("positive", "r [m]"),
    "mass": _Field("nonnegative", "mk [kg]"),
    "spin_inertia": _Field("positive", "Jy [kg m^2]"),
    "yaw_inertia": _Field("nonnegative", "Jz [kg m^2]", default=0.0),
}
_MOTORS = {
    "gear_ratio": _Field("positive", "n [-]"),
    "resistance": _Field("positive", "R [ohm]"),
    "inductance": _Field("positive", "L [H]"),
}
_MOTOR_CONSTANT = _Field("positive", "c [V s/rad]")
_DATASHEET = {
    "starting_torque": _Field("positive", "M1 [N m]"),
    "rated_torque": _Field("positive", "M2 [N m]"),
    "rated_speed": _Field("positive", "gamma_H [rad/s]"),
    "rated_voltage": _Field("positive", "U_H [V]"),
}
_ROAD_RESISTANCE = {
    "linear": _Field("nonnegative", "mu_n [N s/m]", default=0.0),
    "angular": _Field("nonnegative", "mu_b [N m s]", default=0.0),
}
_ROBOT_SCALARS = {
    "rolling_friction": _Field("nonnegative", "delta [m]", default=0.0),
    "gravity": _Field("nonnegative", "g [m/s^2]", default=9.81),
    "slip_friction": _Field("nonnegative", "mu [-], 0 for no slip", default=0.0),
}
_INITIAL = {
    "x": _Field("any", "x [m]", 0.0),
    "y": _Field("any", "y [m]", 0.0),
    "psi": _Field("any", "psi [rad]", 0.0),
    "V": _Field("any", "V [m/s]", 0.0),
    "Omega": _Field("any", "Omega [rad/s]", 0.0),
    "i1": _Field("any", "i1 [A]", 0.0),
    "i2": _Field("any", "i2 [A]", 0.0),
    "phi1": _Field("any", "phi1 [rad]", 0.0),
    "phi2": _Field("any", "phi2 [rad]", 0.0),
}
_SIMULATION = {
    "duration": _Field("positive", "duration [s]"),
    "dt": _Field("positive", "dt [s]", default=1e-3),
}
_VOLTAGE_ENTRY = {
    "t": _Field("nonnegative", "t [s]"),
    "U1": _Field("any", "U1 [V]"),
    "U2": _Field("any", "U2 [V]"),
}


# ---- section parsers: (node, src, path) -> value ---------------------------------------


def _parse_name(node: Any, src: str, path: str) -> str:
    if not isinstance(node, str) or not node.strip() or not node.isprintable():
        raise _expected(src, path, "a non-empty one-line string", node)
    return node.strip()


def _parse_platform(node: Any, src: str, path: str) -> Platform:
    v = _fields(node, src, path, _PLATFORM)
    if not v["com_offset"] < v["wheelbase"]:
        raise _expected(
            src, _join(path, "com_offset"),
            f"a value in [0, wheelbase = {v['wheelbase']!r}) (with a >= b the casters carry "
            "no or negative load and the robot tips over the driving axle)",
            node["com_offset"],
        )
    return Platform(**v)


def _parse_wheels(node: Any, src: str, path: str) -> Wheels:
    return Wheels(**_fields(node, src, path, _WHEELS))


def _parse_motors(node: Any, src: str, path: str) -> Motors:
    spec_keys = tuple(_MOTORS)
    _mapping(node, src, path, spec_keys, ("constant", "datasheet"))
    v = {k: _check_field(node[k], src, _join(path, k), f) for k, f in _MOTORS.items()}
    has_c, has_ds = "constant" in node, "datasheet" in node
    if has_c and has_ds:
        raise ProblemError(
            f"{src}: {path}: expected exactly one of 'constant' or 'datasheet', got both"
        )
    if not has_c and not has_ds:
        raise _missing(src, _join(path, "constant"), " (give either 'constant' or 'datasheet')")
    if has_c:
        c = _check_field(node["constant"], src, _join(path, "constant"), _MOTOR_CONSTANT)
    else:
        dpath = _join(path, "datasheet")
        ds = _fields(node["datasheet"], src, dpath, _DATASHEET)
        if not ds["starting_torque"] > ds["rated_torque"]:
            raise _expected(
                src, _join(dpath, "starting_torque"),
                f"a value greater than rated_torque = {ds['rated_torque']!r} "
                "(else the motor constant of eq. 15 is <= 0)",
                node["datasheet"]["starting_torque"],
            )
        c = motor_constant_from_datasheet(**ds)
        if not (math.isfinite(c) and c > 0.0):  # pragma: no cover - guarded above
            raise _expected(src, dpath, "a datasheet giving a positive motor constant", c)
    return Motors(constant=c, **v)


def _parse_robot(node: Any, src: str, path: str) -> Robot:
    _mapping(
        node, src, path, ("platform", "wheels", "motors"),
        ("resistance", *_ROBOT_SCALARS),
    )
    platform = _parse_platform(node["platform"], src, _join(path, "platform"))
    wheels = _parse_wheels(node["wheels"], src, _join(path, "wheels"))
    motors = _parse_motors(node["motors"], src, _join(path, "motors"))
    road = _fields(node.get("resistance", {}), src, _join(path, "resistance"), _ROAD_RESISTANCE)
    scalars = _fields(
        {k: node[k] for k in _ROBOT_SCALARS if k in node}, src, path, _ROBOT_SCALARS
    )
    return Robot(
        platform=platform,
        wheels=wheels,
        motors=motors,
        resistance_linear=road["linear"],
        resistance_angular=road["angular"],
        rolling_friction=scalars["rolling_friction"],
        gravity=scalars["gravity"],
        slip_friction=scalars["slip_friction"],
    )


def _parse_initial(node: Any, src: str, path: str) -> InitialState:
    return InitialState(**_fields(node, src, path, _INITIAL))


def _parse_voltages(node: Any, src: str, path: str) -> VoltageSchedule:
    if not isinstance(node, list) or not node:
        raise _expected(src, path, "a non-empty list of {t, U1, U2} mappings", node)
    times: list[float] = []
    u1: list[float] = []
    u2: list[float] = []
    for k, entry in enumerate(node):
        epath = f"{path}[{k}]"
        v = _fields(entry, src, epath, _VOLTAGE_ENTRY)
        if k == 0 and v["t"] != 0.0:
            raise _expected(src, f"{epath}.t", "0 (the schedule starts at t = 0)", entry["t"])
        if k > 0 and not v["t"] > times[-1]:
            raise _expected(
                src, f"{epath}.t",
                f"a time greater than {path}[{k - 1}].t = {times[-1]!r}", entry["t"],
            )
        times.append(v["t"])
        u1.append(v["U1"])
        u2.append(v["U2"])
    return VoltageSchedule(times=tuple(times), U1=tuple(u1), U2=tuple(u2))


def _parse_simulation(node: Any, src: str, path: str) -> SimulationSettings:
    v = _fields(node, src, path, _SIMULATION)
    if v["dt"] > v["duration"]:
        raise _expected(
            src, _join(path, "dt"), f"a step no longer than duration = {v['duration']!r}",
            node["dt"],
        )
    if v["duration"] / v["dt"] > MAX_STEPS:
        raise _expected(
            src, _join(path, "dt"),
            f"at most {MAX_STEPS:g} steps (duration / dt = {v['duration'] / v['dt']:.3g})",
            node["dt"],
        )
    return SimulationSettings(**v)


def _parse_target(node: Any, src: str, path: str) -> Any:
    from .targets import parse_target  # imported here: targets imports this module

    return parse_target(node, src, path)


def _parse_optimize(node: Any, src: str, path: str) -> Any:
    from .optimize import parse_optimize  # imported here: optimize imports this module

    return parse_optimize(node, src, path)


_SUSPENSION = {
    "stiffness": _Field("positive", "c of eq. 17 [N/m]"),
    "damping": _Field("nonnegative", "alpha of eq. 17 [N s/m]"),
}
_MEAN_STD = {"mean": _Field("any", "[m]"), "std": _Field("nonnegative", "[m]", default=0.0)}
_ROAD_KEYS = {
    "bumps": ("amplitude", "spacing", "width", "length", "start"),
    "table": ("s", "h"),
    "iso8608": ("class", "wavelength", "length", "step"),
}


def _number_list(node: Any, src: str, path: str, what: str) -> tuple[float, ...]:
    if not isinstance(node, list) or len(node) < 2:
        raise _expected(src, path, f"a list of at least two numbers ({what})", node)
    return tuple(_number(v, src, f"{path}[{k}]", "", what) for k, v in enumerate(node))


def _parse_road(node: Any, src: str, path: str):
    from . import disturbances as d

    if not isinstance(node, dict):
        raise _expected(src, path, "a mapping", node)
    kind = node.get("kind")
    if not isinstance(kind, str) or kind not in _ROAD_KEYS:
        if "kind" not in node:
            raise _missing(src, _join(path, "kind"), " (bumps, table or iso8608)")
        raise _expected(src, _join(path, "kind"), "one of bumps, table, iso8608", kind)
    keys = _ROAD_KEYS[kind]
    required = {"bumps": ("amplitude", "spacing", "width"), "table": ("s", "h"), "iso8608": ("class",)}[kind]
    _mapping(node, src, path, ("suspension", "kind", *required), tuple(k for k in keys if k not in required))
    susp = _fields(node["suspension"], src, _join(path, "suspension"), _SUSPENSION)
    length = _check_field(node.get("length", 100.0), src, _join(path, "length"), _Field("positive", "[m]"))
    if kind == "bumps":
        amp = _fields(node["amplitude"], src, _join(path, "amplitude"), _MEAN_STD)
        spc = _fields(node["spacing"], src, _join(path, "spacing"), {"mean": _Field("positive", "[m]"), "std": _MEAN_STD["std"]})
        width = _check_field(node["width"], src, _join(path, "width"), _Field("positive", "[m]"))
        start = node.get("start")
        if start is not None:
            start = _check_field(start, src, _join(path, "start"), _Field("nonnegative", "[m]"))
        if abs(amp["mean"]) + 3 * amp["std"] > 1.0:
            raise _expected(src, _join(path, "amplitude"), "bump heights below 1 m", node["amplitude"])
        if length / max(spc["mean"], width) > 1e5:
            raise _expected(src, _join(path, "spacing"), "at most 1e5 bumps over the length", node["spacing"])
        prof = d.BumpsSpec(amp["mean"], amp["std"], spc["mean"], spc["std"], width, length, start)
    elif kind == "table":
        ss = _number_list(node["s"], src, _join(path, "s"), "distance travelled [m]")
        hh = _number_list(node["h"], src, _join(path, "h"), "road height [m]")
        if len(ss) != len(hh):
            raise _expected(src, _join(path, "h"), f"as many heights as distances ({len(ss)})", len(hh))
        for k in range(1, len(ss)):
            if not ss[k] > ss[k - 1]:
                raise _expected(src, f"{_join(path, 's')}[{k}]", f"a distance greater than {ss[k - 1]:g}", ss[k])
        prof = d.TableSpec(ss, hh)
    else:
        cls = node["class"]
        if not isinstance(cls, str) or cls.upper() not in d.ISO8608_GD0:
            raise _expected(src, _join(path, "class"), "an ISO 8608 road class A ... H", cls)
        wl = node.get("wavelength", {})
        wl = _fields(wl, src, _join(path, "wavelength"), {"min": _Field("positive", "[m]", 0.35), "max": _Field("positive", "[m]", 90.0)})
        if not wl["min"] < wl["max"]:
            raise _expected(src, _join(path, "wavelength.max"), f"a wavelength above min = {wl['min']:g}", wl["max"])
        step = _check_field(node.get("step", 0.05), src, _join(path, "step"), _Field("positive", "[m]"))
        if step > wl["min"] / 2:
            raise _expected(src, _join(path, "step"), f"a step at most half the shortest wavelength ({wl['min'] / 2:g} m)", step)
        if length / step > 2e6:
            raise _expected(src, _join(path, "step"), "at most 2e6 table points over the length", step)
        prof = d.Iso8608Spec(cls.upper(), wl["min"], wl["max"], length, step)
    return d.RoadSpec(susp["stiffness"], susp["damping"], prof)


_PAYLOAD = {
    "mass": _Field("positive", "payload mass [kg]"),
    "time": _Field("nonnegative", "landing time [s]"),
    "yaw_inertia": _Field("nonnegative", "payload yaw inertia [kg m^2]", default=0.0),
}


def _parse_payload(node: Any, src: str, path: str):
    from .disturbances import PayloadSpec

    _mapping(node, src, path, ("mass", "time", "position"), ("mode", "yaw_inertia"))
    v = _fields({k: node[k] for k in _PAYLOAD if k in node}, src, path, _PAYLOAD)
    pos = node["position"]
    if not isinstance(pos, list) or len(pos) != 2:
        raise _expected(src, _join(path, "position"), "[x1, y1] in the platform frame [m]", pos)
    pos = tuple(_number(c, src, f"{_join(path, 'position')}[{k}]", "", "[m]") for k, c in enumerate(pos))
    mode = node.get("mode", "continuous")
    if mode not in ("continuous", "drop"):
        raise _expected(src, _join(path, "mode"), "continuous or drop", mode)
    return PayloadSpec(v["mass"], v["time"], pos, mode, v["yaw_inertia"])


def _point(node: Any, src: str, path: str) -> tuple[float, float]:
    if not isinstance(node, list) or len(node) != 2:
        raise _expected(src, path, "[x1, y1] in the platform frame [m]", node)
    return tuple(_number(c, src, f"{path}[{k}]", "", "[m]") for k, c in enumerate(node))


_MOVING = {
    "mass": _Field("positive", "moving payload mass [kg]"),
    "period": _Field("positive", "period of the path [s]"),
    "yaw_inertia": _Field("nonnegative", "payload yaw inertia [kg m^2]", default=0.0),
}


def _parse_moving_payload(node: Any, src: str, path: str, robot_node: Any):
    from .disturbances import MovingPayloadSpec

    _mapping(node, src, path, ("mass", "from", "to", "period"), ("yaw_inertia",))
    v = _fields({k: node[k] for k in _MOVING if k in node}, src, path, _MOVING)
    a = _point(node["from"], src, _join(path, "from"))
    b = _point(node["to"], src, _join(path, "to"))
    return MovingPayloadSpec(v["mass"], a, b, v["period"], v["yaw_inertia"])


def _parse_disturbances(node: Any, src: str, path: str):
    from .disturbances import Disturbances

    _mapping(node, src, path, (), ("road", "payload", "moving_payload"))
    road = _parse_road(node["road"], src, _join(path, "road")) if "road" in node else None
    payload = _parse_payload(node["payload"], src, _join(path, "payload")) if "payload" in node else None
    moving = None
    if "moving_payload" in node:
        moving = _parse_moving_payload(node["moving_payload"], src, _join(path, "moving_payload"), None)
    return Disturbances(road=road, payload=payload, moving_payload=moving)


def _parse_seed(node: Any, src: str, path: str) -> int:
    if isinstance(node, bool) or not isinstance(node, int) or node < 0 or node >= 2**63:
        raise _expected(src, path, "a non-negative integer seed", node)
    return int(node)


def _check_disturbances(parsed: dict[str, Any], src: str) -> None:
    dist = parsed.get("disturbances")
    if dist is None:
        return
    mp = dist.moving_payload
    if mp is not None:
        plat, l = parsed["robot"].platform, parsed["robot"].wheels.half_track
        for key, (px, py) in (("from", mp.start_at), ("to", mp.end_at)):
            if not (0.0 <= px < plat.wheelbase and abs(py) < l):
                raise _expected(src, f"disturbances.moving_payload.{key}",
                                "a point over the platform, 0 <= x1 < wheelbase and |y1| < half_track", [px, py])
    if dist.payload is None:
        return
    from .disturbances import check_platform, with_payload

    loaded = with_payload(parsed["robot"], dist.payload)
    why = check_platform(loaded.platform, loaded.wheels.half_track)
    if why:
        raise _expected(src, "disturbances.payload.position", f"a position where the robot stands ({why})",
                        list(dist.payload.position))


def _check_optimization(parsed: dict[str, Any], src: str) -> None:
    if "target" in parsed:
        from .optimize import check_problem

        check_problem(parsed, src)


@dataclass(frozen=True)
class _Section:
    parse: Callable[[Any, str, str], Any]
    required: bool = False


_SECTIONS: dict[str, _Section] = {
    "name": _Section(_parse_name),
    "robot": _Section(_parse_robot, required=True),
    "initial": _Section(_parse_initial),
    "voltages": _Section(_parse_voltages),
    "simulation": _Section(_parse_simulation),
    "target": _Section(_parse_target),
    "optimize": _Section(_parse_optimize),
    "disturbances": _Section(_parse_disturbances),
    "seed": _Section(_parse_seed),
}
"""The allowed top-level sections and their parsers. To add a section: write a parser
``(node, src, path) -> value`` and add an entry here; its value is then available to
:func:`parse_problem` as ``parsed[key]`` (the node itself stays in ``Problem.raw``)."""

_REQUIRED_TOGETHER: tuple[tuple[str, str], ...] = (
    ("voltages", "simulation"),
    ("simulation", "voltages"),
    ("optimize", "target"),
)
"""(a, b): if section a is present, section b must be too."""

_CROSS_CHECKS: tuple[Callable[[dict[str, Any], str], None], ...] = (_check_optimization, _check_disturbances)
"""Checks across parsed sections, ``(parsed, src) -> None``, raising ProblemError."""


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
        raise _expected(src, "", "a mapping of sections (robot, ...) at top level", data)
    required = tuple(k for k, s in _SECTIONS.items() if s.required)
    optional = tuple(k for k, s in _SECTIONS.items() if not s.required)
    _mapping(data, src, "", required, optional)
    for a, b in _REQUIRED_TOGETHER:
        if a in data and b not in data:
            raise _missing(src, b, f" (required when '{a}' is given)")
    parsed = {key: _SECTIONS[key].parse(data[key], src, key) for key in _SECTIONS if key in data}
    for check in _CROSS_CHECKS:
        check(parsed, src)
    return Problem(
        name=parsed.get("name", Path(src).stem),
        robot=parsed["robot"],
        initial=parsed.get("initial", InitialState()),
        voltages=parsed.get("voltages"),
        simulation=parsed.get("simulation"),
        source=src,
        raw=data,
        target=parsed.get("target"),
        optimize=parsed.get("optimize"),
        disturbances=parsed.get("disturbances"),
        seed=parsed.get("seed"),
    )


# ---- YAML reading --------------------------------------------------------------------


class _StrictSafeLoader(yaml.SafeLoader):
    """yaml.SafeLoader that also rejects duplicate keys in a mapping (plain safe_load
    silently keeps the last one, which would hide a mistyped file)."""


def _construct_mapping_no_duplicates(loader: yaml.SafeLoader, node: yaml.MappingNode) -> Any:
    seen: set[tuple[str, str]] = set()
    for key_node, _ in node.value:
        if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
            ident = (key_node.tag, key_node.value)
            if ident in seen:
                raise yaml.constructor.ConstructorError(
                    "while constructing a mapping", node.start_mark,
                    f"found duplicate key {key_node.value!r}", key_node.start_mark,
                )
            seen.add(ident)
    return loader.construct_yaml_map(node)


_StrictSafeLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping_no_duplicates
)


# YAML 1.1 reads "1e-3" (no dot) as a string; accept it as a number, as YAML 1.2 does.
_StrictSafeLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _yaml_error(src: str, err: yaml.YAMLError) -> ProblemError:
    """One line: the first line of the YAML problem plus line and column."""
    mark = getattr(err, "problem_mark", None)
    problem = getattr(err, "problem", None)
    if not problem:
        lines = str(err).splitlines()
        problem = lines[0] if lines else "a syntax error"
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return ProblemError(_one_line(f"{src}: {where}invalid YAML: {problem}"))


def load_problem(path: str | Path) -> Problem:
    """Read, parse (safe YAML) and validate a problem file.

    Raises
    ------
    ProblemError
        If the file is missing, a directory, unreadable, not UTF-8, not YAML, not a mapping,
        or fails any check of :func:`parse_problem`. The message is one line.
    """
    p = Path(path)
    src = str(path)
    if p.is_dir():
        raise ProblemError(f"{src}: expected a problem file, got a directory")
    if not p.exists():
        raise ProblemError(f"{src}: expected an existing problem file, got no such file")
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ProblemError(
                f"{src}: expected a problem file of at most {MAX_FILE_BYTES} bytes, "
                f"got {size} bytes"
            )
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise ProblemError(
            f"{src}: expected a UTF-8 text file, got an undecodable byte at offset {err.start}"
        ) from None
    except OSError as err:
        reason = err.strerror or str(err)
        raise ProblemError(_one_line(f"{src}: expected a readable file, got {reason}")) from None
    try:
        data = yaml.load(text, Loader=_StrictSafeLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as err:
        raise _yaml_error(src, err) from None
    except RecursionError:
        raise ProblemError(
            f"{src}: expected valid YAML, got a structure nested too deeply"
        ) from None
    return parse_problem(data, src)


# ---- shipped problems ----------------------------------------------------------------


def _problems_dir() -> Path:
    """The package-data directory ``gaussopt/problems``."""
    try:
        res = resources.files(__package__ or "gaussopt") / "problems"
        d = Path(str(res))
        if d.is_dir():
            return d
    except (ModuleNotFoundError, TypeError, ValueError):  # pragma: no cover
        pass
    return Path(__file__).resolve().parent / "problems"  # pragma: no cover


def shipped_problems() -> list[Path]:
    """The problem files shipped with the package, sorted by name."""
    return sorted(_problems_dir().glob("*.yaml"))


def default_problem_path() -> Path:
    """The shipped ``seed_turn.yaml`` (the seed paper's scenario)."""
    return _problems_dir() / "seed_turn.yaml"


def resolve_problem(arg: str | Path | None) -> Path:
    """Map a command-line argument to a problem file.

    ``None`` gives :func:`default_problem_path`; an existing path is returned as is;
    otherwise a bare name (``seed_turn`` or ``seed_turn.yaml``) names a shipped problem.

    Raises
    ------
    ProblemError
        If ``arg`` is neither an existing path nor the name of a shipped problem.
    """
    if arg is None:
        return default_problem_path()
    p = Path(arg)
    if p.exists():
        return p
    text = str(arg)
    shipped = {q.stem: q for q in shipped_problems()}
    if "/" not in text and "\\" not in text:
        stem = text[: -len(".yaml")] if text.endswith(".yaml") else text
        if stem in shipped:
            return shipped[stem]
    raise ProblemError(
        _one_line(
            f"{text}: expected an existing problem file or a shipped problem name "
            f"(one of: {', '.join(sorted(shipped))}), got no such file"
        )
    )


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
    if sim is not None:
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
