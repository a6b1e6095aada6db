"""Smoke test of ``scripts/bench_road.py --quick``: it runs with tiny sizes, prints its
tables and writes its JSON. Not a timed test: no speed is asserted, only that every run it
makes succeeds and that its ratios are taken against the flat run of the same turn."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from helpers import ROOT, subprocess_env

pytestmark = pytest.mark.slow  # the road benchmark in a child process

SUBPROCESS_TIMEOUT_S = 600
"""Generous cap (a cold compile cache adds a few C compiles); only so that a hang fails."""


def test_bench_road_quick(tmp_path):
    out_json = tmp_path / "road.json"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "bench_road.py"), "--quick", "--json", str(out_json)],
        cwd=tmp_path, env=subprocess_env(OMP_NUM_THREADS="1", MPLBACKEND="Agg"), capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT_S,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    text = proc.stdout
    assert "## Whole process" in text and "## Road generation" in text and "## 10x and 100x" in text
    data = json.loads(out_json.read_text())
    whole = data["whole"]["rows"]
    assert {r["road"] for r in whole} == {"flat", "bumps", "iso8608"} and all(r["ok"] for r in whole)
    assert [r["ratio_to_flat"] for r in whole if r["road"] == "flat"] == [pytest.approx(1.0)]
    assert all(r["rss_mb"] > 0 for r in whole)
    assert all(r["seconds"] > 0 and r["samples"] > 0 for r in data["generate"]["rows"])
    assert all(r["ok"] and r["code"] == 0 for r in data["scale"]["rows"])
