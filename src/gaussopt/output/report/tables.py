"""The tables that several pages show: the robot's parameters with the seed's symbols
and units, the derived quantities, the disturbances, the voltage schedule, the state, and
the peaks of the reactions (|R12|, |M12|, |F_lat|) and currents.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...problem import DESCRIBE_UNITS, Problem
from ...problem.specs import BumpsSpec, Iso8608Spec, TableSpec
from .document import Block, Heading, Paragraph, Table, cut_rows, fmt
from .folder import RunFolder

_PARAMETERS = (
    # symbol, long name in the problem file, meaning, unit, value from the Robot
    ("m1", "robot.platform.mass", "platform mass (without the driving wheels)", "kg",
     lambda rb: rb.platform.mass),
    ("J1", "robot.platform.yaw_inertia", "platform yaw inertia about C1", "kg m^2",
     lambda rb: rb.platform.yaw_inertia),
    ("a", "robot.platform.com_offset", "A to C1, along the heading", "m",
     lambda rb: rb.platform.com_offset),
    ("b", "robot.platform.wheelbase", "A to the front casters' axle", "m",
     lambda rb: rb.platform.wheelbase),
    ("l", "robot.wheels.half_track", "half track", "m", lambda rb: rb.wheels.half_track),
    ("r", "robot.wheels.radius", "wheel radius", "m", lambda rb: rb.wheels.radius),
    ("mk", "robot.wheels.mass", "mass of one driving wheel", "kg", lambda rb: rb.wheels.mass),
    ("Jy", "robot.wheels.spin_inertia", "spin inertia of one driving wheel", "kg m^2",
     lambda rb: rb.wheels.spin_inertia),
    ("Jz", "robot.wheels.yaw_inertia", "yaw inertia of one driving wheel", "kg m^2",
     lambda rb: rb.wheels.yaw_inertia),
    ("n", "robot.motors.gear_ratio", "gear ratio", "-", lambda rb: rb.motors.gear_ratio),
    ("c", "robot.motors.constant", "motor constant (eq. 14-16)", "V s/rad",
     lambda rb: rb.motors.constant),
    ("R", "robot.motors.resistance", "armature resistance", "ohm",
     lambda rb: rb.motors.resistance),
    ("L", "robot.motors.inductance", "armature inductance", "H",
     lambda rb: rb.motors.inductance),
    ("mu_n", "robot.resistance.linear", "linear road resistance", "N s/m",
     lambda rb: rb.resistance_linear),
    ("mu_b", "robot.resistance.angular", "angular road resistance", "N m s",
     lambda rb: rb.resistance_angular),
    ("delta", "robot.rolling_friction", "rolling friction coefficient (eq. 16)", "m",
     lambda rb: rb.rolling_friction),
    ("mu", "robot.slip_friction", "tyre-road friction coefficient of wheel slip (0: no slip)", "-",
     lambda rb: rb.slip_friction),
    ("g", "robot.gravity", "gravity", "m/s^2", lambda rb: rb.gravity),
)

_DERIVED = (
    ("m", "reduced mass (eq. 14), m1 + 2 (Jy + mk r^2)/r^2"),
    ("J", "reduced yaw inertia about A (eq. 14)"),
    ("c", "motor constant"),
    ("electrical_time_constant", "L/R, electrical time constant"),
    ("N1", "static load on wheel 1 (right)"),
    ("N2", "static load on wheel 2 (left)"),
    ("N_casters", "static load on the casters"),
    ("friction_bound_1", "friction bound delta N1 (eq. 16)"),
    ("friction_bound_2", "friction bound delta N2 (eq. 16)"),
    ("breakaway_voltage_1", "breakaway voltage R delta N1 / (n c), wheel 1"),
    ("breakaway_voltage_2", "breakaway voltage R delta N2 / (n c), wheel 2"),
)

ENERGY_TERMS = (
    ("electrical_in", "electrical energy in, int U i dt", "J"),
    ("copper_loss", "copper loss, int R i^2 dt", "J"),
    ("road_resistance", "road resistance (mu_n, mu_b)", "J"),
    ("rolling_friction", "rolling friction (eq. 16)", "J"),
    ("slip_friction", "sliding contacts (wheel slip)", "J"),
    ("kinetic_change", "change of kinetic energy", "J"),
    ("load_change", "kinetic energy added when the load lands (< 0: lost in the impact)", "J"),
    ("payload_drive", "work of the moving payload's drive (counted as input)", "J"),
    ("magnetic_change", "change of magnetic energy L i^2 / 2", "J"),
    ("residual", "residual: in - (losses + changes)", "J"),
    ("relative_residual", "relative residual |residual| / in", "-"),
)

INITIAL_KEYS = (("x", "m"), ("y", "m"), ("psi", "rad"), ("V", "m/s"), ("Omega", "rad/s"),
            ("i1", "A"), ("i2", "A"), ("phi1", "rad"), ("phi2", "rad"))


def parameter_table(problem: Problem, derived: Mapping[str, Any]) -> Table:
    """The robot's parameters: symbol, long name, meaning, value and unit (the motor
    constant c marked as from the datasheet when ``derived`` says so)."""
    rb = problem.robot
    rows = []
    for sym, long_name, meaning, unit, get in _PARAMETERS:
        if sym == "c" and derived.get("c_from_datasheet"):
            long_name, meaning = "robot.motors.datasheet", "motor constant, from the datasheet by eq. 15"
        rows.append((sym, long_name, meaning, fmt(get(rb)), unit))
    return Table("parameters", ("symbol", "long name", "meaning", "value", "unit"),
                 tuple(rows), numeric=(3,))


def derived_table(derived: Mapping[str, Any]) -> Table:
    """The quantities derived from the parameters (``describe``'s), with their units."""
    rows = tuple(
        (key, meaning, fmt(derived.get(key)), DESCRIBE_UNITS.get(key, ""))
        for key, meaning in _DERIVED if key in derived
    )
    return Table("derived", ("quantity", "meaning", "value", "unit"), rows, numeric=(2,))


def _disturbance_rows(problem: Problem, seed: Any) -> list[tuple[str, str, str, str]]:
    """(key, meaning, value, unit) of the problem's disturbances: the road and its
    suspension (eq. 17), the payloads and the seed of the random ones."""
    d = problem.disturbances
    rows: list[tuple[str, str, str, str]] = []
    mu = problem.robot.slip_friction
    if mu > 0.0:
        rows.append(("robot.slip_friction", "wheel slip: |traction_k| <= mu N_k, |lateral| <= mu (N1 + N2)",
                     fmt(mu), "-"))
    if d is None:
        return rows
    if d.road is not None:
        road, prof = d.road, d.road.profile
        kind = ("bumps" if isinstance(prof, BumpsSpec) else "table" if isinstance(prof, TableSpec)
                else "iso8608" if isinstance(prof, Iso8608Spec) else type(prof).__name__)
        rows += [
            ("disturbances.road.kind", "road profile", kind, ""),
            ("disturbances.road.suspension.stiffness", "suspension stiffness (eq. 17's c, not the motor constant)",
             fmt(road.stiffness), "N/m"),
            ("disturbances.road.suspension.damping", "suspension damping (eq. 17's alpha)",
             fmt(road.damping), "N s/m"),
        ]
        if kind == "bumps":
            rows += [
                ("disturbances.road.amplitude.mean", "bump height, mean", fmt(prof.amplitude_mean), "m"),
                ("disturbances.road.amplitude.std", "bump height, standard deviation", fmt(prof.amplitude_std), "m"),
                ("disturbances.road.spacing.mean", "bump spacing, mean", fmt(prof.spacing_mean), "m"),
                ("disturbances.road.spacing.std", "bump spacing, standard deviation", fmt(prof.spacing_std), "m"),
                ("disturbances.road.width", "length of one bump", fmt(prof.width), "m"),
                ("disturbances.road.start", "first bump", "one mean spacing" if prof.start is None
                 else fmt(prof.start), "m"),
                ("disturbances.road.length", "road generated (flat beyond)", fmt(prof.length), "m"),
            ]
        elif kind == "table":
            rows += [
                ("disturbances.road.s", "table points, from ... to", f"{len(prof.s)} points, "
                 f"{fmt(prof.s[0])} ... {fmt(prof.s[-1])}", "m"),
                ("disturbances.road.h", "road height, lowest ... highest",
                 f"{fmt(min(prof.h))} ... {fmt(max(prof.h))}", "m"),
            ]
        elif kind == "iso8608":
            rows += [
                ("disturbances.road.class", "ISO 8608 road class", str(prof.road_class), ""),
                ("disturbances.road.wavelength.min", "shortest wavelength", fmt(prof.wavelength_min), "m"),
                ("disturbances.road.wavelength.max", "longest wavelength", fmt(prof.wavelength_max), "m"),
                ("disturbances.road.step", "table spacing", fmt(prof.step), "m"),
                ("disturbances.road.length", "road generated (flat beyond)", fmt(prof.length), "m"),
            ]
    if d.payload is not None:
        p = d.payload
        rows += [
            ("disturbances.payload.mass", "payload that lands on the platform", fmt(p.mass), "kg"),
            ("disturbances.payload.time", "when it lands", fmt(p.time), "s"),
            ("disturbances.payload.position", "where, [x1, y1] from A", fmt(list(p.position)), "m"),
            ("disturbances.payload.mode", "continuous velocities, or a plastic drop", p.mode, ""),
            ("disturbances.payload.yaw_inertia", "its own yaw inertia", fmt(p.yaw_inertia), "kg m^2"),
        ]
    if d.moving_payload is not None:
        p = d.moving_payload
        rows += [
            ("disturbances.moving_payload.mass", "payload moving on the platform (rheonomic)", fmt(p.mass), "kg"),
            ("disturbances.moving_payload.from", "r0, [x1, y1] from A", fmt(list(p.start_at)), "m"),
            ("disturbances.moving_payload.to", "r1, [x1, y1] from A", fmt(list(p.end_at)), "m"),
            ("disturbances.moving_payload.period", "period of its path", fmt(p.period), "s"),
            ("disturbances.moving_payload.yaw_inertia", "its own yaw inertia", fmt(p.yaw_inertia), "kg m^2"),
        ]
    if d.road is not None and not isinstance(d.road.profile, TableSpec) and seed is not None:
        rows.append(("seed", "seed of the random road this run drew", fmt(seed), ""))
    return rows


def disturbance_blocks(problem: Problem, seed: Any) -> list[Block]:
    """The "Disturbances" section: the road, the payloads, wheel slip and the seed of the
    random road, or a sentence saying there are none."""
    rows = _disturbance_rows(problem, seed)
    if not rows:
        return [Heading("Disturbances", anchor="disturbances-section"),
                Paragraph("None: a flat road, no payload and rolling without slip.")]
    return [Heading("Disturbances", anchor="disturbances-section"),
            Table("disturbances", ("key", "meaning", "value", "unit"), tuple(rows), numeric=(2,))]


def schedule_table(problem: Problem) -> Table:
    """The voltage schedule: each knot's interval [s] and U1, U2 [V], with how the
    voltages are held between knots."""
    vs, sim = problem.voltages, problem.simulation
    if vs is None:
        return Table("voltages", ("t [s]", "U1 [V]", "U2 [V]"), (), note="No voltage schedule.")
    hold = getattr(vs, "hold", "zero_order")
    end = sim.duration if sim is not None else math.nan
    rows = []
    for k, (t, u1, u2) in enumerate(zip(vs.times, vs.U1, vs.U2)):
        until = vs.times[k + 1] if k + 1 < len(vs.times) else end
        rows.append((fmt(t), fmt(until), fmt(u1), fmt(u2)))
    rows_cut, note = cut_rows(rows, "knots")
    how = ("each row holds from its time until the next (zero-order hold)" if hold == "zero_order"
           else "linear interpolation between the knots, the last value held")
    note = f"Voltages: {how}. U1 drives wheel 1 (right), U2 wheel 2 (left). {note}".strip()
    return Table("voltages", ("from t [s]", "until t [s]", "U1 [V]", "U2 [V]"), rows_cut,
                 numeric=(0, 1, 2, 3), note=note)


def state_table(initial: Mapping[str, Any], final: Mapping[str, Any]) -> Table:
    """The initial and final state of :data:`INITIAL_KEYS`, with their units."""
    rows = tuple((k, fmt(initial.get(k)), fmt(final.get(k)), u) for k, u in INITIAL_KEYS)
    return Table("state", ("variable", "initial", "final", "unit"), rows, numeric=(1, 2))


ZERO_TO_ROUNDING = "0 (zero to rounding)"
"""The cell of a peak below its quantity's rounding level."""


def peak_table(peaks: Sequence[Peak], note: str = "First time the peak of the absolute value is reached.",
               rounding: Mapping[str, float] | None = None) -> Table:
    """The peaks, each with its unit and time [s]; the exact values (``repr``) as row data.
    A peak below its quantity's level in ``rounding`` (quantity -> level [its unit],
    :func:`gaussopt.output.rounding.rounding_levels`) is rounding, not a value: it
    reads :data:`ZERO_TO_ROUNDING`, with no time, and the note says below what."""
    rows, zeros = [], []
    for p in peaks:
        level = (rounding or {}).get(p.key)
        if level is not None and math.isfinite(p.value) and p.value <= level:
            rows.append((p.label, ZERO_TO_ROUNDING, p.unit, "n/a"))
            zeros.append(f"{p.key} (all |values| <= {p.value:.2g} {p.unit}, below {level:.2g})")
        else:
            rows.append((p.label, fmt(p.value), p.unit, fmt(p.t)))
    data = tuple({"key": p.key, "value": repr(p.value), "t": repr(p.t)} for p in peaks)
    if zeros:
        note = f"{note} Zero to rounding: {', '.join(zeros)}.".strip()
    return Table("peaks", ("quantity", "peak", "unit", "at t [s]"), tuple(rows), numeric=(1, 3),
                 row_data=data, note=note)


# =======================================================================================
# What the report says
# =======================================================================================


@dataclass(frozen=True)
class Peak:
    """The largest absolute value of one quantity over a run."""

    key: str
    """Identifier (``R12``, ``M12``, ``F_lat``, ``i1``, ``i2``)."""
    label: str
    """What it is, e.g. ``|R12| = hypot(R12_x, R12_y)``."""
    value: float
    """The peak of the absolute value (NaN if the column has no finite value)."""
    unit: str
    """Unit of ``value``."""
    t: float
    """Time [s] of the first sample where it is reached (NaN with ``value``)."""


def peak_of(key: str, label: str, unit: str, t: np.ndarray, values: np.ndarray) -> Peak:
    """The :class:`Peak` of ``|values|`` (shape ``(nt,)``) at times ``t`` [s]: the first
    sample of the largest finite magnitude, NaN when there is none."""
    mag = np.abs(np.asarray(values, dtype=float))
    if not np.isfinite(mag).any():
        return Peak(key, label, math.nan, unit, math.nan)
    k = int(np.nanargmax(np.where(np.isfinite(mag), mag, -np.inf)))
    return Peak(key, label, float(mag[k]), unit, float(t[k]))


def reaction_peaks(reactions: Mapping[str, np.ndarray], trajectory: Mapping[str, np.ndarray]) -> list[Peak]:
    """Peaks of |R12| (eq. 19, ``hypot(R12_x, R12_y)``), |M12|, |F_lat| (from the columns
    of ``reactions.csv``) and |i1|, |i2| (``trajectory.csv``), in that order."""
    r, tr = reactions, trajectory
    t = r["t"]
    peaks = [
        peak_of("R12", "|R12| = hypot(R12_x, R12_y), wheels on the platform at A", "N",
              t, np.hypot(r["R12_x"], r["R12_y"])),
        peak_of("M12", "|M12|, their moment about A", "N m", t, r["M12"]),
        peak_of("F_lat", "|F_lat|, ground's lateral force on the axle", "N", t, r["F_lat"]),
        peak_of("i1", "|i1|, current of motor 1 (right)", "A", tr["t"], tr["i1"]),
        peak_of("i2", "|i2|, current of motor 2 (left)", "A", tr["t"], tr["i2"]),
    ]
    return peaks


def peak_values(run: RunFolder) -> list[Peak]:
    """Peaks of |R12| (eq. 19, ``hypot(R12_x, R12_y)``), |M12|, |F_lat|, |i1| and |i2| of a
    simulate folder, over every row (from its :attr:`RunFolder.stats`; without them, of
    the rows it holds, :func:`reaction_peaks`).

    Returns
    -------
    list[Peak]
        In that order.
    """
    peaks = reaction_peaks(run.reactions, run.trajectory)
    if run.stats:
        peaks = [Peak(p.key, p.label, run.stats[p.key].peak, p.unit, run.stats[p.key].t) for p in peaks]
    # the run's own peaks, taken from every step: its tables may keep only every K-th row
    recorded = run.summary.get("peaks")
    if isinstance(recorded, Mapping):
        for k, p in enumerate(peaks):
            rec = recorded.get(p.key)
            if isinstance(rec, Mapping) and isinstance(rec.get("value"), (int, float)):
                when = rec.get("t")
                peaks[k] = Peak(p.key, p.label, float(rec["value"]), p.unit,
                                float(when) if isinstance(when, (int, float)) else math.nan)
    return peaks


def recorded_energy_balance(run: RunFolder) -> dict[str, float]:
    """The run's energy balance as ``summary.json`` records it (empty if it does not: the
    table then shows no values)."""
    eb = run.summary.get("energy_balance")
    return eb if isinstance(eb, dict) else {}
