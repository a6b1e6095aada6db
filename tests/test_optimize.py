"""The voltage optimiser: schemes, targets, the one shared model, replay, convergence order,
every shipped optimisation problem, the problem-file sections and the CLI.

References and tolerances (each with its reason):

- the collocation's dynamics are ``model.accel`` itself: against a direct call of
  ``accel`` on the 12-state, to rounding (:data:`SAME_MODEL_TOL`);
- the replay in the exact simulator (stick and breakaway, dt = 1 ms) of the shipped
  figure-eight (N = 100) stays within 5 mm and 5 mrad of the collocation trajectory;
- the convergence order under refinement of N (25, 50, 100) on a short problem without
  rolling friction, so that the smooth friction sign costs nothing and the replay is
  exact: the largest deviation on the collocation grid falls at the order of the
  interior points (d + 1 = 4 for the cubic schemes, 3 for degree 2), within
  :data:`ORDER_SLACK`.
"""

from __future__ import annotations

import copy
import io
import json
import math

import casadi as ca
import numpy as np
import pytest
import yaml

from gaussopt.cli import main
from gaussopt.model.state import full_state
from gaussopt.optimal.dynamics import STATE_NAMES, build_reduced_dynamics
from gaussopt.optimal.schemes import make_scheme
from gaussopt.output.tables import read_csv
from gaussopt.model.graph import build_model
from gaussopt.optimal.optimizer import Optimizer, OptimizeSettings
from gaussopt.problem import (
    ProblemError, load_problem, parse_problem, resolve_problem, shipped_problems,
)
from gaussopt.simulation.reactions import reaction_columns
from gaussopt.optimal.targets import Target, TimeLaw, cubic_spline
from gaussopt.problem.sections import parse_target as parse_target_spec

SAME_MODEL_TOL = 1e-10
"""Relative agreement of the reduced dynamics with ``accel`` (rounding of two evaluation
orders of the same expressions)."""
FRAME_TOL = 1e-10
"""Relative agreement of the dynamics evaluated at the origin and at the true pose."""
REPLAY_POSITION_M = 5e-3
REPLAY_HEADING_RAD = 5e-3
ORDER_SLACK = 0.6
"""Observed order may fall short of the theoretical one by this much (three grids only,
and the optimal voltages themselves change with N)."""
LATERAL_REL_TOL = 0.02
"""Lateral force of the collocation against the reactions of the replay, relative to the
limit: the two trajectories differ by the replay deviation (well under a millimetre)."""

SHIPPED_OPT = [p for p in shipped_problems() if "target" in (yaml.safe_load(p.read_text()) or {})]



def parse_target(node, src, path):
    """The target of a ``target`` section: its spec (the loader's) made into paths."""
    return Target(parse_target_spec(node, src, path))


@pytest.fixture(scope="module")
def model():
    return build_model()


def _problem(name: str):
    return load_problem(resolve_problem(name))


def _mapping(name: str) -> dict:
    return yaml.safe_load(resolve_problem(name).read_text(encoding="utf-8"))


def _short_problem(**opt) -> object:
    """A 6 s figure-eight of amplitude 1 m on the default robot without rolling friction."""
    data = _mapping("figure_eight")
    data["robot"]["rolling_friction"] = 0.0
    data["target"] = {"kind": "figure_eight", "amplitude": 1.0, "duration": 6.0,
                      "ramp_up": 1.0, "ramp_down": 1.0}
    data["optimize"] = {"tolerance": 1e-12, **opt}
    return parse_problem(data, "short.yaml")


# ---- schemes --------------------------------------------------------------------------------


@pytest.mark.parametrize("name,degree", [("legendre", 1), ("legendre", 3), ("radau", 2), ("radau", 3),
                                         ("hermite_simpson", 3)])
def test_scheme_coefficients_are_exact_on_polynomials(name, degree):
    S = make_scheme(name, degree)
    n = S.npts
    for p in range(n):  # the interpolating polynomial reproduces degree n-1 exactly
        z = S.tau**p
        dz = np.array([p * t ** (p - 1) if p else 0.0 for t in S.tau])
        assert np.allclose(z @ S.C, dz, atol=1e-12)
        assert math.isclose(z @ S.D, 1.0, abs_tol=1e-12)
        assert math.isclose(z @ S.B, 1.0 / (p + 1), abs_tol=1e-12)
    assert np.allclose(S.Lint[:, :].sum(axis=1), S.tau)
    if name == "hermite_simpson":
        assert np.allclose(S.B, [1 / 6, 4 / 6, 1 / 6])


