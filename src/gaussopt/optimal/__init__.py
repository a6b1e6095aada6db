"""The optimal-control stage: motor voltages that make the robot follow a target path,
by direct collocation on the model's graph.

- :mod:`.targets`: the target's path P(s) and time law s(t), as CasADi Functions;
- :mod:`.collocation`: the schemes, the reduced dynamics and the NLP (:class:`Transcription`);
- :mod:`.optimizer`: :class:`Optimizer` (build once, solve, replay) and :func:`optimize`;
- :mod:`.result`: :class:`OptimizeResult`, which saves itself to a folder;
- :mod:`.progress`: IPOPT's iterations as progress lines.
"""

from .optimizer import OptimizeError, Optimizer, optimize
from .result import OptimizeResult

__all__ = ["OptimizeError", "OptimizeResult", "Optimizer", "optimize"]
