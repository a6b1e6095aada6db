"""The simulator's compiled fast path: its loop body, its specialisation to the robot's
parameters, its voltages, and rows written straight into the result (also in blocks)."""

from __future__ import annotations

import importlib
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaussopt.model.graph import ROAD_WINDOW
from gaussopt.model.loop import LOOP_WINDOW, loop_step, parameter_tests
from gaussopt.problem.robot import PARAM_NAMES, default_robot
from gaussopt.problem import InitialState, VoltageSchedule, load_problem, resolve_problem
from gaussopt.problem.specs import BumpsSpec
from gaussopt.simulation.disturbances import TableRoad, bumps_road
from gaussopt.model.cache import get_model
from gaussopt.simulation.simulator import Simulator

gs = importlib.import_module("gaussopt.simulation.steploop")


def _same(a, b) -> bool:
    """Equal doubles (a zero's sign aside)."""
    a, b = np.asarray(a, dtype=float) + 0.0, np.asarray(b, dtype=float) + 0.0
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


def _robots():
    base = default_robot().vector()
    idx = PARAM_NAMES.index
    out = {"default": base}
    massless = base.copy()
    massless[idx("mk")] = massless[idx("Jy")] = 0.0  # wheels without mass and spin inertia
    out["massless wheels"] = massless
    translation = base.copy()
    translation[idx("mk")] = 0.0  # wheels without translational mass
    out["massless wheel centres"] = translation
    payload = base.copy()
    payload[idx("mp")], payload[idx("Jp")] = 20.0, 0.4
    out["payload"] = payload
    return out


def _roads():
    """A flat road, a sampled road (bumps every 0.3 m, sampled every 5 mm) and a table."""
    bumps = BumpsSpec(0.01, 0.003, 0.3, 0.1, 0.05, length=20.0, start=0.0)
    table = TableRoad([-0.2, -0.05, 0.0, 0.01, 0.3, 0.31], [0.0, 0.002, -0.001, 0.004, 0.0, 0.01])
    return {"flat": None, "sampled": bumps_road(bumps, np.random.default_rng(4)), "table": table}


@pytest.mark.slow
@pytest.mark.parametrize("road,payload", [("flat", False), ("sampled", False), ("table", False), ("flat", True),
                                          ("sampled", True)])
def test_loop_step_is_step_rolling_with_energies_carried(road, payload):
    """loop_step (general and specialised to a robot's tests) gives step_rolling's numbers:
    x_next, xr_next and E + dE, for robots with and without massless coordinates; on a road,
    with the loop's window (LOOP_WINDOW pieces) against the model's (ROAD_WINDOW pieces) around
    the same distance."""
    rd = _roads()[road]
    m = get_model(2, payload) if rd is None else get_model(ROAD_WINDOW, payload, rd.uniform)
    general = loop_step(m)
    rng = np.random.default_rng(3)
    for name, p in _robots().items():
        special = loop_step(m, p)
        for _ in range(10):
            x = rng.normal(size=12)
            xr = rng.normal(size=3) * 0.01
            E = rng.normal(size=6)
            U, dU = 12 * rng.normal(size=2), rng.normal(size=2)
            rp3 = rng.normal(size=18) * 0.1 if payload else np.zeros(18)
            s = np.sign(rng.normal(size=2))
            h = 1e-3
            if rd is None:
                table, window = (np.array([-1e9, 1e9]), rng.uniform(-0.02, 0.02, 2)), []
            else:
                w, wl = rd.window(xr[2], ROAD_WINDOW), rd.window(xr[2], LOOP_WINDOW, 0.875)
                table, window = (w.grid, w.pieces), [wl.grid, wl.pieces]
            ref = m.step_rolling(x, xr, U, p, *table, np.zeros(2), s, np.zeros(3), np.ones(3), h, dU, rp3)
            want = [np.array(ref[0]), np.array(ref[1]), E[:, None] + np.array(ref[2])]
            c = np.concatenate([p, *(table if rd is None else ()), s, [h]])
            args = [x, xr, E, U, dU] + ([rp3] if payload else []) + [c] + window
            for f in (general, special):
                got = [np.array(v) for v in f(*args)]
                assert all(_same(g, w) for g, w in zip(got, want)), name


def test_parameter_tests_tell_massless_coordinates_apart():
    m = get_model(2, False)
    tests = parameter_tests(m)
    keys = {name: tuple(np.array(tests(p)).ravel()) for name, p in _robots().items() if name != "payload"}
    assert keys["default"] != keys["massless wheels"]
    assert set(np.concatenate([np.array(k) for k in keys.values()])) <= {0.0, 1.0}
    # a massless coordinate without applied force (a wheel's translation) decides no branch:
    # Z's Hessian is diag(m) whatever m
    assert keys["massless wheel centres"] == keys["default"]


