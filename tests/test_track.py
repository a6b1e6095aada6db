"""Closed-loop tracking (``gaussopt track``): the controllers against independent
references, and the behaviour asked of them.

- without disturbances, MPC and LQR reproduce the plan to within the plan's own replay
  deviation (the exact simulator against the collocation), and the open-loop "controller"
  is the open-loop run (to the same-quantity tolerance of two code paths);
- under disturbances (a bumps road and an off-centre payload drop) MPC and LQR each beat
  the open loop by the acceptance factor;
- the LQR's backward Riccati recursion converges to scipy's discrete algebraic Riccati
  solution on a stretch of constant speed, and the Jacobians it is built from match
  finite differences of the flow;
- the MPC's real-time iteration: its fast equality step is qrqp's QP solution when no
  bound is active, and its Gauss-Newton steps, iterated, converge to IPOPT's solution of
  the same NLP;
- a solve that fails keeps the last good plan, shifted; too many in a row stop the run.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import yaml

from gaussopt.control import Tracker
from gaussopt.control.closed_loop import Command, noise_rng
from gaussopt.control.mpc import MPC, MPCStep
from gaussopt.control.plan import reduced_state
from gaussopt.optimal.flow import build_flow
from gaussopt.problem import parse_problem
from gaussopt.problem.specs import nominal_problem

from helpers import assert_same_quantity

CIRCLE = {
    "name": "circle_rough",
    "robot": {
        "platform": {"mass": 60.0, "yaw_inertia": 4.0, "com_offset": 0.15, "wheelbase": 0.60},
        "wheels": {"half_track": 0.25, "radius": 0.08, "mass": 1.5, "spin_inertia": 0.005, "yaw_inertia": 0.0},
        "motors": {"gear_ratio": 20.0, "constant": 0.05, "resistance": 1.0, "inductance": 0.005},
        "resistance": {"linear": 5.0, "angular": 1.0},
        "rolling_friction": 0.001,
    },
    "initial": {"x": 0, "y": 0, "psi": 0, "V": 0, "Omega": 0, "i1": 0, "i2": 0},
    "target": {"kind": "circle", "radius": 1.0, "duration": 8.0, "ramp_up": 1.5, "ramp_down": 1.5},
    "optimize": {"intervals": 40, "final": {"V": 0.0, "Omega": 0.0}},
    "control": {"kind": "mpc", "period": 0.05, "horizon": 0.6, "intervals": 6},
    "simulation": {"dt": 0.001},
    "disturbances": {
        "road": {"suspension": {"stiffness": 2.0e5, "damping": 2.0e3}, "kind": "bumps",
                 "amplitude": {"mean": 0.01, "std": 0.003}, "spacing": {"mean": 0.8, "std": 0.3},
                 "width": 0.2, "length": 15.0},
        "payload": {"mass": 20.0, "time": 3.0, "position": [0.3, 0.12], "mode": "drop"},
    },
    "seed": 3,
}
"""A small track problem: one turn of a 1 m circle in 8 s over bumps, a 20 kg payload dropped
off-centre at t = 3 s (the tests' stand-in for the shipped track_rough, at a third of its
cost)."""

IMPROVEMENT_FACTOR = 4.0
"""The acceptance bar: closed-loop rms at least 4 times below the open loop's."""
RMS_BAR_M = 0.03
"""The acceptance bar of the MPC's rms tracking error [m]."""
DARE_REL_TOL = 1e-4
"""Gain of the backward recursion against the stationary DARE gain, relative. The recursion
runs 4 s (80 periods) back from the ramp-down; its closed loop contracts by 0.82 per period
(spectral radius), so the start's influence is below 1e-7, and A varies by ~1e-7 relative
along the stretch of constant speed: 1e-4 leaves room for both, a wrong Riccati step is O(1)."""
FD_REL_TOL = 1e-5
"""Flow Jacobian against central differences (step 1e-6 relative): the difference error is
O(h^2) ~ 1e-10 relative plus rounding ~ 1e-16 / 1e-6 = 1e-10; 1e-5 is far from a wrong
derivative (O(1))."""
QP_AGREE_TOL = 1e-8
"""The equality step against qrqp's solution of the same QP (scaled variables of order one):
two factorisations of one linear system agree to rounding times the condition number."""
NLP_AGREE_TOL = 1e-6
"""Iterated Gauss-Newton steps against IPOPT (tol 1e-10) in the knots, relative to the
voltage bound; no bound is active in the case (an active bound leaves IPOPT's barrier
solution off it by about mu / multiplier)."""


