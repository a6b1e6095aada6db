"""gaussopt: wheeled mobile robot dynamics by Gauss's principle of least constraint.

The way from a problem file to a result::

    from gaussopt import load_problem, simulate
    problem = load_problem("problems/seed_turn.yaml")
    result = simulate(problem)          # SimulationResult
    result.columns()["V"]               # speed of A [m/s] at every step
"""

from .params import Motors, Platform, Robot, Wheels, default_robot
from .problem import Problem, ProblemError, load_problem, resolve_problem
from .simulate import SimulationError, SimulationResult, Simulator, simulate

__all__ = [
    "Motors", "Platform", "Robot", "Wheels", "default_robot",
    "Problem", "ProblemError", "load_problem", "resolve_problem",
    "SimulationError", "SimulationResult", "Simulator", "simulate",
]
__version__ = "0.1.0"
