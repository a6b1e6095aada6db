"""The model stage: the robot as bodies and constraints in CasADi, Gauss's measure of
constraint Z (eq. 5), and the step QP, built once into named Functions.

- :mod:`.graph`: bodies, constraints, Z, the closed-form KKT solve, the RK4 step
  (:func:`build_model` -> :class:`Model`);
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
