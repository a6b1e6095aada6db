"""The model's build: :func:`build_model` assembles the robot's bodies, Gauss's Z and its
KKT solve, the road and the RK4 step into the named CasADi Functions of :class:`Model`.

Everything numeric calls these Functions. The parts live in their own modules:

- :mod:`gaussopt.model.bodies`: coordinates, positions, masses, constraints, applied
  forces, kinematics, the generalized mass matrix and the projection onto the constraints;
- :mod:`gaussopt.model.kkt`: Gauss's measure of constraint Z (eq. 5), the step QP and its
  closed-form KKT solve;
- :mod:`gaussopt.model.road`: the road of eq. 17, its windows of pieces and the staged
  road step;
- :mod:`gaussopt.model.integrator`: the classical RK4 step.

The names of those modules that the rest of the package uses are importable from here
as well.
"""

from __future__ import annotations

import casadi as ca

from ..problem.frozen import frozen
from .bodies import (
    BODY_NAMES, CONTACT_NAMES, NB, NC, NP, NQ, NX, ROW_JOINT1, ROW_JOINT2, ROW_LAT, ROW_LONG, SPIN, STATE_NAMES,
    Symbols, body_positions, contact_bounds, generalized_functions, kinematics_functions, masses, model_symbols,
    null_space_kinematics, platform_frame_state, projection_functions, rot, velocity_constraints,
)
from .integrator import rk4, rk4_combine
from .kkt import JOINED, gauss_Z, kkt_functions, kkt_solve, qp_functions, rolling_multipliers
from .road import (
    FAR, PIECE, ROAD_STATE_NAMES, ROAD_WINDOW, STEP_IN, loads_function, piece_height, piece_loads, road_loads,
    road_step, road_step_function, window_piece,
)

__all__ = [
    "BODY_NAMES", "CONTACT_NAMES", "FAR", "JOINED", "NB", "NC", "NP", "NPOWER", "NQ", "NX", "PIECE",
    "ROAD_STATE_NAMES", "ROAD_WINDOW", "ROW_JOINT1", "ROW_JOINT2", "ROW_LAT", "ROW_LONG", "SPIN", "STATE_NAMES",
    "STEP_IN", "Model", "ModelKind", "body_positions", "build_model", "contact_bounds", "gauss_Z", "kkt_solve",
    "piece_height", "piece_loads", "platform_frame_state", "road_loads", "road_step", "road_step_function",
    "rolling_multipliers", "window_piece",
]

NPOWER = 6
"""Entries of :attr:`Model.power_slip` (and of the energies accumulated from them): electrical
input, copper loss, road resistance, rolling friction, slip friction, the payload drive."""