def circle(edit=None):
    data = yaml.safe_load(yaml.safe_dump(CIRCLE))
    if edit is not None:
        edit(data)
    return parse_problem(data, "circle_rough.yaml")


@pytest.fixture(scope="module")
def problem():
    return circle()


@pytest.fixture(scope="module")
def trackers(problem):
    """One tracker per controller, sharing the plan and the controller's model."""
    mpc = Tracker(problem)
    lqr = Tracker(problem, plan=mpc.plan, nominal=mpc.nominal, control=replace(problem.control, kind="lqr"))
    return {"mpc": mpc, "lqr": lqr}


# ---- without disturbances: the plan ----------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["mpc", "lqr"])
def test_without_disturbances_the_closed_loop_reproduces_the_plan(trackers, problem, kind):
    """On the nominal robot the closed loop stays within the plan's replay deviation of the
    plan's collocation trajectory: the controller corrects only what the exact simulator
    does differently from the collocation (exact stick and breakaway, RK4 at 1 ms)."""
    nominal = nominal_problem(problem)
    base = trackers[kind]
    tr = Tracker(nominal, plan=base.plan, nominal=base.nominal, control=base.control)
    res = tr.run()
    assert res.success and res.status == "completed"
    grid = trackers["mpc"].plan_result.grid
    replay = trackers["mpc"].plan_result.replay.max_position_deviation_m
    c = res.columns()
    dev = np.hypot(np.interp(grid["t"], c["t"], c["x"]) - grid["x"], np.interp(grid["t"], c["t"], c["y"]) - grid["y"])
    assert dev.max() <= replay, (dev.max(), replay)
    assert res.log.failures() == (0, 0)


@pytest.mark.slow
def test_the_open_loop_controller_is_the_open_loop_run(trackers, problem):
    """kind open_loop hands the plan's schedule back at every period: the closed-loop run is
    then the open-loop run of the same realisation, to the tolerance of one quantity from
    two code paths (the closed loop's chunks against one open-loop run)."""
    tr = Tracker(problem, plan=trackers["mpc"].plan, nominal=trackers["mpc"].nominal,
                 control=replace(problem.control, kind="open_loop"))
    res = tr.run()
    np.testing.assert_array_equal(res.closed_run.t, res.open_run.t)
    assert_same_quantity(res.closed_run.x, res.open_run.x, err_msg="x")
    assert_same_quantity(res.closed_run.U, res.open_run.U, err_msg="U")
    assert_same_quantity(res.closed.rms, res.open.rms, err_msg="rms")
    assert set(res.log.status) == {"open_loop"}


# ---- under disturbances ----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["mpc", "lqr"])
def test_under_disturbances_each_controller_beats_the_open_loop(trackers, kind):
    res = trackers[kind].run(keep=False)
    assert res.success and res.open_status == "completed"
    assert res.closed.rms * IMPROVEMENT_FACTOR <= res.open.rms, (res.closed.rms, res.open.rms)
    assert res.closed.max < res.open.max
    assert res.closed.rms <= RMS_BAR_M
    summary = res.summary()
    assert summary["rms_tracking_error_m"] == res.closed.rms
    assert summary["open_loop_rms_tracking_error_m"] == res.open.rms
    assert summary["deadline_misses"] == int(np.sum(np.array(res.log.solve_time_s) > res.control.period))
    assert len(res.log) == round(trackers[kind].duration / res.control.period)


