"""Tracked runs that judge themselves: the LQR under a binding voltage bound and slip, the
``judgement`` of ``summary.json``, ``status: diverged`` with exit code 4 (one run and an
ensemble), and a plan that cannot follow its target, checked against eq. 14 integrated by
scipy.

The cases are unlike the shipped problems: a figure eight at speed whose plan reaches a
20 V bound with a 40 kg drop, a figure eight on a floor of mu = 0.3, and a smaller robot
(35 kg, 12 cm wheels, 15:1 gears) on a lane change (``tests/problems/``).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

from gaussopt.cli.main import main
from gaussopt.control import lqr as lqr_module
from gaussopt.control.closed_loop import ControlLog, ErrorStats, Tracker
from gaussopt.control.judgement import (
    DIVERGED_ERROR_M,
    OPEN_LOOP_MARGIN_M,
    PLAN_MISS_TOLERANCE_M,
    at_bound_rows,
    judge,
    plan_miss,
    qp_failures,
)
from gaussopt.control.plan import Plan
from gaussopt.problem import load_problem
from gaussopt.problem.specs import ControlSpec, VoltageSchedule

from helpers import stderr_lines

PROBLEMS = Path(__file__).parent / "problems"


def fake_result(closed_rms, open_rms, closed_final, kind="lqr", status="completed", statuses=("lqr",) * 4,
                success=(True,) * 4, times=(1e-3,) * 4, plan_miss_m=0.0):
    """A TrackResult's fields that :func:`judge` reads, with errors of one row each set to
    give the rms and final error asked for."""
    closed, opened = ErrorStats(), ErrorStats()
    closed.add(np.array([0.0]), np.array([closed_rms]))
    closed.final = closed_final
    opened.add(np.array([0.0]), np.array([open_rms]))
    log = ControlLog()
    for k, (s, ok, st) in enumerate(zip(statuses, success, times)):
        log.add(0.05 * k, np.zeros(2), st, 1, s, ok)
    return SimpleNamespace(closed=closed, open=opened, log=log, control=ControlSpec(kind=kind), controller=kind,
                           status=status, open_status="completed", plan_miss_m=plan_miss_m)


# ---- the judgement's rules -------------------------------------------------------------------


def test_diverged_when_the_final_error_passes_the_threshold():
    assert not judge(fake_result(0.1, 0.5, 0.999 * DIVERGED_ERROR_M)).diverged
    v = judge(fake_result(0.1, 0.5, 1.001 * DIVERGED_ERROR_M))
    assert v.diverged and "at the end" in v.message
    assert v.as_dict()["verdict"] == "diverged"


def test_diverged_when_worse_than_open_loop_by_the_margin():
    ok = judge(fake_result(0.2 + 0.99 * OPEN_LOOP_MARGIN_M, 0.2, 0.0))
    assert not ok.diverged and any("worse than the open loop" in w for w in ok.warnings)
    bad = judge(fake_result(0.2 + 1.01 * OPEN_LOOP_MARGIN_M, 0.2, 0.0))
    assert bad.diverged and "open loop" in bad.message
    assert bad.figures["rms_vs_open_loop"] == pytest.approx((0.2 + 1.01 * OPEN_LOOP_MARGIN_M) / 0.2, rel=1e-12)


def test_open_loop_and_unfinished_runs_are_judged_but_never_diverge():
    assert not judge(fake_result(5.0, 0.1, 9.0, kind="open_loop")).diverged
    assert not judge(fake_result(5.0, 0.1, 9.0, status="interrupted")).diverged
    assert judge(fake_result(5.0, 0.1, 9.0, status="diverged")).diverged  # the summary of a diverged run


def test_qp_failures_and_deadline_misses_are_counted():
    statuses = ("equality step", "failed: qrqp: Failed to calculate search direction", "qrqp: SUCCESS",
                "failed: Maximum_Iterations_Exceeded")
    v = judge(fake_result(0.1, 0.5, 0.0, kind="mpc", statuses=statuses, success=(True, False, True, False),
                          times=(0.01, 0.07, 0.02, 0.06)))
    assert v.figures["qp_failures"] == 1 == qp_failures(list(statuses), [True, False, True, False])
    dm = v.figures["deadline_misses"]
    assert dm["count"] == 2 and dm["max_s"] == 0.07 and dm["periods"] == 4 and dm["period_s"] == 0.05
    assert dm["p95_s"] == pytest.approx(np.percentile([0.01, 0.07, 0.02, 0.06], 95), rel=1e-12)
    assert any("QPs failed" in w for w in v.warnings) and any("longer than the period" in w for w in v.warnings)
    assert not v.diverged


def test_at_bound_rows_counts_either_motor():
    U1 = np.array([0.0, 20.0, -20.0, 19.9, 5.0])
    U2 = np.array([0.0, 0.0, 3.0, 1.0, -20.0])
    assert at_bound_rows(U1, U2, 20.0) == 3


def test_plan_miss_is_the_largest_offset_over_the_plan():
    """A plan whose nominal trajectory is the target shifted by a known, time-varying
    offset (beyond T it is not counted)."""
    problem = load_problem(PROBLEMS / "lane_small.yaml")
    T = problem.target.duration
    t = np.linspace(0.0, T + 1.0, 601)
    sched = VoltageSchedule((0.0,), (0.0,), (0.0,))
    plan = Plan(schedule=sched, duration=T, z0=np.zeros(7), t=t, z=np.zeros((7, t.size)), target=problem.target)
    ref = plan.reference(t)
    off = 0.03 * np.sin(t) + 0.5 * (t > T + 1e-9)  # the large part lies past T
    plan.z[0], plan.z[1] = ref[:, 0], ref[:, 1] + off
    assert plan_miss(plan) == pytest.approx(np.max(np.abs(off[t <= T])), rel=1e-12)


# ---- the LQR under a binding bound and slip --------------------------------------------------


def lqr_pair(monkeypatch, name):
    """The LQR run of a problem with the error radius, then without it (the clipping alone)."""
    tracker = Tracker(load_problem(PROBLEMS / name))
    assert tracker.control.kind == "lqr"
    bounded = tracker.run(keep=False)
    monkeypatch.setattr(lqr_module, "ERROR_RADIUS", math.inf)
    clipped = tracker.run(keep=False)
    return bounded, clipped


@pytest.mark.slow
def test_lqr_at_a_binding_bound_with_a_drop(monkeypatch):
    """Figure eight at speed, 20 V bound, 40 kg dropped at 3 s: the clipped LQR alone loses
    the heading and ends metres off (diverged); with the error radius it tracks to a tenth
    of the open loop's error and ends within 5 cm."""
    bounded, clipped = lqr_pair(monkeypatch, "eight_bound_drop.yaml")
    assert clipped.status == "diverged" and not clipped.success
    assert clipped.closed.final > DIVERGED_ERROR_M and "at the end" in clipped.message
    assert bounded.status == "completed" and bounded.success, bounded.message
    j = judge(bounded).figures
    assert j["rms_vs_open_loop"] < 0.1 and bounded.closed.final < 0.05
    assert 0.3 < j["time_at_voltage_bound"] < 0.9  # the bound binds
    assert j["qp_failures"] == 0 and not j["plan_misses_target"]


