"""The optimal-control stage: motor voltages that make the robot follow a target path,
by direct collocation on the model's graph.

- :mod:`.targets`: the target's path P(s) and time law s(t), as CasADi Functions;
- :mod:`.schemes`: the collocation schemes (:class:`Scheme`, :func:`make_scheme`);
- :mod:`.dynamics`: the reduced dynamics of the step QP (:class:`ReducedDynamics`);
- :mod:`.transcription`: the NLP (:class:`Transcription`) and the defect rows that the fit
  of :mod:`gaussopt.estimation.fit` shares;
- :mod:`.flow`: the reduced dynamics integrated by RK4, for the tracking controllers;
- :mod:`.optimizer`: :class:`Optimizer` (build once, solve, replay) and :func:`optimize`,
  with the first guess in :mod:`.guess`, the decoding of a solution in :mod:`.decode` and
  the replay in the exact simulator in :mod:`.replay`;
- :mod:`.result`: :class:`OptimizeResult`, which saves itself to a folder;
- :mod:`.progress`: IPOPT's iterations as progress lines.
"""

from .optimizer import OptimizeError, Optimizer, optimize
from .result import OptimizeResult

__all__ = ["OptimizeError", "OptimizeResult", "Optimizer", "optimize"]