@pytest.mark.slow
def test_the_voltages_are_ramped(trackers):
    """The command is continuous: no voltage jumps between simulator rows beyond what a
    ramp of the largest slope makes (a held voltage would jump at every period)."""
    res = trackers["mpc"].run()
    U = res.closed_run.U
    dU = np.abs(np.diff(U, axis=0)).max()
    # a ramp of 24 V over one 0.1 s interval moves 0.24 V per 1 ms step at most
    assert dU < 0.3, dU


@pytest.mark.slow
def test_state_noise_is_seeded_and_changes_the_run(trackers, problem):
    noisy = replace(problem.control, noise=(0.002, 0.002, 0.002, 0.01, 0.01, 0.1, 0.1))
    base = trackers["lqr"]
    tr = Tracker(problem, plan=base.plan, nominal=base.nominal, control=replace(noisy, kind="lqr"))
    a, b = tr.run(seed=5), tr.run(seed=5)
    c = tr.run(seed=6)
    assert np.array_equal(a.closed_run.x, b.closed_run.x)
    assert not np.array_equal(a.closed_run.x, c.closed_run.x)
    quiet = base.run(seed=5)
    assert not np.array_equal(a.closed_run.x, quiet.closed_run.x)
    # the noise has its own stream: the road (and the open loop) are the same
    assert np.array_equal(a.open_run.x, quiet.open_run.x)
    first = noise_rng(5).standard_normal(7)
    assert np.array_equal(first, noise_rng(5).standard_normal(7))


# ---- the LQR against independent references --------------------------------------------------


def line_problem(kind="lqr"):
    def edit(d):
        d["target"] = {"kind": "line", "length": 8.0, "duration": 12.0, "ramp_up": 1.5, "ramp_down": 1.5}
        del d["disturbances"]
        d["control"] = {"kind": kind, "period": 0.05}
    return circle(edit)


@pytest.mark.slow
def test_riccati_recursion_converges_to_the_dare_gain():
    """Along the line at constant speed the linearisation is stationary; the gain of the
    backward recursion there is the stationary one of scipy's DARE solver."""
    sla = pytest.importorskip("scipy.linalg")
    tr = Tracker(line_problem())
    L = tr.controller
    k = int(4.0 / L.P)
    A = np.zeros((9, 9))
    A[:7, :7], A[:7, 7:] = L.A[k], L.Ba[k]
    B = np.zeros((9, 2))
    B[:7], B[7:] = L.Bb[k], np.eye(2)
    wt, we = L.weights
    Q = np.diag([wt * L.P] * 2 + [0.0] * 5 + [we * L.P] * 2)
    R = we * L.P * np.eye(2)
    X = sla.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    assert np.abs(K - L.gains[k]).max() <= DARE_REL_TOL * np.abs(K).max()


@pytest.mark.slow
def test_flow_jacobian_matches_finite_differences(trackers):
    nominal = trackers["lqr"].nominal
    flow = build_flow(nominal.dyn, 4)
    z = np.array([0.3, -0.2, 0.7, 0.8, 0.4, 6.0, 3.0])
    U = np.array([[9.0, 9.5, 10.0, 10.5, 11.0], [7.0, 7.2, 7.4, 7.6, 7.8]])
    h, eps = 0.05, nominal.eps
    _, dz, dU = (np.array(a) for a in flow.jacobian(z, U, h, eps))
    for j in range(7):
        d = 1e-6 * max(1.0, abs(z[j]))
        zp, zm = z.copy(), z.copy()
        zp[j] += d
        zm[j] -= d
        fd = (np.array(flow.step(zp, U, h, eps)) - np.array(flow.step(zm, U, h, eps))).ravel() / (2 * d)
        assert np.allclose(fd, dz[:, j], rtol=FD_REL_TOL, atol=FD_REL_TOL * np.abs(dz).max())
    Uv = U.ravel(order="F")
    for j in range(Uv.size):
        up, um = Uv.copy(), Uv.copy()
        up[j] += 1e-6 * 10
        um[j] -= 1e-6 * 10
        fd = (np.array(flow.step(z, up.reshape(2, -1, order="F"), h, eps))
              - np.array(flow.step(z, um.reshape(2, -1, order="F"), h, eps))).ravel() / (2e-5)
        assert np.allclose(fd, dU[:, j], rtol=FD_REL_TOL, atol=FD_REL_TOL * np.abs(dU).max())