@pytest.mark.slow
def test_lqr_on_a_slippery_floor(monkeypatch):
    """mu = 0.3: the clipped LQR alone diverges (rms several times the open loop's); with
    the radius it is well below the open loop."""
    bounded, clipped = lqr_pair(monkeypatch, "eight_slip.yaml")
    assert clipped.status == "diverged" and clipped.closed.rms > 2.0 * clipped.open.rms
    assert bounded.status == "completed", bounded.message
    assert bounded.closed.rms < 0.25 * bounded.open.rms and bounded.closed.final < DIVERGED_ERROR_M


# ---- the command: exit 4, summary and ensemble --------------------------------------------------


def noisy_lane(tmp_path) -> Path:
    """lane_small with a state noise of 10 cm and 0.2 rad: the LQR then does far worse
    than the plan's own voltages, which meet no disturbance."""
    data = yaml.safe_load((PROBLEMS / "lane_small.yaml").read_text())
    data["control"]["noise"] = {"x": 0.1, "y": 0.1, "psi": 0.2}
    path = tmp_path / "lane_noisy.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.slow
def test_track_diverged_exit_4(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["track", str(noisy_lane(tmp_path)), "--out", str(out), "--no-plots"]) == 4
    cap = capsys.readouterr()
    err = stderr_lines(cap.err)
    assert sum("diverged" in line for line in err) == 1 and all(line.startswith("gaussopt:") for line in err)
    assert "judged diverged" in cap.out
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "diverged" and s["success"] is False and s["complete"] is True  # every row is there
    j = s["judgement"]
    assert j["verdict"] == "diverged" and j["rms_vs_open_loop"] > 10.0
    assert s["rms_tracking_error_m"] > s["open_loop_rms_tracking_error_m"] + OPEN_LOOP_MARGIN_M
    assert j["thresholds"] == {"diverged_error_m": DIVERGED_ERROR_M, "open_loop_margin_m": OPEN_LOOP_MARGIN_M,
                               "plan_miss_tolerance_m": PLAN_MISS_TOLERANCE_M}
    assert (out / "trajectory.csv").exists() and (out / "control.csv").exists()


