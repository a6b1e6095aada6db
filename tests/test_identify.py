"""Identification from a measured log: the fit, its standard errors, the
identifiability report, the reactions along the fit, the shipped example and the command.

The logs are made here by the exact simulator with known parameters (RK4, stick and
breakaway), sampled at 100 Hz, with seeded Gaussian noise. References and tolerances
(each with its reason):

- at zero noise, the fit recovers the true values to :data:`EXACT_REL_TOL`: what is left
  is the discretisation of the two integrators (the simulator's RK4 at 0.25 ms, the fit's
  Legendre collocation of degree 5 on the 10 ms rows: measured 3e-8 relative), and the
  collocation's share of it falls at the scheme's order under refinement (order 2d = 6 at
  the nodes for degree 3, :data:`ORDER_MIN`);
- at a small noise level, each estimate is within :data:`Z_MAX` standard errors of the
  truth, and the reported standard errors are the spread of the estimates: the rms of the
  z-scores (error / std) over :data:`SEEDS` noise seeds and the four parameters lies in
  :data:`Z_RMS_RANGE` (the 99 % range of a chi distribution with 24 degrees of freedom,
  widened for the nonlinearity);
- the reactions along the zero-noise fit match the simulator's own reactions on the same
  rows to :data:`REACTION_REL_TOL` of each column's peak (both are the step QP's
  multipliers; they differ by the states' discretisation error);
- the gear ratio n and the motor constant c enter the model only as the product n c: the
  log cannot separate them (an exact identity), so their correlation is -1 and the fit
  reports the undetermined combination.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from gaussopt.estimation import Identifier, MeasuredLog
from gaussopt.estimation.covariance import identifiability
from gaussopt.problem.robot import PARAM_NAMES, default_robot, robot_value, robot_with
from gaussopt.problem import parse_problem, resolve_problem
from gaussopt.problem.specs import IDENTIFIABLE, InitialState, VoltageSchedule
from gaussopt.simulation.reactions import reaction_columns
from gaussopt.simulation.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]
DEMO = resolve_problem("identify_demo")
TRUE = {"robot.resistance.linear": 5.0, "robot.resistance.angular": 1.0,
        "robot.motors.constant": 0.05, "robot.motors.resistance": 1.0}
"""The seed's default robot: the values the logs are made with."""
NOISE = {"x": 1e-3, "y": 1e-3, "psi": 2e-3, "i1": 0.03, "i2": 0.03}
"""A realistic measurement noise (1 mm, 2 mrad, 0.03 A)."""
SCHEDULE = VoltageSchedule(
    (0.0, 0.7, 1.0, 1.3, 2.1, 2.7, 3.0, 3.4, 3.7),
    (9.5, 9.1, 8.2, 7.8, 8.2, 14.9, 15.2, 6.8, 12.0),
    (10.7, 7.2, 4.2, 5.0, 5.1, 7.6, 12.6, 10.3, 15.2),
)
"""An excitation that keeps both wheels rolling forward (knots on the 10 ms rows)."""
EXACT_REL_TOL = 1e-6
ORDER_MIN = 5.0
SEEDS = 6
Z_MAX = 3.5
Z_RMS_RANGE = (0.55, 1.6)
REACTION_REL_TOL = 1e-5
SUBPROCESS_TIMEOUT_S = 300


# ---- logs made by the simulator ----------------------------------------------------------


def simulate_log(robot, schedule=SCHEDULE, duration=4.0, dt=1e-3, rate=100.0, noise=None, seed=0,
                 columns=tuple(NOISE), hold="zero_order"):
    """(MeasuredLog, the simulation, its simulator, the sampled row indices)."""
    sim = Simulator(robot)
    res = sim.run(InitialState(), replace(schedule, hold=hold), duration, dt)
    assert res.success, res.message
    c = res.columns()
    every = int(round(1.0 / (rate * dt)))
    idx = np.arange(0, len(c["t"]), every)
    rng = np.random.default_rng(seed)
    cols = {k: c[k][idx] + (noise or {}).get(k, 0.0) * rng.standard_normal(idx.size) for k in columns}
    log = MeasuredLog("simulated.csv", c["t"][idx], np.column_stack([c["U1"][idx], c["U2"][idx]]), cols, hold)
    return log, res, sim, idx