# ---- the MPC's real-time iteration -----------------------------------------------------------


def _mpc_case(tracker, t0=4.0, offset=(0.02, -0.01, 0.03)):
    mpc: MPC = tracker.controller
    mpc.reset()
    z = tracker.plan.state(np.array([t0]))[:, 0]
    z[:3] += np.array(offset)
    U = tracker.plan.voltages(np.array([t0]))[0]
    w0 = mpc.guess(t0)
    par = mpc.parameters(t0)
    lbx, ubx = mpc.bounds(z, U)
    return mpc, z, U, w0, par, lbx, ubx


@pytest.mark.slow
def test_equality_step_is_the_qp_solution(trackers):
    mpc, z, U, w0, par, lbx, ubx = _mpc_case(trackers["mpc"])
    fast, ok_fast, status = mpc.qp_step(w0, par, lbx, ubx)
    full, ok_full, _ = mpc.qp_step(w0, par, lbx, ubx, fast=False)
    assert ok_fast and ok_full and status == "equality step"
    assert np.abs(fast - full).max() <= QP_AGREE_TOL


@pytest.mark.slow
def test_gauss_newton_steps_converge_to_ipopt(trackers, problem):
    """The RTI's step is a Newton-type step on the MPC's NLP: iterated from the same guess
    it reaches the NLP's solution, which IPOPT finds independently."""
    mpc, z, U, w0, par, lbx, ubx = _mpc_case(trackers["mpc"], offset=(0.01, -0.005, 0.02))
    w = w0
    for _ in range(30):
        w_new, ok, _ = mpc.qp_step(w, par, lbx, ubx)
        assert ok
        done = np.abs(w_new - w).max() < 1e-10
        w = w_new
        if done:
            break
    tight = replace(mpc.settings, tolerance=1e-10)
    ipopt = MPC(mpc.nominal, mpc.plan, replace(mpc.control, solver="ipopt"), tight)
    step: MPCStep = ipopt.step(4.0, z, U)
    assert step.success
    _, _, Uk = mpc.unpack(w)
    assert np.abs(Uk - step.U).max() / mpc.settings.voltage_bound <= NLP_AGREE_TOL


# ---- failures --------------------------------------------------------------------------------


class FailingEvery:
    """An MPC whose solves fail at every ``n``-th period (by index), the others real."""

    def __init__(self, mpc: MPC, fail, limit=None):
        self.mpc, self.fail, self.k = mpc, fail, 0
        self.good: list[MPCStep] = []

    def reset(self):
        self.mpc.reset()
        self.k = 0

    def step(self, s, z, U):
        k = self.k
        self.k += 1
        if self.fail(k):
            return MPCStep(False, "Infeasible_Problem_Detected", 3, np.array([s]), np.full((2, 1), math.nan), 0.0)
        st = self.mpc.step(s, z, U)
        self.good.append(st)
        return st


@pytest.mark.slow
def test_a_failed_solve_keeps_the_last_good_plan(trackers, problem):
    tr = trackers["mpc"]
    wrapper = FailingEvery(tr.controller, lambda k: k % 3 == 2)
    tr.controller, real = wrapper, tr.controller
    try:
        res = tr.run()
    finally:
        tr.controller = real
    assert res.success and res.status == "completed"
    failed = [k for k, ok in enumerate(res.log.success) if not ok]
    assert failed and all(k % 3 == 2 for k in failed)
    assert all(res.log.status[k].startswith("failed: Infeasible") for k in failed)
    # over a failed period the voltages are the previous good solve's, shifted in time
    P, dt = res.control.period, res.dt
    last_good = {}
    g = 0
    for k, ok in enumerate(res.log.success):
        if ok:
            last_good[k] = wrapper.good[g]
            g += 1
        else:
            last_good[k] = last_good[k - 1]
    for k in failed[:5]:
        prev = last_good[k]
        rows = np.arange(round(k * P / dt), round((k + 1) * P / dt))
        t = res.closed_run.t[rows]
        want = np.column_stack([np.interp(t, prev.times, prev.U[0]), np.interp(t, prev.times, prev.U[1])])
        assert np.allclose(res.closed_run.U[rows], want, rtol=0, atol=1e-12)
    assert res.closed.rms * IMPROVEMENT_FACTOR <= res.open.rms


