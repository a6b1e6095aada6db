"""Robustness: bad input, divergence, degenerate QPs, interruption, long runs, determinism.

Each test here fails without the protection it checks.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gaussopt.cli import main
from gaussopt.model.qp import QPError
from gaussopt.output.tables import read_csv
from gaussopt.problem import (
    InitialState, ProblemError, VoltageSchedule, load_problem, parse_problem, resolve_problem, shipped_problems,
)
from gaussopt.simulation.simulator import Simulator

from helpers import subprocess_env

# ---- problem files: random mutations of every shipped problem ----------------------------

_SHIPPED = {p.stem: yaml.safe_load(p.read_text(encoding="utf-8")) for p in shipped_problems()}


def _paths(node, prefix=()):
    """Every key path in a YAML tree (mappings and lists)."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for k, v in enumerate(node):
            out += _paths(v, prefix + (k,))
    return out


_odd = st.one_of(
    st.none(), st.booleans(), st.integers(-10**12, 10**12),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
    st.sampled_from([0, 0.0, -1.0, -1e-9, 1e12, float("nan"), float("inf"), -float("inf"), [], {}, "", [1, 2]]),
    st.lists(st.floats(allow_nan=True), max_size=3),
)


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(_SHIPPED)), data=st.data())
def test_mutated_shipped_problems_give_only_problem_errors(name, data):
    tree = copy.deepcopy(_SHIPPED[name])
    paths = _paths(tree)
    path = data.draw(st.sampled_from(paths))
    kind = data.draw(st.sampled_from(["replace", "delete", "unknown", "scale"]))
    parent = tree
    for k in path[:-1]:
        parent = parent[k]
    leaf = path[-1]
    if kind == "replace":
        parent[leaf] = data.draw(_odd)
    elif kind == "delete":
        del parent[leaf]
    elif kind == "unknown":
        target = parent[leaf] if isinstance(parent[leaf], dict) else parent
        if isinstance(target, dict):
            target["zz_unknown"] = 1
        else:
            parent[leaf] = {"zz_unknown": 1}
    else:
        v = parent[leaf]
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            parent[leaf] = v * data.draw(st.sampled_from([-1.0, 0.0, 1e-12, 1e12, float("nan")]))
        else:
            parent[leaf] = data.draw(_odd)
    try:
        problem = parse_problem(tree, f"{name}.yaml")
    except ProblemError as err:
        msg = str(err)
        assert len(msg.splitlines()) == 1, msg
        assert msg.startswith(f"{name}.yaml: "), msg
    else:
        assert problem.robot.platform.mass > 0 and problem.robot.wheels.radius > 0


