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


def _full_peaks(whole):
    """The peaks and the drift of every row of a run kept whole (the writer's formulas on
    its row vectors)."""
    from gaussopt.simulation.peaks import PeakTracker
    from gaussopt.simulation.result import constraint_drift

    tracker = PeakTracker()
    tracker.add_block(None, whole)
    return tracker, constraint_drift(whole.kind, whole)


@pytest.mark.parametrize("block_rows, every", [(1500, 7), (1000, 10), (8192, 3)])
def test_lean_loop_counts_every_row_and_keeps_the_rows_asked_for(block_rows, every):
    """With the lean loop (rows_every=K) the peaks and the constraint drift of every row are
    those of the run kept whole, bit for bit, and so are the states and the row vectors of
    every K-th row and of each block's last; a stop at 0 V makes the wheels stick (rows of
    the event path among the loop's)."""
    from gaussopt.simulation.reactions import residual_rows
    from gaussopt.simulation.peaks import PeakTracker
    from gaussopt.simulation.result import rows_at

    problem = load_problem(resolve_problem("seed_turn"))  # with rolling friction: events
    sched = VoltageSchedule((0.0, 1.0, 1.6, 2.2), (12.0, 0.0, 12.0, 9.0), (12.0, 0.0, 6.0, 12.0))
    sim = Simulator(problem.robot)
    whole = sim.run(problem.initial, sched, 3.2, 1e-3)
    assert len(whole.events) >= 2  # the wheels stuck and broke away
    blocks = []
    def keep(b):  # (a lean run's blocks are views, valid during the call)
        blocks.append(rows_at(b, np.arange(len(b.t))))

    last = sim.run(problem.initial, sched, 3.2, 1e-3, on_block=keep, block_rows=block_rows, rows_every=every)
    assert last.loop_peaks is not None
    tracker = PeakTracker()
    drift = 0.0
    for b in blocks:
        own = np.flatnonzero(~b.loop_rows)
        tracker.add_block(None, rows_at(b, own))
        if len(own):
            drift = max(drift, float(np.abs(residual_rows(b.kind, b.x[own], b.params[own])).max()))
    tracker.merge(last.loop_peaks)
    drift = max(drift, last.loop_drift)
    ref, ref_drift = _full_peaks(whole)
    assert tracker.summary() == ref.summary()
    assert drift == ref_drift
    q = np.concatenate([b.quantities for b in blocks])
    n = len(whole.t)
    asked = np.union1d(np.arange(0, n, every), np.cumsum([len(b.t) for b in blocks]) - 1)
    assert _same(q[asked], whole.quantities[asked])
    for k in ("t", "x", "xr", "U", "energy"):
        assert _same(np.concatenate([getattr(b, k) for b in blocks]), getattr(whole, k)), k
    others = np.setdiff1d(np.arange(n), asked)
    known = ~np.isnan(q[others]).all(axis=1)  # the rows of the event path have theirs
    assert _same(q[others][known], whole.quantities[others][known])


@pytest.mark.parametrize("name", ["load_jump", "moving_payload", "stop_reverse"])
def test_every_k_with_the_lean_loop_is_the_full_run_thinned(tmp_path, name):
    """``simulate --every 7`` (the lean loop) against ``--every 1`` on shipped flat problems
    with a load landing, a moving payload, and a stop and reversal (rows of the event path):
    the kept rows of both tables bit for bit, the peaks, the drift and the energy balance
    equal; and the reactions at the kept rows hold eq. 18 (an independent reference)."""
    import json

    from gaussopt.cli import main

    outs = {}
    for k in (1, 7):
        outs[k] = tmp_path / f"e{k}"
        assert main(["simulate", name, "--out", str(outs[k]), "--no-plots", "--quiet", "--every", str(k)]) == 0
    for table in ("trajectory", "reactions"):
        full = np.genfromtxt(outs[1] / f"{table}.csv", delimiter=",", names=True)
        thin = np.genfromtxt(outs[7] / f"{table}.csv", delimiter=",", names=True)
        keep = np.union1d(np.arange(0, len(full), 7), [len(full) - 1])
        assert full.dtype.names == thin.dtype.names and len(thin) == len(keep)
        for col in full.dtype.names:
            assert _same(thin[col], full[col][keep]), (table, col)
    rc = np.genfromtxt(outs[7] / "reactions.csv", delimiter=",", names=True)
    assert np.all(np.abs(rc["Z"] - rc["Z_eq18"]) <= 1e-9 * np.abs(rc["Z"]) + 1e-12)
    s1, s7 = (json.loads((outs[k] / "summary.json").read_text()) for k in (1, 7))
    for key in ("peaks", "max_constraint_residual", "energy_balance", "final_state"):
        assert s7[key] == s1[key], key


def test_short_loop_steps_as_the_chunk_does():
    """A stretch of at most SHORT steps (a run's end here, a control period in a closed
    loop) goes through the short loop: the same states and row vectors, bit for bit, as
    the same steps inside a whole chunk."""
    problem = load_problem(resolve_problem("seed_turn"))
    sim = Simulator(problem.robot)
    calls = []
    loop = sim._chunk
    run = loop.run
    loop.run = lambda *a: (calls.append(len(a[8])), run(*a))[1]
    try:
        short = sim.run(problem.initial, problem.voltages, 1.05, 1e-3)
    finally:
        del loop.run
    assert gs.SHORT in calls  # (the last 50 steps)
    whole = sim.run(problem.initial, problem.voltages, 1.5, 1e-3)
    n = len(short.t)
    for k in ("t", "x", "xr", "U", "energy", "quantities"):
        assert _same(getattr(short, k), getattr(whole, k)[:n]), k
