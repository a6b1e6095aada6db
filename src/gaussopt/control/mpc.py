"""Model predictive control on the collocation of ``optimize``: a short horizon re-planned
from the measured state every control period.

The NLP is a :class:`gaussopt.optimal.transcription.Transcription` of the controller's model
(the step QP's KKT dynamics :attr:`gaussopt.model.graph.Model.accel` through the reduced
state, the same schemes, scaling and bounds as ``optimize``), built once with
``N = control.intervals`` intervals over the horizon H and a linear voltage hold; every
period only its bounds and parameters change:

- the first state is fixed to the (delay-predicted) measured state, and the first voltage
  knot to the voltage already in force at that instant, so that the command stays
  continuous (the voltages are ramped);
- the reference positions are the plan's nominal trajectory over [t, t + H], and the effort
  term penalises ``|U - U_plan|^2`` (``voltage_reference``): without disturbances the plan
  itself is the optimum of every horizon, and the closed loop reproduces it;
- the weights are the ``control`` section's (else the ``optimize`` section's); the
  lateral-force bound (``optimize.lateral_friction``, no skid) is a row of the NLP when set.

The first guess of each period is the previous solution shifted: its collocation
polynomials (and voltage ramps) evaluated at the new horizon's points, continued past its
end by the nominal trajectory with the previous solution's last offset from it.

Solvers (``control.solver``; measured in ``scripts/bench_track.py``):

- ``rti`` (the default): a real-time iteration, as acados does: one Gauss-Newton SQP step
  from the shifted guess, the QP solved by CasADi's ``qrqp``. The objective is quadratic
  in the decision vector, so the Gauss-Newton Hessian is the objective's exact Hessian
  (the constraints' curvature is left out). The period is short against the robot's time
  scales, so one step per period keeps the iterate on the solution;
- ``sqp``: CasADi's ``sqpmethod`` (exact Hessian, ``qrqp``) to convergence;
- ``ipopt``: IPOPT warm-started from the shifted guess and the previous multipliers.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..optimal.schemes import make_scheme
from ..optimal.transcription import Scaling, Transcription
from ..optimal.optimizer import DEFAULT_IPOPT
from ..problem.specs import ControlSpec, OptimizeSettings
from .plan import NominalModel, Plan

QP_REGULARISATION = 1e-9
"""Added to the diagonal of the scaled Gauss-Newton Hessian: the objective does not weight
every variable (heading, currents, interior points), and the KKT matrix of a QP whose
constraints fix all but the voltages is then regular by the effort term alone; this keeps
it regular with ``effort: 0`` as well, far below the weights' scale (1e-4 and up)."""

IPOPT_WARM: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-4,
    "warm_start_bound_push": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
    "max_iter": 100,
}
"""IPOPT options of the ``ipopt`` MPC solver, on top of :data:`DEFAULT_IPOPT`: a warm start
from the shifted guess and the previous multipliers, with a small barrier parameter."""

SQP_MAX_ITER = 50
"""Most iterations of the ``sqp`` MPC solver."""


@dataclass
class MPCStep:
    """One controller step (an MPC solve or an LQR law): the voltage knots it sets, and
    how the solve went."""

    success: bool
    """True if the solve converged and its voltages are finite (else the caller keeps the
    voltages in force)."""
    status: str
    """The solver's status (``equality step``, ``qrqp: ...``, IPOPT's or sqpmethod's
    return status, ``lqr``)."""
    iterations: int
    """Solver iterations (1 for ``rti``, 0 for the LQR, -1 where the solver gives none)."""
    times: np.ndarray
    """(n,) knot times [s], from the horizon's start (n = N + 1 for the MPC)."""
    U: np.ndarray
    """(2, n) knot voltages [V] (linear between the knots)."""
    solve_time_s: float
    """Wall-clock time of the step [s]."""
    objective: float = math.nan
    """The NLP's objective at the solution (``sqp`` and ``ipopt``; NaN for ``rti`` and the
    LQR)."""


