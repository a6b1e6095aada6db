"""The decoding of an optimisation's solution: the trajectory on its grid, the
objective's terms, the constraint violations, the lateral force, and the hint on a
failure."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model.state import wheel_rates
from ..problem.specs import OptimizeSettings
from .dynamics import STATE_NAMES
from .result import OptimizeResult

OBJECTIVE_TERMS = ("tracking", "effort", "energy", "final_time")
"""The terms of the objective, in the order of
:attr:`gaussopt.optimal.transcription.Transcription.eval_terms`."""


class OptimizerDecode:
    """The result of a solve of :class:`gaussopt.optimal.optimizer.Optimizer` (a base class
    of it: the methods read its ``settings``, ``scheme``, ``tr``, ``scaling``, ``robot``,
    ``problem``, ``target``, ``dyn`` and ``lateral_limit``)."""

    def _unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Physical (point states (nz, N, npts), interval-start states (nz, N + 1), knots
        (nu, nknots), T) of a scaled decision vector: the inverse of :meth:`_pack`."""
        lay, sc, S, N = self.tr.layout, self.scaling, self.scheme, self.settings.intervals
        Zs, Zi, Uk, Tv = lay.split(w)
        T = float(Tv * sc.T) if self.target.free else self.target.nominal_duration()
        Zs = Zs * sc.z[:, None]
        Uk = Uk * sc.u[:, None]
        if S.name == "hermite_simpson":
            Zp = np.stack([Zs[:, :N], Zi * sc.z[:, None], Zs[:, 1:]], axis=2)
        else:
            Zi3 = Zi.reshape(S.npts - 1, lay.nz, N)
            Zp = np.concatenate([Zs[:, :N, None], (Zi3 * sc.z[None, :, None]).transpose(1, 2, 0)], axis=2)
        return Zp, Zs, Uk, T

    def _point_voltages(self, Uk: np.ndarray) -> np.ndarray:
        """The voltages (and the progress rate) at the points (nu, N, npts) of the knots."""
        S, N = self.scheme, self.settings.intervals
        if self.settings.voltage_hold == "linear":
            Ua, Ub = Uk[:, :N], Uk[:, 1:]
            return Ua[:, :, None] + S.tau[None, None, :] * (Ub - Ua)[:, :, None]
        return np.repeat(Uk[:, :, None], S.npts, axis=2)

    def _wheel_angles(self, phid: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """The wheel angles at the points (2, N, npts) and at the end (2,), by quadrature of
        the collocation polynomial of the wheel rates ``phid`` (2, N, npts)."""
        S, N = self.scheme, self.settings.intervals
        ini = self.problem.initial
        phi = np.zeros((2, N, S.npts))
        start = np.array([ini.phi1, ini.phi2])
        for k in range(N):
            phi[:, k, :] = start[:, None] + h * phid[:, k, :] @ S.Lint.T
            start = start + h * phid[:, k, :] @ S.B
        return phi, start

    def _quadrature_weights(self, h: float) -> np.ndarray:
        """The quadrature weights of the grid's rows (the time integral of a row quantity):
        the scheme's weights, the tau = 1 point's added to the next interval's start."""
        S, N = self.scheme, self.settings.intervals
        keep = S.tau < 1.0
        qw_rows = np.tile(h * S.B, (N, 1))[:, keep].ravel()
        end_w = 0.0
        if not keep[-1]:
            add = h * S.B[-1]
            qw_rows = qw_rows.reshape(N, -1)
            qw_rows[1:, 0] += add
            end_w = add
            qw_rows = qw_rows.ravel()
        return np.append(qw_rows, end_w)

    def _grid(self, Zp, Zs, Uk, Up, T: float) -> dict[str, np.ndarray]:
        """The trajectory on the grid's rows: every point with tau < 1, then the final
        state."""
        S, N = self.scheme, self.settings.intervals
        h = T / N
        tp = (np.arange(N)[:, None] + S.tau[None, :]) * h  # (N, npts)
        l, r = self.robot.wheels.half_track, self.robot.wheels.radius
        phi, phi_end = self._wheel_angles(np.stack(wheel_rates(Zp[3], Zp[4], l, r)), h)
        keep = S.tau < 1.0

        def rows(A, end):
            return np.append(A[:, keep].ravel(), end)

        z_end = Zs[:, N]
        grid = {"t": np.append(tp[:, keep].ravel(), T)}
        for k, name in enumerate(STATE_NAMES):
            grid[name] = rows(Zp[k], z_end[k])
        grid["phi1"] = rows(phi[0], phi_end[0])
        grid["phi2"] = rows(phi[1], phi_end[1])
        U_end = Uk[:, -1]
        grid["U1"] = rows(Up[0], U_end[0])
        grid["U2"] = rows(Up[1], U_end[1])
        grid["phi1dot"], grid["phi2dot"] = wheel_rates(grid["V"], grid["Omega"], l, r)
        if self.target.free:
            s_pts = np.append(Zp[7][:, keep].ravel(), z_end[7])
            grid["s"] = s_pts
            ref = self.target.sample_path(np.clip(s_pts, 0.0, 1.0))
        else:
            ref = self.target.position(grid["t"])
        grid["x_ref"], grid["y_ref"] = ref[:, 0], ref[:, 1]
        grid["quad_weight"] = self._quadrature_weights(h)
        return grid

    def _violations(self, w, par, lbg, ubg, lbx, ubx, h: float) -> tuple[float, dict[str, Any]]:
        """The largest violation of a bound of g or w, and where it is."""
        g = np.array(self.tr.eval_g(w, par)).ravel()
        viol_g = np.maximum(lbg - g, 0.0) + np.maximum(g - ubg, 0.0)
        viol_x = np.maximum(lbx - w, 0.0) + np.maximum(w - ubx, 0.0)
        max_v = float(max(viol_g.max(initial=0.0), viol_x.max(initial=0.0)))
        most: dict[str, Any] = {}
        if viol_g.size and viol_g.max() >= viol_x.max(initial=0.0):
            i = int(np.argmax(viol_g))
            grp, k, comp = self.tr.row_names()[i]
            fac, units = self.tr.row_scale(h)
            most = {"group": grp, "interval": k, "component": comp, "violation": float(viol_g[i]),
                    "violation_si": float(viol_g[i] * fac[i]), "unit": units[i], "t_s": float(k * h)}
        elif viol_x.size:
            most = {"group": "variable bound", "index": int(np.argmax(viol_x)), "violation": float(viol_x.max())}
        return max_v, most

    def _lateral(self, Zp, Up, T: float):
        """The lateral force at the collocated points and their times, or (None, None)
        without the no-skid constraint."""
        if self.lateral_limit is None:
            return None, None
        S, N = self.scheme, self.settings.intervals
        idx = list(S.collocated)
        zc = Zp[:7][:, :, idx].reshape(7, -1)
        uc = Up[:2, :, idx].reshape(2, -1)  # (free timing: row 2 is the progress rate)
        lat = np.array(self.dyn.lateral.map(zc.shape[1])(zc, uc, self.settings.friction_smoothing)).ravel()
        tp = (np.arange(N)[:, None] + S.tau[None, :]) * (T / N)
        return lat, tp[:, idx].ravel()

    def _result(self, w, par, stats, solve_time, lbg, ubg, lbx, ubx) -> OptimizeResult:
        st, S, N = self.settings, self.scheme, self.settings.intervals
        Zp, Zs, Uk, T = self._unpack(w)
        h = T / N
        Up = self._point_voltages(Uk)
        grid = self._grid(Zp, Zs, Uk, Up, T)
        knots = {"t": np.arange(Uk.shape[1]) * h, "U1": Uk[0].copy(), "U2": Uk[1].copy()}
        max_v, most = self._violations(w, par, lbg, ubg, lbx, ubx, h)
        terms = {k: float(v) for k, v in zip(OBJECTIVE_TERMS, np.array(self.tr.eval_terms(w, par)).ravel())}
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False)) or status == "Solved_To_Acceptable_Level"
        lat, lat_t = self._lateral(Zp, Up, T)
        res = OptimizeResult(
            name=self.problem.name, success=success, status=status,
            iterations=int(stats.get("iter_count", -1)), solve_time_s=solve_time,
            setup_time_s=self.setup_time_s, objective=float(self.tr.eval_f(w, par)[0]),
            objective_terms=terms, grid=grid, knots=knots, hold=st.voltage_hold, duration=T,
            settings=st, scheme=S.name, degree=S.degree, intervals=N, w=w, max_violation=max_v,
            most_violated=most, lateral=lat, lateral_t=lat_t, lateral_limit=self.lateral_limit,
            ipopt_options=dict(self.ipopt_options), source=self.problem.source,
            problem=self.problem.raw, ipopt_status=status,
            target=self.target.describe(), target_path=self.target.sample_path(np.linspace(0.0, 1.0, 2001)),
        )
        if not success:
            res.hint = failure_hint(status, most, st)
        return res

def failure_hint(status: str, most: dict[str, Any], st: OptimizeSettings) -> str:
    """A one-line hint for an IPOPT failure."""
    grp = most.get("group", "")
    if "lateral" in grp:
        return ("the no-skid limit cannot be met along the target: raise lateral_friction, "
                "or slow the target down (longer duration, wider turns)")
    if grp.startswith("collocation") or grp == "continuity":
        comp = most.get("component", "")
        if comp in ("i1", "i2"):
            return (f"the current dynamics cannot be met near t = {most.get('t_s', 0):.3g} s: the "
                    f"voltage ({st.voltage_bound:g} V) or current ({st.current_bound:g} A) bound "
                    "may be too tight for the target; raise them or slow the target down")
        return ("the dynamics cannot be met with the bounds: raise voltage_bound/current_bound, "
                "lengthen the duration, drop final-state constraints, or use more intervals")
    if status == "Maximum_Iterations_Exceeded":
        return "raise optimize.max_iterations, or warm-start from this result (--warm-start)"
    if "Infeasible" in status:
        return ("the constraints admit no solution: check the initial state against the target's "
                "start, the final-state constraints and the bounds")
    return "check the bounds and the target; try more intervals or a warm start"
