"""The Gauss step QP, solved two ways from the same expressions of :mod:`gaussopt.model`.

- :meth:`GaussQP.kkt`: the closed-form KKT solve (a smooth ``casadi.Function``), for a
  fixed friction state: each wheel either rolls (friction an applied moment) or is stuck
  (``phi_k'' = 0`` a constraint).
- :meth:`GaussQP.conic`: a ``casadi.conic`` QP in which the rolling friction of a wheel at
  rest is a constraint force bounded by ``delta N_k`` (eq. 16), and, with wheel slip, the
  contact forces of the contacts that do not slide are bounded by ``mu N``. With ``u_k >= |phi_k''|``
  the problem ``min Z + sum_k delta N_k u_k`` is the Gauss principle with Coulomb-type
  rolling friction (maximal dissipation): the wheel stays stuck while the torque that holds
  it is within the bound, and otherwise turns with the friction at the bound opposing it.

Both return a :class:`QPSolution`. When no friction bound is active they solve the same
equality-constrained QP and agree to rounding.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..problem.frozen import frozen
from .calls import BufferedFunction, shared
from .graph import Model, ModelKind
from ..problem.robot import PARAM_NAMES

NELEM = 5
"""Friction elements: the spins of wheels 1 and 2, then the contacts long1, long2, lat."""
PARAM_MU = PARAM_NAMES.index("mu")


class QPError(RuntimeError):
    """The step QP could not be solved (its status is in the message)."""


@frozen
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
        self._setup(model.kind, model.kkt, model.qp_slip, plugin)
        self.model: Model | None = model
        """The model it was built from (None when built from its Functions: :meth:`of_functions`)."""

    @classmethod
    def of_functions(cls, kind: ModelKind, kkt: ca.Function, qp_slip: ca.Function,
                     plugin: str = "qrqp") -> "GaussQP":
        """The step QP of a model of ``kind`` from its :attr:`Model.kkt` and
        :attr:`Model.qp_slip` (for instance compiled ones loaded from the cache), without
        the model itself."""
        qp = cls.__new__(cls)
        qp._setup(kind, kkt, qp_slip, plugin)
        qp.model = None
        return qp

    def _setup(self, kind: ModelKind, kkt: ca.Function, qp_slip: ca.Function, plugin: str) -> None:
        self.kind = kind
        """What the model is built for (:class:`gaussopt.model.graph.ModelKind`)."""
        nb = kind.nb
        self._nb = nb
        self._joint_rows = list(range(6)) + (list(range(9, 12)) if kind.payload else [])
        nx = nb + NELEM
        self._nx = nx
        nj = len(self._joint_rows)
        opts: dict = {"error_on_fail": False}
        if plugin == "qrqp":
            opts.update(print_iter=False, print_header=False, print_info=False)
        elif plugin == "qpoases":
            opts.update(printLevel="none")
        self._solver = ca.conic(
            "gauss_conic", plugin,
            {"h": ca.Sparsity.dense(nx, nx), "a": ca.Sparsity.dense(nj + 2 * NELEM, nx)}, opts,
        )
        # called through their buffers: no DM conversions (see gaussopt.model.calls)
        self._conic = BufferedFunction(self._solver)
        self._kkt = shared(kkt)
        self._qp_slip = shared(qp_slip)

    def kkt(self, x, p, N, sigma, s) -> QPSolution:
        """Closed-form KKT solve for the friction state (sigma, s)."""
        Xdd, lam, lam_f, Z, F = self._kkt(x, p, N, sigma, s)
        return QPSolution(Xdd=Xdd, lam=lam, lam_f=lam_f, Z=float(Z[0]), F=F, status="kkt")

    def conic(self, x, p, N, candidates, s, contacts=None, slip=None, vs=None, rp=None) -> QPSolution:
        """Solve the step QP with friction bounds.

        Parameters
        ----------
        candidates : (2,) bool
            Wheels at rest whose rolling friction is a constraint force bounded by
            ``delta N_k``; the others roll with the applied friction ``-delta N_k s_k``.
        contacts : (3,) bool, optional
            With wheel slip: the contacts (long1, long2, lat) that do not slide, whose
            force is bounded by ``mu N_1``, ``mu N_2``, ``mu (N1 + N2)``. Without (the
            default) every contact rolls without slip: an equality, unbounded.
        slip, vs : (3,), optional
            Sliding flags and slip-velocity signs of the contacts that do slide (their
            Coulomb force is applied).
        rp : (6,), optional
            The moving payload's (r, r', r'') in the platform frame, with a payload model.

        Raises
        ------
        QPError
            If the conic solver does not report success.
        """
        cand = np.asarray(candidates, dtype=float)
        zero3 = np.zeros(3)
        slip = zero3 if slip is None else np.asarray(slip, dtype=float)
        vs = zero3 if vs is None else np.asarray(vs, dtype=float)
        held = np.ones(3) if contacts is None else np.asarray(contacts, dtype=float)
        bounded = contacts is not None
        rp = np.zeros(6) if rp is None else np.asarray(rp, dtype=float)
        H, g, G, gam, Ef, Z0 = self._qp_slip(x, p, N, cand, s, slip, vs, rp)
        nx, nb, jr = self._nx, self._nb, self._joint_rows
        N = np.asarray(N, dtype=float)
        spin_bound = p[15] * N  # delta N_k
        contact_bound = p[PARAM_MU] * np.array([N[0], N[1], N[0] + N[1]])
        # friction elements: spin1, spin2, long1, long2, lat
        J = np.vstack([Ef, G[6:9]])
        gam_e = np.concatenate([np.zeros(2), gam.ravel()[6:9]])
        bound = np.concatenate([spin_bound, contact_bound])
        is_cand = np.concatenate([cand > 0, (held > 0) & bounded])
        is_eq = np.concatenate([np.zeros(2, dtype=bool), (held > 0) & (not bounded)])
        Hq = np.zeros((nx, nx))
        Hq[:nb, :nb] = H
        gq = np.concatenate([g.ravel(), np.where(is_cand, bound, 0.0)])
        ne = NELEM
        nj = len(jr)
        A = np.zeros((nj + 2 * ne, nx))
        A[:nj, :nb] = G[jr]
        A[nj : nj + ne, :nb] = J
        A[nj : nj + ne, nb:] = -np.diag(is_cand.astype(float))
        A[nj + ne :, :nb] = -J
        A[nj + ne :, nb:] = -np.diag(is_cand.astype(float))
        inf = np.inf
        lba = np.concatenate([-gam.ravel()[jr], np.where(is_eq, -gam_e, -inf), -inf * np.ones(ne)])
        uba = np.concatenate([
            -gam.ravel()[jr],
            np.where(is_eq, -gam_e, np.where(is_cand, -gam_e, inf)),
            np.where(is_cand, gam_e, inf),
        ])
        lbx = np.concatenate([-inf * np.ones(nb), np.zeros(ne)])
        ubx = np.concatenate([inf * np.ones(nb), np.where(is_cand, inf, 0.0)])
        for name, arr in (("Hessian", Hq), ("gradient", gq), ("constraint matrix", A)):
            if not np.all(np.isfinite(arr)):
                raise QPError(f"conic step QP failed: non-finite {name} (the state holds NaN or Inf)")
        try:
            sol = self._conic.named(h=Hq, g=gq, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        except RuntimeError as exc:  # CasADi's checks on the data
            last = [ln for ln in str(exc).splitlines() if ln.strip()][-1]
            raise QPError(f"conic step QP failed: {last.strip()}") from None
        stats = self._conic.stats()
        if not stats.get("success", False):
            raise QPError(f"conic step QP failed: {stats.get('return_status', 'unknown status')}")
        xs = np.array(sol["x"]).ravel()
        la = np.array(sol["lam_a"]).ravel()
        Xdd = xs[:nb]
        plus, minus = la[nj : nj + ne], la[nj + ne :]
        lam_e = np.where(is_eq, -plus, minus - plus)  # force of each friction element
        lam = np.zeros(G.shape[0])
        lam[jr] = -la[:nj]
        lam[6:9] = lam_e[2:]
        lam_f = lam_e[:2]
        F = -g.ravel()
        Z = 0.5 * float(Xdd @ H @ Xdd) + float(g.ravel() @ Xdd) + float(np.asarray(Z0).ravel()[0])
        return QPSolution(Xdd=Xdd, lam=lam, lam_f=lam_f, Z=Z, F=F, status=str(stats.get("return_status", "success")))
