"""Rounding noise is not tabled as data: in a run's report a reaction peak below the
robot's rounding level (1e-9 of its weight, times the half track for a moment) reads "zero
to rounding"; a real reaction of a turning run is tabled as its value. A robot unlike the
shipped one, on a straight run (F_lat and M12 vanish by symmetry) and a turn."""

from __future__ import annotations

import re

import yaml

from gaussopt.cli import main
from gaussopt.output.report.tables import ZERO_TO_ROUNDING
from gaussopt.problem import resolve_problem

G = 9.81


def _run(tmp_path, name, U2):
    tree = yaml.safe_load(resolve_problem("straight").read_text())
    tree["name"] = name
    tree["robot"]["platform"].update(mass=35.0, yaw_inertia=2.2)
    tree["robot"]["wheels"].update(half_track=0.19, mass=0.9)
    tree["simulation"].update(duration=0.6)
    tree["voltages"] = [{"t": 0.0, "U1": 8.0, "U2": U2}]
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(tree))
    out = tmp_path / name
    assert main(["simulate", str(path), "--out", str(out), "--quiet", "--no-plots", "--report"]) == 0
    rows = {}
    for line in (out / "report.md").read_text().splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if line.startswith("| \\|") and len(cells) == 4:
            rows[cells[0].split(",")[0].replace("\\", "")] = cells
    return rows, (out / "report.md").read_text()


def test_a_straight_run_tables_its_lateral_reactions_as_zero_to_rounding(tmp_path):
    rows, md = _run(tmp_path, "straight_small", 8.0)
    assert rows["|M12|"][1] == ZERO_TO_ROUNDING and rows["|M12|"][3] == "n/a"
    assert rows["|F_lat|"][1] == ZERO_TO_ROUNDING
    assert rows["|R12| = hypot(R12_x"][1] != ZERO_TO_ROUNDING
    level = 1e-9 * (35.0 + 2 * 0.9) * G
    assert f"below {level:.2g})" in md and f"below {level * 0.19:.2g})" in md


def test_a_turn_tables_its_reactions_as_values(tmp_path):
    rows, _ = _run(tmp_path, "turn_small", 4.0)
    for key in ("|M12|", "|F_lat|"):
        assert rows[key][1] != ZERO_TO_ROUNDING and float(rows[key][1]) > 1e-3


def test_the_reactions_figure_marks_rounding_panels():
    import numpy as np

    from gaussopt.output.figures.reactions import reactions_figure

    t = np.linspace(0.0, 1.0, 50)
    noise = 1e-14 * np.sin(40 * t)
    reac = {"t": t, "F_trac1": 3 + t, "F_trac2": 3 + t, "F_lat": noise, "F_lat1": noise / 2, "F_lat2": noise / 2,
            "R12_x": 2 + t, "R12_y": noise, "M12": noise, "M_fr1": 0 * t, "M_fr2": 0 * t}
    traj = {"t": t, "stuck1": 0 * t, "stuck2": 0 * t}
    levels = {"F_lat": 3e-7, "M12": 6e-8}
    axes = reactions_figure(traj, reac, rounding=levels).axes
    texts = [" ".join(x.get_text() for x in ax.texts) for ax in axes]
    assert "F_lat: zero to rounding" in texts[1] and "M12: zero to rounding" in texts[3]
    assert axes[1].get_legend() is None  # no noise drawn: only the zero lines
    assert all(np.allclose(line.get_ydata(), 0.0) for line in axes[1].lines + axes[3].lines)
    plain = reactions_figure(traj, reac).axes  # without levels the noise is drawn
    assert not any("zero to rounding" in x.get_text() for ax in plain for x in ax.texts)
    real = dict(reac, F_lat=1e-3 + noise)  # above the level: drawn as data
    assert "zero to rounding" not in " ".join(x.get_text() for x in reactions_figure(traj, real, levels).axes[1].texts)