# ---- the dynamics are the step QP's ---------------------------------------------------------


@pytest.mark.slow
def test_reduced_dynamics_are_model_accel(model):
    """Vdot, Omegadot, di/dt of the collocation against accel on the 12-state at the true
    pose, with the exact friction sign (the wheels spin far from zero: tanh = sign)."""
    problem = _problem("figure_eight")
    robot = problem.robot
    dyn = build_reduced_dynamics(model, robot)
    rng = np.random.default_rng(4)
    p, N = robot.vector(), np.array(robot.static_loads()[:2])
    for _ in range(20):
        z = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-4, 4), rng.uniform(0.5, 1.5),
                      rng.uniform(-0.5, 0.5), *rng.uniform(-10, 10, 2)])
        U = rng.uniform(-20, 20, 2)
        x12 = np.array(dyn.full_state(z, np.zeros(2))).ravel()
        sgn = np.sign(x12[8:10])
        xd = np.array(model.accel(x12, U, p, N, np.zeros(2), sgn)).ravel()
        psi = z[2]
        want = [xd[5] * math.cos(psi) + xd[6] * math.sin(psi), xd[7], xd[10], xd[11]]
        got = np.array(dyn.f(z, U, 0.01)).ravel()
        assert np.allclose(got[3:], want, rtol=SAME_MODEL_TOL, atol=SAME_MODEL_TOL * 1e3)
        assert np.allclose(got[:3], [z[3] * math.cos(psi), z[3] * math.sin(psi), z[4]], rtol=1e-14)


def test_the_full_state_map_is_eq_4_in_numpy_and_casadi():
    """One map of the reduced state to the simulator's state (eq. 4): its numpy and its
    CasADi evaluations agree to rounding, and the state rolls (eq. 2: no lateral velocity
    at A, each wheel's rim speed r phi_k' = V -+ l Omega)."""
    rng = np.random.default_rng(7)
    l, r = 0.25, 0.08
    z = rng.uniform(-2, 2, (7, 50))
    phi = rng.uniform(-9, 9, (2, 50))
    x = full_state(z, phi, l, r)
    zs, ps = ca.SX.sym("z", 7), ca.SX.sym("phi", 2)
    fn = ca.Function("x12", [zs, ps], [full_state(zs, ps, l, r)])
    assert np.allclose(np.array(fn.map(50)(z, phi)), x, rtol=1e-15, atol=1e-15)
    psi, xd, yd = x[2], x[5], x[6]
    assert np.allclose(-xd * np.sin(psi) + yd * np.cos(psi), 0.0, atol=1e-14)
    assert np.allclose(xd * np.cos(psi) + yd * np.sin(psi), z[3], rtol=1e-14, atol=1e-14)
    assert np.allclose(r * x[8], z[3] + l * z[4], rtol=1e-14, atol=1e-14)
    assert np.allclose(r * x[9], z[3] - l * z[4], rtol=1e-14, atol=1e-14)
    assert np.array_equal(x[[0, 1, 2, 7, 10, 11]], z[[0, 1, 2, 4, 5, 6]])
    assert np.array_equal(x[3:5], phi)
    at0 = full_state(z, phi, l, r, at_origin=True)
    assert np.array_equal(at0[:5], np.zeros((5, 50))) and np.array_equal(at0[5], z[3])


@pytest.mark.slow
def test_frame_invariance(model):
    robot = _problem("figure_eight").robot
    at0 = build_reduced_dynamics(model, robot, at_origin=True)
    pose = build_reduced_dynamics(model, robot, at_origin=False)
    rng = np.random.default_rng(1)
    for _ in range(20):
        z = np.concatenate([rng.uniform(-5, 5, 3), rng.uniform(-1, 1, 2), rng.uniform(-10, 10, 2)])
        U = rng.uniform(-24, 24, 2)
        a, b = np.array(at0.f(z, U, 1e-2)).ravel(), np.array(pose.f(z, U, 1e-2)).ravel()
        assert np.allclose(a, b, rtol=FRAME_TOL, atol=FRAME_TOL * np.abs(b).max())
        assert math.isclose(float(at0.lateral(z, U, 1e-2)), float(pose.lateral(z, U, 1e-2)), rel_tol=1e-9, abs_tol=1e-9)


