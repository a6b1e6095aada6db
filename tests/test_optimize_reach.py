"""An optimisation reports whether it reached its target: ``summary.json`` (``target_reached``,
``max_target_miss_m``, ``warnings``), a warning on stderr and exit code 4.

Independent reference: a speed bound. At the voltage bound U the wheels cannot spin faster
than the back-EMF allows, |phi'| <= U / (n c) (the current, and with it the torque, is
zero there), so the axle midpoint moves at most r U / (n c) and within a time T stays
within r U T / (n c) of its start. A lemniscate of Gerono of amplitude A reaches a point
at distance A from its crossing point (x = A), so a robot that starts at the crossing
point misses it by at least A - r U T / (n c).
"""

from __future__ import annotations

import json

import pytest
import yaml

from gaussopt.cli import main
from gaussopt.problem import resolve_problem

pytestmark = pytest.mark.slow

EXIT_UNTRUSTED = 4


def _eight(tmp_path, amplitude: float, duration: float, **optimize) -> str:
    """A figure eight of another size and pace on a robot unlike the default one (lighter,
    other motors)."""
    data = yaml.safe_load(resolve_problem("figure_eight").read_text(encoding="utf-8"))
    data["name"] = "eight_test"
    data["robot"]["platform"].update(mass=35.0, yaw_inertia=2.2)
    data["robot"]["motors"].update(constant=0.04, gear_ratio=16.0)
    data["target"].update(amplitude=amplitude, duration=duration, ramp_up=0.2 * duration,
                          ramp_down=0.2 * duration)
    data["optimize"].update(intervals=30, **optimize)
    path = tmp_path / "eight.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return str(path)


def test_an_unreachable_target_is_not_a_success(tmp_path, capsys):
    amplitude, duration = 20.0, 1.0
    out = tmp_path / "run"
    assert main(["optimize", _eight(tmp_path, amplitude, duration), "--out", str(out), "--no-plots"]) == EXIT_UNTRUSTED
    err = capsys.readouterr().err
    assert "warning" in err and "target is not reached" in err and "target_tolerance" in err
    info = json.loads((out / "summary.json").read_text())
    assert info["ipopt_status"] == "Solve_Succeeded"  # the solver converged ...
    assert info["target_reached"] is False and info["success"] is False  # ... on an answer that misses
    assert info["warnings"] and "not reached" in info["warnings"][0]
    r, U, n, c = 0.08, 24.0, 16.0, 0.04
    assert info["max_target_miss_m"] >= amplitude - r * U * duration / (n * c)
    assert info["target_tolerance_m"] == 0.25


def test_a_reachable_target_is_reached_and_the_tolerance_is_a_key(tmp_path, capsys):
    out = tmp_path / "ok"
    assert main(["optimize", _eight(tmp_path, 1.0, 8.0), "--out", str(out), "--no-plots", "--quiet"]) == 0
    info = json.loads((out / "summary.json").read_text())
    assert info["target_reached"] is True and info["success"] is True and info["warnings"] == []
    assert info["max_target_miss_m"] <= 0.25
    # the miss is the replay's distance from the target: at least the collocation's
    # distance less the replay's deviation from the collocation (triangle inequality)
    assert info["max_target_miss_m"] >= info["max_tracking_error_m"] - info["replay_max_deviation_m"] - 1e-12
    tight = info["max_target_miss_m"] / 2
    out2 = tmp_path / "tight"
    path = _eight(tmp_path, 1.0, 8.0, target_tolerance=tight)
    assert main(["optimize", path, "--out", str(out2), "--no-plots"]) == EXIT_UNTRUSTED
    info2 = json.loads((out2 / "summary.json").read_text())
    assert info2["target_reached"] is False and info2["target_tolerance_m"] == tight
    assert "target is not reached" in capsys.readouterr().err