@pytest.mark.slow
def test_too_many_failures_in_a_row_stop_the_run(trackers):
    tr = trackers["mpc"]
    wrapper = FailingEvery(tr.controller, lambda k: k >= 20)
    tr.controller, real = wrapper, tr.controller
    try:
        res = tr.run()
    finally:
        tr.controller = real
    n = tr.control.max_failures
    assert not res.success and res.status == "failed"
    assert f"{n} MPC solves in a row failed" in res.message
    assert len(res.log) == 20 + n
    # the rows up to the stop are kept
    t_stop = (20 + n - 1) * tr.control.period
    assert res.closed_run.t[-1] == pytest.approx(t_stop, abs=1e-9)
    assert res.closed.rows == len(res.closed_run.t)


# ---- the command in force --------------------------------------------------------------------


def test_command_splice_trim_and_schedule():
    c = Command(np.array([0.0, 1.0, 2.0]), np.array([[0.0, 10.0, 10.0], [0.0, -4.0, 0.0]]))
    c.splice(1.5, np.array([1.5, 2.5]), np.array([[10.0, 0.0], [-2.0, 6.0]]))
    assert np.allclose(c.at(1.25), [10.0, -3.0]) and np.allclose(c.at(2.0), [5.0, 2.0])
    assert np.allclose(c.at(9.0), [0.0, 6.0])
    c.trim(1.2)
    assert c.times[0] == 1.0
    sched = c.schedule(1.2)
    assert sched.hold == "linear" and sched.times[0] == 0.0 and sched.times[1] == 1.2
    for t in (1.2, 1.4, 1.5, 1.9, 2.5, 3.0):
        assert np.allclose(sched.at(t), c.at(t), atol=1e-12)


def test_reduced_state_is_eq_4():
    """V is the speed of A along the heading (eq. 4), from the Cartesian velocities."""
    psi, V, Om = 0.6, 0.8, -0.3
    x = np.array([1.0, 2.0, psi, 0, 0, V * math.cos(psi), V * math.sin(psi), Om, 0, 0, 4.0, 5.0])
    assert np.allclose(reduced_state(x), [1.0, 2.0, psi, V, Om, 4.0, 5.0], atol=1e-15)


# ---- the no-skid row in the MPC; saving a run kept in memory --------------------------------


