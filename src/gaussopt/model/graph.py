"""The robot as bodies and constraints in CasADi, and Gauss's measure of constraint Z.

This is the only module, with :mod:`gaussopt.gauss` and the collocation, that creates
CasADi symbols. Everything numeric calls the named ``casadi.Function`` objects of
:class:`Model`.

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
(:attr:`Model.kinematics`), so their velocities and the velocity-product terms follow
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

Road (eq. 17): the body's vertical displacement z on the suspension (stiffness ks,
damping cs) is driven by the road height h(s) at the distance travelled s. The suspension
force ``F_b = -ks (z - h) - cs (z' - h')`` changes the normal loads to
``N_k = N_k,static (1 + F_b / W)`` with W the robot's weight: the friction bounds and the
lateral split follow.

A model for a road (``build_model(ROAD_WINDOW)``) reads the road as a piecewise polynomial
(:data:`PIECE` numbers per piece: its origin and six coefficients, see :func:`piece_height`)
from a *window* of a fixed number of pieces that the simulator moves with the robot: a
window is a shared input, looked up by binary search in the grid of its breakpoints at
every RK4 stage (:func:`window_piece`, an MX operation), so that neither the graph nor
its evaluation grows with the road's length or resolution. ``step`` and ``step_rolling``
are then MX Functions that call the SX Functions ``stage``/``finish`` (and their rolling
twins) around those lookups; ``loads`` and ``report_row`` take the one piece under the
robot. The flat model (``build_model(2)``, no road) has none of this.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ..problem.robot import PARAM_NAMES, static_loads
from .integrator import rk4, rk4_combine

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
ROAD_STATE_NAMES = ("z", "zdot", "s")
"""Road state xr (3,): vertical displacement of the body z [m] and its rate [m/s] (eq. 17),
and the distance travelled s [m] (signed, along the heading)."""
CONTACT_NAMES = ("long1", "long2", "lat")
PIECE = 7
"""Numbers per piece of a road window: its origin s_k [m] and the coefficients a_0 ... a_5 of
h(s) = sum_j a_j (s - s_k)^j [m^(1-j)] (:func:`piece_height`)."""
ROAD_WINDOW = 256
"""Pieces in the road window of a road model's :attr:`Model.step` and :attr:`Model.step_rolling`
(the event path's steps; the compiled loop reads a larger one, see
:data:`gaussopt.model.loop.LOOP_WINDOW`)."""
FAR = 1e15
"""A distance [m] beyond any the robot travels: the outer breakpoints of a window whose end
pieces reach to infinity."""
NPOWER = 6
"""Entries of :attr:`Model.power_slip` (and of the energies accumulated from them): electrical
input, copper loss, road resistance, rolling friction, slip friction, the payload drive."""


def _rot(psi):
    """Unit vectors of the platform frame: e_x (heading) and e_y (left)."""
    ex = ca.vertcat(ca.cos(psi), ca.sin(psi))
    ey = ca.vertcat(-ca.sin(psi), ca.cos(psi))
    return ex, ey


@dataclass(frozen=True)
class Model:
    """The symbolic model, compiled into named CasADi Functions (built once).

    Common inputs: ``x`` (12,) state (q, qdot, i1, i2); ``U`` (2,) voltages [V];
    ``p`` (NP,) parameters (:meth:`gaussopt.params.Robot.vector`); ``N`` (2,) normal loads of
    the driving wheels [N]; ``sigma`` (2,) stuck flags (1 stuck, 0 rolling); ``s`` (2,) the
    sign of a rolling wheel's spin (friction is ``-delta N_k s_k``). The ``*_slip``
    Functions take two more inputs: ``slip`` (3,) the sliding flags of the contacts
    (long1, long2, lat) and ``vs`` (3,) the signs of their slip velocities. The plain
    Functions are the same with ``slip = 0`` (rolling without slip, eq. 2).
    """

    road_points: int
    """2 for the flat model (no road: :attr:`step` takes the two-point table ``grid``,
    ``heights`` of no road and ignores it), else the pieces of the road window that
    :attr:`step` and :attr:`step_rolling` take: ``grid`` (road_points + 1,) breakpoints [m],
    strictly increasing, and ``pieces`` (PIECE * road_points,) (see :func:`window_piece`)."""
    payload: bool
    """Whether the model has a moving payload body (coordinates 11-13, rows 9-11)."""
    road_uniform: bool
    """Whether its road windows have equally spaced breakpoints (a sampled road: the piece
    is found by arithmetic), else they are searched (a table). False for the flat model."""
    nb: int
    """Body coordinates (11, or 14 with a moving payload)."""
    nc: int
    """Constraint rows (9, or 12 with a moving payload)."""
    kinematics_rp: ca.Function
    """(q, qdot, p, rp) -> (X, Xdot), with the moving payload's prescribed motion rp."""
    mass_matrix_rp: ca.Function
    """(q, p, rp) -> Mbar (5x5), with the moving payload at rp."""
    energy_rp: ca.Function
    """(x, p, rp) -> E (2,) [J]: kinetic energy of all the bodies, magnetic energy."""
    report_row: ca.Function
    """(x, xr, U, p, grid, heights, sigma, s, slip, vs, rp) -> (N, lam, lam_f, Z, R, Xdot,
    P, E): the loads, multipliers, Z, total constraint force on each body coordinate
    (G' lam + Ef' lam_f), body velocities, powers and energies at one row. A road model
    takes the road piece under the row, ``piece`` (PIECE,), instead of ``grid, heights``."""
    kinematics: ca.Function
    """(q, qdot, p) -> (X (11,), Xdot (11,)): positions and velocities of the bodies."""
    qp: ca.Function
    """(x, p, N, sigma, s) -> (H (11x11), g (11,), G (9x11), gamma (9,), Ef (2x11), Z0):
    Z(Xdd) = 1/2 Xdd' H Xdd + g' Xdd + Z0 (eq. 5), subject to G Xdd + gamma = 0 and the
    stick rows Ef Xdd = 0 of the stuck wheels."""
    qp_slip: ca.Function
    """(x, p, N, sigma, s, slip, vs) -> the same as :attr:`qp`, with the Coulomb forces of
    the sliding contacts in g."""
    kkt: ca.Function
    """(x, p, N, sigma, s) -> (Xdd (11,), lam (9,), lam_f (2,), Z (1,), F (11,)): the
    closed-form KKT solve of the step QP; F are the applied generalized forces."""
    kkt_slip: ca.Function
    """(x, p, N, sigma, s, slip, vs) -> as :attr:`kkt`; lam[6:9] of a sliding contact is 0."""
    accel: ca.Function
    """(x, U, p, N, sigma, s) -> xdot (12,): the state derivative."""
    accel_slip: ca.Function
    """(x, U, p, N, sigma, s, slip, vs, rp) -> xdot (12,), with contact and payload states."""
    project: ca.Function
    """(x, p, sigma) -> x: velocities projected onto the constraints (eq. 2 and the stuck
    wheels) in the kinetic-energy metric, the stuck wheels' spin rates set exactly to 0."""
    project_slip: ca.Function
    """(x, p, sigma, slip) -> x: the same, onto the contacts that do not slide."""
    step: ca.Function
    """(x, xr, U, p, grid, heights, sigma, s, slip, vs, h, dU, rp3) -> (x_next, xr_next,
    dE (NPOWER,)): one classical RK4 step of length h [s] of the robot and its road state
    ``xr`` (z, z', s), with the voltages U + tau dU at time tau into the step (dU [V/s]),
    followed by :attr:`project_slip`; the normal loads follow the suspension force at every
    stage. dE are the energies [J] of :attr:`power_slip` over the step, on the same stages.
    The flat model's ``grid, heights`` are the two-point table of no road (ignored); a road
    model's are a road window, ``grid`` (road_points + 1,) and ``pieces`` (PIECE
    road_points,), read at every stage (:func:`road_step`: an MX Function around
    :attr:`stage` and :attr:`finish`)."""
    step_rolling: ca.Function
    """The same inputs and outputs as :attr:`step`, for a step in which no wheel is stuck
    and no contact slides (``sigma``, ``slip`` are then ignored): the step QP is solved in
    the null space of the constraints (a 2 x 2 system in the spin accelerations) instead of
    by the KKT solve, to the same accelerations. The simulator's compiled fast path."""
    loads: ca.Function
    """(x, xr, p, grid, heights, rp) -> (N (2,), F_b, h, hdot): normal loads of the driving
    wheels [N], the suspension force on the body [N] (eq. 17), the road height [m] and its
    rate [m/s] under the robot. A road model takes the road piece under the robot,
    ``piece`` (PIECE,), instead of ``grid, heights``."""
    constraint_residual: ca.Function
    """(x, p) -> A(q) qdot (3,): the velocity residual of eq. 2 [m/s]: the axle's lateral
    slip velocity, then the longitudinal slip velocities of wheels 1 and 2."""
    mass_matrix: ca.Function
    """(q, p) -> Mbar (5x5): the generalized mass matrix in q."""
    power: ca.Function
    """(x, U, p, N, sigma, s) -> P (5,) [W]: electrical input U1 i1 + U2 i2, copper loss
    R (i1^2 + i2^2), road resistance mu_n V^2 + mu_b Omega^2, rolling friction
    sum_k delta N_k |phi_k'| of the rolling wheels, and slip friction (0 here)."""
    power_slip: ca.Function
    """(x, U, p, N, sigma, s, slip, vs) -> P (5,) [W]: as :attr:`power`, the last entry the
    dissipation by the sliding contacts."""
    energy: ca.Function
    """(x, p) -> E (2,) [J]: kinetic energy 1/2 qdot' Mbar qdot and magnetic energy
    1/2 L (i1^2 + i2^2)."""
    stage: ca.Function | None = None
    """Road models only: (x, xr, kx, kr, a, U, p, piece, sigma, s, slip, vs, rp) -> (xdot (12,),
    xrdot (3,), P (NPOWER,)): the rates of eq. 14 and eq. 17 and the powers at the RK4 stage
    (x + a kx, xr + a kr), with the road piece under it (``piece`` (PIECE,)). None for the
    flat model."""
    stage_rolling: ca.Function | None = None
    """Road models only: :attr:`stage` on the fast path (the null-space solve of
    :attr:`step_rolling`; ``sigma`` and ``slip`` are ignored)."""
    finish: ca.Function | None = None
    """Road models only: (x, xr, K (12x4), R (3x4), Pw (NPOWER x4), h, p, sigma, slip, re) ->
    (x_next, xr_next, dE): the RK4 combination of the four stages' rates (columns), the
    stuck wheels held and :attr:`project_slip` at the payload state ``re`` of the step's end."""
    finish_rolling: ca.Function | None = None
    """Road models only: :attr:`finish` on the fast path (back onto eq. 2 through the spin
    rates, as :attr:`step_rolling`)."""

    @property
    def has_road(self) -> bool:
        """Whether the model reads a road window (``road_points > 2``)."""
        return self.road_points > 2

    @property
    def kind(self) -> ModelKind:
        """What the model was built for (:func:`build_model`'s arguments)."""
        return ModelKind(self.road_points, self.payload, self.road_uniform)


