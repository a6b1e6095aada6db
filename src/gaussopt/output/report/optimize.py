"""The page of an optimize folder (``gaussopt optimize --out``): the result and its
replay in the exact simulator, the IPOPT stages, the settings and target, the robot, the
path against the target, the voltages and currents, the reactions on the collocation grid
and their peaks, the voltage knots.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ...problem import describe
from ..figures.common import DPI, save_figure
from ..figures.optimization import currents_figure, optimization_path_figure, voltages_figure
from ..figures.reactions import plot_gauss, plot_reactions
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
    GAUSS_FIGURE,
    LATERAL_FIGURE,
    OPTIMIZE_FIGURES,
    OPTIMIZE_FILES,
    OPTIMIZE_TRAJECTORY_NEEDS,
    REACTIONS_FIGURE,
    REACTIONS_NEEDS,
    ReportError,
    need_files,
    problem_of,
    read_folder_table,
    read_json,
)
from .tables import derived_table, parameter_table, peak_table, reaction_peaks

# ---- optimize folders ---------------------------------------------------------------------

OPTIMIZE_PAGE_FIGURES = (
    ("path.png", "Path against the target",
     "The optimised path of A (collocation) against the target, with the exact simulator's "
     "replay of the optimised voltages (dt = 1 ms) when it succeeded."),
    ("voltages.png", "Voltages", "The optimised voltage knots U1, U2 and the voltage bound."),
    ("currents.png", "Currents", "The motor currents i1, i2 on the collocation grid and the current bound."),
    (LATERAL_FIGURE, "Lateral force and the no-skid limit",
     "The ground's lateral force on the axle at the collocated points, against mu (N1 + N2)."),
    (REACTIONS_FIGURE, "Reactions on the collocation grid",
     "Constraint reactions at the collocation states (reactions.csv): traction, lateral force "
     "(+ left), the wheels' force R12 and moment M12 on the platform at A (eq. 19), and the "
     "rolling friction moments, with the friction sign smoothed as the optimiser has it "
     "(tanh(phi'/eps): no wheel is ever held, so nothing is shaded)."),
    (GAUSS_FIGURE, "Gauss's Z and eq. 18 on the grid",
     "Z at the collocation states against Z_eq18 = 1/2 sum R_i^2/m_i, and their relative difference."),
    (ANIMATION, "Animation", "Animation of the optimised motion."),
)
"""The figures of an optimize page: file, title, caption."""


def _optimize_result_table(s: Mapping[str, Any]) -> Table:
    """The optimisation's result: status, objective and its terms, tracking errors and the
    replay's deviations [mm], peaks of U [V], i [A] and F_lat [N], the electrical energy [J],
    the most violated constraint and the times [s]."""
    mm = (lambda v: None if not isinstance(v, (int, float)) else 1e3 * v)  # noqa: E731
    mv = s.get("most_violated_constraint") if isinstance(s.get("most_violated_constraint"), dict) else {}
    where = ""
    if mv.get("group"):
        where = str(mv.get("group"))
        if "component" in mv:
            where += f" of {mv['component']} in interval {mv.get('interval')} (t = {fmt(mv.get('t_s'))} s)"
    items = [
        ("status", s.get("status"), ""),
        ("IPOPT status", s.get("ipopt_status"), ""),
        ("success", s.get("success"), ""),
        ("complete", s.get("complete"), ""),
        ("iterations (all stages)", s.get("iterations"), ""),
        ("objective", s.get("objective"), "-"),
        *((f"objective term: {k}", v, "-") for k, v in (s.get("objective_terms") or {}).items()),
        ("max tracking error |p - p_ref|", mm(s.get("max_tracking_error_m")), "mm"),
        ("rms tracking error", mm(s.get("rms_tracking_error_m")), "mm"),
        ("replay: largest deviation of the path", mm(s.get("replay_max_deviation_m")), "mm"),
        ("replay: largest deviation of the heading", s.get("replay_max_heading_deviation_rad"), "rad"),
        ("replay success", s.get("replay_success"), ""),
        ("replay message", s.get("replay_message") or "", ""),
        ("max |U|", s.get("max_abs_voltage_V"), "V"),
        ("max |i|", s.get("max_abs_current_A"), "A"),
        ("max |F_lat| at the collocated points", s.get("max_abs_lateral_force_N"), "N"),
        ("electrical energy int (U1 i1 + U2 i2) dt", s.get("electrical_energy_J"), "J"),
        ("max constraint violation (scaled)", s.get("max_constraint_violation"), "-"),
        ("most violated constraint", where, ""),
        ("hint", s.get("hint") or "", ""),
        ("solve time", s.get("solve_time_s"), "s"),
        ("setup time (NLP build)", s.get("setup_time_s"), "s"),
    ]
    rows = tuple((k, fmt(v), u) for k, v, u in items if v is not None and v != "")
    return Table("result", ("item", "value", "unit"), rows, numeric=(1,),
                 note="The replay runs the optimised voltages in the exact simulator (stick and "
                      "breakaway included) and compares it with the collocation trajectory on its grid.")


def _stages_table(stages: Any) -> Table:
    """The IPOPT solves of the friction-sign continuation: each stage's eps [rad/s], start,
    status and iterations."""
    rows = []
    for k, st in enumerate(stages if isinstance(stages, list) else []):
        if isinstance(st, dict):
            status = str(st.get("status", ""))
            if st.get("ipopt_status") and st.get("ipopt_status") != status:
                status += f" (IPOPT: {st['ipopt_status']})"
            rows.append((str(k + 1), fmt(st.get("friction_smoothing")), str(st.get("start", "")),
                         status, fmt(st.get("iterations"))))
    note = ("The friction-sign continuation: a first solve with a wider friction sign tanh(phi'/eps), "
            "then one at the set eps from its solution and multipliers." if len(rows) > 1 else "")
    return Table("stages", ("stage", "eps [rad/s]", "start", "status", "iterations"), tuple(rows),
                 numeric=(1, 4), note=note if rows else "No IPOPT solve recorded.")


def _settings_table(s: Mapping[str, Any]) -> Table:
    """The transcription's settings: scheme, degree, intervals, duration [s], the voltage
    hold and knots, the bounds [V, A, N], the friction smoothing [rad/s] and the target."""
    items = [
        ("scheme", s.get("scheme"), ""),
        ("degree", s.get("degree"), ""),
        ("intervals N", s.get("intervals"), ""),
        ("duration T", s.get("duration_s"), "s"),
        ("voltage hold", s.get("voltage_hold"), ""),
        ("voltage knots", s.get("voltage_knots"), ""),
        ("voltage bound |U_k|", s.get("voltage_bound_V"), "V"),
        ("current bound |i_k|", s.get("current_bound_A"), "A"),
        ("no-skid limit mu (N1 + N2)", s.get("lateral_force_limit_N"), "N"),
        ("friction smoothing eps", s.get("friction_smoothing_rad_s"), "rad/s"),
    ]
    target = s.get("target") if isinstance(s.get("target"), dict) else {}
    items += [(f"target.{k}", v, "") for k, v in target.items()]
    rows = tuple((k, fmt(v), u) for k, v, u in items if v is not None and v != "")
    return Table("settings", ("setting", "value", "unit"), rows, numeric=(1,))


def _knots_table(knots: Mapping[str, np.ndarray], hold: str) -> Table:
    """The optimised voltage knots t [s], U1, U2 [V], with how they are held."""
    rows = [(fmt(t), fmt(u1), fmt(u2)) for t, u1, u2 in zip(knots["t"], knots["U1"], knots["U2"])]
    rows_cut, note = cut_rows(rows, "knots")
    how = ("linear interpolation between the knots" if hold == "linear"
           else "each knot holds until the next (zero-order hold)")
    return Table("knots", ("t [s]", "U1 [V]", "U2 [V]"), rows_cut, numeric=(0, 1, 2),
                 note=f"voltages.csv, full precision in the file; {how}. {note}".strip())


def optimize_page(folder: str | os.PathLike[str]) -> Page:
    """The page of an optimize folder (``gaussopt optimize --out``): needs
    :data:`OPTIMIZE_FILES`; shows ``reactions.csv`` (the reactions on the collocation
    grid) when present, and draws any missing figure of :data:`OPTIMIZE_FIGURES` and the
    reaction figures from the tables."""
    path = Path(folder)
    if not path.is_dir():
        raise ReportError(f"{path}: not an optimize folder: no such directory")
    need_files(path, OPTIMIZE_FILES, "optimize")
    spath = path / "summary.json"
    s = read_json(spath)
    traj = read_folder_table(path / "trajectory.csv", OPTIMIZE_TRAJECTORY_NEEDS)
    knots = read_folder_table(path / "voltages.csv", ("t", "U1", "U2"), min_rows=1)
    reac = None
    if (path / "reactions.csv").is_file():
        reac = read_folder_table(path / "reactions.csv", REACTIONS_NEEDS)
        if len(reac["t"]) != len(traj["t"]):
            raise ReportError(f"{path / 'reactions.csv'}: incomplete: {len(reac['t'])} rows, but "
                              f"trajectory.csv has {len(traj['t'])}")
    problem = problem_of(s, spath)
    name = str(s.get("name") or (problem.name if problem is not None else path.name))
    hold = str(s.get("voltage_hold", "linear"))

    drawn = []
    figs = {
        "path.png": lambda: optimization_path_figure(traj),
        "voltages.png": lambda: voltages_figure(knots, hold, s.get("voltage_bound_V")),
        "currents.png": lambda: currents_figure(traj, s.get("current_bound_A")),
    }
    for fname in OPTIMIZE_FIGURES:
        if not is_png(path / fname):
            drawn.append(save_figure(figs[fname](), path / fname, dpi=DPI))
    images = list(OPTIMIZE_FIGURES)
    if is_png(path / LATERAL_FIGURE):
        images.append(LATERAL_FIGURE)
    if reac is not None:
        zeros = np.zeros(len(traj["t"]))
        drawn.append(plot_reactions({"t": traj["t"], "stuck1": zeros, "stuck2": zeros}, reac,
                                    path / REACTIONS_FIGURE))
        drawn.append(plot_gauss(reac, path / GAUSS_FIGURE))
        images += [REACTIONS_FIGURE, GAUSS_FIGURE]
    if (path / ANIMATION).is_file():
        images.append(ANIMATION)

    blocks: list[Block] = [
        Heading(f"gaussopt report: {name} (voltage optimisation)", level=1),
        Paragraph(f"Problem file: {s.get('source', '')}. Folder: {path}."),
    ]
    if s.get("complete") is False:
        blocks.append(Paragraph(f"This optimisation did not finish ({s.get('status', 'incomplete')}): "
                                "the trajectory, voltages and reactions below are its last iterate, "
                                "which need not meet the constraints."))
    blocks += [
        Heading("Result", anchor="result-section"),
        _optimize_result_table(s),
        Heading("IPOPT stages", anchor="stages-section"),
        _stages_table(s.get("stages")),
        Heading("Settings and target", anchor="settings-section"),
        _settings_table(s),
    ]
    if problem is not None:
        derived = describe(problem)
        blocks += [
            Heading("Robot parameters", anchor="parameters-section"),
            parameter_table(problem, derived),
            Heading("Derived quantities", anchor="derived-section"),
            derived_table(derived),
        ]
    blocks += figure_blocks(OPTIMIZE_PAGE_FIGURES, set(images))
    blocks.append(Heading("Peak values on the collocation grid", anchor="peaks-section"))
    if reac is not None:
        blocks.append(peak_table(reaction_peaks(reac, traj),
                                  note="At the rows of the collocation grid (reactions.csv); first time "
                                       "the peak of the absolute value is reached.",
                                  rounding=rounding_levels(problem.robot) if problem is not None else None))
    else:
        blocks.append(Paragraph("This folder has no reactions.csv (written by gaussopt optimize "
                                "from this version on): the reactions are not shown."))
    blocks += [Heading("Voltage knots", anchor="knots-section"), _knots_table(knots, hold)]
    return Page(tuple(blocks), tuple(drawn))
