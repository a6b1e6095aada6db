"""The page of a simulate folder (``gaussopt simulate --out``): the problem, the run's
status, the figures (road and slip too), the peak values, the energy balance, the wheel
slip and the friction events, each named by its contact (a wheel's rolling friction; with
slip long1, long2, lateral) and kind.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..figures.reactions import plot_gauss, plot_reactions
from ..figures.road import plot_road
from ..figures.run import plot_electrical, plot_path, plot_speeds
from ..figures.slip import plot_slip
from ..rounding import rounding_levels
from .document import (
    Block,
    Heading,
    Page,
    Paragraph,
    Table,
    cut_rows,
    figure_blocks,
    fmt,
    is_png,
)
from .folder import (
    ANIMATION,
    BASE_FIGURES,
    GAUSS_FIGURE,
    REACTIONS_FIGURE,
    ROAD_FIGURE,
    SLIP_FIGURE,
    RunFolder,
    load_run,
)
from .tables import (
    ENERGY_TERMS,
    INITIAL_KEYS,
    Peak,
    derived_table,
    disturbance_blocks,
    parameter_table,
    peak_of,
    peak_table,
    peak_values,
    recorded_energy_balance,
    schedule_table,
    state_table,
)


def _has_slip(run: RunFolder) -> bool:
    """Whether the run has wheel slip (a slip friction coefficient, or the slip columns)."""
    return run.problem.robot.slip_friction > 0.0 or "v_slip_lat" in run.trajectory


RESIDUAL_LABEL = "max constraint residual |A(q) qdot| (eq. 2)"
SLIP_RESIDUAL_LABEL = ("max |A(q) qdot| (eq. 2): with wheel slip, the fastest slip of a contact "
                       "(see Wheel slip), not an error")


def _run_table(run: RunFolder) -> Table:
    """The run: status, steps, dt and durations [s], rows, the seed, the stepping's wall
    time [s] and the largest constraint residual [m/s]."""
    s = run.summary
    slip = _has_slip(run)
    items = [
        ("status", s.get("status"), ""),
        ("success", s.get("success"), ""),
        ("complete", s.get("complete"), ""),
        ("message", s.get("message") or "", ""),
        ("steps", s.get("steps"), ""),
        ("dt", s.get("dt"), "s"),
        ("duration", s.get("duration"), "s"),
        ("t_end", s.get("t_end"), "s"),
        ("rows", run.rows or len(run.trajectory["t"]), ""),
        ("seed of the random disturbances", s.get("seed") if run.problem.disturbances is not None else None, ""),
        ("wall time of the stepping", s.get("wall_time_s"), "s"),
        (SLIP_RESIDUAL_LABEL if slip else RESIDUAL_LABEL, s.get("max_constraint_residual"), "m/s"),
    ]
    rows = tuple((k, fmt(v), u) for k, v, u in items if v is not None and v != "")
    data = tuple({"key": "max_constraint_residual" if k in (RESIDUAL_LABEL, SLIP_RESIDUAL_LABEL) else k}
                 for k, _, _ in rows)
    return Table("run", ("item", "value", "unit"), rows, numeric=(1,), row_data=data)


_CONTACTS = (
    # name, meaning, velocity column, sliding column
    ("long1", "wheel 1 (right): its contact along the heading", "v_slip1", "sliding1"),
    ("long2", "wheel 2 (left): its contact along the heading", "v_slip2", "sliding2"),
    ("lateral", "the axle's contact across the heading (+ left)", "v_slip_lat", "sliding_lat"),
)


def _slip_table(run: RunFolder) -> Table:
    """The contacts' slip with wheel slip: the fastest slip of each and how long it slid."""
    tr = run.trajectory
    t = tr["t"]
    dt = float(run.summary.get("dt") or (t[1] - t[0] if t.size > 1 else 0.0))
    rows, data = [], []
    for name, meaning, vcol, scol in _CONTACTS:
        if vcol not in tr:
            continue
        if vcol in run.stats:  # over every row
            pk = Peak(name, meaning, run.stats[vcol].peak, "m/s", run.stats[vcol].t)
            sliding = run.stats[scol].nonzero * dt if scol in run.stats else math.nan
        else:
            pk = peak_of(name, meaning, "m/s", t, tr[vcol])
            sliding = float(np.count_nonzero(tr[scol]) * dt) if scol in tr else math.nan
        rows.append((name, meaning, fmt(pk.value), fmt(pk.t), fmt(sliding)))
        data.append({"key": name, "value": repr(pk.value), "t": repr(pk.t)})
    return Table("slip", ("contact", "meaning", "max |slip velocity| [m/s]", "at t [s]", "time sliding [s]"),
                 tuple(rows), numeric=(2, 3, 4), row_data=tuple(data),
                 note="The slip velocity of a contact is the velocity of the wheel's point on the ground "
                      "(V -+ l Omega - r phi_k' along the heading, the axle's velocity across it); it is "
                      "the row of A(q) qdot (eq. 2) that rolling without slip holds at zero.")