# ---- targets --------------------------------------------------------------------------------


def test_time_law_is_continuous_and_ends_at_one():
    law = TimeLaw(10.0, 2.0, 3.0)
    t = np.linspace(0, 10, 100001)
    s, sd, sdd, _ = law(t)
    assert s[0] == 0.0 and math.isclose(s[-1], 1.0, abs_tol=1e-12)
    assert sd[0] == 0.0 and abs(sd[-1]) < 1e-12
    assert np.max(np.abs(np.diff(s))) < 2e-4 and np.all(np.diff(s) >= 0)
    assert np.allclose(np.gradient(s, t), sd, atol=1e-6)  # sd is the derivative of s
    assert np.allclose(np.gradient(sd, t), sdd, atol=1e-4)


@pytest.mark.parametrize("ends", ["natural", "clamped", "chord"])
def test_cubic_spline_interpolates_and_is_c2(ends):
    x = np.array([0.0, 1.0, 2.5, 4.0])
    y = np.array([[0.0, 1.0], [1.0, 0.0], [0.5, 2.0], [2.0, 1.0]])
    coef = cubic_spline(x, y, ends)
    h = np.diff(x)
    for k in range(3):
        end = sum(coef[k, j] * h[k] ** j for j in range(4))
        assert np.allclose(coef[k, 0], y[k]) and np.allclose(end, y[k + 1])
        if k < 2:  # slope and curvature continuous at the inner knots
            slope = coef[k, 1] + 2 * coef[k, 2] * h[k] + 3 * coef[k, 3] * h[k] ** 2
            curv = 2 * coef[k, 2] + 6 * coef[k, 3] * h[k]
            assert np.allclose(slope, coef[k + 1, 1]) and np.allclose(curv, 2 * coef[k + 1, 2])
    if ends == "clamped":
        assert np.allclose(coef[0, 1], 0.0)


def test_targets_shapes():
    fe = parse_target({"kind": "figure_eight", "amplitude": 2.0, "duration": 20.0}, "f", "target")
    th = np.linspace(0, 2 * np.pi, 9)
    P = fe.sample_path(th / (2 * np.pi))
    assert np.allclose(P, np.column_stack([2 * np.sin(th), 2 * np.sin(th) * np.cos(th)]), atol=1e-12)
    assert math.isclose(fe.start_heading(), math.pi / 4, rel_tol=1e-12)
    c = parse_target({"kind": "circle", "radius": 1.5, "duration": 10.0, "direction": "right"}, "f", "target")
    Q = c.sample_path(np.linspace(0, 1, 50))
    assert np.allclose(np.hypot(Q[:, 0], Q[:, 1] + 1.5), 1.5)
    ln = parse_target({"kind": "line", "length": 3.0, "duration": 5.0, "rotation": math.pi / 2, "origin": [1, 1]}, "f", "target")
    assert np.allclose(ln.sample_path([0.0, 1.0]), [[1, 1], [1, 4]])
    lc = parse_target({"kind": "lane_change", "offset": -1.0, "length": 6.0, "transition": 2.0, "duration": 6.0}, "f", "target")
    R = lc.sample_path(np.array([0.0, 1 / 3, 0.5, 2 / 3, 1.0]))
    assert np.allclose(R[:, 1], [0.0, 0.0, -0.5, -1.0, -1.0], atol=1e-12)
    wp = parse_target({"waypoints": [[0, 0, 0], [2, 1, 0.5], [5, 3, 0]]}, "f", "target")
    assert np.allclose(wp.position(np.array([0.0, 2.0, 5.0])), [[0, 0], [1, 0.5], [3, 0]], atol=1e-12)
    ref = wp.reference(np.array([0.0, 5.0]))
    assert np.allclose(ref["V"], 0.0, atol=1e-12)  # clamped: at rest at both ends


def test_reference_is_consistent_with_the_positions():
    fe = parse_target({"kind": "figure_eight", "amplitude": 2.0, "duration": 20.0, "ramp_up": 2.0}, "f", "target")
    t = np.linspace(0.5, 19.5, 2001)
    r = fe.reference(t)
    dt = t[1] - t[0]
    assert np.allclose(np.gradient(r["x"], dt)[1:-1], (r["V"] * np.cos(r["psi"]))[1:-1], atol=1e-4)
    assert np.allclose(np.gradient(r["psi"], dt)[1:-1], r["Omega"][1:-1], atol=1e-4)
    assert np.allclose(np.gradient(r["V"], dt)[1:-1], r["Vdot"][1:-1], atol=1e-4)
    assert np.allclose(np.gradient(r["Omega"], dt)[1:-1], r["Omegadot"][1:-1], atol=1e-3)


