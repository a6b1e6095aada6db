"""The first guess and the warm start of an optimisation.

The first guess is a kinematic inverse of the target: the speed, yaw rate and their rates
along the target (:meth:`gaussopt.optimal.targets.Target.reference`); the currents that give
those accelerations and the voltages that give those currents are solved from the same
reduced dynamics (they are affine in the currents and in the voltages). It is dynamically
consistent up to the discretisation, which is what lets IPOPT converge in a few
iterations. ``guess: simulation`` instead simulates these feedforward voltages open loop
and starts from the simulated states. A warm start interpolates a previous run's
trajectory onto the grid (or simulates its voltages).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ..problem.specs import VoltageSchedule
from .dynamics import PROGRESS, STATE_NAMES
from .replay import REPLAY_DT
from .result import OptimizeError


class OptimizerGuess:
    """The first guess, the warm start and the consistent start voltage of
    :class:`gaussopt.optimal.optimizer.Optimizer` (a base class of it: the methods read
    its ``settings``, ``target``, ``scheme``, ``dyn``, ``tr``, ``scaling``, ``problem``
    and ``simulator``)."""

    def _point_times(self, T: float) -> np.ndarray:
        """(npts, N) times of the interval points [s]."""
        N = self.settings.intervals
        h = T / N
        return (np.arange(N)[None, :] + self.scheme.tau[:, None]) * h

    def _knot_times(self, T: float) -> np.ndarray:
        N = self.settings.intervals
        n = N + 1 if self.settings.voltage_hold == "linear" else N
        return np.arange(n) * (T / N)

    def _inverse(self):
        """Functions of the kinematic inverse: (z, (Vdot, Omegadot)) -> i and
        (z, di/dt) -> U, from the reduced dynamics (affine in i and in U)."""
        if not hasattr(self, "_inv"):
            z = ca.SX.sym("z", 7)
            acc = ca.SX.sym("acc", 2)
            U = ca.SX.sym("U", 2)
            eps = self.settings.friction_smoothing
            f = self.dyn.f(z, U, eps)
            Bi = ca.jacobian(f[3:5], z[5:7])
            zi0 = ca.vertcat(z[:5], 0, 0)
            i = ca.solve(Bi, acc - self.dyn.f(zi0, U, eps)[3:5])
            i = ca.substitute(i, U, ca.DM.zeros(2))
            Bu = ca.jacobian(f[5:7], U)
            u = ca.solve(Bu, acc - self.dyn.f(z, ca.DM.zeros(2), eps)[5:7])
            self._inv = (ca.Function("inv_i", [z, acc], [i]), ca.Function("inv_U", [z, acc], [u]))
        return self._inv

    def _feedforward(self, t: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference reduced states (7, n) and feedforward voltages (2, n) at times t."""
        inv_i, inv_U = self._inverse()
        delta = 1e-4 * T

        def states(tt):
            ref = self.target.reference(tt, T if self.target.free else None)
            z = np.vstack([ref["x"], ref["y"], ref["psi"], ref["V"], ref["Omega"], 0 * tt, 0 * tt])
            acc = np.vstack([ref["Vdot"], ref["Omegadot"]])
            n = tt.size
            z[5:7] = np.array(inv_i.map(n)(z, acc))
            return z, ref

        z, _ = states(t)
        zp, _ = states(np.clip(t + delta, 0.0, T))
        zm, _ = states(np.clip(t - delta, 0.0, T))
        span = np.clip(t + delta, 0.0, T) - np.clip(t - delta, 0.0, T)
        didt = (zp[5:7] - zm[5:7]) / span
        U = np.array(inv_U.map(t.size)(z, didt))
        return z, U

    def initial_guess(self, T: float | None = None) -> np.ndarray:
        """The scaled decision vector of the first guess (see the module docstring)."""
        st = self.settings
        T = self.target.nominal_duration() if T is None else T
        tp = self._point_times(T)
        N = st.intervals
        tk = self._knot_times(T)
        zpts, _ = self._feedforward(tp.T.ravel(), T)
        zend, _ = self._feedforward(np.array([T]), T)
        _, Uk = self._feedforward(tk, T)
        Uk = np.clip(Uk, -st.voltage_bound, st.voltage_bound)
        if st.voltage_hold == "zero_order":
            # the knot value that holds over the interval: the feedforward at its middle
            _, Uk = self._feedforward(tk + 0.5 * T / N, T)
            Uk = np.clip(Uk, -st.voltage_bound, st.voltage_bound)
        npts = self.scheme.npts
        Zp = zpts.reshape(7, N, npts)  # (7, N, npts) from the (N*npts,) ordering
        if self.target.free:
            law = self.target.time_law(T)
            s, sd, _, _ = law(tp.T.ravel())
            Zp = np.concatenate([Zp, s.reshape(1, N, npts)], axis=0)
            zend = np.vstack([zend, [[1.0]]])
            Uk = np.vstack([Uk, law(tk)[1][None, :]])
        init = self._initial_z()
        Zp[:, 0, 0] = init
        if st.guess == "simulation":
            Zp, zend = self._simulated_states(Uk, T, Zp, zend)
        elif st.guess == "zero":  # for the benchmark: the initial state everywhere, U = 0
            Zp[:] = init[:, None, None]
            zend = init[:, None].copy()
            Uk = np.zeros_like(Uk)
        return self._pack(Zp, zend, Uk, T)

    def _pack(self, Zp, zend, Uk, T):
        """Scaled w from the physical point states (nz, N, npts), the end state, knots."""
        lay, sc, S = self.tr.layout, self.scaling, self.scheme
        nz = lay.nz
        zs = sc.z[:, None]
        Zs = np.column_stack([Zp[:, :, 0], zend[:, 0]]) / zs
        if S.name == "hermite_simpson":
            Zi = Zp[:, :, 1] / zs
        else:
            # column k of Zi stacks the interior point states z_k1, z_k2, ... (point-major)
            Zi = (Zp[:, :, 1:] / zs[:, :, None]).transpose(2, 0, 1).reshape(nz * (S.npts - 1), -1)
        Ut = Uk / sc.u[:, None]
        return lay.join(Zs, Zi, Ut, T / sc.T if self.target.free else None)

    def _initial_z(self) -> np.ndarray:
        ini = self.problem.initial
        z = np.array([ini.x, ini.y, ini.psi, ini.V, ini.Omega, ini.i1, ini.i2])
        return np.append(z, 0.0) if self.target.free else z

    def _simulated_states(self, Uk, T, Zp, zend):
        sched = VoltageSchedule(tuple(self._knot_times(T)), tuple(Uk[0]), tuple(Uk[1]), hold=self.settings.voltage_hold)
        res = self.simulator.run(self.problem.initial, sched, T, REPLAY_DT)
        if not res.success:
            return Zp, zend
        c = res.columns()
        tp = self._point_times(T)
        out = Zp.copy()
        for k, name in enumerate(STATE_NAMES):
            out[k] = np.interp(tp, c["t"], c[name]).T
        zend = zend.copy()
        for k, name in enumerate(STATE_NAMES):
            zend[k, 0] = c[name][-1]
        return out, zend

    def guess_from_run(self, run: dict[str, Any]) -> np.ndarray:
        """A warm start from a previous run (:func:`read_warm_start`): its trajectory
        interpolated onto this grid, or, without one, the simulation of its voltages."""
        knots, hold = run["knots"], run["hold"]
        traj = run.get("trajectory")
        T = self.target.nominal_duration()
        if self.target.free and traj is not None:
            T = float(traj["t"][-1])
        sched = VoltageSchedule(tuple(knots["t"]), tuple(knots["U1"]), tuple(knots["U2"]), hold=hold)
        tk = self._knot_times(T)
        if self.settings.voltage_hold == "zero_order":
            tk = tk + 0.5 * T / self.settings.intervals
        Uk = np.array([sched.at(t) for t in tk]).T
        tp = self._point_times(T)
        N, npts = self.settings.intervals, self.scheme.npts
        nz = self.tr.layout.nz
        Zp = np.zeros((nz, N, npts))
        zend = np.zeros((nz, 1))
        if traj is not None and all(n in traj for n in STATE_NAMES) and (not self.target.free or "s" in traj):
            names = list(STATE_NAMES) + ([PROGRESS] if self.target.free else [])
            for k, n in enumerate(names):
                Zp[k] = np.interp(tp, traj["t"], traj[n]).T
                zend[k, 0] = np.interp(T, traj["t"], traj[n])
            if self.target.free:
                ds = np.gradient(traj["s"], traj["t"])
                Uk = np.vstack([Uk, np.interp(self._knot_times(T), traj["t"], ds)])
        else:
            if self.target.free:
                raise OptimizeError("a warm start of a free-timing problem needs the trajectory.csv (with its s column)")
            Zp, zend = self._simulated_states(Uk, T, Zp, zend)
        Zp[:, 0, 0] = self._initial_z()
        return self._pack(Zp, zend, Uk, T)

    def consistent_start_voltage(self) -> np.ndarray:
        """U(0) (2,) [V] with di/dt = 0 at t = 0 from the initial state: R i + n c phi'.

        With a linear hold the first knot is fixed to it. Any other value starts an
        L/R = 5 ms current transient at t = 0 that no collocation polynomial on an
        interval of a tenth of a second can represent (the replay would see it)."""
        z = self._initial_z()[:7]
        inv_U = self._inverse()[1]
        return np.array(inv_U(z, np.zeros(2))).ravel()
