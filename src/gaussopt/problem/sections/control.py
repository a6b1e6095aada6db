"""The ``control`` section of a problem file: closed-loop tracking (``gaussopt track``) and
its checks against the ``simulation`` and ``target`` sections.
"""

from __future__ import annotations

from typing import Any

from ..schema import ABSENT, EMPTY, MAX_STEPS, Choice, Ctx, Integer, Number, Record, expected, missing
from ..specs import (
    CONTROL_KINDS,
    MPC_SOLVERS,
    NOISE_KEYS,
    ControlSpec,
    OptimizeSettings,
    SimulationSettings,
    TargetSpec,
    Weights,
)
from .simulation import SIMULATION

_MAX_CONTROL_INTERVALS = 1000


def _control(v: dict[str, Any], ctx: Ctx) -> ControlSpec:
    """The checks against other sections (the period against ``simulation.dt``, the run's
    length) are :func:`check_control`'s."""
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


def check_control(parsed: dict[str, Any], src: str) -> None:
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
