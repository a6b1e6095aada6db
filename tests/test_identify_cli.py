"""``gaussopt identify`` as a command: the shipped example and its regenerable
log, the output folder, ``gaussopt report`` on it, the replay of ``identified.yaml``, the
bad inputs (one line, exit 2), the memory guard, and stopping on a signal (exit 130, the
last iterate written and marked incomplete)."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
from pathlib import Path

import importlib

import numpy as np
import pytest
import yaml

from gaussopt.cli import main
from gaussopt.estimation import read_log
from gaussopt.output.tables import read_csv
from gaussopt.problem import load_problem, resolve_problem

from helpers import ROOT, stderr_lines, subprocess_env

identify_mod = importlib.import_module("gaussopt.estimation.identifier")
"""The module (the package's ``identify`` is the function of the same name)."""
DEMO = resolve_problem("identify_demo")
DEMO_LOG = DEMO.with_suffix(".csv")
TRUE = {"robot.resistance.linear": 5.0, "robot.resistance.angular": 1.0,
        "robot.motors.constant": 0.05, "robot.motors.resistance": 1.0}
SUBPROCESS_TIMEOUT_S = 300
"""Only there so that a hang fails instead of blocking CI."""
Z_MAX = 4.0
"""The demo's estimates lie within this many of their standard errors of the truth."""
SIMULATE_LOG_REL_TOL = 2e-3
"""A noise-free log with the demo's rolling friction: the smooth friction sign costs a few
1e-4 where the robot starts from rest (its wheels are held for the first milliseconds),
measured 4.7e-4 on mu_n; the simulator's RK4 at 4 ms adds less."""


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("identify") / "demo"
    assert main(["identify", "identify_demo", "--out", str(out), "--quiet"]) == 0
    return out


# ---- the shipped example ---------------------------------------------------------------


@pytest.mark.slow
def test_demo_folder(demo_out):
    for name in ("trajectory.csv", "reactions.csv", "summary.json", "identified.yaml", "fit.png",
                 "residuals.png", "reactions.png"):
        assert (demo_out / name).is_file(), name
    s = json.loads((demo_out / "summary.json").read_text(encoding="utf-8"))
    assert s["kind"] == "identify" and s["success"] is True and s["complete"] is True
    assert s["status"] == "Solve_Succeeded" and s["iterations"] > 0
    assert list(s["parameters"]) == list(TRUE)
    for key, true in TRUE.items():
        p = s["parameters"][key]
        assert set(p) >= {"value", "std", "initial"}
        assert abs(p["value"] - true) < Z_MAX * p["std"], (key, p)
    corr = np.array(s["correlation"])
    assert corr.shape == (4, 4) and np.allclose(np.diag(corr), 1.0) and np.allclose(corr, corr.T)
    # the residuals are the noise the log was made with (1 mm, 2 mrad, 0.03 A), to 10 %
    for col, sd in s["noise"].items():
        assert 0.9 * sd < s["residual_rms"][col] < 1.1 * sd, col
    assert s["identifiability"] == []


@pytest.mark.slow
def test_demo_trajectory_is_on_the_log_rows(demo_out):
    log = read_csv(DEMO_LOG)
    traj = read_csv(demo_out / "trajectory.csv")
    reac = read_csv(demo_out / "reactions.csv")
    assert np.array_equal(traj["t"], log["t"]) and np.array_equal(reac["t"], log["t"])
    assert np.array_equal(traj["x_measured"], log["x"]) and np.array_equal(traj["U1"], log["U1"])
    from gaussopt.simulation.reactions import REACTION_COLUMNS

    assert list(reac) == list(REACTION_COLUMNS)  # the columns of simulate


@pytest.mark.slow
def test_identified_problem_replays_the_log(demo_out, tmp_path):
    """identified.yaml is a valid problem; simulating it (the fitted robot, the fitted
    initial state, the log's voltages) reproduces the fitted path."""
    ident = load_problem(demo_out / "identified.yaml")
    for key, value in json.loads((demo_out / "summary.json").read_text())["parameters"].items():
        assert ident.robot.vector()[list(identify_mod.PARAM_NAMES).index(identify_mod.IDENTIFIABLE[key])] == value["value"]
    out = tmp_path / "replay"
    assert main(["simulate", str(demo_out / "identified.yaml"), "--out", str(out), "--no-plots", "--quiet"]) == 0
    sim = read_csv(out / "trajectory.csv")
    fit = read_csv(demo_out / "trajectory.csv")
    xs = np.interp(fit["t"], sim["t"], sim["x"])
    ys = np.interp(fit["t"], sim["t"], sim["y"])
    assert np.max(np.hypot(xs - fit["x"], ys - fit["y"])) < 1e-3  # the smoothing of friction and the sampling


@pytest.mark.slow
def test_report_on_an_identify_folder(demo_out, capsys):
    assert main(["report", str(demo_out)]) == 0
    md = (demo_out / "report.md").read_text(encoding="utf-8")
    html = (demo_out / "report.html").read_text(encoding="utf-8")
    for text in ("Identified parameters", "Correlation of the parameters", "Identifiability", "Residuals",
                 "Estimated reactions", "robot.motors.constant", "fit.png", "reactions.png"):
        assert text in md, text
    assert "data:image/png;base64," in html and "<script" not in html
    s = json.loads((demo_out / "summary.json").read_text())
    assert f'data-value="{s["parameters"]["robot.motors.constant"]["value"]!r}"' in html
    assert "report.html" in capsys.readouterr().out


@pytest.mark.slow
def test_demo_log_regenerates(tmp_path):
    """scripts/make_identify_log.py with its defaults makes the shipped log, byte for byte."""
    out = tmp_path / "log.csv"
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "make_identify_log.py"), "--out", str(out)],
                          env=subprocess_env(), capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes() == DEMO_LOG.read_bytes()
    again = tmp_path / "seed17.csv"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "make_identify_log.py"), "--out", str(again), "--seed", "17"],
                   env=subprocess_env(), check=True, capture_output=True, timeout=SUBPROCESS_TIMEOUT_S)
    assert again.read_bytes() != DEMO_LOG.read_bytes()


