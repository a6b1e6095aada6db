"""Random disturbances, each against something independent.

- eq. 17 for a single bump at constant speed against the linear ODE's solution computed
  separately (scipy.signal.lsim of the transfer function (alpha s + c)/(m s^2 + alpha s + c)),
  with RK4's fourth order kept across the table's kinks (the steps are split there);
- the plastic drop of a payload conserves the generalized momentum along the allowed
  motions (closed form for a straight run: (m + mp) V+ = m V-);
- wheel slip starts when the traction reaches mu N, and a sharp turn skids where a gentle
  one does not;
- the ISO 8608 generator has the standard's variance;
- the same seed gives the same numbers.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gaussopt.simulation.disturbances import (
    ISO8608_GD0, ISO8608_N0, BumpsSpec, Disturbances, Iso8608Spec, RoadSpec, iso8608_road, make_road, realise, with_payload,
)
from gaussopt.problem.specs import PayloadSpec, TableSpec
from gaussopt.problem import InitialState, VoltageSchedule, load_problem, resolve_problem
from gaussopt.simulation.reactions import energy_balance, reaction_columns
from gaussopt.simulation.disturbances import TableRoad
from gaussopt.simulation.simulator import LoadChange, Simulator, make_simulator, simulate

signal = pytest.importorskip("scipy.signal")


@pytest.fixture(scope="module")
def robot():
    return load_problem(resolve_problem("seed_turn")).robot


def cruise(robot, V):
    """Initial state and voltages that hold the robot at constant speed V on a straight line
    (no rolling friction): traction balances mu_n V, so i = mu_n V r / (2 n c) and
    U = R i + n c V / r (eq. 14 at equilibrium)."""
    n, c, R, r = robot.motors.gear_ratio, robot.motors.constant, robot.motors.resistance, robot.wheels.radius
    i = robot.resistance_linear * V * r / (2 * n * c)
    U = R * i + n * c * V / r
    return InitialState(V=V, i1=i, i2=i), VoltageSchedule((0.0,), (U,), (U,))


# The road table is piecewise linear, so h' jumps at its kinks. A step across a kink is
# split there (as at a voltage switch), so RK4 keeps its fourth order: measured 5.6e-7, 3.5e-8,
# 2.2e-9 of the bump at dt = 2, 1, 0.5 ms (before the split: 1.2e-3 at 1 ms, first order).
# The bound is RK4's truncation error at 1 ms with a margin of 6.
QUARTER_CAR_TOL = 2e-7
QUARTER_CAR_ORDER = 3.7
"""log2 of the error ratio when dt is halved: RK4's 4 (measured 4.01, 4.01), less a margin."""


@pytest.mark.slow
def test_quarter_car_single_bump_against_linear_ode(robot):
    rob = dataclasses.replace(robot, rolling_friction=0.0, suspension_stiffness=2.0e5, suspension_damping=2.0e3)
    V = 1.0
    # a triangular bump 5 mm high from s = 0.5 to 0.7 m
    s = np.array([0.0, 0.5, 0.6, 0.7, 5.0])
    h = np.array([0.0, 0.0, 0.005, 0.0, 0.0])
    sim = Simulator(rob, road=TableRoad(s, h))
    init, sched = cruise(rob, V)
    m = rob.platform.mass
    errors = []
    for dt in (2e-3, 1e-3, 5e-4):
        res = sim.run(init, sched, 1.5, dt)
        assert res.success
        c = res.columns()
        assert np.allclose(c["V"], V, rtol=0, atol=1e-12)  # the cruise is exact
        # independent reference: m z'' + alpha z' + c z = c h + alpha h', h(t) = h(V t),
        # exact for an input linear between the samples (the kinks fall on the grid)
        t = c["t"]
        h_t = np.interp(V * t, s, h)
        _, z_ref, _ = signal.lsim(([rob.suspension_damping, rob.suspension_stiffness],
                                   [m, rob.suspension_damping, rob.suspension_stiffness]), h_t, t)
        assert np.abs(z_ref).max() > 0.004  # the bump really lifts the body
        errors.append(np.abs(c["z"] - z_ref).max())
        if dt == 1e-3:
            res1, c1, h1, t1 = res, c, h_t, t
    assert errors[1] <= QUARTER_CAR_TOL * h.max(), errors
    order = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(order > QUARTER_CAR_ORDER), (errors, order)
    res, c, h_t, t = res1, c1, h1, t1
    # the suspension force shows up in the normal loads and the friction bounds
    rc = reaction_columns(sim, res)
    W = (rob.platform.mass + 2 * rob.wheels.mass) * rob.gravity
    n1 = rob.static_loads()[0]
    z, zd = c["z"], c["zdot"]
    hd = np.gradient(h_t, t)  # only away from the kinks, below
    Fb = -rob.suspension_stiffness * (z - h_t) - rob.suspension_damping * (zd - hd)
    smooth = (np.abs(V * t - 0.5) > 2e-3) & (np.abs(V * t - 0.6) > 2e-3) & (np.abs(V * t - 0.7) > 2e-3)
    assert np.allclose(rc["N1"][smooth], (n1 * (1 + Fb / W))[smooth], rtol=1e-6, atol=1e-6)
    assert rc["N1"].max() > 1.2 * n1 and rc["N1"].min() < 0.8 * n1


