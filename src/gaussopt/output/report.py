"""The report of a run folder: one self-contained HTML page and a Markdown twin.

``write_report(run_dir)`` reads what ``gaussopt simulate --out run_dir`` wrote
(``trajectory.csv``, ``reactions.csv``, ``summary.json`` and the figures) and writes

* ``reactions.png`` and ``gauss_Z.png``, the reaction figures (:mod:`gaussopt.plotting`),
  and any of ``path.png``, ``speeds.png``, ``electrical.png`` that is missing;
* ``report.html``: a single file that opens offline. The figures (and ``animation.gif``
  if the folder has one) are embedded as base64 ``data:`` URIs, the CSS is inline, and
  there are no scripts, fonts or links to anything outside the page;
* ``report.md``: the same content, referring to the image files by relative name.

The report holds: the problem (the robot's parameters with the seed's symbols, long names
and units; the derived m, J, c, L/R, static loads and friction bounds; the initial state
and voltage schedule), the run's status, the figures, the peak values of |R12|, |M12|,
|F_lat|, |i1|, |i2| and when they occur, the energy balance and the friction events.

Every file is written atomically (:mod:`gaussopt.io`). A missing or unreadable input
raises :class:`ReportError` with a one-line message naming the file.

The page is built once as a list of blocks (:class:`Heading`, :class:`Paragraph`,
:class:`Table`, :class:`Image`) and rendered twice, by :func:`render_html` and
:func:`render_markdown`; nothing about the run is computed in the renderers.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import numpy as np

from ..problem import DESCRIBE_UNITS, Problem, ProblemError, parse_problem
from . import plotting
from .files import atomic_write, read_csv

__all__ = [
    "Heading",
    "Image",
    "Paragraph",
    "Peak",
    "Report",
    "ReportError",
    "RunFolder",
    "Table",
    "build_blocks",
    "load_run",
    "peak_values",
    "render_html",
    "render_markdown",
    "write_report",
]

RUN_FILES = ("trajectory.csv", "reactions.csv", "summary.json")
"""The files a run folder must hold, in the order they are checked."""

TRAJECTORY_NEEDS = ("t", "x", "y", "psi", "V", "Omega", "i1", "i2", "U1", "U2", "stuck1", "stuck2")
"""Columns of ``trajectory.csv`` the report reads."""
REACTIONS_NEEDS = (
    "t", "Z", "Z_eq18", "F_lat", "F_lat1", "F_lat2", "F_trac1", "F_trac2",
    "R12_x", "R12_y", "M12", "M_fr1", "M_fr2",
)
"""Columns of ``reactions.csv`` the report reads."""

BASE_FIGURES = ("path.png", "speeds.png", "electrical.png")
"""Figures ``simulate`` writes; the report draws any that is missing."""
REACTIONS_FIGURE = "reactions.png"
GAUSS_FIGURE = "gauss_Z.png"
ANIMATION = "animation.gif"
"""Embedded when present (written by a later command)."""
HTML_NAME, MARKDOWN_NAME = "report.html", "report.md"

MAX_TABLE_ROWS = 200
"""Longer tables (events, voltage knots) are cut here, with a note saying how many rows
were left out."""

_MIME = {".png": "image/png", ".gif": "image/gif"}
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class ReportError(ValueError):
    """A run folder cannot be reported on: the one-line message names the folder or file
    and what is wrong with it."""


# =======================================================================================
# Reading the run folder
# =======================================================================================


@dataclass(frozen=True)
class RunFolder:
    """The content of a run folder, read and checked."""

    path: Path
    trajectory: dict[str, np.ndarray] = field(repr=False)
    """Columns of ``trajectory.csv``, each (nt,)."""
    reactions: dict[str, np.ndarray] = field(repr=False)
    """Columns of ``reactions.csv``, each (nt,)."""
    summary: dict[str, Any] = field(repr=False)
    """``summary.json``."""
    problem: Problem = field(repr=False)
    """The problem that was run, re-validated from ``summary["problem"]``."""


def _read_table(path: Path, needs: Sequence[str]) -> dict[str, np.ndarray]:
    try:
        cols = read_csv(path)
    except (OSError, ValueError, KeyError) as exc:
        raise ReportError(f"{path}: unreadable: {_one_line(exc)}") from None
    missing = [k for k in needs if k not in cols]
    if missing:
        raise ReportError(f"{path}: incomplete: missing columns {', '.join(missing)}")
    n = len(cols["t"])
    if n < 2:
        raise ReportError(f"{path}: incomplete: expected at least 2 rows, got {n}")
    return cols


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def load_run(run_dir: str | os.PathLike[str]) -> RunFolder:
    """Read and check a run folder.

    Parameters
    ----------
    run_dir : str or os.PathLike
        A folder written by ``gaussopt simulate --out``.

    Returns
    -------
    RunFolder

    Raises
    ------
    ReportError
        If the folder or one of :data:`RUN_FILES` is missing, unreadable or lacks a column
        or key the report needs, or if the two tables differ in length.
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise ReportError(f"{path}: not a run folder: no such directory")
    missing = [name for name in RUN_FILES if not (path / name).is_file()]
    if missing:
        raise ReportError(
            f"{path}: not a complete run folder: missing {', '.join(missing)} "
            f"(write one with `gaussopt simulate PROBLEM --out {path}`)"
        )
    traj = _read_table(path / "trajectory.csv", TRAJECTORY_NEEDS)
    reac = _read_table(path / "reactions.csv", REACTIONS_NEEDS)
    if len(traj["t"]) != len(reac["t"]):
        raise ReportError(
            f"{path / 'reactions.csv'}: incomplete: {len(reac['t'])} rows, but "
            f"trajectory.csv has {len(traj['t'])}"
        )
    spath = path / "summary.json"
    try:
        summary = json.loads(spath.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ReportError(f"{spath}: unreadable: {_one_line(exc)}") from None
    if not isinstance(summary, dict):
        raise ReportError(f"{spath}: expected a JSON object, got {type(summary).__name__}")
    for key in ("problem", "source"):
        if key not in summary:
            raise ReportError(f"{spath}: incomplete: missing key {key!r}")
    try:
        problem = parse_problem(summary["problem"], str(summary["source"]))
    except ProblemError as exc:
        raise ReportError(f"{spath}: problem: {_one_line(exc)}") from None
    return RunFolder(path=path, trajectory=traj, reactions=reac, summary=summary, problem=problem)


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
    t: float
    """Time [s] of the first sample where it is reached (NaN with ``value``)."""


def _peak(key: str, label: str, unit: str, t: np.ndarray, values: np.ndarray) -> Peak:
    mag = np.abs(np.asarray(values, dtype=float))
    if not np.isfinite(mag).any():
        return Peak(key, label, math.nan, unit, math.nan)
    k = int(np.nanargmax(np.where(np.isfinite(mag), mag, -np.inf)))
    return Peak(key, label, float(mag[k]), unit, float(t[k]))


def peak_values(run: RunFolder) -> list[Peak]:
    """Peaks of |R12| (eq. 19, ``hypot(R12_x, R12_y)``), |M12|, |F_lat|, |i1| and |i2|.

    Returns
    -------
    list[Peak]
        In that order.
    """
    r, tr = run.reactions, run.trajectory
    t = r["t"]
    return [
        _peak("R12", "|R12| = hypot(R12_x, R12_y), wheels on the platform at A", "N",
              t, np.hypot(r["R12_x"], r["R12_y"])),
        _peak("M12", "|M12|, their moment about A", "N m", t, r["M12"]),
        _peak("F_lat", "|F_lat|, ground's lateral force on the axle", "N", t, r["F_lat"]),
        _peak("i1", "|i1|, current of motor 1 (right)", "A", tr["t"], tr["i1"]),
        _peak("i2", "|i2|, current of motor 2 (left)", "A", tr["t"], tr["i2"]),
    ]


def _energy_balance(run: RunFolder) -> dict[str, float]:
    """The run's energy balance as ``summary.json`` records it (empty if it does not: the
    table then shows no values)."""
    eb = run.summary.get("energy_balance")
    return eb if isinstance(eb, dict) else {}


# =======================================================================================
# The document: blocks rendered to HTML and Markdown
# =======================================================================================


@dataclass(frozen=True)
class Heading:
    text: str
    level: int = 2
    anchor: str = ""


@dataclass(frozen=True)
class Paragraph:
    text: str


@dataclass(frozen=True)
class Table:
    """A table of text cells. ``numeric`` marks the columns to right-align; ``row_data``
    (one mapping per row, optional) becomes ``data-*`` attributes of the HTML rows, so
    that programs can read exact values (``repr`` of floats) out of the page."""

    anchor: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    numeric: tuple[int, ...] = ()
    row_data: tuple[Mapping[str, str], ...] = ()
    note: str = ""


@dataclass(frozen=True)
class Image:
    file: str
    """File name in the run folder."""
    alt: str
    caption: str = ""


Block = Union[Heading, Paragraph, Table, Image]


def _fmt(value: Any) -> str:
    """A cell: floats with 6 significant digits, None as 'n/a'."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return "n/a" if not math.isfinite(value) else f"{float(value):.6g}"
    return str(value)


def _cut(rows: list[tuple[str, ...]], what: str) -> tuple[tuple[tuple[str, ...], ...], str]:
    if len(rows) <= MAX_TABLE_ROWS:
        return tuple(rows), ""
    return tuple(rows[:MAX_TABLE_ROWS]), f"First {MAX_TABLE_ROWS} of {len(rows)} {what} shown."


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

_ENERGY = (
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

_INITIAL = (("x", "m"), ("y", "m"), ("psi", "rad"), ("V", "m/s"), ("Omega", "rad/s"),
            ("i1", "A"), ("i2", "A"), ("phi1", "rad"), ("phi2", "rad"))


def _parameter_table(problem: Problem, derived: Mapping[str, Any]) -> Table:
    rb = problem.robot
    rows = []
    for sym, long_name, meaning, unit, get in _PARAMETERS:
        if sym == "c" and derived.get("c_from_datasheet"):
            long_name, meaning = "robot.motors.datasheet", "motor constant, from the datasheet by eq. 15"
        rows.append((sym, long_name, meaning, _fmt(get(rb)), unit))
    return Table("parameters", ("symbol", "long name", "meaning", "value", "unit"),
                 tuple(rows), numeric=(3,))


def _derived_table(derived: Mapping[str, Any]) -> Table:
    rows = tuple(
        (key, meaning, _fmt(derived.get(key)), DESCRIBE_UNITS.get(key, ""))
        for key, meaning in _DERIVED if key in derived
    )
    return Table("derived", ("quantity", "meaning", "value", "unit"), rows, numeric=(2,))


def _schedule_table(problem: Problem) -> Table:
    vs, sim = problem.voltages, problem.simulation
    if vs is None:
        return Table("voltages", ("t [s]", "U1 [V]", "U2 [V]"), (), note="No voltage schedule.")
    hold = getattr(vs, "hold", "zero_order")
    end = sim.duration if sim is not None else math.nan
    rows = []
    for k, (t, u1, u2) in enumerate(zip(vs.times, vs.U1, vs.U2)):
        until = vs.times[k + 1] if k + 1 < len(vs.times) else end
        rows.append((_fmt(t), _fmt(until), _fmt(u1), _fmt(u2)))
    rows_cut, note = _cut(rows, "knots")
    how = ("each row holds from its time until the next (zero-order hold)" if hold == "zero_order"
           else "linear interpolation between the knots, the last value held")
    note = f"Voltages: {how}. U1 drives wheel 1 (right), U2 wheel 2 (left). {note}".strip()
    return Table("voltages", ("from t [s]", "until t [s]", "U1 [V]", "U2 [V]"), rows_cut,
                 numeric=(0, 1, 2, 3), note=note)


def _run_table(run: RunFolder) -> Table:
    s = run.summary
    items = [
        ("status", s.get("status"), ""),
        ("success", s.get("success"), ""),
        ("message", s.get("message") or "", ""),
        ("steps", s.get("steps"), ""),
        ("dt", s.get("dt"), "s"),
        ("duration", s.get("duration"), "s"),
        ("t_end", s.get("t_end"), "s"),
        ("rows", len(run.trajectory["t"]), ""),
        ("wall time of the stepping", s.get("wall_time_s"), "s"),
        ("max constraint residual |A(q) qdot| (eq. 2)", s.get("max_constraint_residual"), "m/s"),
    ]
    rows = tuple((k, _fmt(v), u) for k, v, u in items if v is not None and v != "")
    return Table("run", ("item", "value", "unit"), rows, numeric=(1,))


def _state_table(initial: Mapping[str, Any], final: Mapping[str, Any]) -> Table:
    rows = tuple((k, _fmt(initial.get(k)), _fmt(final.get(k)), u) for k, u in _INITIAL)
    return Table("state", ("variable", "initial", "final", "unit"), rows, numeric=(1, 2))


def _peak_table(peaks: Sequence[Peak]) -> Table:
    rows = tuple((p.label, _fmt(p.value), p.unit, _fmt(p.t)) for p in peaks)
    data = tuple({"key": p.key, "value": repr(p.value), "t": repr(p.t)} for p in peaks)
    return Table("peaks", ("quantity", "peak", "unit", "at t [s]"), rows, numeric=(1, 3),
                 row_data=data, note="First time the peak of the absolute value is reached.")


def _energy_table(eb: Mapping[str, Any]) -> Table:
    e_in = eb.get("electrical_in")
    rows, data = [], []
    for key, label, unit in _ENERGY:
        v = eb.get(key)
        share = ""
        if unit == "J" and key != "electrical_in" and isinstance(v, (int, float)) \
                and isinstance(e_in, (int, float)) and e_in != 0:
            share = f"{100.0 * v / e_in:.4g}"
        rows.append((label, _fmt(v), unit, share))
        data.append({"key": key, "value": repr(v)})
    return Table("energy", ("term", "value", "unit", "share of input [%]"), tuple(rows),
                 numeric=(1, 3), row_data=tuple(data))


_EVENT_KINDS = {
    "stick": "the wheel stops and static rolling friction holds it",
    "breakaway": "a stuck wheel starts to turn",
    "reverse": "the wheel stops and turns the other way",
    "roll": "the wheel's spin reaches zero and it keeps turning the same way",
}


def _events_table(events: Any) -> Table:
    rows = []
    for e in events if isinstance(events, list) else []:
        if isinstance(e, dict):
            wheel = e.get("wheel")
            side = {1: "1 (right)", 2: "2 (left)"}.get(wheel, _fmt(wheel))
            rows.append((_fmt(e.get("t")), side, str(e.get("kind", ""))))
    rows_cut, note = _cut(rows, "events")
    if not rows:
        note = "No friction events."
    else:
        kinds = {row[2] for row in rows}
        meaning = "; ".join(f"{k}: {text}" for k, text in _EVENT_KINDS.items() if k in kinds)
        note = f"{meaning}. {note}".strip() if meaning else note
    return Table("events", ("t [s]", "wheel", "event"), rows_cut, numeric=(0,), note=note)


def build_blocks(run: RunFolder, images: Sequence[str]) -> list[Block]:
    """The report's content, in order.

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
        Heading("Run", anchor="run-section"),
        _run_table(run),
        Heading("Robot parameters", anchor="parameters-section"),
        _parameter_table(pb, derived),
        Heading("Derived quantities", anchor="derived-section"),
        _derived_table(derived),
        Heading("State and voltages", anchor="voltages-section"),
        Heading("Initial and final state", level=3),
        _state_table({k: getattr(pb.initial, k) for k, _ in _INITIAL}, final),
        Heading("Voltage schedule", level=3),
        _schedule_table(pb),
    ]

    figures = (
        ("path.png", "Path", "Path of the axle midpoint A, with the heading."),
        ("speeds.png", "Speeds", "Speed V and yaw rate Omega."),
        ("electrical.png", "Currents and voltages", "Motor currents i1, i2 and voltages U1, U2."),
        (REACTIONS_FIGURE, "Reactions",
         "Constraint reactions: traction, lateral force (ground on the axle, + left), the "
         "wheels' force R12 and moment M12 on the platform at A (eq. 19), and the rolling "
         "friction moments with the stuck intervals shaded."),
        (GAUSS_FIGURE, "Gauss's Z and eq. 18",
         "Z, the QP objective at its minimum, against Z_eq18 = 1/2 sum R_i^2/m_i from the "
         "constraint forces, and their relative difference."),
        (ANIMATION, "Animation", "Animation of the run."),
    )
    blocks.append(Heading("Figures", anchor="figures-section"))
    for name, title, caption in figures:
        if name in have:
            blocks += [Heading(title, level=3), Image(name, title, caption)]

    blocks += [
        Heading("Peak values", anchor="peaks-section"),
        _peak_table(peak_values(run)),
        Heading("Energy balance", anchor="energy-section"),
        _energy_table(_energy_balance(run)),
        Heading("Friction events", anchor="events-section"),
        _events_table(s.get("events")),
    ]
    return blocks


