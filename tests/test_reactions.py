"""Reactions from the multipliers against independent references.

References used here, none taken from the code under test:
- Newton-Euler for the whole robot (lateral force) and for each wheel's spin (traction);
- ideal constraints do no work on the motion they allow;
- the energy balance of the electromechanical system over a run;
- eq. 18, Z_min = 1/2 sum R_i^2 / m_i, with R from the multipliers;
- the conic route gives the same reactions as the KKT route.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gaussopt.problem import VoltageSchedule, load_problem, resolve_problem, shipped_problems
from gaussopt.simulation.reactions import (
    PAYLOAD_COLUMNS, REACTION_COLUMNS, energy_balance, reaction_columns,
)
from gaussopt.simulation.simulator import Simulator, make_simulator

# the shipped problems with a voltage schedule (the others are optimisation problems,
# which run in test_optimize.py)
SIMULATION_PROBLEMS = [p for p in shipped_problems() if load_problem(p).voltages is not None]

# Newton-Euler vs multipliers: both are exact at a state; the only error is rounding in the
# accelerations (the closed forms use V', Omega' recovered from the state derivative).
NEWTON_EULER_TOL = 1e-8
# Constraint power: G' lam . Xdot, with Xdot on the constraint manifold to rounding.
NO_WORK_REL_TOL = 1e-9
# RK4 energy quadrature at dt = 1 ms: the residual is the global truncation error, O(dt^4);
# measured 2.9e-7 on seed_turn.
ENERGY_REL_TOL = 1e-6
# eq. 18: an identity between two computations of the same number.
EQ18_REL_TOL = 1e-10


@pytest.fixture(scope="module")
def seed_run():
    problem = load_problem(resolve_problem("seed_turn"))
    sim = Simulator(problem.robot)
    res = sim.run(problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt)
    assert res.success
    return problem, sim, res, reaction_columns(sim, res)


def _pseudo_accelerations(sim, res):
    """V' and Omega' at each row, from the state derivative (eq. 4 differentiated)."""
    n = len(res.t)
    P = np.tile(sim.p[:, None], (1, n))
    N = np.tile(sim.N[:, None], (1, n))
    xdot = np.array(
        sim.model.accel.map(n)(res.x.T, res.U.T, P, N, res.stuck.T.astype(float), res.sign.T)
    )
    psi = res.x[:, 2]
    # V = xdot cos psi + ydot sin psi; lateral velocity is zero, so V' = xddot cos + yddot sin
    Vd = xdot[5] * np.cos(psi) + xdot[6] * np.sin(psi)
    return Vd, xdot[7]


def test_lateral_force_newton_euler(seed_run):
    """Sum of lateral forces on the robot = (m1 + 2 mk) V Omega + m1 a Omega'.

    Derivation: A has no lateral velocity, so its lateral acceleration is V Omega; C1 is a
    ahead of A, adding a Omega'; the wheel centres at +-l add -+Omega^2 l, which cancel in
    the sum. No applied force has a lateral component.
    """
    _, sim, res, rc = seed_run
    rob = sim.robot
    m1, a, mk = rob.platform.mass, rob.platform.com_offset, rob.wheels.mass
    c = res.columns()
    _, Od = _pseudo_accelerations(sim, res)
    expected = (m1 + 2 * mk) * c["V"] * c["Omega"] + m1 * a * Od
    scale = np.abs(expected).max()
    assert scale > 10.0  # the turn loads the axle
    assert np.abs(rc["F_lat"] - expected).max() <= NEWTON_EULER_TOL * scale
    assert np.allclose(rc["F_lat1"] + rc["F_lat2"], rc["F_lat"], rtol=0, atol=1e-12 * scale)
    # split rule: proportional to the normal loads (equal here)
    assert np.allclose(rc["F_lat1"], rc["F_lat"] * rc["N1"] / (rc["N1"] + rc["N2"]), rtol=1e-14, atol=1e-12)


def test_traction_newton_euler(seed_run):
    """Wheel spin balance: Jy phi_k'' = n c i_k + M_fr,k - r F_trac,k."""
    _, sim, res, rc = seed_run
    rob = sim.robot
    r, l, Jy = rob.wheels.radius, rob.wheels.half_track, rob.wheels.spin_inertia
    n, cm = rob.motors.gear_ratio, rob.motors.constant
    c = res.columns()
    Vd, Od = _pseudo_accelerations(sim, res)
    for k, sgn in ((1, 1.0), (2, -1.0)):
        phidd = (Vd + sgn * l * Od) / r
        # rolling friction (eq. 16) opposes the spin of a rolling wheel
        Mfr = np.where(c[f"stuck{k}"] == 1, rc[f"M_fr{k}"], -rob.rolling_friction * rc[f"N{k}"] * np.sign(c[f"phi{k}dot"]))
        expected = (n * cm * c[f"i{k}"] + Mfr - Jy * phidd) / r
        rows = c[f"stuck{k}"] == 0
        scale = np.abs(expected).max()
        assert np.abs(rc[f"F_trac{k}"][rows] - expected[rows]).max() <= NEWTON_EULER_TOL * scale


def test_longitudinal_balance_whole_robot(seed_run):
    """Sum of longitudinal forces: F_trac1 + F_trac2 - mu_n V = (m1 + 2 mk) V' - m1 a Omega^2."""
    _, sim, res, rc = seed_run
    rob = sim.robot
    m1, a, mk = rob.platform.mass, rob.platform.com_offset, rob.wheels.mass
    c = res.columns()
    Vd, _ = _pseudo_accelerations(sim, res)
    lhs = rc["F_trac1"] + rc["F_trac2"] - rob.resistance_linear * c["V"]
    rhs = (m1 + 2 * mk) * Vd - m1 * a * c["Omega"] ** 2
    assert np.abs(lhs - rhs).max() <= NEWTON_EULER_TOL * np.abs(rhs).max()