def test_drop_conserves_generalized_momentum_straight(robot):
    """Straight run, payload dropped on the x1 axis: (m + mp) V+ = m V- with eq. 14's m."""
    rob = dataclasses.replace(robot, rolling_friction=0.0)
    spec = PayloadSpec(mass=30.0, time=0.5, position=(0.2, 0.0), mode="drop")
    change = LoadChange(time=0.5, robot=with_payload(rob, spec), mode="drop", payload_mass=30.0)
    init, sched = cruise(rob, 1.0)
    res = Simulator(rob).run(init, sched, 1.0, 1e-3, load_change=change)
    c = res.columns()
    k = int(round(0.5 / 1e-3))
    # the row at t = 0.5 s holds the state just before the landing (t-)
    V_minus = c["V"][k]
    assert V_minus == pytest.approx(1.0, abs=1e-12)  # the cruise held until then
    m = rob.m
    V_plus_expected = m * V_minus / (m + 30.0)
    # the jump itself, from the state at t-
    sim = Simulator(rob)
    x_plus = sim.new_run().load_change(res.x[k], change)
    V_plus = x_plus[5] * np.cos(x_plus[2]) + x_plus[6] * np.sin(x_plus[2])
    assert V_plus == pytest.approx(V_plus_expected, rel=1e-13)
    # and the run shows it: one step later the speed is the jumped one (the motors, now
    # above the equilibrium current, accelerate it by less than 1e-3 m/s in a step)
    assert abs(c["V"][k + 1] - V_plus_expected) < 1e-3


def test_drop_conserves_generalized_momentum_turning(robot):
    """Turning, payload off the axis: H' Mbar' qd+ = H' Mbar qd- (both pseudo-momenta)."""
    rob = robot
    spec = PayloadSpec(mass=20.0, time=0.0, position=(0.3, 0.1), mode="drop")
    new = with_payload(rob, spec)
    sim = Simulator(rob)
    from gaussopt.simulation.simulator import initial_vector

    x = initial_vector(InitialState(psi=0.4, V=0.8, Omega=0.6, i1=1.0, i2=0.5), rob)
    xp = sim.new_run().load_change(x, LoadChange(0.0, new, "drop", 20.0))
    l, r = rob.wheels.half_track, rob.wheels.radius
    c, s = np.cos(0.4), np.sin(0.4)
    H = np.array([[c, 0], [s, 0], [0, 1], [1 / r, l / r], [1 / r, -l / r]])
    M_old = np.array(sim.model.mass_matrix(x[:5], rob.vector()))
    M_new = np.array(sim.model.mass_matrix(x[:5], new.vector()))
    p_before = H.T @ M_old @ x[5:10]
    p_after = H.T @ M_new @ xp[5:10]
    assert np.allclose(p_after, p_before, rtol=1e-13, atol=1e-13)
    # kinetic energy is lost in a plastic impact
    T = lambda xx, pp: float(np.array(sim.model.energy(xx, pp))[0, 0])  # noqa: E731
    assert T(xp, new.vector()) < T(x, rob.vector())
    # the constraints still hold after the jump
    assert np.abs(np.array(sim.model.constraint_residual(xp, new.vector()))).max() < 1e-14


def test_payload_changes_mass_and_centre(robot):
    spec = PayloadSpec(mass=30.0, time=2.0, position=(0.15, 0.0))
    new = with_payload(robot, spec)
    assert new.platform.mass == 90.0
    assert new.platform.com_offset == pytest.approx(0.15)  # lands above C1
    assert new.platform.yaw_inertia == pytest.approx(4.0)  # a point mass at C1
    off = with_payload(robot, PayloadSpec(mass=60.0, time=0.0, position=(0.35, 0.1)))
    assert off.platform.com_offset == pytest.approx(0.25)
    assert off.platform.com_lateral == pytest.approx(0.05)
    assert off.platform.yaw_inertia == pytest.approx(4.0 + 60 * (0.1**2 + 0.05**2) + 60 * (0.1**2 + 0.05**2))