class MPC:
    """Build once (the transcription, its solver), then :meth:`step` every period.

    Parameters
    ----------
    nominal : NominalModel
        The controller's model.
    plan : Plan
        Tracked: its nominal trajectory and voltages are the references.
    control : ControlSpec
        ``horizon``, ``intervals``, ``weights``, ``solver``.
    settings : OptimizeSettings
        The scheme, degree, bounds, friction smoothing and lateral friction (no skid).
    solver : str, optional
        Overrides ``control.solver`` (``rti``, ``sqp``, ``ipopt``).
    """

    def __init__(self, nominal: NominalModel, plan: Plan, control: ControlSpec,
                 settings: OptimizeSettings, solver: str | None = None):
        t0 = time.perf_counter()
        self.nominal, self.plan, self.control, self.settings = nominal, plan, control, settings
        self.solver_kind = solver or control.solver
        self.scheme = make_scheme(settings.scheme, settings.degree)
        self.N = control.intervals
        self.H = control.horizon
        self.h = self.H / self.N
        extent = max(1.0, float(np.abs(plan.z[:2]).max()))
        zs = np.array([extent, extent, 1.0, 1.0, 1.0, 0.5 * settings.current_bound, 0.5 * settings.current_bound])
        us = np.array([0.5 * settings.voltage_bound] * 2)
        self.scaling = Scaling(z=zs, u=us, T=self.H, tau_e=nominal.robot.electrical_time_constant)
        n1, n2, _ = nominal.robot.static_loads()
        self.lateral_limit = None if settings.lateral_friction is None else settings.lateral_friction * (n1 + n2)
        self.tr = Transcription(nominal.dyn, self.scheme, self.N, hold="linear", free=False,
                                scaling=self.scaling, path=None, lateral_bound=self.lateral_limit,
                                expand=True, voltage_reference=True)
        self.layout = self.tr.layout
        w = control.weights_or(settings)
        self.weights = (w.tracking, w.effort)
        self.lbg, self.ubg = self.tr.g_bounds()
        self._setup_solver()
        self.prev: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
        """The last good solution: (t0, point states (7, N, npts), end state (7,), knots
        (2, N + 1)), physical."""
        self._lam: tuple[np.ndarray, np.ndarray] | None = None
        self.setup_time_s = time.perf_counter() - t0

    def reset(self) -> None:
        """Forget the last solution: the next :meth:`step` starts from the plan."""
        self.prev = None
        self._lam = None

    # ---- solvers -----------------------------------------------------------------------
    def _setup_solver(self) -> None:
        """Build the solver of :attr:`solver_kind`: for ``rti`` the QP pieces, ``qrqp`` and
        the sparse QR of the equality-constrained step; for ``sqp`` and ``ipopt`` the NLP
        solver of the transcription."""
        kind = self.solver_kind
        if kind == "rti":
            self._pieces = self.tr.qp_functions()
            lay = self.layout
            w0 = np.zeros(lay.nw)
            p0 = np.zeros(self.tr.npar)
            g, J, _, Hf = self._pieces(w0, p0)
            self._H_sparsity = (Hf + ca.DM.eye(lay.nw)).sparsity()
            self._qp = ca.conic("mpc_qp", "qrqp", {"h": self._H_sparsity, "a": J.sparsity()},
                                {"print_iter": False, "print_header": False, "print_info": False,
                                 "error_on_fail": False})
            # the fast path: the equality-constrained step by one sparse QR (fixed: the
            # first state and the first voltage knot)
            lo, hi = self.bounds(np.zeros(7), np.zeros(2))
            self._fixed = np.flatnonzero(lo == hi)
            self._free = np.setdiff1d(np.arange(lay.nw), self._fixed)
            self._kkt = self.tr.kkt_function(self._fixed, QP_REGULARISATION)
            K, _, _, _ = self._kkt(w0, p0, np.zeros(self._fixed.size))
            self._linsol = ca.Linsol("mpc_kkt", "qr", K.sparsity())
            self._ineq = np.setdiff1d(np.arange(self.lbg.size), self.tr.equality_rows())
        elif kind == "sqp":
            self._nlp = self.tr.solver({
                "qpsol": "qrqp",
                "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                  "error_on_fail": False},
                "print_header": False, "print_iteration": False, "print_status": False,
                "print_time": False, "max_iter": SQP_MAX_ITER, "error_on_fail": False,
            }, plugin="sqpmethod")
        elif kind == "ipopt":
            opts = dict(DEFAULT_IPOPT)
            opts.update(IPOPT_WARM)
            opts["tol"] = self.settings.tolerance
            self._nlp = self.tr.solver({"ipopt": opts, "print_time": False, "error_on_fail": False})
        else:
            raise ValueError(f"solver: expected one of rti, sqp, ipopt, got {kind!r}")

    # ---- the horizon's grid ------------------------------------------------------------
    def point_times(self, t0: float) -> np.ndarray:
        """(npts, N) times of the collocation points of the horizon from t0 [s]."""
        return t0 + (np.arange(self.N)[None, :] + self.scheme.tau[:, None]) * self.h

    def knot_times(self, t0: float) -> np.ndarray:
        """(N + 1,) voltage knot times [s]."""
        return t0 + np.arange(self.N + 1) * self.h

    def parameters(self, t0: float) -> np.ndarray:
        """The NLP parameters of the horizon from ``t0`` [s]: the weights, eps [rad/s], H
        [s], then the nominal positions and the plan's voltages at the collocation points
        (scaled)."""
        sc = self.scaling
        tp = self.point_times(t0).T.ravel()  # interval-major, as the transcription's map
        P = self.plan.state(tp)[:2] / sc.z[:2, None]
        Ur = self.plan.voltages(tp).T / sc.u[:, None]
        head = [self.weights[0], self.weights[1], 0.0, 0.0, self.nominal.eps, self.H]
        return np.concatenate([head, P.T.ravel(), Ur.T.ravel()])

    # ---- decision vector ---------------------------------------------------------------
    def pack(self, Zp: np.ndarray, zend: np.ndarray, Uk: np.ndarray) -> np.ndarray:
        """Scaled w from physical point states (7, N, npts), the end state (7,) and the
        knots (2, N + 1)."""
        lay, sc, S = self.layout, self.scaling, self.scheme
        zs = sc.z[:, None]
        Zs = np.column_stack([Zp[:, :, 0], zend]) / zs
        if S.name == "hermite_simpson":
            Zi = Zp[:, :, 1] / zs
        else:
            Zi = (Zp[:, :, 1:] / zs[:, :, None]).transpose(2, 0, 1).reshape(lay.nz * (S.npts - 1), -1)
        return lay.join(Zs, Zi, Uk / sc.u[:, None], None)

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Inverse of :meth:`pack`: (point states (7, N, npts), end state (7,), knots
        (2, N + 1)), physical."""
        lay, sc, S, N = self.layout, self.scaling, self.scheme, self.N
        Zs, Zi, Uk, _ = lay.split(np.asarray(w, dtype=float))
        Zs = Zs * sc.z[:, None]
        if S.name == "hermite_simpson":
            Zp = np.stack([Zs[:, :N], Zi * sc.z[:, None], Zs[:, 1:]], axis=2)
        else:
            Zi3 = Zi.reshape(S.npts - 1, lay.nz, N)
            Zp = np.concatenate([Zs[:, :N, None], (Zi3 * sc.z[None, :, None]).transpose(1, 2, 0)], axis=2)
        return Zp, Zs[:, N].copy(), Uk * sc.u[:, None]

    def _states_at(self, t: np.ndarray) -> np.ndarray:
        """The previous solution's states (7, n) at times t, by its collocation polynomials;
        past its horizon the nominal trajectory plus the previous end's offset from it."""
        t_prev, Zp, zend, _ = self.prev
        S = self.scheme
        u = (t - t_prev) / self.h
        k = np.clip(np.floor(u).astype(int), 0, self.N - 1)
        loc = u - k
        # Lagrange basis of the interval's points at loc: (npts, n)
        tau = S.tau
        L = np.ones((tau.size, t.size))
        for j in range(tau.size):
            for r in range(tau.size):
                if r != j:
                    L[j] *= (loc - tau[r]) / (tau[j] - tau[r])
        out = np.einsum("jn,znj->zn", L, Zp[:, k, :])
        past = t > t_prev + self.H
        if past.any():
            off = zend - self.plan.state(np.array([t_prev + self.H]))[:, 0]
            out[:, past] = self.plan.state(t[past]) + off[:, None]
        return out

    def _voltages_at(self, t: np.ndarray) -> np.ndarray:
        """The previous solution's voltages (2, n) at times t (linear between its knots),
        past its horizon the plan's plus the previous last knot's offset from it."""
        t_prev, _, _, Uk = self.prev
        tk = self.knot_times(t_prev)
        out = np.vstack([np.interp(t, tk, Uk[k]) for k in range(2)])
        past = t > tk[-1]
        if past.any():
            off = Uk[:, -1] - self.plan.voltages(np.array([tk[-1]]))[0]
            out[:, past] = self.plan.voltages(t[past]).T + off[:, None]
        return np.clip(out, -self.settings.voltage_bound, self.settings.voltage_bound)

    def guess(self, t0: float) -> np.ndarray:
        """The first guess (scaled w) of the horizon from t0: the previous solution shifted,
        or the plan's nominal trajectory and voltages before the first solve."""
        tp = self.point_times(t0)  # (npts, N)
        flat = tp.T.ravel()
        tk = self.knot_times(t0)
        t_end = np.array([t0 + self.H])
        if self.prev is None:
            Zp = self.plan.state(flat)
            zend = self.plan.state(t_end)[:, 0]
            Uk = self.plan.voltages(tk).T
        else:
            Zp = self._states_at(flat)
            zend = self._states_at(t_end)[:, 0]
            Uk = self._voltages_at(tk)
        Zp = Zp.reshape(7, self.N, self.scheme.npts)
        return self.pack(Zp, zend, Uk)

    def bounds(self, z0: np.ndarray, U0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lbx, ubx) of the scaled w: the first state fixed to z0 (7,), the first knot to
        U0 (2,) [V], the current and voltage bounds elsewhere."""
        lay, sc, N, st = self.layout, self.scaling, self.N, self.settings
        inf = np.inf
        zlo, zhi = np.full(7, -inf), np.full(7, inf)
        zlo[5:7], zhi[5:7] = -st.current_bound, st.current_bound
        Zs_lo = np.tile((zlo / sc.z)[:, None], (1, N + 1))
        Zs_hi = np.tile((zhi / sc.z)[:, None], (1, N + 1))
        Zs_lo[:, 0] = Zs_hi[:, 0] = z0 / sc.z
        Zi_lo = np.tile(np.tile(zlo / sc.z, lay.nint)[:, None], (1, N))
        Zi_hi = np.tile(np.tile(zhi / sc.z, lay.nint)[:, None], (1, N))
        U_lo = np.full((2, N + 1), -st.voltage_bound) / sc.u[:, None]
        U_hi = np.full((2, N + 1), st.voltage_bound) / sc.u[:, None]
        U_lo[:, 0] = U_hi[:, 0] = U0 / sc.u
        return lay.join(Zs_lo, Zi_lo, U_lo, None), lay.join(Zs_hi, Zi_hi, U_hi, None)

    def qp_step(self, w0: np.ndarray, par: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
                fast: bool = True) -> tuple[np.ndarray, bool, str]:
        """One Gauss-Newton SQP step from the scaled ``w0`` (the ``rti`` solver's iteration).

        The equality-constrained step first (one sparse QR of its KKT system,
        :meth:`gaussopt.optimal.transcription.Transcription.kkt_function`); if it leaves a
        bound (a voltage, a current or the lateral force), or without ``fast``, the whole
        QP by ``qrqp``. Both give the QP's solution: without an active bound the
        equality-constrained step is it.

        Parameters
        ----------
        w0 : numpy.ndarray
            (nw,) the scaled decision vector the step starts from.
        par : numpy.ndarray
            The NLP parameters (:meth:`parameters`).
        lbx, ubx : numpy.ndarray
            (nw,) the scaled bounds (:meth:`bounds`).
        fast : bool, optional
            Try the equality-constrained step first (default True).

        Returns
        -------
        w : numpy.ndarray
            (nw,) the scaled decision vector after the step.
        ok : bool
            True if the step's QP was solved.
        status : str
            ``equality step``, or ``qrqp: `` and qrqp's return status.
        """
        if not fast:
            return self._full_qp(w0, par, lbx, ubx)
        d = (lbx - w0)[self._fixed]
        K, r, g, J = self._kkt(w0, par, d)
        x = np.array(self._linsol.solve(K, r)).ravel()
        dw = np.empty_like(w0)
        dw[self._fixed] = d
        dw[self._free] = x[: self._free.size]
        w = w0 + dw
        tol = 1e-9
        inside = bool(np.all(np.isfinite(w)) and np.all(w >= lbx - tol) and np.all(w <= ubx + tol))
        if inside and self._ineq.size:
            lin = np.array(g).ravel()[self._ineq] + np.array(J[self._ineq.tolist(), :] @ ca.DM(dw)).ravel()
            inside = bool(np.all(lin >= self.lbg[self._ineq] - tol) and np.all(lin <= self.ubg[self._ineq] + tol))
        if inside:
            return w, True, "equality step"
        return self._full_qp(w0, par, lbx, ubx)

    def _full_qp(self, w0, par, lbx, ubx) -> tuple[np.ndarray, bool, str]:
        """The whole QP by qrqp, from a cold start (under state noise, a start from the
        last period's multipliers gives steps that track about 3x worse than the QP's
        solution)."""
        g, J, gf, Hf = self._pieces(w0, par)
        H = Hf + QP_REGULARISATION * ca.DM.eye(self.layout.nw)
        g = np.array(g).ravel()
        sol = self._qp(h=H, g=gf, a=J, lba=self.lbg - g, uba=self.ubg - g, lbx=lbx - w0, ubx=ubx - w0)
        stats = self._qp.stats()
        ok = bool(stats.get("success", False))
        return w0 + np.array(sol["x"]).ravel(), ok, f"qrqp: {stats.get('return_status', 'unknown')}"

    # ---- one period --------------------------------------------------------------------
    def step(self, t0: float, z0: np.ndarray, U0: np.ndarray) -> MPCStep:
        """Plan the horizon [t0, t0 + H] from a state and the voltage in force.

        On success the solution becomes the next period's guess; on a failure the last good
        one stays (the caller keeps its voltages).

        Parameters
        ----------
        t0 : float
            The horizon's start [s].
        z0 : numpy.ndarray
            (7,) the (delay-predicted) reduced state at ``t0``.
        U0 : numpy.ndarray
            (2,) the voltages in force at ``t0`` [V]: the first knot.

        Returns
        -------
        MPCStep
            The knots (NaN on a failure) and how the solve went.
        """
        c0 = time.perf_counter()
        w0 = self.guess(t0)
        par = self.parameters(t0)
        lbx, ubx = self.bounds(np.asarray(z0, dtype=float), np.asarray(U0, dtype=float))
        objective = math.nan
        if self.solver_kind == "rti":
            w, ok, status = self.qp_step(w0, par, lbx, ubx)
            iterations = 1
        else:
            start: dict[str, Any] = {"x0": np.clip(w0, lbx, ubx)}
            if self.solver_kind == "ipopt" and self._lam is not None:
                start["lam_x0"], start["lam_g0"] = self._lam
            sol = self._nlp(p=par, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg, **start)
            stats = self._nlp.stats()
            status = str(stats.get("return_status", "unknown"))
            ok = bool(stats.get("success", False)) or status == "Solved_To_Acceptable_Level"
            w = np.array(sol["x"]).ravel()
            iterations = int(stats.get("iter_count", -1))
            objective = float(sol["f"])
            if ok:
                self._lam = (np.array(sol["lam_x"]).ravel(), np.array(sol["lam_g"]).ravel())
        ok = ok and bool(np.all(np.isfinite(w)))
        tk = self.knot_times(t0)
        if ok:
            Zp, zend, Uk = self.unpack(w)
            Uk = np.clip(Uk, -self.settings.voltage_bound, self.settings.voltage_bound)
            Uk[:, 0] = U0
            self.prev = (t0, Zp, zend, Uk)
        else:
            Uk = np.full((2, self.N + 1), math.nan)
        return MPCStep(success=ok, status=status, iterations=iterations, times=tk, U=Uk,
                       solve_time_s=time.perf_counter() - c0, objective=objective)
