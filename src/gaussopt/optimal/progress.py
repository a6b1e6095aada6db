"""The optimiser's progress and its stop: an IPOPT iteration callback that reports each
iteration and asks IPOPT to stop when the run is interrupted."""

from __future__ import annotations

import time
from typing import Callable

import casadi as ca
import numpy as np


class IpoptProgress(ca.Callback):
    """IPOPT iteration callback.

    At every iteration it writes one short line through ``write`` (the objective, the
    largest constraint violation and the time since the solve began), if given, and asks
    IPOPT to stop (returns 1: IPOPT then ends with ``User_Requested_Stop`` and returns the
    current iterate) when ``should_stop()`` is true. The stop is the only way to end a
    solve early: a signal that raises inside IPOPT is caught by CasADi, which records the
    solve as ``NonIpopt_Exception_Thrown`` and carries on.

    Parameters
    ----------
    nx, ng, np_ : int
        Sizes of the NLP's decision vector, constraint vector and parameter vector.
    write : callable, optional
        Called with one line of text per iteration.
    should_stop : callable, optional
        Polled at every iteration; True stops the solve.
    """

    def __init__(self, nx: int, ng: int, np_: int, write: Callable[[str], None] | None = None,
                 should_stop: Callable[[], bool] | None = None):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.np_ = nx, ng, np_
        self.write = write
        self.should_stop = should_stop
        self.k = 0
        """IPOPT's iteration number in the current solve."""
        self.stopped = False
        """True once this callback has asked IPOPT to stop."""
        self.last_x: np.ndarray | None = None
        """The last iterate IPOPT reported (nx,), kept when a stop is possible: a solve that
        a second signal breaks off returns none."""
        self.t0 = time.perf_counter()
        self.lbg = self.ubg = None
        self.construct("progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n in ("f",):
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity.dense(self.np_) if self.np_ else ca.Sparsity(0, 0)

    def eval(self, arg):
        if self.should_stop is not None:
            self.last_x = np.array(arg[ca.nlpsol_out().index("x")]).ravel()
        if self.write is not None:
            g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
            viol = 0.0
            if self.lbg is not None and g.size:
                viol = float(np.max(np.maximum(self.lbg - g, 0.0) + np.maximum(g - self.ubg, 0.0)))
            f = float(arg[ca.nlpsol_out().index("f")])
            self.write(f"  iter {self.k:4d}  objective {f: .6e}  max violation {viol:.2e}  "
                       f"{time.perf_counter() - self.t0:7.2f} s")
        self.k += 1
        if self.should_stop is not None and self.should_stop():
            self.stopped = True
            return [1]
        return [0]
