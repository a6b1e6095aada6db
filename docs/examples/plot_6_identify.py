"""
Identifying a robot from a log
==============================

``identify_demo`` ships a 12 s measured log (100 Hz, with noise on the positions, the
heading and the currents). The fit finds the road resistances mu_n and mu_b, the motor
constant c and the winding resistance R that make the model reproduce it (an output-error
fit on the optimiser's collocation), with their standard errors, and estimates the
reaction forces the robot carried along the logged motion.
"""

# %%
# The log
# -------
# :func:`gaussopt.estimation.read_log` reads and checks a log: the time, the applied
# voltages and the measured columns.
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

import gaussopt
from gaussopt.estimation import read_log

problem = gaussopt.load_problem("identify_demo")
log_path = Path(problem.source).parent / problem.identify.log
log = read_log(log_path, problem.identify.measured)
print(log_path.name, type(log).__name__)

# %%
# The fit
# -------
result = gaussopt.identify(problem)
summary = result.summary()
print(summary["status"], summary["iterations"], "iterations")
for key, p in summary["parameters"].items():
    print(f"{key:28s} {p['value']:.6g} +- {p['std']:.2g}   (guess {p['initial']:g})")

# %%
# Measured against fitted
# -----------------------
fit = result.columns()
fig, (ax_xy, ax_i) = plt.subplots(1, 2, figsize=(9, 3.4), layout="constrained")
ax_xy.plot(fit["x_measured"], fit["y_measured"], ".", ms=1.5, label="measured")
ax_xy.plot(fit["x"], fit["y"], label="fitted")
ax_xy.set(xlabel="x [m]", ylabel="y [m]", aspect="equal")
ax_xy.legend()
ax_i.plot(fit["t"], fit["i1_measured"], ".", ms=1.5, label="i1 measured")
ax_i.plot(fit["t"], fit["i1"], label="i1 fitted")
ax_i.set(xlabel="t [s]", ylabel="[A]")
ax_i.legend()

# %%
# A shorter log, as a command
# ---------------------------
# ``gaussopt identify`` writes ``identified.yaml`` (the problem with the fitted robot,
# ready for ``gaussopt simulate``), ``summary.json``, the fitted trajectory and the
# reactions along it. ``--log`` fits another log to the same problem: here the first 4 s
# of the demo's log. With a third of the data the estimates stay near the truth, and
# their standard errors grow.
out = Path(tempfile.mkdtemp(prefix="gaussopt-"))
rows = log_path.read_text().splitlines(keepends=True)
(out / "first_4s.csv").write_text("".join(rows[:402]))  # the header, then t = 0 ... 4 s
subprocess.run([sys.executable, "-m", "gaussopt", "identify", "identify_demo",
                "--log", str(out / "first_4s.csv"), "--out", str(out / "fit_4s"),
                "--no-plots", "--quiet"], check=True)
print(sorted(p.name for p in (out / "fit_4s").iterdir()))
short = json.loads((out / "fit_4s" / "summary.json").read_text())["parameters"]
for key, p in short.items():
    print(f"{key:28s} {p['value']:.6g} +- {p['std']:.2g}   (12 s log: +- {summary['parameters'][key]['std']:.2g})")