# ---- bad input: one line, exit 2 ----------------------------------------------------------


def _log_text() -> str:
    return DEMO_LOG.read_text(encoding="utf-8")


def _problem_with_log(tmp_path: Path, log_text: str, edit=None) -> Path:
    data = yaml.safe_load(DEMO.read_text(encoding="utf-8"))
    if edit is not None:
        edit(data)
    (tmp_path / "log.csv").write_text(log_text, encoding="utf-8")
    data["identify"]["log"] = "log.csv"
    p = tmp_path / "problem.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


def _drop_column(text: str, name: str) -> str:
    rows = [line.split(",") for line in text.splitlines()]
    k = rows[0].index(name)
    return "\n".join(",".join(r[:k] + r[k + 1:]) for r in rows) + "\n"


def _set_cell(text: str, row: int, name: str, value: str) -> str:
    rows = [line.split(",") for line in text.splitlines()]
    rows[row][rows[0].index(name)] = value
    return "\n".join(",".join(r) for r in rows) + "\n"


BAD_LOGS = {
    "no-U2": (lambda t: _drop_column(t, "U2"), ("column 'U2'", "missing", "t, U1, U2")),
    "no-t": (lambda t: _drop_column(t, "t"), ("column 't'", "missing")),
    "measured-not-in-log": (lambda t: _drop_column(t, "i2"), ("column 'i2'", "identify.measured")),
    "time-repeated": (lambda t: _set_cell(t, 7, "t", "0.05"), ("row 7", "column 't'", "greater than row 6")),
    "time-backwards": (lambda t: _set_cell(t, 300, "t", "1.0"), ("row 300", "column 't'")),
    "nan-voltage": (lambda t: _set_cell(t, 12, "U1", "nan"), ("row 12", "column 'U1'", "missing sample")),
    "empty-time": (lambda t: _set_cell(t, 3, "t", ""), ("row 3", "column 't'")),
    "inf-cell": (lambda t: _set_cell(t, 4, "x", "inf"), ("row 4", "column 'x'", "finite")),
    "word-cell": (lambda t: _set_cell(t, 9, "psi", "north"), ("row 9", "column 'psi'", "expected a number")),
    "short-row": (lambda t: t.replace("\n", "\n1.5,2\n", 40).replace("\n1.5,2\n", "\n", 39), ("row", "cells")),
    "empty": (lambda t: "", ("empty file",)),
    "header-only": (lambda t: t.splitlines()[0] + "\n", ("at least 2 rows",)),
    "all-nan-column": (lambda t: "\n".join(l if k == 0 else ",".join(c if j != 4 else "nan" for j, c in enumerate(l.split(",")))
                                           for k, l in enumerate(t.splitlines())) + "\n", ("column 'y'", "only missing")),
}


