"""The page of a track folder (``gaussopt track --out DIR``): a run's page (its
trajectory, reactions and summary are a run's) with the tracking sections first: the
tracking errors of the closed and the open loop, the controller and its solve times, the
plan, the tracking figures and the failed solves of ``control.csv``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from typing import Any

from .document import Block, Heading, Image, Page, Paragraph, Table
from .folder import RunFolder
from .simulate import simulate_page

TRACK_FIGURES = ("tracking_path.png", "tracking_error.png", "control_voltages.png", "solve_times.png")
"""The figures ``gaussopt track`` writes, shown in the tracking section when present."""

MAX_FAILURE_ROWS = 50
"""Most failed solves listed."""


def _cell(value: Any, scale: float = 1.0) -> str:
    """A table cell: numbers with 4 significant digits (times ``scale``), None as n/a."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value * scale:.4g}" if math.isfinite(value) else "n/a"
    return str(value)


def _get(mapping: Any, key: str) -> Any:
    """``mapping[key]`` if ``mapping`` is a mapping that has it, else None."""
    return mapping.get(key) if isinstance(mapping, Mapping) else None


def _errors_table(s: Mapping[str, Any]) -> Table:
    """The rms, max and final tracking errors [mm] of the closed loop and the open loop."""
    rows = []
    data = []
    for label, closed, opened in (
        ("rms tracking error", "rms_tracking_error_m", "open_loop_rms_tracking_error_m"),
        ("max tracking error", "max_tracking_error_m", "open_loop_max_tracking_error_m"),
        ("final error", "final_error_m", "open_loop_final_error_m"),
    ):
        rows.append((label, _cell(s.get(closed), 1e3), _cell(s.get(opened), 1e3), "mm"))
        data.append({"key": closed, "closed": repr(s.get(closed)), "open": repr(s.get(opened))})
    ratio = s.get("improvement_rms")
    return Table("tracking", ("quantity", "closed loop", "open loop", "unit"), tuple(rows),
                 numeric=(1, 2), row_data=tuple(data),
                 note=(f"Distance of A from the target at the plan's timing, over every simulator row. "
                       f"Open loop rms / closed loop rms = {_cell(ratio)}."))


def _controller_table(s: Mapping[str, Any]) -> Table:
    """The controller: kind, solver, period and horizon [s], delay [s], state noise, solve
    times [ms], deadline misses and failed solves."""
    ctl = s.get("control") if isinstance(s.get("control"), Mapping) else {}
    st = s.get("solve_time_s") if isinstance(s.get("solve_time_s"), Mapping) else {}
    noise = ctl.get("noise") if isinstance(ctl.get("noise"), Mapping) else {}
    noisy = ", ".join(f"{k} {v:g}" for k, v in noise.items() if isinstance(v, (int, float)) and v > 0) or "none"
    items = [
        ("controller", s.get("controller"), ""),
        ("solver", s.get("solver"), ""),
        ("period", _get(ctl, "period_s"), "s"),
        ("horizon", _get(ctl, "horizon_s"), "s"),
        ("intervals", _get(ctl, "intervals"), ""),
        ("delay", _get(ctl, "delay_s"), "s"),
        ("state noise (std)", noisy, "SI"),
        ("voltages", _get(ctl, "voltages"), ""),
        ("control periods", s.get("control_periods"), ""),
        ("solve time, mean", _get(st, "mean"), "ms"),
        ("solve time, p95", _get(st, "p95"), "ms"),
        ("solve time, max", _get(st, "max"), "ms"),
        ("deadline misses (solve longer than the period)", s.get("deadline_misses"), ""),
        ("failed solves", s.get("failed_solves"), ""),
        ("most failed in a row", s.get("most_failed_in_a_row"), ""),
        ("seed", s.get("seed"), ""),
    ]
    rows = tuple((k, _cell(v, 1e3 if u == "ms" else 1.0), u) for k, v, u in items if v is not None)
    return Table("controller", ("item", "value", "unit"), rows, numeric=(1,))


