"""gaussopt: wheeled mobile robot dynamics by Gauss's principle of least constraint.

The way from a problem file to a result::

    >>> import gaussopt
    >>> problem = gaussopt.load_problem("seed_turn")   # a shipped name or a path
    >>> result = gaussopt.simulate(problem)            # SimulationResult
    >>> round(float(result.columns()["V"][-1]), 3)     # speed of A [m/s] at the end
    0.704

The four jobs are :func:`simulate`, :func:`optimize` (motor voltages for a target path),
:func:`track` (a controller in closed loop under the disturbances) and :func:`identify`
(robot parameters from a measured log). The stages, each a subpackage (see
ARCHITECTURE.md): :mod:`gaussopt.problem` (problem files as plain data),
:mod:`gaussopt.model` (the CasADi graph and the step QP), :mod:`gaussopt.simulation`,
:mod:`gaussopt.optimal`, :mod:`gaussopt.control`, :mod:`gaussopt.estimation` and
:mod:`gaussopt.output`.

``gaussopt.clear_caches()`` empties every in-memory cache of the process (models, loaded
libraries, graphs).

The names below are imported when first used (PEP 562), so that ``import gaussopt`` and
a command that needs one stage (``gaussopt simulate`` needs no optimiser) do not pay for
the others.
"""

from __future__ import annotations

_HOMES = {
    "clear_caches": "model",
    "TrackResult": "control", "track": "control",
    "IdentifyResult": "estimation", "identify": "estimation",
    "OptimizeResult": "optimal", "optimize": "optimal",
    "Motors": "problem", "Platform": "problem", "Problem": "problem", "ProblemError": "problem",
    "Robot": "problem", "Wheels": "problem", "default_robot": "problem", "load_problem": "problem",
    "resolve_problem": "problem", "shipped_problems": "problem",
    "SimulationError": "simulation", "SimulationResult": "simulation", "Simulator": "simulation",
    "simulate": "simulation",
}
"""Each public name and the subpackage it comes from."""

__all__ = sorted(_HOMES)
__version__ = "0.2.0"

def __getattr__(name: str):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'gaussopt' has no attribute {name!r}")
    if home == "model":
        from . import model as stage
    elif home == "control":
        from . import control as stage
    elif home == "estimation":
        from . import estimation as stage
    elif home == "optimal":
        from . import optimal as stage
    elif home == "problem":
        from . import problem as stage
    else:
        from . import simulation as stage
    value = getattr(stage, name)
    globals()[name] = value  # once found, an ordinary attribute
    return value

def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))
