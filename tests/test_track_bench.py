"""Smoke test of ``scripts/bench_track.py --quick``: it runs, prints its tables and writes
its JSON, whose numbers are those of the library. Not a timed test: no speed is asserted."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from helpers import ROOT, subprocess_env

pytestmark = pytest.mark.slow  # the tracking benchmark in a child process

SCRIPT = ROOT / "scripts" / "bench_track.py"
SUBPROCESS_TIMEOUT_S = 600
"""Only there so that a hang fails instead of blocking CI."""


def test_bench_track_quick(tmp_path):
    """On the tests' small circle problem (the shipped one runs in test_track_cli)."""
    import yaml
    from test_track import CIRCLE

    problem = tmp_path / "circle_rough.yaml"
    problem.write_text(yaml.safe_dump(CIRCLE), encoding="utf-8")
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--problem", str(problem), "--sections", "controllers,breakdown",
         "--json", str(out)],
        cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT_S,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "## Controllers" in proc.stdout and "## One RTI period" in proc.stdout
    assert "Bars: MPC rms" in proc.stdout
    data = json.loads(out.read_text())
    rows = data["controllers"]
    mpc = rows["MPC (rti)"]
    lqr = rows["LQR (time-varying, about the plan)"]
    opened = rows["open loop (the plan's voltages)"]
    # the bars of the issue, as the bench measured them on this problem
    assert mpc["rms_m"] <= 0.03 and 4 * mpc["rms_m"] <= opened["rms_m"] and 4 * lqr["rms_m"] <= opened["rms_m"]
    assert all(v["status"] == "completed" for v in rows.values())
    parts = data["breakdown"]
    assert set(parts) >= {"shifted guess", "KKT system (SX, evaluated)", "whole step (MPC.step)"}
    assert all(p["best_s"] > 0 for p in parts.values())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__]))