# ---- the shipped figure-eight and its replay -----------------------------------------------


@pytest.fixture(scope="module")
def figure_eight(model):
    opt = Optimizer(_problem("figure_eight"), model=model)
    return opt, opt.solve()


@pytest.mark.slow
def test_figure_eight_solves_and_replays(figure_eight):
    opt, r = figure_eight
    assert r.status == "Solve_Succeeded", r.status
    assert r.iterations <= 100
    assert r.intervals == 100 and r.degree == 3 and r.scheme == "legendre" and r.hold == "linear"
    assert r.replay.success
    assert r.replay.max_position_deviation_m <= REPLAY_POSITION_M
    assert r.replay.max_heading_deviation_rad <= REPLAY_HEADING_RAD
    emax, erms = r.tracking_errors()
    assert emax < 0.01 and erms < emax
    g = r.grid
    assert np.all(np.abs(r.knots["U1"]) <= opt.settings.voltage_bound + 1e-6)
    assert np.all(np.abs(g["i1"]) <= opt.settings.current_bound + 1e-6)
    assert g["t"][0] == 0.0 and math.isclose(g["t"][-1], 20.0) and np.all(np.diff(g["t"]) > 0)
    assert abs(g["V"][-1]) < 1e-8 and abs(g["Omega"][-1]) < 1e-8  # the final-state constraint


def grid_quadrature_terms(r) -> dict[str, float]:
    """The objective's terms by the quadrature of the grid's rows (``quad_weight``), in
    numpy, from the grid's states, voltages and reference positions: a reference apart
    from the NLP's expressions."""
    g, wts = r.grid, r.settings.weights
    q = g["quad_weight"]
    return {
        "tracking": wts.tracking * np.sum(q * ((g["x"] - g["x_ref"]) ** 2 + (g["y"] - g["y_ref"]) ** 2)),
        "effort": wts.effort * np.sum(q * (g["U1"] ** 2 + g["U2"] ** 2)),
        "energy": wts.energy * np.sum(q * (g["U1"] * g["i1"] + g["U2"] * g["i2"])),
        "final_time": wts.effective_final_time(r.grid.get("s") is not None) * r.duration,
    }


def assert_objective_terms(r) -> None:
    """The result's objective terms (the NLP's own, :attr:`Transcription.eval_terms`) sum to
    its objective and equal the grid's quadrature (1e-10 relative: the tracking error is
    about 1e-4 of the positions it is the difference of)."""
    terms = r.objective_terms
    assert sum(terms.values()) == pytest.approx(r.objective, rel=1e-12, abs=1e-15)
    for k, v in grid_quadrature_terms(r).items():
        assert terms[k] == pytest.approx(v, rel=1e-10, abs=1e-14), k


def test_objective_terms_are_the_nlp_objective(figure_eight):
    _, r = figure_eight
    assert r.objective_terms["tracking"] > 0 and r.objective_terms["effort"] > 0
    assert_objective_terms(r)


@pytest.mark.slow
def test_continuation_ends_on_the_problem_at_eps(figure_eight, model):
    """The continuation's last solve is at friction_smoothing: its solution satisfies the
    collocation equations there (not those of the wider first stage), and it is the optimum
    that one solve at eps finds, to the solver's tolerance."""
    opt, r = figure_eight
    eps = opt.settings.friction_smoothing
    assert [s["friction_smoothing"] for s in r.stages] == [10 * eps, eps]
    assert r.stages[1]["start"].startswith("warm") and r.iterations == sum(s["iterations"] for s in r.stages)
    g_eps = np.array(opt.tr.eval_g(r.w, opt.parameters(eps))).ravel()
    g_wide = np.array(opt.tr.eval_g(r.w, opt.parameters(10 * eps))).ravel()
    assert np.abs(g_eps).max() < 1e-6 < np.abs(g_wide).max()
    one = Optimizer(_problem("figure_eight"), model=model, overrides={"friction_smoothing_start": eps}).solve(replay=False)
    assert [s["friction_smoothing"] for s in one.stages] == [eps]
    assert one.objective == pytest.approx(r.objective, rel=1e-6)
    assert np.max(np.hypot(one.grid["x"] - r.grid["x"], one.grid["y"] - r.grid["y"])) < 1e-5


