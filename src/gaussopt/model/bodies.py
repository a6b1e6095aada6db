"""The robot's bodies: their coordinates, positions, masses, constraints and applied forces,
and the model's Functions that only need these (kinematics, generalized mass matrix,
projection onto the constraints, the null-space kinematics of rolling).

Bodies and coordinates
----------------------
The QP is written over the Cartesian accelerations of the bodies, ``Xdd`` (11,):

====  =========================  ==================================================
idx   symbol                     meaning
====  =========================  ==================================================
0-1   xC, yC                     platform centre of mass C1 (world frame) [m]
2     psi                        platform heading [rad]
3-4   xw1, yw1                   centre of wheel 1 (the wheel at y1 = -l) [m]
5     theta1                     yaw of wheel 1 [rad]
6     phi1                       spin of wheel 1 about its axle [rad]
7-10  xw2, yw2, theta2, phi2     the same for wheel 2 (at y1 = +l)
====  =========================  ==================================================

The generalized coordinates of the paper are ``q = (x, y, psi, phi1, phi2)`` (eq. 3-4),
with (x, y) the axle midpoint A. The bodies' positions are functions of q
(:attr:`gaussopt.model.graph.Model.kinematics`), so their velocities and the velocity-product terms follow
by automatic differentiation.

Constraints (rows of ``G Xdd + gamma = 0``, multipliers ``lam`` (9,)):

- rows 0-2, 3-5: the platform-wheel joints of wheels 1 and 2 (wheel centre fixed at
  (0, y_k) in the platform frame; wheel yaw = platform yaw). Holonomic, differentiated
  twice.
- rows 6, 7: rolling without slip along the heading, wheel 1 and wheel 2 (eq. 2, rows 2-3).
- row 8: no lateral slip of the axle (eq. 2, row 1). Each wheel has its own lateral
  no-slip condition, but once the joints hold the two are the same condition (both wheel
  centres move sideways with A), so keeping both makes the KKT matrix singular. We keep
  one row, ``w1 lat1 + w2 lat2 = 0`` with ``w_k = N_k / (N1 + N2)`` (static loads; a road
  scales both alike): its multiplier is the total lateral force, and the row shares it
  between the wheels in proportion to their normal loads (see the README).

Stick rows (multipliers ``lam_f`` (2,)): ``sigma_k * phi_k'' = 0`` for a stuck wheel; for a
rolling wheel (``sigma_k = 0``) the row reads ``lam_f,k = 0`` and the rolling friction
``-delta N_k s_k`` (eq. 16) is an applied moment instead.

Wheel slip (``slip_friction`` mu > 0): the three rolling rows 6-8 become friction elements
like the stick rows. A row whose contact does not slide (``slip_e = 0``) is a constraint
whose multiplier must stay within ``mu N_1``, ``mu N_2`` and ``mu (N1 + N2)``; a sliding
contact (``slip_e = 1``) drops its row and feels the Coulomb force ``-bound_e v_e`` along it
instead (``v_e``, the sign of its slip velocity). The simulator decides the states.
"""

from __future__ import annotations

from dataclasses import field

import casadi as ca

from ..problem.frozen import frozen
from ..problem.robot import PARAM_NAMES, static_loads

NQ = 5
"""Generalized coordinates q = (x, y, psi, phi1, phi2)."""
NX = 2 * NQ + 2
"""Simulation state x = (q, qdot, i1, i2)."""
NB = 11
"""Body coordinates (see the module docstring)."""
NC = 9
"""Equality constraint rows: 6 joint rows, 2 longitudinal and 1 lateral rolling row."""
NP = len(PARAM_NAMES)

BODY_NAMES = ("xC", "yC", "psi", "xw1", "yw1", "theta1", "phi1", "xw2", "yw2", "theta2", "phi2")
SPIN = (6, 10)
"""Indices of the wheels' spin coordinates in the body vector."""
ROW_JOINT1 = slice(0, 3)
ROW_JOINT2 = slice(3, 6)
ROW_LONG = (6, 7)
ROW_LAT = 8
STATE_NAMES = ("x", "y", "psi", "phi1", "phi2", "xdot", "ydot", "psidot", "phi1dot", "phi2dot", "i1", "i2")
CONTACT_NAMES = ("long1", "long2", "lat")


