"""The problem layer: problem files parsed and validated into plain, frozen data.

It depends on no computing module: the stages (model, simulation, optimal, output) consume
the specs it produces.

- :mod:`.robot`: the robot's parameters and what follows from them alone (m, J, eq. 15,
  static loads);
- :mod:`.specs`: the other sections as frozen dataclasses (initial state, voltages,
  simulation, disturbances, target, optimize settings) and :class:`Problem`;
- :mod:`.schema`: the checks every key is validated with (one-line :class:`ProblemError`);
- :mod:`.sections`: the sections of a problem file and the checks across them;
- :mod:`.files`: YAML reading, :func:`load_problem`, the shipped problems.
- :mod:`.limits`: the bounds a file is read within (size of the expanded aliases, nesting,
  integer length);
- :mod:`.names`: a problem's name as a safe folder name.
"""

from .files import default_problem_path, load_problem, resolve_problem, shipped_problems
from .robot import Motors, Platform, Robot, Wheels, default_robot
from .schema import ProblemError
from .sections import parse_problem
from .specs import (
    DESCRIBE_UNITS, InitialState, Problem, SimulationSettings, VoltageSchedule, describe,
)

__all__ = [
    "DESCRIBE_UNITS", "InitialState", "Motors", "Platform", "Problem", "ProblemError", "Robot",
    "SimulationSettings", "VoltageSchedule", "Wheels", "default_problem_path", "default_robot",
    "describe", "load_problem", "parse_problem", "resolve_problem", "shipped_problems",
]
