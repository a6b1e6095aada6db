"""The Dask paths where there is no one to run the work, the real command in a subprocess
so that all of its stderr is seen (distributed's and asyncio's loggers included): a
``--scheduler`` address where nothing listens (exit 2, before the work, no folder left)
and a scheduler with no worker (exit 3 after ``--worker-timeout``, the ensemble marked
incomplete). Each is exactly one line on stderr."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from test_ensemble_dask import Cluster, free_port, problem_file  # noqa: F401 - the fixture

from helpers import subprocess_env

pytestmark = pytest.mark.slow
distributed = pytest.importorskip("distributed")


def _simulate(problem, out, address: str, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gaussopt", "simulate", str(problem), "--runs", "3",
                           "--scheduler", address, "--out", str(out), "--quiet", *extra],
                          env=subprocess_env(), capture_output=True, text=True, timeout=300)


def _one_line(res: subprocess.CompletedProcess) -> str:
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("gaussopt: "), res.stderr
    return lines[0]


def test_nothing_listening_is_one_line_exit_2_and_leaves_no_folder(problem_file, tmp_path):  # noqa: F811
    out = tmp_path / "deep" / "out"
    res = _simulate(problem_file, out, f"tcp://127.0.0.1:{free_port()}")
    assert res.returncode == 2, res.stderr
    assert "cannot connect to a Dask scheduler" in _one_line(res)
    assert list(tmp_path.iterdir()) == []


def test_a_scheduler_without_workers_is_one_line_and_exit_3(problem_file, tmp_path):  # noqa: F811
    cluster = Cluster(0, tmp_path)
    try:
        out = tmp_path / "out"
        res = _simulate(problem_file, out, cluster.address, "--worker-timeout", "1")
    finally:
        cluster.close()
    assert res.returncode == 3, res.stderr
    assert "no worker" in _one_line(res)
    info = json.loads((out / "ensemble.json").read_text())
    assert (info["complete"], info["status"], info["runs"]) == (False, "no_workers", 0)