@dataclass(frozen=True)
class ModelKind:
    """What a model is built for: :func:`build_model`'s arguments. Two models of one kind
    have the same Functions, so the kind (with the source that builds them, see
    :func:`gaussopt.model.compiled.compiled_by_source`) names their compiled libraries:
    a process that finds them in the cache loads them without building the model."""

    road_points: int = 2
    """2 for the flat model, else the pieces of the road window (:attr:`Model.road_points`)."""
    payload: bool = False
    """With a moving payload body."""
    uniform: bool = False
    """Road windows with equally spaced breakpoints (always False for the flat model)."""

    def __post_init__(self):
        object.__setattr__(self, "road_points", int(self.road_points))
        object.__setattr__(self, "payload", bool(self.payload))
        object.__setattr__(self, "uniform", bool(self.uniform) and self.road_points > 2)

    @property
    def has_road(self) -> bool:
        return self.road_points > 2

    @property
    def nb(self) -> int:
        """Body coordinates (:attr:`Model.nb`)."""
        return NB + (3 if self.payload else 0)

    @property
    def tag(self) -> str:
        """A short name for file names: ``2``, ``2p``, ``256u``, ``256t``, ..."""
        road = ("u" if self.uniform else "t") if self.has_road else ""
        return f"{self.road_points}{road}" + ("p" if self.payload else "")

    def build(self) -> Model:
        """:func:`build_model` of this kind (a new model: see
        :func:`gaussopt.model.cache.get_model` for the one of the process)."""
        return build_model(self.road_points, self.payload, self.uniform)