def test_platform_reaction_is_platform_newton_euler(seed_run):
    """R12 (wheels on platform) = m1 a_C1 - applied forces on the platform (platform frame)."""
    _, sim, res, rc = seed_run
    rob = sim.robot
    m1, a, mu_n = rob.platform.mass, rob.platform.com_offset, rob.resistance_linear
    c = res.columns()
    Vd, Od = _pseudo_accelerations(sim, res)
    # C1 acceleration in the platform frame: (V' - a Omega^2, V Omega + a Omega')
    ax = Vd - a * c["Omega"] ** 2
    ay = c["V"] * c["Omega"] + a * Od
    scale = max(np.abs(rc["R12_x"]).max(), np.abs(rc["R12_y"]).max())
    assert np.abs(rc["R12_x"] - (m1 * ax + mu_n * c["V"])).max() <= NEWTON_EULER_TOL * scale
    assert np.abs(rc["R12_y"] - m1 * ay).max() <= NEWTON_EULER_TOL * scale
    # moment about A: J1 Omega' + m1 a (a_C1 . e_y) = M12 - mu_b Omega  (moments about A)
    J1, mu_b = rob.platform.yaw_inertia, rob.resistance_angular
    mom = J1 * Od + m1 * a * ay + mu_b * c["Omega"]
    assert np.abs(rc["M12"] - mom).max() <= NEWTON_EULER_TOL * np.abs(mom).max()


def test_ideal_constraints_do_no_work(seed_run):
    _, _, _, rc = seed_run
    scale = np.abs(rc["P_el1"]).max() + np.abs(rc["P_el2"]).max()
    assert np.abs(rc["P_constraint"]).max() <= NO_WORK_REL_TOL * scale


@pytest.mark.slow
@pytest.mark.parametrize("path", SIMULATION_PROBLEMS, ids=lambda p: p.stem)
def test_energy_balance_and_eq18(path):
    problem = load_problem(path)
    sim, change = make_simulator(problem)  # with the problem's road and payload
    res = sim.run(problem.initial, problem.voltages, problem.simulation.duration,
                  problem.simulation.dt, load_change=change)
    assert res.success
    rc = reaction_columns(sim, res)
    dist = problem.disturbances
    extra = (("F_susp",) if dist and dist.road else ()) + (PAYLOAD_COLUMNS if dist and dist.moving_payload else ())
    assert tuple(rc) == REACTION_COLUMNS + extra
    eb = energy_balance(rc, res.load_energy)
    assert eb["electrical_in"] != 0.0
    assert eb["relative_residual"] <= ENERGY_REL_TOL, eb
    Z = rc["Z"]
    assert np.all(np.abs(Z - rc["Z_eq18"]) <= EQ18_REL_TOL * np.maximum(np.abs(Z), 1e-300) + 1e-300)


def test_energy_balance_converges_at_fourth_order():
    """Halving dt divides the energy residual by about 2^4 (RK4 on the same stages)."""
    problem = load_problem(resolve_problem("seed_turn"))
    sim = Simulator(problem.robot)
    resid = []
    for dt in (4e-3, 2e-3):
        res = sim.run(problem.initial, problem.voltages, 3.0, dt)
        resid.append(abs(energy_balance(reaction_columns(sim, res))["residual"]))
    assert 10.0 < resid[0] / resid[1] < 24.0


