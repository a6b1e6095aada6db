"""The body of the simulator's compiled step loop: :attr:`Model.step_rolling` with the
energies carried and the row vector of the reactions at each step's start, and its
specialisation to a robot's parameter tests; the loop itself (:func:`accumulate`, a
``mapaccum`` whose large inputs are shared by the steps); and the row vector at any state
(:func:`row_function`).

The row vector (:func:`row_layout`) holds what the reactions need at a row: the normal
loads, the suspension force, the step QP's multipliers, Gauss's Z, the constraint forces,
body velocities, powers and energies. On the fast path each step's first RK4 stage is at
the row's state, and the loop returns the row from that stage's own QP data and solve, in
the platform frame (:func:`rolling_row`).

The subexpressions of the loop's constant vector alone (the parameters' products and
quotients, the platform-frame mass matrix's inverse, ...) are computed once per vector and
passed in with it (:func:`hoisted_loop`): the steps read them instead of recomputing them.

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

from ..problem.robot import PARAM_NAMES
from .bodies import model_symbols, null_space_kinematics, platform_frame_state
from .cache import process_cache
from .graph import JOINED, NB, NC, NP, NPOWER, NQ, NX, PIECE, Model
from .road import road_step

LOOP_WINDOW = 4096
"""Pieces of the road window that the compiled loop reads (a window of 4096 pieces covers
20 m of a road sampled every 5 mm; (LOOP_WINDOW + 1 + PIECE LOOP_WINDOW) doubles, 262 KB)."""


ROW_FIELDS = ("N", "F_b", "lam", "lam_f", "Z", "R", "Xdot", "P", "E")
"""What the reactions need at a row, in the order of the row vector (:func:`row_layout`)."""


def row_layout(payload: bool) -> dict[str, slice]:
    """Where each of :data:`ROW_FIELDS` sits in the row vector of :func:`row_function` and of
    the loop's ``row`` output: the normal loads ``N`` (2,) [N], the suspension force ``F_b``
    [N], the step QP's multipliers ``lam`` (NC, with a moving payload NC + 3) and ``lam_f``
    (2,) (the stuck wheels' friction moments), Gauss's ``Z`` at the solution [N^2/kg], the
    total constraint force ``R = G' lam + Ef' lam_f`` on each body coordinate (nb,), the
    body velocities ``Xdot`` (nb,), the powers ``P`` (NPOWER,) [W] of
    :attr:`gaussopt.model.Model.power_slip` and the energies ``E`` (2,) [J] of
    :attr:`gaussopt.model.Model.energy_rp`."""
    extra = 3 if payload else 0
    sizes = {"N": 2, "F_b": 1, "lam": NC + extra, "lam_f": 2, "Z": 1, "R": NB + extra, "Xdot": NB + extra,
             "P": NPOWER, "E": 2}
    out, a = {}, 0
    for name in ROW_FIELDS:
        out[name] = slice(a, a + sizes[name])
        a += sizes[name]
    return out


def row_size(payload: bool) -> int:
    """Entries of the row vector (:func:`row_layout`)."""
    return row_layout(payload)["E"].stop


def row_function(model: Model) -> ca.Function:
    """The row vector (:func:`row_layout`) at any state and friction state, from the KKT
    solve of the step QP (:attr:`gaussopt.model.Model.report_row`) and the loads:
    ``(x, xr, U, p, grid, heights | piece, sigma, s, slip, vs, rp) -> row``. It gives the
    rows that the compiled loop does not (stuck wheels, sliding contacts, the states of a
    collocation grid or of a log)."""
    rep = model.report_row
    ins = rep.sx_in()
    named = dict(zip(rep.name_in(), ins))
    road = [named[k] for k in ("grid", "heights", "piece") if k in named]
    fb = model.loads(named["x"], named["xr"], named["p"], *road, named["rp"])[1]
    out = dict(zip(rep.name_out(), rep.call(ins)))
    out["F_b"] = fb
    row = ca.vertcat(*(out[k] for k in ROW_FIELDS))
    return ca.Function("row", ins, [row], rep.name_in(), ["row"])


def _solve2(A, b):
    """A y = b (2 x 2) through A's inverse, written as the step's
    (:attr:`gaussopt.model.Model.step_rolling`) so that common subexpressions merge."""
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    i00, i01, i10, i11 = A[1, 1] / det, -A[0, 1] / det, -A[1, 0] / det, A[0, 0] / det
    return ca.vertcat(i00 * b[0] + i01 * b[1], i10 * b[0] + i11 * b[1])


def _consistent_solve(A, b):
    """x with ``A x = b`` for a consistent system of SX expressions, A (m x n), m >= n,
    of full column rank: an unknown that a row holds alone (by A's structure) follows from
    that row by one division; the others from the remaining rows by least squares (a single
    one by projection, more through the normal equations)."""
    m, n = A.size1(), A.size2()
    sp = A.sparsity()
    x, used = [None] * n, set()
    for i in range(m):
        nz = [j for j in range(n) if sp.has_nz(i, j) and not A[i, j].is_zero()]
        if len(nz) == 1 and x[nz[0]] is None:
            x[nz[0]] = b[i] / A[i, nz[0]]
            used.add(i)
    rest = [j for j in range(n) if x[j] is None]
    if rest:
        rows = [i for i in range(m) if i not in used]
        known = [j for j in range(n) if x[j] is not None]
        r = b[rows]
        if known:
            r = r - ca.mtimes(A[rows, known], ca.vertcat(*[x[j] for j in known]))
        Ar = A[rows, rest]
        if len(rest) == 1:
            xs = [ca.dot(Ar, r) / ca.dot(Ar, Ar)]
        else:
            sol = ca.solve(ca.mtimes(Ar.T, Ar), ca.mtimes(Ar.T, r))
            xs = [sol[k] for k in range(len(rest))]
        for j, v in zip(rest, xs):
            x[j] = v
    return ca.vertcat(*x)


def rolling_row(model: Model, x, xr, U, p, road: list, s, rp):
    """The row vector (:func:`row_layout`) at a state where both wheels roll and no contact
    slides, as SX expressions (:func:`rolling_fields`, stacked)."""
    out = rolling_fields(model, x, xr, U, p, road, s, rp)
    return ca.vertcat(*(out[k] for k in ROW_FIELDS))


def rolling_fields(model: Model, x, xr, U, p, road: list, s, rp) -> dict:
    """The fields of the row vector (:func:`row_layout`), by name, at a state where both
    wheels roll and no contact slides, as SX expressions: the fast path's first RK4 stage
    (the normal loads, the step QP in the platform frame and its null-space solve, the same
    expressions as :attr:`gaussopt.model.Model.step_rolling`'s: with the loop's step, common
    subexpressions merged, the two share their work), then the multipliers by
    back-substitution into the stationarity condition ``H Xdd + g = G' lam``: the joint
    rows' multipliers are the residual on the coordinates they fix, the rolling rows' the
    least-squares solution of the remaining rows (a consistent system: exact to rounding).

    The QP, its solution and its multipliers are those of the platform frame
    (:func:`gaussopt.model.bodies.platform_frame_state`): Z is the same scalar there, so
    its minimiser is the world frame's rotated by -psi. The forces on the bodies' positions
    and the joint rows' multipliers of the wheel centres (and of the payload) are vectors:
    they are turned back to world components; the angles' and the rolling rows' are
    scalars, the same in both.

    ``road``: the flat model's (grid, heights) or a road model's [piece]; ``rp`` (6,)."""
    z2, z3 = ca.DM.zeros(2), ca.DM.zeros(3)
    q, qd = x[0:NQ], x[NQ : 2 * NQ]
    N, F_b = model.loads(x, xr, p, *road, rp)[0:2]
    xB = platform_frame_state(x)
    H, g, G, _, _, Z0 = model.qp_slip(xB, p, N, z2, s, z3, z3, rp)
    Tb, cw = _null_kin(model)(xB[0:NQ], qd[3:5], p, rp)[0:2]
    wd = _solve2(ca.mtimes([Tb.T, H, Tb]), -ca.mtimes(Tb.T, ca.mtimes(H, cw) + g))
    Xdd = ca.mtimes(Tb, wd) + cw
    HX = ca.mtimes(H, Xdd)
    R = HX + g  # = G' lam, the stationarity condition (no wheel stuck: no Ef' lam_f)
    lam = _back_substituted(model, G, R)
    Z = Z0 + ca.dot(g, Xdd) + 0.5 * ca.dot(Xdd, HX)
    body_pairs = (0, 3, 7) + ((11,) if model.payload else ())
    row_pairs = (0, 3) + ((9,) if model.payload else ())
    out = {"N": N, "F_b": F_b, "lam": _to_world(lam, row_pairs, q[2]), "lam_f": z2, "Z": Z,
           "R": _to_world(R, body_pairs, q[2]), "Xdot": model.kinematics_rp(q, qd, p, rp)[1],
           "P": model.power_slip(x, U, p, N, z2, s, z3, z3, rp), "E": model.energy_rp(x, p, rp)}
    return out


def _to_world(v, pairs, psi):
    """v with the pairs (v[k], v[k + 1]), k in pairs, the platform-frame components of a
    vector, turned to world components (the rotation by psi)."""
    c, sn = ca.cos(psi), ca.sin(psi)
    out = [v[k] for k in range(v.numel())]
    for k in pairs:
        out[k], out[k + 1] = c * v[k] - sn * v[k + 1], sn * v[k] + c * v[k + 1]
    return ca.vertcat(*out)


_NULL_KIN: dict[bool, ca.Function] = process_cache("loop.null_kin")


def _null_kin(model: Model) -> ca.Function:
    """The null-space kinematics of the model's step (:func:`gaussopt.model.bodies.null_space_kinematics`),
    built once per payload kind."""
    if model.payload not in _NULL_KIN:
        _NULL_KIN[model.payload] = null_space_kinematics(model_symbols(model.payload))
    return _NULL_KIN[model.payload]


def _back_substituted(model: Model, G, res):
    """The multipliers lam with ``G' lam = res`` (res in the range of G'). The joint rows
    Gj have the identity on the coordinates D that they fix
    (:data:`gaussopt.model.graph.JOINED`), so with P the other coordinates and the
    rolling rows Gr, ``lam_j = (res - Gr' lam_r)_D`` and
    ``(Gr_P - Gr_D Gj_P)' lam_r = res_P - Gj_P' res_D`` (five rows, three unknowns: the
    spin rows hold one traction each, the lateral force follows from the platform's rows,
    :func:`_consistent_solve`)."""
    joint_rows = list(range(6)) + ([9, 10, 11] if model.payload else [])
    D = list(JOINED) + ([11, 12, 13] if model.payload else [])
    P = [j for j in range(model.nb) if j not in D]
    Gj, Gr = G[joint_rows, :], G[6:9, :]
    Sres = res[P] - ca.mtimes(Gj[:, P].T, res[D])
    Grr = Gr[:, P] - ca.mtimes(Gr[:, D], Gj[:, P])
    lam_r = _consistent_solve(Grr.T, Sres)
    lam = ca.SX.zeros(G.size1())
    lam[joint_rows] = (res - ca.mtimes(Gr.T, lam_r))[D]
    lam[6:9] = lam_r
    return lam


def _flat_step(model: Model):
    """The flat loop body's symbols and one rolling step of them: x, xr, E, U, dU, rp3, the
    constant vector c and its parts (p, grid, heights, s), the payload input rp, and the
    step's outputs (xn, xrn, dE)."""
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
    return x, xr, E, U, dU, rp3, c, p, grid, heights, s, rp, xn, xrn, dE


def loop_graph(model: Model):
    """Symbols and outputs of :func:`loop_step` (common subexpressions merged)."""
    x, xr, E, U, dU, rp3, c, p, grid, heights, s, rp, xn, xrn, dE = _flat_step(model)
    row = rolling_row(model, x, xr, U, p, [grid, heights], s, rp[0:6])
    inputs = [x, xr, E, U, dU] + ([rp3] if model.payload else []) + [c]
    names = ["x", "xr", "E", "U", "dU"] + (["rp3"] if model.payload else []) + ["c"]
    return inputs, names, ca.cse([xn, xrn, E + dE, row]), p


PEAK_NAMES = ("R12", "M12", "F_lat", "i1", "i2")
"""The quantities whose peak magnitudes the lean loop (:func:`loop_step` with ``rows=False``)
accumulates, in its accumulator's order (:data:`ACC_SIZE`)."""

ACC_SIZE = 3 + 2 * len(PEAK_NAMES)
"""Entries of the lean loop's accumulator: the step counter i, the first step whose row is
counted (0 or 1), for each of :data:`PEAK_NAMES` the largest magnitude so far and its step
(-1 and -1 before any), and the largest constraint residual |A(q) qdot| so far [m/s] (-1
before any)."""


def peak_magnitudes(x, lam, p) -> list:
    """|R12|, |M12|, |F_lat|, |i1|, |i2| (:data:`PEAK_NAMES`) at a row where every contact
    rolls: state x, the step QP's multipliers lam, parameters p; the operations of
    :func:`gaussopt.simulation.reactions.ensemble_columns` (the joint rows' forces turned
    to the platform frame, eq. 19), so the numbers are the same."""
    psi, l = x[2], p[PARAM_NAMES.index("l")]
    c, sn = ca.cos(psi), ca.sin(psi)
    f1x, f1y, tau1, f2x, f2y, tau2 = (lam[k] for k in range(6))
    R12_wx, R12_wy = -(f1x + f2x), -(f1y + f2y)
    ey_x, ey_y = -sn, c
    M12 = ((-l * ey_x) * (-f1y) - (-l * ey_y) * (-f1x)) + ((l * ey_x) * (-f2y) - (l * ey_y) * (-f2x)) - tau1 - tau2
    R12 = ca.hypot(c * R12_wx + sn * R12_wy, -sn * R12_wx + c * R12_wy)
    return [ca.fabs(v) for v in (R12, M12, lam[8], x[10], x[11])]


def _peak_update(model: Model, acc, x, lam, p):
    """The lean loop's accumulator (:data:`ACC_SIZE`) after the row at x (the step's start):
    each peak replaced where the new magnitude is strictly larger and finite (the first
    step of the largest is kept), the residual where larger; steps before ``acc[1]`` are
    not counted (their rows are counted elsewhere)."""
    i, counted = acc[0], acc[0] >= acc[1]
    out = [i + 1, acc[1]]
    for k, v in enumerate(peak_magnitudes(x, lam, p)):
        best, at = acc[2 + 2 * k], acc[3 + 2 * k]
        take = ca.logic_and(counted, ca.logic_and(v > best, v < ca.inf))
        out += [ca.if_else(take, v, best), ca.if_else(take, i, at)]
    res = ca.fabs(model.constraint_residual(x, p))
    d = ca.fmax(ca.fmax(res[0], res[1]), res[2])
    out.append(ca.if_else(counted, ca.fmax(acc[-1], d), acc[-1]))
    return ca.vertcat(*out)


def lean_graph(model: Model):
    """Symbols and outputs of :func:`loop_step` with ``rows=False``: the step, and in place
    of the row vector the peak accumulator (:func:`_peak_update`) at the step's start
    (common subexpressions merged with the step's first RK4 stage)."""
    x, xr, E, U, dU, rp3, c, p, grid, heights, s, rp, xn, xrn, dE = _flat_step(model)
    acc = ca.SX.sym("acc", ACC_SIZE)
    lam = rolling_fields(model, x, xr, U, p, [grid, heights], s, rp[0:6])["lam"]
    inputs = [x, xr, E, acc, U, dU] + ([rp3] if model.payload else []) + [c]
    names = ["x", "xr", "E", "acc", "U", "dU"] + (["rp3"] if model.payload else []) + ["c"]
    return inputs, names, ca.cse([xn, xrn, E + dE, _peak_update(model, acc, x, lam, p)]), p


def row_batch_body(model: Model, p=None) -> ca.Function:
    """The row vector of the flat loop (:func:`rolling_row`, the loop's own expressions and
    parameter tests: the same numbers) at a row on its own: ``(x, xr, U, [rp,] c) -> row``
    with ``c`` the loop's (p, grid, heights, s, h) and ``rp`` (6,) with a moving payload;
    for the rows that the lean loop keeps."""
    n = model.road_points
    x, xr, U = ca.SX.sym("x", NX), ca.SX.sym("xr", 3), ca.SX.sym("U", 2)
    rps = ca.SX.sym("rp", 6)
    c = ca.SX.sym("c", NP + 2 * n + 3)
    pp, grid, heights = c[0:NP], c[NP : NP + n], c[NP + n : NP + 2 * n]
    s = c[NP + 2 * n : NP + 2 * n + 2]
    rp = rps if model.payload else ca.DM.zeros(6)
    outs = ca.cse([rolling_row(model, x, xr, U, pp, [grid, heights], s, rp)])
    inputs = [x, xr, U] + ([rps] if model.payload else []) + [c]
    names = ["x", "xr", "U"] + (["rp"] if model.payload else []) + ["c"]
    if p is not None:
        outs = _fixed_tests(outs, pp, p)
    return ca.Function("row_batch", inputs, outs, names, ["row"])


def _fixed_tests(outs, psym, p) -> list:
    """``outs`` with their tests on the parameters alone (:func:`_parameter_tests`) fixed to
    their values at p (kept general if the graph cannot be rebuilt so)."""
    tests = _parameter_tests(outs, psym)
    if not tests:
        return outs
    truth = np.array(ca.Function("t", [psym], [ca.vertcat(*tests)])(p)).ravel()
    try:
        return ca.cse(_replace(outs, {e.element_hash(): ca.SX(float(truth[k])) for k, e in enumerate(tests)}))
    except ValueError:
        return outs


_TESTS = frozenset(getattr(ca, f"OP_{k}") for k in ("LT", "LE", "EQ", "NE", "NOT", "AND", "OR"))


def _depends_only_on(outs, symbols) -> tuple[dict[int, bool], list[tuple[ca.SX, list[ca.SX]]]]:
    """A walk of the graph of ``outs`` from its outputs, post-order: (for each node's hash,
    whether it depends on the entries of ``symbols`` and numbers alone; the operation
    nodes (neither numbers nor symbols), each with its operands, in the walk's order)."""
    own = {symbols[k].element_hash() for k in range(symbols.numel())}
    only: dict[int, bool] = {}
    order: list[tuple[ca.SX, list[ca.SX]]] = []
    todo = [o[k] for o in reversed(outs) for k in reversed(range(o.numel()))]
    while todo:
        e = todo.pop()
        h = e.element_hash()
        if h in only:
            continue
        if e.is_constant() or e.is_symbolic():
            only[h] = e.is_constant() or h in own
            continue
        deps = [e.dep(j) for j in range(e.n_dep())]
        pending = [d for d in deps if d.element_hash() not in only]
        if pending:
            todo.append(e)
            todo.extend(reversed(pending))
            continue
        only[h] = all(only[d.element_hash()] for d in deps)
        order.append((e, deps))
    return only, order


def _parameter_tests(outs, p) -> list:
    """The comparisons in a graph that depend on the parameters p alone and decide
    something that does not (e.g. ``mk > 0`` choosing a massless coordinate's branch of
    Gauss's Z), in the order of a walk of the graph from its outputs."""
    only_p, order = _depends_only_on(outs, p)
    found: dict[int, ca.SX] = {}
    for e, deps in order:
        if not (only_p[e.element_hash()] and e.op() in _TESTS):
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


_LOOP_GRAPHS: dict[tuple, tuple] = process_cache("loop.graphs")


def _loop_graph_and_tests(model: Model, rows: bool = True):
    """(inputs, names, outputs, p, tests, tests Function) of :func:`loop_step`'s general
    graph (``rows``: with the row vector, else the lean one), built once per model (SX
    graphs are immutable: specialisations rebuild from it)."""
    key = (id(model), rows)
    if key not in _LOOP_GRAPHS:
        inputs, names, outs, p = loop_graph(model) if rows else lean_graph(model)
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


_ROAD_PARTS: dict[int, tuple] = process_cache("loop.road_parts")


def first_stage(model: Model) -> ca.Function:
    """For a road model: the first RK4 stage of the fast path's step with the row vector at
    its state (the step's start), ``(x, xr, U, p, piece, s, rp) -> (xdot, xrdot, P, row)``:
    :attr:`Model.stage_rolling` at ``a = 0`` and :func:`rolling_row`, one SX Function (their
    common subexpressions merged by the caller)."""
    x, xr, U = ca.SX.sym("x", NX), ca.SX.sym("xr", 3), ca.SX.sym("U", 2)
    p, piece, s, rp = ca.SX.sym("p", NP), ca.SX.sym("piece", PIECE), ca.SX.sym("s", 2), ca.SX.sym("rp", 6)
    z2, z3 = ca.DM.zeros(2), ca.DM.zeros(3)
    xdot, xrdot, P = model.stage_rolling(x, xr, ca.DM.zeros(NX), z3, 0.0, U, p, piece, z2, s, z3, z3, rp)
    row = rolling_row(model, x, xr, U, p, [piece], s, rp)
    return ca.Function("first_stage_rolling", [x, xr, U, p, piece, s, rp], [xdot, xrdot, P, row],
                       ["x", "xr", "U", "p", "piece", "s", "rp"], ["xdot", "xrdot", "P", "row"])


def _road_parts(model: Model):
    """For a road model: for :func:`first_stage`, :attr:`Model.stage_rolling` and
    :attr:`Model.finish_rolling`, (Function, its SX inputs, outputs (common subexpressions
    merged), p, tests); and the Function p -> all the tests. Built once per model."""
    key = id(model)
    if key not in _ROAD_PARTS:
        parts = []
        for fn in (first_stage(model), model.stage_rolling, model.finish_rolling):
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
    (x_next, xr_next, E_next, row)`` with ``c = (p, s, h)`` and the road window (``grid``
    (LOOP_WINDOW + 1,), ``pieces`` (PIECE LOOP_WINDOW,), see
    :func:`gaussopt.model.graph.window_piece`): an MX Function that calls the SX stages
    (:func:`first_stage`, then :attr:`Model.stage_rolling`, specialised to p's parameter
    tests like :func:`loop_step`) around the window's lookups and
    :attr:`Model.finish_rolling`: the RK4 step of :attr:`Model.step_rolling`, and the row
    vector at its start."""
    parts, tests_fn = _road_parts(model)
    truth = np.array(tests_fn(p)).ravel() if p is not None else None
    fns, a = [], 0
    for fn, ins, outs, _, tests in parts:
        if truth is None:
            fns.append(ca.Function(fn.name(), ins, outs, fn.name_in(), fn.name_out()))
        else:
            fns.append(_specialised(fn, ins, outs, tests, truth[a : a + len(tests)]))
        a += len(tests)
    first, stage, finish = fns
    W = LOOP_WINDOW
    x, xr = ca.MX.sym("x", NX), ca.MX.sym("xr", 3)
    E = ca.MX.sym("E", model.finish_rolling.size1_out(2))
    U, dU = ca.MX.sym("U", 2), ca.MX.sym("dU", 2)
    rp3 = ca.MX.sym("rp3", 18)
    c = ca.MX.sym("c", NP + 3)
    grid, pieces = ca.MX.sym("grid", W + 1), ca.MX.sym("pieces", PIECE * W)
    pp, s, h = c[0:NP], c[NP : NP + 2], c[NP + 2]
    rp = rp3 if model.payload else ca.MX.zeros(18)
    z2, z3 = ca.MX.zeros(2), ca.MX.zeros(3)
    # the one RK4 of a road step, its first stage with the row at the step's start
    xn, xrn, dE, row = road_step(stage, finish, x, xr, U, pp, grid, pieces, z2, s, z3, z3, h, dU, rp,
                                 model.road_uniform, first=lambda piece: first(x, xr, U, pp, piece, s, rp[0:6]))
    inputs = [x, xr, E, U, dU] + ([rp3] if model.payload else []) + [c, grid, pieces]
    names = ["x", "xr", "E", "U", "dU"] + (["rp3"] if model.payload else []) + ["c", "grid", "pieces"]
    return ca.Function("loop_step", inputs, [xn, xrn, E + dE, row], names, ["x_next", "xr_next", "E_next", "row"])


def accumulate(name: str, body: ca.Function, n: int, n_accum: int, n_shared: int, base: int = 10) -> ca.Function:
    """``body.mapaccum(name, n, ...)`` for a body whose last ``n_shared`` inputs are the same
    for every step: shared, not mapped (a compiled loop passes them to each step by pointer,
    where ``mapaccum`` would take them once per step and copy them n times).

    Parameters
    ----------
    name : str
        The result's name.
    body : casadi.Function
        (acc_1 ... acc_a, mapped_1 ... mapped_m, shared_1 ... shared_k) -> (acc_1 ... acc_a,
        out_1 ... out_o), with ``a = n_accum`` column vectors carried from step to step and
        ``o >= 0`` outputs of each step that are not carried.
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
        step, shared inputs) -> each accumulator after every step and each other output of
        every step, (size_i x n).
    """
    n_in, n_out = body.n_in(), body.n_out()
    if n_out < n_accum or not 0 < n_accum + n_shared <= n_in:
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
        state, outs = ins[:n_accum], [[] for _ in range(n_out)]
        for j, (f, m) in enumerate(sub):
            res = f(*state, *(sp[j] for sp in split), *ins[n_in - n_shared :])
            res = res if isinstance(res, (list, tuple)) else [res]
            for o, r in zip(outs, res):
                o.append(r)
            state = [r if m == 1 else ca.horzsplit(r, [0, m - 1, m])[1] for r in res[:n_accum]]
        return ca.Function(label, ins, [ca.horzcat(*o) for o in outs],
                           [body.name_in(i) for i in range(n_in)], [body.name_out(i) for i in range(n_out)])

    levels = [(body, 1)]
    while levels[-1][1] * base < n:
        f, m = levels[-1]
        levels.append((calls([(f, m)] * base, f"{name}_{m * base}", m * base), m * base))
    plan, left = [], n
    for f, m in reversed(levels):
        plan += [(f, m)] * (left // m)
        left %= m
    return calls(plan, name, n)


def loop_step(model: Model, p=None, rows: bool = True) -> ca.Function:
    """:attr:`Model.step_rolling` as the body of the simulator's compiled step loop (for a
    road model: :func:`road_loop_step`).

    ``(x, xr, E, U, dU, [rp3,] c) -> (x_next, xr_next, E_next, row)``: the energies are
    carried (``E_next = E + dE``) so that a ``mapaccum`` over it returns them accumulated,
    and the inputs that stay the same over a run of steps are one vector
    ``c = (p, grid, heights, s, h)``. ``rp3`` is an input only with a moving payload. The
    stuck and sliding flags are 0 (what the fast path requires); the expressions are those
    of :attr:`Model.step_rolling` with common subexpressions merged, so the numbers are the
    same. ``row`` is the row vector at the step's start, x (:func:`rolling_row`, sharing
    the first RK4 stage's work; :func:`row_layout`).

    With parameter values ``p``, the tests on the parameters alone (see
    :func:`parameter_tests`) are fixed to their values at p: the branches not taken are
    dropped. The result is then valid for parameters that pass the same tests, with the
    same numbers (up to the sign of a zero). A graph that cannot be rebuilt so (the road's
    table lookup, a call of another Function, depends on a test) stays general.

    ``rows=False`` (a flat model): the lean loop, ``(x, xr, E, acc, U, dU, [rp3,] c) ->
    (x_next, xr_next, E_next, acc_next)``, which returns no row vector but carries the
    peaks of :data:`PEAK_NAMES` and the constraint residual of the rows at its steps'
    starts in ``acc`` (:data:`ACC_SIZE`): the rows it keeps are evaluated apart
    (:func:`row_batch_body`). Its parameter tests are among those of the loop with rows.
    """
    if model.has_road:
        if not rows:
            raise ValueError("loop_step: the lean loop (rows=False) is for a flat model")
        return road_loop_step(model, p)
    inputs, names, outs = _flat_outputs(model, p, rows)
    return ca.Function("loop_step", inputs, outs, names, ["x_next", "xr_next", "E_next", "row" if rows else "acc_next"])


def _flat_outputs(model: Model, p, rows: bool):
    """(inputs, names, outputs) of the flat :func:`loop_step`, its parameter tests fixed to
    their values at p (if p is given)."""
    inputs, names, outs, _, tests, tests_fn = _loop_graph_and_tests(model, rows)
    if p is not None and tests:
        truth = np.array(tests_fn(p)).ravel()
        try:
            outs = ca.cse(_replace(outs, {e.element_hash(): ca.SX(float(truth[k])) for k, e in enumerate(tests)}))
        except ValueError:  # a call (the road's lookup) above a test: kept general
            pass
    return inputs, names, outs


def constant_parts(outs, c) -> list:
    """The largest subexpressions of ``outs`` that depend on the constant vector ``c``
    alone (c's entries and numbers, no other symbol), each used by an expression that does
    not (or an output): what a loop over steps that share c computes once, not at every
    step. Nodes that are c's entries or numbers themselves are not among them; the order is
    that of a walk of the graph from its outputs."""
    only_c, order = _depends_only_on(outs, c)
    found: dict[int, ca.SX] = {}
    for e, deps in order:
        if not only_c[e.element_hash()]:
            for d in deps:
                if only_c[d.element_hash()] and not (d.is_constant() or d.is_symbolic()):
                    found.setdefault(d.element_hash(), d)
    for o in reversed(outs):
        for e in (o[k] for k in reversed(range(o.numel()))):
            if only_c[e.element_hash()] and not (e.is_constant() or e.is_symbolic()):
                found.setdefault(e.element_hash(), e)
    return list(found.values())


def hoisted_loop(model: Model, p, rows: bool = True, name: str = "loop_constants") -> tuple[ca.Function, ca.Function]:
    """A flat model's :func:`loop_step` with the subexpressions of its constant vector c
    alone (:func:`constant_parts`: the parameters' products and quotients, ...) taken out
    of the step: ``(body, constants)``, with ``constants: c -> k`` computed once per
    constant vector and ``body`` the step with the extended constant vector ``(c, k)`` in
    place of c (the same inputs and outputs as :func:`loop_step` otherwise). The numbers
    are the same, bit for bit: the same operations on the same values, only computed
    elsewhere. A loop over steps (``mapaccum``) then reads k like c, by pointer. ``name``:
    the name of ``constants``."""
    inputs, names, outs = _flat_outputs(model, p, rows)
    ck, outs, parts = with_constants_apart(outs, inputs[-1])
    out_names = ["x_next", "xr_next", "E_next", "row" if rows else "acc_next"]
    body = ca.Function("loop_step", inputs[:-1] + [ck], outs, names, out_names)
    consts = ca.Function(name, [inputs[-1]], [parts], ["c"], ["k"])
    return body, consts


def with_constants_apart(outs, c):
    """``outs`` with the parts of :func:`constant_parts` replaced by entries of an extended
    constant vector ``(c, k)``: (its symbol, the new outputs, k as expressions of c)."""
    parts = constant_parts(outs, c)
    ck = ca.SX.sym("c", c.numel() + len(parts))
    k = ca.SX.sym("k", len(parts))
    outs = _replace(outs, {e.element_hash(): k[j] for j, e in enumerate(parts)})
    outs = ca.substitute(outs, [c, k], [ck[0 : c.numel()], ck[c.numel() :]])
    return ck, outs, ca.vertcat(*parts) if parts else ca.DM.zeros(0, 1)
