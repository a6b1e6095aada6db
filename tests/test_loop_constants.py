"""The flat step loop with the subexpressions of its constant vector taken out of the step
(gaussopt.model.loop.hoisted_loop) against the loop body that computes them at every step
(loop_step): the same states, energies, row vectors and peak accumulators, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from gaussopt.model.cache import get_model
from gaussopt.model.loop import constant_parts, hoisted_loop, loop_step
from gaussopt.problem import InitialState, load_problem, resolve_problem
from gaussopt.simulation.simulator import Simulator, initial_vector

STEPS = 150


def _mapped(body, name, n, n_acc):
    """``body`` over n steps, its first n_acc inputs and outputs carried (as the simulator's loop)."""
    return body.mapaccum(name, n, list(range(n_acc)), list(range(n_acc)))


def _inputs(sim, payload, c, n, rng):
    U = np.full((2, n), 12.0)
    U[1, n // 3 :] = -4.0
    return {"x": initial_vector(InitialState(V=0.5, Omega=0.3), sim.robot), "xr": np.array([1e-3, 0.0, 0.0]),
            "E": np.zeros(6), "acc": np.array([0.0, 0.0] + [-1.0] * 10 + [-1.0]), "U": U,
            "dU": rng.normal(size=(2, n)), "rp3": 0.05 * rng.normal(size=(18, n)) if payload else None,
            "c": np.tile(c[:, None], (1, n))}


@pytest.mark.parametrize("payload", [False, True])
@pytest.mark.parametrize("rows", [True, False])
def test_hoisted_loop_is_the_loop_bit_for_bit(payload, rows):
    sim = Simulator(load_problem(resolve_problem("seed_turn")).robot)
    m, p = get_model(2, payload), sim.p
    plain = loop_step(m, p, rows=rows)
    body, consts = hoisted_loop(m, p, rows=rows)
    assert body.name_in() == plain.name_in() and body.name_out() == plain.name_out()
    assert body.n_instructions() < plain.n_instructions()
    n_acc = 3 if rows else 4
    c = np.concatenate([p, sim.grid, sim.heights, [1.0, -1.0], [1e-3]])
    k = np.array(consts(c)).ravel()
    assert k.size > 0 and np.all(np.isfinite(k))
    args = _inputs(sim, payload, c, STEPS, np.random.default_rng(3))
    ref = _mapped(plain, "ref", STEPS, n_acc)(**{n: args[n] for n in plain.name_in()})
    args["c"] = np.tile(np.concatenate([c, k])[:, None], (1, STEPS))
    out = _mapped(body, "hoisted", STEPS, n_acc)(**{n: args[n] for n in body.name_in()})
    for name in plain.name_out():
        a, b = np.array(ref[name]), np.array(out[name])
        assert np.all(np.isfinite(a)), name
        assert np.array_equal(a, b), name


def test_constant_parts_depend_on_the_constants_alone():
    """Each part taken out is a function of c alone (its value does not move with the
    state), and none is c's own entry or a number."""
    import casadi as ca

    x, c = ca.SX.sym("x", 2), ca.SX.sym("c", 3)
    a = c[0] * c[1]
    out = [ca.vertcat(x[0] * a + ca.sin(c[2]) / c[1], x[1] + c[0], a * 2)]
    parts = constant_parts(out, c)
    fn = ca.Function("f", [c], parts)
    assert len(parts) == 3  # c0 c1, sin(c2) / c1, and the output 2 c0 c1
    vals = [float(v) for v in fn(ca.DM([2.0, 3.0, 0.5]))]
    assert sorted(vals) == sorted([6.0, np.sin(0.5) / 3.0, 12.0])
    assert all(not (e.is_symbolic() or e.is_constant()) for e in parts)