def _params(p):
    return {name: p[k] for k, name in enumerate(PARAM_NAMES)}


def body_positions(q, P, r=None):
    """Positions of the bodies as functions of q (and of the moving payload's position r
    (2,) in the platform frame from A, if there is one): the joints hold identically."""
    x, y, psi, phi1, phi2 = (q[k] for k in range(NQ))
    ex, ey = _rot(psi)
    A = ca.vertcat(x, y)
    C1 = A + P["a"] * ex + P["e"] * ey
    w1 = A - P["l"] * ey
    w2 = A + P["l"] * ey
    X = [C1, psi, w1, psi, phi1, w2, psi, phi2]
    if r is not None:
        X += [A + r[0] * ex + r[1] * ey, psi]
    return ca.vertcat(*X)


def _constraints(X, Xd, P, rp=None):
    """Acceleration-level constraint data (G, gamma) in the body coordinates.

    ``rp`` (6,): the moving payload's position, velocity and acceleration in the platform
    frame from A (r, r', r''), if the model has one; its rows are rheonomic
    (time-dependent) and appended after the rolling rows."""
    psi = X[2]
    ex, ey = _rot(psi)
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
        exk, eyk = _rot(X[base + 2])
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


def _masses(P, payload=False):
    """Diagonal of the bodies' mass matrix (11,) (14,) with a moving payload."""
    m1, J1, mk, Jy, Jz = P["m1"], P["J1"], P["mk"], P["Jy"], P["Jz"]
    m = [m1, m1, J1, mk, mk, Jz, Jy, mk, mk, Jz, Jy]
    if payload:
        m += [P["mp"], P["mp"], P["Jp"]]
    return ca.vertcat(*m)


def contact_bounds(P, N):
    """Friction bounds of the contacts (long1, long2, lat) [N]: mu N_1, mu N_2, mu (N1+N2)."""
    return P["mu"] * ca.vertcat(N[0], N[1], N[0] + N[1])


def _forces(q, qd, cur, P, N, sigma, s, nb=NB):
    """Applied generalized forces on the bodies (nb,): road resistance on the platform,
    drive torque n c i_k (eq. 14) and rolling friction of a rolling wheel (eq. 16)."""
    psi = q[2]
    ex, _ = _rot(psi)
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


def gauss_Z(Xdd, Mdiag, F):
    """Gauss's measure of constraint, eq. 5, literally:
    Z = 1/2 sum_j m_j (Xdd_j - F_j / m_j)^2 over the bodies' coordinates.

    A coordinate with no applied force contributes 1/2 m_j Xdd_j^2. A massless coordinate
    (a wheel's yaw with Jz = 0, a wheel's translation with mk = 0) contributes
    -F_j Xdd_j, the limit of the expanded term 1/2 (m_j Xdd_j^2 - 2 F_j Xdd_j + F_j^2/m_j)
    without its constant: its applied force is balanced by its constraint force, and no
    division by zero occurs."""
    terms = []
    for j in range(Xdd.numel()):
        m = Mdiag[j]
        if F[j].is_zero():
            terms.append(m * Xdd[j] ** 2)
        else:
            m_safe = ca.if_else(m > 0, m, 1)
            terms.append(ca.if_else(m > 0, m * (Xdd[j] - F[j] / m_safe) ** 2, -2 * F[j] * Xdd[j]))
    return 0.5 * ca.sum1(ca.vertcat(*terms))


def road_loads(x, xr, P, grid, heights, table, where=None, height=None):
    """Suspension force (eq. 17) and normal loads at a state; see :attr:`Model.loads`.
    ``where``: the moving payload's position (its weight is part of the static loads).
    The road height is ``table(s, grid, heights)`` (its slope by differentiation), or, with
    ``height``, ``height(s) -> (h, dh/ds)``."""
    q, qd = x[0:NQ], x[NQ : 2 * NQ]
    V = ca.cos(q[2]) * qd[0] + ca.sin(q[2]) * qd[1]
    z, zd, sr = xr[0], xr[1], xr[2]
    if height is None:
        h = table(sr, grid, heights)
        hdot = ca.jacobian(h, sr) * V
    else:
        h, dh = height(sr)
        hdot = dh * V
    Fb = -P["ks"] * (z - h) - P["cs"] * (zd - hdot)
    n1, n2, _ = static_loads([P[k] for k in PARAM_NAMES], where)
    W = (P["m1"] + 2 * P["mk"] + P["mp"]) * P["g"]
    scale = 1 + Fb / W
    N = ca.vertcat(ca.fmax(n1 * scale, 0), ca.fmax(n2 * scale, 0))
    return N, Fb, h, hdot, V


