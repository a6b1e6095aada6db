"""The model stage: the robot as bodies and constraints in CasADi, Gauss's measure of
constraint Z (eq. 5), and the step QP, built once into named Functions.

- :mod:`.graph`: the build of the model's Functions (:func:`build_model` -> :class:`Model`)
  from its parts:
- :mod:`.bodies`: coordinates, positions, masses, constraints, kinematics, projection;
- :mod:`.kkt`: Gauss's Z (eq. 5), the step QP and its closed-form KKT solve;
- :mod:`.road`: the road of eq. 17 (loads, windows of pieces, the staged road step);
- :mod:`.integrator`: the classical RK4 step;
- :mod:`.qp`: the step QP as a ``casadi.conic`` problem with the friction bounds
  (:class:`GaussQP`);
- :mod:`.loop`: the body of the simulator's compiled step loop and its specialisation;
- :mod:`.compiled`: C code generation of Functions, cached on disk;
- :mod:`.calls`: calling Functions through their buffers, without conversions;
- :mod:`.cache`: the process's model of each kind and the registry of in-memory caches.

Only this stage and :mod:`gaussopt.optimal` create CasADi symbols.
"""

from .cache import clear_caches, get_model, process_cache
from .graph import Model, build_model
from .qp import GaussQP, QPError, QPSolution

__all__ = ["GaussQP", "Model", "QPError", "QPSolution", "build_model", "clear_caches", "get_model",
           "process_cache"]
