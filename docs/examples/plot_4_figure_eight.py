"""
Voltages for a figure eight
===========================

``figure_eight`` asks for the motor voltages U1(t), U2(t) that make the robot follow a
figure eight (amplitude 2 m, 20 s). :func:`gaussopt.optimize` transcribes the problem by
direct collocation on the model's own graph (the step QP's KKT dynamics at every
collocation point), solves the NLP with IPOPT, and replays the voltages in the exact
simulator.
"""

# %%
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

import gaussopt

plan = gaussopt.optimize("figure_eight")
summary = plan.summary()
print(plan.success, plan.status, summary["iterations"], "iterations")
print(f"replay in the simulator: within {1e3 * summary['replay_max_deviation_m']:.2f} mm")

# %%
# The path against the target
# ---------------------------
# ``columns()`` holds ``trajectory.csv``'s columns on the collocation grid, with the
# target ``x_ref``, ``y_ref``.
grid = plan.columns()
fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
ax.plot(grid["x_ref"], grid["y_ref"], "k--", lw=1, label="target")
ax.plot(grid["x"], grid["y"], label="optimised (collocation)")
ax.set(xlabel="x [m]", ylabel="y [m]", aspect="equal")
ax.legend()

# %%
# The voltages
# ------------
# Piecewise linear between the knots (``voltage_hold: linear``): a held voltage would
# start a current transient at every knot that the collocation cannot represent.
fig, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
ax.plot(grid["t"], grid["U1"], label="U1")
ax.plot(grid["t"], grid["U2"], label="U2")
ax.set(xlabel="t [s]", ylabel="[V]")
ax.legend()

# %%
# ``save`` writes the folder that ``gaussopt optimize figure_eight --out DIR`` writes.
out = Path(tempfile.mkdtemp(prefix="gaussopt-")) / "figure_eight"
print([f.name for f in plan.save(out, plots=False)])

# %%
# The same problem as a command
# -----------------------------
# ``gaussopt optimize`` solves and writes the same folder. ``--warm-start`` starts IPOPT
# from a previous folder's solution: the way to refine a plan, or to try again from the
# last iterate of an interrupted or failed solve.
subprocess.run([sys.executable, "-m", "gaussopt", "optimize", "figure_eight", "--warm-start",
                str(out), "--out", str(out.parent / "warm"), "--no-plots", "--quiet"], check=True)
warm = json.loads((out.parent / "warm" / "summary.json").read_text())
print(warm["status"], warm["iterations"], "iterations")
