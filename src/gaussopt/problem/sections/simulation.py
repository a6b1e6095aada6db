"""The ``initial``, ``voltages``, ``simulation``, ``name`` and ``seed`` sections of a problem
file.
"""

from __future__ import annotations

from ..schema import ABSENT, MAX_STEPS, Ctx, ListOf, Number, Record, Seed, Text, expected
from ..specs import InitialState, SimulationSettings, VoltageSchedule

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
    if v["duration"] is None:  # only a problem with a control section may leave it out (check_control)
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
