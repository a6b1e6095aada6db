"""gaussopt: wheeled mobile robot dynamics by Gauss's principle of least constraint.

The way from a problem file to a result::

    >>> import gaussopt
    >>> problem = gaussopt.load_problem("seed_turn")   # a shipped name or a path
    >>> result = gaussopt.simulate(problem)            # SimulationResult
    >>> round(float(result.columns()["V"][-1]), 3)     # speed of A [m/s] at the end
    0.704

The stages, each a subpackage (see ARCHITECTURE.md): :mod:`gaussopt.problem` (problem
files as plain data), :mod:`gaussopt.model` (the CasADi graph and the step QP),
:mod:`gaussopt.simulation`, :mod:`gaussopt.optimal` and :mod:`gaussopt.output`.
"""

from .optimal import OptimizeResult, optimize
from .problem import (
    Motors, Platform, Problem, ProblemError, Robot, Wheels, default_robot, load_problem,
    resolve_problem, shipped_problems,
)
from .simulation import SimulationError, SimulationResult, Simulator, simulate

__all__ = [
    "Motors", "OptimizeResult", "Platform", "Problem", "ProblemError", "Robot",
    "SimulationError", "SimulationResult", "Simulator", "Wheels", "default_robot",
    "load_problem", "optimize", "resolve_problem", "shipped_problems", "simulate",
]
__version__ = "0.1.0"
