"""``gaussopt track``: its folder, seeds, bad input, plans from a folder, report and animate,
``optimize`` on a track problem, the ensemble of the shipped ``track_rough``, and stopping
on SIGTERM."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from gaussopt.cli import main
from gaussopt.output.tables import read_csv
from gaussopt.problem import load_problem, resolve_problem
from gaussopt.problem.specs import nominal_problem
from gaussopt.simulation.jobs import realisation_seed

from helpers import assert_same_quantity, process_group, stderr_lines, subprocess_env
from test_track import CIRCLE

SUBPROCESS_TIMEOUT_S = 300
"""Only there so that a hang fails instead of blocking CI."""


def write_problem(tmp_path: Path, edit=None, name: str = "circle_rough.yaml") -> Path:
    data = yaml.safe_load(yaml.safe_dump(CIRCLE))
    if edit is not None:
        edit(data)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def read_control(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    return header, rows


@pytest.fixture(scope="module")
def noisy_problem(tmp_path_factory) -> Path:
    def edit(d):
        d["control"]["noise"] = {"x": 0.001, "y": 0.001, "psi": 0.002, "V": 0.005, "i1": 0.05}
    return write_problem(tmp_path_factory.mktemp("problem"), edit)


@pytest.fixture(scope="module")
def track_dir(tmp_path_factory, noisy_problem) -> Path:
    out = tmp_path_factory.mktemp("track") / "run"
    assert main(["track", str(noisy_problem), "--out", str(out), "--quiet"]) == 0
    return out


# ---- the folder ------------------------------------------------------------------------------


@pytest.mark.slow
def test_track_folder(track_dir, noisy_problem):
    names = {p.name for p in track_dir.iterdir()}
    for name in ("trajectory.csv", "reactions.csv", "control.csv", "open_loop.csv", "summary.json",
                 "tracking_path.png", "tracking_error.png", "control_voltages.png", "solve_times.png",
                 "plan"):
        assert name in names, name
    assert not [n for n in names if n.startswith(".")]
    s = json.loads((track_dir / "summary.json").read_text())
    for key in ("status", "success", "controller", "rms_tracking_error_m", "max_tracking_error_m",
                "final_error_m", "open_loop_rms_tracking_error_m", "open_loop_max_tracking_error_m",
                "solve_time_s", "deadline_misses"):
        assert key in s, key
    assert s["kind"] == "track" and s["complete"] is True and s["controller"] == "mpc"
    assert set(s["solve_time_s"]) == {"mean", "p95", "max"}
    # the errors in the summary are those of the CSV files, recomputed
    tr = read_csv(track_dir / "trajectory.csv")
    assert list(tr)[:12] == ["t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2", "U1", "U2"]
    e = np.hypot(tr["x"] - tr["x_ref"], tr["y"] - tr["y_ref"])
    assert s["rms_tracking_error_m"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
    assert s["max_tracking_error_m"] == pytest.approx(e.max(), rel=1e-12)
    assert s["final_error_m"] == pytest.approx(e[-1], rel=1e-12)
    ol = read_csv(track_dir / "open_loop.csv")
    eo = np.hypot(ol["x"] - ol["x_ref"], ol["y"] - ol["y_ref"])
    assert s["open_loop_rms_tracking_error_m"] == pytest.approx(np.sqrt(np.mean(eo**2)), rel=1e-12)
    # x_ref, y_ref are the target at the plan's timing: the same in both files
    assert np.array_equal(tr["x_ref"], ol["x_ref"]) and np.array_equal(tr["t"], ol["t"])
    header, rows = read_control(track_dir / "control.csv")
    assert header == ["t", "U1", "U2", "solve_time_s", "iterations", "status"]
    assert len(rows) == s["control_periods"] == 160
    st = np.array([float(r["solve_time_s"]) for r in rows])
    assert s["solve_time_s"]["max"] == pytest.approx(st.max(), rel=1e-12)
    assert s["deadline_misses"] == int(np.sum(st > 0.05))
    rc = read_csv(track_dir / "reactions.csv")
    assert len(rc["t"]) == len(tr["t"])
    plan = json.loads((track_dir / "plan" / "summary.json").read_text())
    assert plan["success"] and plan["planned_for"].startswith("the nominal robot")


@pytest.mark.slow
def test_same_seed_same_bytes(track_dir, noisy_problem, tmp_path):
    """With state noise on, the same seed gives byte-identical trajectory.csv (and the same
    control voltages); another seed does not."""
    again = tmp_path / "again"
    assert main(["track", str(noisy_problem), "--out", str(again), "--quiet", "--no-plots"]) == 0
    assert (again / "trajectory.csv").read_bytes() == (track_dir / "trajectory.csv").read_bytes()
    a, b = read_control(again / "control.csv")[1], read_control(track_dir / "control.csv")[1]
    assert [(r["t"], r["U1"], r["U2"], r["status"]) for r in a] == [(r["t"], r["U1"], r["U2"], r["status"]) for r in b]
    other = tmp_path / "other"
    assert main(["track", str(noisy_problem), "--out", str(other), "--quiet", "--no-plots", "--seed", "4"]) == 0
    assert (other / "trajectory.csv").read_bytes() != (track_dir / "trajectory.csv").read_bytes()


@pytest.mark.slow
def test_plan_from_a_folder_gives_the_same_run(track_dir, noisy_problem, tmp_path):
    """`--plan DIR` reads the plan that `track` (or `optimize`) wrote: its knots are stored
    exactly, so the run is the same to the byte."""
    out = tmp_path / "replanned"
    assert main(["track", str(noisy_problem), "--plan", str(track_dir / "plan"), "--out", str(out),
                 "--quiet", "--no-plots"]) == 0
    assert (out / "trajectory.csv").read_bytes() == (track_dir / "trajectory.csv").read_bytes()
    assert not (out / "plan").exists()
    s = json.loads((out / "summary.json").read_text())
    assert s["plan"]["source"] == str(track_dir / "plan")


@pytest.mark.slow
def test_report_and_animate_on_a_track_folder(track_dir):
    assert main(["report", str(track_dir), "--quiet"]) == 0
    md = (track_dir / "report.md").read_text()
    s = json.loads((track_dir / "summary.json").read_text())
    assert "## Closed-loop tracking" in md
    assert f"| rms tracking error | {1e3 * s['rms_tracking_error_m']:.4g} | " \
           f"{1e3 * s['open_loop_rms_tracking_error_m']:.4g} | mm |" in md
    assert "tracking_path.png" in md and "solve_times.png" in md
    html = (track_dir / "report.html").read_text()
    assert 'id="tracking"' in html and "data:image/png;base64," in html
    assert main(["animate", str(track_dir), "--max-frames", "4", "--quiet"]) == 0
    assert (track_dir / "animation.gif").stat().st_size > 0


# ---- bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "edit, fragments",
    [
        (lambda d: d["control"].update(period=0.0005), ("control.period", "at least simulation.dt = 0.001")),
        (lambda d: d["control"].update(period=0.0525), ("control.period", "whole multiple of simulation.dt")),
        (lambda d: d["control"].update(horizon=0.02), ("control.horizon", "at least one control period")),
        (lambda d: d["control"].update(kind="pid"), ("control.kind", "one of: mpc, lqr, open_loop", "'pid'")),
        (lambda d: d.pop("target") and d.pop("optimize"), ("target", "missing required key", "'control'")),
        (lambda d: d["control"].update(solver="newton"), ("control.solver", "one of: rti, sqp, ipopt")),
        (lambda d: d["control"].update(delay=-0.01), ("control.delay", "non-negative")),
        (lambda d: d["control"].update(delay=5.0), ("control.delay", "at most the horizon")),
        (lambda d: d["control"].update(intervals=0), ("control.intervals", "an integer in [1, 1000]")),
        (lambda d: d["control"].update(noise={"z": 0.1}), ("control.noise.z", "unknown key")),
        (lambda d: d["control"].update(noise={"x": -1.0}), ("control.noise.x", "non-negative")),
        (lambda d: d["control"].update(wieghts={}), ("control.wieghts", "unknown key")),
        (lambda d: d["control"].update(kind="lqr", weights={"effort": 0.0}),
         ("control.weights.effort", "positive effort weight for an LQR")),
        (lambda d: d["control"].update(max_failures=0), ("control.max_failures", "an integer")),
    ],
)
def test_bad_control_section_exit_2_one_line(tmp_path, capsys, edit, fragments):
    path = write_problem(tmp_path, edit)
    assert main(["track", str(path), "--out", str(tmp_path / "out")]) == 2
    lines = stderr_lines(capsys.readouterr().err)
    assert len(lines) == 1, lines
    assert str(path) in lines[0] and "Traceback" not in lines[0]
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    assert not (tmp_path / "out" / "trajectory.csv").exists()


def test_simulation_duration_is_needed_without_a_control_section(tmp_path, capsys):
    def edit(d):
        d.pop("control")
        d.pop("disturbances")
        d["voltages"] = [{"t": 0.0, "U1": 1.0, "U2": 1.0}]
    path = write_problem(tmp_path, edit)
    assert main(["validate", str(path)]) == 2
    assert "simulation.duration: missing required key" in capsys.readouterr().err


@pytest.mark.slow
def test_bad_plan_folder_and_arguments(tmp_path, capsys, track_dir, noisy_problem):
    other = write_problem(tmp_path, lambda d: d["initial"].update(x=0.5), "shifted.yaml")
    assert main(["track", str(other), "--plan", str(track_dir / "plan"), "--out", str(tmp_path / "o")]) == 2
    line = stderr_lines(capsys.readouterr().err)
    assert len(line) == 1 and "initial.x" in line[0] and "trajectory.csv" in line[0]
    assert main(["track", str(noisy_problem), "--plan", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]) == 2
    assert len(stderr_lines(capsys.readouterr().err)) == 1
    assert main(["track", str(noisy_problem), "--workers", "2"]) == 2
    assert "--runs" in capsys.readouterr().err
    blocked = tmp_path / "file"
    blocked.write_text("x")
    assert main(["track", str(noisy_problem), "--out", str(blocked)]) == 2
    assert "expected a folder" in capsys.readouterr().err
    assert main(["track", "figure_eight", "--runs", "0"]) == 2


@pytest.mark.slow
def test_track_without_disturbances_or_control_section(tmp_path):
    """A target problem without control and disturbances is tracked with the defaults: the
    closed loop then stays within the plan's replay deviation, as the nominal case must."""
    def edit(d):
        for key in ("control", "disturbances", "simulation"):
            d.pop(key)
    path = write_problem(tmp_path, edit)
    out = tmp_path / "nominal"
    assert main(["track", str(path), "--out", str(out), "--quiet", "--no-plots", "--controller", "lqr"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["controller"] == "lqr" and s["planned_for"] == "the nominal robot"
    assert s["max_tracking_error_m"] <= s["plan"]["max_tracking_error_m"] + s["plan"]["replay_max_deviation_m"]


# ---- optimize on a track problem --------------------------------------------------------------


@pytest.mark.slow
def test_optimize_plans_a_track_problem_for_the_nominal_robot(tmp_path, capsys):
    """`optimize` of a track problem says in one line that it plans for the nominal robot,
    writes it into summary.json, and gives the voltages of the same problem without the
    disturbances to the bit."""
    path = resolve_problem("track_rough")
    out = tmp_path / "plan"
    assert main(["optimize", str(path), "--out", str(out), "--no-plots", "--intervals", "20"]) == 0
    err = stderr_lines(capsys.readouterr().err)
    assert len(err) == 1 and "nominal robot" in err[0] and "disturbances" in err[0]
    s = json.loads((out / "summary.json").read_text())
    assert s["planned_for"] == "the nominal robot (without disturbances)"
    data = yaml.safe_load(Path(path).read_text())
    for key in ("disturbances", "control", "simulation", "seed"):
        data.pop(key)
    plain = tmp_path / "plain.yaml"
    plain.write_text(yaml.safe_dump(data))
    assert main(["optimize", str(plain), "--out", str(tmp_path / "plain"), "--no-plots", "--intervals", "20",
                 "--quiet"]) == 0
    assert (out / "voltages.csv").read_bytes() == (tmp_path / "plain" / "voltages.csv").read_bytes()
    assert "planned_for" not in json.loads((tmp_path / "plain" / "summary.json").read_text())


def test_the_shipped_track_problem_loads_with_its_sections():
    p = load_problem("track_rough")
    assert p.control is not None and p.disturbances is not None and p.target is not None
    assert p.simulation.duration is None and p.voltages is None
    assert nominal_problem(p).disturbances is None
    assert main(["validate", "track_rough"]) == 0


# ---- the ensemble of the shipped problem ------------------------------------------------------


@pytest.fixture(scope="module")
def ensemble(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ens") / "track_rough"
    assert main(["track", "track_rough", "--runs", "2", "--workers", "2", "--seed", "9", "--out", str(out),
                 "--quiet"]) == 0
    return out


@pytest.mark.slow
def test_ensemble_of_track_rough(ensemble, tmp_path):
    """runs.csv has a row per realisation with closed- and open-loop errors; run k is the
    single run of the realisation seed (S, k), whatever the number of workers."""
    with open(ensemble / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["run"]) for r in rows] == [0, 1]
    assert [int(r["seed"]) for r in rows] == [realisation_seed(9, 0), realisation_seed(9, 1)]
    assert all(r["success"] == "1" and r["status"] == "completed" for r in rows)
    for r in rows:
        assert float(r["rms_m"]) * 4 <= float(r["open_loop_rms_m"])
        assert float(r["rms_m"]) <= 0.03
    info = json.loads((ensemble / "ensemble.json").read_text())
    assert info["runs"] == 2 and info["complete"] is True and info["kind"] == "track_ensemble"
    d = info["distributions"]["rms_m"]
    assert d["max"] == pytest.approx(max(float(r["rms_m"]) for r in rows), rel=1e-12)
    assert (ensemble / "ensemble_errors.png").stat().st_size > 0
    # run 1 alone, as a single run of its seed, in this process
    single = tmp_path / "single"
    assert main(["track", "track_rough", "--seed", str(realisation_seed(9, 1)), "--out", str(single),
                 "--quiet", "--no-plots", "--plan", str(ensemble / "plan")]) == 0
    s = json.loads((single / "summary.json").read_text())
    # the ensemble's row and the single run compute the errors by two code paths
    assert_same_quantity(s["rms_tracking_error_m"], float(rows[1]["rms_m"]), err_msg="rms_m")
    assert_same_quantity(s["open_loop_max_tracking_error_m"], float(rows[1]["open_loop_max_m"]),
                         err_msg="open_loop_max_m")
    # and both against the errors recomputed from the single run's tables
    tr, ol = read_csv(single / "trajectory.csv"), read_csv(single / "open_loop.csv")
    e = np.hypot(tr["x"] - tr["x_ref"], tr["y"] - tr["y_ref"])
    eo = np.hypot(ol["x"] - ol["x_ref"], ol["y"] - ol["y_ref"])
    assert float(rows[1]["rms_m"]) == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
    assert float(rows[1]["open_loop_max_m"]) == pytest.approx(eo.max(), rel=1e-12)


# ---- stopping on a signal ---------------------------------------------------------------------


def _term_when(proc: subprocess.Popen, ready, deadline_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while not ready():
        if proc.poll() is not None or time.monotonic() - t0 > deadline_s:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)


def _writing(out: Path) -> Path:
    """The folder a command is writing its result in: hidden, beside ``out``, until the
    result is put in place."""
    return next(iter(sorted(out.parent.glob(f".{out.name}.partial-*"))), out)


def _streaming(out: Path) -> bool:
    """True once the closed loop's temporary trajectory file holds rows."""
    for p in _writing(out).glob(".trajectory.csv*"):
        try:
            if p.stat().st_size > 0:
                return True
        except OSError:  # renamed meanwhile: the run is over
            return True
    return False


@pytest.mark.slow
@pytest.mark.parametrize("runs", [None, 3])
def test_sigterm_stops_cleanly(tmp_path, runs):
    """SIGTERM once the closed loop (or the ensemble) is under way: what is finished is
    written, marked incomplete, the workers are joined, exit code 130."""
    out = tmp_path / "stopped"
    args = [sys.executable, "-m", "gaussopt", "track", "track_rough", "--out", str(out), "--no-plots", "--quiet"]
    if runs:
        args += ["--runs", str(runs), "--workers", "2", "--controller", "lqr"]
    proc = subprocess.Popen(args, env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if runs:
        _term_when(proc, lambda: (_writing(out) / "plan" / "summary.json").is_file())
    else:  # once the closed loop has streamed its first block of rows
        _term_when(proc, lambda: _streaming(out))
    _, err = proc.communicate(timeout=SUBPROCESS_TIMEOUT_S)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert len(stderr_lines(err)) == 1 and "interrupted" in err
    if runs:
        info = json.loads((out / "ensemble.json").read_text())
        assert info["complete"] is False
        with open(out / "runs.csv") as fh:
            assert fh.readline().startswith("run,seed,success,status")
    else:
        s = json.loads((out / "summary.json").read_text())
        assert s["complete"] is False and s["status"] == "interrupted"
        tr = read_csv(out / "trajectory.csv")
        assert 0 < tr["t"][-1] < 20.0
        assert s["t_end"] == tr["t"][-1]
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]


@pytest.mark.slow
def test_a_finished_track_ensemble_leaves_no_process(tmp_path):
    """When ``track --runs N --workers 2`` has exited, nothing of it is left in its process
    group (zombies included): its workers and multiprocessing's resource tracker are reaped
    by the command itself, and nothing says a semaphore leaked."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "gaussopt", "track", "track_rough", "--runs", "2", "--workers", "2",
         "--controller", "lqr", "--out", str(tmp_path / "out"), "--no-plots", "--quiet"],
        env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert err.strip() == "", err
    group = process_group(proc.pid)
    assert group == []