@pytest.mark.slow
def test_failed_first_stage_falls_back_to_one_solve(model):
    r = Optimizer(_problem("waypoints"), model=model, overrides={"intervals": 20, "max_iterations": 2}).solve(replay=False)
    assert [(s["start"], s["status"]) for s in r.stages] == [
        ("guess", "Maximum_Iterations_Exceeded"), ("plain", "Maximum_Iterations_Exceeded")]
    assert [s["friction_smoothing"] for s in r.stages] == [0.1, 0.01]
    assert not r.success and r.status == "Maximum_Iterations_Exceeded" and r.iterations == 4


@pytest.mark.slow
def test_initial_guess_is_nearly_feasible(figure_eight):
    """The kinematic inverse gives states and voltages that satisfy the collocation
    equations to the discretisation error already."""
    opt, _ = figure_eight
    w0 = opt.initial_guess()
    g = np.array(opt.tr.eval_g(w0, opt.parameters())).ravel()
    assert np.abs(g).max() < 0.05


@pytest.mark.slow
def test_wheel_angles_are_the_integral_of_the_spin_rates(figure_eight):
    _, r = figure_eight
    g = r.grid
    for k in (1, 2):
        integral = np.concatenate([[0.0], np.cumsum(np.diff(g["t"]) * 0.5 * (g[f"phi{k}dot"][1:] + g[f"phi{k}dot"][:-1]))])
        assert np.allclose(g[f"phi{k}"], integral, atol=2e-3 * np.abs(g[f"phi{k}"]).max())
    rp = r.replay.columns
    assert math.isclose(g["phi1"][-1], rp["phi1"][-1], rel_tol=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("block_rows", [8192, 777])
def test_a_streamed_replay_is_the_whole_replay(figure_eight, monkeypatch, block_rows):
    """A replay too long to keep (here: every replay, REPLAY_KEPT_ROWS = 0) is streamed in
    blocks of any size, keeping only the rows around the grid's instants: the deviations
    are those of the replay kept whole, bit for bit, and the figure's rows are every k-th
    row of it (and the last)."""
    from gaussopt.optimal import replay as replay_mod

    opt, r = figure_eight
    whole = r.replay
    monkeypatch.setattr(replay_mod, "REPLAY_KEPT_ROWS", 0)
    monkeypatch.setattr(replay_mod, "REPLAY_BLOCK_ROWS", block_rows)
    monkeypatch.setattr(replay_mod, "PLOT_ROWS", 1000)
    streamed = opt.replay(r)
    assert streamed.simulation is None and whole.simulation is not None and not streamed.interrupted
    assert streamed.success == whole.success
    assert streamed.max_position_deviation_m == whole.max_position_deviation_m
    assert streamed.max_heading_deviation_rad == whole.max_heading_deviation_rad
    assert np.array_equal(streamed.position_deviation, whole.position_deviation)
    n = len(whole.columns["t"])
    every = math.ceil(n / 1000)
    rows = np.unique(np.append(np.arange(0, n, every), n - 1))
    for k in ("t", "x", "y", "psi"):
        assert np.array_equal(streamed.columns[k], whole.columns[k][rows]), k


# ---- convergence order ----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("scheme,degree,order", [("legendre", 3, 4), ("radau", 3, 4),
                                                 ("hermite_simpson", 3, 4), ("legendre", 2, 3),
                                                 ("radau", 2, 3)])
def test_convergence_order(model, scheme, degree, order):
    """Linear voltage hold: the currents stay on their slow manifold, so the stiff L/R does
    not spoil the order. (With a zero-order hold every knot starts a 5 ms transient; the
    deviation then levels off at a few micrometres and shows no clean order.)"""
    problem = _short_problem(scheme=scheme, degree=degree)
    dev = []
    for N in (25, 50, 100):
        r = Optimizer(problem, model=model, overrides={"intervals": N}).solve()
        assert r.success, (N, r.status)
        dev.append(r.replay.max_position_deviation_m)
    rates = np.log2(np.array(dev[:-1]) / np.array(dev[1:]))
    assert np.all(rates >= order - ORDER_SLACK), (dev, rates)
    assert dev[-1] < (5e-5 if degree == 3 else 1e-3)


