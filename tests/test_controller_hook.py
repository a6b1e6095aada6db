"""The simulator's closed-loop hook: a controller called every ``control_steps`` steps sets
the voltages from then on. Checked against open-loop runs of the same voltages."""

from __future__ import annotations

import numpy as np
import pytest

from gaussopt.problem import InitialState, VoltageSchedule, load_problem
from gaussopt.simulation.simulator import Simulator, make_simulator

from helpers import assert_same_quantity


@pytest.fixture(scope="module")
def seed_problem():
    return load_problem("seed_turn")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["seed_turn", "rough_road", "stick_breakaway"])
def test_a_controller_that_replays_the_schedule_changes_nothing(name):
    """Handing back the open-loop schedule at every control instant gives the open-loop
    run, to 1e-12 of each quantity's scale: the chunks then stop at the control instants,
    and a chunk boundary does not change the numbers beyond rounding (the step is the same
    Function either way)."""
    problem = load_problem(name)
    sim, change = make_simulator(problem)
    sched, T, dt = problem.voltages, problem.simulation.duration, problem.simulation.dt
    ref = sim.run(problem.initial, sched, T, dt, load_change=change)
    calls = []

    def controller(t, x, xr):
        calls.append(t)
        return sched

    got = sim.run(problem.initial, VoltageSchedule((0.0,), (0.0,), (0.0,)), T, dt,
                  load_change=change, controller=controller, control_steps=50)
    assert ref.success and got.success
    assert_same_quantity(got.x, ref.x, err_msg="x")
    assert_same_quantity(got.U, ref.U, err_msg="U")
    assert_same_quantity(got.energy, ref.energy, err_msg="energy")
    n = int(round(T / dt))
    assert calls == pytest.approx([k * dt for k in range(0, n, 50)], abs=1e-12)


def test_feedback_sees_the_state_and_sets_the_voltages(seed_problem):
    """A proportional speed controller, U = K (V_ref - V), computed from the state it is
    handed: the recorded voltages are the controller's, from each control instant on, and
    the speed settles where the loop's static balance puts it."""
    p = seed_problem
    sim = Simulator(p.robot)
    K, V_ref, steps, dt = 40.0, 0.5, 20, 1e-3
    seen = []

    def controller(t, x, xr):
        V = x[5] * np.cos(x[2]) + x[6] * np.sin(x[2])
        u = float(np.clip(K * (V_ref - V), -24.0, 24.0))
        seen.append((t, u))
        return VoltageSchedule((0.0,), (u,), (u,))  # held from t on (it is read from t on)

    res = sim.run(InitialState(), VoltageSchedule((0.0,), (0.0,), (0.0,)), 4.0, dt,
                  controller=controller, control_steps=steps)
    assert res.success
    for t, u in seen:
        k = int(round(t / dt))
        assert res.U[k, 0] == u and res.U[min(k + steps - 1, len(res.t) - 1), 0] == u
    V = res.columns()["V"]
    # the loop settles below V_ref: a proportional loop needs an error to hold the voltage
    assert 0.0 < V[-1] < V_ref
    assert np.std(V[-500:]) < 5e-3
