"""What a fit will need before it is built: its memory, measured per collocation interval
(:class:`gaussopt.estimation.identifier.Identifier` refuses a fit whose estimate exceeds
:data:`MEMORY_SHARE` of :func:`gaussopt.runtime.memory.memory_available`)."""

from __future__ import annotations

BYTES_PER_UNIT = 4600
"""Peak memory of the fit [bytes] per collocation interval, per point of the interval
and per state or parameter, with :data:`MEMORY_BASE` the size of :func:`memory_estimate`.
Measured by ``scripts/bench_identify.py`` for the Legendre degree 3 fit of seven states
and four parameters: about 150 kB of resident and 200 kB of virtual memory per interval
(the address space is what ``ulimit -v`` limits), linear in the log's length."""
MEMORY_BASE = 200e6
"""[bytes] the process before the fit (the model, numpy, casadi)."""
SIM_ROW_BYTES = 450.0
"""[bytes] per row of the simulations of the first guess and the replay (every REPLAY_DT)."""
TIME_PER_INTERVAL_S = 0.01
"""[s] of IPOPT per collocation interval and start, measured on the demo (1,200 intervals,
about 12 s on a shared core): the time estimate of a refused fit."""
MEMORY_SHARE = 0.8
"""A fit is refused when its estimate exceeds this share of the memory available."""

def memory_estimate(intervals: int, npts: int, nz: int, ntheta: int) -> float:
    """Peak memory [bytes] of a fit with ``intervals`` collocation intervals of ``npts``
    points, ``nz`` states and ``ntheta`` parameters (see :data:`BYTES_PER_UNIT`)."""
    return MEMORY_BASE + BYTES_PER_UNIT * intervals * npts * (nz + ntheta)