@pytest.mark.slow
def test_track_ensemble_counts_diverged_runs(tmp_path, capsys):
    out = tmp_path / "ens"
    code = main(["track", str(noisy_lane(tmp_path)), "--runs", "2", "--workers", "1", "--out", str(out),
                 "--no-plots", "--quiet"])
    assert code == 4
    e = json.loads((out / "ensemble.json").read_text())
    assert e["diverged"] == 2 and e["failed"] == 2
    assert all(r["status"] == "diverged" for r in e["failed_runs"])
    # the diverged runs' errors are in the distributions: they ran to their end
    rms = [float(row.split(",")[4]) for row in (out / "runs.csv").read_text().splitlines()[1:]]
    assert e["distributions"]["rms_m"]["max"] == pytest.approx(max(rms), rel=1e-12)
    assert "diverged" in capsys.readouterr().err


# ---- a plan that cannot follow its target, against eq. 14 ----------------------------------------


def eq14_rhs(rb):
    """Eq. 14 in closed form (rolling friction 0) of a robot, on z = (x, y, psi, V, Omega,
    i1, i2), given U(t): m V' = n c / r (i1 + i2) - mu_n V + m1 a Omega^2,
    J Omega' = n c l / r (i1 - i2) - mu_b Omega - m1 a V Omega, L i_k' = U_k - R i_k - n c w_k
    with w_1,2 = (V +- l Omega) / r."""
    pl, w, mo = rb.platform, rb.wheels, rb.motors
    m1, a, l, r = pl.mass, pl.com_offset, w.half_track, w.radius
    m = m1 + 2 * (w.spin_inertia + w.mass * r**2) / r**2
    J = pl.yaw_inertia + m1 * a**2 + 2 * (w.spin_inertia + w.mass * r**2) * l**2 / r**2 + 2 * w.yaw_inertia
    n, c, R, L = mo.gear_ratio, mo.constant, mo.resistance, mo.inductance
    mu_n, mu_b = rb.resistance_linear, rb.resistance_angular

    def rhs(t, z, U):
        _, _, psi, V, Om, i1, i2 = z
        U1, U2 = U(t)
        return [V * math.cos(psi), V * math.sin(psi), Om,
                (n * c / r * (i1 + i2) - mu_n * V + m1 * a * Om**2) / m,
                (n * c * l / r * (i1 - i2) - mu_b * Om - m1 * a * V * Om) / J,
                (U1 - R * i1 - n * c * (V + l * Om) / r) / L,
                (U2 - R * i2 - n * c * (V - l * Om) / r) / L]
    return rhs


def eq14_replay(rb, sched: VoltageSchedule, t_end: float, t: np.ndarray) -> np.ndarray:
    """z (7, len(t)) under a linear-hold schedule, integrated knot interval by knot interval."""
    knots = np.asarray(sched.times)
    U = np.vstack([sched.U1, sched.U2])
    edges = [*knots[knots < t_end], t_end]
    rhs, z0, Z = eq14_rhs(rb), np.zeros(7), np.full((7, t.size), np.nan)
    for k in range(len(edges) - 1):
        t0, t1 = edges[k], edges[k + 1]
        sol = solve_ivp(rhs, (t0, t1), z0, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True,
                        args=(lambda s: (np.interp(s, knots, U[0]), np.interp(s, knots, U[1])),))
        assert sol.success, sol.message
        sel = (t >= t0) & (t <= t1)
        Z[:, sel] = sol.sol(t[sel])
        z0 = sol.y[:, -1]
    return Z


