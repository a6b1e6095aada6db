"""The ``gaussopt`` command: outputs of ``simulate`` round-trip to the library's numbers,
bad input gives exit code 2 and one clean line on stderr, ``validate`` reports what it
understood, and the command works as ``python -m gaussopt`` (and as the installed
``gaussopt`` script, when present) from any working directory."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gaussopt.cli import main
from gaussopt.problem import load_problem, resolve_problem, shipped_problems
from gaussopt.simulation.simulator import Simulator

from helpers import console_script, stderr_lines, subprocess_env

HEADER_PREFIX = "t,x,y,psi,V,Omega,phi1,phi2,i1,i2,U1,U2"
SEED = resolve_problem("seed_turn")
SUBPROCESS_TIMEOUT_S = 300
"""Generous wall-clock cap for one command in a subprocess (import of casadi + a 5 s
simulation take ~3 s here); only there so that a hang fails instead of blocking CI."""
SAME_RUN_TOL = 1e-9
"""Max difference, relative to each column's scale, between the CSV of the same problem
written by a child process and in-process. Normally bit-identical; the tolerance only
admits last-bit differences should one process run JIT-compiled code and the other
CasADi's virtual machine (e.g. while the compile cache is being filled), which can grow
to ~1e-12 over 5000 steps; any real difference (wrong problem, wrong data) is >= 1e-3."""
VALIDATE_REL_TOL = 5e-6
"""`validate` prints m and J with 6 significant digits (``%.6g``): half a unit in the
6th digit is at most 5e-6 relative."""


def read_table(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def run_cmd(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        args, cwd=cwd, env=subprocess_env(), capture_output=True, text=True,
        timeout=SUBPROCESS_TIMEOUT_S,
    )


# ---- simulate -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def seed_out(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "seed_turn"
    assert main(["simulate", "seed_turn", "--out", str(out), "--no-plots", "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def seed_result():
    problem = load_problem(SEED)
    sim = Simulator(problem.robot)
    res = sim.run(
        problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
        name=problem.name,
    )
    assert res.success, res.message
    return problem, res


def test_simulate_writes_trajectory_and_summary(seed_out):
    assert (seed_out / "trajectory.csv").is_file()
    assert (seed_out / "summary.json").is_file()
    assert not list(seed_out.glob("*.png"))  # --no-plots


def test_trajectory_header(seed_out):
    first = (seed_out / "trajectory.csv").read_text(encoding="utf-8").splitlines()[0]
    assert first.startswith(HEADER_PREFIX + ",") or first == HEADER_PREFIX
    header, _ = read_table(seed_out / "trajectory.csv")
    assert header[:12] == HEADER_PREFIX.split(",")
    assert len(set(header)) == len(header)


def test_trajectory_rows_round_trip_to_the_library(seed_out, seed_result):
    """Every cell parses back to exactly the double Simulator.run gives (bit for bit)."""
    problem, res = seed_result
    header, rows = read_table(seed_out / "trajectory.csv")
    steps = round(problem.simulation.duration / problem.simulation.dt)
    assert len(rows) == steps + 1 == len(res.t)
    assert all(len(r) == len(header) for r in rows)
    cols = res.columns()
    for j, name in enumerate(header):
        if name not in cols:
            continue
        parsed = np.array([float(r[j]) for r in rows])
        expected = np.asarray(cols[name], dtype=float)
        same = (parsed == expected) | (np.isnan(parsed) & np.isnan(expected))
        assert same.all(), f"{name}: first mismatch at row {int(np.argmin(same))}"
        if name in ("x", "V", "i1"):  # and the numbers are not trivially zero
            assert np.max(np.abs(parsed)) > 0.1
    assert set(HEADER_PREFIX.split(",")) <= set(header)


def test_summary(seed_out, seed_result):
    problem, res = seed_result
    info = json.loads((seed_out / "summary.json").read_text(encoding="utf-8"))
    assert info["name"] == "seed_turn"
    assert info["steps"] == res.steps == 5000
    assert isinstance(info["wall_time_s"], float) and info["wall_time_s"] >= 0.0
    final = info["final_state"]
    for key, value in res.final_state().items():
        assert final[key] == value, key  # JSON floats round-trip exactly
    assert final["t"] == problem.simulation.duration
    assert info["success"] is True


def test_simulate_defaults_to_seed_turn(tmp_path, capsys):
    out = tmp_path / "default"
    assert main(["simulate", "--out", str(out), "--no-plots"]) == 0
    info = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert info["name"] == "seed_turn"
    assert info["steps"] == 5000
    assert "seed_turn" in capsys.readouterr().out


@pytest.mark.slow
def test_simulate_writes_plots(tmp_path):
    # a short custom problem (also shows that a problem given by path works)
    text = SEED.read_text(encoding="utf-8").replace("duration: 5.0", "duration: 2.5")
    assert "duration: 2.5" in text
    prob = tmp_path / "short.yaml"
    prob.write_text(text, encoding="utf-8")
    out = tmp_path / "plots"
    assert main(["simulate", str(prob), "--out", str(out), "--quiet"]) == 0
    for name in ("path.png", "speeds.png", "electrical.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        assert len(data) > 1000, name
    info = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert info["steps"] == 2500


# ---- bad input --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "old, new, key_path",
    [
        ("mass: 60.0", "mass: -60.0", "robot.platform.mass"),
        ("radius: 0.08", "radiuss: 0.08", "robot.wheels.radiuss"),
        ("U2: 6.0}", "U2: six}", "voltages[1].U2"),
        ("dt: 0.001", "dt: 0.0", "simulation.dt"),
    ],
    ids=["negative-mass", "misspelt-key", "non-number", "zero-dt"],
)
def test_malformed_file_exit_2_one_line(tmp_path, capsys, old, new, key_path):
    text = SEED.read_text(encoding="utf-8")
    assert old in text
    bad = tmp_path / "broken_problem.yaml"
    bad.write_text(text.replace(old, new, 1), encoding="utf-8")
    out = tmp_path / "out"
    assert main(["simulate", str(bad), "--out", str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err
    lines = stderr_lines(err)
    assert len(lines) == 1, err
    assert str(bad) in lines[0] and key_path in lines[0], lines[0]
    assert "Traceback" not in err
    assert not (out / "trajectory.csv").exists()


def test_missing_file_exit_2(tmp_path, capsys):
    missing = tmp_path / "no_such_problem.yaml"
    assert main(["simulate", str(missing), "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    err = capsys.readouterr().err
    lines = stderr_lines(err)
    assert len(lines) == 1 and str(missing) in lines[0], err
    assert "Traceback" not in err


def test_unknown_problem_name_exit_2(tmp_path, capsys):
    assert main(["simulate", "no_such_problem", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    lines = stderr_lines(err)
    assert len(lines) == 1 and "no_such_problem" in lines[0] and "seed_turn" in lines[0], err


def test_usage_error_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--no-such-option"])
    assert info.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


# ---- validate ---------------------------------------------------------------------------


def _printed_value(out: str, key: str) -> float:
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0] == key:
            return float(parts[1])
    raise AssertionError(f"{key} not printed:\n{out}")


def test_validate_all_shipped(capsys):
    paths = shipped_problems()
    assert paths
    assert main(["validate", *map(str, paths)]) == 0
    out = capsys.readouterr().out
    blocks = out.split(": ok\n")
    assert len(blocks) == len(paths) + 1, out
    robot = load_problem(paths[0]).robot
    assert math.isclose(_printed_value(out, "m"), robot.m, rel_tol=VALIDATE_REL_TOL)
    assert math.isclose(_printed_value(out, "J"), robot.J, rel_tol=VALIDATE_REL_TOL)
    for p in paths:
        assert f"{p}: ok" in out


def test_validate_by_name_and_bad_file(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nrobot: 3\n", encoding="utf-8")
    assert main(["validate", "seed_turn", str(bad)]) == 2
    cap = capsys.readouterr()
    assert "seed_turn.yaml: ok" in cap.out
    lines = stderr_lines(cap.err)
    assert len(lines) == 1 and str(bad) in lines[0] and "robot" in lines[0], cap.err
    assert "Traceback" not in cap.err


# ---- as a program ------------------------------------------------------------------------


@pytest.mark.slow
def test_python_m_gaussopt_from_another_directory(tmp_path, seed_out):
    """``python -m gaussopt`` from a cwd without the sources: the shipped problem is found
    as package data, and the numbers are those of the in-process run."""
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    proc = run_cmd([sys.executable, "-m", "gaussopt", "simulate", "seed_turn", "--out", "out", "--no-plots"], cwd)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "seed_turn" in proc.stdout
    header, rows = read_table(cwd / "out" / "trajectory.csv")
    header0, rows0 = read_table(seed_out / "trajectory.csv")
    assert header == header0 and len(rows) == len(rows0)
    a = np.array(rows, dtype=float)
    b = np.array(rows0, dtype=float)
    scale = np.maximum(np.max(np.abs(b), axis=0), 1.0)
    assert np.all(np.abs(a - b) <= SAME_RUN_TOL * scale)
    assert json.loads((cwd / "out" / "summary.json").read_text(encoding="utf-8"))["name"] == "seed_turn"


@pytest.mark.slow
def test_python_m_gaussopt_bad_input(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text(SEED.read_text(encoding="utf-8").replace("mass: 60.0", "mass: -1", 1), encoding="utf-8")
    proc = run_cmd([sys.executable, "-m", "gaussopt", "simulate", str(bad), "--no-plots"], tmp_path)
    assert proc.returncode == 2
    lines = stderr_lines(proc.stderr)
    assert len(lines) == 1 and str(bad) in lines[0] and "robot.platform.mass" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "runs").exists()
    proc = run_cmd([sys.executable, "-m", "gaussopt", "validate", "seed_turn"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert _printed_value(proc.stdout, "m") > 0


def test_console_script(tmp_path):
    exe = console_script()
    proc = run_cmd([exe, "validate", "seed_turn", "stick_breakaway"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "seed_turn.yaml: ok" in proc.stdout and "stick_breakaway.yaml: ok" in proc.stdout
    proc = run_cmd([exe, "simulate", "straight", "--out", "o", "--no-plots", "--quiet"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    header, rows = read_table(tmp_path / "o" / "trajectory.csv")
    assert ",".join(header).startswith(HEADER_PREFIX) and len(rows) == 4001
    proc = run_cmd([exe, "simulate", str(tmp_path / "missing.yaml")], tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(stderr_lines(proc.stderr)) == 1


@pytest.mark.slow
def test_a_coarse_step_is_warned_about_from_the_energy_balance(tmp_path, capsys):
    """The energy balance is a law the integration keeps only to its accuracy: a fast
    motor circuit (L/R = 0.2 ms) stepped at dt = 0.5 ms misses it by about 1 %, and
    simulate says so (summary.json warnings, one stderr line, exit 0), naming dt against
    L/R; a quarter of the step closes the balance (RK4: the miss falls by far more than
    4x) and the warning goes. The shipped seed_turn has none."""
    import yaml

    tree = yaml.safe_load(resolve_problem("seed_turn").read_text())
    tree["robot"]["motors"].update(inductance=0.0008, resistance=4.0)
    tree["voltages"] = [{"t": 0.0, "U1": 12.0, "U2": 12.0}, {"t": 1.0, "U1": -12.0, "U2": 12.0},
                        {"t": 2.0, "U1": 12.0, "U2": -12.0}, {"t": 3.0, "U1": 24.0, "U2": 24.0}]
    misses = {}
    for dt in (5e-4, 1.25e-4):
        tree["simulation"]["dt"] = dt
        path = tmp_path / f"fast{dt:g}.yaml"
        path.write_text(yaml.safe_dump(tree))
        out = tmp_path / f"out{dt:g}"
        assert main(["simulate", str(path), "--out", str(out), "--no-plots"]) == 0
        err = capsys.readouterr().err
        info = json.loads((out / "summary.json").read_text())
        eb = info["energy_balance"]
        scale = max(abs(v) for k, v in eb.items() if k not in ("residual", "relative_residual"))
        misses[dt] = abs(eb["residual"]) / scale
        warned = [line for line in err.splitlines() if line.startswith("gaussopt: warning:")]
        assert len(info["warnings"]) == len(warned) == (1 if misses[dt] > 1e-3 else 0), (dt, misses[dt], err)
    assert misses[5e-4] > 1e-3 and misses[1.25e-4] < misses[5e-4] / 16
    first = json.loads((tmp_path / "out0.0005" / "summary.json").read_text())["warnings"][0]
    assert "dt = 0.0005 s" in first and "L/R = 0.0002 s" in first
    assert main(["simulate", "seed_turn", "--out", str(tmp_path / "seed"), "--no-plots", "--quiet"]) == 0
    assert json.loads((tmp_path / "seed" / "summary.json").read_text())["warnings"] == []