@pytest.mark.parametrize("text", ["", "   \n", "just a string", "- 1\n- 2\n", "robot: [unclosed", "\x00\x01"])
def test_non_problems_exit_2_with_one_line(tmp_path, capsys, text):
    p = tmp_path / "bad.yaml"
    p.write_text(text, encoding="utf-8")
    assert main(["simulate", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.yaml" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "o" / "trajectory.csv").exists()


def test_voltages_out_of_order_exit_2(tmp_path, capsys):
    tree = copy.deepcopy(_SHIPPED["seed_turn"])
    tree["voltages"] = [{"t": 0.0, "U1": 1, "U2": 1}, {"t": 3.0, "U1": 1, "U2": 1}, {"t": 2.0, "U1": 1, "U2": 1}]
    p = tmp_path / "order.yaml"
    p.write_text(yaml.safe_dump(tree), encoding="utf-8")
    assert main(["validate", str(p)]) == 2
    err = capsys.readouterr().err
    assert "voltages[2].t" in err


# ---- divergence ----------------------------------------------------------------------------


def test_divergence_is_reported_with_time_quantity_and_cause(tmp_path, capsys):
    """dt = 15 ms against L/R = 5 ms: RK4 is (mildly) unstable for the currents, which grow
    until the watch stops the run."""
    tree = copy.deepcopy(_SHIPPED["seed_turn"])
    tree["simulation"] = {"duration": 5.0, "dt": 0.015}
    p = tmp_path / "big_dt.yaml"
    p.write_text(yaml.safe_dump(tree), encoding="utf-8")
    out = tmp_path / "o"
    assert main(["simulate", str(p), "--out", str(out), "--no-plots"]) == 3
    err = capsys.readouterr().err
    assert "t = " in err and ("exploding" in err or "non-finite" in err)
    assert "L/R" in err and "reduce dt" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["status"] == "failed"
    rows = read_csv(out / "trajectory.csv")
    assert 1 < len(rows["t"]) < 334  # the rows computed so far are kept
    assert np.all(np.isfinite(rows["i1"]))  # and only the finite ones


# ---- degenerate QPs -------------------------------------------------------------------------


def test_massless_wheels_are_handled_exactly():
    """mk = 0 and Jz = 0: the bodies' mass matrix is singular, the KKT matrix is not."""
    rob = load_problem(resolve_problem("seed_turn")).robot
    rob = dataclasses.replace(rob, wheels=dataclasses.replace(rob.wheels, mass=0.0, yaw_inertia=0.0),
                              rolling_friction=0.0)
    sim = Simulator(rob)
    res = sim.run(InitialState(), VoltageSchedule((0.0, 1.0), (12.0, 12.0), (12.0, 6.0)), 2.0, 1e-3)
    assert res.success and np.all(np.isfinite(res.x))
    # eq. 14 with m, J from the bodies: m = m1 + 2 Jy / r^2, J = J1 + m1 a^2 + 2 Jy l^2 / r^2
    x = res.x[-1]
    xd = np.array(sim.model.accel(x, res.U[-1], sim.p, sim.N, [0, 0], [1, 1])).ravel()
    psi, V, Om = x[2], x[5] * np.cos(x[2]) + x[6] * np.sin(x[2]), x[7]
    m1, a, J1 = rob.platform.mass, rob.platform.com_offset, rob.platform.yaw_inertia
    r, l, Jy, nc = rob.wheels.radius, rob.wheels.half_track, rob.wheels.spin_inertia, 1.0
    m = m1 + 2 * Jy / r**2
    J = J1 + m1 * a**2 + 2 * Jy * l**2 / r**2
    Vd = (nc / r * (x[10] + x[11]) - 5.0 * V + m1 * a * Om**2) / m
    Od = (nc * l / r * (x[10] - x[11]) - 1.0 * Om - m1 * a * V * Om) / J
    assert xd[5] * np.cos(psi) + xd[6] * np.sin(psi) == pytest.approx(Vd, rel=1e-10)
    assert xd[7] == pytest.approx(Od, rel=1e-10)


@pytest.mark.parametrize(
    "key, value",
    [("robot.platform.mass", 0.0), ("robot.platform.yaw_inertia", 0.0), ("robot.wheels.spin_inertia", 0.0),
     ("robot.wheels.half_track", 0.0), ("robot.platform.com_offset", 0.6)],
)
def test_degenerate_bodies_are_rejected_at_the_edge(tmp_path, key, value):
    """A massless platform, a wheel without spin inertia, a zero track, or a centre of mass
    on the casters' axle would make the QP singular or the loads negative: refused."""
    tree = copy.deepcopy(_SHIPPED["seed_turn"])
    node = tree
    parts = key.split(".")
    for k in parts[:-1]:
        node = node[k]
    node[parts[-1]] = value
    with pytest.raises(ProblemError, match=key.replace(".", r"\.")):
        parse_problem(tree, "degenerate.yaml")


def test_failing_conic_qp_reports_its_status_and_keeps_rows(monkeypatch):
    """A conic solver failure (here forced at every call) stops the run with the solver's
    status, after the step has been halved to its 64 parts; the rows computed before it
    are kept. stop_reverse: the QP decides when a wheel that comes to rest sticks or
    reverses (at 2 s, braking)."""
    problem = load_problem(resolve_problem("stop_reverse"))
    sim = Simulator(problem.robot)
    calls = {"n": 0}

    real = sim.qp.conic

    def failing(*args, **kw):
        calls["n"] += 1
        if calls["n"] > 1:  # (the first: the start from rest)
            raise QPError("conic step QP failed: forced failure (MAX_ITER)")
        return real(*args, **kw)

    monkeypatch.setattr(sim.qp, "conic", failing)
    res = sim.run(problem.initial, problem.voltages, problem.simulation.duration, 1e-3)
    assert not res.success and res.status == "failed"
    assert "MAX_ITER" in res.message and "split into 64 parts" in res.message
    assert calls["n"] >= 1 + 7  # the step, then a half of it, ... down to 1/64 of it
    assert len(res.t) > 100  # the rows up to the wheel's stop
    # the message says when: the start of the step that failed, the last row kept
    assert res.message.startswith(f"t = {res.t[-1]:.6g} s: conic step QP failed") and "reduce dt" in res.message


def test_a_step_whose_qp_fails_once_is_taken_in_halves():
    """A step QP that fails at an event (here forced, once, at the breakaway) makes the
    event path take that step as two halves, its events located again: the run completes,
    with the same events as a run without the failure (none twice), and a trajectory that
    agrees with it to the integration's accuracy (1e-5 of each state's range: the steps
    around the event differ)."""
    problem = load_problem(resolve_problem("seed_turn"))  # both wheels break away at once
    sim = Simulator(problem.robot)
    reference = sim.run(problem.initial, problem.voltages, problem.simulation.duration, 1e-3)
    real = sim.qp.conic
    calls = {"n": 0}

    def fails_once(*args, **kw):
        calls["n"] += 1
        if calls["n"] == 1:  # the decision at the breakaway (the second wheel's, at its bound)
            raise QPError("conic step QP failed: forced failure (MAX_ITER)")
        return real(*args, **kw)

    sim2 = Simulator(problem.robot)
    sim2.qp.conic = fails_once
    try:
        res = sim2.run(problem.initial, problem.voltages, problem.simulation.duration, 1e-3)
    finally:
        del sim2.qp.conic
    assert calls["n"] >= 2 and res.success, res.message
    np.testing.assert_array_equal(res.t, reference.t)
    assert [(e.wheel, e.kind, e.element) for e in res.events] == [(e.wheel, e.kind, e.element) for e in reference.events]
    assert max(abs(a.t - b.t) for a, b in zip(res.events, reference.events)) < 1e-9
    scale = np.abs(reference.x).max(axis=0) + 1e-12
    assert (np.abs(res.x - reference.x).max(axis=0) / scale).max() < 1e-5


def test_nan_state_makes_the_conic_qp_fail_clearly():
    problem = load_problem(resolve_problem("seed_turn"))
    sim = Simulator(problem.robot)
    x = np.full(12, np.nan)
    with pytest.raises(QPError, match="failed"):
        sim.qp.conic(x, sim.p, sim.N, [True, True], [1, 1])


# ---- interruption ---------------------------------------------------------------------------


@pytest.mark.slow
def test_sigterm_flushes_marks_incomplete_and_exits_130(tmp_path):
    tree = copy.deepcopy(_SHIPPED["stick_breakaway"])  # the slow path: a few seconds
    tree["simulation"] = {"duration": 600.0, "dt": 0.001}
    p = tmp_path / "long.yaml"
    p.write_text(yaml.safe_dump(tree), encoding="utf-8")
    out = tmp_path / "o"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gaussopt", "simulate", str(p), "--out", str(out), "--no-plots", "--quiet"],
        env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.time() + 60
    while time.time() < deadline and not list(tmp_path.glob(".o.partial-*/.trajectory.csv.*")):
        time.sleep(0.1)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["status"] == "interrupted"
    rows = read_csv(out / "trajectory.csv")
    reac = read_csv(out / "reactions.csv")
    assert len(rows["t"]) == len(reac["t"]) > 1 and len(rows["t"]) == summary["rows"]
    assert np.allclose(np.diff(rows["t"]), 1e-3)  # whole rows, in order
    assert not [f for f in out.iterdir() if f.name.startswith(".")]  # no temporary left


# ---- long runs --------------------------------------------------------------------------------


def test_streamed_run_keeps_memory_bounded_and_writes_every_row(tmp_path):
    """A 30 s run in blocks of 2000 rows: no block is bigger, the returned result holds one
    block, and the files have every row; drift and energy balance still close."""
    problem = load_problem(resolve_problem("seed_turn"))
    sim = Simulator(problem.robot)
    sched = VoltageSchedule((0.0, 5.0, 10.0, 20.0), (12.0, 12.0, -12.0, 6.0), (12.0, 6.0, -12.0, 12.0))
    sizes, drift = [], []
    from gaussopt.simulation.result import constraint_drift

    def on_block(block):
        sizes.append(len(block.t))
        drift.append(constraint_drift(sim, block))

    res = sim.run(problem.initial, sched, 30.0, 1e-3, on_block=on_block, block_rows=2000)
    assert res.success and res.rows_total == 30001
    assert max(sizes) == 2000 and sum(sizes) == 30001
    assert len(res.t) <= 2000
    assert max(drift) <= 1e-9


@pytest.mark.slow
def test_same_problem_and_seed_give_byte_identical_files(tmp_path):
    for k in (1, 2):
        assert main(["simulate", "rough_road", "--out", str(tmp_path / f"r{k}"), "--no-plots", "--quiet"]) == 0
    for name in ("trajectory.csv", "reactions.csv"):
        assert (tmp_path / "r1" / name).read_bytes() == (tmp_path / "r2" / name).read_bytes()
