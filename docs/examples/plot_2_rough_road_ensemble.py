"""
A rough-road ensemble and its bands
===================================

``rough_road`` accelerates the robot over random bumps (the road of eq. 17 under a
spring-damper suspension). Each seed draws another road. An ensemble runs many seeded
realisations and reduces them to percentile bands and peak statistics: here 12 runs, so
that the example stays quick; ``--runs 1000`` is what a study would use.
"""

# %%
# One realisation
# ---------------
# :func:`gaussopt.simulation.make_simulator` builds the simulator of one realisation of a
# problem's disturbances; :func:`gaussopt.simulate` with ``seed=`` runs it. With a road, the
# trajectory has the road height ``h`` under A and the body's heave ``z``.
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import gaussopt
from gaussopt.simulation import make_simulator

problem = gaussopt.load_problem("rough_road")
simulator, load_change = make_simulator(problem, seed=3)
print(type(simulator).__name__, "with a road:", simulator.road is not None)
one = gaussopt.simulate(problem, seed=3).columns()

fig, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
ax.plot(one["s"], 1e3 * one["h"], label="road height h")
ax.plot(one["s"], 1e3 * one["z"], label="body heave z")
ax.set(xlabel="distance travelled s [m]", ylabel="[mm]", title="seed 3")
ax.legend()

# %%
# The ensemble
# ------------
# ``gaussopt simulate --runs N --seed S`` runs N realisations (run k draws its road from
# ``SeedSequence(S, spawn_key=(k,))``, so the numbers do not depend on the workers). It
# writes ``runs.csv`` (one row per run), ``ensemble.csv`` (the bands) and
# ``ensemble.json`` (the statistics).
out = Path(tempfile.mkdtemp(prefix="gaussopt-")) / "rough"
subprocess.run([sys.executable, "-m", "gaussopt", "simulate", "rough_road", "--runs", "12",
                "--seed", "3", "--workers", "1", "--out", str(out), "--quiet"], check=True)
bands = np.genfromtxt(out / "ensemble.csv", delimiter=",", names=True)
stats = json.loads((out / "ensemble.json").read_text())
print(stats["status"], stats["runs"], "runs")

# %%
# The bands of the body's heave z and of the normal load of wheel 1: the median, the
# 25-75 % band
# and the 5-95 % band over the runs.
fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), layout="constrained")
for ax, q, unit in zip(axes, ("z", "N1"), ("m", "N")):
    ax.fill_between(bands["t"], bands[f"{q}_p5"], bands[f"{q}_p95"], alpha=0.25, label="5-95 %")
    ax.fill_between(bands["t"], bands[f"{q}_p25"], bands[f"{q}_p75"], alpha=0.45, label="25-75 %")
    ax.plot(bands["t"], bands[f"{q}_p50"], label="median")
    ax.set(xlabel="t [s]", ylabel=f"{q} [{unit}]")
axes[0].legend()

# %%
# The peaks, taken over the part of each run where the road acts (on this straight run
# the lateral force is zero to rounding, so it is left out):
runs = np.genfromtxt(out / "runs.csv", delimiter=",", names=True)
for q in ("R12_peak", "N1_peak", "F_susp_peak"):
    print(f"{q}: median {np.median(runs[q]):.2f}, max {np.max(runs[q]):.2f}")