@frozen
class Model:
    """The symbolic model, compiled into named CasADi Functions (built once).

    Common inputs: ``x`` (12,) state (q, qdot, i1, i2); ``U`` (2,) voltages [V];
    ``p`` (NP,) parameters (:meth:`gaussopt.problem.robot.Robot.vector`); ``N`` (2,) normal loads of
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


@frozen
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


def _accel_functions(S: Symbols, Xdd_sol):
    """``accel_slip`` and ``accel``: the state derivative (eq. 14) from the KKT solution."""
    x, U, p, N, sigma, s, slip, vs, rp, P = S.x, S.U, S.p, S.N, S.sigma, S.s, S.slip, S.vs, S.rp, S.P
    # generalized accelerations: A is the midpoint of the wheel centres
    qdd = ca.vertcat(
        0.5 * (Xdd_sol[3] + Xdd_sol[7]),
        0.5 * (Xdd_sol[4] + Xdd_sol[8]),
        Xdd_sol[2],
        Xdd_sol[SPIN[0]],
        Xdd_sol[SPIN[1]],
    )
    didt = (U - P["R"] * S.cur - P["n"] * P["c"] * S.qd[3:5]) / P["L"]  # eq. 14, rows 3-4
    xdot = ca.vertcat(S.qd, qdd, didt)
    accel_slip = ca.Function("accel_slip", [x, U, p, N, sigma, s, slip, vs, rp], [xdot])
    accel = ca.Function(
        "accel", [x, U, p, N, sigma, s], [accel_slip(x, U, p, N, sigma, s, S.zero3, S.zero3, S.zero6)],
        ["x", "U", "p", "N", "sigma", "s"], ["xdot"],
    )
    return accel_slip, accel


def _power_functions(S: Symbols, Aq, bounds, lam):
    """``power_slip`` and ``power`` [W]: electrical input, copper loss, road resistance,
    rolling friction, slip, and the power that the payload's drive puts in (its constraint
    is rheonomic)."""
    x, qd, cur, U, p, N, sigma, s, slip, vs, rp, P = (S.x, S.qd, S.cur, S.U, S.p, S.N, S.sigma, S.s, S.slip, S.vs,
                                                       S.rp, S.P)
    psi = S.q[2]
    V = ca.cos(psi) * qd[0] + ca.sin(psi) * qd[1]
    vslip = ca.mtimes(Aq, qd)  # lat, long1, long2
    if S.payload:
        ex, ey = rot(psi)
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
    power = ca.Function("power", [x, U, p, N, sigma, s],
                        [power_slip(x, U, p, N, sigma, s, S.zero3, S.zero3, S.zero6)],
                        ["x", "U", "p", "N", "sigma", "s"], ["P"])
    return power_slip, power


def _solve2(A, b):
    """The solution of the 2 x 2 system A y = b through A's inverse (Cramer's rule). The
    inverse's entries depend on A alone: for the fast path's A, the parameters alone, so
    the four stages of a step (their common subexpressions merged) share them, and each
    stage multiplies."""
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    i00, i01, i10, i11 = A[1, 1] / det, -A[0, 1] / det, -A[1, 0] / det, A[0, 0] / det
    return ca.vertcat(i00 * b[0] + i01 * b[1], i10 * b[0] + i11 * b[1])


def _stage_rates(S: Symbols, fns: dict, road_in: list, all_held):
    """The rates at an RK4 stage and the ends of a step, as Python functions of expressions:
    ``rates(x, xr, U, rp) -> (x', xr', P)`` and ``held_and_projected(x_next, rp_end)`` for
    the general step, and ``rates_rolling``, ``onto_rolling`` for the fast path (no wheel
    stuck, no contact sliding), where the step QP is solved in the null space of its
    constraints: with Xdd = Tb w' + c (:func:`gaussopt.model.bodies.null_space_kinematics`),
    min Z over w' is the 2 x 2 system (Tb' H Tb) w' = -Tb' (H c + g), with H and g from the
    same Z. It gives the KKT solution's accelerations (to rounding) without the
    multipliers.

    The fast path writes that QP in the platform frame
    (:func:`gaussopt.model.bodies.platform_frame_state`): Z is the same scalar in any
    frame, so its minimiser w' is too, and there the allowed motions Tb do not depend on
    the state, the velocity products c hold no rotation and Tb' H Tb depends on the
    parameters alone (the four stages of a step share it and its inverse)."""
    x, p, sigma, s, slip, vs, P = S.x, S.p, S.sigma, S.s, S.slip, S.vs, S.P
    loads, accel_slip, power_slip = fns["loads"], fns["accel_slip"], fns["power_slip"]
    project_slip, qp_slip = fns["project_slip"], fns["qp_slip"]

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

    null_kin = null_space_kinematics(S)
    zero2, zero3 = ca.DM.zeros(2), S.zero3

    def rates_rolling(xx, rr, uu, pp):
        qq, qqd, cc = xx[0:NQ], xx[NQ : 2 * NQ], xx[2 * NQ :]
        n_k, zr_ = road_rates(xx, rr, pp)
        xB = platform_frame_state(xx)
        H_, g_ = qp_slip(xB, p, n_k, zero2, s, zero3, vs, pp)[0:2]
        Tb_, c_ = null_kin(xB[0:NQ], qqd[3:5], p, pp)[0:2]
        wd = _solve2(ca.mtimes([Tb_.T, H_, Tb_]), -ca.mtimes(Tb_.T, ca.mtimes(H_, c_) + g_))
        Tq_, cq_ = null_kin(qq, qqd[3:5], p, pp)[2:4]
        qdd_ = ca.mtimes(Tq_, wd) + cq_
        didt_ = (uu - P["R"] * cc - P["n"] * P["c"] * qqd[3:5]) / P["L"]  # eq. 14, rows 3-4
        return ca.vertcat(qqd, qdd_, didt_), zr_, power_slip(xx, uu, p, n_k, zero2, s, zero3, vs, pp)

    def onto_rolling(xn_, re_):
        # back onto eq. 2: the spin rates are the independent velocities, qd' = T(q) (phi1', phi2')
        # (RK4 leaves the other velocities off the constraints by O(h^5) as psi turns)
        qn, qdn = xn_[0:NQ], xn_[NQ : 2 * NQ]
        Tn = null_kin(qn, qdn[3:5], p, re_)[2]
        return ca.vertcat(qn, ca.mtimes(Tn, qdn[3:5]), xn_[2 * NQ :])

    return rates, held_and_projected, rates_rolling, onto_rolling


def _steps(S: Symbols, fns: dict, xr, road_in: list, road_names: list, all_held, road_points: int,
           uniform: bool) -> dict:
    """The Functions ``step`` and ``step_rolling`` (and a road model's ``stage``, ``finish``
    and their rolling twins): RK4 step + projection; stuck wheels keep their angle exactly.
    The energies are RK4 quadratures of the powers on the same stages. The voltages may
    ramp within the step: U(t0 + tau) = U + tau dU (dU [V/s]); rp3 (18,): the payload's
    (r, r', r'') at t0, t0 + h/2 and t0 + h."""
    x, U, p, sigma, s, slip, vs, rp = S.x, S.U, S.p, S.sigma, S.s, S.slip, S.vs, S.rp
    h = ca.SX.sym("h")
    dU = ca.SX.sym("dU", 2)
    rp3 = ca.SX.sym("rp3", 18)
    rates, held_and_projected, rates_rolling, onto_rolling = _stage_rates(S, fns, road_in, all_held)
    if road_points > 2:
        return _road_stages(S, xr, road_in[0], h, (rates, held_and_projected, rates_rolling, onto_rolling),
                            road_points, uniform)
    Um, Ue = U + 0.5 * h * dU, U + h * dU
    r0, rm, re = rp3[0:6], rp3[6:12], rp3[12:18]
    step_io = [x, xr, U, p, *road_in, sigma, s, slip, vs, h, dU, rp3]
    step_names = ["x", "xr", "U", "p", *road_names, "sigma", "s", "slip", "vs", "h", "dU", "rp3"]
    inputs3 = ((U, r0), (Um, rm), (Ue, re))
    xn, xrn, dE = rk4(lambda xs, ur: rates(*xs, *ur), (x, xr), h, inputs3)
    xn = held_and_projected(xn, re)
    step = ca.Function("step", step_io, [xn, xrn, dE], step_names, ["x_next", "xr_next", "dE"])
    xn_f, xrn_f, dE_f = rk4(lambda xs, ur: rates_rolling(*xs, *ur), (x, xr), h, inputs3)
    xn_f = onto_rolling(xn_f, re)
    step_rolling = ca.Function("step_rolling", step_io, [xn_f, xrn_f, dE_f], step_names,
                               ["x_next", "xr_next", "dE"])
    return {"step": step, "step_rolling": step_rolling}


def _road_stages(S: Symbols, xr, piece, h, stage_rates: tuple, road_points: int, uniform: bool) -> dict:
    """A road window's steps: the stages are SX Functions, and the MX step looks up the
    piece under each stage's distance s in the window (:func:`gaussopt.model.road.road_step`)."""
    x, U, p, sigma, s, slip, vs, rp = S.x, S.U, S.p, S.sigma, S.s, S.slip, S.vs, S.rp
    rates, held_and_projected, rates_rolling, onto_rolling = stage_rates
    kx, kr, a = ca.SX.sym("kx", NX), ca.SX.sym("kr", 3), ca.SX.sym("a")
    stage_io = [x, xr, kx, kr, a, U, p, piece, sigma, s, slip, vs, rp]
    stage_names = ["x", "xr", "kx", "kr", "a", "U", "p", "piece", "sigma", "s", "slip", "vs", "rp"]
    K, R, Pw = ca.SX.sym("K", NX, 4), ca.SX.sym("R", 3, 4), ca.SX.sym("Pw", NPOWER, 4)
    finish_io = [x, xr, K, R, Pw, h, p, sigma, slip, rp]
    finish_names = ["x", "xr", "K", "R", "Pw", "h", "p", "sigma", "slip", "re"]

    def combined():
        # RK4's combination of the stages' rates (columns)
        return tuple(rk4_combine(x0, h, *(M[:, j] for j in range(4))) for x0, M in ((x, K), (xr, R), (None, Pw)))

    road_fns = {}
    for suffix, rate_fn, after in (("", rates, held_and_projected), ("_rolling", rates_rolling, onto_rolling)):
        road_fns["stage" + suffix] = ca.Function(
            "stage" + suffix, stage_io, list(rate_fn(x + a * kx, xr + a * kr, U, rp)), stage_names,
            ["xdot", "xrdot", "P"])
        xn_c, xrn_c, dE_c = combined()
        road_fns["finish" + suffix] = ca.Function(
            "finish" + suffix, finish_io, [after(xn_c, rp), xrn_c, dE_c], finish_names,
            ["x_next", "xr_next", "dE"])
    road_fns["step"] = road_step_function("step", road_fns["stage"], road_fns["finish"], road_points, uniform)
    road_fns["step_rolling"] = road_step_function("step_rolling", road_fns["stage_rolling"],
                                                  road_fns["finish_rolling"], road_points, uniform)
    return road_fns


def _energy_functions(S: Symbols, Xdq, Mdiag):
    """``energy_rp`` and ``energy`` [J]: kinetic energy of all the bodies, magnetic energy."""
    x, p, rp = S.x, S.p, S.rp
    T = 0.5 * ca.dot(Xdq, Mdiag * Xdq)
    energy_rp = ca.Function(
        "energy_rp", [x, p, rp], [ca.vertcat(T, 0.5 * S.P["L"] * ca.dot(S.cur, S.cur))], ["x", "p", "rp"], ["E"],
    )
    energy = ca.Function("energy", [x, p], [energy_rp(x, p, S.zero6)], ["x", "p"], ["E"])
    return energy_rp, energy


def _report_row(S: Symbols, fns: dict, xr, road_in: list, road_names: list) -> ca.Function:
    """``report_row``: everything the reaction report needs at one row, from the same
    expressions as the step."""
    x, q, qd, U, p, sigma, s, slip, vs, rp = S.x, S.q, S.qd, S.U, S.p, S.sigma, S.s, S.slip, S.vs, S.rp
    Nrow = fns["loads"](x, xr, p, *road_in, rp)[0]
    _, lam_r, lamf_r, Z_r, _ = fns["kkt_slip"](x, p, Nrow, sigma, s, slip, vs, rp)
    _, _, G_r, _, Ef_r, _ = fns["qp_slip"](x, p, Nrow, sigma, s, slip, vs, rp)
    R_r = ca.mtimes(G_r.T, lam_r) + ca.mtimes(Ef_r.T, lamf_r)
    return ca.Function(
        "report_row", [x, xr, U, p, *road_in, sigma, s, slip, vs, rp],
        [Nrow, lam_r, lamf_r, Z_r, R_r, fns["kinematics_rp"](q, qd, p, rp)[1],
         fns["power_slip"](x, U, p, Nrow, sigma, s, slip, vs, rp), fns["energy_rp"](x, p, rp)],
        ["x", "xr", "U", "p", *road_names, "sigma", "s", "slip", "vs", "rp"],
        ["N", "lam", "lam_f", "Z", "R", "Xdot", "P", "E"],
    )


def build_model(road_points: int = 2, payload: bool = False, uniform: bool = True) -> Model:
    """Build the symbolic model and its Functions. Call once per structure (flat or with a
    road window of ``road_points`` pieces, with or without a moving payload, windows with
    equally spaced breakpoints or not: ``uniform``); reuse the result (it does not depend on
    the parameter values)."""
    S = model_symbols(payload)
    fns: dict = {}
    Xq, Jb, Xdq, fns["kinematics_rp"], fns["kinematics"] = kinematics_functions(S)
    Mdiag = masses(S.P, payload)
    bounds = contact_bounds(S.P, S.N)
    (H, g0, G, gam, Ef, Z, Xdd), fns["qp_slip"], fns["qp"] = qp_functions(S, Xq, Xdq, Mdiag, bounds)
    Xdd_sol, lam, fns["kkt_slip"], fns["kkt"] = kkt_functions(S, H, g0, G, gam, Ef, Z, Xdd)
    fns["accel_slip"], fns["accel"] = _accel_functions(S, Xdd_sol)
    Aq = velocity_constraints(S)
    Mbar, fns["constraint_residual"], fns["mass_matrix_rp"], fns["mass_matrix"] = generalized_functions(
        S, Aq, Jb, Mdiag)
    all_held, fns["project_slip"], fns["project"] = projection_functions(S, Aq, Mbar)
    fns["power_slip"], fns["power"] = _power_functions(S, Aq, bounds, lam)
    xr, road_in, road_names, fns["loads"] = loads_function(S, road_points)
    fns.update(_steps(S, fns, xr, road_in, road_names, all_held, road_points, uniform))
    fns["energy_rp"], fns["energy"] = _energy_functions(S, Xdq, Mdiag)
    fns["report_row"] = _report_row(S, fns, xr, road_in, road_names)
    return Model(road_points=road_points, payload=payload, road_uniform=road_points > 2 and uniform, nb=S.nb,
                 nc=NC + (3 if payload else 0), **fns)