def test_reactions_do_not_depend_on_the_qp_route(seed_run):
    """The conic QP (no bound active) gives the same multipliers as the KKT solve."""
    _, sim, res, _ = seed_run
    qp = sim.qp
    for k in range(100, len(res.t), 400):
        x = res.x[k]
        a = qp.kkt(x, sim.p, sim.N, res.stuck[k].astype(float), res.sign[k])
        b = qp.conic(x, sim.p, sim.N, [False, False], res.sign[k])
        scale = np.abs(a.lam).max()
        assert np.abs(a.lam - b.lam).max() <= 1e-9 * scale
        assert abs(a.Z - b.Z) <= 1e-9 * abs(a.Z)


def test_stuck_wheel_friction_reaction_matches_eq16():
    """Both wheels stuck at rest: the friction moment is -n c i_k (eq. 16, second case)."""
    problem = load_problem(resolve_problem("stick_breakaway"))
    rob = problem.robot
    sim = Simulator(rob)
    res = sim.run(problem.initial, problem.voltages, 0.5, problem.simulation.dt)
    rc = reaction_columns(sim, res)
    c = res.columns()
    nc = rob.motors.gear_ratio * rob.motors.constant
    assert np.all(c["stuck1"] == 1)
    assert np.allclose(rc["M_fr1"], -nc * c["i1"], rtol=1e-12, atol=1e-15)
    assert np.all(np.abs(rc["M_fr1"]) <= rob.rolling_friction * rc["N1"])


def test_no_friction_means_no_friction_reaction():
    problem = load_problem(resolve_problem("seed_turn"))
    rob = dataclasses.replace(problem.robot, rolling_friction=0.0)
    sim = Simulator(rob)
    res = sim.run(problem.initial, problem.voltages, 0.5, 1e-3)
    rc = reaction_columns(sim, res)
    assert np.all(rc["M_fr1"] == 0.0) and np.all(rc["P_fric"] == 0.0)


# ---- one source: the loop's multipliers, the event path's and the KKT solve at the rows ----

AGREE_REL_TOL = 1e-12
"""Reactions of one run by two routes (the compiled loop's row vectors from each step's first
RK4 stage, and the KKT solve at each row): relative to the column's largest value, or to
the size of its unit in the robot's motions where that is larger (:func:`_unit_scale`: the
multipliers' rounding is relative to the largest forces of the QP, about the weight, and a
quantity that is zero comes out at that rounding level). Measured: at most 1.2e-12 of the
column (5.6e-11 N of a 47 N lateral force, 1e-13 of the weight) with a moving payload."""


def _unit_scale(unit: str, robot) -> float:
    """The size of a quantity of ``unit`` in this robot's motions: the weight W [N], W l
    [N m], W x 1 m/s [W], W x 1 m [J], W^2 / m [N^2/kg] (1 for the others)."""
    W = float(sum(robot.static_loads()))
    m = W / robot.gravity
    return {"N": W, "N m": W * robot.wheels.half_track, "W": W, "J": W, "N^2/kg": W * W / m}.get(unit, 1.0)


def _assert_agree(a: dict, b: dict, robot, what: str) -> float:
    from gaussopt.simulation.reactions import REACTION_UNITS

    worst = 0.0
    assert list(a) == list(b)
    for k in a:
        x, y = np.asarray(a[k], dtype=float), np.asarray(b[k], dtype=float)
        scale = max(np.abs(y).max(initial=0.0), _unit_scale(REACTION_UNITS.get(k, "-"), robot))
        err = np.abs(x - y).max(initial=0.0) / scale
        worst = max(worst, err)
        assert err <= AGREE_REL_TOL, f"{what}: {k} differs by {err:.3g} of {scale:.3g}"
    return worst


def _states_only(result):
    """The result without its row vectors: its reactions then come from the KKT solve at
    each row (the route of states that did not come from a simulation)."""
    return dataclasses.replace(result, quantities=None)


@pytest.mark.parametrize("name", ["seed_turn", "rough_road", "stick_breakaway", "load_jump", "moving_payload",
                                  "slip_turn", "stop_reverse"])
def test_a_runs_reactions_are_those_of_the_kkt_solve_at_its_rows(name):
    """reactions.csv of a run (the loop's multipliers where it stepped, the event path's
    rows from the KKT solve) against the KKT solve at every row: 1e-12 relative."""
    problem = load_problem(resolve_problem(name))
    sim, change = make_simulator(problem)
    res = sim.run(problem.initial, problem.voltages, problem.simulation.duration, problem.simulation.dt,
                  load_change=change)
    assert res.success and res.quantities is not None
    _assert_agree(reaction_columns(sim, res), reaction_columns(sim, _states_only(res)), sim.robot, name)