def piece_height(piece, s):
    """The road height of eq. 17 and its slope on one piece of a road window.

    Parameters
    ----------
    piece : SX or MX (PIECE,)
        ``(s_k, a_0, ..., a_5)``: h(s) = sum_j a_j (s - s_k)^j [m], s_k [m], a_j [m^(1-j)].
    s : SX or MX scalar
        Distance travelled [m].

    Returns
    -------
    h : scalar
        Road height [m] (Horner's rule).
    dh : scalar
        Slope dh/ds [-].
    """
    t = s - piece[0]
    h = piece[6]
    for j in (5, 4, 3, 2, 1):
        h = piece[j] + t * h
    dh = 5 * piece[6]
    for j in (4, 3, 2, 1):
        dh = j * piece[j + 1] + t * dh
    return h, dh


def window_piece(grid, pieces, s, uniform: bool = False):
    """The piece of a road window under s (an MX lookup: a compiled Function reads the window
    in place, whatever its size).

    Parameters
    ----------
    grid : MX (n + 1,)
        The window's breakpoints [m], strictly increasing: piece k holds
        ``grid[k] <= s < grid[k + 1]``.
    pieces : MX (PIECE n,)
        Piece k is ``pieces[PIECE k : PIECE (k + 1)]`` (see :func:`piece_height`).
    s : MX scalar
        Distance travelled [m].
    uniform : bool
        Equally spaced breakpoints: k is computed from s, grid[0] and grid[n]; else found by
        binary search (``casadi.low``).

    Returns
    -------
    MX (PIECE,)
        The piece. Below ``grid[1]`` it is piece 0 and from ``grid[n - 1]`` on piece n - 1,
        so a window is valid for ``grid[0] <= s < grid[n]``. At a breakpoint rounding may
        give either neighbour: the pieces of a smooth road agree there, and a table's steps
        are split at its kinks.
    """
    k = ca.low(grid, s, {"lookup_mode": "exact" if uniform else "binary"})
    return pieces[PIECE * k + ca.DM(list(range(PIECE)))]


def piece_loads(x, xr, P, piece, where=None):
    """:func:`road_loads` with the road height and slope from one road piece."""
    return road_loads(x, xr, P, None, None, None, where, lambda s_: piece_height(piece, s_))


def road_step(stage, finish, x, xr, U, p, grid, pieces, sigma, s, slip, vs, h, dU, rp3, uniform=False):
    """One classical RK4 step on a road window (MX expressions): ``stage`` at the four
    stages, each with the window's piece under the stage's distance s, then ``finish``.
    The stages' states, voltages and payload states are those of
    :func:`gaussopt.model.integrator.rk4`."""
    half = 0.5 * h
    Um, Ue = U + half * dU, U + h * dU
    r0, rm, re = rp3[0:6], rp3[6:12], rp3[12:18]
    kx, kr = ca.MX.zeros(NX), ca.MX.zeros(3)
    K, R, Pw = [], [], []
    for a, uu, rr in ((0.0, U, r0), (half, Um, rm), (half, Um, rm), (h, Ue, re)):
        piece = window_piece(grid, pieces, xr[2] + a * kr[2], uniform)
        kx, kr, pw = stage(x, xr, kx, kr, a, uu, p, piece, sigma, s, slip, vs, rr)
        K.append(kx)
        R.append(kr)
        Pw.append(pw)
    return finish(x, xr, ca.horzcat(*K), ca.horzcat(*R), ca.horzcat(*Pw), h, p, sigma, slip, re)


STEP_IN = ("x", "xr", "U", "p", "grid", "pieces", "sigma", "s", "slip", "vs", "h", "dU", "rp3")
"""Inputs of a road model's :attr:`Model.step` and :attr:`Model.step_rolling`."""


def road_step_function(name: str, stage: ca.Function, finish: ca.Function, window: int,
                       uniform: bool) -> ca.Function:
    """:func:`road_step` as a Function with the inputs :data:`STEP_IN` and a window of
    ``window`` pieces, outputs (x_next, xr_next, dE)."""
    sizes = {"x": NX, "xr": 3, "U": 2, "p": NP, "grid": window + 1, "pieces": PIECE * window, "sigma": 2,
             "s": 2, "slip": 3, "vs": 3, "h": 1, "dU": 2, "rp3": 18}
    sym = {k: ca.MX.sym(k, sizes[k]) for k in STEP_IN}
    out = road_step(stage, finish, *(sym[k] for k in STEP_IN), uniform)
    return ca.Function(name, [sym[k] for k in STEP_IN], list(out), list(STEP_IN), ["x_next", "xr_next", "dE"])


