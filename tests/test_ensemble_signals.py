"""Ensembles stopped by a signal, as a user does it: the real command in a subprocess.

Ctrl-C (SIGINT to the whole process group, as a terminal sends it) and SIGTERM (to the
command alone, as ``kill`` sends it) must both stop the ensemble cleanly: the finished runs
are written (``runs.csv``, the bands of those runs), ``ensemble.json`` says
``"complete": false``, no traceback is printed, the exit code is 130, and no process the
command started (its workers, multiprocessing's resource tracker) outlives it. Killing the
command outright (SIGKILL, which it cannot handle) must not leave workers behind either.

The runs are the shipped rough_road problem stretched to 20 s, so that an ensemble of 200
takes several seconds and the signal lands in the middle of it.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from gaussopt.problem import resolve_problem
from gaussopt.simulation import ensemble as ens
from gaussopt.simulation import ensemble_result as ens_result
from gaussopt.simulation import jobs
from gaussopt.simulation import realisation as rel
from gaussopt.simulation import reduction as red

from helpers import alive, descendants, process_group, subprocess_env

pytestmark = pytest.mark.slow  # ensembles in child processes, stopped by real signals

RUNS = 200
SEED = 3


@pytest.fixture(scope="module")
def long_problem(tmp_path_factory) -> Path:
    data = yaml.safe_load(resolve_problem("rough_road").read_text())
    data["name"] = "rough_long"
    data["simulation"]["duration"] = 20.0
    path = tmp_path_factory.mktemp("signals") / "rough_long.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def start(problem: Path, out: Path, workers: int) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "gaussopt", "simulate", str(problem), "--runs", str(RUNS), "--seed", str(SEED),
         "--workers", str(workers), "--out", str(out)],
        env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )


def wait_for_progress(proc: subprocess.Popen) -> list[str]:
    """stderr lines up to the progress line of the first tenth of the runs done (a line
    also comes every few seconds before that, on a loaded machine with fewer runs)."""
    lines = []
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        if f"/{RUNS} runs (" in line and int(line.split("/", 1)[0]) >= RUNS // 10:
            return lines
    proc.kill()
    raise AssertionError(f"no progress line: {lines}")


def read_runs(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


@pytest.mark.parametrize("workers,how", [(2, "ctrl-c"), (2, "sigterm"), (1, "ctrl-c"), (1, "sigterm")])
def test_a_signal_keeps_the_finished_runs_and_leaves_no_process(long_problem, tmp_path, workers, how):
    out = tmp_path / "out"
    proc = start(long_problem, out, workers)
    before = wait_for_progress(proc)
    children = descendants(proc.pid)
    if workers > 1:
        assert len(children) >= workers  # the workers (and multiprocessing's resource tracker)
    if how == "ctrl-c":
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal does: the whole group
    else:
        proc.send_signal(signal.SIGTERM)  # what kill does: the command alone
    _, rest = proc.communicate(timeout=120)
    err = "".join(before) + rest
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    messages = [line for line in err.splitlines() if line.startswith("gaussopt:")]
    assert len(messages) == 1 and "interrupted after" in messages[0], err
    assert [line for line in err.splitlines() if line.strip() and not line.startswith(("gaussopt:", "  "))] == []
    # no process of the command outlives it
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(alive(p) for p in children):
        time.sleep(0.1)
    assert not [p for p in children if alive(p)]

    info = json.loads((out / "ensemble.json").read_text())
    assert info["complete"] is False and info["status"] == "interrupted"
    assert info["requested_runs"] == RUNS and RUNS // 10 <= info["runs"] < RUNS
    header, rows = read_runs(out / "runs.csv")
    assert len(rows) == info["runs"]
    index = [int(r[0]) for r in rows]
    assert index == sorted(set(index))
    bands = np.genfromtxt(out / "ensemble.csv", delimiter=",", names=True)
    assert np.isfinite(bands["V_p50"]).all() and len(bands) == len(red.band_times(20.0, 1e-3))
    assert (out / "ensemble_bands.png").exists()
    # the finished runs are whole and right: the first two, recomputed here
    pf = rel.ProblemFile.read(long_problem)
    for r in rows[:2]:
        k = int(r[0])
        job = rel.RunJob(pf, k, jobs.realisation_seed(SEED, k), red.band_times(20.0, 1e-3))
        ref = rel.run_realisation(job)
        row = dict(zip(header, r))
        assert int(row["seed"]) == job.seed and row["status"] == "completed"
        assert [float(row[f"{q}_peak"]) for q in rel.PEAK_QUANTITIES] == [ref.peaks[q] for q in rel.PEAK_QUANTITIES]
        assert float(row["V_final"]) == ref.final["V"]


def test_killing_the_command_takes_its_workers_with_it(long_problem, tmp_path):
    """SIGKILL cannot be handled: the workers end by themselves (the parent-death signal),
    and so does multiprocessing's resource tracker."""
    proc = start(long_problem, tmp_path / "out", 2)
    wait_for_progress(proc)
    children = descendants(proc.pid)
    assert len(children) >= 2
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(alive(p) for p in children):
        time.sleep(0.1)
    assert not [p for p in children if alive(p)]


