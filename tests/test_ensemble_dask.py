"""Ensembles on a real Dask cluster: ``dask scheduler`` and ``dask worker`` processes started
here on 127.0.0.1 (free ports), as the README tells a user to start them.

- the cluster gives the numbers of the in-process ensemble, bit for bit;
- a worker killed in the middle of the ensemble costs nothing: the scheduler runs its
  tasks elsewhere and the numbers are the same;
- when the last worker is lost, the command does not hang: after ``--worker-timeout`` it
  stops with one line, keeps the finished runs (``"complete": false``) and exits 3.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from gaussopt.cli import main
from gaussopt.problem import resolve_problem
from gaussopt.runtime import tasks
from gaussopt.simulation import ensemble as ens
from gaussopt.simulation import ensemble_result as ens_result

from helpers import subprocess_env

pytestmark = pytest.mark.slow  # a Dask cluster of child processes

distributed = pytest.importorskip("distributed")

SEED = 5
RUNS = 24


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """A scheduler and ``n`` single-threaded workers (no nanny: killing a worker's process
    kills the worker), each a ``python -m dask ...`` subprocess."""

    def __init__(self, workers: int, log: Path):
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.log = log
        self.scheduler = self._spawn("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                                   "--no-dashboard"])
        self.workers = [self.add_worker(k) for k in range(workers)]
        self.wait_for(workers)

    def _spawn(self, name: str, args: list[str]) -> subprocess.Popen:
        fh = open(self.log / f"{name}.log", "w")
        return subprocess.Popen([sys.executable, "-m", "dask", *args], env=subprocess_env(), stdout=fh, stderr=fh,
                                start_new_session=True)

    def add_worker(self, k: int) -> subprocess.Popen:
        return self._spawn(f"worker{k}", ["worker", self.address, "--nthreads", "1", "--no-nanny",
                                          "--no-dashboard", "--name", f"w{k}"])

    def wait_for(self, n: int, timeout: float = 120) -> None:
        with distributed.Client(self.address, timeout="60s") as client:
            deadline = time.monotonic() + timeout
            while len(client.nthreads()) != n:
                if time.monotonic() > deadline:
                    raise AssertionError(f"the cluster has {len(client.nthreads())} workers, not {n}")
                time.sleep(0.2)

    def kill_worker(self, k: int) -> None:
        self.workers[k].send_signal(signal.SIGKILL)
        self.workers[k].wait(30)

    def close(self) -> None:
        """Kill every process (a test cluster holds nothing worth a graceful close)."""
        for p in [*self.workers, self.scheduler]:
            if p.poll() is None:
                p.kill()
        for p in [*self.workers, self.scheduler]:
            p.wait()


@pytest.fixture
def cluster_of(tmp_path):
    made = []

    def make(workers: int) -> Cluster:
        c = Cluster(workers, tmp_path)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()


@pytest.fixture(scope="module")
def problem_file(tmp_path_factory) -> Path:
    """rough_road cut to 1 s over 3 m of road with bumps from the start (as in
    tests/test_ensemble.py)."""
    data = yaml.safe_load(resolve_problem("rough_road").read_text())
    data["name"] = "rough_short"
    data["simulation"]["duration"] = 1.0
    data["disturbances"]["road"].update(length=3.0, start=0.05, spacing={"mean": 0.25, "std": 0.08})
    path = tmp_path_factory.mktemp("dask") / "rough_short.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def reference(problem_file, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reference")
    assert main(["simulate", str(problem_file), "--runs", str(RUNS), "--seed", str(SEED), "--workers", "1",
                 "--out", str(out), "--quiet", "--no-plots"]) == 0
    return out


def seeded(folder: Path) -> tuple[bytes, list[str]]:
    """ensemble.csv, and runs.csv without its wall-time column."""
    rows = (folder / "runs.csv").read_text().splitlines()
    assert rows[0].endswith(",wall_time_s")
    return (folder / "ensemble.csv").read_bytes(), [r.rsplit(",", 1)[0] for r in rows]


def test_a_real_cluster_gives_the_same_numbers(cluster_of, problem_file, reference, tmp_path):
    cluster = cluster_of(2)
    out = tmp_path / "out"
    assert main(["simulate", str(problem_file), "--runs", str(RUNS), "--seed", str(SEED), "--scheduler",
                 cluster.address, "--out", str(out), "--quiet", "--no-plots"]) == 0
    assert seeded(out) == seeded(reference)
    info = json.loads((out / "ensemble.json").read_text())
    assert info["complete"] and info["workers"] == 2 and info["scheduler"] == cluster.address


def test_a_worker_killed_mid_ensemble_costs_nothing(cluster_of, problem_file, reference, tmp_path, monkeypatch):
    """Batches of one run, so that the killed worker has runs in flight; the scheduler runs
    them again on the other worker."""
    monkeypatch.setattr(tasks, "MAX_BATCH", 1)
    cluster = cluster_of(2)
    killed = []

    def progress(done, total):
        if done >= RUNS // 4 and not killed:
            cluster.kill_worker(0)
            killed.append(done)

    result = ens.run_ensemble(problem_file, RUNS, seed=SEED, scheduler=cluster.address, progress=progress)
    assert killed and killed[0] < RUNS and cluster.workers[0].poll() is not None
    failed = [(r.index, r.status, r.message) for r in result.runs if not r.success]
    assert result.complete and not failed and len(result.runs) == RUNS
    out = tmp_path / "out"
    ens_result.write_outputs(result, out, plots=False)
    assert seeded(out) == seeded(reference)


def test_losing_the_last_worker_stops_keeps_the_finished_runs_and_exits_3(cluster_of, problem_file, reference,
                                                                         tmp_path):
    """The command, in a subprocess, on a cluster of one worker, which is killed once the
    first tenth of the runs is done."""
    cluster = cluster_of(1)
    out = tmp_path / "out"
    runs = 400
    proc = subprocess.Popen(
        [sys.executable, "-m", "gaussopt", "simulate", str(problem_file), "--runs", str(runs), "--seed", str(SEED),
         "--scheduler", cluster.address, "--worker-timeout", "3", "--out", str(out), "--no-plots"],
        env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    lines = []
    while True:
        line = proc.stderr.readline()
        assert line, lines
        lines.append(line)
        if f"/{runs} runs (" in line:
            break
    cluster.kill_worker(0)
    t_kill = time.monotonic()
    _, rest = proc.communicate(timeout=120)
    waited = time.monotonic() - t_kill
    err = "".join(lines) + rest
    assert proc.returncode == 3, err
    assert "Traceback" not in err
    messages = [line for line in err.splitlines() if line.startswith("gaussopt:")]
    assert len(messages) == 1 and "no worker for 3 s" in messages[0], err
    assert waited >= 3.0  # it waited for a worker to come back first
    info = json.loads((out / "ensemble.json").read_text())
    assert info["complete"] is False and info["status"] == "no_workers"
    assert runs // 10 <= info["runs"] < runs
    rows = (out / "runs.csv").read_text().splitlines()
    assert len(rows) == info["runs"] + 1
    # the finished runs are those of the reference (which holds the first RUNS of them)
    ref = {r.split(",", 1)[0]: r for r in seeded(reference)[1][1:]}
    mine = [r.rsplit(",", 1)[0] for r in rows[1:]]
    shared = [r for r in mine if r.split(",", 1)[0] in ref]
    assert shared and all(ref[r.split(",", 1)[0]] == r for r in shared)


def test_a_cluster_without_workers_does_not_hang(cluster_of, problem_file, tmp_path, capsys):
    cluster = cluster_of(1)
    cluster.kill_worker(0)
    cluster.wait_for(0)
    out = tmp_path / "out"
    code = main(["simulate", str(problem_file), "--runs", "3", "--scheduler", cluster.address,
                 "--worker-timeout", "1", "--out", str(out), "--quiet"])
    assert code == 3
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("gaussopt:")]
    assert len(err) == 1 and "no worker" in err[0]
    info = json.loads((out / "ensemble.json").read_text())
    assert (info["complete"], info["status"], info["runs"], info["requested_runs"]) == (False, "no_workers", 0, 3)


def test_losing_the_scheduler_ends_in_one_line_exit_3_and_keeps_the_finished_runs(cluster_of, problem_file,
                                                                                  reference, tmp_path):
    """SIGKILL of the scheduler once runs have finished: one line, exit 3, every finished run
    in runs.csv (those the reference holds with its numbers), ensemble.json says so."""
    cluster = cluster_of(1)
    out = tmp_path / "out"
    runs = 400
    proc = subprocess.Popen(
        [sys.executable, "-m", "gaussopt", "simulate", str(problem_file), "--runs", str(runs), "--seed", str(SEED),
         "--scheduler", cluster.address, "--out", str(out), "--no-plots"],
        env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    lines = []
    while True:
        line = proc.stderr.readline()
        assert line, lines
        lines.append(line)
        if f"/{runs} runs (" in line:
            break
    cluster.scheduler.send_signal(signal.SIGKILL)
    cluster.scheduler.wait(30)
    _, rest = proc.communicate(timeout=120)
    err = "".join(lines) + rest
    assert proc.returncode == 3, err
    assert "Traceback" not in err
    messages = [line for line in err.splitlines() if line.startswith("gaussopt:")]
    assert len(messages) == 1 and "Dask scheduler" in messages[0], err
    info = json.loads((out / "ensemble.json").read_text())
    assert info["complete"] is False and info["status"] == "scheduler_lost"
    assert 1 <= info["runs"] < runs
    rows = (out / "runs.csv").read_text().splitlines()
    assert len(rows) == info["runs"] + 1
    ref = {r.split(",", 1)[0]: r for r in seeded(reference)[1][1:]}
    mine = [r.rsplit(",", 1)[0] for r in rows[1:]]
    shared = [r for r in mine if r.split(",", 1)[0] in ref]
    assert shared and all(ref[r.split(",", 1)[0]] == r for r in shared)
    assert not [r for r in rows[1:] if "cancelled" in r]  # runs in flight are not failures