def build_model(road_points: int = 2, payload: bool = False, uniform: bool = True) -> Model:
    """Build the symbolic model and its Functions. Call once per structure (flat or with a
    road window of ``road_points`` pieces, with or without a moving payload, windows with
    equally spaced breakpoints or not: ``uniform``); reuse the result (it does not depend on
    the parameter values)."""
    nb = NB + (3 if payload else 0)
    nc = NC + (3 if payload else 0)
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
    rp = ca.SX.sym("rp", 6)  # moving payload: r, r', r'' in the platform frame from A
    P = _params(p)
    x = ca.vertcat(q, qd, cur)
    zero3 = ca.DM.zeros(3)
    zero6 = ca.DM.zeros(6)
    rpl = rp if payload else None

    # bodies: positions and velocities from q (and the payload's prescribed motion)
    Xq = body_positions(q, P, rp[0:2] if payload else None)
    Jb = ca.jacobian(Xq, q)
    Xdq = ca.mtimes(Jb, qd)
    if payload:
        Xdq = Xdq + ca.mtimes(ca.jacobian(Xq, rp[0:2]), rp[2:4])
    kinematics_rp = ca.Function("kinematics_rp", [q, qd, p, rp], [Xq, Xdq], ["q", "qdot", "p", "rp"], ["X", "Xdot"])
    kinematics = ca.Function("kinematics", [q, qd, p], kinematics_rp(q, qd, p, zero6), ["q", "qdot", "p"], ["X", "Xdot"])

    # constraints written in free body coordinates, then evaluated on the state
    Xs = ca.SX.sym("X", nb)
    Xds = ca.SX.sym("Xd", nb)
    G_s, gam_s = _constraints(Xs, Xds, P, rpl)
    G = ca.substitute(G_s, ca.vertcat(Xs, Xds), ca.vertcat(Xq, Xdq))
    gam = ca.substitute(gam_s, ca.vertcat(Xs, Xds), ca.vertcat(Xq, Xdq))

    # Z over the bodies' accelerations; a sliding contact adds its Coulomb force along its row
    Mdiag = _masses(P, payload)
    bounds = contact_bounds(P, N)
    F = _forces(q, qd, cur, P, N, sigma, s, nb) - ca.mtimes(G[6:9, :].T, slip * bounds * vs)
    Xdd = ca.SX.sym("Xdd", nb)
    Z = gauss_Z(Xdd, Mdiag, F)
    H, g = ca.hessian(Z, Xdd)
    H = ca.densify(H)
    g0 = ca.substitute(g, Xdd, ca.DM.zeros(nb))
    Z0 = ca.substitute(Z, Xdd, ca.DM.zeros(nb))
    Ef = ca.SX.zeros(2, nb)
    for k in range(2):
        Ef[k, SPIN[k]] = 1
    io = ["x", "p", "N", "sigma", "s"]
    qp_slip = ca.Function(
        "qp_slip", [x, p, N, sigma, s, slip, vs, rp], [H, g0, G, gam, Ef, Z0],
        io + ["slip", "vs", "rp"], ["H", "g", "G", "gamma", "Ef", "Z0"],
    )
    qp = ca.Function("qp", [x, p, N, sigma, s], qp_slip(x, p, N, sigma, s, zero3, zero3, zero6), io,
                     ["H", "g", "G", "gamma", "Ef", "Z0"])

    # closed-form KKT solve of
    #   H Xdd + g = G' lam + Ef' lam_f,  G Xdd = -gamma (held rows),
    #   sigma_k Ef_k Xdd + (1 - sigma_k) lam_f,k = 0
    joint_rows = list(range(6)) + (list(range(9, 12)) if payload else [])
    joined = list(JOINED) + ([11, 12, 13] if payload else [])
    Xdd_sol, lam, lam_f = _kkt_solve(H, g0, G, gam, Ef, sigma, 1 - slip, joint_rows, joined)
    Z_sol = ca.substitute(Z, Xdd, Xdd_sol)
    kkt_slip = ca.Function(
        "kkt_slip", [x, p, N, sigma, s, slip, vs, rp], [Xdd_sol, lam, lam_f, Z_sol, -g0],
        io + ["slip", "vs", "rp"], ["Xdd", "lam", "lam_f", "Z", "F"],
    )
    kkt = ca.Function("kkt", [x, p, N, sigma, s], kkt_slip(x, p, N, sigma, s, zero3, zero3, zero6), io,
                      ["Xdd", "lam", "lam_f", "Z", "F"])

    # generalized accelerations: A is the midpoint of the wheel centres
    qdd = ca.vertcat(
        0.5 * (Xdd_sol[3] + Xdd_sol[7]),
        0.5 * (Xdd_sol[4] + Xdd_sol[8]),
        Xdd_sol[2],
        Xdd_sol[SPIN[0]],
        Xdd_sol[SPIN[1]],
    )
    didt = (U - P["R"] * cur - P["n"] * P["c"] * qd[3:5]) / P["L"]  # eq. 14, rows 3-4
    xdot = ca.vertcat(qd, qdd, didt)
    accel_slip = ca.Function("accel_slip", [x, U, p, N, sigma, s, slip, vs, rp], [xdot])
    accel = ca.Function(
        "accel", [x, U, p, N, sigma, s], [accel_slip(x, U, p, N, sigma, s, zero3, zero3, zero6)],
        ["x", "U", "p", "N", "sigma", "s"], ["xdot"],
    )

    # velocity constraints of eq. 2 in q, and the generalized mass matrix
    psi = q[2]
    Aq = ca.vertcat(
        ca.horzcat(-ca.sin(psi), ca.cos(psi), 0, 0, 0),
        ca.horzcat(ca.cos(psi), ca.sin(psi), P["l"], -P["r"], 0),
        ca.horzcat(ca.cos(psi), ca.sin(psi), -P["l"], 0, -P["r"]),
    )
    Mbar = ca.mtimes([Jb.T, ca.diag(Mdiag), Jb])
    constraint_residual = ca.Function("constraint_residual", [x, p], [ca.mtimes(Aq, qd)], ["x", "p"], ["res"])
    mass_matrix_rp = ca.Function("mass_matrix_rp", [q, p, rp], [Mbar], ["q", "p", "rp"], ["Mbar"])
    mass_matrix = ca.Function("mass_matrix", [q, p], [mass_matrix_rp(q, p, zero6)], ["q", "p"], ["Mbar"])

    # projection: min 1/2 |qd' - qd|_Mbar s.t. the held contact rows of eq. 2 and
    # qd'_phi_k = 0 for stuck wheels (rows of sliding contacts / rolling wheels are off)
    held = 1 - ca.vertcat(slip[2], slip[0], slip[1])  # in the order of Aq: lat, long1, long2
    Sel = ca.SX.zeros(2, NQ)
    Sel[0, 3] = 1
    Sel[1, 4] = 1
    Aaug = ca.vertcat(ca.diag(held) @ Aq, ca.diag(sigma) @ Sel)
    Minv_At = ca.solve(Mbar, Aaug.T)
    S = ca.mtimes(Aaug, Minv_At) + ca.diag(ca.vertcat(1 - held, 1 - sigma))
    nu = ca.solve(S, ca.mtimes(Aaug, qd))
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
    project = ca.Function("project", [x, p, sigma], [project_slip(x, p, sigma, zero3, zero6)],
                          ["x", "p", "sigma"], ["x_proj"])

    # powers [W]: electrical input, copper loss, road resistance, rolling friction, slip,
    # and the power that the payload's drive puts in (its constraint is rheonomic)
    V = ca.cos(psi) * qd[0] + ca.sin(psi) * qd[1]
    vslip = ca.mtimes(Aq, qd)  # lat, long1, long2
    if payload:
        ex, ey = _rot(psi)
        lam_p = lam[9:11]  # force of the platform on the payload (world)
        drive = ca.dot(lam_p, rp[2] * ex + rp[3] * ey)
    else:
        drive = ca.SX(0)
    powers = ca.vertcat(
        ca.dot(U, cur),
        P["R"] * ca.dot(cur, cur),
        P["mu_n"] * V**2 + P["mu_b"] * qd[2] ** 2,
        ca.sum1((1 - sigma) * P["delta"] * N * s * qd[3:5]),
        ca.dot(slip * bounds * vs, ca.vertcat(vslip[1], vslip[2], vslip[0])),
        drive,
    )
    power_slip = ca.Function("power_slip", [x, U, p, N, sigma, s, slip, vs, rp], [powers],
                             ["x", "U", "p", "N", "sigma", "s", "slip", "vs", "rp"], ["P"])
    power = ca.Function("power", [x, U, p, N, sigma, s], [power_slip(x, U, p, N, sigma, s, zero3, zero3, zero6)],
                        ["x", "U", "p", "N", "sigma", "s"], ["P"])

    # the road (eq. 17): vertical dynamics of the body and the loads they make
    xr = ca.SX.sym("xr", 3)
    where = (rp[0], rp[1]) if payload else None
    if road_points == 2:  # a flat road (the two-point table of no road): no lookup at all
        grid = ca.SX.sym("grid", road_points)
        heights = ca.SX.sym("heights", road_points)
        table = lambda s_, g_, h_: ca.SX(0)  # noqa: E731
        Nr, Fb, hr, hdr, Vr = road_loads(x, xr, P, grid, heights, table, where)
        road_in, road_names = [grid, heights], ["grid", "heights"]
    elif road_points > 2:  # the piece of the road window under the robot (see window_piece)
        piece = ca.SX.sym("piece", PIECE)
        Nr, Fb, hr, hdr, Vr = piece_loads(x, xr, P, piece, where)
        road_in, road_names = [piece], ["piece"]
    else:
        raise ValueError(f"build_model: road_points is 2 (flat) or a window of more pieces, got {road_points}")
    loads = ca.Function("loads", [x, xr, p, *road_in, rp], [Nr, Fb, hr, hdr],
                        ["x", "xr", "p", *road_names, "rp"], ["N", "F_b", "h", "hdot"])

    # RK4 step + projection; stuck wheels keep their angle exactly. The energies are RK4
    # quadratures of the powers on the same stages.
    # The voltages may ramp within the step: U(t0 + tau) = U + tau dU (dU [V/s]).
    # rp3 (18,): the payload's (r, r', r'') at t0, t0 + h/2 and t0 + h.
    h = ca.SX.sym("h")
    dU = ca.SX.sym("dU", 2)
    rp3 = ca.SX.sym("rp3", 18)
    Um, Ue = U + 0.5 * h * dU, U + h * dU

    def road_rates(xx, rr, pp):
        """Normal loads and the road state's rates (eq. 17, the sprung mass being the
        platform with what it carries) from one evaluation of the suspension force."""
        n_k, fb_ = loads(xx, rr, p, *road_in, pp)[0:2]
        v_ = ca.cos(xx[2]) * xx[NQ] + ca.sin(xx[2]) * xx[NQ + 1]
        return n_k, ca.vertcat(rr[1], fb_ / (P["m1"] + P["mp"]), v_)

    def rates(xx, rr, uu, pp):
        n_k, zr_ = road_rates(xx, rr, pp)
        xd_ = accel_slip(xx, uu, p, n_k, sigma, s, slip, vs, pp)
        pw_ = power_slip(xx, uu, p, n_k, sigma, s, slip, vs, pp)
        return xd_, zr_, pw_

    def held_and_projected(xn_, re_):
        # both wheels stuck and no contact sliding: the whole robot is held
        both = sigma[0] * sigma[1] * all_held
        hold = ca.vertcat(both, both, both, sigma, ca.DM.zeros(NQ + 2))
        return project_slip(hold * x + (1 - hold) * xn_, p, sigma, slip, re_)

    r0, rm, re = rp3[0:6], rp3[6:12], rp3[12:18]
    step_io = [x, xr, U, p, *road_in, sigma, s, slip, vs, h, dU, rp3]
    step_names = ["x", "xr", "U", "p", *road_names, "sigma", "s", "slip", "vs", "h", "dU", "rp3"]
    if not road_points > 2:
        xn, xrn, dE = rk4(lambda xs, ur: rates(*xs, *ur), (x, xr), h, ((U, r0), (Um, rm), (Ue, re)))
        xn = held_and_projected(xn, re)
        step = ca.Function("step", step_io, [xn, xrn, dE], step_names, ["x_next", "xr_next", "dE"])
    # The same step on the fast path (no wheel stuck, no contact sliding), with the step
    # QP solved in the null space of its constraints: the motions the joints and eq. 2 allow
    # are Xdot = Tb(q) w + (the payload's prescribed motion), w = (phi1', phi2'), so
    # Xdd = Tb w' + c and min Z over w' is the 2 x 2 system (Tb' H Tb) w' = -Tb' (H c + g),
    # with H and g from the same Z. It gives the KKT solution's accelerations (to rounding)
    # without the multipliers, which the reactions take from the KKT Function at the rows.
    w = ca.SX.sym("w", 2)
    l_, r_ = P["l"], P["r"]
    Tq = ca.horzcat(
        ca.vertcat(0.5 * r_ * ca.cos(psi), 0.5 * r_ * ca.sin(psi), 0.5 * r_ / l_, 1, 0),
        ca.vertcat(0.5 * r_ * ca.cos(psi), 0.5 * r_ * ca.sin(psi), -0.5 * r_ / l_, 0, 1),
    )  # qdot = Tq w (eq. 4 in the spin rates)
    qdot_w = ca.mtimes(Tq, w)
    Xw = body_positions(q, P, rp[0:2] if payload else None)
    Xd_w = ca.mtimes(ca.jacobian(Xw, q), qdot_w)
    if payload:
        Xd_w = Xd_w + ca.mtimes(ca.jacobian(Xw, rp[0:2]), rp[2:4])
    Tb = ca.jacobian(Xd_w, w)
    c_w = ca.mtimes(ca.jacobian(Xd_w, q), qdot_w)
    if payload:
        c_w = c_w + ca.mtimes(ca.jacobian(Xd_w, rp[0:2]), rp[2:4]) + ca.mtimes(ca.jacobian(Xd_w, rp[2:4]), rp[4:6])
    cq = ca.mtimes(ca.jacobian(qdot_w, q), qdot_w)
    null_kin = ca.Function("null_kin", [q, w, p, rp], [Tb, c_w, Tq, cq])

    def _solve2(A, b):
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        return ca.vertcat((A[1, 1] * b[0] - A[0, 1] * b[1]) / det, (A[0, 0] * b[1] - A[1, 0] * b[0]) / det)

    zero2 = ca.DM.zeros(2)

    def rates_rolling(xx, rr, uu, pp):
        qq, qqd, cc = xx[0:NQ], xx[NQ : 2 * NQ], xx[2 * NQ :]
        n_k, zr_ = road_rates(xx, rr, pp)
        H_, g_ = qp_slip(xx, p, n_k, zero2, s, zero3, vs, pp)[0:2]
        Tb_, c_, Tq_, cq_ = null_kin(qq, qqd[3:5], p, pp)
        wd = _solve2(ca.mtimes([Tb_.T, H_, Tb_]), -ca.mtimes(Tb_.T, ca.mtimes(H_, c_) + g_))
        qdd_ = ca.mtimes(Tq_, wd) + cq_
        didt_ = (uu - P["R"] * cc - P["n"] * P["c"] * qqd[3:5]) / P["L"]  # eq. 14, rows 3-4
        return ca.vertcat(qqd, qdd_, didt_), zr_, power_slip(xx, uu, p, n_k, zero2, s, zero3, vs, pp)

    def onto_rolling(xn_, re_):
        # back onto eq. 2: the spin rates are the independent velocities, qd' = T(q) (phi1', phi2')
        # (RK4 leaves the other velocities off the constraints by O(h^5) as psi turns)
        qn, qdn = xn_[0:NQ], xn_[NQ : 2 * NQ]
        Tn = null_kin(qn, qdn[3:5], p, re_)[2]
        return ca.vertcat(qn, ca.mtimes(Tn, qdn[3:5]), xn_[2 * NQ :])

    road_fns = {}
    if not road_points > 2:
        xn_f, xrn_f, dE_f = rk4(lambda xs, ur: rates_rolling(*xs, *ur), (x, xr), h, ((U, r0), (Um, rm), (Ue, re)))
        xn_f = onto_rolling(xn_f, re)
        step_rolling = ca.Function("step_rolling", step_io, [xn_f, xrn_f, dE_f], step_names,
                                   ["x_next", "xr_next", "dE"])
    else:
        # a road window: the stages are SX Functions, and the MX step looks up the piece
        # under each stage's distance s in the window (road_step)
        kx, kr, a = ca.SX.sym("kx", NX), ca.SX.sym("kr", 3), ca.SX.sym("a")
        stage_io = [x, xr, kx, kr, a, U, p, piece, sigma, s, slip, vs, rp]
        stage_names = ["x", "xr", "kx", "kr", "a", "U", "p", "piece", "sigma", "s", "slip", "vs", "rp"]
        K, R, Pw = ca.SX.sym("K", NX, 4), ca.SX.sym("R", 3, 4), ca.SX.sym("Pw", NPOWER, 4)
        finish_io = [x, xr, K, R, Pw, h, p, sigma, slip, rp]
        finish_names = ["x", "xr", "K", "R", "Pw", "h", "p", "sigma", "slip", "re"]

        def combined():
            # RK4's combination of the stages' rates (columns)
            return tuple(rk4_combine(x0, h, *(M[:, j] for j in range(4))) for x0, M in ((x, K), (xr, R), (None, Pw)))

        for suffix, rate_fn, after in (("", rates, held_and_projected), ("_rolling", rates_rolling, onto_rolling)):
            road_fns["stage" + suffix] = ca.Function(
                "stage" + suffix, stage_io, list(rate_fn(x + a * kx, xr + a * kr, U, rp)), stage_names,
                ["xdot", "xrdot", "P"])
            xn_c, xrn_c, dE_c = combined()
            road_fns["finish" + suffix] = ca.Function(
                "finish" + suffix, finish_io, [after(xn_c, rp), xrn_c, dE_c], finish_names,
                ["x_next", "xr_next", "dE"])
        step = road_step_function("step", road_fns["stage"], road_fns["finish"], road_points, uniform)
        step_rolling = road_step_function("step_rolling", road_fns["stage_rolling"], road_fns["finish_rolling"],
                                          road_points, uniform)
    T = 0.5 * ca.dot(Xdq, Mdiag * Xdq)
    energy_rp = ca.Function(
        "energy_rp", [x, p, rp], [ca.vertcat(T, 0.5 * P["L"] * ca.dot(cur, cur))], ["x", "p", "rp"], ["E"],
    )
    # everything the reaction report needs at one row, from the same expressions
    Nrow = loads(x, xr, p, *road_in, rp)[0]
    _, lam_r, lamf_r, Z_r, _ = kkt_slip(x, p, Nrow, sigma, s, slip, vs, rp)
    _, _, G_r, _, Ef_r, _ = qp_slip(x, p, Nrow, sigma, s, slip, vs, rp)
    R_r = ca.mtimes(G_r.T, lam_r) + ca.mtimes(Ef_r.T, lamf_r)
    report_row = ca.Function(
        "report_row", [x, xr, U, p, *road_in, sigma, s, slip, vs, rp],
        [Nrow, lam_r, lamf_r, Z_r, R_r, kinematics_rp(q, qd, p, rp)[1],
         power_slip(x, U, p, Nrow, sigma, s, slip, vs, rp), energy_rp(x, p, rp)],
        ["x", "xr", "U", "p", *road_names, "sigma", "s", "slip", "vs", "rp"],
        ["N", "lam", "lam_f", "Z", "R", "Xdot", "P", "E"],
    )
    energy = ca.Function("energy", [x, p], [energy_rp(x, p, zero6)], ["x", "p"], ["E"])
    return Model(
        road_points=road_points, payload=payload, road_uniform=road_points > 2 and uniform, nb=nb, nc=nc,
        kinematics=kinematics, kinematics_rp=kinematics_rp, qp=qp, qp_slip=qp_slip, kkt=kkt,
        kkt_slip=kkt_slip, accel=accel, accel_slip=accel_slip, step_rolling=step_rolling, project=project, project_slip=project_slip, step=step,
        loads=loads, constraint_residual=constraint_residual, mass_matrix=mass_matrix,
        mass_matrix_rp=mass_matrix_rp, power=power, power_slip=power_slip, energy=energy,
        energy_rp=energy_rp, report_row=report_row, **road_fns,
    )


