"""
The seed scenario and its reactions
===================================

The seed paper's scenario, ``seed_turn``: 12 V on both motors for 2 s, then 12 V / 6 V
for 3 s, from rest. The robot accelerates straight ahead, then turns left (U1 > U2:
wheel 1, the right-hand wheel, drives harder). We run it twice, once from Python and once
as the command a user types, and read the constraint reactions off the step QP's
multipliers.
"""

# %%
# Simulate from Python
# --------------------
# :func:`gaussopt.simulate` takes a problem (a shipped name, a path, or a loaded
# :class:`gaussopt.Problem`) and returns a :class:`gaussopt.SimulationResult` that holds the
# trajectory (``trajectory.csv``'s columns) and the reactions (``reactions.csv``'s).
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import gaussopt

result = gaussopt.simulate("seed_turn")
print(result)
run = result.columns()
reactions = result.reactions()
print(f"final speed V = {run['V'][-1]:.4f} m/s, heading psi = {run['psi'][-1]:.4f} rad")

# %%
# The path and the speeds
# -----------------------
# The path of A, the midpoint of the driving axle, and the pseudo-velocities V and Omega
# of eq. 4. The voltage switch at t = 2 s starts the left turn.
fig, (ax_path, ax_v) = plt.subplots(1, 2, figsize=(9, 3.6), layout="constrained")
ax_path.plot(run["x"], run["y"])
ax_path.set(xlabel="x [m]", ylabel="y [m]", title="path of A", aspect="equal")
ax_v.plot(run["t"], run["V"], label="V [m/s]")
ax_v.plot(run["t"], run["Omega"], label="Omega [rad/s]")
ax_v.axvline(2.0, color="grey", ls=":")
ax_v.set(xlabel="t [s]", title="speeds")
ax_v.legend()

# %%
# The reactions
# -------------
# The multipliers of the step QP are the constraint forces: the ground's traction on each
# wheel along the heading, the lateral force on the axle (it points to the centre of the
# turn) and the resultant R12 of the wheels on the platform (eq. 19).
fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
ax.plot(reactions["t"], reactions["F_trac1"], label="F_trac1 (wheel 1, right)")
ax.plot(reactions["t"], reactions["F_trac2"], label="F_trac2 (wheel 2, left)")
ax.plot(reactions["t"], reactions["F_lat"], label="F_lat (+ left)")
ax.plot(reactions["t"], np.hypot(reactions["R12_x"], reactions["R12_y"]), label="|R12|")
ax.set(xlabel="t [s]", ylabel="force [N]", title="constraint reactions")
ax.legend()

# %%
# Gauss's measure of constraint at the minimum, Z (eq. 5), equals 1/2 sum R_i^2 / m_i
# computed from the multipliers (eq. 18) at every step: an exact check of the reactions.
rel = np.max(np.abs(reactions["Z"] - reactions["Z_eq18"])) / np.max(np.abs(reactions["Z"]))
print(f"max |Z - Z_eq18| / max |Z| = {rel:.1e}")

# %%
# The same run as a command
# -------------------------
# ``gaussopt simulate`` writes the tables, ``summary.json`` and the figures into a folder;
# ``gaussopt report`` turns the folder into one self-contained ``report.html``, and
# ``gaussopt animate`` into an animation (here a short one; ``--no-plots`` leaves the
# figures to the report). ``gaussopt problems`` lists
# the shipped problems, ``gaussopt validate`` checks a problem file and prints what it
# understood, and ``gaussopt --version`` prints the version.
out = Path(tempfile.mkdtemp(prefix="gaussopt-")) / "seed_turn"


def gaussopt_cli(*args: str) -> str:
    """Run ``gaussopt ARGS...`` as a user would; return what it printed."""
    done = subprocess.run([sys.executable, "-m", "gaussopt", *args], check=True,
                          capture_output=True, text=True)
    return done.stdout


print(gaussopt_cli("--version"))
print(gaussopt_cli("problems"))
print(gaussopt_cli("validate", "seed_turn"))
gaussopt_cli("simulate", "seed_turn", "--out", str(out), "--quiet", "--no-plots")
gaussopt_cli("report", str(out))  # draws the figures the folder lacks
gaussopt_cli("animate", str(out), "--max-frames", "10", "--fps", "2")
print(sorted(p.name for p in out.iterdir()))

# %%
# The folder's ``trajectory.csv`` holds the same numbers as the result above.
table = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
print(f"V at the end: {table['V'][-1]:.4f} m/s (the API gave {run['V'][-1]:.4f} m/s)")
