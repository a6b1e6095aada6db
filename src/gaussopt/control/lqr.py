"""A time-varying LQR about the plan: the controller's model linearised along the plan's
nominal trajectory, one backward Riccati recursion, then a gain per control period.

The voltages are ramped (continuous, linear over each period), so the input of period k
is the correction at its end: over [s_k, s_k + P] (s_k = t_k + delay, P the period)

    U(t) = U_plan(t) + dv_k + (t - s_k) / P (dv_(k+1) - dv_k),

with dv_k, the correction in force at s_k, known. The discrete model of the deviation
from the nominal trajectory dz_k = z(s_k) - z_nom(s_k) is then, to first order,

    dz_(k+1) = A_k dz_k + Ba_k dv_k + Bb_k dv_(k+1),

where A_k = d Phi / dz, Ba_k, Bb_k = d Phi / d(dv at the period's start, end) are the
Jacobians of Phi, the flow of the reduced dynamics over the period (RK4 of
:attr:`gaussopt.optimal.dynamics.ReducedDynamics.f`, the step QP's KKT dynamics, by
CasADi's automatic differentiation, :func:`gaussopt.optimal.flow.build_flow`).
With the augmented state xi_k = (dz_k, dv_k) (9,) and the input u_k = dv_(k+1):

    xi_(k+1) = [[A_k, Ba_k], [0, 0]] xi_k + [[Bb_k], [I]] u_k.

The stage cost is the ``optimize`` objective over one period, P (tracking |dp|^2 +
effort |dv|^2) on xi and P effort |u|^2 on u. The Riccati recursion runs backwards once
over the plan, from the terminal weight Q; the law is

    dv_(k+1) = -K_k xi_k,   U(s_k + P) = U_plan(s_k + P) + dv_(k+1),

saturated at the voltage bound, each motor's voltage clipped; the correction carried on to
the next period (dv_(k+1) in xi_(k+1)) is the saturated one, so that no correction that was
not applied is remembered (the anti-windup). A constrained variant, the u in the voltage
box that minimises the one-step cost plus the cost-to-go (a two-variable box QP), keeps
the direction of a clipped correction; it tracks no better than the clipping on the
bound-limited and slipping cases of ``tests/test_track_judged.py`` (rms 134 against
122 mm, and 161 against 160 mm), so the law is the clipped one.

The position error the gain sees is at most :data:`ERROR_RADIUS` long (a longer one is
scaled down, its direction kept). The law is linear in the error, and the linearisation
along the plan describes the robot near the plan only: a robot that has fallen behind by
a metre (a payload the plan did not know, slip, a voltage bound that leaves no margin)
would otherwise be asked for voltages far past the bound, both motors saturate, the
heading is no longer controlled, and the error grows without end. With the radius the
demand stays that of a 5 cm error, which the bound can mostly serve, and the robot closes
the gap at that pace. Below the radius the law is the LQR's own.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..problem.specs import ControlSpec, OptimizeSettings
from .mpc import MPCStep
from .plan import NominalModel, Plan

NZ = 7
"""Reduced state size."""

ERROR_RADIUS = 0.05
"""The largest position error [m] the gain sees: a larger one is scaled down to this
length, its direction kept (see the module docstring)."""


class LQR:
    """Build once (linearisation along the plan and the Riccati recursion), then
    :meth:`step` every period.

    Parameters
    ----------
    nominal : NominalModel
        The controller's model, linearised along the plan.
    plan : Plan
        Tracked: its nominal trajectory and voltages are the references.
    control : ControlSpec
        ``period``, ``delay``, ``weights``.
    settings : OptimizeSettings
        The voltage bound and (default) weights.
    """

    def __init__(self, nominal: NominalModel, plan: Plan, control: ControlSpec, settings: OptimizeSettings):
        t0 = time.perf_counter()
        self.nominal, self.plan, self.control, self.settings = nominal, plan, control, settings
        self.P = control.period
        self.delay = control.delay
        self.K_count = max(int(math.ceil(plan.duration / self.P - 1e-9)), 1)
        w = control.weights_or(settings)
        self.weights = (w.tracking, w.effort)
        self.A, self.Ba, self.Bb = self._linearise()
        self.gains = self._riccati()
        """(K, 2, 9): the gain of each period."""
        self.setup_time_s = time.perf_counter() - t0

    def instants(self) -> np.ndarray:
        """(K,) the period starts s_k = k P + delay [s]."""
        return np.arange(self.K_count) * self.P + self.delay

    def _linearise(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A (K, 7, 7), Ba (K, 7, 2), Bb (K, 7, 2) along the nominal trajectory, by the
        flow's Jacobian mapped over the periods (one call)."""
        s = self.instants()
        K, P = self.K_count, self.P
        m = self.nominal.substeps(P)
        frac = np.arange(m + 1) / m
        tn = s[:, None] + P * frac[None, :]  # (K, m + 1) substep nodes
        U = self.plan.voltages(tn.ravel()).reshape(K, m + 1, 2)  # [k, j, motor]
        Z = self.plan.state(s)  # (7, K)
        jac = self.nominal.flow(m).jacobian.map(K)
        # the calls side by side: U of period k is the block (2, m + 1) k
        _, dz, dU = jac(Z, U.transpose(2, 0, 1).reshape(2, -1), np.full((1, K), P),
                        np.full((1, K), self.nominal.eps))
        dz = np.array(dz).reshape(NZ, K, NZ).transpose(1, 0, 2)  # (K, 7, 7)
        dU = np.array(dU).reshape(NZ, K, 2 * (m + 1)).transpose(1, 0, 2)  # (K, 7, 2 (m + 1))
        dU = dU.reshape(K, NZ, m + 1, 2)  # column 2 j + motor
        Ba = np.einsum("kzjm,j->kzm", dU, 1.0 - frac)
        Bb = np.einsum("kzjm,j->kzm", dU, frac)
        return dz, Ba, Bb

    def _riccati(self) -> np.ndarray:
        """The gains (K, 2, 9) of the backward Riccati recursion from the terminal weight Q."""
        wt, we = self.weights
        P = self.P
        q = np.zeros(NZ + 2)
        q[0:2] = wt * P
        q[NZ:] = we * P
        Q = np.diag(q)
        R = we * P * np.eye(2)
        S = Q.copy()
        gains = np.zeros((self.K_count, 2, NZ + 2))
        for k in range(self.K_count - 1, -1, -1):
            A = np.zeros((NZ + 2, NZ + 2))
            A[:NZ, :NZ] = self.A[k]
            A[:NZ, NZ:] = self.Ba[k]
            B = np.zeros((NZ + 2, 2))
            B[:NZ] = self.Bb[k]
            B[NZ:] = np.eye(2)
            BS = B.T @ S
            G = np.linalg.solve(R + BS @ B, BS @ A)
            gains[k] = G
            S = Q + A.T @ S @ (A - B @ G)
            S = 0.5 * (S + S.T)
        return gains

    def reset(self) -> None:
        """Nothing to forget between runs (the gains depend on the plan only)."""

    def step(self, s: float, z: np.ndarray, U_now: np.ndarray) -> MPCStep:
        """The command from ``s`` on: knots at s and s + P, and the plan's knots in between
        and for one more period (the correction held after s + P).

        Parameters
        ----------
        s : float
            The period's start [s] (a control instant plus the delay).
        z : numpy.ndarray
            (7,) the (delay-predicted) reduced state at ``s``.
        U_now : numpy.ndarray
            (2,) the voltages in force at ``s`` [V].

        Returns
        -------
        MPCStep
            The knots, with status ``lqr`` (``non-finite gain`` if a voltage is not finite).
        """
        c0 = time.perf_counter()
        P, bound = self.P, self.settings.voltage_bound
        k = int(np.clip(round((s - self.delay) / P), 0, self.K_count - 1))
        dz = np.asarray(z, dtype=float) - self.plan.state(np.array([s]))[:, 0]
        dv = np.asarray(U_now, dtype=float) - self.plan.voltages(np.array([s]))[0]
        r = math.hypot(dz[0], dz[1])
        if r > ERROR_RADIUS:
            dz[0:2] *= ERROR_RADIUS / r
        u = -self.gains[k] @ np.concatenate([dz, dv])
        end = s + P
        U_plan_end = self.plan.voltages(np.array([end]))[0]
        U_end = np.clip(U_plan_end + u, -bound, bound)
        dv_end = U_end - U_plan_end
        pk = np.asarray(self.plan.schedule.times)
        inner = pk[(pk > s) & (pk < end)]
        after = pk[(pk > end) & (pk < end + P)]
        times = np.concatenate([[s], inner, [end], after, [end + P]])
        frac = np.clip((times - s) / P, 0.0, 1.0)[:, None]
        U = self.plan.voltages(times) + dv[None, :] + frac * (dv_end - dv)[None, :]
        U = np.clip(U, -bound, bound)
        U[0] = U_now
        U[times == end] = U_end
        ok = bool(np.all(np.isfinite(U)))
        return MPCStep(success=ok, status="lqr" if ok else "non-finite gain", iterations=0,
                       times=times, U=U.T, solve_time_s=time.perf_counter() - c0)