def rot(psi):
    """Unit vectors of the platform frame: e_x (heading) and e_y (left)."""
    ex = ca.vertcat(ca.cos(psi), ca.sin(psi))
    ey = ca.vertcat(-ca.sin(psi), ca.cos(psi))
    return ex, ey


def param_dict(p):
    """The parameter vector ``p`` (NP,) by name (:data:`gaussopt.problem.robot.PARAM_NAMES`)."""
    return {name: p[k] for k, name in enumerate(PARAM_NAMES)}


def body_positions(q, P, r=None):
    """Positions of the bodies as functions of q (and of the moving payload's position r
    (2,) in the platform frame from A, if there is one): the joints hold identically."""
    x, y, psi, phi1, phi2 = (q[k] for k in range(NQ))
    ex, ey = rot(psi)
    A = ca.vertcat(x, y)
    C1 = A + P["a"] * ex + P["e"] * ey
    w1 = A - P["l"] * ey
    w2 = A + P["l"] * ey
    X = [C1, psi, w1, psi, phi1, w2, psi, phi2]
    if r is not None:
        X += [A + r[0] * ex + r[1] * ey, psi]
    return ca.vertcat(*X)


def constraint_rows(X, Xd, P, rp=None):
    """Acceleration-level constraint data (G, gamma) in the body coordinates.

    ``rp`` (6,): the moving payload's position, velocity and acceleration in the platform
    frame from A (r, r', r''), if the model has one; its rows are rheonomic
    (time-dependent) and appended after the rolling rows."""
    psi = X[2]
    ex, ey = rot(psi)
    C1 = X[0:2]
    A = C1 - P["a"] * ex - P["e"] * ey
    rows = []
    for k, yk in ((0, -P["l"]), (1, P["l"])):
        base = 3 + 4 * k
        # wheel centre = A + y_k e_y with A = C1 - a e_x - e e_y; wheel yaw = platform yaw
        rows.append(X[base : base + 2] - (A + yk * ey))
        rows.append(X[base + 2] - psi)
    joint = ca.vertcat(*rows)  # holonomic, (6,)
    Gj = ca.jacobian(joint, X)
    gam_j = ca.mtimes(ca.jacobian(ca.mtimes(Gj, Xd), X), Xd)

    # the lateral split follows the static loads: the same ratio as the loads in force
    # (a road scales both alike), and well defined even if a wheel unloads
    where = None if rp is None else (rp[0], rp[1])
    n1, n2, _ = static_loads([P[k] for k in PARAM_NAMES], where)
    w = (n1 / (n1 + n2), n2 / (n1 + n2))
    longi, lat = [], []
    for k in range(2):
        base = 3 + 4 * k
        exk, eyk = rot(X[base + 2])
        v = Xd[base : base + 2]
        longi.append(ca.dot(exk, v) - P["r"] * Xd[base + 3])
        lat.append(ca.dot(eyk, v))
    roll = ca.vertcat(longi[0], longi[1], w[0] * lat[0] + w[1] * lat[1])  # A(X) Xd, (3,)
    Ga = ca.jacobian(roll, Xd)
    gam_a = ca.mtimes(ca.jacobian(roll, X), Xd)
    if rp is None:
        return ca.vertcat(Gj, Ga), ca.vertcat(gam_j, gam_a)

    # payload: X_P = A + R(psi) r(t), yaw_P = psi. With C(X, r(t)) = 0,
    # C'' = G X'' + d(G X')/dX X' + d(G X')/dr r' + d(dC/dr r')/dX X' + dC/dr r''
    r, rd, rdd = rp[0:2], rp[2:4], rp[4:6]
    Cp = ca.vertcat(X[11:13] - (A + r[0] * ex + r[1] * ey), X[13] - psi)
    Gp = ca.jacobian(Cp, X)
    GXd = ca.mtimes(Gp, Xd)
    dCdr = ca.jacobian(Cp, r)
    gam_p = (
        ca.mtimes(ca.jacobian(GXd, X), Xd) + ca.mtimes(ca.jacobian(GXd, r), rd)
        + ca.mtimes(ca.jacobian(ca.mtimes(dCdr, rd), X), Xd) + ca.mtimes(dCdr, rdd)
    )
    return ca.vertcat(Gj, Ga, Gp), ca.vertcat(gam_j, gam_a, gam_p)


