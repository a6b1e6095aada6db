"""
The Python API end to end
=========================

The command line is one client of the library. This example walks the stages from
Python: a problem file becomes plain data (:mod:`gaussopt.problem`), the model builds its
CasADi Functions once (:mod:`gaussopt.model`), the simulator steps them
(:mod:`gaussopt.simulation`), the optimiser collocates them (:mod:`gaussopt.optimal`), and
the results save themselves. The closed loop (:func:`gaussopt.track`) and the
identification (:func:`gaussopt.identify`) are the two examples before this one.
"""

# %%
# Problems
# --------
# :func:`gaussopt.shipped_problems` lists the shipped problem files;
# :func:`gaussopt.resolve_problem` maps a name or a path to a file (``None`` gives
# :func:`gaussopt.problem.default_problem_path`, the seed scenario), and
# :func:`gaussopt.load_problem` reads and validates it into a frozen
# :class:`gaussopt.Problem`.
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

import gaussopt
from gaussopt.model import build_model, get_model, process_cache
from gaussopt.problem import default_problem_path, describe, parse_problem

print([p.stem for p in gaussopt.shipped_problems()])
print(gaussopt.resolve_problem(None) == default_problem_path())
problem = gaussopt.load_problem("seed_turn")
print(problem.robot.platform, problem.simulation)

# %%
# :func:`gaussopt.problem.describe` gives what ``gaussopt validate`` prints: the reduced
# mass and inertia of eq. 14, the motor constant, the static loads, the breakaway voltage.
facts = describe(problem)
print({k: facts[k] for k in ("m", "J", "c", "N1", "breakaway_voltage_1")})

# %%
# A problem can also be written in Python: :func:`gaussopt.problem.parse_problem` validates
# the same mapping a YAML file holds. Here the seed's robot (its defaults are
# :func:`gaussopt.default_robot`) on a slower schedule.
data = yaml.safe_load(default_problem_path().read_text())
data["name"] = "gentle_turn"
data["voltages"] = [{"t": 0.0, "U1": 6.0, "U2": 6.0}, {"t": 1.0, "U1": 6.0, "U2": 3.0}]
data["simulation"] = {"duration": 2.0, "dt": 0.001}
gentle = parse_problem(data, "gentle_turn.yaml")
print(gentle.name, gentle.robot == gaussopt.default_robot())

# %%
# Simulate
# --------
# :func:`gaussopt.simulate` builds a :class:`gaussopt.Simulator` for the problem and runs
# it; a simulator can also be built once and run many times.
result = gaussopt.simulate(gentle)
print(result, f"V = {result.columns()['V'][-1]:.4f} m/s")
simulator = gaussopt.Simulator(gentle.robot)
again = simulator.run(gentle.initial, gentle.voltages, duration=2.0, dt=0.001)
print(again.columns()["V"][-1] == result.columns()["V"][-1])

# %%
# The model's Functions
# ---------------------
# :func:`gaussopt.model.get_model` returns the process's model of a kind (built by
# :func:`gaussopt.model.build_model` once); its named CasADi Functions are what the
# simulator, the optimiser and the fit call. ``accel`` is the closed-form KKT solve of the
# step QP: the state's derivative from the state, the voltages, the parameters, the normal
# loads and the friction state.
model = get_model()
print(type(model).__name__, model is get_model(), callable(build_model))
print(model.accel)

# %%
# Caches
# ------
# In-memory caches of the process (models, loaded libraries) come from
# :func:`gaussopt.model.process_cache`, and :func:`gaussopt.clear_caches` empties them all.
scratch = process_cache("example.scratch")
scratch["answer"] = 42
gaussopt.clear_caches()
print(scratch, get_model() is not model)

# %%
# Optimise
# --------
# :func:`gaussopt.optimize` with fewer intervals than the default, for a quick solve.
plan = gaussopt.optimize("figure_eight", overrides={"intervals": 40})
print(plan.success, plan.status, f"{1e3 * plan.summary()['replay_max_deviation_m']:.2f} mm")

# %%
# Save, and the command line from Python
# --------------------------------------
# Results save the folders the commands write. The command line's entry point,
# :func:`gaussopt.cli.main`, takes the arguments and returns the exit code (the console
# script ``gaussopt`` is :func:`gaussopt.cli.run`). ``gaussopt schema`` writes the JSON
# Schema of problem files for editors, and ``gaussopt completion bash`` a completion script.
from gaussopt.cli import main  # noqa: E402

out = Path(tempfile.mkdtemp(prefix="gaussopt-"))
print([f.name for f in result.save(out / "gentle", plots=False)])
print(main(["schema", "--out", str(out / "problem.schema.json")]))
completion = subprocess.run([sys.executable, "-m", "gaussopt", "completion", "bash"],
                            check=True, capture_output=True, text=True).stdout
print(completion.splitlines()[0])
