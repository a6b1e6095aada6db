"""
MPC against LQR under a payload drop
====================================

``track_rough`` follows a figure eight over random bumps, and at t = 8 s a 25 kg payload
is dropped off-centre on the platform. The controllers know the nominal robot only. The
plan is the ``optimize`` solve for that nominal robot; the closed loop re-plans every
50 ms from the measured state, in the exact simulator with the disturbances. We compare
the MPC (a short-horizon collocation on the same graph), the LQR about the plan, and the
plan's voltages in open loop.
"""

# %%
import dataclasses
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import gaussopt

problem = gaussopt.load_problem("track_rough")
print(problem.control)

# %%
# The MPC, as the command runs it
# -------------------------------
# ``gaussopt track`` plans (into ``DIR/plan``), then runs the closed loop and the open
# loop under the same realisation of the disturbances.
out = Path(tempfile.mkdtemp(prefix="gaussopt-"))
subprocess.run([sys.executable, "-m", "gaussopt", "track", "track_rough", "--out",
                str(out / "mpc"), "--no-plots", "--quiet"], check=True)
mpc = json.loads((out / "mpc" / "summary.json").read_text())

# %%
# The LQR, from Python, with the same plan
# ----------------------------------------
# :func:`gaussopt.track` takes the plan's folder, so the plan is not solved again, and a
# replaced ``control`` section.
lqr = gaussopt.track(problem, plan=out / "mpc" / "plan",
                     control=dataclasses.replace(problem.control, kind="lqr"), plots=False)
lqr_summary = lqr.summary()

for name, s in (("MPC", mpc), ("LQR", lqr_summary)):
    print(f"{name}: rms {1e3 * s['rms_tracking_error_m']:.2f} mm, "
          f"max {1e3 * s['max_tracking_error_m']:.2f} mm; "
          f"open loop rms {1e3 * s['open_loop_rms_tracking_error_m']:.0f} mm")

# %%
# The tracking error along the run
# --------------------------------
# The distance of A from the target at the plan's timing. The payload drop at t = 8 s
# moves the open loop off the path for good; both controllers bring it back.
traj_mpc = np.genfromtxt(out / "mpc" / "trajectory.csv", delimiter=",", names=True)
traj_lqr = lqr.columns()
open_loop = np.genfromtxt(out / "mpc" / "open_loop.csv", delimiter=",", names=True)
fig, ax = plt.subplots(figsize=(7, 3.4), layout="constrained")
for label, c in (("open loop", open_loop), ("LQR", traj_lqr), ("MPC", traj_mpc)):
    err = np.hypot(c["x"] - c["x_ref"], c["y"] - c["y_ref"])
    ax.semilogy(c["t"], 1e3 * np.maximum(err, 1e-7), label=label)
ax.axvline(8.0, color="grey", ls=":")
ax.set(xlabel="t [s]", ylabel="tracking error [mm]")
ax.legend()