def platform_frame_state(x):
    """The state x (NX,) seen from the platform frame at its own instant: the axle midpoint A
    at the origin, the heading 0, the velocity of A in platform components (along the
    heading, to the left); the other coordinates and rates as they are. The bodies'
    positions, velocities, accelerations and applied forces at it are those at x rotated
    by -psi (:func:`body_positions` and :func:`applied_forces` are covariant: the heading
    enters them only through the rotation), and Gauss's Z, a sum of squared lengths, is the
    same scalar."""
    psi, qd = x[2], x[NQ : 2 * NQ]
    cp, sp = ca.cos(psi), ca.sin(psi)
    vA = ca.vertcat(cp * qd[0] + sp * qd[1], cp * qd[1] - sp * qd[0])
    return ca.vertcat(0, 0, 0, x[3], x[4], vA, qd[2:], x[2 * NQ :])


def masses(P, payload=False):
    """Diagonal of the bodies' mass matrix (11,) (14,) with a moving payload."""
    m1, J1, mk, Jy, Jz = P["m1"], P["J1"], P["mk"], P["Jy"], P["Jz"]
    m = [m1, m1, J1, mk, mk, Jz, Jy, mk, mk, Jz, Jy]
    if payload:
        m += [P["mp"], P["mp"], P["Jp"]]
    return ca.vertcat(*m)


def contact_bounds(P, N):
    """Friction bounds of the contacts (long1, long2, lat) [N]: mu N_1, mu N_2, mu (N1+N2)."""
    return P["mu"] * ca.vertcat(N[0], N[1], N[0] + N[1])


def applied_forces(q, qd, cur, P, N, sigma, s, nb=NB):
    """Applied generalized forces on the bodies (nb,): road resistance on the platform,
    drive torque n c i_k (eq. 14) and rolling friction of a rolling wheel (eq. 16)."""
    psi = q[2]
    ex, _ = rot(psi)
    V = ca.dot(ex, qd[0:2])
    Omega = qd[2]
    F = [ca.SX(0)] * nb
    fres = -P["mu_n"] * V * ex  # at A, along the heading
    F[0], F[1] = fres[0], fres[1]
    # moment of that force about C1: (A - C1) x f = -e mu_n V (zero when e = 0)
    F[2] = -P["mu_b"] * Omega - P["e"] * P["mu_n"] * V
    for k in range(2):
        friction = -(1 - sigma[k]) * P["delta"] * N[k] * s[k]
        F[SPIN[k]] = P["n"] * P["c"] * cur[k] + friction
    return ca.vertcat(*F)


@frozen
class Symbols:
    """The symbolic inputs shared by the model's Functions (see
    :class:`gaussopt.model.graph.Model` for their meaning) and the parameters by name."""

    payload: bool
    """With a moving payload body."""
    nb: int
    """Body coordinates."""
    q: ca.SX
    qd: ca.SX
    cur: ca.SX
    U: ca.SX
    p: ca.SX
    N: ca.SX
    sigma: ca.SX
    s: ca.SX
    slip: ca.SX
    vs: ca.SX
    rp: ca.SX
    """The moving payload's r, r', r'' in the platform frame from A (6,)."""
    x: ca.SX
    """The state (q, qdot, i)."""
    P: dict = field(repr=False)
    """The parameters by name (:func:`param_dict`)."""
    zero3: ca.DM = field(default_factory=lambda: ca.DM.zeros(3))
    zero6: ca.DM = field(default_factory=lambda: ca.DM.zeros(6))

    @property
    def rpl(self):
        """The payload's motion rp, or None without a moving payload."""
        return self.rp if self.payload else None


