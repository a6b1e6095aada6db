"""The body of the simulator's compiled step loop: :attr:`Model.step_rolling` with the
energies carried, and its specialisation to a robot's parameter tests; and the loop itself
(:func:`accumulate`, a ``mapaccum`` whose large inputs are shared by the steps).

The tests on the parameters alone (which masses are positive: the massless-coordinate
branch of Gauss's Z, eq. 5) decide branches that do not depend on the state. Fixing them to
a robot's values drops about 15 % of the operations with the same numbers; one compiled
loop serves every robot that passes the same tests (see :func:`parameter_tests`).

On a road, the loop body reads the road from a window of :data:`LOOP_WINDOW` pieces
(:func:`gaussopt.model.graph.window_piece`) that is an input shared by all the steps of a
chunk: passed to them by pointer, never copied per step. The body's size and cost do not
depend on the road's length or resolution; the simulator moves the window with the robot.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .graph import NP, NX, PIECE, Model, road_step

LOOP_WINDOW = 4096
"""Pieces of the road window that the compiled loop reads (a window of 4096 pieces covers
20 m of a road sampled every 5 mm; (LOOP_WINDOW + 1 + PIECE LOOP_WINDOW) doubles, 262 KB)."""


def loop_graph(model: Model):
    """Symbols and outputs of :func:`loop_step` (common subexpressions merged)."""
    n = model.road_points
    x, xr = ca.SX.sym("x", NX), ca.SX.sym("xr", 3)
    E = ca.SX.sym("E", model.step_rolling.size1_out(2))
    U, dU = ca.SX.sym("U", 2), ca.SX.sym("dU", 2)
    rp3 = ca.SX.sym("rp3", 18)
    c = ca.SX.sym("c", NP + 2 * n + 3)
    p, grid, heights = c[0:NP], c[NP : NP + n], c[NP + n : NP + 2 * n]
    s, h = c[NP + 2 * n : NP + 2 * n + 2], c[NP + 2 * n + 2]
    rp = rp3 if model.payload else ca.DM.zeros(18)
    xn, xrn, dE = model.step_rolling(x, xr, U, p, grid, heights, ca.DM.zeros(2), s, ca.DM.zeros(3),
                                     ca.DM.zeros(3), h, dU, rp)
    inputs = [x, xr, E, U, dU] + ([rp3] if model.payload else []) + [c]
    names = ["x", "xr", "E", "U", "dU"] + (["rp3"] if model.payload else []) + ["c"]
    return inputs, names, ca.cse([xn, xrn, E + dE]), p


_TESTS = frozenset(getattr(ca, f"OP_{k}") for k in ("LT", "LE", "EQ", "NE", "NOT", "AND", "OR"))


def _parameter_tests(outs, p) -> list:
    """The comparisons in a graph that depend on the parameters p alone and decide
    something that does not (e.g. ``mk > 0`` choosing a massless coordinate's branch of
    Gauss's Z), in the order of a walk of the graph from its outputs."""
    params = {p[k].element_hash() for k in range(p.numel())}
    only_p: dict[int, bool] = {}
    found: dict[int, ca.SX] = {}
    todo = [o[k] for o in reversed(outs) for k in reversed(range(o.numel()))]
    while todo:  # post-order
        e = todo.pop()
        h = e.element_hash()
        if h in only_p:
            continue
        if e.is_constant() or e.is_symbolic():
            only_p[h] = e.is_constant() or h in params
            continue
        deps = [e.dep(j) for j in range(e.n_dep())]
        pending = [d for d in deps if d.element_hash() not in only_p]
        if pending:
            todo.append(e)
            todo.extend(reversed(pending))
            continue
        only_p[h] = all(only_p[d.element_hash()] for d in deps)
        if not (only_p[h] and e.op() in _TESTS):
            for d in deps:
                if only_p[d.element_hash()] and not d.is_constant() and d.op() in _TESTS:
                    found.setdefault(d.element_hash(), d)
    return list(found.values())


def _replace(outs, new: dict) -> list:
    """The graph of ``outs`` rebuilt with the nodes ``new`` (hash -> SX) replaced; nodes
    with nothing replaced below are kept as they are."""
    done = dict(new)

    def rebuild(e):
        todo = [e]
        while todo:
            n = todo.pop()
            h = n.element_hash()
            if h in done:
                continue
            if n.is_symbolic() or n.is_constant():
                done[h] = n
                continue
            deps = [n.dep(j) for j in range(n.n_dep())]
            pending = [d for d in deps if d.element_hash() not in done]
            if pending:
                todo.append(n)
                todo.extend(pending)
                continue
            nd = [done[d.element_hash()] for d in deps]
            if all(a.element_hash() == d.element_hash() for a, d in zip(nd, deps)):
                done[h] = n
            elif len(nd) == 2:
                done[h] = ca.SX.binary(n.op(), nd[0], nd[1])
            elif len(nd) == 1:
                done[h] = ca.SX.unary(n.op(), nd[0])
            else:
                raise ValueError(f"cannot rebuild operation {n.op()}")
        return done[e.element_hash()]

    return [ca.vertcat(*[rebuild(o[k]) for k in range(o.numel())]) if o.numel() else o for o in outs]


_LOOP_GRAPHS: dict[int, tuple] = {}


def _loop_graph_and_tests(model: Model):
    """(inputs, names, outputs, p, tests, tests Function) of :func:`loop_step`'s general
    graph, built once per model (SX graphs are immutable: specialisations rebuild from it)."""
    key = id(model)
    if key not in _LOOP_GRAPHS:
        inputs, names, outs, p = loop_graph(model)
        tests = _parameter_tests(outs, p)
        psym = ca.SX.sym("p", NP)
        out = ca.substitute(ca.vertcat(*tests), p, psym) if tests else ca.DM.zeros(0, 1)
        fn = ca.Function("parameter_tests", [psym], [out], ["p"], ["tests"])
        _LOOP_GRAPHS[key] = (model, inputs, names, outs, p, tests, fn)
    return _LOOP_GRAPHS[key][1:]


def parameter_tests(model: Model) -> ca.Function:
    """p -> the truth values (0/1) of the tests on the parameters alone in
    :func:`loop_step` (which masses are positive, ...): the key of its specialisations."""
    if model.has_road:
        return _road_parts(model)[-1]
    return _loop_graph_and_tests(model)[-1]


_ROAD_PARTS: dict[int, tuple] = {}


def _road_parts(model: Model):
    """For a road model: for :attr:`Model.stage_rolling` and :attr:`Model.finish_rolling`,
    (Function, its SX inputs, outputs (common subexpressions merged), p, tests); and the
    Function p -> all the tests. Built once per model."""
    key = id(model)
    if key not in _ROAD_PARTS:
        parts = []
        for fn in (model.stage_rolling, model.finish_rolling):
            ins = fn.sx_in()
            outs = ca.cse(fn.call(ins))
            p = ins[fn.index_in("p")]
            parts.append((fn, ins, outs, p, _parameter_tests(outs, p)))
        psym = ca.SX.sym("p", NP)
        tests = [ca.substitute(ca.vertcat(*t), p, psym) for _, _, _, p, t in parts if t]
        out = ca.vertcat(*tests) if tests else ca.DM.zeros(0, 1)
        fn = ca.Function("parameter_tests", [psym], [out], ["p"], ["tests"])
        _ROAD_PARTS[key] = (model, parts, fn)
    return _ROAD_PARTS[key][1:]


def _specialised(fn, ins, outs, tests, truth) -> ca.Function:
    """``fn`` rebuilt with its parameter tests fixed to ``truth`` (the same inputs)."""
    if tests:
        outs = ca.cse(_replace(outs, {e.element_hash(): ca.SX(float(v)) for e, v in zip(tests, truth)}))
    return ca.Function(fn.name(), ins, outs, fn.name_in(), fn.name_out())


def road_loop_step(model: Model, p=None) -> ca.Function:
    """:func:`loop_step` for a road model: ``(x, xr, E, U, dU, [rp3,] c, grid, pieces) ->
    (x_next, xr_next, E_next)`` with ``c = (p, s, h)`` and the road window (``grid``
    (LOOP_WINDOW + 1,), ``pieces`` (PIECE LOOP_WINDOW,), see
    :func:`gaussopt.model.graph.window_piece`): an MX Function that calls the SX stages of
    :attr:`Model.stage_rolling` (specialised to p's parameter tests, like :func:`loop_step`)
    around the window's lookups, the same RK4 step as :attr:`Model.step_rolling`."""
    parts, tests_fn = _road_parts(model)
    truth = np.array(tests_fn(p)).ravel() if p is not None else None
    fns, a = [], 0
    for fn, ins, outs, _, tests in parts:
        if truth is None:
            fns.append(ca.Function(fn.name(), ins, outs, fn.name_in(), fn.name_out()))
        else:
            fns.append(_specialised(fn, ins, outs, tests, truth[a : a + len(tests)]))
        a += len(tests)
    stage, finish = fns
    W = LOOP_WINDOW
    x, xr = ca.MX.sym("x", NX), ca.MX.sym("xr", 3)
    E = ca.MX.sym("E", model.finish_rolling.size1_out(2))
    U, dU = ca.MX.sym("U", 2), ca.MX.sym("dU", 2)
    rp3 = ca.MX.sym("rp3", 18)
    c = ca.MX.sym("c", NP + 3)
    grid, pieces = ca.MX.sym("grid", W + 1), ca.MX.sym("pieces", PIECE * W)
    pp, s, h = c[0:NP], c[NP : NP + 2], c[NP + 2]
    rp = rp3 if model.payload else ca.DM.zeros(18)
    xn, xrn, dE = road_step(stage, finish, x, xr, U, pp, grid, pieces, ca.DM.zeros(2), s, ca.DM.zeros(3),
                            ca.DM.zeros(3), h, dU, rp, model.road_uniform)
    inputs = [x, xr, E, U, dU] + ([rp3] if model.payload else []) + [c, grid, pieces]
    names = ["x", "xr", "E", "U", "dU"] + (["rp3"] if model.payload else []) + ["c", "grid", "pieces"]
    return ca.Function("loop_step", inputs, [xn, xrn, E + dE], names, ["x_next", "xr_next", "E_next"])


def accumulate(name: str, body: ca.Function, n: int, n_accum: int, n_shared: int, base: int = 10) -> ca.Function:
    """``body.mapaccum(name, n, ...)`` for a body whose last ``n_shared`` inputs are the same
    for every step: shared, not mapped (a compiled loop passes them to each step by pointer,
    where ``mapaccum`` would take them once per step and copy them n times).

    Parameters
    ----------
    name : str
        The result's name.
    body : casadi.Function
        (acc_1 ... acc_a, mapped_1 ... mapped_m, shared_1 ... shared_k) -> (acc_1 ... acc_a),
        with ``a = n_accum`` column vectors carried from step to step.
    n : int
        Steps.
    n_accum, n_shared : int
        a and k.
    base : int
        The steps are nested in calls of ``base`` steps (as ``mapaccum`` does), so that the
        graph stays small for any n.

    Returns
    -------
    casadi.Function
        (acc_1 ... acc_a initial values, mapped inputs as (r_j x n) matrices, one column per
        step, shared inputs) -> each accumulator after every step, (size_i x n).
    """
    n_in = body.n_in()
    if body.n_out() != n_accum or not 0 < n_accum + n_shared <= n_in:
        raise ValueError(f"accumulate: {body.name()} does not carry {n_accum} accumulators")
    mapped = range(n_accum, n_in - n_shared)

    def calls(sub: list[tuple[ca.Function, int]], label: str, steps: int) -> ca.Function:
        ins = [ca.MX.sym(body.name_in(i), body.sparsity_in(i)) for i in range(n_accum)]
        ins += [ca.MX.sym(body.name_in(i), body.size1_in(i), steps) for i in mapped]
        ins += [ca.MX.sym(body.name_in(i), body.sparsity_in(i)) for i in range(n_in - n_shared, n_in)]
        offsets = [0]
        for _, m in sub:
            offsets.append(offsets[-1] + m)
        split = [ca.horzsplit(ins[i], offsets) for i in mapped]
        state, outs = ins[:n_accum], [[] for _ in range(n_accum)]
        for j, (f, m) in enumerate(sub):
            res = f(*state, *(sp[j] for sp in split), *ins[n_in - n_shared :])
            res = res if isinstance(res, (list, tuple)) else [res]
            for o, r in zip(outs, res):
                o.append(r)
            state = [r if m == 1 else ca.horzsplit(r, [0, m - 1, m])[1] for r in res]
        return ca.Function(label, ins, [ca.horzcat(*o) for o in outs],
                           [body.name_in(i) for i in range(n_in)], [body.name_out(i) for i in range(n_accum)])

    levels = [(body, 1)]
    while levels[-1][1] * base < n:
        f, m = levels[-1]
        levels.append((calls([(f, m)] * base, f"{name}_{m * base}", m * base), m * base))
    plan, left = [], n
    for f, m in reversed(levels):
        plan += [(f, m)] * (left // m)
        left %= m
    return calls(plan, name, n)


def loop_step(model: Model, p=None) -> ca.Function:
    """:attr:`Model.step_rolling` as the body of the simulator's compiled step loop (for a
    road model: :func:`road_loop_step`).

    ``(x, xr, E, U, dU, [rp3,] c) -> (x_next, xr_next, E_next)``: the energies are carried
    (``E_next = E + dE``) so that a ``mapaccum`` over it returns them accumulated, and the
    inputs that stay the same over a run of steps are one vector
    ``c = (p, grid, heights, s, h)``. ``rp3`` is an input only with a moving payload. The
    stuck and sliding flags are 0 (what the fast path requires); the expressions are those
    of :attr:`Model.step_rolling` with common subexpressions merged, so the numbers are the
    same.

    With parameter values ``p``, the tests on the parameters alone (see
    :func:`parameter_tests`) are fixed to their values at p: the branches not taken are
    dropped. The result is then valid for parameters that pass the same tests, with the
    same numbers (up to the sign of a zero). A graph that cannot be rebuilt so (the road's
    table lookup, a call of another Function, depends on a test) stays general.
    """
    if model.has_road:
        return road_loop_step(model, p)
    inputs, names, outs, _, tests, tests_fn = _loop_graph_and_tests(model)
    if p is not None and tests:
        truth = np.array(tests_fn(p)).ravel()
        try:
            outs = ca.cse(_replace(outs, {e.element_hash(): ca.SX(float(truth[k])) for k, e in enumerate(tests)}))
        except ValueError:  # a call (the road's lookup) above a test: kept general
            pass
    return ca.Function("loop_step", inputs, outs, names, ["x_next", "xr_next", "E_next"])
