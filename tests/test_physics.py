"""Physics of the simulator, checked against oracles that do not use gaussopt.model.

1. Eq. 14 of the seed paper, coded here from the robot's fields and integrated by scipy,
   against ``Simulator.run`` (whole trajectory) and against ``Model.accel`` (pointwise).
2. Gauss's principle itself: the KKT accelerations minimise eq. 5 (coded here in numpy)
   over all accelerations the constraints allow, with the exact quadratic excess.
3. Eq. 18: Z_min = 1/2 R' M^+ R with R the total constraint force.
4. The conic QP (friction bound) and the closed-form KKT solve agree where they must.
5. Stick and breakaway of rolling friction (eq. 16) against the closed-form stall current.
6. Constraint drift over a long run.
7. Every shipped problem runs.

State conventions (see gaussopt.model): x (12,) = (x, y, psi, phi1, phi2, xdot, ydot,
psidot, phi1dot, phi2dot, i1, i2); body coordinates (11,) = (xC, yC, psi, xw1, yw1,
theta1, phi1, xw2, yw2, theta2, phi2). Wheel 1 spins at (V + l Omega)/r.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from gaussopt.model.qp import GaussQP
from gaussopt.model.graph import NB, SPIN, build_model
from gaussopt.problem.robot import Robot, default_robot
from gaussopt.problem import InitialState, VoltageSchedule, load_problem, shipped_problems
from gaussopt.simulation.simulator import Simulator, simulate

# the shipped problems with a voltage schedule (the others are optimisation problems,
# which run in test_optimize.py)
SIMULATION_PROBLEMS = [p for p in shipped_problems() if load_problem(p).voltages is not None]

# ---- tolerances ------------------------------------------------------------------------

EQ14_TRAJ_TOL = 1e-8
"""Max abs difference of every state between Simulator.run (RK4, dt = 1e-4) and the
scipy oracle (DOP853 at 1e-13) over 5 s. RK4's global error at h/tau = 0.02 (tau = L/R =
5 ms, the stiffest scale) is ~1e-9 A in the currents; 1e-8 leaves room for that but not
for any modelling difference (a wrong term in eq. 14 shows up at >= 1e-4)."""
EQ14_DT = 1e-4
EQ14_POINT_TOL = 1e-10
"""Relative (to the size of the terms of each equation) difference between Model.accel
and eq. 14 at a state: both are exact formulas, so only rounding (~1e-15) differs; 1e-10
is generous for the conditioning of the 22x22 KKT elimination."""
IDENTITY_TOL = 1e-9
"""Relative error of Z(Xdd* + Nz) - Z(Xdd*) = 1/2 (Nz)' M (Nz): an algebraic identity, so
only the cancellation in the difference (eps * Z/q with q >= 1e-3 Z) and the rounding of
Xdd* enter, both < 1e-12."""
FEASIBLE_TOL = 1e-12
"""|G Xdd* + gamma| relative to max(|gamma|, |G| |Xdd*|, 1): the KKT solve enforces the
constraint rows exactly up to rounding of an O(1)-conditioned elimination."""
Z_MATCH_TOL = 1e-10
"""Relative difference between the model's Z and eq. 5 coded here (same formula,
different order of operations: rounding only)."""
EQ18_TOL = 1e-10
"""Relative difference between Z_min and 1/2 R' M^+ R: an identity at the exact KKT point;
both sides are sums of squares (no cancellation), so only rounding of lam enters."""
MASSLESS_R_TOL = 1e-10
"""|R_j| on massless coordinates relative to max |R|: stationarity there reads 0 = R_j."""
CONIC_TOL = 1e-9
"""Relative (to each vector's max norm) difference between the qrqp active-set solution
and the closed-form KKT solve of the same equality QP: both are direct solves, qrqp's
stopping tolerance is far below this."""
BREAKAWAY_T_TOL = 1e-9
"""|t_event - t_b| [s]. At dt = 1e-4 (h/tau = 0.02) RK4 reproduces the exponential stall
current to ~1e-11 relative; with di/dt = (U - U*)/L at t_b that is ~1e-11 s in time, and
the event is located by root finding to ~1e-15 s."""
BREAKAWAY_DT = 1e-4
SHIPPED_BREAKAWAY_T_TOL = 1e-6
"""|t_event - t_b| [s] for the shipped stick_breakaway problem at its dt = 1e-3 (h/tau =
0.2): RK4's error on the exponential is ~2e-6 per step, i.e. ~2e-7 s in the crossing."""
DRIFT_TOL = 1e-9
"""max |A(q) qdot| [m/s] over a 60 s run: the velocity projection after each step keeps
it at rounding level (~1e-15); 1e-9 is the acceptance bar of the brief."""

ROUNDING_TOL = 1e-14
"""Relative difference of two evaluations of the same closed formula in a different order
(m, J, N_k, the applied forces, k dt): a few ulps."""
RANK_TOL = 1e-12
"""Singular values of the constraint rows below this fraction of the largest count as
zero: the rows are well conditioned (smallest/largest singular value ~0.08), rounding
gives ~1e-16."""
ROLLING_LAM_F_TOL = 1e-12
"""|lam_f| [N m] of a rolling wheel: 0 by the row (1 - sigma) lam_f = 0; the KKT solve
gives ~1e-15 (rounding of the 22x22 solve), qrqp exactly 0."""
HOLDING_TOL = 1e-12
"""Relative: a held wheel's friction moment is -n c i_k (statics of the wheel at rest)."""
STALL_CURRENT_TOL_COARSE = 1e-5
"""Stall current vs U/R (1 - exp(-t R/L)), relative to U/R, at dt = 1e-3: RK4's error on
exp(-h/tau) at h/tau = 0.2 is 3e-6 relative per step, at most ~1e-5 at the peak."""
STALL_CURRENT_TOL_FINE = 1e-9
"""The same at dt = 1e-4 (h/tau = 0.02): ~3e-11 per step, ~1e-10 over the transient."""
PIVOT_TOL = 1e-12
"""|V - l Omega| [m/s] while wheel 2 is stuck (its centre still): its spin rate is held at
exactly 0 and the projection enforces eq. 2 to rounding."""


# ---- fixtures --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def model():
    return build_model()


@pytest.fixture(scope="module")
def qp(model):
    return GaussQP(model)


@pytest.fixture(scope="module")
def robot() -> Robot:
    return default_robot()


@pytest.fixture(scope="module")
def sim(robot, model, qp) -> Simulator:
    return Simulator(robot, model=model, qp=qp)


SEED_TURN = VoltageSchedule(times=(0.0, 2.0), U1=(12.0, 12.0), U2=(12.0, 6.0))


# ---- the oracle: eq. 14 coded from the robot's fields -------------------------------------


@dataclass(frozen=True)
class Eq14:
    """Eq. 14 of the seed paper, with m, J from the bodies (NOTES.md) and l/r in the
    friction term of the Omega equation. State y = (x, y, psi, phi1, phi2, V, Omega, i1, i2)."""

    m1: float
    J1: float
    a: float
    l: float
    r: float
    mk: float
    Jy: float
    Jz: float
    n: float
    c: float
    R: float
    L: float
    mu_n: float
    mu_b: float
    delta: float
    N1: float
    N2: float

    @classmethod
    def of(cls, rb: Robot) -> "Eq14":
        pl, w, mo, g = rb.platform, rb.wheels, rb.motors, rb.gravity
        # static loads by moments about the driving axle (casters carry m1 g a / b)
        Nk = 0.5 * (pl.mass * g * (pl.wheelbase - pl.com_offset) / pl.wheelbase + 2 * w.mass * g)
        return cls(
            m1=pl.mass, J1=pl.yaw_inertia, a=pl.com_offset, l=w.half_track, r=w.radius,
            mk=w.mass, Jy=w.spin_inertia, Jz=w.yaw_inertia, n=mo.gear_ratio, c=mo.constant,
            R=mo.resistance, L=mo.inductance, mu_n=rb.resistance_linear,
            mu_b=rb.resistance_angular, delta=rb.rolling_friction, N1=Nk, N2=Nk,
        )

    @property
    def m(self) -> float:
        return self.m1 + 2 * (self.Jy + self.mk * self.r**2) / self.r**2

    @property
    def J(self) -> float:
        return (
            self.J1 + self.m1 * self.a**2
            + 2 * (self.Jy + self.mk * self.r**2) * self.l**2 / self.r**2 + 2 * self.Jz
        )

    def terms(self, V, Om, i1, i2, U1, U2, Mfr1=0.0, Mfr2=0.0):
        """The right-hand sides' terms: (m Vdot terms, J Omegadot terms, L di1 terms,
        L di2 terms), each a tuple whose sum is the right-hand side."""
        n, c, r, l = self.n, self.c, self.r, self.l
        tV = (n * c / r * (i1 + i2), -self.mu_n * V, (Mfr1 + Mfr2) / r, self.m1 * self.a * Om**2)
        tO = (n * c * l / r * (i1 - i2), -self.mu_b * Om, l / r * (Mfr1 - Mfr2),
              -self.m1 * self.a * V * Om)
        t1 = (U1, -self.R * i1, -n * c * (V + l * Om) / r)
        t2 = (U2, -self.R * i2, -n * c * (V - l * Om) / r)
        return tV, tO, t1, t2

    def rhs(self, t, y, U1, U2, Mfr1=0.0, Mfr2=0.0):
        _, _, psi, _, _, V, Om, i1, i2 = y
        tV, tO, t1, t2 = self.terms(V, Om, i1, i2, U1, U2, Mfr1, Mfr2)
        l, r = self.l, self.r
        return np.array([
            V * math.cos(psi), V * math.sin(psi), Om, (V + l * Om) / r, (V - l * Om) / r,
            sum(tV) / self.m, sum(tO) / self.J, sum(t1) / self.L, sum(t2) / self.L,
        ])


def state_from(psi, V, Om, i1, i2, l, r, x=0.0, y=0.0, phi1=0.0, phi2=0.0) -> np.ndarray:
    """The simulator's 12-state with qdot from (V, Omega) by eq. 4."""
    return np.array([
        x, y, psi, phi1, phi2,
        V * math.cos(psi), V * math.sin(psi), Om, (V + l * Om) / r, (V - l * Om) / r, i1, i2,
    ])


def applied_forces(e: Eq14, x: np.ndarray, sigma, s) -> np.ndarray:
    """Applied generalized forces on the 11 body coordinates, coded from the brief:
    road resistance -mu_n V e_x on the platform, moment -mu_b Omega, drive n c i_k and
    rolling friction (1 - sigma_k)(-delta N_k s_k) on wheel k's spin."""
    psi = x[2]
    ex = np.array([math.cos(psi), math.sin(psi)])
    V = ex @ x[5:7]
    F = np.zeros(NB)
    F[0:2] = -e.mu_n * V * ex
    F[2] = -e.mu_b * x[7]
    for k, Nk in enumerate((e.N1, e.N2)):
        F[SPIN[k]] = e.n * e.c * x[10 + k] + (1 - sigma[k]) * (-e.delta * Nk * s[k])
    return F


def masses(e: Eq14) -> np.ndarray:
    return np.array([e.m1, e.m1, e.J1, e.mk, e.mk, e.Jz, e.Jy, e.mk, e.mk, e.Jz, e.Jy])


def gauss_Z(Xdd, Mdiag, F) -> float:
    """Eq. 5: Z = 1/2 sum_j m_j (Xdd_j - F_j/m_j)^2 over the coordinates with m_j > 0."""
    on = Mdiag > 0
    return 0.5 * float(np.sum(Mdiag[on] * (Xdd[on] - F[on] / Mdiag[on]) ** 2))


def rolling_sign(x) -> np.ndarray:
    return np.where(np.asarray(x)[8:10] < 0, -1.0, 1.0)


def rel_err(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


# ---- 1. eq. 14 as an oracle ----------------------------------------------------------------


def eq14_trajectory(e: Eq14, schedule: VoltageSchedule, t: np.ndarray) -> np.ndarray:
    """Integrate eq. 14 (no rolling friction) piecewise between the voltage switches and
    evaluate the dense output on ``t``; returns (9, len(t))."""
    edges = [*schedule.times, float(t[-1])]
    y0 = np.zeros(9)
    Y = np.full((9, len(t)), np.nan)
    for k in range(len(schedule.times)):
        t0, t1 = edges[k], edges[k + 1]
        if t1 <= t0:
            continue
        sol = solve_ivp(
            e.rhs, (t0, t1), y0, method="DOP853", rtol=1e-13, atol=1e-13,
            args=(schedule.U1[k], schedule.U2[k]), dense_output=True,
        )
        assert sol.success, sol.message
        sel = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
        Y[:, sel] = sol.sol(np.clip(t[sel], t0, t1))
        y0 = sol.y[:, -1]
    assert np.all(np.isfinite(Y))
    return Y


@pytest.mark.slow
def test_eq14_oracle_whole_trajectory(model, qp):
    """Simulator.run (Gauss QP per RK4 stage) reproduces eq. 14 integrated by scipy,
    seed_turn schedule, no rolling friction, every state at every row."""
    rb = replace(default_robot(), rolling_friction=0.0)
    e = Eq14.of(rb)
    res = Simulator(rb, model=model, qp=qp).run(InitialState(), SEED_TURN, 5.0, EQ14_DT)
    assert res.success, res.message
    assert len(res.t) == 50001
    Y = eq14_trajectory(e, SEED_TURN, res.t)
    cols = res.columns()
    names = ("x", "y", "psi", "phi1", "phi2", "V", "Omega", "i1", "i2")
    errors = {name: float(np.max(np.abs(cols[name] - Y[k]))) for k, name in enumerate(names)}
    print("eq. 14 max abs errors:", {k: f"{v:.3e}" for k, v in errors.items()})
    bad = {k: v for k, v in errors.items() if not v <= EQ14_TRAJ_TOL}
    assert not bad, f"states off eq. 14 by more than {EQ14_TRAJ_TOL}: {bad}"


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    psi=st.floats(-math.pi, math.pi),
    V=st.floats(-2.0, 2.0),
    Om=st.floats(-3.0, 3.0),
    i1=st.floats(-20.0, 20.0),
    i2=st.floats(-20.0, 20.0),
    U1=st.floats(-24.0, 24.0),
    U2=st.floats(-24.0, 24.0),
    Jz=st.sampled_from([0.0, 0.02]),
)
def test_eq14_pointwise_accel(model, psi, V, Om, i1, i2, U1, U2, Jz):
    """Model.accel (friction on, s = sign(phi_dot)) equals eq. 14's right-hand sides with
    M_fr,k = -delta N_k s_k, at random rolling states."""
    rb = default_robot()
    rb = replace(rb, wheels=replace(rb.wheels, yaw_inertia=Jz))
    e = Eq14.of(rb)
    x = state_from(psi, V, Om, i1, i2, e.l, e.r, x=1.3, y=-0.7, phi1=2.0, phi2=-5.0)
    s = rolling_sign(x)
    N = np.array([e.N1, e.N2])
    xd = np.array(model.accel(x, [U1, U2], rb.vector(), N, [0.0, 0.0], s)).ravel()
    Mfr = (-e.delta * e.N1 * s[0], -e.delta * e.N2 * s[1])
    tV, tO, t1, t2 = e.terms(V, Om, i1, i2, U1, U2, *Mfr)
    Vd, Od = sum(tV) / e.m, sum(tO) / e.J
    # error measured against the size of the individual terms (friction moments counted
    # one by one), so that cancellations in a sum cannot make the bar arbitrarily tight
    fr = sum(map(abs, Mfr))
    scaleV = (sum(map(abs, tV[:2])) + fr / e.r + abs(tV[3])) / e.m + abs(V * Om)
    scaleO = (abs(tO[0]) + abs(tO[1]) + e.l / e.r * fr + abs(tO[3])) / e.J
    c, sn = math.cos(psi), math.sin(psi)
    # qdd predicted by eq. 14 through eq. 4: x'' = Vdot cos - V Om sin, ...
    qdd = np.array([Vd * c - V * Om * sn, Vd * sn + V * Om * c, Od,
                    (Vd + e.l * Od) / e.r, (Vd - e.l * Od) / e.r])
    qscale = np.array([scaleV, scaleV, scaleO, (scaleV + e.l * scaleO) / e.r,
                       (scaleV + e.l * scaleO) / e.r])
    # norm-wise relative: the KKT elimination couples all coordinates, so its rounding
    # is relative to the largest acceleration, not to each one
    assert np.all(np.abs(xd[5:10] - qdd) <= EQ14_POINT_TOL * np.max(qscale)), (xd[5:10], qdd)
    di = np.array([sum(t1), sum(t2)]) / e.L
    iscale = np.array([sum(map(abs, t1)), sum(map(abs, t2))]) / e.L
    assert np.all(np.abs(xd[10:12] - di) <= EQ14_POINT_TOL * iscale), (xd[10:12], di)
    assert np.array_equal(xd[0:5], x[5:10])  # qdot passes through


def test_reduced_mass_and_inertia_match_robot(robot):
    """The m, J coded in the oracle equal the library's derived ones (the oracle would be
    pointless if it silently used the same numbers; this only pins the definitions)."""
    e = Eq14.of(robot)
    assert math.isclose(e.m, robot.m, rel_tol=ROUNDING_TOL)
    assert math.isclose(e.J, robot.J, rel_tol=ROUNDING_TOL)
    assert math.isclose(e.N1, robot.static_loads()[0], rel_tol=ROUNDING_TOL)


# ---- 2. the principle itself -------------------------------------------------------------


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    psi=st.floats(-math.pi, math.pi),
    V=st.floats(-2.0, 2.0),
    Om=st.floats(-3.0, 3.0),
    i1=st.floats(-20.0, 20.0),
    i2=st.floats(-20.0, 20.0),
    sigma=st.sampled_from([(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]),
    Jz=st.sampled_from([0.0, 0.02]),
    log_kappa=st.floats(-3.0, 3.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_gauss_principle_minimum(model, psi, V, Om, i1, i2, sigma, Jz, log_kappa, seed):
    """Among all accelerations the constraints allow, the KKT solution minimises Z of
    eq. 5, and Z(Xdd* + Nz) - Z(Xdd*) = 1/2 (Nz)' M (Nz) exactly."""
    rb = default_robot()
    rb = replace(rb, wheels=replace(rb.wheels, yaw_inertia=Jz))
    e = Eq14.of(rb)
    p = rb.vector()
    N = np.array([e.N1, e.N2])
    x = state_from(psi, V, Om, i1, i2, e.l, e.r, x=0.4, y=2.0)
    s = rolling_sign(x)
    Xs, lam, lam_f, Zs, Fm = (np.array(v).ravel() for v in model.kkt(x, p, N, sigma, s))
    _, _, G, gam, Ef, _ = (np.array(v) for v in model.qp(x, p, N, sigma, s))
    gam = gam.ravel()

    # feasibility of the minimiser
    scale = max(1.0, np.max(np.abs(gam)), np.max(np.abs(G) @ np.abs(Xs)))
    assert np.max(np.abs(G @ Xs + gam)) <= FEASIBLE_TOL * scale
    stuck = [k for k in range(2) if sigma[k] == 1.0]
    for k in stuck:
        assert abs(Xs[SPIN[k]]) <= FEASIBLE_TOL * max(1.0, np.max(np.abs(Xs)))

    # eq. 5 coded here agrees with the model's Z and applied forces
    Md = masses(e)
    F = applied_forces(e, x, sigma, s)
    assert np.allclose(Fm, F, rtol=ROUNDING_TOL, atol=ROUNDING_TOL * np.max(np.abs(F)))
    Z_star = gauss_Z(Xs, Md, F)
    assert abs(Z_star - float(Zs[0])) <= Z_MATCH_TOL * max(Z_star, 1e-300)

    # null space of the constraint rows (incl. the stick rows of stuck wheels), by SVD
    A = np.vstack([G, Ef[stuck, :]]) if stuck else G
    _, sv, Vt = np.linalg.svd(A)
    rank = int(np.sum(sv > RANK_TOL * sv[0]))
    assert rank == A.shape[0]  # independent rows
    Nmat = Vt[rank:].T
    assert Nmat.shape[1] == 2 - len(stuck)  # the robot's degrees of freedom: V, Omega

    rng = np.random.default_rng(seed)
    for _ in range(3):
        z = rng.standard_normal(Nmat.shape[1])
        d = Nmat @ z
        q1 = 0.5 * d @ (Md * d)
        assert q1 > 0.0  # M is positive definite on the feasible directions
        target = 10.0**log_kappa * max(Z_star, 1.0)
        d = d * math.sqrt(target / q1)
        q = 0.5 * d @ (Md * d)
        Z = gauss_Z(Xs + d, Md, F)
        assert Z > Z_star
        assert abs((Z - Z_star) - q) <= IDENTITY_TOL * q, (Z - Z_star, q)


# ---- 3. eq. 18 ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def seed_run(sim):
    res = sim.run(InitialState(), SEED_TURN, 5.0, 1e-3)
    assert res.success, res.message
    return res


@pytest.mark.slow
def test_eq18_Zmin_is_constraint_force_energy(sim, seed_run):
    """Along seed_turn (friction on): Z_min = 1/2 R' M^+ R, R = G' lam + Ef' lam_f, and
    R = 0 on the massless coordinates (wheel yaws with Jz = 0)."""
    e = Eq14.of(sim.robot)
    Md = masses(e)
    on = Md > 0
    assert not on.all()  # default robot: Jz = 0, so the check on massless rows is live
    worst = 0.0
    rows = range(0, len(seed_run.t), 10)
    for k in rows:
        x = seed_run.x[k]
        sigma = seed_run.stuck[k].astype(float)
        s = rolling_sign(x)
        _, lam, lam_f, Z, _ = (np.array(v).ravel() for v in sim.model.kkt(x, sim.p, sim.N, sigma, s))
        _, _, G, _, Ef, _ = (np.array(v) for v in sim.model.qp(x, sim.p, sim.N, sigma, s))
        R = G.T @ lam + Ef.T @ lam_f
        assert np.max(np.abs(R[~on])) <= MASSLESS_R_TOL * np.max(np.abs(R)), (k, R)
        Z18 = 0.5 * float(np.sum(R[on] ** 2 / Md[on]))
        if Z18 == 0.0:  # t = 0: at rest, no current, no force at all
            assert float(Z[0]) == 0.0 and np.all(R == 0.0)
            continue
        err = abs(float(Z[0]) - Z18) / Z18
        worst = max(worst, err)
        assert err <= EQ18_TOL, (seed_run.t[k], float(Z[0]), Z18)
    print(f"eq. 18 max relative error over {len(rows)} rows: {worst:.3e}")


# ---- 4. conic vs KKT --------------------------------------------------------------------


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    psi=st.floats(-math.pi, math.pi),
    V=st.floats(-2.0, 2.0),
    Om=st.floats(-3.0, 3.0),
    i1=st.floats(-20.0, 20.0),
    i2=st.floats(-20.0, 20.0),
)
def test_conic_equals_kkt_when_rolling(sim, psi, V, Om, i1, i2):
    e = Eq14.of(sim.robot)
    x = state_from(psi, V, Om, i1, i2, e.l, e.r)
    if np.any(np.abs(x[8:10]) < 1e-6):
        return  # a wheel (nearly) at rest is not a rolling state
    s = rolling_sign(x)
    a = sim.qp.conic(x, sim.p, sim.N, [False, False], s)
    b = sim.qp.kkt(x, sim.p, sim.N, [0.0, 0.0], s)
    assert rel_err(a.Xdd, b.Xdd) <= CONIC_TOL
    assert rel_err(a.lam, b.lam) <= CONIC_TOL
    assert abs(a.Z - b.Z) <= CONIC_TOL * max(abs(b.Z), 1e-300)
    # a rolling wheel has no friction multiplier (kkt gives it at rounding level, ~1e-15)
    assert np.max(np.abs(a.lam_f)) <= ROLLING_LAM_F_TOL and np.max(np.abs(b.lam_f)) <= ROLLING_LAM_F_TOL


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    psi=st.floats(-math.pi, math.pi),
    # drive torque n c i_k as a fraction of the bound delta N_k; at least 1 % of it, since
    # below ~1e-12 N m qrqp's absolute tolerances, not the physics, set the answer
    frac1=st.one_of(st.floats(-0.95, -0.01), st.floats(0.01, 0.95)),
    frac2=st.one_of(st.floats(-0.95, -0.01), st.floats(0.01, 0.95)),
)
def test_conic_equals_kkt_when_held(sim, psi, frac1, frac2):
    """At rest with currents whose torque n c i_k is inside the friction bound, the conic QP
    keeps both wheels stuck: same solution as kkt(sigma = 1, 1), friction moments included."""
    e = Eq14.of(sim.robot)
    bound = sim.robot.rolling_friction * np.array([e.N1, e.N2])
    i1, i2 = frac1 * bound[0] / (e.n * e.c), frac2 * bound[1] / (e.n * e.c)
    x = state_from(psi, 0.0, 0.0, i1, i2, e.l, e.r)
    s = np.ones(2)
    a = sim.qp.conic(x, sim.p, sim.N, [True, True], s)
    b = sim.qp.kkt(x, sim.p, sim.N, [1.0, 1.0], s)
    xscale = max(np.max(np.abs(b.lam)), np.max(np.abs(b.lam_f)))
    # at rest Xdd* = 0: compare on the scale of the forces over the smallest inertia
    assert np.max(np.abs(a.Xdd - b.Xdd)) <= CONIC_TOL * xscale / e.Jy
    assert np.max(np.abs(a.lam - b.lam)) <= CONIC_TOL * xscale
    assert rel_err(a.lam_f, b.lam_f) <= CONIC_TOL
    assert abs(a.Z - b.Z) <= CONIC_TOL * max(abs(b.Z), 1e-300)
    # the holding moment is the drive torque, reversed
    assert np.allclose(b.lam_f, -e.n * e.c * np.array([i1, i2]), rtol=HOLDING_TOL, atol=0.0)


# ---- 5. stick and breakaway -----------------------------------------------------------------


def breakaway_voltage(rb: Robot) -> float:
    """U* = R delta N_k / (n c) with N_k = (m1 g (b - a)/b + 2 mk g)/2."""
    e = Eq14.of(rb)
    return e.R * e.delta * e.N1 / (e.n * e.c)


def test_held_below_breakaway(sim):
    Us = 0.9 * breakaway_voltage(sim.robot)
    res = sim.run(InitialState(), VoltageSchedule((0.0,), (Us,), (Us,)), 1.0, 1e-3)
    assert res.success, res.message
    c = res.columns()
    assert np.all(c["phi1dot"] == 0.0) and np.all(c["phi2dot"] == 0.0)
    assert np.all(c["phi1"] == 0.0) and np.all(c["phi2"] == 0.0)
    assert np.all(c["stuck1"] == 1) and np.all(c["stuck2"] == 1)
    # held by friction, the whole robot is exactly still (not merely at rounding level)
    for k in ("x", "y", "psi", "V", "Omega"):
        assert np.all(c[k] == 0.0), (k, np.max(np.abs(c[k])))
    assert np.all(res.x[:, 5:10] == 0.0)
    # the current is the stall current U/R (1 - exp(-t R/L)), no back-EMF
    e = Eq14.of(sim.robot)
    i_exact = Us / e.R * (1 - np.exp(-c["t"] * e.R / e.L))
    assert np.max(np.abs(c["i1"] - i_exact)) <= STALL_CURRENT_TOL_COARSE * Us / e.R
    assert not [ev for ev in res.events if ev.kind == "breakaway"]


@pytest.fixture(scope="module")
def breakaway_run(sim):
    Us = breakaway_voltage(sim.robot)
    sched = VoltageSchedule((0.0,), (1.1 * Us,), (0.9 * Us,))
    res = sim.run(InitialState(), sched, 0.5, BREAKAWAY_DT)
    assert res.success, res.message
    return res, 1.1 * Us, Us


@pytest.mark.slow
def test_breakaway_time(sim, breakaway_run):
    """Wheel 1 at 1.1 U*: its stall current i = U/R (1 - exp(-t R/L)) reaches U*/R at
    t_b = -(L/R) ln(1 - U*/U); it is held before and turns after."""
    res, U, Us = breakaway_run
    e = Eq14.of(sim.robot)
    tb = -(e.L / e.R) * math.log(1.0 - Us / U)
    c = res.columns()
    t = c["t"]
    before = t < tb - BREAKAWAY_DT
    assert before.sum() > 10
    assert np.all(c["phi1dot"][before] == 0.0) and np.all(c["stuck1"][before] == 1)
    first = int(np.argmax(t >= tb))
    assert t[first] - tb < BREAKAWAY_DT
    assert c["phi1dot"][first] != 0.0 and c["stuck1"][first] == 0
    assert np.all(c["phi1dot"][first:] > 0.0)  # it turns forwards and does not stop again
    # stall current before the breakaway
    i_exact = U / e.R * (1 - np.exp(-t[before] * e.R / e.L))
    assert np.max(np.abs(c["i1"][before] - i_exact)) <= STALL_CURRENT_TOL_FINE * U / e.R
    brk = [ev for ev in res.events if ev.kind == "breakaway"]
    assert [ev.wheel for ev in brk] == [1]
    print(f"breakaway t_event - t_b = {brk[0].t - tb:.3e} s")
    assert abs(brk[0].t - tb) <= BREAKAWAY_T_TOL


@pytest.mark.slow
def test_pivot_wheel_stays_held_within_bound(sim, breakaway_run):
    """After wheel 1 breaks away the robot pivots about wheel 2. Wheel 2 (0.9 U*) stays
    stuck, and that is physical only if its holding moment (which now also carries the
    reaction of the pivoting platform) stays within delta N_2 at every stuck row."""
    res, _, _ = breakaway_run
    c = res.columns()
    assert np.all(c["stuck2"] == 1) and np.all(c["phi2dot"] == 0.0)
    # wheel 2's centre does not move: V - l Omega = 0 while pivoting
    e = Eq14.of(sim.robot)
    assert np.max(np.abs(c["V"] - e.l * c["Omega"])) <= PIVOT_TOL
    assert c["Omega"][-1] > 0.0  # wheel 1 (right) pushes: the robot turns left
    bound2 = sim.bound[1]
    worst = 0.0
    for k in range(len(res.t)):
        if not res.stuck[k, 1]:
            continue
        x = res.x[k]
        lam_f = sim.qp.kkt(x, sim.p, sim.N, res.stuck[k].astype(float), rolling_sign(x)).lam_f
        worst = max(worst, abs(lam_f[1]))
        assert abs(lam_f[1]) <= bound2, (res.t[k], lam_f[1], bound2)
    print(f"wheel 2 max |holding moment| = {worst:.6g} N m, bound {bound2:.6g} N m")


@pytest.mark.slow
def test_shipped_stick_breakaway(model, qp):
    problem = load_problem(next(p for p in shipped_problems() if p.stem == "stick_breakaway"))
    sim = Simulator(problem.robot, model=model, qp=qp)
    res = simulate(problem, sim)
    assert res.success, res.message
    c = res.columns()
    t = c["t"]
    held = t < 1.0
    assert np.all(c["stuck1"][held] == 1) and np.all(c["stuck2"][held] == 1)
    brk = {ev.wheel: ev.t for ev in res.events if ev.kind == "breakaway"}
    assert set(brk) == {1, 2}, res.events
    # wheel 1: stall current from 0.2 A (settled) towards 0.3 A crosses U*/R
    e = Eq14.of(problem.robot)
    Us = breakaway_voltage(problem.robot)
    tb1 = 1.0 + (e.L / e.R) * math.log((0.3 - 0.2) / (0.3 - Us))
    assert abs(brk[1] - tb1) <= SHIPPED_BREAKAWAY_T_TOL
    assert 2.0 < brk[2] < 2.05
    assert np.all(c["stuck2"][(t > 1.0) & (t < 2.0)] == 1)
    assert c["phi1dot"][-1] > 0.0 and c["phi2dot"][-1] > 0.0
    assert c["stuck1"][-1] == 0 and c["stuck2"][-1] == 0


# ---- 6. drift ---------------------------------------------------------------------------


@pytest.mark.slow
def test_constraint_drift_60s(sim):
    pattern = [(12.0, 12.0), (12.0, 6.0), (6.0, 12.0), (-12.0, -12.0)] * 3
    sched = VoltageSchedule(
        times=tuple(5.0 * k for k in range(len(pattern))),
        U1=tuple(u for u, _ in pattern), U2=tuple(u for _, u in pattern),
    )
    res = sim.run(InitialState(), sched, 60.0, 1e-3)
    assert res.success, res.message
    assert len(res.t) == 60001
    n = len(res.t)
    A = np.array(sim.model.constraint_residual.map(n)(res.x.T, np.tile(sim.p[:, None], (1, n))))
    drift = float(np.max(np.abs(A)))
    print(f"60 s drift max |A(q) qdot| = {drift:.3e} m/s")
    assert drift <= DRIFT_TOL
    assert np.all(np.isfinite(res.x))


# ---- 7. every shipped problem runs --------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("path", SIMULATION_PROBLEMS, ids=lambda p: p.stem)
def test_shipped_problem_runs(path, model, qp):
    problem = load_problem(path)
    res = simulate(problem, Simulator(problem.robot, model=model, qp=qp))
    assert res.success, res.message
    assert res.status == "completed"
    assert res.steps == round(problem.simulation.duration / problem.simulation.dt)
    assert math.isclose(res.t[-1], problem.simulation.duration, rel_tol=ROUNDING_TOL)
    assert np.all(np.isfinite(res.x))
    for name, col in res.columns().items():
        assert np.all(np.isfinite(col)), name


def test_shipped_problems_exist():
    assert {p.stem for p in shipped_problems()} >= {"seed_turn", "straight", "stop_reverse", "stick_breakaway"}


# The null-space solve and the KKT solve are two exact methods for the same step QP; they
# differ by rounding, amplified by the KKT matrix's conditioning (masses 60 kg against spin
# inertias of 0.005 kg m^2).
NULLSPACE_TOL = 5e-9
"""Relative agreement of the null-space step and the KKT step. Their stage accelerations agree
to rounding; the steps differ by their final projection back onto eq. 2 (the KKT step's in the
kinetic-energy metric, the null-space step's through the spin rates), which moves the state by
the RK4 step's drift off the constraints: up to 1.4e-9 of the state at Omega = 2 rad/s and
19 A in one 1 ms step (found by hypothesis), far above rounding and far below the step's own
truncation error."""


@settings(max_examples=40, deadline=None)
@given(psi=st.floats(-3, 3), V=st.floats(-2, 2), Om=st.floats(-2, 2), i1=st.floats(-20, 20), i2=st.floats(-20, 20))
@example(psi=0.0, V=-0.5, Om=-2.0, i1=-19.0, i2=0.0)  # the largest projection gap found
def test_nullspace_step_equals_kkt_step(psi, V, Om, i1, i2):
    """The compiled fast path (step_rolling: the step QP in the null space of its
    constraints) takes the same step as the KKT-based step, with and without a moving
    payload."""
    from gaussopt.problem.robot import PARAM_NAMES
    from gaussopt.model.cache import get_model

    for payload in (False, True):
        m = get_model(2, payload)
        p = default_robot().vector()
        if payload:
            p[PARAM_NAMES.index("mp")] = 20.0
        l, r = 0.25, 0.08
        x = np.array([0.1, -0.2, psi, 0, 0, V * np.cos(psi), V * np.sin(psi), Om, (V + l * Om) / r, (V - l * Om) / r, i1, i2])
        s = np.where(x[8:10] >= 0, 1.0, -1.0)
        rp3 = np.tile([0.2, 0.05, 0.3, -0.1, 0.5, 0.2], 3) if payload else np.zeros(18)
        args = (x, np.zeros(3), [12.0, 6.0], p, [-1e9, 1e9], [0.0, 0.0], [0, 0], s, [0, 0, 0], [1, 1, 1], 1e-3, [0.0, 0.0], rp3)
        a = [np.array(v).ravel() for v in m.step(*args)]
        b = [np.array(v).ravel() for v in m.step_rolling(*args)]
        for va, vb in zip(a, b):
            assert np.abs(va - vb).max() <= NULLSPACE_TOL * (1 + np.abs(va).max())