# ---- every shipped optimisation problem -------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("path", SHIPPED_OPT, ids=lambda p: p.stem)
def test_shipped_optimization_problem_runs(model, path):
    problem = load_problem(path)
    assert problem.target is not None
    opt = Optimizer(problem, model=model)
    r = opt.solve()
    assert r.success, (r.status, r.most_violated)
    assert r.iterations <= 200
    assert r.replay.success and r.replay.max_position_deviation_m <= REPLAY_POSITION_M
    assert r.replay.max_heading_deviation_rad <= REPLAY_HEADING_RAD
    st = opt.settings
    for name, value in st.final.items():
        assert abs(r.grid[name][-1] - value) < 1e-6
    if problem.target.free:
        target = Target(problem.target)
        lo, hi = target.duration_bounds()
        assert lo <= r.duration <= hi
        s = r.grid["s"]
        assert s[0] == 0.0 and math.isclose(s[-1], 1.0) and np.all(np.diff(s) >= -1e-9)
        end = target.sample_path(np.array([1.0]))[0]
        assert np.allclose([r.grid["x"][-1], r.grid["y"][-1]], end, atol=1e-6)
        assert r.objective_terms["final_time"] == pytest.approx(r.duration)
    assert_objective_terms(r)
    if st.lateral_friction is not None:
        assert np.all(np.abs(r.lateral) <= r.lateral_limit * (1 + 1e-6))
        # the constrained force is the reactions' F_lat (the same multiplier): compare
        # with the reactions of the replay at the collocated points
        rc = reaction_columns(opt.simulator, r.replay.simulation)
        replay_lat = np.interp(r.lateral_t, rc["t"], rc["F_lat"])
        assert np.abs(replay_lat - r.lateral).max() <= LATERAL_REL_TOL * r.lateral_limit
        assert np.abs(r.lateral).max() >= 0.99 * r.lateral_limit  # the constraint is active


@pytest.mark.slow
def test_free_timing_with_the_no_skid_constraint(model):
    """The lateral force of a free-timing solution (whose knots carry the progress rate as
    a third control) is the replay's F_lat at the collocated points."""
    data = _mapping("free_timing")
    data["optimize"].update(intervals=30, lateral_friction=0.3)
    opt = Optimizer(parse_problem(data, "free_no_skid.yaml"), model=model)
    r = opt.solve()
    assert r.success, r.status
    assert r.lateral.shape == r.lateral_t.shape == (30 * len(opt.scheme.collocated),)
    assert np.all(np.abs(r.lateral) <= r.lateral_limit * (1 + 1e-6))
    rc = reaction_columns(opt.simulator, r.replay.simulation)
    assert np.abs(np.interp(r.lateral_t, rc["t"], rc["F_lat"]) - r.lateral).max() <= LATERAL_REL_TOL * r.lateral_limit


@pytest.mark.slow
def test_zero_order_hold_and_other_schemes(model):
    problem = _problem("waypoints")
    for ov in ({"voltage_hold": "zero_order"}, {"scheme": "radau"}, {"scheme": "hermite_simpson"}):
        r = Optimizer(problem, model=model, overrides={"intervals": 40, **ov}).solve()
        assert r.success, (ov, r.status)
        assert_objective_terms(r)
        assert r.replay.max_position_deviation_m <= REPLAY_POSITION_M
        if "voltage_hold" in ov:
            assert r.hold == "zero_order" and r.knots["t"].size == 40
            assert r.schedule().hold == "zero_order"
        else:
            assert r.knots["t"].size == 41


@pytest.mark.slow
def test_energy_weight_lowers_electrical_energy(model):
    problem = _problem("waypoints")
    effort = Optimizer(problem, model=model, overrides={"intervals": 30}).solve(replay=False)
    energy = Optimizer(problem, model=model, overrides={
        "intervals": 30, "weights": OptimizeSettings().weights.__class__(tracking=100.0, effort=0.0, energy=0.01)}).solve(replay=False)
    assert effort.success and energy.success
    assert energy.summary()["electrical_energy_J"] < effort.summary()["electrical_energy_J"]


# ---- problem files --------------------------------------------------------------------------


def _expect(data, *fragments):
    with pytest.raises(ProblemError) as info:
        parse_problem(data, "case.yaml")
    msg = str(info.value)
    assert len(msg.splitlines()) == 1 and msg.startswith("case.yaml: "), msg
    for f in fragments:
        assert f in msg, (f, msg)


