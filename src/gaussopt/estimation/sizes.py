"""What a fit will need before it is built: its memory (measured per collocation interval)
and the memory this process may still use (:class:`gaussopt.estimation.identifier.
Identifier` refuses a fit whose estimate does not fit)."""

from __future__ import annotations

import math
import os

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


def memory_available() -> float:
    """Bytes this process may still use: the smaller of the system's available memory and
    the address-space limit (``ulimit -v``), inf if neither is known."""
    avail = math.inf
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = float(line.split()[1]) * 1024.0
                    break
    except OSError:
        pass
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft not in (resource.RLIM_INFINITY, -1):
            with open("/proc/self/statm", encoding="ascii") as fh:
                used = float(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
            avail = min(avail, float(soft) - used)
    except (ImportError, OSError, ValueError):
        pass
    return avail
