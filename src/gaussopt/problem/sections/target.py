"""The ``target`` section of a problem file: a reference path with its time law (shapes or
waypoints).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..schema import (
    ABSENT,
    Choice,
    Ctx,
    Custom,
    Node,
    Number,
    Pair,
    ProblemError,
    Record,
    Variant,
    expected,
    missing,
    number,
)
from ..specs import TARGET_KINDS, TIMINGS, TargetSpec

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