def _with(edit):
    data = copy.deepcopy(_mapping("figure_eight"))
    edit(data)
    return data


@pytest.mark.parametrize("edit,fragments", [
    (lambda d: d["target"].update(kind="spiral"), ("target.kind", "figure_eight")),
    (lambda d: d["target"].pop("amplitude"), ("target.amplitude", "missing")),
    (lambda d: d["target"].pop("duration"), ("target.duration", "missing")),
    (lambda d: d["target"].update(amplitude=-1.0), ("target.amplitude", "positive")),
    (lambda d: d["target"].update(ramp_up=19.0), ("target.ramp_up", "duration")),
    (lambda d: d["target"].update(timing="sometimes"), ("target.timing",)),
    (lambda d: d["target"].update(colour="red"), ("target.colour", "unknown key")),
    (lambda d: d.update(target={"waypoints": [[0, 0, 0], [1, 1, 1], [1, 2, 2]]}), ("target.waypoints[2][0]", "greater")),
    (lambda d: d.update(target={"waypoints": [[1, 0, 0], [2, 1, 1]]}), ("target.waypoints[0][0]", "t = 0")),
    (lambda d: d.update(target={"waypoints": [[0, 0, 0], [2, 1, 1]], "timing": "free"}), ("target.waypoints[0]", "[x, y]")),
    (lambda d: d.update(target={"waypoints": [[0, 0]]}), ("target.waypoints", "at least two")),
    (lambda d: d["optimize"].update(scheme="euler"), ("optimize.scheme", "legendre")),
    (lambda d: d["optimize"].update(intervals=0), ("optimize.intervals", "integer")),
    (lambda d: d["optimize"].update(degree=2.5), ("optimize.degree", "integer")),
    (lambda d: d["optimize"].update(scheme="hermite_simpson", degree=2), ("optimize.degree", "Hermite")),
    (lambda d: d["optimize"].update(voltage_bound=0.0), ("optimize.voltage_bound", "positive")),
    (lambda d: d["optimize"].update(voltage_hold="cubic"), ("optimize.voltage_hold", "linear")),
    (lambda d: d["optimize"].update(final={"z": 1.0}), ("optimize.final.z", "unknown key")),
    (lambda d: d["optimize"]["weights"].update(final_time=1.0), ("optimize.weights.final_time", "fixed timing")),
    (lambda d: d["optimize"].update(ipopt={"tol": [1]}), ("optimize.ipopt.tol", "IPOPT option")),
    (lambda d: d["optimize"].update(lateral_friction=-0.1), ("optimize.lateral_friction",)),
    (lambda d: d["optimize"].update(friction_smoothing_start=0.0), ("optimize.friction_smoothing_start", "positive")),
    (lambda d: d["initial"].update(i1=30.0), ("initial.i1", "current_bound")),
    (lambda d: d.pop("target"), ("target", "required when 'optimize' is given")),
    (lambda d: d.update(disturbances={"payload": {"mass": 30.0, "time": 2.0, "position": [0.15, 0.0],
                                                  "mode": "continuous"}}), ("disturbances", "nominal robot")),
    (lambda d: d["robot"].update(slip_friction=0.5), ("robot.slip_friction", "without slip")),
])
def test_bad_sections_are_one_line_errors(edit, fragments):
    _expect(_with(edit), *fragments)


@pytest.mark.slow
def test_target_without_optimize_section_uses_defaults(model):
    data = _mapping("waypoints")
    data.pop("optimize")
    problem = parse_problem(data, "w.yaml")
    assert problem.optimize is None
    opt = Optimizer(problem, model=model, overrides={"intervals": 20})
    assert opt.settings.scheme == "legendre" and opt.settings.degree == 3
    assert opt.settings.voltage_hold == "linear"


# ---- the command line -------------------------------------------------------------------