def model_symbols(payload: bool) -> Symbols:
    """New symbols for a model with or without a moving payload."""
    q = ca.SX.sym("q", NQ)
    qd = ca.SX.sym("qd", NQ)
    cur = ca.SX.sym("i", 2)
    U = ca.SX.sym("U", 2)
    p = ca.SX.sym("p", NP)
    N = ca.SX.sym("N", 2)
    sigma = ca.SX.sym("sigma", 2)
    s = ca.SX.sym("s", 2)
    slip = ca.SX.sym("slip", 3)
    vs = ca.SX.sym("vs", 3)
    rp = ca.SX.sym("rp", 6)
    return Symbols(payload=payload, nb=NB + (3 if payload else 0), q=q, qd=qd, cur=cur, U=U, p=p, N=N,
                   sigma=sigma, s=s, slip=slip, vs=vs, rp=rp, x=ca.vertcat(q, qd, cur), P=param_dict(p))


def kinematics_functions(S: Symbols):
    """The bodies' positions Xq, their Jacobian Jb in q and velocities Xdq (with the
    payload's prescribed motion), and the Functions ``kinematics_rp`` and ``kinematics``."""
    q, qd, p, rp = S.q, S.qd, S.p, S.rp
    Xq = body_positions(q, S.P, rp[0:2] if S.payload else None)
    Jb = ca.jacobian(Xq, q)
    Xdq = ca.mtimes(Jb, qd)
    if S.payload:
        Xdq = Xdq + ca.mtimes(ca.jacobian(Xq, rp[0:2]), rp[2:4])
    kinematics_rp = ca.Function("kinematics_rp", [q, qd, p, rp], [Xq, Xdq], ["q", "qdot", "p", "rp"], ["X", "Xdot"])
    kinematics = ca.Function("kinematics", [q, qd, p], kinematics_rp(q, qd, p, S.zero6), ["q", "qdot", "p"],
                             ["X", "Xdot"])
    return Xq, Jb, Xdq, kinematics_rp, kinematics


def velocity_constraints(S: Symbols):
    """A(q) (3x5), the velocity constraints of eq. 2 in q (rows: lateral, long1, long2)."""
    q, P = S.q, S.P
    psi = q[2]
    return ca.vertcat(
        ca.horzcat(-ca.sin(psi), ca.cos(psi), 0, 0, 0),
        ca.horzcat(ca.cos(psi), ca.sin(psi), P["l"], -P["r"], 0),
        ca.horzcat(ca.cos(psi), ca.sin(psi), -P["l"], 0, -P["r"]),
    )


def generalized_functions(S: Symbols, Aq, Jb, Mdiag):
    """The generalized mass matrix Mbar = Jb' diag(M) Jb and the Functions
    ``constraint_residual``, ``mass_matrix_rp`` and ``mass_matrix``."""
    x, q, qd, p, rp = S.x, S.q, S.qd, S.p, S.rp
    Mbar = ca.mtimes([Jb.T, ca.diag(Mdiag), Jb])
    constraint_residual = ca.Function("constraint_residual", [x, p], [ca.mtimes(Aq, qd)], ["x", "p"], ["res"])
    mass_matrix_rp = ca.Function("mass_matrix_rp", [q, p, rp], [Mbar], ["q", "p", "rp"], ["Mbar"])
    mass_matrix = ca.Function("mass_matrix", [q, p], [mass_matrix_rp(q, p, S.zero6)], ["q", "p"], ["Mbar"])
    return Mbar, constraint_residual, mass_matrix_rp, mass_matrix


