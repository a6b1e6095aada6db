"""Direct collocation of the Gauss step QP: schemes, the reduced dynamics, the NLP.

The dynamics are :attr:`gaussopt.model.Model.accel`, the closed-form KKT solve of the
step QP, called symbolically at every collocation point; there is no second model.

Reduced state
-------------
The simulator's 12-state carries q, qdot and the currents, but under the rolling
constraints (eq. 2) only two velocities are independent. The transcription collocates
the reduced state

    z = (x, y, psi, V, Omega, i1, i2)   (7,)   [m, m, rad, m/s, rad/s, A, A]

(plus the path progress s for free timing) and maps it to the 12-state with
qdot = H(q) (V, Omega) (eq. 4) before calling ``accel``; it reads back
Vdot = xddot cos psi + yddot sin psi and Omegadot = psiddot. Why not the 12-state: its
five velocities carry only two independent ones, the rolling constraints A(q) qdot = 0
(eq. 2) fix the other three. The exact flow keeps them, a collocation polynomial does
not (A(q) is nonlinear in psi), so the collocated 12-state drifts off the constraint
manifold by the discretisation error, and imposing eq. 2 as extra equalities makes them
redundant with the invariance of the dynamics (a rank-deficient constraint Jacobian that
the linear solver must pivot around). The reduced state satisfies eq. 2 by construction,
has 7 instead of 12 collocated states per point and no redundant rows. The wheel angles
phi1, phi2 do not enter the dynamics and are recovered by quadrature.

Frame invariance. The motion of the robot does not depend on where it stands or which way
it faces: ``accel`` is evaluated at x = y = psi = 0 (and phi = 0) with the same (V, Omega,
i), which gives the same Vdot, Omegadot, di/dt as at the true pose (tested to rounding),
and the pose enters only through the kinematics xdot = V cos psi, ydot = V sin psi,
psidot = Omega. With the robot's parameters as constants the expression folds from about
1500 to about 370 operations, and its Hessian has no (psi, V) cross terms; the benchmark
measures about seven times less time per IPOPT iteration.

Rolling friction. ``accel`` takes the friction sign s_k as an input; the collocation passes
the smooth sign ``s_k = tanh(phi_k' / eps)`` (``eps`` [rad/s], default 1e-2) with all
wheels rolling (sigma = 0). The replay with the exact simulator (stick and breakaway)
measures what the smoothing costs.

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

from ..model.graph import Model
from ..problem.robot import PARAM_NAMES, static_loads
from ..problem.specs import SCHEMES



STATE_NAMES = ("x", "y", "psi", "V", "Omega", "i1", "i2")
"""The reduced state (see the module docstring)."""
STATE_UNITS = ("m", "m", "rad", "m/s", "rad/s", "A", "A")
PROGRESS = "s"
"""The extra state of a free-timing transcription: the path parameter in [0, 1]."""


# ---- schemes -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Scheme:
    """A collocation scheme on the unit interval.

    Each interval has ``npts = len(tau)`` points: the state at ``tau[j]`` is ``z_j``; the
    state polynomial interpolates them. For Legendre and Radau (degree d) the points are
    ``0`` and the d collocation points; for Hermite-Simpson they are ``0, 1/2, 1`` (the
    last is the next interval's start).
    """

    name: str
    degree: int
    tau: np.ndarray
    """(npts,) points in [0, 1]."""
    C: np.ndarray
    """(npts, npts) ``C[j, r] = dl_j/dtau (tau_r)``: the derivative of the interpolating
    polynomial at point r is ``sum_j C[j, r] z_j``."""
    D: np.ndarray
    """(npts,) ``l_j(1)``: the state at the end of the interval."""
    B: np.ndarray
    """(npts,) ``int_0^1 l_j``: the quadrature weights."""
    Lint: np.ndarray
    """(npts, npts) ``Lint[r, j] = int_0^tau_r l_j``: quadrature to each point."""
    order: int
    """Classical order of the state at the interval ends (non-stiff)."""

    @property
    def npts(self) -> int:
        return self.tau.size

    @property
    def interior(self) -> int:
        """Number of point states that are decision variables of the interval (all but the
        start, and for Hermite-Simpson all but the start and the end)."""
        return self.npts - 2 if self.name == "hermite_simpson" else self.npts - 1

    @property
    def collocated(self) -> tuple[int, ...]:
        """Indices of the points where the dynamics are evaluated."""
        return tuple(range(self.npts)) if self.name == "hermite_simpson" else tuple(range(1, self.npts))


def _lagrange(tau: np.ndarray):
    polys = []
    for j in range(tau.size):
        p = np.poly1d([1.0])
        for r in range(tau.size):
            if r != j:
                p *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        polys.append(p)
    return polys


def make_scheme(name: str, degree: int = 3) -> Scheme:
    """The scheme ``name`` (one of :data:`SCHEMES`) of the given degree (Legendre and
    Radau; Hermite-Simpson is cubic, its degree is 3)."""
    if name == "hermite_simpson":
        tau = np.array([0.0, 0.5, 1.0])
        order, degree = 4, 3
    elif name in ("legendre", "radau"):
        if not 1 <= degree <= 9:
            raise ValueError(f"degree: expected 1..9, got {degree}")
        tau = np.array([0.0, *ca.collocation_points(degree, name)])
        order = 2 * degree if name == "legendre" else 2 * degree - 1
    else:
        raise ValueError(f"scheme: expected one of {SCHEMES}, got {name!r}")
    polys = _lagrange(tau)
    n = tau.size
    C = np.array([[polys[j].deriv()(tau[r]) for r in range(n)] for j in range(n)])
    D = np.array([p(1.0) for p in polys])
    B = np.array([p.integ()(1.0) for p in polys])
    Lint = np.array([[polys[j].integ()(tau[r]) for j in range(n)] for r in range(n)])
    return Scheme(name=name, degree=degree, tau=tau, C=C, D=D, B=B, Lint=Lint, order=order)


# ---- reduced dynamics ------------------------------------------------------------------


@dataclass(frozen=True)
class ReducedDynamics:
    """The dynamics of the reduced state, built from :attr:`Model.accel` (and
    :attr:`Model.kkt` for the lateral force) with the robot's parameters as constants."""

    f: ca.Function
    """(z (7,), U (2,), eps) -> zdot (7,) [SI]; eps [rad/s] is the width of the smooth
    friction sign tanh(phi'/eps)."""
    lateral: ca.Function
    """(z (7,), U (2,), eps) -> lam[8], the ground's total lateral force on the axle [N]."""
    power: ca.Function
    """(z (7,), U (2,), eps) -> U1 i1 + U2 i2 [W] (from :attr:`Model.power`)."""
    full_state: ca.Function
    """(z (7,), phi (2,)) -> x (12,): the simulator's state, qdot = H(q) (V, Omega)."""


def reduced_state_12(z, phi, l: float, r: float, at_origin: bool):
    """The 12-state (q, qdot, i) of a reduced state z (eq. 4). With ``at_origin`` the pose
    is replaced by x = y = psi = phi = 0 (frame invariance)."""
    V, Om = z[3], z[4]
    if at_origin:
        pose = [0, 0, 0, 0, 0]
        c, s = 1, 0
    else:
        pose = [z[0], z[1], z[2], phi[0], phi[1]]
        c, s = ca.cos(z[2]), ca.sin(z[2])
    return ca.vertcat(*pose, V * c, V * s, Om, (V + l * Om) / r, (V - l * Om) / r, z[5], z[6])


def build_reduced_dynamics(model: Model, robot, at_origin: bool = True) -> ReducedDynamics:
    """Build :class:`ReducedDynamics` for one robot (its parameters become constants; the
    friction-sign width eps stays an input, so that one NLP serves a continuation in it)."""
    p = ca.DM(robot.vector())
    N = ca.DM(np.array(robot.static_loads()[:2]))
    l, r = robot.wheels.half_track, robot.wheels.radius
    z = ca.SX.sym("z", 7)
    U = ca.SX.sym("U", 2)
    phi = ca.SX.sym("phi", 2)
    eps = ca.SX.sym("eps")
    x12 = reduced_state_12(z, phi, l, r, at_origin)
    sigma = ca.DM.zeros(2)
    sgn = ca.tanh(x12[8:10] / eps)
    xd = model.accel(x12, U, p, N, sigma, sgn)
    if at_origin:
        Vdot, Omdot = xd[5], xd[7]
    else:
        Vdot = xd[5] * ca.cos(z[2]) + xd[6] * ca.sin(z[2])
        Omdot = xd[7]
    zdot = ca.vertcat(z[3] * ca.cos(z[2]), z[3] * ca.sin(z[2]), z[4], Vdot, Omdot, xd[10], xd[11])
    f = ca.Function("f_reduced", [z, U, eps], [zdot], ["z", "U", "eps"], ["zdot"])
    lam = model.kkt(x12, p, N, sigma, sgn)[1]
    lateral = ca.Function("lateral", [z, U, eps], [lam[8]], ["z", "U", "eps"], ["F_lat"])
    P = model.power(x12, U, p, N, sigma, sgn)
    power = ca.Function("power_el", [z, U, eps], [P[0]], ["z", "U", "eps"], ["P_el"])
    full = ca.Function("full_state", [z, phi], [reduced_state_12(z, phi, l, r, False)], ["z", "phi"], ["x"])
    return ReducedDynamics(f=f, lateral=lateral, power=power, full_state=full)


# ---- the transcription -----------------------------------------------------------------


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
        n_defect = nz * 2 if scheme.name == "hermite_simpson" else nz * (scheme.npts)
        self.layout = Layout(
            N=N, nz=nz, nu=nu, nint=scheme.interior, nknots=N + 1 if hold == "linear" else N,
            free=free, n_path=ncol if lateral_bound is not None else 0, n_defect=n_defect,
        )
        self.interval = self._interval_function(path)
        self._build_nlp(expand, map_mode)

    # ---- one interval ------------------------------------------------------------------
    def _interval_function(self, path) -> ca.Function:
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
        # row scales: 1 for the mechanical rows, tau_e / h for the current rows
        if sc.tau_e is None:  # unscaled rows (benchmark only)
            rho = ca.DM.ones(nz)
        else:
            cur = ca.DM([1.0 if k in (5, 6) else 0.0 for k in range(nz)])
            rho = (1 - cur) + cur * ca.fmin(1.0, sc.tau_e / h)
        rows = []
        if S.name == "hermite_simpson":
            fk, fm, fn = F[0], F[1], F[2]
            mid = Zt[:, 1] - 0.5 * (Zt[:, 0] + Zt[:, 2]) - h / 8 * (fk - fn)
            simpson = Zt[:, 2] - Zt[:, 0] - h / 6 * (fk + 4 * fm + fn)
            rows += [rho * mid, rho * simpson]
        else:
            for r in S.collocated:
                dz = Zt @ ca.DM(S.C[:, r])
                rows.append(rho * (dz - h * F[r]))
            rows.append(z1 - Zt @ ca.DM(S.D))
        path_rows = []
        if self.lateral_bound is not None:
            for r in S.collocated:
                path_rows.append(self.dyn.lateral(Z[:7, r], U[r][:2], eps) / self.lateral_bound)
        # objective: quadrature over the points
        J = 0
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
            integrand = (wts[0] * ca.sumsqr(e) + wts[1] * ca.sumsqr(dU)
                         + wts[2] * self.dyn.power(Z[:7, j], Uj, eps))
            J += h * float(S.B[j]) * integrand
        g = ca.vertcat(*rows, *path_rows)
        if uref is not None:
            return ca.Function("interval", [z0, Zi, z1, ua, ub, h, ref, wts, eps, uref], [g, J],
                               ["z0", "Zi", "z1", "ua", "ub", "h", "ref", "w", "eps", "uref"], ["g", "J"])
        return ca.Function("interval", [z0, Zi, z1, ua, ub, h, ref, wts, eps], [g, J],
                           ["z0", "Zi", "z1", "ua", "ub", "h", "ref", "w", "eps"], ["g", "J"])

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
        g, J = fmap(Zs[:, :N], Zi, Zs[:, 1:], ua, ub, ca.repmat(h, 1, N), ref, wts, ca.repmat(par[4], 1, N), *extra)
        f = ca.sum2(J) + par[3] * T
        self.nlp = {"x": w, "p": par, "f": f, "g": ca.vec(g)}
        self.npar = npar
        self._expand = expand
        # the functions used after the solve
        self.eval_g = ca.Function("eval_g", [w, par], [ca.vec(g)])
        self.eval_f = ca.Function("eval_f", [w, par], [f, ca.sum2(J)])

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
        per: list[tuple[str, str]] = []
        if S.name == "hermite_simpson":
            per += [("collocation (Hermite midpoint)", n) for n in names]
            per += [("collocation (Simpson)", n) for n in names]
        else:
            for r in S.collocated:
                per += [(f"collocation (point {r})", n) for n in names]
            per += [("continuity", n) for n in names]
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
        fac = sc.z.astype(float).copy()
        rho = np.ones(lay.nz)
        if sc.tau_e is not None:
            rho[5:7] = min(1.0, sc.tau_e / h)
        n_blocks = lay.n_defect // lay.nz
        f_row, u_row = [], []
        for b in range(n_blocks):
            last = b == n_blocks - 1 and self.scheme.name != "hermite_simpson"
            f_row += list(fac if last else fac / rho)
            u_row += units
        f_row += [self.lateral_bound or 1.0] * lay.n_path
        u_row += ["N"] * lay.n_path
        return np.tile(np.array(f_row), lay.N), u_row * lay.N


# ---- identification: parameters among the unknowns (issue 16) ---------------------------
#
# The output-error fit of :mod:`gaussopt.estimation` collocates the same reduced dynamics,
# with some entries of the robot's parameter vector p as decision variables theta: the
# step QP's KKT dynamics ``Model.accel`` are called with a partly symbolic p, and the static
# normal loads N (and with them the friction bounds delta N_k and the lateral split) follow
# p through :func:`gaussopt.problem.robot.static_loads`, which works on symbols.

FIT_OUTPUTS = ("x", "y", "psi", "V", "Omega", "phi1", "phi2", "phi1dot", "phi2dot", "i1", "i2")
"""Quantities a log may measure, named as in ``trajectory.csv``."""
FIT_OUTPUT_UNITS = ("m", "m", "rad", "m/s", "rad/s", "rad", "rad", "rad/s", "rad/s", "A", "A")
WHEEL_ANGLES = ("phi1", "phi2")
"""The two extra states of a fit whose log measures the wheel angles."""


@dataclass(frozen=True)
class ParametricDynamics:
    """The reduced dynamics with the parameters ``theta`` (some entries of p) as inputs.

    ``z`` is the reduced state (x, y, psi, V, Omega, i1, i2) (7,), followed by the wheel
    angles (phi1, phi2) when ``nz == 9``.
    """

    f: ca.Function
    """(z (nz,), U (2,), theta (ntheta,), eps) -> zdot (nz,) [SI]; eps [rad/s] is the width
    of the smooth friction sign tanh(phi'/eps)."""
    outputs: ca.Function
    """(z (nz,), theta) -> y (11,): the quantities of :data:`FIT_OUTPUTS` (the wheel angles
    are 0 without their states)."""
    vector: ca.Function
    """theta -> p (NP,): the full parameter vector, the known entries as constants."""
    nz: int
    indices: tuple[int, ...]
    """Positions of theta's entries in p (:data:`gaussopt.problem.robot.PARAM_NAMES`)."""


def build_parametric_dynamics(model: Model, robot, indices, wheel_angles: bool = False,
                              at_origin: bool = True) -> ParametricDynamics:
    """Build :class:`ParametricDynamics` for one robot, with ``p[indices]`` free.

    The known parameters are the robot's (constants that fold into the expressions); the
    frame invariance of :func:`build_reduced_dynamics` holds for any parameters, so
    ``accel`` is evaluated at the origin by default.
    """
    indices = tuple(int(k) for k in indices)
    theta = ca.SX.sym("theta", len(indices))
    p = ca.SX(ca.DM(robot.vector()))
    for j, k in enumerate(indices):
        p[k] = theta[j]
    N = ca.vertcat(*static_loads(p)[:2])
    l, r = p[PARAM_NAMES.index("l")], p[PARAM_NAMES.index("r")]
    nz = 9 if wheel_angles else 7
    z = ca.SX.sym("z", nz)
    U = ca.SX.sym("U", 2)
    eps = ca.SX.sym("eps")
    phi = z[7:9] if wheel_angles else ca.DM.zeros(2)
    x12 = reduced_state_12(z, phi, l, r, at_origin)
    sgn = ca.tanh(x12[8:10] / eps)
    xd = model.accel(x12, U, p, N, ca.DM.zeros(2), sgn)
    if at_origin:
        Vdot, Omdot = xd[5], xd[7]
    else:
        Vdot = xd[5] * ca.cos(z[2]) + xd[6] * ca.sin(z[2])
        Omdot = xd[7]
    zdot = [z[3] * ca.cos(z[2]), z[3] * ca.sin(z[2]), z[4], Vdot, Omdot, xd[10], xd[11]]
    phid = ca.vertcat((z[3] + l * z[4]) / r, (z[3] - l * z[4]) / r)
    if wheel_angles:
        zdot += [phid[0], phid[1]]
    f = ca.Function("f_parametric", [z, U, theta, eps], [ca.vertcat(*zdot)], ["z", "U", "theta", "eps"], ["zdot"])
    y = ca.vertcat(z[0], z[1], z[2], z[3], z[4], phi[0], phi[1], phid[0], phid[1], z[5], z[6])
    outputs = ca.Function("fit_outputs", [z, theta], [y], ["z", "theta"], ["y"])
    vector = ca.Function("fit_vector", [theta], [p], ["theta"], ["p"])
    return ParametricDynamics(f=f, outputs=outputs, vector=vector, nz=nz, indices=indices)


@dataclass(frozen=True)
class FitLayout:
    """Where things are in the decision vector of a fit: first the free entries of the
    initial state (nfree,), then for each interval k a block of its copy of the scaled
    parameters theta_k (ntheta,), its interior point states (nz * nint,) and its end
    state z_{k+1} (nz,).

    Why a copy of theta per interval (tied by theta_k = theta_{k-1}): with one theta for
    all intervals, every interval's rows depend on it, the NLP's Jacobian and Hessian get
    dense rows and columns, and both CasADi's sparsity detection and the factorisation
    grow faster than N (N = 1200 -> 2400 took the NLP's construction from 1.5 to 5.3 s).
    With the copies, the NLP is block-banded and everything is linear in N.
    """

    N: int
    nz: int
    nint: int
    ntheta: int
    free0: tuple[int, ...]
    """Indices of the initial state's entries that are decision variables."""

    @property
    def nfree(self) -> int:
        return len(self.free0)

    @property
    def block(self) -> int:
        return self.ntheta + self.nz * (self.nint + 1)

    @property
    def nw(self) -> int:
        return self.nfree + self.block * self.N

    @property
    def estimated(self) -> np.ndarray:
        """Indices in w of the estimated quantities: the free initial states, then theta_0."""
        return np.concatenate([np.arange(self.nfree), self.nfree + np.arange(self.ntheta)]).astype(int)

    def split(self, w):
        """(z0 free part (nfree,), Theta (ntheta, N), Zi (nz*nint, N), Zend (nz, N)) of w
        (numpy or CasADi), all scaled."""
        N, nb, h, nt = self.N, self.block, self.nfree, self.ntheta
        free = w[:h]
        if isinstance(w, np.ndarray):
            body = w[h:].reshape(N, nb).T
        else:
            body = ca.reshape(w[h:], nb, N)
        return free, body[:nt, :], body[nt: nt + self.nz * self.nint, :], body[nt + self.nz * self.nint:, :]

    def join(self, free, Theta, Zi, Zend) -> np.ndarray:
        """Inverse of :meth:`split` (numpy)."""
        body = np.vstack([Theta, Zi, Zend])
        return np.concatenate([np.ravel(free), body.T.ravel()])


@dataclass(frozen=True)
class FitScaling:
    """Scales [SI] of a fit's decision variables (physical = scale * scaled)."""

    z: np.ndarray
    """(nz,)"""
    theta: np.ndarray
    """(ntheta,)"""
    tau_e: float
    """L/R [s] of the first guess: the current rows are multiplied by min(1, tau_e / h)."""


class FitTranscription:
    """The weighted least-squares output-error fit of a log as an NLP, by collocation of
    :class:`ParametricDynamics` on the log's time grid (each interval one log interval, or
    a part of one). Built once for a structure (N, the scheme, which parameters and initial
    states are free, which outputs are measured); the log itself (voltages, interval
    lengths, measurements and their weights) is the NLP's parameter vector:

    ``p = [eps, obj_scale, z0 (nz,), Ua (2, N), Ub (2, N), h (N,), Y (nm, N + 1),
    W (nm, N + 1)]``

    where ``Ua, Ub`` are the voltages at the start and end of each interval (equal for a
    zero-order hold), ``Y`` the measured outputs at the interval ends and ``W`` their
    weights 1/std (0 where nothing was measured). The residuals are ``W (y(z_j) - Y)`` and
    the objective ``obj_scale / 2 * |r|^2``.

    The rows of g are the collocation and continuity rows, interval by interval, then the
    ties of the parameter copies ``theta_k - theta_{k-1}`` (k = 1 ... N - 1, see
    :class:`FitLayout`).
    """

    def __init__(self, dyn: ParametricDynamics, scheme: Scheme, N: int, *, free0, measured,
                 scaling: FitScaling, expand: bool = False):
        self.dyn, self.scheme, self.N, self.scaling = dyn, scheme, N, scaling
        self.measured = tuple(int(k) for k in measured)
        nz = dyn.nz
        self.layout = FitLayout(N=N, nz=nz, nint=scheme.interior, ntheta=len(dyn.indices),
                                free0=tuple(int(k) for k in free0))
        self.n_defect = nz * 2 if scheme.name == "hermite_simpson" else nz * scheme.npts
        self.interval = self._interval_function()
        self._expand = expand
        self._jacobians: ca.Function | None = None
        self._build()

    @property
    def npar(self) -> int:
        nm, N, nz = len(self.measured), self.N, self.dyn.nz
        return 2 + nz + 5 * N + 2 * nm * (N + 1)

    @property
    def ng(self) -> int:
        return self.N * self.n_defect + (self.N - 1) * self.layout.ntheta

    def _interval_function(self) -> ca.Function:
        S, sc, nz = self.scheme, self.scaling, self.dyn.nz
        lay = self.layout
        zs = ca.DM(sc.z)
        z0 = ca.SX.sym("z0", nz)
        Zi = ca.SX.sym("Zi", nz, lay.nint)
        z1 = ca.SX.sym("z1", nz)
        ua = ca.SX.sym("ua", 2)
        ub = ca.SX.sym("ub", 2)
        h = ca.SX.sym("h")
        ths = ca.SX.sym("theta", lay.ntheta)
        eps = ca.SX.sym("eps")
        theta = ths * ca.DM(sc.theta)
        Zt = ca.horzcat(z0, Zi, z1) if S.name == "hermite_simpson" else ca.horzcat(z0, Zi)
        Z = ca.diag(zs) @ Zt
        F = {}
        for r in S.collocated:
            u = ua + float(S.tau[r]) * (ub - ua)
            F[r] = self.dyn.f(Z[:, r], u, theta, eps) / zs
        cur = ca.DM([1.0 if k in (5, 6) else 0.0 for k in range(nz)])
        rho = (1 - cur) + cur * ca.fmin(1.0, sc.tau_e / h)
        rows = []
        if S.name == "hermite_simpson":
            fk, fm, fn = F[0], F[1], F[2]
            rows.append(rho * (Zt[:, 1] - 0.5 * (Zt[:, 0] + Zt[:, 2]) - h / 8 * (fk - fn)))
            rows.append(rho * (Zt[:, 2] - Zt[:, 0] - h / 6 * (fk + 4 * fm + fn)))
        else:
            for r in S.collocated:
                rows.append(rho * (Zt @ ca.DM(S.C[:, r]) - h * F[r]))
            rows.append(z1 - Zt @ ca.DM(S.D))
        return ca.Function("fit_interval", [z0, Zi, z1, ua, ub, h, ths, eps], [ca.vertcat(*rows)],
                           ["z0", "Zi", "z1", "ua", "ub", "h", "theta", "eps"], ["g"])

    def _build(self) -> None:
        lay, N, nz = self.layout, self.N, self.dyn.nz
        nm = len(self.measured)
        sc = self.scaling
        w = ca.MX.sym("w", lay.nw)
        par = ca.MX.sym("p", self.npar)
        free, Theta, Zi, Zend = lay.split(w)
        o = 2
        z0_fixed = par[o: o + nz] / ca.DM(sc.z)
        o += nz
        Ua = ca.reshape(par[o: o + 2 * N], 2, N)
        o += 2 * N
        Ub = ca.reshape(par[o: o + 2 * N], 2, N)
        o += 2 * N
        h = ca.reshape(par[o: o + N], 1, N)
        o += N
        Y = ca.reshape(par[o: o + nm * (N + 1)], nm, N + 1)
        o += nm * (N + 1)
        Wt = ca.reshape(par[o: o + nm * (N + 1)], nm, N + 1)
        # the initial state: the fixed entries from p, the free ones from w
        parts, k_free = [], 0
        for k in range(nz):
            if k in lay.free0:
                parts.append(free[k_free])
                k_free += 1
            else:
                parts.append(z0_fixed[k])
        z0 = ca.vertcat(*parts)
        Zs = ca.horzcat(z0, Zend)  # (nz, N + 1) scaled
        Zi = ca.reshape(Zi, nz, lay.nint * N)
        fmap = self.interval.map("fit_intervals", "serial", N, [7], [])
        G = fmap(Zs[:, :N], Zi, Zs[:, 1:], Ua, Ub, h, Theta, par[0])
        gv = ca.vec(G)
        if lay.ntheta and N > 1:  # the parameter copies, tied
            gv = ca.vertcat(gv, ca.vec(Theta[:, 1:] - Theta[:, :-1]))
        theta_nodes = ca.horzcat(Theta, Theta[:, -1])
        omap = self._selected_outputs().map("fit_outputs_all", "serial", N + 1, [], [])
        ysel = omap(Zs, theta_nodes)
        r = ca.vec(Wt * (ysel - Y))
        f = 0.5 * par[1] * ca.sumsqr(r)
        self._w, self._par, self._r = w, par, r
        self.nlp = {"x": w, "p": par, "f": f, "g": gv}
        self.residuals = ca.Function("fit_residuals", [w, par], [r], ["w", "p"], ["r"])
        self.eval_g = ca.Function("fit_g", [w, par], [gv], ["w", "p"], ["g"])

    def _selected_outputs(self) -> ca.Function:
        """(z scaled (nz,), theta scaled) -> the measured outputs (nm,) [SI]."""
        nz, sc = self.dyn.nz, self.scaling
        z = ca.SX.sym("z", nz)
        th = ca.SX.sym("theta", self.layout.ntheta)
        y = self.dyn.outputs(z * ca.DM(sc.z), th * ca.DM(sc.theta))
        return ca.Function("fit_measured", [z, th], [y[list(self.measured)]], ["z", "theta"], ["y"])

    def residual_jacobian(self, w: np.ndarray, par: np.ndarray) -> ca.DM:
        """dr/dw at (w, p), sparse (n_r, nw) (the Function is built on the first call; the
        Jacobian of g is the solver's own ``nlp_jac_g``)."""
        if self._jacobians is None:
            self._jacobians = ca.Function("fit_residual_jacobian", [self._w, self._par],
                                          [ca.jacobian(self._r, self._w)], ["w", "p"], ["dr_dw"])
        return self._jacobians(w, par)

    def solver(self, options: dict) -> ca.Function:
        """An IPOPT solver of this NLP (build once, solve many)."""
        opts = dict(options)
        opts.setdefault("expand", self._expand)
        return ca.nlpsol("fit", "ipopt", self.nlp, opts)

    def parameters(self, eps: float, obj_scale: float, z0: np.ndarray, Ua: np.ndarray, Ub: np.ndarray,
                   h: np.ndarray, Y: np.ndarray, W: np.ndarray) -> np.ndarray:
        """The NLP's parameter vector (see the class docstring); arrays in SI units,
        ``Ua, Ub`` (2, N), ``h`` (N,), ``Y, W`` (nm, N + 1)."""
        col = lambda a: np.asarray(a, dtype=float).T.ravel()  # noqa: E731 - column-major, as ca.reshape
        return np.concatenate([[eps, obj_scale], np.asarray(z0, dtype=float), col(Ua), col(Ub),
                               np.asarray(h, dtype=float).ravel(), col(Y), col(W)])

    def row_names(self) -> list[tuple[int, str, str]]:
        """For every row of g: (interval, group, component)."""
        names = list(STATE_NAMES) + (list(WHEEL_ANGLES) if self.dyn.nz == 9 else [])
        S = self.scheme
        if S.name == "hermite_simpson":
            per = [("collocation (Hermite midpoint)", n) for n in names] + [("collocation (Simpson)", n) for n in names]
        else:
            per = [(f"collocation (point {r})", n) for r in S.collocated for n in names]
            per += [("continuity", n) for n in names]
        out = [(k, grp, comp) for k in range(self.N) for grp, comp in per]
        out += [(k, "parameter copy", f"theta[{j}]") for k in range(1, self.N) for j in range(self.layout.ntheta)]
        return out


# ---- the reduced dynamics integrated: prediction and linearisation (gaussopt track) ------


@dataclass(frozen=True)
class Flow:
    """The reduced dynamics :attr:`ReducedDynamics.f` integrated by classical RK4 over a
    time h in ``steps`` equal substeps, with the voltages linear between ``steps + 1``
    equally spaced nodes (the closed loop's ramped voltages, sampled at the substeps).

    Used by :mod:`gaussopt.control` to predict the state over a computation delay, to
    integrate the nominal trajectory of a plan, and to linearise the dynamics along it
    (the time-varying LQR).
    """

    steps: int
    """RK4 substeps."""
    step: ca.Function
    """(z (7,), U (2, steps + 1) [V], h [s], eps [rad/s]) -> z (7,) after h."""
    jacobian: ca.Function
    """(z, U, h, eps) -> (z after h (7,), d/dz (7, 7), d/dU (7, 2 (steps + 1))), the
    derivative by U column-major: column 2 j + k is the node j's voltage U_(k+1)."""


def build_flow(dyn: ReducedDynamics, steps: int) -> Flow:
    """:class:`Flow` of the reduced dynamics with ``steps`` RK4 substeps (eps stays an
    input, as in :attr:`ReducedDynamics.f`)."""
    if steps < 1:
        raise ValueError(f"steps: expected a positive integer, got {steps}")
    z0 = ca.SX.sym("z", 7)
    U = ca.SX.sym("U", 2, steps + 1)
    h = ca.SX.sym("h")
    eps = ca.SX.sym("eps")
    f = dyn.f
    dt = h / steps
    z = z0
    for j in range(steps):
        ua, ub = U[:, j], U[:, j + 1]
        um = 0.5 * (ua + ub)
        k1 = f(z, ua, eps)
        k2 = f(z + 0.5 * dt * k1, um, eps)
        k3 = f(z + 0.5 * dt * k2, um, eps)
        k4 = f(z + dt * k3, ub, eps)
        z = z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("flow", [z0, U, h, eps], [z], ["z", "U", "h", "eps"], ["z_end"])
    jac = ca.Function("flow_jacobian", [z0, U, h, eps],
                      [z, ca.jacobian(z, z0), ca.jacobian(z, ca.vec(U))],
                      ["z", "U", "h", "eps"], ["z_end", "dz", "dU"])
    return Flow(steps=steps, step=step, jacobian=jac)
