"""The simulation stage: stepping the robot through time by the step QP, with exact stick
and breakaway, the realised disturbances, the reactions, a run to a folder and ensembles.

- :mod:`.simulator`: :class:`Simulator` (RK4 on the step QP, friction and slip events,
  load changes), :class:`SimulationResult`, :func:`simulate`;
- :mod:`.disturbances`: one realisation of a problem's random disturbances (roads of
  eq. 17, payloads);
- :mod:`.reactions`: the reactions from the QP's multipliers (eq. 18-19), powers and the
  energy balance;
- :mod:`.run`: one run from a problem to its output folder, streamed;
- :mod:`.ensemble`: many seeded realisations, in processes or on a Dask cluster.
"""

from .simulator import SimulationError, SimulationResult, Simulator, make_simulator, simulate

__all__ = ["SimulationError", "SimulationResult", "Simulator", "make_simulator", "simulate"]