@pytest.mark.slow
def test_a_plan_that_misses_its_target_says_so(tmp_path, capsys):
    """The small robot asked to change lane by 0.8 m in 2 s under an 8 V bound: the plan
    cannot follow. ``track`` warns before the loop (one line), the summary says
    ``plan_misses_target``, and its miss is the one eq. 14 under the plan's voltages gives
    (scipy, not the project's model) to 5 mm. Not an exit code of its own: the run completes."""
    data = yaml.safe_load((PROBLEMS / "lane_small.yaml").read_text())
    data["target"].update(duration=2.0, ramp_up=0.5, ramp_down=0.5)
    data["optimize"]["voltage_bound"] = 8.0
    path = tmp_path / "lane_fast.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    assert main(["track", str(path), "--controller", "open_loop", "--out", str(out), "--no-plots"]) == 0
    err = stderr_lines(capsys.readouterr().err)
    assert len(err) == 1 and "plan misses its target" in err[0] and err[0].startswith("gaussopt: warning:")
    s = json.loads((out / "summary.json").read_text())
    j = s["judgement"]
    assert j["plan_misses_target"] is True and j["plan_miss_m"] > 10 * PLAN_MISS_TOLERANCE_M
    assert s["status"] == "completed"
    problem = load_problem(path)
    tracker = Tracker(problem, control=replace(problem.control, kind="open_loop"))
    plan = tracker.plan
    t = plan.t[plan.t <= plan.duration]
    Z = eq14_replay(problem.robot, plan.schedule, plan.duration, t)
    ref = plan.reference(t)
    miss = float(np.max(np.hypot(Z[0] - ref[:, 0], Z[1] - ref[:, 1])))
    assert j["plan_miss_m"] == pytest.approx(miss, abs=5e-3)


@pytest.mark.slow
def test_a_plan_that_follows_is_judged_ok(tmp_path):
    """The small robot's lane change in 5 s: the plan follows (to 5 mm of eq. 14's replay
    as well), the LQR tracks it, and nothing is flagged but machine load."""
    problem = load_problem(PROBLEMS / "lane_small.yaml")
    tracker = Tracker(problem)
    res = tracker.run(keep=False)
    v = judge(res)
    assert res.status == "completed" and not v.diverged
    assert not v.figures["plan_misses_target"] and v.figures["time_at_voltage_bound"] == 0.0
    plan = tracker.plan
    t = plan.t[plan.t <= plan.duration]
    Z = eq14_replay(problem.robot, plan.schedule, plan.duration, t)
    ref = plan.reference(t)
    assert float(np.max(np.hypot(Z[0] - ref[:, 0], Z[1] - ref[:, 1]))) < PLAN_MISS_TOLERANCE_M
    assert abs(v.figures["rms_vs_open_loop"] - 1.0) < 0.5


@pytest.mark.slow
def test_lqr_error_radius_scales_the_position_error_only_beyond_it(monkeypatch):
    """Within the radius the LQR's command is the law's own, to the bit; beyond it, it is
    the command of the same error scaled to the radius (an identity of the law)."""
    tracker = Tracker(load_problem(PROBLEMS / "lane_small.yaml"))
    lqr = tracker.controller
    s = 2.0 + tracker.control.delay
    z_nom = tracker.plan.state(np.array([s]))[:, 0]
    U_now = tracker.plan.voltages(np.array([s]))[0] + np.array([0.3, -0.2])
    direction = np.array([0.6, -0.8])
    near = z_nom.copy()
    near[0:2] += 0.9 * lqr_module.ERROR_RADIUS * direction
    near[2] += 0.05
    far = near.copy()
    far[0:2] = z_nom[0:2] + 7.0 * direction
    scaled = far.copy()
    scaled[0:2] = z_nom[0:2] + lqr_module.ERROR_RADIUS * direction
    a_near, a_far, a_scaled = (lqr.step(s, z, U_now).U for z in (near, far, scaled))
    np.testing.assert_allclose(a_far, a_scaled, rtol=1e-12, atol=1e-12)
    monkeypatch.setattr(lqr_module, "ERROR_RADIUS", math.inf)
    assert np.array_equal(lqr.step(s, near, U_now).U, a_near)
    assert not np.allclose(lqr.step(s, far, U_now).U, a_far)


@pytest.mark.slow
def test_mpc_on_ice_is_diverged_though_better_than_open_loop():
    """The figure eight on mu = 0.1 with the MPC: below the open loop's rms, but the robot
    ends metres off the target, so the run is diverged (the final-error rule), with the
    figures that say why."""
    data = load_problem(PROBLEMS / "eight_slip.yaml")
    problem = replace(data, robot=replace(data.robot, slip_friction=0.1))
    res = Tracker(problem, control=replace(problem.control, kind="mpc")).run(keep=False)
    v = judge(res)
    assert res.status == "diverged" and not res.success and res.complete
    assert res.closed.rms < res.open.rms and res.closed.final > DIVERGED_ERROR_M
    assert v.reasons == [r for r in v.reasons if "at the end" in r] and len(v.reasons) == 1
    assert v.figures["time_at_voltage_bound"] > 0.5
    assert v.figures["qp_failures"] == sum(1 for s in res.log.status if s.startswith("failed: qrqp"))