@pytest.mark.slow
def test_the_mpc_keeps_the_no_skid_bound():
    """With ``optimize.lateral_friction`` the MPC's NLP has the no-skid rows: IPOPT's
    solution keeps |F_lat| <= mu (N1 + N2) at the collocated points (the lateral force of
    the step QP's multipliers, evaluated on the solution by the model's own Function),
    where the same case without the rows exceeds it; a real-time iteration keeps the
    linearised rows (one step of an SQP: the nonlinear bound is met as the steps go on)."""
    mu = 0.12

    def edit(d):
        d["optimize"]["lateral_friction"] = mu
    tr = Tracker(circle(edit))
    rti = tr.controller
    assert rti.layout.n_path > 0
    limit = mu * sum(tr.nominal.robot.static_loads()[:2])
    t0 = 4.0
    z = tr.plan.state(np.array([t0]))[:, 0]
    z[3] *= 1.08  # faster than planned: more lateral force in the turn
    U0 = tr.plan.voltages(np.array([t0]))[0]

    def lateral(m: MPC, Zp, Uk) -> np.ndarray:
        idx = list(m.scheme.collocated)
        tau = m.scheme.tau
        Up = Uk[:, :-1, None] + tau[None, None, :] * (Uk[:, 1:] - Uk[:, :-1])[:, :, None]
        zc, uc = Zp[:, :, idx].reshape(7, -1), Up[:, :, idx].reshape(2, -1)
        return np.array(m.nominal.dyn.lateral.map(zc.shape[1])(zc, uc, m.nominal.eps)).ravel()

    peaks = {}
    for name, settings in (("with", tr.settings), ("without", replace(tr.settings, lateral_friction=None))):
        m = MPC(tr.nominal, tr.plan, replace(tr.control, solver="ipopt"), settings)
        step = m.step(t0, z, U0)
        assert step.success, step.status
        _, Zp, _, Uk = m.prev
        peaks[name] = float(np.abs(lateral(m, Zp, Uk)).max())
    assert peaks["without"] > limit * 1.01
    assert peaks["with"] <= limit * (1 + 1e-6)
    # one RTI step: the QP's lateral rows (linearised at the guess) are within the bound
    w0, par = rti.guess(t0), rti.parameters(t0)
    lbx, ubx = rti.bounds(z, U0)
    w, ok, status = rti.qp_step(w0, par, lbx, ubx)
    assert ok and status.startswith("qrqp")  # the bound is active: the whole QP
    g, J, _, _ = rti._pieces(w0, par)  # noqa: SLF001 - the QP's own rows
    rows = np.setdiff1d(np.arange(J.shape[0]), rti.tr.equality_rows())
    lin = np.array(g).ravel()[rows] + np.array(J @ (w - w0)).ravel()[rows]
    assert np.all(np.abs(lin) <= 1.0 + 1e-8)


@pytest.mark.slow
def test_a_run_kept_in_memory_saves_the_streamed_folder(trackers, tmp_path):
    tr = trackers["lqr"]
    streamed = tr.run(out=tmp_path / "streamed", plots=False)
    kept = tr.run()
    kept.save(tmp_path / "saved", plots=False)
    for name in ("trajectory.csv", "reactions.csv", "open_loop.csv"):
        assert (tmp_path / "saved" / name).read_bytes() == (tmp_path / "streamed" / name).read_bytes(), name
    with pytest.raises(ValueError, match="streamed"):
        streamed.save(tmp_path / "again")


class Recording:
    """A controller that records what it is asked and what it answers."""

    def __init__(self, inner):
        self.inner, self.calls = inner, []

    def reset(self):
        self.inner.reset()
        self.calls = []

    def step(self, s, z, U):
        st = self.inner.step(s, z, U)
        self.calls.append((s, np.array(z), st))
        return st


PREDICTION_TOL_M = 1e-5
"""The state predicted over the delay against the simulator's state then, on the nominal
robot: the controller's model (RK4 at 2.5 ms, smooth friction sign) against the exact
simulator over 20 ms differs by far less than the plan's 0.6 mm replay deviation over 8 s."""


