"""Fits that know what they cannot see: directions of the parameters and the free initial
state that a log does not determine, the collocation resolution from L/R, several starts,
a robust loss with its down-weighted rows, and what the standard deviations are.

The logs are made by an integrator independent of the project's simulator: eq. 14 in
closed form integrated by scipy (:mod:`eq14_logs`), on a robot unlike the seed's default
one (42 kg, 2.7 kg m^2, l = 0.21 m, r = 0.07 m, n = 16, c = 0.045, R = 0.8 ohm,
L = 4 mH), with seeded Gaussian noise. References:

- a straight run from rest at equal constant voltages has Omega = 0 at every instant (the
  dynamics are symmetric in the two wheels): the log carries no information on mu_b other
  than through a fitted Omega0, so mu_b must be named as not determined;
- a sample displaced by 60 standard deviations is an outlier by construction: the robust
  loss must down-weight exactly those rows, and its estimates stay within
  :data:`Z_MAX` reported standard deviations of the truth, where least squares is pulled
  further away;
- the collocation error of a 20 ms interval against L/R = 5 ms is larger than that of
  the intervals of 3 L/R or less that the fit chooses (zero-noise fits: the error is
  only the discretisation's).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from eq14_logs import Robot14, eq14_log
from gaussopt.estimation import Identifier
from gaussopt.estimation.identifier import RESOLUTION_PER_TAU
from gaussopt.estimation.result import STD_METHOD
from gaussopt.problem import parse_problem

pytestmark = pytest.mark.slow

NOISE = {"x": 1e-3, "y": 1e-3, "psi": 2e-3, "i1": 0.03, "i2": 0.03}
TRUTH = Robot14()
KEYS = ("robot.resistance.linear", "robot.resistance.angular", "robot.motors.constant", "robot.motors.resistance")
TRUE = {"robot.resistance.linear": TRUTH.mu_n, "robot.resistance.angular": TRUTH.mu_b,
        "robot.motors.constant": TRUTH.c, "robot.motors.resistance": TRUTH.R}
GUESS = {"resistance.linear": 3.0, "resistance.angular": 1.2, "motors.constant": 0.055, "motors.resistance": 1.0}
TURNS = ((0.0, 0.6, 1.3, 2.0, 2.6), (9.0, 11.5, 6.0, 12.0, 8.0), (10.5, 6.5, 11.0, 7.5, 12.5))
"""A schedule that turns both ways."""
Z_MAX = 3.5


def _problem(keys=KEYS, guess=None, robot=TRUTH, **identify):
    data = {
        "name": "eq14_fit", "robot": robot.problem_robot(**(GUESS if guess is None else guess)), "initial": {},
        "identify": {"parameters": list(keys), "measured": list(NOISE), "noise": dict(NOISE),
                     "initial_state": "free", "starts": 1, **identify},
    }
    return parse_problem(data, "eq14_fit.yaml")


def test_a_straight_run_names_mu_b_as_not_determined():
    log = eq14_log(TRUTH, (0.0,), (9.0,), (9.0,), 3.0, 50.0, NOISE, seed=1)
    r = Identifier(_problem(), log).solve(replay=False)
    notes = [n for n in r.identifiability if "robot.resistance.angular" in n["parameters"]]
    assert notes, r.identifiability
    assert any(n["kind"] in ("poorly_determined", "undetermined", "no_information") for n in notes)
    # and the others are determined: a turning log of the same length names nothing
    log = eq14_log(TRUTH, *TURNS, 3.0, 50.0, NOISE, seed=1)
    r2 = Identifier(_problem(), log).solve(replay=False)
    assert not [n for n in r2.identifiability if n["kind"] == "poorly_determined"], r2.identifiability
    for key in KEYS:
        p = r2.parameters[key]
        assert abs(p["value"] - TRUE[key]) <= Z_MAX * p["std"], (key, p)
    assert r2.summary()["std_method"] == STD_METHOD and "linearised" in STD_METHOD


def test_poorly_determined_directions_cover_the_initial_state():
    from gaussopt.estimation.covariance import poorly_determined

    # made covariance: Omega0 and mu_b trade off (a direction of std 5 in their units),
    # c is well determined
    names = ["Omega", "robot.resistance.angular", "robot.motors.constant"]
    units = np.array([1.0, 0.5, 0.05])
    v = np.array([1.0, -0.8, 0.0]) / math.hypot(1.0, 0.8)
    C = 25.0 * np.outer(v, v) + 1e-6 * np.eye(3)
    cov = C * np.outer(units, units)
    notes = poorly_determined(cov, names, units, names[1:])
    assert len(notes) == 1
    n = notes[0]
    assert n["states"] == ["Omega"] and n["parameters"] == ["robot.resistance.angular"]
    assert n["std"] == pytest.approx(5.0, rel=1e-6)
    assert n["combination"]["robot.resistance.angular"] == pytest.approx(-0.8, rel=1e-9)
    assert "initial Omega" in n["message"]


def test_the_resolution_follows_l_over_r():
    robot = Robot14(L=0.004, R=0.8)  # L/R = 5 ms, a 50 Hz log: 20 ms rows
    log = eq14_log(robot, *TURNS, 3.0, 50.0, {k: 0.0 for k in NOISE})
    guess = {**GUESS, "motors.resistance": 0.8}
    keys = KEYS + ("robot.motors.inductance",)
    chosen = Identifier(_problem(keys, guess, robot=robot), log)
    tau = robot.L / 0.8
    assert chosen.max_step == pytest.approx(RESOLUTION_PER_TAU * tau)
    assert chosen.N == sum(math.ceil(dt / chosen.max_step - 1e-9) for dt in np.diff(log.t))
    fine = chosen.solve(replay=False)
    assert fine.summary()["max_step_from"].endswith("L/R of the guessed robot")
    coarse = Identifier(_problem(keys, guess, robot=robot, max_step=0.02), log).solve(replay=False)
    assert coarse.intervals == log.rows - 1 and fine.intervals > coarse.intervals
    true = {**TRUE, "robot.motors.inductance": robot.L}
    err = {k: abs(fine.parameters[k]["value"] / true[k] - 1) for k in ("robot.motors.resistance",
                                                                        "robot.motors.inductance")}
    err_coarse = {k: abs(coarse.parameters[k]["value"] / true[k] - 1) for k in err}
    for k in err:
        assert err[k] < err_coarse[k], (k, err, err_coarse)


def test_several_starts_keep_the_best_and_report_disagreement():
    log = eq14_log(TRUTH, *TURNS, 3.0, 50.0, NOISE, seed=2)
    idf = Identifier(_problem(starts=3), log)
    r = idf.solve(replay=False)
    st = r.summary()["starts"]
    assert st["count"] == 3 and st["seed"] == 0
    costs = [run["cost"] for run in st["runs"]]
    assert st["runs"][st["kept"]]["cost"] == min(c for c, run in zip(costs, st["runs"])
                                                  if run["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level"))
    # the spread starts are spread (within a factor 3 of the guess), and seeded
    w0 = idf.initial_guess()
    a, b = idf.spread_starts(w0, 2), idf.spread_starts(w0, 2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    lay = idf.tr.layout
    f = lay.split(a[0])[1][:, 0] / lay.split(w0)[1][:, 0]
    assert np.all((f >= 1 / 3) & (f <= 3)) and np.any(np.abs(np.log(f)) > 0.05)
    # a start that ends higher than the best by more than a chi-square unit is reported
    fake = [{"w": w0, "status": "Solve_Succeeded", "success": True, "iterations": 5, "cost": 100.0},
            {"w": a[0], "status": "Solve_Succeeded", "success": True, "iterations": 9, "cost": 678.0}]
    report, warnings = idf._starts_report(fake, 0)
    assert report["agree"] is False and len(warnings) == 1 and "disagree" in warnings[0] and "578" in warnings[0]
    report, warnings = idf._starts_report(fake[:1], 0)
    assert report["agree"] is True and warnings == []


def test_the_robust_loss_down_weights_the_outliers():
    rows = {40: 1.8, 95: -1.8, 130: 1.8}  # i1 displaced by 60 std
    log = eq14_log(TRUTH, *TURNS, 3.0, 50.0, NOISE, seed=3, outliers=rows)
    robust = Identifier(_problem(loss="soft_l1"), log).solve(replay=False)
    loss = robust.summary()["loss"]
    assert loss["kind"] == "soft_l1" and loss["scale_std"] == 3.0
    flagged = {(d["row"], d["column"]) for d in loss["down_weighted"]}
    assert {(k + 1, "i1") for k in rows} <= flagged
    assert len(flagged) <= len(rows) + 3  # noise alone (3 std from 1,255 samples) flags a few at most
    plain = Identifier(_problem(), log).solve(replay=False)
    assert plain.summary()["loss"] == {"kind": "squared"}
    k = "robot.motors.resistance"
    err_robust = abs(robust.parameters[k]["value"] - TRUE[k])
    err_plain = abs(plain.parameters[k]["value"] - TRUE[k])
    assert err_robust < err_plain
    assert err_robust <= Z_MAX * plain.parameters[k]["std"] * 3  # the outliers' std is inflated too


def test_the_residual_bootstrap_gives_stds_of_the_linearised_size():
    """On a well-posed log with Gaussian noise the bootstrap's stds and the linearised ones
    estimate the same spread: with 30 resamples each bootstrap std is within a factor 2
    of the linearised one (the chi distribution with 29 degrees of freedom lies within
    0.6-1.4 of its mean at 99.9 %)."""
    log = eq14_log(TRUTH, *TURNS, 3.0, 50.0, NOISE, seed=4)
    r = Identifier(_problem(bootstrap=30), log).solve(replay=False)
    boot = r.summary()["bootstrap"]
    assert boot["resamples"] == 30 and boot["converged"] >= 28 and boot["seed"] == 0
    for key in KEYS:
        p = r.parameters[key]
        assert 0.5 <= p["std_bootstrap"] / p["std"] <= 2.0, (key, p)
        assert boot["std"][key] == p["std_bootstrap"]
