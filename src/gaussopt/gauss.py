"""The Gauss step QP, solved two ways from the same expressions of :mod:`gaussopt.model`.

- :meth:`GaussQP.kkt`: the closed-form KKT solve (a smooth ``casadi.Function``), for a
  fixed friction state: each wheel either rolls (friction an applied moment) or is stuck
  (``phi_k'' = 0`` a constraint).
- :meth:`GaussQP.conic`: a ``casadi.conic`` QP in which the rolling friction of a wheel at
  rest is a constraint force bounded by ``delta N_k`` (eq. 16). With ``u_k >= |phi_k''|``
  the problem ``min Z + sum_k delta N_k u_k`` is the Gauss principle with Coulomb-type
  rolling friction (maximal dissipation): the wheel stays stuck while the torque that holds
  it is within the bound, and otherwise turns with the friction at the bound opposing it.

Both return a :class:`QPSolution`. When no friction bound is active they solve the same
equality-constrained QP and agree to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .model import NB, NC, Model


class QPError(RuntimeError):
    """The step QP could not be solved (its status is in the message)."""


@dataclass(frozen=True)
class QPSolution:
    """One solution of the step QP at a state."""

    Xdd: np.ndarray
    """Accelerations of the bodies' coordinates (11,) [m/s^2, rad/s^2]."""
    lam: np.ndarray
    """Multipliers of the joint and rolling rows (9,) [N, N m]: reactions."""
    lam_f: np.ndarray
    """Friction multipliers (2,) [N m]: the friction moment on a stuck wheel (0 if rolling)."""
    Z: float
    """Gauss's measure of constraint at the minimum [N^2/kg = W/s]."""
    F: np.ndarray
    """Applied generalized forces on the bodies (11,) [N, N m]."""
    status: str = "kkt"


class GaussQP:
    """Build once per model; call per step.

    Parameters
    ----------
    model : Model
        From :func:`gaussopt.model.build_model`.
    plugin : str
        The ``casadi.conic`` plugin for the inequality-constrained QP. ``qrqp`` (CasADi's
        own active-set solver) is exact to rounding, handles the semidefinite Hessian of
        massless coordinates, and prints nothing.
    """

    def __init__(self, model: Model, plugin: str = "qrqp"):
        self.model = model
        nx = NB + 2
        self._nx = nx
        opts: dict = {"error_on_fail": False}
        if plugin == "qrqp":
            opts.update(print_iter=False, print_header=False, print_info=False)
        elif plugin == "qpoases":
            opts.update(printLevel="none")
        self._solver = ca.conic(
            "gauss_conic", plugin,
            {"h": ca.Sparsity.dense(nx, nx), "a": ca.Sparsity.dense(NC + 4, nx)}, opts,
        )

    def kkt(self, x, p, N, sigma, s) -> QPSolution:
        """Closed-form KKT solve for the friction state (sigma, s)."""
        Xdd, lam, lam_f, Z, F = self.model.kkt(x, p, N, sigma, s)
        return QPSolution(
            Xdd=np.array(Xdd).ravel(), lam=np.array(lam).ravel(), lam_f=np.array(lam_f).ravel(),
            Z=float(Z), F=np.array(F).ravel(), status="kkt",
        )

    def conic(self, x, p, N, candidates, s) -> QPSolution:
        """Solve the step QP with the friction of the wheels in ``candidates`` (2,) bool
        (wheels at rest) as a constraint force bounded by ``delta N_k``.

        Raises
        ------
        QPError
            If the conic solver does not report success.
        """
        cand = np.asarray(candidates, dtype=float)
        H, g, G, gam, Ef, Z0 = (np.array(v) for v in self.model.qp(x, p, N, cand, s))
        nx = self._nx
        bound = p[15] * np.asarray(N, dtype=float)  # delta N_k
        Hq = np.zeros((nx, nx))
        Hq[:NB, :NB] = H
        gq = np.concatenate([g.ravel(), cand * bound])
        A = np.zeros((NC + 4, nx))
        A[:NC, :NB] = G
        A[NC : NC + 2, :NB] = Ef
        A[NC : NC + 2, NB:] = -np.eye(2)
        A[NC + 2 :, :NB] = -Ef
        A[NC + 2 :, NB:] = -np.eye(2)
        inf = np.inf
        on = np.where(cand > 0, 0.0, inf)
        lba = np.concatenate([-gam.ravel(), -inf * np.ones(4)])
        uba = np.concatenate([-gam.ravel(), on, on])
        lbx = np.concatenate([-inf * np.ones(NB), np.zeros(2)])
        ubx = np.concatenate([inf * np.ones(NB), np.where(cand > 0, inf, 0.0)])
        sol = self._solver(h=Hq, g=gq, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        stats = self._solver.stats()
        if not stats.get("success", False):
            raise QPError(f"conic step QP failed: {stats.get('return_status', 'unknown status')}")
        xs = np.array(sol["x"]).ravel()
        la = np.array(sol["lam_a"]).ravel()
        Xdd = xs[:NB]
        lam = -la[:NC]
        lam_f = la[NC + 2 :] - la[NC : NC + 2]
        F = -g.ravel()
        Z = 0.5 * float(Xdd @ H @ Xdd) + float(g.ravel() @ Xdd) + float(np.asarray(Z0).ravel()[0])
        return QPSolution(Xdd=Xdd, lam=lam, lam_f=lam_f, Z=Z, F=F, status=str(stats.get("return_status", "success")))
