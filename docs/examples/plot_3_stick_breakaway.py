"""
A stick-slip breakaway
======================

``stick_breakaway`` drives the motors around the breakaway voltage: at first rolling
friction (eq. 16) holds both wheels still, then wheel 1 breaks away, then both. A held
wheel's spin rate is exactly 0.0: the step QP holds it by a constraint whose multiplier is
the friction moment, until that moment reaches its bound delta N_k.
"""

# %%
import matplotlib.pyplot as plt
import numpy as np

import gaussopt

problem = gaussopt.load_problem("stick_breakaway")
result = gaussopt.simulate(problem)
run, reactions = result.columns(), result.reactions()
print(result)

# %%
# The spin rates and the friction moments
# ---------------------------------------
# Above, the spin rates: each wheel is held at exactly 0 until its breakaway. Below, the
# friction moments against their bound: while a wheel is held, ``M_fr`` is the holding
# multiplier and stays inside +-delta N_k; at the breakaway it reaches the bound and the
# wheel starts to turn.
delta = problem.robot.rolling_friction
fig, (ax_w, ax_m) = plt.subplots(2, 1, figsize=(7, 5.2), sharex=True, layout="constrained")
ax_w.plot(run["t"], run["phi1dot"], label="phi1' (wheel 1)")
ax_w.plot(run["t"], run["phi2dot"], label="phi2' (wheel 2)")
ax_w.plot(run["t"], run["U1"], "C0:", label="U1 [V]")
ax_w.plot(run["t"], run["U2"], "C1:", label="U2 [V]")
ax_w.set(ylabel="[rad/s], [V]")
ax_w.legend()
for k, colour in ((1, "C0"), (2, "C1")):
    ax_m.plot(reactions["t"], reactions[f"M_fr{k}"], colour, label=f"M_fr{k}")
    ax_m.plot(reactions["t"], -delta * reactions[f"N{k}"], colour, ls="--", lw=0.8,
              label=f"-delta N{k}")
ax_m.set(xlabel="t [s]", ylabel="[N m]")
ax_m.legend()

# %%
held = {k: float(np.sum(run[f"stuck{k}"]) * problem.simulation.dt) for k in (1, 2)}
print("time held [s]:", held)
print("largest |phi1'| while held:", float(np.max(np.abs(run["phi1dot"][run["stuck1"] == 1]))))