JOINED = (3, 4, 5, 7, 8, 9)
"""Body coordinates fixed by the joint rows 0-5 (wheel centres and yaws), in row order."""


def _kkt_solve(H, g, G, gam, Ef, sigma, held, joint_rows, joined):
    """Solve the KKT system of the step QP by block elimination of the joint rows.

    The joint rows read ``Xdd_D = -Gj_P Xdd_P - gamma_j`` (their block on the joined
    coordinates D is the identity), so ``Xdd = S Xdd_P + s0``. The reduced KKT system in
    the 5 primary coordinates, with the 3 rolling rows and the 2 stick rows, is solved in
    closed form, and the joint multipliers follow from the joined rows of the stationarity
    condition: ``lam_j = (H Xdd + g - Gr' lam_r - Ef' lam_f)_D``. A rolling row whose
    contact slides (``held = 0``) reads ``lam_r = 0`` instead, like the stick rows. The
    result is the exact solution of the full system (no regularisation); it only avoids a
    symbolic factorisation of the full matrix.
    """
    nb = H.size1()
    P = [j for j in range(nb) if j not in joined]
    D = list(joined)
    Gj, Gr = G[joint_rows, :], G[6:9, :]
    gj, gr = gam[joint_rows], gam[6:9]
    if not _is_identity(Gj[:, D]):
        raise RuntimeError("joint rows are not in the expected explicit form")
    S = ca.SX.zeros(nb, len(P))
    s0 = ca.SX.zeros(nb)
    for a, j in enumerate(P):
        S[j, a] = 1
    S[D, :] = -Gj[:, P]
    s0[D] = -gj
    Hr = ca.mtimes([S.T, H, S])
    gred = ca.mtimes(S.T, ca.mtimes(H, s0) + g)
    Grr = ca.mtimes(Gr, S)
    grr = gr + ca.mtimes(Gr, s0)
    Efr = ca.mtimes(Ef, S)
    nr = 3
    K = ca.blockcat(
        [
            [Hr, -Grr.T, -Efr.T],
            [ca.diag(held) @ Grr, ca.diag(1 - held), ca.SX.zeros(nr, 2)],
            [ca.diag(sigma) @ Efr, ca.SX.zeros(2, nr), ca.diag(1 - sigma)],
        ]
    )
    sol = ca.solve(K, ca.vertcat(-gred, -held * grr, ca.SX.zeros(2)))
    XP, lam_r, lam_f = sol[: len(P)], sol[len(P) : len(P) + nr], sol[len(P) + nr :]
    Xdd = ca.mtimes(S, XP) + s0
    resid = ca.mtimes(H, Xdd) + g - ca.mtimes(Gr.T, lam_r) - ca.mtimes(Ef.T, lam_f)
    lam_j = resid[D]
    lam = ca.SX.zeros(G.size1())
    lam[joint_rows] = lam_j
    lam[6:9] = held * lam_r  # exactly 0 for a sliding contact
    return Xdd, lam, sigma * lam_f  # exactly 0 for a rolling wheel