def worker_pids(pid: int) -> list[int]:
    """The ensemble's worker processes below ``pid`` (not multiprocessing's resource tracker)."""
    out = []
    for p in descendants(pid):
        try:
            cmd = Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue
        if b"spawn_main" in cmd and b"resource_tracker" not in cmd:
            out.append(p)
    return sorted(out)


def test_a_killed_worker_is_replaced_and_its_runs_run_again(long_problem, tmp_path):
    """SIGKILL to one worker (as the out-of-memory killer sends it): a new worker takes its
    place, the runs it held are run again, and the ensemble is the one of a single process,
    byte for byte."""
    runs = 40
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gaussopt", "simulate", str(long_problem), "--runs", str(runs), "--seed", str(SEED),
         "--workers", "2", "--out", str(out), "--no-plots"],
        env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    while True:
        line = proc.stderr.readline()
        assert line, "the ensemble ended before a tenth of it was done"
        if f"/{runs} runs (" in line:
            break
    victims = worker_pids(proc.pid)
    assert len(victims) == 2
    os.kill(victims[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    assert not alive(victims[0])
    info = json.loads((out / "ensemble.json").read_text())
    assert info["complete"] and info["succeeded"] == runs
    ref = ens.run_ensemble(long_problem, runs, seed=SEED, workers=1)
    ens_result.write_outputs(ref, tmp_path / "ref", plots=False)
    assert (out / "ensemble.csv").read_bytes() == (tmp_path / "ref" / "ensemble.csv").read_bytes()
    strip = lambda p: [r.rsplit(",", 1)[0] for r in p.read_text().splitlines()]  # noqa: E731 - no wall times
    assert strip(out / "runs.csv") == strip(tmp_path / "ref" / "runs.csv")


def test_workers_that_keep_dying_stop_the_ensemble(long_problem, tmp_path):
    """A script that starts an ensemble without the ``if __name__ == "__main__"`` guard: each
    worker dies as it starts (multiprocessing's bootstrapping check). The ensemble must give
    up, not start workers forever."""
    script = tmp_path / "unguarded.py"
    script.write_text(
        "from gaussopt.simulation import ensemble as ens\n"
        f"r = ens.run_ensemble({str(long_problem)!r}, 10, workers=2)\n"
        "print('STATUS', r.status, r.message)\n"
        "print('LOST', all(o.status == 'error' and 'died twice' in o.message for o in r.runs))\n"
    )
    proc = subprocess.run([sys.executable, str(script)], env=subprocess_env(), capture_output=True, text=True, timeout=240)
    assert "STATUS workers_failed the worker processes keep dying (exit code 1)" in proc.stdout, proc.stdout
    assert "LOST True" in proc.stdout


def test_a_finished_ensemble_leaves_no_process_not_even_a_zombie(tmp_path):
    """When ``simulate --runs N --workers 2`` has exited, nothing of it is left in its
    process group: its workers, its figure processes and multiprocessing's resource
    tracker (which would outlive it for a moment and wait to be reaped by init) are all
    reaped by the command itself."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "gaussopt", "simulate", "rough_road", "--runs", "6", "--seed", str(SEED),
         "--workers", "2", "--out", str(tmp_path / "out"), "--quiet"],
        env=subprocess_env(MPLBACKEND="Agg"), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert process_group(proc.pid) == []
    assert (tmp_path / "out" / "ensemble_peaks.png").is_file()