def test_load_jump_problem_slows_the_acceleration():
    problem = load_problem(resolve_problem("load_jump"))
    res = simulate(problem)
    assert res.success
    c = res.columns()
    k = int(round(2.0 / problem.simulation.dt))
    acc = np.gradient(c["V"], c["t"])
    assert c["V"][k] == pytest.approx(c["V"][k - 1], abs=1e-3)  # continuous mode
    assert acc[k + 5] < 0.8 * acc[k - 5]  # the acceleration drops at once
    sim, change = make_simulator(problem)
    res = sim.run(problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
                  load_change=change)
    eb = energy_balance(reaction_columns(sim, res), res.load_energy)
    assert eb["relative_residual"] < 1e-6
    assert eb["load_change"] > 0  # in continuous mode the payload gets its speed for free


def test_slip_threshold_is_mu_N(robot):
    """A slow voltage ramp from rest: the wheels roll without slip while the traction is
    within mu N_k and start to spin when it reaches the bound."""
    mu = 0.02
    rob = dataclasses.replace(robot, slip_friction=mu, rolling_friction=0.0)
    sim = Simulator(rob)
    sched = VoltageSchedule((0.0, 1.0), (0.0, 24.0), (0.0, 24.0), hold="linear")
    res = sim.run(InitialState(), sched, 0.6, 1e-3)
    assert res.success
    rc = reaction_columns(sim, res)
    c = res.columns()
    bound = mu * rc["N1"]
    held = c["sliding1"] == 0
    assert held[:10].all() and not held.all()
    assert np.all(np.abs(rc["F_trac1"][held]) <= bound[held] * (1 + 1e-9))
    first = int(np.argmax(~held))
    # the traction is continuous through the breakaway: just before it, it is within one
    # step's growth of the bound
    growth = np.abs(np.diff(rc["F_trac1"][:first])).max()
    assert bound[first - 1] - abs(rc["F_trac1"][first - 1]) <= 1.5 * growth
    brk = [e for e in res.events if e.element == "long" and e.kind == "breakaway"]
    assert brk and res.t[first - 1] <= brk[0].t <= res.t[first]
    assert np.all(np.abs(c["v_slip1"][held]) < 1e-12)
    assert abs(c["v_slip1"][first + 10]) > 1e-4  # it really slips
    # a sliding contact feels exactly the Coulomb force
    assert np.allclose(np.abs(rc["F_trac1"][~held]), bound[~held], rtol=1e-9)


@pytest.mark.slow
def test_sharp_turn_skids_gentle_turn_does_not(robot):
    rob = dataclasses.replace(robot, slip_friction=0.25)
    sim = Simulator(rob)
    gentle = sim.run(InitialState(), VoltageSchedule((0.0, 2.0), (12.0, 12.0), (12.0, 6.0)), 3.0, 1e-3)
    sharp = sim.run(InitialState(), VoltageSchedule((0.0, 2.0), (12.0, 24.0), (12.0, -12.0)), 3.0, 1e-3)
    cg, cs = gentle.columns(), sharp.columns()
    assert cg["sliding_lat"].sum() == 0 and np.abs(cg["v_slip_lat"]).max() < 1e-12
    assert cs["sliding_lat"].sum() > 0 and np.abs(cs["v_slip_lat"]).max() > 0.05
    rc = reaction_columns(sim, sharp)
    bound = 0.25 * (rc["N1"] + rc["N2"])
    assert np.all(np.abs(rc["F_lat"]) <= bound * (1 + 1e-9))
    eb = energy_balance(rc)
    assert eb["slip_friction"] > 0 and eb["relative_residual"] < 1e-6


def test_iso8608_variance_matches_the_psd():
    """sigma^2 = integral of Gd(n) dn = Gd(n0) n0^2 (1/n_min - 1/n_max); over one period of
    the lowest harmonic the sample variance is exactly sum(amp^2)/2, the Riemann sum."""
    spec = Iso8608Spec("C", wavelength_min=0.5, wavelength_max=50.0, length=200.0, step=0.05)
    road = iso8608_road(spec, np.random.default_rng(3))
    h = road.samples(0, road.n_samples)
    assert road.n_samples == 4001 and h[0] == 0.0
    var = np.var(h[:-1])
    n_min, n_max = 1 / 50.0, 1 / 0.5
    expected = ISO8608_GD0["C"] * ISO8608_N0**2 * (1 / n_min - 1 / n_max)
    assert var == pytest.approx(expected, rel=0.05)
    # a class up multiplies the PSD by 4
    road_d = iso8608_road(dataclasses.replace(spec, road_class="D"), np.random.default_rng(3))
    assert np.var(road_d.samples(0, road.n_samples - 1)) == pytest.approx(4 * var, rel=1e-9)


