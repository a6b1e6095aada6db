"""The ``optimize`` section of a problem file (the voltage optimiser's settings) and the
checks across the ``target``, ``optimize`` and ``initial`` sections.
"""

from __future__ import annotations

from typing import Any

from ..schema import ABSENT, EMPTY, Choice, Ctx, Integer, Number, Options, ProblemError, Record
from ..specs import FINAL_KEYS, GUESSES, HOLDS, SCHEMES, OptimizeSettings, TargetSpec, Weights


MIN_FRICTION_SMOOTHING = 1e-9
"""The narrowest friction sign width of a solve or a fit [rad/s]: far below any wheel speed
that matters, and far above where the NLP's derivatives (up to 1/eps^2) overflow to NaN."""


def _optimize(v: dict[str, Any], ctx: Ctx) -> OptimizeSettings:
    if v["scheme"] == "hermite_simpson" and "degree" in ctx.node and v["degree"] != 3:
        raise ctx.expected("degree", "3 or no degree (Hermite-Simpson is cubic)")
    for key in ("friction_smoothing", "friction_smoothing_start"):
        if key in ctx.node and not v[key] >= MIN_FRICTION_SMOOTHING:  # the derivatives stay finite
            raise ctx.expected(key, f"a width of at least {MIN_FRICTION_SMOOTHING:g} rad/s (eps [rad/s])")
    return OptimizeSettings(
        intervals=v["intervals"], degree=v["degree"] if v["scheme"] != "hermite_simpson" else 3,
        scheme=v["scheme"], voltage_hold=v["voltage_hold"], voltage_bound=v["voltage_bound"],
        current_bound=v["current_bound"], weights=v["weights"], final=v["final"],
        lateral_friction=v["lateral_friction"], friction_smoothing=v["friction_smoothing"],
        friction_smoothing_start=v["friction_smoothing_start"], guess=v["guess"],
        max_iterations=v["max_iterations"], tolerance=v["tolerance"], ipopt=v["ipopt"],
        target_tolerance=v["target_tolerance"],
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
    "target_tolerance": Number("positive", "[m]", 0.25,
                               doc="largest distance from the target for it to count as reached"),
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


def check_optimization(parsed: dict[str, Any], src: str) -> None:
    if "target" in parsed:
        check_problem(parsed, src)