def _energy_table(eb: Mapping[str, Any]) -> Table:
    """The energy balance [J]: each term, and its share of the electrical energy in."""
    e_in = eb.get("electrical_in")
    rows, data = [], []
    for key, label, unit in ENERGY_TERMS:
        v = eb.get(key)
        share = ""
        if unit == "J" and key != "electrical_in" and isinstance(v, (int, float)) \
                and isinstance(e_in, (int, float)) and e_in != 0:
            share = f"{100.0 * v / e_in:.4g}"
        rows.append((label, fmt(v), unit, share))
        data.append({"key": key, "value": repr(v)})
    return Table("energy", ("term", "value", "unit", "share of input [%]"), tuple(rows),
                 numeric=(1, 3), row_data=tuple(data))


ELEMENT_NAMES = {
    ("spin", 1): "wheel 1 (right), rolling friction",
    ("spin", 2): "wheel 2 (left), rolling friction",
    ("long", 1): "long1: wheel 1 (right), contact along the heading",
    ("long", 2): "long2: wheel 2 (left), contact along the heading",
    ("lat", 0): "lateral: the axle's contact across the heading",
}
"""How the report names a friction element (``element``, ``wheel`` of an event)."""

EVENT_NAMES = {
    # (element kind, event kind) -> (shown, meaning)
    ("spin", "stick"): ("stick", "the wheel stops and static rolling friction holds it"),
    ("spin", "breakaway"): ("breakaway", "a held wheel starts to turn"),
    ("spin", "reverse"): ("reverse", "the wheel stops and turns the other way"),
    ("spin", "roll"): ("roll on", "the wheel's spin reaches zero and it keeps turning the same way"),
    ("contact", "stick"): ("grip", "a sliding contact stops sliding and static friction holds it"),
    ("contact", "breakaway"): ("slide", "a gripping contact starts to slide (its friction bound is reached)"),
    ("contact", "reverse"): ("slide reverses", "a sliding contact's slip stops and it slides the other way"),
    ("contact", "roll"): ("slide on", "a sliding contact's slip passes zero and it slides on the same way"),
}
"""How the report names a friction event, for the wheels' rolling friction (eq. 16) and for
the contacts of wheel slip."""


def _element_of(event: Mapping[str, Any]) -> str:
    """``spin``, ``long`` or ``lat``: the event's own ``element``, else (a summary whose
    events name no element) ``lat`` for the axle (wheel 0) and ``spin``."""
    element = event.get("element")
    if element in ("spin", "long", "lat"):
        return str(element)
    return "lat" if event.get("wheel") == 0 else "spin"


def _events_table(events: Any) -> Table:
    """The run's friction events, each with its time [s] and contact, and what each kind
    means."""
    rows, seen = [], []
    for e in events if isinstance(events, list) else []:
        if not isinstance(e, dict):
            continue
        element = _element_of(e)
        wheel = e.get("wheel")
        contact = ELEMENT_NAMES.get((element, wheel), f"{element} {fmt(wheel)}")
        group = "spin" if element == "spin" else "contact"
        kind = str(e.get("kind", ""))
        shown, _ = EVENT_NAMES.get((group, kind), (kind, ""))
        rows.append((fmt(e.get("t")), contact, shown))
        if (group, kind) not in seen:
            seen.append((group, kind))
    rows_cut, note = cut_rows(rows, "events")
    if not rows:
        note = "No friction events."
    else:
        meaning = "; ".join(f"{EVENT_NAMES[k][0]}: {EVENT_NAMES[k][1]}" for k in EVENT_NAMES if k in seen)
        note = f"{meaning}. {note}".strip() if meaning else note
    return Table("events", ("t [s]", "contact", "event"), rows_cut, numeric=(0,), note=note)


SIMULATE_FIGURES = (
    ("path.png", "Path", "Path of the axle midpoint A, with the heading."),
    ("speeds.png", "Speeds", "Speed V and yaw rate Omega."),
    ("electrical.png", "Currents and voltages", "Motor currents i1, i2 and voltages U1, U2."),
    (ROAD_FIGURE, "Road and body heave",
     "The road height h under the robot against the distance travelled s, and the body's "
     "vertical displacement z against t on its suspension (eq. 17, the seed's Fig. 4a)."),
    (SLIP_FIGURE, "Wheel slip",
     "Slip velocities of the contacts: along the heading at each wheel (long1, long2) and "
     "across it at the axle (lateral, + left); zero while a contact grips."),
    (REACTIONS_FIGURE, "Reactions",
     "Constraint reactions: traction, lateral force (ground on the axle, + left), the "
     "wheels' force R12 and moment M12 on the platform at A (eq. 19), and the rolling "
     "friction moments with the stuck intervals shaded."),
    (GAUSS_FIGURE, "Gauss's Z and eq. 18",
     "Z, the QP objective at its minimum, against Z_eq18 = 1/2 sum R_i^2/m_i from the "
     "constraint forces, and their relative difference."),
    (ANIMATION, "Animation", "Animation of the run."),
)
"""The figures of a simulate page: file, title, caption."""