def projection_functions(S: Symbols, Aq, Mbar):
    """Whether every contact is held (``all_held``, an expression in slip) and the
    Functions ``project_slip`` and ``project``: min 1/2 |qd' - qd|_Mbar subject to the held
    contact rows of eq. 2 and qd'_phi_k = 0 for stuck wheels (rows of sliding contacts and
    rolling wheels are off)."""
    x, q, qd, cur, p, sigma, slip, rp, P = S.x, S.q, S.qd, S.cur, S.p, S.sigma, S.slip, S.rp, S.P
    psi = q[2]
    held = 1 - ca.vertcat(slip[2], slip[0], slip[1])  # in the order of Aq: lat, long1, long2
    Sel = ca.SX.zeros(2, NQ)
    Sel[0, 3] = 1
    Sel[1, 4] = 1
    Aaug = ca.vertcat(ca.diag(held) @ Aq, ca.diag(sigma) @ Sel)
    Minv_At = ca.solve(Mbar, Aaug.T)
    S_ = ca.mtimes(Aaug, Minv_At) + ca.diag(ca.vertcat(1 - held, 1 - sigma))
    nu = ca.solve(S_, ca.mtimes(Aaug, qd))
    qd_proj = qd - ca.mtimes(Minv_At, nu)
    keep = ca.vertcat(1, 1, 1, 1 - sigma)
    qd_proj = qd_proj * keep
    # Once on the constraints, the platform's velocity follows from the spin rates (eq. 4);
    # taking it from there makes a robot whose wheels are both stuck exactly still.
    Vp = 0.5 * P["r"] * (qd_proj[3] + qd_proj[4])
    Om = 0.5 * P["r"] * (qd_proj[3] - qd_proj[4]) / P["l"]
    all_held = held[0] * held[1] * held[2]
    rolling = ca.vertcat(Vp * ca.cos(psi), Vp * ca.sin(psi), Om)
    qd_proj = ca.vertcat(all_held * rolling + (1 - all_held) * qd_proj[0:3], qd_proj[3], qd_proj[4])
    project_slip = ca.Function("project_slip", [x, p, sigma, slip, rp], [ca.vertcat(q, qd_proj, cur)],
                               ["x", "p", "sigma", "slip", "rp"], ["x_proj"])
    project = ca.Function("project", [x, p, sigma], [project_slip(x, p, sigma, S.zero3, S.zero6)],
                          ["x", "p", "sigma"], ["x_proj"])
    return all_held, project_slip, project


def null_space_kinematics(S: Symbols) -> ca.Function:
    """``null_kin``: (q, w, p, rp) -> (Tb, c, Tq, cq). The motions that the joints and eq. 2
    allow are Xdot = Tb(q) w + (the payload's prescribed motion), w = (phi1', phi2'), so
    Xdd = Tb w' + c; and qdot = Tq w (eq. 4 in the spin rates), qdd = Tq w' + cq."""
    q, p, rp, P = S.q, S.p, S.rp, S.P
    psi = q[2]
    w = ca.SX.sym("w", 2)
    l_, r_ = P["l"], P["r"]
    Tq = ca.horzcat(
        ca.vertcat(0.5 * r_ * ca.cos(psi), 0.5 * r_ * ca.sin(psi), 0.5 * r_ / l_, 1, 0),
        ca.vertcat(0.5 * r_ * ca.cos(psi), 0.5 * r_ * ca.sin(psi), -0.5 * r_ / l_, 0, 1),
    )  # qdot = Tq w (eq. 4 in the spin rates)
    qdot_w = ca.mtimes(Tq, w)
    Xw = body_positions(q, P, rp[0:2] if S.payload else None)
    Xd_w = ca.mtimes(ca.jacobian(Xw, q), qdot_w)
    if S.payload:
        Xd_w = Xd_w + ca.mtimes(ca.jacobian(Xw, rp[0:2]), rp[2:4])
    Tb = ca.jacobian(Xd_w, w)
    c_w = ca.mtimes(ca.jacobian(Xd_w, q), qdot_w)
    if S.payload:
        c_w = c_w + ca.mtimes(ca.jacobian(Xd_w, rp[0:2]), rp[2:4]) + ca.mtimes(ca.jacobian(Xd_w, rp[2:4]), rp[4:6])
    cq = ca.mtimes(ca.jacobian(qdot_w, q), qdot_w)
    return ca.Function("null_kin", [q, w, p, rp], [Tb, c_w, Tq, cq])