def plan_table(s: Mapping[str, Any]) -> Table:
    """The plan the controller tracks: its source, IPOPT's status, its duration [s], its
    own tracking errors and replay deviation [mm]."""
    plan = s.get("plan") if isinstance(s.get("plan"), Mapping) else {}
    items = [
        ("source", plan.get("source"), ""),
        ("IPOPT status", plan.get("status"), ""),
        ("iterations", plan.get("iterations"), ""),
        ("solve time", plan.get("solve_time_s"), "s"),
        ("duration T", plan.get("duration_s"), "s"),
        ("its own rms tracking error", plan.get("rms_tracking_error_m"), "mm"),
        ("its own max tracking error", plan.get("max_tracking_error_m"), "mm"),
        ("replay deviation in the exact simulator (no disturbances)", plan.get("replay_max_deviation_m"), "mm"),
        ("voltage hold", plan.get("voltage_hold"), ""),
    ]
    rows = tuple((k, _cell(v, 1e3 if u == "mm" else 1.0), u) for k, v, u in items if v is not None)
    return Table("plan", ("item", "value", "unit"), rows, numeric=(1,),
                 note=f"Planned for {s.get('planned_for', 'the nominal robot')}.")


def _failures_table(run: RunFolder) -> Table | None:
    """The control periods whose solve failed (``control.csv``), or None without the file."""
    path = run.path / "control.csv"
    if not path.is_file():
        return None
    rows = []
    total = 0
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            for rec in csv.DictReader(fh):
                status = rec.get("status", "")
                if status.startswith("failed"):
                    total += 1
                    if len(rows) < MAX_FAILURE_ROWS:
                        rows.append((rec.get("t", ""), status))
    except (OSError, ValueError, csv.Error):
        return None
    if not total:
        return None
    note = f"First {len(rows)} of {total} failed solves shown." if total > len(rows) else ""
    return Table("failures", ("t [s]", "status"), tuple(rows), numeric=(0,),
                 note=("The command in force (the last good plan, shifted) went on. " + note).strip())


def track_blocks(run: RunFolder, images: Sequence[str]) -> list[Block]:
    """The tracking sections of a track folder's report, in order.

    Parameters
    ----------
    run : RunFolder
        The folder, read by :func:`gaussopt.output.report.folder.load_run`.
    images : sequence of str
        The image files present (names); only these are shown.
    """
    s = run.summary
    have = set(images)
    ctl = s.get("controller", "?")
    blocks: list[Block] = [
        Heading("Closed-loop tracking", anchor="tracking-section"),
        Paragraph(
            f"Controller {ctl}{(' (' + str(s['solver']) + ')') if s.get('solver') else ''}: every control "
            f"period it read the simulator's state and set the voltages, knowing the nominal model only; "
            f"beside it the plan's voltages ran open loop under the same disturbance realisation "
            f"(seed {s.get('seed')}). Status: {s.get('status')}"
            f"{': ' + str(s['message']) if s.get('message') else ''}."
        ),
        _errors_table(s),
        Heading("Controller", level=3),
        _controller_table(s),
        Heading("Plan", level=3),
        plan_table(s),
    ]
    failures = _failures_table(run)
    if failures is not None:
        blocks += [Heading("Failed solves", level=3), failures]
    captions = {
        "tracking_path.png": ("Path against the target", "Path of A in closed and open loop against the target."),
        "tracking_error.png": ("Tracking error", "Distance of A from the target against t (log scale)."),
        "control_voltages.png": ("Voltages", "The closed loop's motor voltages against the plan's."),
        "solve_times.png": ("Solve times", "The controller's time per period against the period."),
    }
    for name in TRACK_FIGURES:
        if name in have:
            title, caption = captions[name]
            blocks += [Heading(title, level=3), Image(name, title, caption)]
    return blocks


def _track_sections(run: RunFolder) -> tuple[list[Block], list[str]]:
    """The blocks of the tracking sections and the figures of :data:`TRACK_FIGURES` they show."""
    images = [name for name in TRACK_FIGURES if (run.path / name).is_file()]
    return track_blocks(run, images), images


def track_page(folder) -> Page:
    """The report page of a track folder (a page builder of
    :data:`gaussopt.output.report.write.REPORT_KINDS`): a run's page (its trajectory.csv,
    reactions.csv and summary.json are a run's) with the tracking sections first."""
    return simulate_page(folder, sections=_track_sections)
