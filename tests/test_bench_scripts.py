"""Smoke test of the benchmark script: ``scripts/bench_step.py --quick`` runs with
tiny sizes, prints its tables and writes its JSON. Not a timed test: no speed is asserted.
MuJoCo is an optional extra (``.[bench]``); without it the MuJoCo rows are skipped and the
script must still run."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import pytest

from helpers import ROOT, subprocess_env

SCRIPT = ROOT / "scripts" / "bench_step.py"
HAS_MUJOCO = importlib.util.find_spec("mujoco") is not None
SUBPROCESS_TIMEOUT_S = 600
"""Generous cap (a cold compile cache adds a few C compiles of a few seconds each); only there
so that a hang fails instead of blocking CI."""

pytestmark = [
    pytest.mark.slow,  # the benchmark script in a child process
    pytest.mark.skipif(importlib.util.find_spec("scipy") is None, reason="needs scipy (.[test])"),
]


def _run(args, tmp_path):
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", *args], cwd=tmp_path, env=subprocess_env(),
        capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT_S,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


def test_bench_quick_prints_tables_and_json(tmp_path):
    out_json = tmp_path / "bench.json"
    args = ["--sections", "step,accuracy,optimizer,ensemble", "--json", str(out_json)]
    if not HAS_MUJOCO:
        args.append("--no-mujoco")
    text = _run(args, tmp_path)
    assert "## Step rate" in text
    assert "gaussopt Simulator.run" in text
    assert "eq. 14 solve_ivp LSODA" in text and "eq. 14 solve_ivp RK45" in text
    assert "(floor)" in text
    assert "## Accuracy" in text
    assert "## Optimiser scaling" in text
    assert "## Ensembles" in text
    if HAS_MUJOCO:
        assert "MuJoCo RK4 rollout" in text and "MuJoCo Euler mj_step loop" in text
    else:
        assert "not installed" in text or "skipped" in text
    data = json.loads(out_json.read_text())
    rows = data["step"]["rows"]
    base = [r for r in rows if r["method"] == "gaussopt Simulator.run"]
    assert base and all(r["ratio_to_gaussopt"] == pytest.approx(1.0) for r in base)
    assert all(r["steps_per_s"] is None or r["steps_per_s"] > 0 for r in rows)
    acc = {r["method"]: r for r in data["accuracy"]["rows"]}
    # gaussopt and the floor are RK4 at 1 ms of the same equations: far below MuJoCo's slip
    assert acc["gaussopt Simulator.run"]["dV"] < 1e-5
    assert acc["eq. 14 CasADi RK4 (floor)"]["dV"] < 1e-5


def test_bench_quick_startup_and_profile(tmp_path):
    text = _run(["--sections", "profile,startup", "--no-mujoco", "--repeats", "1"], tmp_path)
    assert "## Where Simulator.run spends its time" in text
    assert "## Per-step cost of the compiled step" in text
    assert "## Start-up" in text and "simulate, warm cache" in text
    assert "graph build (build_model)" in text


def test_bench_quick_floor_prints_the_ratio_it_measures(tmp_path):
    """The step against the closed-form floor: the bare step (no row vector) and the loop
    with the row, instructions and timed calls, and the target line states the table's own
    median ratio."""
    import re

    out_json = tmp_path / "bench.json"
    text = _run(["--sections", "floor", "--no-mujoco", "--json", str(out_json)], tmp_path)
    assert "## The step against the closed-form floor" in text
    rec = {r["function"]: r for r in json.loads(out_json.read_text())["floor"]["step_vs_floor"]}
    floor = rec["eq. 14 RK4 closed form (floor)"]
    bare = rec["library step, no row (loop_step without the row)"]
    full = rec["library loop_step with the row vector"]
    assert floor["median_x_floor"] == pytest.approx(1.0) and floor["best_x_floor"] == pytest.approx(1.0)
    assert bare["instructions"] < full["instructions"]
    assert bare["instructions_x_floor"] == pytest.approx(bare["instructions"] / floor["instructions"])
    assert bare["best_x_floor"] == pytest.approx(bare["best_us"] / floor["best_us"])
    line = re.search(r"target: the step \(no row\) <= 2x the floor: time ([\d.]+)x best, ([\d.]+)x median; "
                     r"instructions ([\d.]+)x", text)
    assert line, text[-2000:]
    assert float(line.group(2)) == pytest.approx(bare["median_x_floor"], abs=0.006)
    assert float(line.group(3)) == pytest.approx(bare["instructions_x_floor"], abs=0.006)


def test_bench_step_variants_quick(tmp_path):
    """scripts/bench_step_variants.py --quick: every formulation's row, the library's own
    states equal, the other null-space variants' to rounding."""
    import re

    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_step_variants.py"), "--quick"],
                          cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True,
                          timeout=SUBPROCESS_TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    rows = {}
    for line in proc.stdout.splitlines():
        m = re.match(r"^\s*(\S.*?)\s{2,}(\d+)\s+[\d.]+x\s.*\s(\S+)$", line)
        if m:
            rows[m.group(1).strip()] = (int(m.group(2)), m.group(3))
    assert "eq. 14 RK4 closed form (floor)" in rows
    world, platform = rows["world frame, H and g by AD of eq. 5"], rows["platform frame, H and g written out"]
    lib = rows["library: platform frame, H, g written out, shared 2x2 inverse"]
    assert lib[1] == "0.0e+00" and platform[0] < world[0]
    for label in ("world frame, H and g written out", "platform frame, H and g by AD of eq. 5",
                  "platform frame, H and g written out", "  library without the energies (dE = 0)"):
        assert float(rows[label.strip()][1]) < 1e-12, label
    hoisted = rows["library with the constants' own subexpressions once per c"]
    assert hoisted[1] == "0.0e+00" and hoisted[0] < lib[0]  # the same bits, fewer operations per step
    for label in ("simulator's loop with the row vector", "simulator's lean loop (peaks)"):
        assert rows[label][1] == "0.0e+00", label