# ---- HTML ---------------------------------------------------------------------------

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif;
       max-width: 980px; margin: 2em auto; padding: 0 1em; color: #1b1b1b; line-height: 1.45; }
h1 { font-size: 1.6em; border-bottom: 2px solid #888; padding-bottom: .2em; }
h2 { font-size: 1.3em; margin-top: 1.8em; border-bottom: 1px solid #ccc; }
h3 { font-size: 1.05em; margin-top: 1.3em; }
nav { font-size: .92em; }
nav a { margin-right: .9em; }
table { border-collapse: collapse; margin: .6em 0 1em 0; font-size: .92em; }
th, td { border: 1px solid #c8c8c8; padding: .25em .6em; text-align: left; vertical-align: top; }
th { background: #eef0f3; }
tr:nth-child(even) td { background: #fafafa; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
p.note { font-size: .88em; color: #555; margin-top: -.6em; }
figure { margin: .5em 0 1.5em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: .9em; color: #444; }
code { font-family: ui-monospace, Menlo, Consolas, monospace; }
"""


def _data_uri(path: Path) -> str:
    mime = _MIME[path.suffix.lower()]
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def render_html(blocks: Sequence[Block], folder: Path) -> str:
    """One self-contained HTML page; the images are read from ``folder`` and embedded."""
    esc = html.escape
    title = next((b.text for b in blocks if isinstance(b, Heading) and b.level == 1), "gaussopt report")
    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(title)}</title>",
        f"<style>{_CSS}</style>",
        "</head>",
        "<body>",
    ]
    nav = [b for b in blocks if isinstance(b, Heading) and b.level == 2 and b.anchor]
    for b in blocks:
        if isinstance(b, Heading):
            anchor = f' id="{esc(b.anchor)}"' if b.anchor else ""
            out.append(f"<h{b.level}{anchor}>{esc(b.text)}</h{b.level}>")
            if b.level == 1 and nav:
                links = " ".join(f'<a href="#{esc(h.anchor)}">{esc(h.text)}</a>' for h in nav)
                out.append(f"<nav>{links}</nav>")
        elif isinstance(b, Paragraph):
            out.append(f"<p>{esc(b.text)}</p>")
        elif isinstance(b, Table):
            out.append(f'<table id="{esc(b.anchor)}">')
            out.append("<thead><tr>" + "".join(f"<th>{esc(h)}</th>" for h in b.header) + "</tr></thead>")
            out.append("<tbody>")
            for k, row in enumerate(b.rows):
                attrs = ""
                if k < len(b.row_data):
                    attrs = "".join(f' data-{esc(n)}="{esc(v)}"' for n, v in b.row_data[k].items())
                cells = "".join(
                    f'<td class="num">{esc(c)}</td>' if j in b.numeric else f"<td>{esc(c)}</td>"
                    for j, c in enumerate(row)
                )
                out.append(f"<tr{attrs}>{cells}</tr>")
            out.append("</tbody></table>")
            if b.note:
                out.append(f'<p class="note">{esc(b.note)}</p>')
        elif isinstance(b, Image):
            out.append("<figure>")
            out.append(f'<img src="{_data_uri(folder / b.file)}" alt="{esc(b.alt)}">')
            if b.caption:
                out.append(f"<figcaption>{esc(b.caption)} ({esc(b.file)})</figcaption>")
            out.append("</figure>")
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


# ---- Markdown -----------------------------------------------------------------------


def _md_cell(text: str) -> str:
    return (text.replace("\\", "\\\\").replace("|", "\\|").replace("<", "&lt;")
            .replace("*", "\\*").replace("\n", " "))


def render_markdown(blocks: Sequence[Block]) -> str:
    """The page as Markdown; images are referred to by their relative file names."""
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out += ["#" * b.level + " " + _md_cell(b.text), ""]
        elif isinstance(b, Paragraph):
            out += [_md_cell(b.text), ""]
        elif isinstance(b, Table):
            align = ["---:" if j in b.numeric else "---" for j in range(len(b.header))]
            out.append("| " + " | ".join(_md_cell(h) for h in b.header) + " |")
            out.append("| " + " | ".join(align) + " |")
            out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in b.rows]
            out.append("")
            if b.note:
                out += [f"*{_md_cell(b.note)}*", ""]
        elif isinstance(b, Image):
            out += [f"![{_md_cell(b.alt)}]({b.file})", ""]
            if b.caption:
                out += [_md_cell(b.caption), ""]
    return "\n".join(out).rstrip("\n") + "\n"


# ---- folder kinds with sections of their own ---------------------------------------------

FOLDER_SECTIONS: dict[str, tuple[Callable[[RunFolder, Sequence[str]], list[Block]], tuple[str, ...]]] = {}
"""``summary.json``'s ``kind`` -> (a function (run, images) -> the kind's blocks, the figures
they show). :func:`write_report` puts the blocks first (after the title). A kind's module
registers itself when imported: :mod:`gaussopt.output.report_track` for ``track``."""


# =======================================================================================
# Writing
# =======================================================================================


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote."""

    html: Path
    markdown: Path
    figures: tuple[Path, ...]
    """The figures drawn by this call (the reaction figures and any missing base one)."""
    images: tuple[Path, ...]
    """Every image shown in the report."""
    wall_time_s: float


def _is_png(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(8) == _PNG_MAGIC
    except OSError:
        return False


def write_report(run_dir: str | os.PathLike[str]) -> Report:
    """Write ``report.html`` and ``report.md`` (and the reaction figures) into a run folder.

    Parameters
    ----------
    run_dir : str or os.PathLike
        A folder written by ``gaussopt simulate --out``.

    Returns
    -------
    Report

    Raises
    ------
    ReportError
        If the folder is missing, incomplete or unreadable (see :func:`load_run`).
    """
    t0 = time.perf_counter()
    run = load_run(run_dir)
    folder = run.path
    drawn = []
    base = {"path.png": plotting.plot_path, "speeds.png": plotting.plot_speeds,
            "electrical.png": plotting.plot_electrical}
    for name in BASE_FIGURES:
        if not _is_png(folder / name):
            drawn.append(base[name](run.trajectory, folder / name))
    drawn.append(plotting.plot_reactions(run.trajectory, run.reactions, folder / REACTIONS_FIGURE))
    drawn.append(plotting.plot_gauss(run.reactions, folder / GAUSS_FIGURE))

    images = [*BASE_FIGURES, REACTIONS_FIGURE, GAUSS_FIGURE]
    if (folder / ANIMATION).is_file():
        images.append(ANIMATION)
    blocks = build_blocks(run, images)
    # ---- a folder kind's own sections (FOLDER_SECTIONS) ----
    kind = run.summary.get("kind")
    sections = FOLDER_SECTIONS.get(kind) if isinstance(kind, str) else None
    if sections is not None:
        extra = [name for name in sections[1] if _is_png(folder / name)]
        first = next(k for k, b in enumerate(blocks) if isinstance(b, Heading) and b.level == 2)
        blocks[first:first] = sections[0](run, extra)
        images += extra
    # ----
    page = render_html(blocks, folder)
    md = render_markdown(blocks)
    html_path = atomic_write(folder / HTML_NAME, lambda fh: fh.write(page))
    md_path = atomic_write(folder / MARKDOWN_NAME, lambda fh: fh.write(md))
    return Report(
        html=html_path, markdown=md_path, figures=tuple(drawn),
        images=tuple(folder / name for name in images), wall_time_s=time.perf_counter() - t0,
    )