@pytest.mark.parametrize("case", sorted(BAD_LOGS))
def test_bad_log_exit_2_one_line(tmp_path, capsys, case):
    make, fragments = BAD_LOGS[case]
    p = _problem_with_log(tmp_path, make(_log_text()))
    out = tmp_path / "out"
    assert main(["identify", str(p), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    lines = stderr_lines(err)
    assert len(lines) == 1, err
    assert "Traceback" not in err and str(tmp_path / "log.csv") in lines[0], lines[0]
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    assert not (out / "summary.json").exists()


BAD_PROBLEMS = {
    "unknown-parameter": (lambda d: d["identify"]["parameters"].append("robot.motors.constnt"),
                          ("identify.parameters[4]", "numeric robot key", "constnt")),
    "slip-parameter": (lambda d: d["identify"]["parameters"].append("robot.slip_friction"),
                       ("identify.parameters[4]",)),
    "duplicate-parameter": (lambda d: d["identify"]["parameters"].append("robot.motors.resistance"),
                            ("identify.parameters[4]", "not already listed")),
    "unknown-column": (lambda d: d["identify"]["measured"].append("z"), ("identify.measured[5]", "log column")),
    "noise-missing": (lambda d: d["identify"]["noise"].pop("i2"), ("identify.noise.i2", "missing required key")),
    "noise-extra": (lambda d: d["identify"]["noise"].update(V=0.1), ("identify.noise.V", "unknown key")),
    "noise-negative": (lambda d: d["identify"]["noise"].update(x=-1.0), ("identify.noise.x", "positive")),
    "bounds-unlisted": (lambda d: d["identify"]["bounds"].update({"robot.gravity": [1, 2]}),
                        ("identify.bounds.robot.gravity", "unknown key")),
    "bounds-order": (lambda d: d["identify"]["bounds"].update({"robot.motors.constant": [0.2, 0.01]}),
                     ("identify.bounds.robot.motors.constant[1]", "above the lower bound")),
    "bounds-exclude-guess": (lambda d: d["identify"]["bounds"].update({"robot.motors.constant": [0.01, 0.05]}),
                             ("identify.bounds.robot.motors.constant", "around the initial guess")),
    "zero-guess": (lambda d: d["robot"]["resistance"].update(linear=0.0),
                   ("identify.parameters[0]", "positive initial guess")),
    "initial-state": (lambda d: d["identify"].update(initial_state="fitted"), ("identify.initial_state", "free, given")),
    "hold": (lambda d: d["identify"].update(voltage_hold="cubic"), ("identify.voltage_hold", "zero_order, linear")),
    "unknown-key": (lambda d: d["identify"].update(windows=3), ("identify.windows", "unknown key")),
    "disturbances": (lambda d: d.update(disturbances={"payload": {"mass": 5, "time": 1, "position": [0.1, 0]}}),
                     ("disturbances", "identify section")),
}


@pytest.mark.parametrize("case", sorted(BAD_PROBLEMS))
def test_bad_identify_section_exit_2_one_line(tmp_path, capsys, case):
    edit, fragments = BAD_PROBLEMS[case]
    p = _problem_with_log(tmp_path, _log_text(), edit)
    assert main(["identify", str(p), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    lines = stderr_lines(err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert str(p) in lines[0]
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])


def test_problem_without_identify_section_exit_2(tmp_path, capsys):
    assert main(["identify", "seed_turn", "--log", str(DEMO_LOG), "--out", str(tmp_path / "o")]) == 2
    lines = stderr_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "identify" in lines[0] and "seed_turn" in lines[0]


def test_missing_log_file_exit_2(tmp_path, capsys):
    missing = tmp_path / "nope.csv"
    assert main(["identify", "identify_demo", "--log", str(missing), "--out", str(tmp_path / "o")]) == 2
    lines = stderr_lines(capsys.readouterr().err)
    assert len(lines) == 1 and str(missing) in lines[0] and "no such file" in lines[0]


def test_out_that_is_a_file_exit_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="utf-8")
    assert main(["identify", "identify_demo", "--out", str(blocker)]) == 2
    lines = stderr_lines(capsys.readouterr().err)
    assert len(lines) == 1 and str(blocker) in lines[0]


def test_measured_nan_cells_are_dropouts_not_errors(tmp_path):
    """NaN (or empty) cells of a measured column are missing samples: read, counted, left out."""
    text = _set_cell(_set_cell(_log_text(), 20, "x", "nan"), 21, "i1", "")
    p = tmp_path / "log.csv"
    p.write_text(text, encoding="utf-8")
    log = read_log(p, ("x", "y", "psi", "i1", "i2"))
    assert math.isnan(log.columns["x"][19]) and math.isnan(log.columns["i1"][20])
    assert np.isfinite(log.columns["x"]).sum() == log.rows - 1


def test_psi_is_unwrapped(tmp_path):
    text = _log_text()
    rows = [line.split(",") for line in text.splitlines()]
    k = rows[0].index("psi")
    psi = np.array([float(r[k]) for r in rows[1:]])
    wrapped = np.angle(np.exp(1j * (psi + 2.5)))  # crosses +-pi as the robot turns
    assert np.any(np.abs(np.diff(wrapped)) > np.pi)
    for r, v in zip(rows[1:], wrapped):
        r[k] = repr(float(v))
    p = tmp_path / "wrapped.csv"
    p.write_text("\n".join(",".join(r) for r in rows) + "\n", encoding="utf-8")
    log = read_log(p, ("psi",))
    assert np.allclose(log.columns["psi"], psi + 2.5, atol=1e-12)


# ---- scale: a log too long for the memory is refused --------------------------------------


def test_a_fit_beyond_the_memory_is_refused(monkeypatch, tmp_path, capsys):
    """The fit's memory grows linearly with the log (about 150 kB per row, see the README):
    a log whose estimate exceeds the memory available is refused before anything is built."""
    monkeypatch.setattr(identify_mod, "memory_available", lambda: 100e6)
    out = tmp_path / "o"
    assert main(["identify", "identify_demo", "--out", str(out), "--quiet"]) == 2
    lines = stderr_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "1201 rows" in lines[0] and "GB" in lines[0] and "available" in lines[0]
    assert not (out / "summary.json").exists()
    est = identify_mod.memory_estimate(60000, 4, 7, 4)
    assert 5e9 < est < 20e9  # a 600 s log at 100 Hz


# ---- stopping ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_sigterm_during_the_solve_writes_the_last_iterate(tmp_path):
    out = tmp_path / "stopped"
    proc = subprocess.Popen([sys.executable, "-m", "gaussopt", "identify", "identify_demo", "--out", str(out),
                             "--verbose", "--no-plots"], env=subprocess_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:
            if "iter" in line:  # IPOPT is iterating
                proc.send_signal(signal.SIGTERM)
                break
        _, err = proc.communicate(timeout=SUBPROCESS_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert s["complete"] is False and s["status"] == "interrupted" and s["success"] is False
    assert (out / "trajectory.csv").is_file() and (out / "reactions.csv").is_file()
    assert "interrupted" in err and "Traceback" not in err


@pytest.mark.slow
def test_a_simulate_folder_is_a_log(tmp_path, capsys):
    """trajectory.csv of `gaussopt simulate` records the voltages as a zero-order hold on
    its rows: it is a log as it stands. Simulated with the true robot (no noise), fitted
    from the demo's guesses: the true values come back, to SIMULATE_LOG_REL_TOL."""
    data = yaml.safe_load(DEMO.read_text(encoding="utf-8"))
    data["robot"]["resistance"] = {"linear": 5.0, "angular": 1.0}
    data["robot"]["motors"].update(constant=0.05, resistance=1.0)
    data["voltages"] = data["voltages"][:6]
    data["simulation"] = {"duration": 3.0, "dt": 0.004}
    truth = tmp_path / "truth.yaml"
    truth.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    assert main(["simulate", str(truth), "--out", str(tmp_path / "sim"), "--no-plots", "--quiet"]) == 0
    out = tmp_path / "fit"
    assert main(["identify", "identify_demo", "--log", str(tmp_path / "sim" / "trajectory.csv"),
                 "--out", str(out), "--no-plots", "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    for key, true in TRUE.items():
        assert abs(s["parameters"][key]["value"] / true - 1.0) < SIMULATE_LOG_REL_TOL, (key, s["parameters"][key])
    assert s["samples"]["x"] == 751 and s["rows"] == 751


@pytest.mark.slow
def test_solver_failure_exit_3_keeps_the_last_iterate(tmp_path, capsys):
    """Two IPOPT iterations are not enough: exit 3, IPOPT's status on one line, and the
    folder (with its report) holds the last iterate, marked unsuccessful."""
    p = _problem_with_log(tmp_path, _log_text(), lambda d: d["identify"].update(max_iterations=2))
    out = tmp_path / "out"
    assert main(["identify", str(p), "--out", str(out), "--quiet", "--no-plots", "--report"]) == 3
    lines = stderr_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "Maximum_Iterations_Exceeded" in lines[0] and str(out) in lines[0], lines
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert s["success"] is False and s["status"] == "Maximum_Iterations_Exceeded" and s["iterations"] == 2
    assert s["complete"] is True  # it ran to its end: the solver failed, nobody stopped it
    assert (out / "trajectory.csv").is_file() and (out / "identified.yaml").is_file()
    assert (out / "report.md").is_file()