@pytest.mark.slow
def test_cli_optimize_writes_the_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["optimize", "waypoints", "--out", str(out), "--intervals", "30"]) == 0
    line = capsys.readouterr().out
    assert "Solve_Succeeded" in line and "replay" in line
    for name in ("voltages.csv", "trajectory.csv", "summary.json", "path.png", "voltages.png", "currents.png"):
        assert (out / name).is_file(), name
    info = json.loads((out / "summary.json").read_text())
    for key in ("status", "success", "iterations", "solve_time_s", "objective", "max_tracking_error_m",
                "rms_tracking_error_m", "replay_max_deviation_m", "replay_max_heading_deviation_rad", "voltage_hold"):
        assert key in info, key
    assert info["voltage_hold"] == "linear" and info["success"] is True
    knots = read_csv(out / "voltages.csv")
    assert list(knots) == ["t", "U1", "U2"] and knots["t"].size == 31
    text = (out / "voltages.csv").read_text().splitlines()[2]
    assert max(len(c.replace("-", "").replace(".", "").lstrip("0")) for c in text.split(",")[1:]) >= 15  # full precision
    traj = read_csv(out / "trajectory.csv")
    for col in ("t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2", "U1", "U2"):
        assert col in traj
    assert math.isclose(traj["t"][-1], 16.0)
    # a warm start from this folder returns to the same optimum (IPOPT still takes a few
    # iterations to bring its barrier parameter down: the multipliers are not stored)
    out2 = tmp_path / "warm"
    assert main(["optimize", "waypoints", "--out", str(out2), "--intervals", "30", "--no-plots",
                 "--warm-start", str(out), "--quiet"]) == 0
    info2 = json.loads((out2 / "summary.json").read_text())
    assert info2["iterations"] <= info["iterations"]
    assert info2["objective"] == pytest.approx(info["objective"], rel=1e-6)
    # and from it onto a finer grid
    assert main(["optimize", "waypoints", "--out", str(tmp_path / "fine"), "--intervals", "45",
                 "--no-plots", "--warm-start", str(out), "--quiet"]) == 0


@pytest.mark.slow
def test_cli_verbose_prints_one_line_per_iteration(tmp_path, capsys):
    assert main(["optimize", "waypoints", "--out", str(tmp_path), "--intervals", "10",
                 "--no-plots", "--verbose"]) == 0
    err = capsys.readouterr().err
    info = json.loads((tmp_path / "summary.json").read_text())
    # one line per iteration, and one for the start point of each IPOPT solve
    assert len([ln for ln in err.splitlines() if ln.strip().startswith("iter")]) == info["iterations"] + len(info["stages"])


@pytest.mark.slow
def test_cli_failure_names_the_constraint_and_writes_the_iterate(tmp_path, capsys):
    data = _mapping("waypoints")
    data["optimize"].update(voltage_bound=2.0, intervals=20, final={"V": 0.0, "x": 3.0, "y": 4.0})
    path = tmp_path / "infeasible.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    out = tmp_path / "out"
    assert main(["optimize", str(path), "--out", str(out), "--no-plots"]) == 3
    err = capsys.readouterr().err
    assert "IPOPT failed" in err and "most violated" in err and "hint" in err and "interval" in err
    info = json.loads((out / "summary.json").read_text())
    assert info["success"] is False and info["most_violated_constraint"]["group"]
    assert (out / "voltages.csv").is_file() and (out / "trajectory.csv").is_file()


@pytest.mark.slow
def test_cli_bad_inputs_exit_2(tmp_path, capsys):
    assert main(["optimize", "seed_turn", "--out", str(tmp_path)]) == 2  # no target
    assert "target" in capsys.readouterr().err
    assert main(["optimize", "waypoints", "--out", str(tmp_path), "--warm-start", str(tmp_path / "none")]) == 2
    assert main(["optimize", "waypoints", "--intervals", "0"]) == 2


def test_state_names_match_the_trajectory_columns():
    assert STATE_NAMES == ("x", "y", "psi", "V", "Omega", "i1", "i2")


def test_progress_on_a_terminal_is_one_line_redrawn():
    from gaussopt.cli import LineInPlace

    out = io.StringIO()
    show = LineInPlace(out)
    for line in ("  stage 1: friction sign width 0.1 rad/s, start: guess",
                 "  iter    0  objective  1.0e-01  max violation 5.5e-01     0.02 s",
                 "  iter    1  objective  1.1e-01  max violation 1.9e-02     0.03 s"):
        show(line)
    show.close()
    text = out.getvalue()
    assert text.count("\r") == 3 and text.count("\n") == 1 and text.endswith("\n")
    last = text.split("\r")[-1]
    assert last.startswith("  optimizing: stage 1, iter 1 objective") and len(last.rstrip("\n")) >= len(text.split("\r")[1])
