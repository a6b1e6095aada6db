"""The output-error fit of a log as an NLP: parameters among the unknowns.

The fit collocates the reduced dynamics of :mod:`gaussopt.optimal.dynamics` with some
entries of the robot's parameter vector p as decision variables theta: the step QP's KKT
dynamics ``Model.accel`` are called with a partly symbolic p, and the static normal loads
N (and with them the friction bounds delta N_k and the lateral split) follow p through
:func:`gaussopt.problem.robot.static_loads`, which works on symbols. The defect rows are
those of the optimisation (:func:`gaussopt.optimal.transcription.defect_rows`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model.graph import Model
from ..model.state import full_state, reduced_derivative, wheel_rates
from ..optimal.dynamics import STATE_NAMES
from ..optimal.schemes import Scheme
from ..optimal.transcription import defect_count, defect_row_names, defect_rows, row_weights
from ..problem.robot import PARAM_NAMES, static_loads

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
    frame invariance of :func:`gaussopt.optimal.dynamics.build_reduced_dynamics` holds for any parameters, so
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
    x12 = full_state(z, phi, l, r, at_origin)
    sgn = ca.tanh(x12[8:10] / eps)
    xd = model.accel(x12, U, p, N, ca.DM.zeros(2), sgn)
    zdot = reduced_derivative(z, xd, at_origin)
    phid = ca.vertcat(*wheel_rates(z[3], z[4], l, r))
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
    the objective ``obj_scale / 2 * |r|^2``, or with the robust loss ``("soft_l1", k)``
    ``obj_scale * sum k^2 (sqrt(1 + (r / k)^2) - 1)`` (quadratic within about k standard
    deviations, linear beyond: a sample's weight is 1 / sqrt(1 + (r / k)^2)).

    The rows of g are the collocation and continuity rows, interval by interval, then the
    ties of the parameter copies ``theta_k - theta_{k-1}`` (k = 1 ... N - 1, see
    :class:`FitLayout`).
    """

    def __init__(self, dyn: ParametricDynamics, scheme: Scheme, N: int, *, free0, measured,
                 scaling: FitScaling, expand: bool = False, loss: tuple[str, float] = ("squared", 1.0)):
        self.dyn, self.scheme, self.N, self.scaling = dyn, scheme, N, scaling
        self.loss = (str(loss[0]), float(loss[1]))
        self.measured = tuple(int(k) for k in measured)
        nz = dyn.nz
        self.layout = FitLayout(N=N, nz=nz, nint=scheme.interior, ntheta=len(dyn.indices),
                                free0=tuple(int(k) for k in free0))
        self.n_defect = defect_count(scheme, nz)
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
        rows = defect_rows(S, Zt, z1, F, h, row_weights(nz, sc.tau_e, h))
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
        if self.loss[0] == "soft_l1":  # k^2 (sqrt(1 + (r/k)^2) - 1): r^2 / 2 near 0, k |r| far out
            k = self.loss[1]
            f = par[1] * k**2 * ca.sum1(ca.sqrt(1.0 + (r / k) ** 2) - 1.0)
        else:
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
        per = defect_row_names(self.scheme, names)
        out = [(k, grp, comp) for k in range(self.N) for grp, comp in per]
        out += [(k, "parameter copy", f"theta[{j}]") for k in range(1, self.N) for j in range(self.layout.ntheta)]
        return out