def _is_identity(M) -> bool:
    M = ca.simplify(ca.SX(M))
    if M.size1() != M.size2():
        return False
    n = M.size1()
    return all(
        M[i, j].is_constant() and float(ca.DM(M[i, j])) == (1.0 if i == j else 0.0)
        for i in range(n) for j in range(n)
    )


def rolling_multipliers(kkt_slip: ca.Function, payload: bool) -> ca.Function:
    """The multipliers ``lam`` of :attr:`Model.kkt_slip` at a row where both wheels roll
    and no contact slides (``sigma = slip = 0``; with no moving payload, ``rp = 0``):
    ``(x, p, N, s, vs[, rp]) -> lam``. The zeros are put into kkt_slip's own graph, so
    CasADi drops the products with them and the terms they cancel (about 20 % of the
    operations) and the nodes that remain are the same operations on the same values:
    the same numbers, bit for bit, as kkt_slip on such a row (tested)."""
    ins, names = kkt_slip.sx_in(), kkt_slip.name_in()
    fixed = {"sigma", "slip"} | (set() if payload else {"rp"})
    args = [ca.DM.zeros(v.shape) if n in fixed else v for n, v in zip(names, ins)]
    lam = kkt_slip.call(args)[kkt_slip.name_out().index("lam")]
    kept = [(n, v) for n, v in zip(names, ins) if n not in fixed]
    return ca.Function("kkt_rolling_lam", [v for _, v in kept], [lam], [n for n, _ in kept], ["lam"])
