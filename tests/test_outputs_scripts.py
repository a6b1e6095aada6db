"""Smoke tests of the output benchmarks: ``scripts/bench_simulate.py --quick`` and
``scripts/soak.py`` with short runs print their tables (no speed is asserted: speed is
measured by the scripts, against baselines of the same run). MuJoCo is an optional extra;
without it the MuJoCo row is skipped and the script still runs."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import ROOT, subprocess_env

pytestmark = pytest.mark.slow  # the output benchmarks in child processes

HAS_MUJOCO = importlib.util.find_spec("mujoco") is not None
TIMEOUT_S = 900
"""Generous cap (a cold compile cache adds a few C compiles); a hang fails instead of
blocking CI."""


def _run(script: str, args: list[str], tmp_path: Path) -> str:
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / script), *args], cwd=tmp_path, env=subprocess_env(),
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


def test_bench_simulate_quick(tmp_path):
    out = tmp_path / "b.json"
    text = _run("bench_simulate.py", ["--quick", "--json", str(out)], tmp_path)
    assert "gaussopt simulate, CSV" in text and "gaussopt simulate, Parquet" in text
    assert "figures add" in text
    data = json.loads(out.read_text())
    rows = data["rows"]
    assert data["steps"] == 1000 and all(r["best_s"] > 0 for r in rows.values())
    if HAS_MUJOCO:
        mj = rows["MuJoCo rollout + np.savetxt (8 columns)"]
        assert abs(mj["x_mujoco_best"] - 1.0) < 1e-12
        assert "x MuJoCo's rate" in text
    # the Parquet run writes fewer bytes than the CSV run of the same rows
    assert rows["gaussopt simulate, Parquet"]["bytes"] < rows["gaussopt simulate, CSV"]["bytes"]


def test_soak_short(tmp_path):
    out = tmp_path / "s.json"
    text = _run("soak.py", ["--durations", "1", "--outputs", "csv", "csv-every10", "--json", str(out)], tmp_path)
    assert "bars (drift <= 1e-9, energy <= 1e-6): met" in text
    rows = json.loads(out.read_text())
    full, dec = rows
    assert full["rows"] == 1001 and dec["rows"] == 101
    assert dec["drift"] == full["drift"] and dec["energy_rel"] == full["energy_rel"]
    assert dec["bytes"] < full["bytes"] / 5
