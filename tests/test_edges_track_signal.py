"""``gaussopt track --runs`` stopped by Ctrl-C (SIGINT to the whole process group) while its
workers set up or run, the real command in a subprocess: it ends with exit 130 within a
bounded time (the pool's drain deadline, however long a worker's C compile or run takes),
writes ``ensemble.json`` marked incomplete, prints no traceback and leaves no process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from helpers import alive, descendants, subprocess_env

pytestmark = pytest.mark.slow  # track ensembles in child processes, stopped by real signals


@pytest.mark.parametrize("delay", [3.0, 4.2, 6.0])
def test_ctrl_c_stops_track_runs_without_a_hang(tmp_path, delay):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gaussopt", "track", "track_rough", "--runs", "6", "--workers", "2", "--seed", "3",
         "--out", str(out)],
        env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    time.sleep(delay)
    children = descendants(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)
    t_sig = time.monotonic()
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise AssertionError(f"track --runs hung after Ctrl-C at {delay} s") from None
    waited = time.monotonic() - t_sig
    if proc.returncode == 0:  # the ensemble was over before the signal
        return
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    assert waited < 30.0, waited
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(alive(p) for p in children):
        time.sleep(0.1)
    assert not [p for p in children if alive(p)]
    if (out / "ensemble.json").exists():  # absent only when the signal came before the runs
        assert json.loads((out / "ensemble.json").read_text())["complete"] is False