@pytest.mark.slow
def test_simulator_runs_each_robot_on_its_own_specialisation():
    """A robot with massless wheels gets a loop of its own, and the run equals the same run
    with the general (unspecialised) loop."""
    problem = load_problem(resolve_problem("seed_turn"))
    robot = replace(problem.robot, rolling_friction=0.0)
    massless = replace(robot, wheels=replace(robot.wheels, mass=0.0, spin_inertia=0.0))
    a, b = Simulator(robot), Simulator(massless, model=None)
    assert a._chunk is not b._chunk
    res = b.run(InitialState(V=0.2), problem.voltages, 1.5, 1e-3)
    from gaussopt.model.compiled import compiled

    fn = loop_step(b.model).mapaccum("step_chunk", gs.CHUNK, [0, 1, 2], [0, 1, 2])  # (row: mapped)
    b._chunk = gs.StepLoop(compiled([fn], "test_general_step")[fn.name()], False)  # not fixed
    ref = b.run(InitialState(V=0.2), problem.voltages, 1.5, 1e-3)
    assert res.success and ref.success
    for k in ("t", "x", "xr", "U", "energy", "params"):
        assert _same(getattr(res, k), getattr(ref, k)), k


@settings(max_examples=40, deadline=None)
@given(
    knots=st.lists(st.floats(0.0005, 3.0), min_size=0, max_size=5, unique=True),
    linear=st.booleans(),
    on_steps=st.booleans(),
    k=st.integers(0, 2500),
)
def test_chunk_voltages_equal_the_schedule(knots, linear, on_steps, k):
    """The voltages and slopes the loop is fed equal VoltageSchedule.at/slope at the steps'
    starts (and at the chunk's end), with knots on step boundaries or inside steps."""
    dt = 1e-3
    times = sorted({0.0, *[round(t, 3) if on_steps else t for t in knots]})
    rng = np.random.default_rng(len(times) + k)
    sched = VoltageSchedule(tuple(times), tuple(rng.uniform(-12, 12, len(times))),
                            tuple(rng.uniform(-12, 12, len(times))), "linear" if linear else "zero_order")
    loop = gs.compiled_chunk(get_model(2, False), default_robot().vector())
    tol = 1e-9 * dt
    nudge = 0.0 if linear else tol
    tj = loop.voltages(sched, k, dt, nudge, tol)
    assert _same(tj, (k + np.arange(gs.CHUNK + 1)) * dt)
    for j in range(0, gs.CHUNK + 1, 97):
        assert _same(loop.U[j], sched.at(tj[j] + nudge))
        if j < gs.CHUNK:
            assert _same(loop.dU[j], sched.slope(tj[j] + tol))
    assert _same(loop.U[-1], sched.at(tj[-1] + nudge))


@pytest.mark.parametrize("block_rows", [300, 1024, 1500, 5000])
def test_streamed_blocks_are_the_rows_of_the_whole_run(block_rows):
    """Blocks smaller and larger than a chunk, concatenated, are the rows of the same run
    kept whole (the loop writes past a block's end and the overflow starts the next)."""
    problem = load_problem(resolve_problem("seed_turn"))  # with rolling friction: events
    sim = Simulator(problem.robot)
    whole = sim.run(problem.initial, problem.voltages, 3.2, 1e-3)
    blocks = []
    last = sim.run(problem.initial, problem.voltages, 3.2, 1e-3, on_block=blocks.append, block_rows=block_rows)
    assert last.rows_total == len(whole.t) == sum(len(b.t) for b in blocks)
    assert [b.rows_total for b in blocks] == list(np.cumsum([len(b.t) for b in blocks]))
    assert max(len(b.t) for b in blocks) <= block_rows
    for k in ("t", "x", "xr", "U", "energy", "params", "sign", "stuck"):
        assert _same(np.concatenate([getattr(b, k) for b in blocks]), getattr(whole, k)), k
    assert [(e.t, e.kind) for e in last.events] == [(e.t, e.kind) for e in whole.events]


@pytest.mark.parametrize("delta", [0.0, 1e-3])
def test_progress_is_reported_on_the_fast_path_too(delta):
    """A run on the compiled loop reports its progress as it goes, ending at 1."""
    robot = replace(default_robot(), rolling_friction=delta)
    seen = []
    sched = VoltageSchedule((0.0, 2.0), (12.0, 12.0), (12.0, 6.0))
    res = Simulator(robot).run(InitialState(), sched, 5.0, 1e-3, progress=seen.append)
    assert res.success
    assert len(seen) >= 5 and seen[-1] == 1.0 and np.all(np.diff(seen) > 0)
