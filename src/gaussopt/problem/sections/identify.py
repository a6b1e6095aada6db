"""The ``identify`` section of a problem file: identification of robot parameters from a
measured log, and its checks against the robot.
"""

from __future__ import annotations

import math
from typing import Any

from ..robot import robot_value
from ..schema import (
    ABSENT,
    Choice,
    Ctx,
    Custom,
    Integer,
    Number,
    ProblemError,
    Record,
    expected,
    join,
    mapping,
    number,
)
from ..specs import IDENTIFIABLE, INITIAL_STATE_MODES, LOG_HOLDS, LOG_MEASURABLE, SCHEMES, IdentifySpec
from .optimize import MIN_FRICTION_SMOOTHING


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
    if not v["friction_smoothing"] >= MIN_FRICTION_SMOOTHING:  # the fit's derivatives, 1/eps^2, stay finite
        raise ctx.expected("friction_smoothing", f"a width of at least {MIN_FRICTION_SMOOTHING:g} rad/s "
                           f"(eps [rad/s])", ctx.node["friction_smoothing"])
    return IdentifySpec(
        parameters=v["parameters"], measured=v["measured"], noise=noise, bounds=v["bounds"] or {},
        initial_state=v["initial_state"], voltage_hold=v["voltage_hold"], log=v["log"], scheme=v["scheme"],
        degree=v["degree"] if v["scheme"] != "hermite_simpson" else 3, max_step=v["max_step"],
        friction_smoothing=v["friction_smoothing"], max_iterations=v["max_iterations"], tolerance=v["tolerance"],
        starts=v["starts"], loss=v["loss"], loss_scale=v["loss_scale"], bootstrap=v["bootstrap"],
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
    "starts": Integer(1, 50, 3, doc="solves: from the first guess and starts - 1 spread ones; the best is kept"),
    "loss": Choice(("squared", "soft_l1"), default="squared",
                   doc="squared (least squares) or soft_l1 (robust: linear beyond loss_scale stds)"),
    "loss_scale": Number("positive", "k [std]", 3.0, doc="where the soft_l1 loss turns linear"),
    "bootstrap": Integer(0, 10_000, 0, doc="resamples of a residual bootstrap of the stds (0: none)"),
}, build=_identify, default=ABSENT, doc="identification of robot parameters from a measured log")


def check_identify(parsed: dict[str, Any], src: str) -> None:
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
