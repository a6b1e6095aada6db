"""The sections of a problem file: one parser per top-level key, each ``(node, src, path)
-> spec``, and the checks across sections. Every error is a one-line :class:`ProblemError`
naming the file and the key path (:mod:`gaussopt.problem.schema`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .robot import Motors, Platform, Robot, Wheels, check_platform, motor_constant_from_datasheet, with_payload
from .schema import (
    MAX_STEPS, Field, ProblemError, check_field, expected, fields, join, mapping, missing, number,
)
from .specs import (
    CONTROL_KINDS, FINAL_KEYS, GUESSES, HOLDS, ISO8608_GD0, MPC_SOLVERS, NOISE_KEYS, SCHEMES,
    TARGET_KINDS, TIMINGS, BumpsSpec, ControlSpec, Disturbances, InitialState, Iso8608Spec,
    MovingPayloadSpec, OptimizeSettings, PayloadSpec, Problem, RoadSpec, SimulationSettings,
    TableSpec, TargetSpec, VoltageSchedule, Weights,
)


_PLATFORM = {
    "mass": Field("positive", "m1 [kg]"),
    "yaw_inertia": Field("positive", "J1 [kg m^2]"),
    "com_offset": Field("nonnegative", "a [m]"),
    "wheelbase": Field("positive", "b [m]"),
}
_WHEELS = {
    "half_track": Field("positive", "l [m]"),
    "radius": Field("positive", "r [m]"),
    "mass": Field("nonnegative", "mk [kg]"),
    "spin_inertia": Field("positive", "Jy [kg m^2]"),
    "yaw_inertia": Field("nonnegative", "Jz [kg m^2]", default=0.0),
}
_MOTORS = {
    "gear_ratio": Field("positive", "n [-]"),
    "resistance": Field("positive", "R [ohm]"),
    "inductance": Field("positive", "L [H]"),
}
_MOTOR_CONSTANT = Field("positive", "c [V s/rad]")
_DATASHEET = {
    "starting_torque": Field("positive", "M1 [N m]"),
    "rated_torque": Field("positive", "M2 [N m]"),
    "rated_speed": Field("positive", "gamma_H [rad/s]"),
    "rated_voltage": Field("positive", "U_H [V]"),
}
_ROAD_RESISTANCE = {
    "linear": Field("nonnegative", "mu_n [N s/m]", default=0.0),
    "angular": Field("nonnegative", "mu_b [N m s]", default=0.0),
}
_ROBOT_SCALARS = {
    "rolling_friction": Field("nonnegative", "delta [m]", default=0.0),
    "gravity": Field("nonnegative", "g [m/s^2]", default=9.81),
    "slip_friction": Field("nonnegative", "mu [-], 0 for no slip", default=0.0),
}
_INITIAL = {
    "x": Field("any", "x [m]", 0.0),
    "y": Field("any", "y [m]", 0.0),
    "psi": Field("any", "psi [rad]", 0.0),
    "V": Field("any", "V [m/s]", 0.0),
    "Omega": Field("any", "Omega [rad/s]", 0.0),
    "i1": Field("any", "i1 [A]", 0.0),
    "i2": Field("any", "i2 [A]", 0.0),
    "phi1": Field("any", "phi1 [rad]", 0.0),
    "phi2": Field("any", "phi2 [rad]", 0.0),
}
_SIMULATION = {
    "duration": Field("positive", "duration [s]"),
    "dt": Field("positive", "dt [s]", default=1e-3),
}
_VOLTAGE_ENTRY = {
    "t": Field("nonnegative", "t [s]"),
    "U1": Field("any", "U1 [V]"),
    "U2": Field("any", "U2 [V]"),
}


# ---- section parsers: (node, src, path) -> value ---------------------------------------


def _parse_name(node: Any, src: str, path: str) -> str:
    if not isinstance(node, str) or not node.strip() or not node.isprintable():
        raise expected(src, path, "a non-empty one-line string", node)
    return node.strip()


def _parse_platform(node: Any, src: str, path: str) -> Platform:
    v = fields(node, src, path, _PLATFORM)
    if not v["com_offset"] < v["wheelbase"]:
        raise expected(
            src, join(path, "com_offset"),
            f"a value in [0, wheelbase = {v['wheelbase']!r}) (with a >= b the casters carry "
            "no or negative load and the robot tips over the driving axle)",
            node["com_offset"],
        )
    return Platform(**v)


def _parse_wheels(node: Any, src: str, path: str) -> Wheels:
    return Wheels(**fields(node, src, path, _WHEELS))


def _parse_motors(node: Any, src: str, path: str) -> Motors:
    spec_keys = tuple(_MOTORS)
    mapping(node, src, path, spec_keys, ("constant", "datasheet"))
    v = {k: check_field(node[k], src, join(path, k), f) for k, f in _MOTORS.items()}
    has_c, has_ds = "constant" in node, "datasheet" in node
    if has_c and has_ds:
        raise ProblemError(
            f"{src}: {path}: expected exactly one of 'constant' or 'datasheet', got both"
        )
    if not has_c and not has_ds:
        raise missing(src, join(path, "constant"), " (give either 'constant' or 'datasheet')")
    if has_c:
        c = check_field(node["constant"], src, join(path, "constant"), _MOTOR_CONSTANT)
    else:
        dpath = join(path, "datasheet")
        ds = fields(node["datasheet"], src, dpath, _DATASHEET)
        if not ds["starting_torque"] > ds["rated_torque"]:
            raise expected(
                src, join(dpath, "starting_torque"),
                f"a value greater than rated_torque = {ds['rated_torque']!r} "
                "(else the motor constant of eq. 15 is <= 0)",
                node["datasheet"]["starting_torque"],
            )
        c = motor_constant_from_datasheet(**ds)
        if not (math.isfinite(c) and c > 0.0):  # pragma: no cover - guarded above
            raise expected(src, dpath, "a datasheet giving a positive motor constant", c)
    return Motors(constant=c, **v)


def _parse_robot(node: Any, src: str, path: str) -> Robot:
    mapping(
        node, src, path, ("platform", "wheels", "motors"),
        ("resistance", *_ROBOT_SCALARS),
    )
    platform = _parse_platform(node["platform"], src, join(path, "platform"))
    wheels = _parse_wheels(node["wheels"], src, join(path, "wheels"))
    motors = _parse_motors(node["motors"], src, join(path, "motors"))
    road = fields(node.get("resistance", {}), src, join(path, "resistance"), _ROAD_RESISTANCE)
    scalars = fields(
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
    return InitialState(**fields(node, src, path, _INITIAL))


def _parse_voltages(node: Any, src: str, path: str) -> VoltageSchedule:
    if not isinstance(node, list) or not node:
        raise expected(src, path, "a non-empty list of {t, U1, U2} mappings", node)
    times: list[float] = []
    u1: list[float] = []
    u2: list[float] = []
    for k, entry in enumerate(node):
        epath = f"{path}[{k}]"
        v = fields(entry, src, epath, _VOLTAGE_ENTRY)
        if k == 0 and v["t"] != 0.0:
            raise expected(src, f"{epath}.t", "0 (the schedule starts at t = 0)", entry["t"])
        if k > 0 and not v["t"] > times[-1]:
            raise expected(
                src, f"{epath}.t",
                f"a time greater than {path}[{k - 1}].t = {times[-1]!r}", entry["t"],
            )
        times.append(v["t"])
        u1.append(v["U1"])
        u2.append(v["U2"])
    return VoltageSchedule(times=tuple(times), U1=tuple(u1), U2=tuple(u2))


def _parse_simulation(node: Any, src: str, path: str) -> SimulationSettings:
    if isinstance(node, dict) and "duration" not in node:
        # only a problem with a control section may leave it out (_check_control)
        v = fields(node, src, path, {"dt": _SIMULATION["dt"]})
        return SimulationSettings(duration=None, dt=v["dt"])
    v = fields(node, src, path, _SIMULATION)
    if v["dt"] > v["duration"]:
        raise expected(
            src, join(path, "dt"), f"a step no longer than duration = {v['duration']!r}",
            node["dt"],
        )
    if v["duration"] / v["dt"] > MAX_STEPS:
        raise expected(
            src, join(path, "dt"),
            f"at most {MAX_STEPS:g} steps (duration / dt = {v['duration'] / v['dt']:.3g})",
            node["dt"],
        )
    return SimulationSettings(**v)


def _parse_target(node: Any, src: str, path: str) -> TargetSpec:
    return parse_target(node, src, path)


def _parse_optimize(node: Any, src: str, path: str) -> OptimizeSettings:
    return parse_optimize(node, src, path)


_SUSPENSION = {
    "stiffness": Field("positive", "c of eq. 17 [N/m]"),
    "damping": Field("nonnegative", "alpha of eq. 17 [N s/m]"),
}
_MEAN_STD = {"mean": Field("any", "[m]"), "std": Field("nonnegative", "[m]", default=0.0)}
_ROAD_KEYS = {
    "bumps": ("amplitude", "spacing", "width", "length", "start"),
    "table": ("s", "h"),
    "iso8608": ("class", "wavelength", "length", "step"),
}


def _number_list(node: Any, src: str, path: str, what: str) -> tuple[float, ...]:
    if not isinstance(node, list) or len(node) < 2:
        raise expected(src, path, f"a list of at least two numbers ({what})", node)
    return tuple(number(v, src, f"{path}[{k}]", "", what) for k, v in enumerate(node))


def _parse_road(node: Any, src: str, path: str):
    if not isinstance(node, dict):
        raise expected(src, path, "a mapping", node)
    kind = node.get("kind")
    if not isinstance(kind, str) or kind not in _ROAD_KEYS:
        if "kind" not in node:
            raise missing(src, join(path, "kind"), " (bumps, table or iso8608)")
        raise expected(src, join(path, "kind"), "one of bumps, table, iso8608", kind)
    keys = _ROAD_KEYS[kind]
    required = {"bumps": ("amplitude", "spacing", "width"), "table": ("s", "h"), "iso8608": ("class",)}[kind]
    mapping(node, src, path, ("suspension", "kind", *required), tuple(k for k in keys if k not in required))
    susp = fields(node["suspension"], src, join(path, "suspension"), _SUSPENSION)
    length = check_field(node.get("length", 100.0), src, join(path, "length"), Field("positive", "[m]"))
    if kind == "bumps":
        amp = fields(node["amplitude"], src, join(path, "amplitude"), _MEAN_STD)
        spc = fields(node["spacing"], src, join(path, "spacing"), {"mean": Field("positive", "[m]"), "std": _MEAN_STD["std"]})
        width = check_field(node["width"], src, join(path, "width"), Field("positive", "[m]"))
        start = node.get("start")
        if start is not None:
            start = check_field(start, src, join(path, "start"), Field("nonnegative", "[m]"))
        if abs(amp["mean"]) + 3 * amp["std"] > 1.0:
            raise expected(src, join(path, "amplitude"), "bump heights below 1 m", node["amplitude"])
        if length / max(spc["mean"], width) > 1e5:
            raise expected(src, join(path, "spacing"), "at most 1e5 bumps over the length", node["spacing"])
        prof = BumpsSpec(amp["mean"], amp["std"], spc["mean"], spc["std"], width, length, start)
    elif kind == "table":
        ss = _number_list(node["s"], src, join(path, "s"), "distance travelled [m]")
        hh = _number_list(node["h"], src, join(path, "h"), "road height [m]")
        if len(ss) != len(hh):
            raise expected(src, join(path, "h"), f"as many heights as distances ({len(ss)})", len(hh))
        for k in range(1, len(ss)):
            if not ss[k] > ss[k - 1]:
                raise expected(src, f"{join(path, 's')}[{k}]", f"a distance greater than {ss[k - 1]:g}", ss[k])
        prof = TableSpec(ss, hh)
    else:
        cls = node["class"]
        if not isinstance(cls, str) or cls.upper() not in ISO8608_GD0:
            raise expected(src, join(path, "class"), "an ISO 8608 road class A ... H", cls)
        wl = node.get("wavelength", {})
        wl = fields(wl, src, join(path, "wavelength"), {"min": Field("positive", "[m]", 0.35), "max": Field("positive", "[m]", 90.0)})
        if not wl["min"] < wl["max"]:
            raise expected(src, join(path, "wavelength.max"), f"a wavelength above min = {wl['min']:g}", wl["max"])
        step = check_field(node.get("step", 0.05), src, join(path, "step"), Field("positive", "[m]"))
        if step > wl["min"] / 2:
            raise expected(src, join(path, "step"), f"a step at most half the shortest wavelength ({wl['min'] / 2:g} m)", step)
        if length / step > 2e6:
            raise expected(src, join(path, "step"), "at most 2e6 table points over the length", step)
        prof = Iso8608Spec(cls.upper(), wl["min"], wl["max"], length, step)
    return RoadSpec(susp["stiffness"], susp["damping"], prof)


_PAYLOAD = {
    "mass": Field("positive", "payload mass [kg]"),
    "time": Field("nonnegative", "landing time [s]"),
    "yaw_inertia": Field("nonnegative", "payload yaw inertia [kg m^2]", default=0.0),
}


def _parse_payload(node: Any, src: str, path: str):
    mapping(node, src, path, ("mass", "time", "position"), ("mode", "yaw_inertia"))
    v = fields({k: node[k] for k in _PAYLOAD if k in node}, src, path, _PAYLOAD)
    pos = node["position"]
    if not isinstance(pos, list) or len(pos) != 2:
        raise expected(src, join(path, "position"), "[x1, y1] in the platform frame [m]", pos)
    pos = tuple(number(c, src, f"{join(path, 'position')}[{k}]", "", "[m]") for k, c in enumerate(pos))
    mode = node.get("mode", "continuous")
    if mode not in ("continuous", "drop"):
        raise expected(src, join(path, "mode"), "continuous or drop", mode)
    return PayloadSpec(v["mass"], v["time"], pos, mode, v["yaw_inertia"])


def _point(node: Any, src: str, path: str) -> tuple[float, float]:
    if not isinstance(node, list) or len(node) != 2:
        raise expected(src, path, "[x1, y1] in the platform frame [m]", node)
    return tuple(number(c, src, f"{path}[{k}]", "", "[m]") for k, c in enumerate(node))


_MOVING = {
    "mass": Field("positive", "moving payload mass [kg]"),
    "period": Field("positive", "period of the path [s]"),
    "yaw_inertia": Field("nonnegative", "payload yaw inertia [kg m^2]", default=0.0),
}


def _parse_moving_payload(node: Any, src: str, path: str, robot_node: Any):
    mapping(node, src, path, ("mass", "from", "to", "period"), ("yaw_inertia",))
    v = fields({k: node[k] for k in _MOVING if k in node}, src, path, _MOVING)
    a = _point(node["from"], src, join(path, "from"))
    b = _point(node["to"], src, join(path, "to"))
    return MovingPayloadSpec(v["mass"], a, b, v["period"], v["yaw_inertia"])


def _parse_disturbances(node: Any, src: str, path: str):
    mapping(node, src, path, (), ("road", "payload", "moving_payload"))
    road = _parse_road(node["road"], src, join(path, "road")) if "road" in node else None
    payload = _parse_payload(node["payload"], src, join(path, "payload")) if "payload" in node else None
    moving = None
    if "moving_payload" in node:
        moving = _parse_moving_payload(node["moving_payload"], src, join(path, "moving_payload"), None)
    return Disturbances(road=road, payload=payload, moving_payload=moving)


def _parse_seed(node: Any, src: str, path: str) -> int:
    if isinstance(node, bool) or not isinstance(node, int) or node < 0 or node >= 2**63:
        raise expected(src, path, "a non-negative integer seed", node)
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
                raise expected(src, f"disturbances.moving_payload.{key}",
                                "a point over the platform, 0 <= x1 < wheelbase and |y1| < half_track", [px, py])
    if dist.payload is None:
        return
    loaded = with_payload(parsed["robot"], dist.payload)
    why = check_platform(loaded.platform, loaded.wheels.half_track)
    if why:
        raise expected(src, "disturbances.payload.position", f"a position where the robot stands ({why})",
                        list(dist.payload.position))


def _check_optimization(parsed: dict[str, Any], src: str) -> None:
    if "target" in parsed:
        check_problem(parsed, src)


# ---- target ---------------------------------------------------------------------------

# kind -> {key: (field kind, meaning, default)}; "required" defaults are None
_SHAPE_KEYS: dict[str, dict[str, tuple[str, str, Any]]] = {
    "line": {"length": ("positive", "length [m]", None)},
    "circle": {
        "radius": ("positive", "radius [m]", None),
        "turns": ("positive", "turns [-]", 1.0),
    },
    "figure_eight": {
        "amplitude": ("positive", "amplitude A [m]", None),
        "turns": ("positive", "turns [-]", 1.0),
    },
    "lane_change": {
        "offset": ("any", "lateral offset [m], + to the left", None),
        "length": ("positive", "length of the run along x [m]", None),
        "transition": ("positive", "length of the lateral move [m]", None),
    },
}
_COMMON_KEYS = ("kind", "timing", "duration", "ramp_up", "ramp_down", "min_duration", "max_duration")
_SHAPE_ONLY = ("origin", "rotation")


def parse_target(node: Any, src: str, path: str) -> TargetSpec:
    """Validate the ``target`` section of a problem file (see the README).

    Raises
    ------
    gaussopt.problem.ProblemError
        One line naming the file, the key and what was expected.
    """
    if not isinstance(node, dict):
        raise expected(src, path, "a mapping (kind: figure_eight, ... or waypoints: [...])", node)
    kind = node.get("kind", "waypoints" if "waypoints" in node else None)
    if kind is None:
        raise ProblemError(f"{src}: {join(path, 'kind')}: missing required key (one of: {', '.join(TARGET_KINDS)})")
    if kind not in TARGET_KINDS:
        raise expected(src, join(path, "kind"), f"one of: {', '.join(TARGET_KINDS)}", kind)
    timing = node.get("timing", "fixed")
    if timing not in TIMINGS:
        raise expected(src, join(path, "timing"), "fixed or free", timing)
    free = timing == "free"

    def num(key, adjective="positive", meaning="[s]"):
        x = number(node[key], src, join(path, key), adjective, meaning)
        if adjective == "positive" and not x > 0.0:
            raise expected(src, join(path, key), f"a positive number ({meaning})", node[key])
        if adjective == "non-negative" and not x >= 0.0:
            raise expected(src, join(path, key), f"a non-negative number ({meaning})", node[key])
        return x

    params: dict[str, Any] = {}
    if kind == "waypoints":
        # no ramps (the times are given); the duration of timed waypoints is their last t
        allowed = ("kind", "timing", "duration") + (("min_duration", "max_duration") if free else ())
        mapping(node, src, path, ("waypoints",), allowed)
        if not free and "duration" in node:
            raise expected(src, join(path, "duration"), "no duration (it is the last waypoint's t)", node["duration"])
        wp = node["waypoints"]
        wpath = join(path, "waypoints")
        width = 2 if free else 3
        form = "[x, y]" if free else "[t, x, y]"
        if not isinstance(wp, list) or len(wp) < 2:
            raise expected(src, wpath, f"a list of at least two {form} rows", wp)
        rows = []
        for k, row in enumerate(wp):
            rpath = f"{wpath}[{k}]"
            if not isinstance(row, list) or len(row) != width:
                hint = " (timing: free takes [x, y] rows, timed waypoints [t, x, y])"
                raise expected(src, rpath, f"a row {form}{hint}", row)
            rows.append([number(v, src, f"{rpath}[{j}]") for j, v in enumerate(row)])
        rows_a = np.array(rows)
        if free:
            points = rows_a
            seg = np.hypot(*np.diff(points, axis=0).T)
            bad = np.flatnonzero(seg <= 0.0)
            if bad.size:
                raise expected(src, f"{wpath}[{bad[0] + 1}]", f"a point different from {wpath}[{bad[0]}]", wp[bad[0] + 1])
            params = {"points": tuple(map(tuple, points.tolist()))}
            duration = num("duration") if "duration" in node else None
        else:
            times, points = rows_a[:, 0], rows_a[:, 1:]
            if times[0] != 0.0:
                raise expected(src, f"{wpath}[0][0]", "t = 0 (the target starts at t = 0)", wp[0][0])
            for k in range(1, len(times)):
                if not times[k] > times[k - 1]:
                    raise expected(src, f"{wpath}[{k}][0]", f"a time greater than {wpath}[{k - 1}][0] = {times[k - 1]!r}", wp[k][0])
            params = {"points": tuple(map(tuple, points.tolist())), "times": tuple(times.tolist())}
            duration = float(times[-1])
        origin, rotation, ramp_up, ramp_down = (0.0, 0.0), 0.0, 0.0, 0.0
    else:
        spec = _SHAPE_KEYS[kind]
        required = tuple(k for k, v in spec.items() if v[2] is None)
        optional = tuple(k for k, v in spec.items() if v[2] is not None)
        common = _COMMON_KEYS if free else tuple(k for k in _COMMON_KEYS if not k.endswith("_duration"))
        allowed = optional + common + _SHAPE_ONLY + (("direction",) if kind == "circle" else ())
        mapping(node, src, path, required + (() if free else ("duration",)), allowed)
        for key, (adj, meaning, default) in spec.items():
            if key in node:
                adjective = {"positive": "positive", "any": ""}[adj]
                params[key] = num(key, adjective, meaning)
            else:
                params[key] = default
        if kind == "circle":
            direction = node.get("direction", "left")
            if direction not in ("left", "right"):
                raise expected(src, join(path, "direction"), "left or right", direction)
            params["direction"] = direction
        if kind == "lane_change" and "transition" in params and not params["transition"] <= params["length"]:
            raise expected(src, join(path, "transition"), f"at most length = {params['length']!r}", node["transition"])
        duration = num("duration") if "duration" in node else None
        ramp_up = num("ramp_up", "non-negative") if "ramp_up" in node else 0.0
        ramp_down = num("ramp_down", "non-negative") if "ramp_down" in node else 0.0
        if duration is not None and not ramp_up + ramp_down < duration:
            raise expected(src, join(path, "ramp_up"), f"ramp_up + ramp_down < duration = {duration!r}", node.get("ramp_up", 0.0))
        origin = (0.0, 0.0)
        if "origin" in node:
            o = node["origin"]
            if not isinstance(o, list) or len(o) != 2:
                raise expected(src, join(path, "origin"), "a pair [x, y] [m]", o)
            origin = tuple(number(v, src, f"{join(path, 'origin')}[{j}]") for j, v in enumerate(o))
        rotation = num("rotation", "", "[rad]") if "rotation" in node else 0.0
    lo = num("min_duration") if "min_duration" in node else None
    hi = num("max_duration") if "max_duration" in node else None
    if lo is not None and hi is not None and not lo < hi:
        raise expected(src, join(path, "max_duration"), f"a value greater than min_duration = {lo!r}", node["max_duration"])
    if free and duration is not None:
        if (lo is not None and duration < lo) or (hi is not None and duration > hi):
            raise expected(src, join(path, "duration"), "a first guess within [min_duration, max_duration]", node["duration"])
    return TargetSpec(
        kind=kind, params=params, duration=duration, timing=timing, ramp_up=ramp_up,
        ramp_down=ramp_down, origin=origin, rotation=rotation, min_duration=lo, max_duration=hi,
    )


# ---- optimize -------------------------------------------------------------------------

def parse_optimize(node: Any, src: str, path: str) -> OptimizeSettings:
    """Validate the ``optimize`` section of a problem file.

    Raises
    ------
    gaussopt.problem.ProblemError
        One line naming the file, the key and what was expected.
    """
    keys = ("intervals", "degree", "scheme", "voltage_hold", "voltage_bound", "current_bound",
            "weights", "final", "lateral_friction", "friction_smoothing", "friction_smoothing_start", "guess",
            "max_iterations", "tolerance", "ipopt")
    mapping(node, src, path, (), keys)

    def integer(key, lo, hi, default):
        if key not in node:
            return default
        v = node[key]
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise expected(src, join(path, key), f"an integer in [{lo}, {hi}]", v)
        return v

    def choice(key, options, default):
        v = node.get(key, default)
        if v not in options:
            raise expected(src, join(path, key), f"one of: {', '.join(options)}", v)
        return v

    num = fields(
        {k: node[k] for k in ("voltage_bound", "current_bound", "friction_smoothing", "friction_smoothing_start",
                              "tolerance") if k in node},
        src, path,
        {"voltage_bound": Field("positive", "[V]", 24.0), "current_bound": Field("positive", "[A]", 20.0),
         "friction_smoothing": Field("positive", "eps [rad/s]", 1e-2),
         "friction_smoothing_start": Field("positive", "eps [rad/s]", -1.0),
         "tolerance": Field("positive", "IPOPT tol [-]", 1e-6)},
    )
    scheme = choice("scheme", SCHEMES, "legendre")
    degree = integer("degree", 1, 9, 3)
    if scheme == "hermite_simpson" and "degree" in node and degree != 3:
        raise expected(src, join(path, "degree"), "3 or no degree (Hermite-Simpson is cubic)", node["degree"])
    w = fields(node.get("weights", {}), src, join(path, "weights"), {
        "tracking": Field("nonnegative", "[1/(m^2 s)]", 100.0),
        "effort": Field("nonnegative", "[1/(V^2 s)]", 1e-4),
        "energy": Field("nonnegative", "[1/J]", 0.0),
        "final_time": Field("nonnegative", "[1/s]", -1.0),
    })
    if w["final_time"] < 0.0:  # not given
        w["final_time"] = None
    final: dict[str, float] = {}
    if "final" in node:
        fpath = join(path, "final")
        mapping(node["final"], src, fpath, (), FINAL_KEYS)
        final = {k: number(v, src, join(fpath, k)) for k, v in node["final"].items()}
    mu = None
    if "lateral_friction" in node:
        mu = fields({"lateral_friction": node["lateral_friction"]}, src, path,
                     {"lateral_friction": Field("positive", "mu [-]")})["lateral_friction"]
    ipopt: dict[str, Any] = {}
    if "ipopt" in node:
        ipath = join(path, "ipopt")
        mapping(node["ipopt"], src, ipath, (), tuple(node["ipopt"]) if isinstance(node["ipopt"], dict) else ())
        for k, v in node["ipopt"].items():
            if isinstance(v, bool) or not isinstance(v, (int, float, str)):
                raise expected(src, join(ipath, k), "a number or a string (an IPOPT option)", v)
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



# ---- the whole file -----------------------------------------------------------------------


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
    "control": _Section(lambda node, src, path: _parse_control(node, src, path)),  # at the end
}
"""The allowed top-level sections and their parsers. To add a section: write a parser
``(node, src, path) -> value`` and add an entry here; its value is then available to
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
    _check_optimization, _check_disturbances, lambda parsed, src: _check_control(parsed, src),  # at the end
)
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
        raise expected(src, "", "a mapping of sections (robot, ...) at top level", data)
    required = tuple(k for k, s in _SECTIONS.items() if s.required)
    optional = tuple(k for k, s in _SECTIONS.items() if not s.required)
    mapping(data, src, "", required, optional)
    for a, b in _REQUIRED_TOGETHER:
        if a in data and b not in data and _TOGETHER_UNLESS.get((a, b)) not in data:
            raise missing(src, b, f" (required when '{a}' is given)")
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
        control=parsed.get("control"),
    )