def test_seeds_reproduce_and_differ(robot):
    spec = RoadSpec(2e5, 2e3, BumpsSpec(0.01, 0.003, 1.0, 0.3, 0.2, length=20.0))
    dist = Disturbances(road=spec)
    _, r1, _ = realise(dist, robot, 7)
    _, r2, _ = realise(dist, robot, 7)
    _, r3, _ = realise(dist, robot, 8)
    n = r1.n_samples
    assert n == r2.n_samples == r3.n_samples and r1.ds == r2.ds == r3.ds
    assert np.array_equal(r1.samples(0, n), r2.samples(0, n))
    assert not np.array_equal(r1.samples(0, n), r3.samples(0, n))
    problem = load_problem(resolve_problem("rough_road"))
    a, b = simulate(problem), simulate(problem)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.xr, b.xr)
    c = simulate(problem, seed=problem.seed + 1)
    assert not np.array_equal(a.xr, c.xr)


def test_table_road_is_used_as_given(robot):
    spec = RoadSpec(1e5, 1e3, TableSpec((0.0, 1.0, 2.0), (0.0, 0.01, 0.0)))
    road = make_road(spec, np.random.default_rng(0))
    assert road.height([1.0])[0] == 0.01
    assert road.height([1.5])[0] == pytest.approx(0.005)
    # constant beyond both ends, with its kinks at the table's points
    assert np.array_equal(road.height([-3.0, 7.0]), [0.0, 0.0]) and np.array_equal(road.kinks, [0.0, 1.0, 2.0])
    assert np.array_equal(road.slope([0.5, 1.5, 2.5]), [0.01, -0.01, 0.0])


@pytest.mark.slow
def test_moving_payload_reaction_is_its_mass_times_acceleration():
    """The platform's force on the moving payload is the only horizontal force on it, so
    RP = mp a_P (Newton), with a_P = a_A + R(psi) (r'' + 2 Omega S r' + Omega' S r - Omega^2 r)
    computed here from the trajectory; and the energy balance counts the drive's work."""
    problem = load_problem(resolve_problem("moving_payload"))
    sim, _ = make_simulator(problem)
    res = sim.run(problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt)
    assert res.success
    rc = reaction_columns(sim, res)
    c = res.columns()
    mp = problem.disturbances.moving_payload.mass
    xd = np.array(sim.model.accel_slip.map(len(res.t))(
        res.x.T, res.U.T, res.params.T,
        np.array(sim.model.loads.map(len(res.t))(res.x.T, res.xr.T, res.params.T,
                                                 np.tile(sim.grid[:, None], (1, len(res.t))),
                                                 np.tile(sim.heights[:, None], (1, len(res.t))), res.rp.T)[0]),
        res.stuck.T.astype(float), res.sign.T, res.slip.T.astype(float), res.slip_sign.T, res.rp.T))
    psi, Om, Omd = c["psi"], c["Omega"], xd[7]
    aA = np.vstack([xd[5], xd[6]])  # world acceleration of A
    r, rd, rdd = res.rp[:, 0:2].T, res.rp[:, 2:4].T, res.rp[:, 4:6].T
    S = lambda v: np.vstack([-v[1], v[0]])  # noqa: E731  (rotation by +90 degrees)
    rel = rdd + 2 * Om * S(rd) + Omd * S(r) - Om**2 * r  # platform frame
    cpsi, spsi = np.cos(psi), np.sin(psi)
    aP = aA + np.vstack([cpsi * rel[0] - spsi * rel[1], spsi * rel[0] + cpsi * rel[1]])
    # platform-frame components of mp aP
    fx = mp * (cpsi * aP[0] + spsi * aP[1])
    fy = mp * (-spsi * aP[0] + cpsi * aP[1])
    scale = np.abs(fx).max()
    assert scale > 10.0
    assert np.abs(rc["RP_x"] - fx).max() <= 1e-8 * scale
    assert np.abs(rc["RP_y"] - fy).max() <= 1e-8 * scale
    eb = energy_balance(rc)
    assert eb["payload_drive"] != 0.0 and eb["relative_residual"] < 1e-6
    assert np.abs(rc["Z"] - rc["Z_eq18"]).max() <= 1e-10 * np.abs(rc["Z"]).max()


def test_massless_moving_payload_changes_nothing(robot):
    from gaussopt.problem.specs import MovingPayloadSpec

    sched = VoltageSchedule((0.0, 1.0), (12.0, 12.0), (12.0, 6.0))
    base = Simulator(robot).run(InitialState(), sched, 2.0, 1e-3)
    path = MovingPayloadSpec(0.0, (0.0, 0.0), (0.3, 0.1), 1.0)
    with_path = Simulator(robot, payload_path=path).run(InitialState(), sched, 2.0, 1e-3)
    assert np.abs(base.x - with_path.x).max() < 1e-11