def build_blocks(run: RunFolder, images: Sequence[str]) -> list[Block]:
    """The content of a simulate page, in order.

    Parameters
    ----------
    run : RunFolder
    images : sequence of str
        The image files present in the run folder (names); only these are shown.
    """
    s, pb = run.summary, run.problem
    derived = s.get("derived") if isinstance(s.get("derived"), dict) else {}
    final = s.get("final_state") if isinstance(s.get("final_state"), dict) else {}
    have = set(images)
    blocks: list[Block] = [
        Heading(f"gaussopt report: {pb.name}", level=1),
        Paragraph(f"Problem file: {s.get('source', pb.source)}. Run folder: {run.path}."),
    ]
    if s.get("complete") is False:
        blocks.append(Paragraph(f"This run did not finish ({s.get('status', 'incomplete')}): it "
                                f"stopped at t = {fmt(s.get('t_end'))} s of {fmt(s.get('duration'))} s, "
                                "and everything below covers the rows computed until then."))
    blocks += [
        Heading("Run", anchor="run-section"),
        _run_table(run),
        Heading("Robot parameters", anchor="parameters-section"),
        parameter_table(pb, derived),
        Heading("Derived quantities", anchor="derived-section"),
        derived_table(derived),
        *disturbance_blocks(pb, s.get("seed")),
        Heading("State and voltages", anchor="voltages-section"),
        Heading("Initial and final state", level=3),
        state_table({k: getattr(pb.initial, k) for k, _ in INITIAL_KEYS}, final),
        Heading("Voltage schedule", level=3),
        schedule_table(pb),
    ]
    blocks += figure_blocks(SIMULATE_FIGURES, have)
    blocks += [
        Heading("Peak values", anchor="peaks-section"),
        peak_table(peak_values(run), rounding=rounding_levels(pb.robot)),
        Heading("Energy balance", anchor="energy-section"),
        _energy_table(recorded_energy_balance(run)),
    ]
    if _has_slip(run):
        blocks += [Heading("Wheel slip", anchor="slip-section"), _slip_table(run)]
    blocks += [
        Heading("Friction events", anchor="events-section"),
        _events_table(s.get("events")),
    ]
    return blocks


Sections = Callable[["RunFolder"], tuple[list["Block"], list[str]]]
"""What a kind of run folder adds to a simulate page: ``sections(run) -> (blocks, the
images they show)``; the blocks go first, after the title (a track folder's tracking)."""


def simulate_page(folder: str | os.PathLike[str], sections: Sections | None = None) -> Page:
    """The page of a simulate folder (:func:`load_run`): draws the reaction figures and any
    missing base, road or slip figure, then :func:`build_blocks`; with ``sections``, their
    blocks first (a folder that is a run and more: ``gaussopt track``'s)."""
    run = load_run(folder)
    path = run.path
    drawn = []
    base = {"path.png": plot_path, "speeds.png": plot_speeds, "electrical.png": plot_electrical}
    for name in BASE_FIGURES:
        if not is_png(path / name):
            drawn.append(base[name](run.trajectory, path / name))
    images = list(BASE_FIGURES)
    extra = ((ROAD_FIGURE, ("s", "h", "z"), plot_road),
             (SLIP_FIGURE, ("v_slip1", "v_slip2", "v_slip_lat"), plot_slip))
    for name, needs, draw in extra:
        if all(k in run.trajectory for k in needs):
            if not is_png(path / name):
                drawn.append(draw(run.trajectory, path / name))
            images.append(name)
    drawn.append(plot_reactions(run.trajectory, run.reactions, path / REACTIONS_FIGURE,
                                rounding=rounding_levels(run.problem.robot)))
    drawn.append(plot_gauss(run.reactions, path / GAUSS_FIGURE))
    images += [REACTIONS_FIGURE, GAUSS_FIGURE]
    if (path / ANIMATION).is_file():
        images.append(ANIMATION)
    blocks = build_blocks(run, images)
    if sections is not None:
        extra, _ = sections(run)
        first = next((k for k, b in enumerate(blocks) if isinstance(b, Heading) and b.level == 2), len(blocks))
        blocks[first:first] = extra
    return Page(tuple(blocks), tuple(drawn))
