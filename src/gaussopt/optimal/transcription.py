"""The NLP of one optimisation: direct collocation of the reduced dynamics.

The decision vector holds the scaled point states of every interval, the voltage knots
and, for free timing, the duration (:class:`Layout`). The rows are the collocation and
continuity rows of each interval (:func:`defect_rows`, shared with the fit of
:mod:`gaussopt.estimation.fit`) and the lateral-force rows; the objective is the quadrature
of the tracking, effort and energy integrands over the points (its terms apart:
:attr:`Transcription.eval_terms`).

Scaling. Decision variables are scaled to order one (positions by the target's extent,
speeds by 1, currents by half their bound, voltages by half their bound). The collocation
rows are written as ``sum_j C_jr z~_j - h f~(z_r)`` (in units of each state's scale), and
the current rows are multiplied by ``tau_e / h`` (tau_e = L/R): they then read as the
circuit equation ``tau_e di~/dt = (U - R i - n c phi')/(R i_scale)``, a voltage balance of
order one whose Jacobian entries are O(1) instead of O(h R / L) = O(40).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .dynamics import PROGRESS, STATE_NAMES, STATE_UNITS, ReducedDynamics
from .schemes import Scheme


@dataclass(frozen=True)
class Layout:
    """Where things are in the decision vector w and the constraint vector g."""

    N: int
    nz: int
    nu: int
    nint: int
    """Interior point states per interval."""
    nknots: int
    """Number of control knots (N + 1 for linear hold, N for zero-order hold)."""
    free: bool
    n_path: int
    """Path-constraint rows per interval (lateral force at the collocated points)."""
    n_defect: int
    """Equality rows per interval."""

    @property
    def block(self) -> int:
        return self.nz * (1 + self.nint) + self.nu

    @property
    def nw(self) -> int:
        tail = self.nz + (self.nu if self.nknots == self.N + 1 else 0)
        return self.block * self.N + tail + (1 if self.free else 0)

    @property
    def rows(self) -> int:
        return self.n_defect + self.n_path

    def split(self, w):
        """(Zstart (nz, N+1), Zint (nz*nint, N), Uk (nu, nknots), T or None) from w
        (numpy or CasADi)."""
        N, nz, nu, nb = self.N, self.nz, self.nu, self.block
        body = ca.reshape(w[: nb * N], nb, N) if not isinstance(w, np.ndarray) else w[: nb * N].reshape(N, nb).T
        tail = w[nb * N:]
        cat = ca.horzcat if not isinstance(w, np.ndarray) else (lambda *a: np.column_stack(a))
        Zs = cat(body[:nz, :], tail[:nz])
        Zi = body[nz: nz * (1 + self.nint), :]
        if self.nknots == N + 1:
            Uk = cat(body[nz * (1 + self.nint):, :], tail[nz: nz + nu])
        else:
            Uk = body[nz * (1 + self.nint):, :]
        T = tail[-1] if self.free else None
        return Zs, Zi, Uk, T

    def join(self, Zs: np.ndarray, Zi: np.ndarray, Uk: np.ndarray, T: float | None) -> np.ndarray:
        """Inverse of :meth:`split` (numpy)."""
        N = self.N
        body = np.vstack([Zs[:, :N], Zi, Uk[:, :N]])
        parts = [body.T.ravel(), Zs[:, N]]
        if self.nknots == N + 1:
            parts.append(Uk[:, N])
        if self.free:
            parts.append([T])
        return np.concatenate(parts)


@dataclass(frozen=True)
class Scaling:
    """Scales [SI units] of the decision variables: physical = scale * scaled."""

    z: np.ndarray
    """(nz,)"""
    u: np.ndarray
    """(nu,)"""
    T: float
    """[s] (free timing)"""
    tau_e: float | None
    """L/R [s]: the current rows are multiplied by min(1, tau_e / h); None: rows unscaled."""



# ---- the defect rows of one interval, shared by the optimisation and the fit ----------------

CURRENT_STATES = (5, 6)
"""Positions of the currents i1, i2 in the reduced state."""


def row_weights(nz: int, tau_e: float | None, h):
    """The weights rho (nz,) of an interval's defect rows: 1 for the mechanical rows,
    ``min(1, tau_e / h)`` for the current rows (see the module docstring); all 1 when
    ``tau_e`` is None (unscaled rows). ``h`` [s] is a number or a CasADi expression."""
    if tau_e is None:
        return ca.DM.ones(nz)
    cur = ca.DM([1.0 if k in CURRENT_STATES else 0.0 for k in range(nz)])
    return (1 - cur) + cur * ca.fmin(1.0, tau_e / h)


def defect_rows(scheme: Scheme, Zt, z1, F: dict, h, rho) -> list:
    """The defect rows of one interval (each (nz,), in units of the states' scales).

    Parameters
    ----------
    scheme : Scheme
    Zt : (nz, npts) CasADi
        The scaled point states of the interval (for Hermite-Simpson the last is ``z1``).
    z1 : (nz,) CasADi
        The scaled start of the next interval.
    F : dict
        The scaled derivatives ``f(z_r) / scale`` at the collocated points r.
    h : the interval's length [s].
    rho : (nz,) the row weights (:func:`row_weights`).

    Returns
    -------
    list of (nz,) CasADi columns: for Hermite-Simpson the Hermite midpoint and the Simpson
    rows (weighted); else one collocation row per collocated point (weighted) and the
    continuity row ``z1 - sum_j D_j z_j``.
    """
    rows = []
    if scheme.name == "hermite_simpson":
        fk, fm, fn = F[0], F[1], F[2]
        mid = Zt[:, 1] - 0.5 * (Zt[:, 0] + Zt[:, 2]) - h / 8 * (fk - fn)
        simpson = Zt[:, 2] - Zt[:, 0] - h / 6 * (fk + 4 * fm + fn)
        rows += [rho * mid, rho * simpson]
    else:
        for r in scheme.collocated:
            dz = Zt @ ca.DM(scheme.C[:, r])
            rows.append(rho * (dz - h * F[r]))
        rows.append(z1 - Zt @ ca.DM(scheme.D))
    return rows


def defect_count(scheme: Scheme, nz: int) -> int:
    """Number of defect rows of one interval."""
    return nz * 2 if scheme.name == "hermite_simpson" else nz * scheme.npts


def defect_row_names(scheme: Scheme, names) -> list[tuple[str, str]]:
    """(group, component) of each defect row of one interval, in the order of
    :func:`defect_rows`."""
    if scheme.name == "hermite_simpson":
        return ([("collocation (Hermite midpoint)", n) for n in names]
                + [("collocation (Simpson)", n) for n in names])
    per = [(f"collocation (point {r})", n) for r in scheme.collocated for n in names]
    return per + [("continuity", n) for n in names]


def defect_row_factors(scheme: Scheme, scale: np.ndarray, tau_e: float | None, h: float) -> np.ndarray:
    """Factors (one interval's defect rows) that turn the rows back into state units: the
    states' scales over the row weights (:func:`row_weights`; the continuity row is not
    weighted)."""
    nz = scale.size
    rho = np.array(row_weights(nz, tau_e, float(h)), dtype=float).ravel()
    fac = scale.astype(float)
    n_blocks = defect_count(scheme, nz) // nz
    out = []
    for b in range(n_blocks):
        last = b == n_blocks - 1 and scheme.name != "hermite_simpson"
        out += list(fac if last else fac / rho)
    return np.array(out)


class Transcription:
    """The NLP of one optimisation: built once for a robot, a scheme, N and the options
    that change its structure; the target references, weights, bounds and the initial
    guess are inputs of each solve.

    Parameters of the NLP (``p``): the weights (tracking, effort, energy, final_time), the
    friction-sign width eps [rad/s], then for fixed timing the duration T and the reference
    positions (2, npts, N) (scaled), and with ``voltage_reference`` the reference voltages
    (2, npts, N) (scaled).

    ``voltage_reference`` (fixed timing only; the closed-loop MPC of
    :mod:`gaussopt.control.mpc`): the effort term penalises the voltages' distance from
    reference voltages, ``effort * int |U - U_ref|^2 dt``, instead of ``|U|^2``, so that a
    short horizon that tracks a plan has the plan as its optimum.
    """

    def __init__(self, dyn: ReducedDynamics, scheme: Scheme, N: int, *, hold: str, free: bool,
                 scaling: Scaling, path: ca.Function | None, lateral_bound: float | None,
                 expand: bool = False, map_mode: str = "serial", voltage_reference: bool = False):
        self.dyn, self.scheme, self.N, self.hold, self.free = dyn, scheme, N, hold, free
        if voltage_reference and free:
            raise ValueError("voltage_reference: a fixed-timing transcription only")
        self.voltage_reference = voltage_reference
        self.scaling = scaling
        nz = 8 if free else 7
        nu = 3 if free else 2
        self.lateral_bound = lateral_bound
        ncol = len(scheme.collocated)
        n_defect = defect_count(scheme, nz)
        self.layout = Layout(
            N=N, nz=nz, nu=nu, nint=scheme.interior, nknots=N + 1 if hold == "linear" else N,
            free=free, n_path=ncol if lateral_bound is not None else 0, n_defect=n_defect,
        )
        self.interval, self.interval_terms = self._interval_functions(path)
        self._build_nlp(expand, map_mode)

    # ---- one interval ------------------------------------------------------------------
    def _interval_functions(self, path) -> tuple[ca.Function, ca.Function]:
        """The interval's rows and objective ``(...) -> (g, J)``, and the objective's terms
        ``(...) -> (tracking, effort, energy)`` (3,) from the same integrands."""
        sc, lay, S = self.scaling, self.layout, self.scheme
        nz, nu = lay.nz, lay.nu
        zs = ca.DM(sc.z)
        us = ca.DM(sc.u)
        z0 = ca.SX.sym("z0", nz)
        Zi = ca.SX.sym("Zi", nz, lay.nint)
        z1 = ca.SX.sym("z1", nz)
        ua = ca.SX.sym("ua", nu)
        ub = ca.SX.sym("ub", nu)
        h = ca.SX.sym("h")
        ref = ca.SX.sym("ref", 2, S.npts)
        wts = ca.SX.sym("w", 4)  # tracking, effort, energy (final time is outside)
        eps = ca.SX.sym("eps")  # the friction-sign width [rad/s]
        uref = ca.SX.sym("uref", 2, S.npts) if self.voltage_reference else None  # scaled
        # the point states, scaled and physical
        if S.name == "hermite_simpson":
            Zt = ca.horzcat(z0, Zi, z1)
        else:
            Zt = ca.horzcat(z0, Zi)
        Z = ca.diag(zs) @ Zt
        # controls at the points
        U = []
        for j in range(S.npts):
            tj = float(S.tau[j])
            u = ua if self.hold == "zero_order" else ua + tj * (ub - ua)
            U.append(ca.diag(us) @ u)
        # dynamics at the collocated points
        F = {}
        for r in S.collocated:
            zr = Z[:, r]
            fr = self.dyn.f(zr[:7], U[r][:2], eps)
            if self.free:
                fr = ca.vertcat(fr, U[r][2])
            F[r] = fr / zs  # scaled derivative
        rows = defect_rows(S, Zt, z1, F, h, row_weights(nz, sc.tau_e, h))
        path_rows = []
        if self.lateral_bound is not None:
            for r in S.collocated:
                path_rows.append(self.dyn.lateral(Z[:7, r], U[r][:2], eps) / self.lateral_bound)
        # objective: quadrature over the points
        J = 0
        terms = ca.SX.zeros(3)
        for j in range(S.npts):
            if S.B[j] == 0.0:
                continue
            pos = Z[0:2, j]
            if self.free:
                pref = path(Z[7, j])
            else:
                pref = ca.diag(zs[0:2]) @ ref[:, j]
            e = pos - pref
            Uj = U[j][:2]
            dU = Uj if uref is None else Uj - ca.diag(us[:2]) @ uref[:, j]
            parts = (wts[0] * ca.sumsqr(e), wts[1] * ca.sumsqr(dU), wts[2] * self.dyn.power(Z[:7, j], Uj, eps))
            J += h * float(S.B[j]) * (parts[0] + parts[1] + parts[2])
            terms += h * float(S.B[j]) * ca.vertcat(*parts)
        g = ca.vertcat(*rows, *path_rows)
        args = [z0, Zi, z1, ua, ub, h, ref, wts, eps] + ([uref] if uref is not None else [])
        names = ["z0", "Zi", "z1", "ua", "ub", "h", "ref", "w", "eps"] + (["uref"] if uref is not None else [])
        return (ca.Function("interval", args, [g, J], names, ["g", "J"]),
                ca.Function("interval_terms", args, [terms], names, ["terms"]))

    # ---- the NLP -----------------------------------------------------------------------
    def _build_nlp(self, expand: bool, map_mode: str) -> None:
        lay, S, N = self.layout, self.scheme, self.N
        w = ca.MX.sym("w", lay.nw)
        npar = 5 + (0 if self.free else 1 + 2 * S.npts * N)
        if self.voltage_reference:
            npar += 2 * S.npts * N
        par = ca.MX.sym("p", npar)
        Zs, Zi, Uk, Tv = lay.split(w)
        if self.free:
            T = Tv * self.scaling.T
            ref = ca.MX.zeros(2, S.npts * N)
        else:
            T = par[5]
            ref = ca.reshape(par[6: 6 + 2 * S.npts * N], 2, S.npts * N)
        h = T / N
        if self.hold == "linear":
            ua, ub = Uk[:, :N], Uk[:, 1:]
        else:
            ua = ub = Uk
        fmap = self.interval.map(N, map_mode) if map_mode == "serial" else self.interval.map(N, map_mode, 2)
        wts = ca.repmat(par[0:3], 1, N)
        wts = ca.vertcat(wts, ca.MX.zeros(1, N))
        Zi = ca.reshape(Zi, lay.nz, lay.nint * N)  # the map takes the (nz, nint) blocks side by side
        extra = []
        if self.voltage_reference:
            extra = [ca.reshape(par[6 + 2 * S.npts * N:], 2, S.npts * N)]
        args = (Zs[:, :N], Zi, Zs[:, 1:], ua, ub, ca.repmat(h, 1, N), ref, wts, ca.repmat(par[4], 1, N), *extra)
        g, J = fmap(*args)
        f = ca.sum2(J) + par[3] * T
        self.nlp = {"x": w, "p": par, "f": f, "g": ca.vec(g)}
        self.npar = npar
        self._expand = expand
        # the functions used after the solve
        self.eval_g = ca.Function("eval_g", [w, par], [ca.vec(g)])
        self.eval_f = ca.Function("eval_f", [w, par], [f, ca.sum2(J)])
        terms = ca.sum2(self.interval_terms.map(N, "serial")(*args))
        self.eval_terms = ca.Function("eval_terms", [w, par], [ca.vertcat(terms, par[3] * T)], ["w", "p"], ["terms"])
        """(w, p) -> the objective's terms (tracking, effort, energy, final_time) (4,): the
        integrals of :meth:`_interval_functions` summed over the intervals, and the final
        time's weight times T."""

    def solver(self, options: dict, plugin: str = "ipopt") -> ca.Function:
        """An IPOPT solver for this NLP (build once, solve many); ``plugin`` names another
        of CasADi's NLP solvers (``sqpmethod`` for the closed-loop MPC)."""
        opts = dict(options)
        opts.setdefault("expand", self._expand)
        return ca.nlpsol("collocation", plugin, self.nlp, opts)

    def qp_functions(self) -> ca.Function:
        """The pieces of a Gauss-Newton SQP step on this NLP, expanded to SX (the
        closed-loop MPC's real-time iteration, :mod:`gaussopt.control.mpc`):
        ``(w, p) -> (g, dg/dw, grad f, H)``, with H the Hessian of the objective alone.

        The objective is quadratic in w without the energy term (tracking and effort are
        sums of squares of affine functions of w), so H is its exact Hessian there and the
        constraints' curvature is what the Gauss-Newton step leaves out."""
        w, par = self.nlp["x"], self.nlp["p"]
        f, g = self.nlp["f"], self.nlp["g"]
        H = ca.hessian(f, w)[0]
        fn = ca.Function("qp_pieces", [w, par], [g, ca.jacobian(g, w), ca.gradient(f, w), H],
                         ["w", "p"], ["g", "jac_g", "grad_f", "hess_f"])
        return fn.expand()

    def equality_rows(self) -> np.ndarray:
        """Indices of the rows of g that are equalities (the collocation and continuity
        rows; the others are the lateral-force rows, bounded)."""
        lay = self.layout
        return (np.arange(lay.N)[:, None] * lay.rows + np.arange(lay.n_defect)[None, :]).ravel()

    def kkt_function(self, fixed: np.ndarray, regularisation: float) -> ca.Function:
        """The Gauss-Newton step of :meth:`qp_functions` with only its equalities, as one
        linear system (the closed-loop MPC's fast path, :mod:`gaussopt.control.mpc`):
        ``(w, p, d) -> (K, r, g, dg/dw)`` with

            K = [[H_ff + reg I, G_f'], [G_f, 0]],   r = -[grad_f + H_fx d; g_E + G_x d],

        the unknowns ``(dw_free, -multipliers)``; ``fixed`` (indices of w) are moved by
        ``d``, the others (``f``) are free; ``G`` are the equality rows' Jacobian
        (:meth:`equality_rows`). Without active bounds the step solves the whole QP."""
        fixed = np.asarray(fixed, dtype=int)
        free = np.setdiff1d(np.arange(self.layout.nw), fixed)
        W = ca.SX.sym("w", self.layout.nw)
        P = ca.SX.sym("p", self.npar)
        D = ca.SX.sym("d", fixed.size)
        g, J, gf, H = self.qp_functions()(W, P)
        eq = self.equality_rows().tolist()
        fr, fx = free.tolist(), fixed.tolist()
        Gf, Gx = J[eq, fr], J[eq, fx]
        Hff = H[fr, fr] + regularisation * ca.SX.eye(len(fr))
        K = ca.blockcat([[Hff, Gf.T], [Gf, ca.SX(len(eq), len(eq))]])
        r = -ca.vertcat(gf[fr] + H[fr, fx] @ D, g[eq] + Gx @ D)
        return ca.Function("kkt", [W, P, D], [K, r, g, J], ["w", "p", "d"], ["K", "r", "g", "jac_g"])

    # ---- bounds ------------------------------------------------------------------------
    def g_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lay = self.layout
        lo = np.zeros((lay.rows, lay.N))
        hi = np.zeros((lay.rows, lay.N))
        if lay.n_path:
            lo[lay.n_defect:] = -1.0
            hi[lay.n_defect:] = 1.0
        return lo.T.ravel(), hi.T.ravel()

    def row_names(self) -> list[tuple[str, int, str]]:
        """For every row of g: (constraint group, interval, component)."""
        lay, S = self.layout, self.scheme
        names = list(STATE_NAMES) + ([PROGRESS] if self.free else [])
        per = defect_row_names(S, names)
        for r in S.collocated[: lay.n_path]:
            per.append(("lateral force |F_lat| <= mu (N1 + N2)", f"point {r}"))
        out = []
        for k in range(lay.N):
            out += [(grp, k, comp) for grp, comp in per]
        return out

    def row_scale(self, h: float) -> tuple[np.ndarray, list[str]]:
        """Factors that turn each row of g (one interval's worth, repeated over the
        intervals) back into SI units, and the units: a state defect [state unit] for the
        collocation and continuity rows, a force [N] for the lateral-force rows."""
        lay, sc = self.layout, self.scaling
        units = list(STATE_UNITS) + (["-"] if self.free else [])
        f_row = list(defect_row_factors(self.scheme, sc.z, sc.tau_e, h))
        u_row = units * (lay.n_defect // lay.nz)
        f_row += [self.lateral_bound or 1.0] * lay.n_path
        u_row += ["N"] * lay.n_path
        return np.tile(np.array(f_row), lay.N), u_row * lay.N