# ---- closed-loop tracking (gaussopt track) ------------------------------------------------

_CONTROL_NUMBERS = {
    "period": Field("positive", "control period [s]", 0.05),
    "horizon": Field("positive", "MPC horizon [s]", 1.0),
    "delay": Field("nonnegative", "computation delay [s]", 0.0),
}
_CONTROL_KEYS = ("kind", "period", "horizon", "intervals", "weights", "delay", "noise", "solver", "max_failures")
_MAX_CONTROL_INTERVALS = 1000


def _integer(node: Any, src: str, path: str, lo: int, hi: int) -> int:
    if isinstance(node, bool) or not isinstance(node, int) or not lo <= node <= hi:
        raise expected(src, path, f"an integer in [{lo}, {hi}]", node)
    return int(node)


def _parse_control(node: Any, src: str, path: str) -> ControlSpec:
    """Validate the ``control`` section (closed-loop tracking, see the README).

    The checks against other sections (the period against ``simulation.dt``, the run's
    length) are in :func:`_check_control`.

    Raises
    ------
    gaussopt.problem.ProblemError
        One line naming the file, the key and what was expected.
    """
    mapping(node, src, path, (), _CONTROL_KEYS)
    kind = node.get("kind", "mpc")
    if kind not in CONTROL_KINDS:
        raise expected(src, join(path, "kind"), f"one of: {', '.join(CONTROL_KINDS)}", kind)
    solver = node.get("solver", "rti")
    if solver not in MPC_SOLVERS:
        raise expected(src, join(path, "solver"), f"one of: {', '.join(MPC_SOLVERS)}", solver)
    v = fields({k: node[k] for k in _CONTROL_NUMBERS if k in node}, src, path, _CONTROL_NUMBERS)
    if not v["horizon"] >= v["period"]:
        raise expected(src, join(path, "horizon"), f"a horizon of at least one control period "
                       f"(period = {v['period']!r} s)", node.get("horizon", v["horizon"]))
    if not v["delay"] <= v["horizon"]:
        raise expected(src, join(path, "delay"), f"a delay of at most the horizon ({v['horizon']!r} s)",
                       node["delay"])
    intervals = _integer(node.get("intervals", 10), src, join(path, "intervals"), 1, _MAX_CONTROL_INTERVALS)
    max_failures = _integer(node.get("max_failures", 5), src, join(path, "max_failures"), 1, 1_000_000)
    weights = None
    if "weights" in node:
        w = fields(node["weights"], src, join(path, "weights"), {
            "tracking": Field("nonnegative", "[1/(m^2 s)]", 100.0),
            "effort": Field("nonnegative", "[1/(V^2 s)]", 1e-4),
        })
        weights = Weights(tracking=w["tracking"], effort=w["effort"])
    noise = fields(node.get("noise", {}), src, join(path, "noise"),
                   {k: Field("nonnegative", f"std of {k} [{u}]", 0.0)
                    for k, u in zip(NOISE_KEYS, ("m", "m", "rad", "m/s", "rad/s", "A", "A"))})
    return ControlSpec(
        kind=kind, period=v["period"], horizon=v["horizon"], intervals=intervals, weights=weights,
        delay=v["delay"], noise=tuple(noise[k] for k in NOISE_KEYS), solver=solver,
        max_failures=max_failures,
    )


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
    dt = sim.dt if sim is not None else _SIMULATION["dt"].default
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

