"""The estimation stage: robot parameters identified from a measured log, and the reaction
forces the robot carried along the logged motion, on the optimiser's collocation of the
step QP's dynamics.

- :mod:`.log`: reading and checking a measured log (:func:`read_log`, one-line
  :class:`LogError`);
- :mod:`.fit`: the fit's NLP, a collocation of the reduced dynamics with parameters among
  the unknowns (:class:`FitTranscription`);
- :mod:`.covariance`: the standard errors and the identifiability notes;
- :mod:`.identifier`: the output-error fit (:class:`Identifier`: build once, solve), the
  reactions along the fit, and :func:`identify`;
- :mod:`.result`: :class:`IdentifyResult`, which saves itself to a folder.
"""

from .identifier import IdentifyError, Identifier, identify
from .log import LogError, MeasuredLog, read_log
from .result import IdentifyResult

__all__ = ["IdentifyError", "IdentifyResult", "Identifier", "LogError", "MeasuredLog", "identify", "read_log"]