@pytest.mark.slow
def test_voltages_computed_at_t_act_from_t_plus_delay(trackers, problem):
    """With a delay d the controller is asked at t + d, with the state predicted there; the
    rows in [t, t + d) follow the previous command, those from t + d the new one."""
    d = 0.02
    base = trackers["lqr"]
    tr = Tracker(nominal_problem(problem), plan=base.plan, nominal=base.nominal,
                 control=replace(base.control, delay=d))
    rec = Recording(tr.controller)
    tr.controller = rec
    res = tr.run()
    P, dt = tr.control.period, tr.dt
    t_rows, U_rows, X = res.closed_run.t, res.closed_run.U, res.closed_run.x
    for k, (s, z, st) in enumerate(rec.calls[:40]):
        assert s == pytest.approx(k * P + d, abs=1e-12)
        j = int(round(s / dt))  # the row at s: the predicted state against the simulator's
        assert np.hypot(*(z[:2] - X[j, :2])) <= PREDICTION_TOL_M
        new = (t_rows >= s - 1e-12) & (t_rows < s + P - 1e-12)
        want = np.column_stack([np.interp(t_rows[new], st.times, st.U[0]), np.interp(t_rows[new], st.times, st.U[1])])
        assert np.allclose(U_rows[new], want, rtol=0, atol=1e-12)
        if k:
            prev = rec.calls[k - 1][2]
            old = (t_rows >= k * P - 1e-12) & (t_rows < s - 1e-12)
            assert old.sum() == round(d / dt)
            want = np.column_stack([np.interp(t_rows[old], prev.times, prev.U[0]),
                                    np.interp(t_rows[old], prev.times, prev.U[1])])
            assert np.allclose(U_rows[old], want, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_the_nominal_trajectory_is_sampled_like_numpy_interp(trackers):
    """Plan.state finds a time's interval by arithmetic on the uniform grid (its cost must
    not grow with the plan's length); numpy's interp on the same grid is the reference."""
    plan = trackers["mpc"].plan
    t = np.random.default_rng(1).uniform(-1.0, plan.t[-1] + 1.0, 500)
    want = np.vstack([np.interp(t, plan.t, row) for row in plan.z])
    assert np.abs(plan.state(t) - want).max() <= 1e-12 * np.abs(plan.z).max()


RTI_AGAINST_IPOPT = 0.05
"""Closed-loop rms of the real-time iteration against IPOPT's converged MPC, relative, under
heavy state noise (bounds then active, the qrqp path taken about one period in three): one
Gauss-Newton step a period tracks as well as the converged solution (measured: 1 % apart);
a wrong QP step (as a stale warm start of qrqp once gave) is 3x off."""


@pytest.mark.slow
def test_under_heavy_noise_the_rti_tracks_like_converged_ipopt(trackers, problem):
    noise = (0.02, 0.02, 0.04, 0.08, 0.08, 0.8, 0.8)
    base = trackers["mpc"]
    rms = {}
    for solver in ("rti", "ipopt"):
        tr = Tracker(problem, plan=base.plan, nominal=base.nominal,
                     control=replace(problem.control, noise=noise, solver=solver))
        res = tr.run(seed=2, keep=False)
        assert res.success
        rms[solver] = res.closed.rms
    assert abs(rms["rti"] - rms["ipopt"]) <= RTI_AGAINST_IPOPT * rms["ipopt"], rms


def test_a_tracked_runs_reactions_are_the_kkt_solve_at_its_rows(trackers):
    """The closed loop's reactions (its rows' row vectors: the compiled loop's multipliers
    between the control instants, the event path's at its rows) against the KKT solve at
    every row: 1e-12 relative to the column, or to the weight for forces that are zero to
    rounding; and the ensemble's columns are the same numbers as reactions.csv's."""
    from gaussopt.simulation.reactions import ensemble_columns, reaction_columns

    res = trackers["lqr"].run()
    closed, sim = res.closed_run, res.simulator
    assert res.success and closed.quantities is not None and len(closed.t) == closed.rows_total
    mine = reaction_columns(sim, closed)
    ref = reaction_columns(sim, replace(closed, quantities=None))
    weight = float(sum(sim.robot.static_loads()))
    for k in ("F_lat", "F_trac1", "F_trac2", "R12_x", "R12_y", "N1", "N2", "M_fr1", "M_fr2", "Rw1_x", "Rw2_y"):
        scale = max(np.abs(ref[k]).max(), weight)
        assert np.abs(mine[k] - ref[k]).max() <= 1e-12 * scale, k
    for k in ("M12", "Mw1", "Mw2"):
        scale = max(np.abs(ref[k]).max(), weight * sim.robot.wheels.half_track)
        assert np.abs(mine[k] - ref[k]).max() <= 1e-12 * scale, k
    ens = ensemble_columns(sim, closed)
    for q in ("F_lat", "M12", "N1", "N2"):
        np.testing.assert_array_equal(ens[q], mine[q], err_msg=q)