def write_log(path: Path, log: MeasuredLog) -> Path:
    cols = {"t": log.t, "U1": log.U[:, 0], "U2": log.U[:, 1], **log.columns}
    lines = [",".join(cols)] + [",".join(repr(float(v[k])) for v in cols.values()) for k in range(log.rows)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def demo_problem(**identify):
    """identify_demo without rolling friction (unless given), its identify section edited."""
    data = yaml.safe_load(DEMO.read_text(encoding="utf-8"))
    data["robot"]["rolling_friction"] = identify.pop("rolling_friction", 0.0)
    data["identify"].update(identify)
    for key, value in TRUE.items():  # the parameters not identified are known: the true ones
        if key not in data["identify"]["parameters"]:
            node = data
            for part in key.split(".")[:-1]:
                node = node[part]
            node[key.split(".")[-1]] = value
    data["identify"].pop("log", None)
    return parse_problem(data, str(DEMO)), data


def truth_of(problem, **extra):
    return robot_with(problem.robot, {**TRUE, **extra})


@pytest.fixture(scope="module")
def exact():
    """A zero-noise fit (delta = 0, the simulator at 0.25 ms, degree 5) and its truth."""
    problem, _ = demo_problem()
    log, res, sim, idx = simulate_log(truth_of(problem), dt=2.5e-4)
    result = Identifier(problem, log, overrides={"degree": 5}).solve()
    return problem, result, res, sim, idx


# ---- the fit -------------------------------------------------------------------------------


@pytest.mark.slow
def test_zero_noise_recovers_the_true_values(exact):
    _, result, _, _, _ = exact
    assert result.success, result.status
    for key, value in TRUE.items():
        got = result.parameters[key]["value"]
        assert abs(got / value - 1.0) < EXACT_REL_TOL, (key, got)
    assert max(result.residual_rms.values()) < 1e-6


@pytest.mark.slow
def test_zero_noise_error_is_the_collocation_error_at_its_order():
    """Degree 3 on the 10 ms rows, then on 5 ms intervals: the error falls as h^6."""
    problem, _ = demo_problem()
    log, _, _, _ = simulate_log(truth_of(problem), dt=2.5e-4)
    errs = []
    for max_step in (None, 0.005):
        r = Identifier(problem, log, overrides={"degree": 3, "max_step": max_step}).solve(replay=False)
        errs.append(max(abs(r.parameters[k]["value"] / v - 1.0) for k, v in TRUE.items()))
    order = math.log2(errs[0] / errs[1])
    assert order > ORDER_MIN, errs


@pytest.mark.slow
def test_small_noise_within_the_standard_errors():
    """Each estimate within Z_MAX std of the truth, and the stds are the estimates' spread."""
    problem, _ = demo_problem()
    small = {k: 0.1 * v for k, v in NOISE.items()}
    problem = replace(problem, identify=replace(problem.identify, noise=small))
    truth = truth_of(problem)
    z = []
    ident = None
    for seed in range(SEEDS):
        log, _, _, _ = simulate_log(truth, noise=small, seed=seed)
        if ident is None:
            ident = Identifier(problem, log)
        else:  # the same structure: the NLP is built once, the log is its parameter
            ident.set_log(log)
        r = ident.solve(replay=False)
        assert r.success, r.status
        assert 0.5 < r.residual_variance < 2.0  # the noise stds are the right ones
        for key, value in TRUE.items():
            p = r.parameters[key]
            z.append((p["value"] - value) / p["std"])
            assert abs(z[-1]) < Z_MAX, (seed, key, p)
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert Z_RMS_RANGE[0] < rms < Z_RMS_RANGE[1], z


@pytest.mark.slow
def test_reactions_along_the_fit_match_the_simulator(exact):
    _, result, res, sim, idx = exact
    truth = reaction_columns(sim, res)
    fit = result.reactions
    assert np.array_equal(fit["t"], res.t[idx])
    for col in ("F_lat", "F_trac1", "F_trac2", "R12_x", "R12_y", "M12", "Rw1_x", "Rw1_y", "Mw2",
                "Fg1_wx", "Fg2_wy", "N1", "Z", "P_el1", "P_road", "E_el", "E_kin"):
        ref = truth[col][idx]
        scale = max(float(np.max(np.abs(ref))), 1e-12)
        err = float(np.max(np.abs(fit[col] - ref))) / scale
        assert err < REACTION_REL_TOL, (col, err)
    # eq. 18 holds along the fit as along any QP solution
    assert np.allclose(fit["Z"], fit["Z_eq18"], rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_fitted_initial_state_and_replay(exact):
    _, result, _, _, _ = exact
    for name in ("x", "y", "psi", "V", "Omega", "i1", "i2"):
        assert result.initial_state[name]["fitted"]
        assert abs(result.initial_state[name]["value"]) < 1e-6  # the log starts at rest at the origin
    assert result.replay["success"] and result.replay["max_position_deviation_m"] < 1e-6


@pytest.mark.slow
def test_rolling_friction_among_the_unknowns():
    """delta with the others, both wheels rolling all along (|phi'| >> eps, so the smooth
    sign is the exact one): recovered within its standard error."""
    problem, _ = demo_problem(rolling_friction=0.002, parameters=[*TRUE, "robot.rolling_friction"])
    small = {k: 0.1 * v for k, v in NOISE.items()}
    problem = replace(problem, identify=replace(problem.identify, noise=small))
    log, _, _, _ = simulate_log(truth_of(problem, **{"robot.rolling_friction": 0.001}), noise=small, seed=3)
    r = Identifier(problem, log).solve(replay=False)
    assert r.success, r.status
    p = r.parameters["robot.rolling_friction"]
    assert abs(p["value"] - 0.001) < Z_MAX * p["std"] and p["std"] < 0.2 * 0.001, p


@pytest.mark.slow
def test_linear_voltage_hold_and_non_uniform_times():
    """A log whose voltages ramp between its rows (the logger samples a piecewise-linear
    command, with a row at each of its knots), at uneven times: the linear hold fits it
    exactly, the zero-order hold does not."""
    problem, _ = demo_problem()
    log, _, _, _ = simulate_log(truth_of(problem), dt=2.5e-4, rate=400.0, hold="linear")
    rng = np.random.default_rng(0)
    knots = np.searchsorted(log.t, np.array(SCHEDULE.times) - 1e-9)  # the voltage is linear between the rows
    keep = np.unique(np.concatenate([[0], np.cumsum(rng.integers(2, 7, log.rows)), knots, [log.rows - 1]]))
    keep = keep[keep < log.rows]
    sub = MeasuredLog("uneven.csv", log.t[keep], log.U[keep], {k: v[keep] for k, v in log.columns.items()}, "linear")
    assert np.ptp(np.diff(sub.t)) > 0.005
    lin = Identifier(problem, sub, overrides={"voltage_hold": "linear", "degree": 5}).solve(replay=False)
    zoh = Identifier(problem, sub, overrides={"voltage_hold": "zero_order", "degree": 5}).solve(replay=False)
    assert max(abs(lin.parameters[k]["value"] / v - 1) for k, v in TRUE.items()) < 1e-5
    assert zoh.residual_rms["i1"] > 100 * lin.residual_rms["i1"]


@pytest.mark.slow
def test_missing_samples_are_left_out():
    """NaN cells of a measured column are dropouts: the fit uses the other samples."""
    problem, _ = demo_problem()
    log, _, _, _ = simulate_log(truth_of(problem), dt=2.5e-4)
    cols = {k: v.copy() for k, v in log.columns.items()}
    cols["x"][5:60] = np.nan
    cols["i2"][::3] = np.nan
    r = Identifier(problem, replace(log, columns=cols), overrides={"degree": 5}).solve(replay=False)
    assert r.samples["x"] == log.rows - 55 and r.samples["i2"] == log.rows - len(range(0, log.rows, 3))
    assert max(abs(r.parameters[k]["value"] / v - 1) for k, v in TRUE.items()) < EXACT_REL_TOL
    assert np.isnan(r.measured["x"][10]) and np.isfinite(r.trajectory["x"][10])


# ---- identifiability --------------------------------------------------------------------------


@pytest.mark.slow
def test_gear_ratio_and_motor_constant_cannot_be_separated():
    problem, _ = demo_problem(parameters=["robot.motors.gear_ratio", "robot.motors.constant",
                                          "robot.motors.resistance"])
    log, _, _, _ = simulate_log(truth_of(problem), noise=NOISE, seed=1)
    r = Identifier(problem, log).solve(replay=False)
    kinds = {n["kind"]: n for n in r.identifiability}
    assert "undetermined" in kinds, r.identifiability
    assert set(kinds["undetermined"]["parameters"]) == {"robot.motors.gear_ratio", "robot.motors.constant"}
    assert r.correlation[0, 1] < -0.999
    assert "inseparable" in kinds and kinds["inseparable"]["correlation"] < -0.999
    # the product n c is what the log determines: it is recovered
    nc = r.parameters["robot.motors.gear_ratio"]["value"] * r.parameters["robot.motors.constant"]["value"]
    assert abs(nc / (20.0 * 0.05) - 1.0) < 1e-3
    assert math.isinf(r.parameters["robot.motors.constant"]["std"])
    # R is determined all the same
    assert math.isfinite(r.parameters["robot.motors.resistance"]["std"])


@pytest.mark.slow
def test_no_excitation_of_the_yaw_gives_no_information_on_mu_b():
    """Equal voltages from rest (a straight run): Omega stays 0, so the log says nothing
    about the angular road resistance."""
    problem, _ = demo_problem(initial_state="given")
    straight = VoltageSchedule((0.0, 1.0, 2.0), (12.0, 6.0, 9.0), (12.0, 6.0, 9.0))
    log, _, _, _ = simulate_log(truth_of(problem), schedule=straight, duration=3.0, noise=NOISE, seed=2)
    r = Identifier(problem, log).solve(replay=False)
    notes = [n for n in r.identifiability if n["kind"] == "no_information"]
    assert [n["parameters"] for n in notes] == [["robot.resistance.angular"]]
    assert "no information" in notes[0]["message"]
    assert math.isinf(r.parameters["robot.resistance.angular"]["std"])
    assert math.isfinite(r.parameters["robot.resistance.linear"]["std"])


@pytest.mark.slow
def test_a_parameter_at_its_bound_is_reported():
    problem, _ = demo_problem(bounds={"robot.motors.constant": [0.01, 0.2], "robot.motors.resistance": [1.1, 2.0]})
    log, _, _, _ = simulate_log(truth_of(problem), noise=NOISE, seed=4)
    r = Identifier(problem, log).solve(replay=False)
    at = {n["parameters"][0]: n for n in r.identifiability if n["kind"] == "at_bound"}
    assert at["robot.motors.resistance"]["bound"] == "lower"
    assert r.parameters["robot.motors.resistance"]["value"] == pytest.approx(1.1, rel=1e-5)
    assert r.parameters["robot.motors.resistance"]["at_bound"]
    assert "robot.motors.constant" not in at  # the truth (0.05) is inside its bounds


def test_the_robot_key_map_is_the_parameter_vector():
    """robot_value reads, and robot_with replaces, the entry of the parameter vector that
    each identifiable key names (and only that entry)."""
    robot = default_robot()
    p0 = robot.vector()
    for key, sym in IDENTIFIABLE.items():
        j = PARAM_NAMES.index(sym)
        assert robot_value(robot, key) == p0[j], key
        p = robot_with(robot, {key: 1.2345}).vector()
        assert p[j] == 1.2345 and np.array_equal(np.delete(p, j), np.delete(p0, j)), key


def test_identifiability_on_a_made_jacobian():
    """The notes from a Jacobian with a known structure: a zero column, two proportional ones."""
    rng = np.random.default_rng(0)
    J = rng.standard_normal((50, 5))
    J[:, 2] = 0.0
    J[:, 4] = -3.0 * J[:, 3]
    keys = ("a", "b", "c", "d")
    corr = np.eye(4)
    corr[2, 3] = corr[3, 2] = -1.0
    notes = identifiability(J, keys, ["x0"], corr, np.ones(4), np.zeros(4), np.full(4, np.inf), np.ones(4))
    kinds = [(n["kind"], tuple(n["parameters"])) for n in notes]
    assert ("no_information", ("b",)) in kinds
    assert ("undetermined", ("c", "d")) in kinds
    assert ("inseparable", ("c", "d")) in kinds
    combo = next(n["combination"] for n in notes if n["kind"] == "undetermined")
    assert combo["c"] / combo["d"] == pytest.approx(3.0)  # J_c dc + J_d dd = 0 for dc = 3 dd