@pytest.mark.parametrize("name", ["rough_road", "moving_payload", "stick_breakaway"])
def test_streamed_tracked_and_ensemble_reactions_agree(name):
    """A run handed over in blocks of 97 rows, a closed-loop run (the tracking's route: the
    loop stops at every control instant) and the ensemble's row reactions all agree with the
    run's reactions.csv: the streamed run and the ensemble's rows bit for bit (the same row
    vectors, the same formulas), the closed loop to 1e-12 relative against the KKT solve at
    its rows."""
    from gaussopt.simulation.reactions import ensemble_columns

    problem = load_problem(resolve_problem(name))
    sim, change = make_simulator(problem)
    sched, T, dt = problem.voltages, problem.simulation.duration, problem.simulation.dt
    whole = sim.run(problem.initial, sched, T, dt, load_change=change)
    blocks = []
    last = sim.run(problem.initial, sched, T, dt, load_change=change, on_block=blocks.append, block_rows=97)
    assert whole.success and last.success and len(blocks) > 2
    ref = reaction_columns(sim, whole)
    streamed = [reaction_columns(sim, b) for b in blocks]
    for k in ref:
        np.testing.assert_array_equal(np.concatenate([c[k] for c in streamed]), ref[k], err_msg=k)
    ens = ensemble_columns(sim, whole)
    for q in ("F_lat", "M12", "N1", "N2"):
        np.testing.assert_array_equal(ens[q], ref[q], err_msg=q)
    np.testing.assert_array_equal(ens["R12"], np.hypot(ref["R12_x"], ref["R12_y"]))

    def controller(t, x, xr):  # a schedule handed over at every control instant, 5 % more
        u1, u2 = sched.at(t)
        return VoltageSchedule((t,), (1.05 * u1,), (1.05 * u2,))

    closed = sim.run(problem.initial, sched, T, dt, load_change=change, controller=controller, control_steps=37)
    assert closed.success
    _assert_agree(reaction_columns(sim, closed), reaction_columns(sim, _states_only(closed)), sim.robot,
                  f"{name}, closed loop")


def _eq18_reference(R, mass):
    """eq. 18 written out here: 1/2 sum over the coordinates with mass of R_i^2 / m_i,
    the sum taken over the stacked terms (each a contiguous row: numpy adds them first
    to last)."""
    terms = np.vstack([R[k] ** 2 / mass[k] if mass[k] > 0 else np.zeros(R.shape[1]) for k in range(len(mass))])
    return 0.5 * np.sum(terms, axis=0)


def test_eq18_columns_are_the_same_numbers_for_constant_and_changing_masses(seed_run):
    """The table's eq. 18 columns, where a block's masses are constant (each coordinate's
    term over its one mass) and where they change from row to row (a load change), against
    the sums written out: bit for bit, and eq. 18 against the QP's own Z."""
    from gaussopt.model.loop import row_layout
    from gaussopt.problem.robot import PARAM_NAMES
    from gaussopt.simulation.reactions import _constraint_columns, _coordinate_masses, _fields, row_vectors

    problem, sim, res, rc = seed_run
    rows = row_vectors(sim, res)
    f = _fields(rows, False)
    P = res.params.T.copy()
    mass = _coordinate_masses(P, False)
    R = np.ascontiguousarray(rows[:, row_layout(False)["R"]].T)  # (nb, n): each coordinate's rows in a line
    want = _eq18_reference(R, mass[:, 0])
    np.testing.assert_array_equal(rc["Z_eq18"], want)
    np.testing.assert_allclose(rc["Z_eq18"], rc["Z"], rtol=EQ18_REL_TOL, atol=1e-12)
    power = np.sum(R * np.ascontiguousarray(rows[:, row_layout(False)["Xdot"]].T), axis=0)
    np.testing.assert_array_equal(rc["P_constraint"], power)
    # the masses change along the block: the general path, the same formula row by row
    changing = P.copy()
    changing[PARAM_NAMES.index("m1")] *= np.linspace(1.0, 1.5, P.shape[1])
    got = _constraint_columns(f, changing, False)
    m = _coordinate_masses(changing, False)
    want_rows = np.array([_eq18_reference(R[:, j : j + 1], m[:, j])[0] for j in range(0, R.shape[1], 97)])
    np.testing.assert_allclose(got["Z_eq18"][::97], want_rows, rtol=1e-15, atol=0)
