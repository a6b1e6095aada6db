#!/usr/bin/env python
"""Formulations of the step's fast path side by side: instructions and CPU time per step
against the closed-form eq. 14 RK4 (the floor), and each one's states after 1000 steps
against the library's step.

Every variant is Gauss's principle as the library writes it: Z (eq. 5) over the bodies'
accelerations, minimised over the accelerations that the joints and the rolling constraints
allow, Xdd = Tb w' + c with w = (phi1', phi2') (the constraints' null space in closed form,
:func:`gaussopt.model.bodies.null_space_kinematics`), the 2 x 2 system
(Tb' H Tb) w' = -Tb' (H c + g); the same RK4 stages, road state, energies and projection
onto eq. 2 as the library's ``Model.step_rolling``. They differ in how the QP is written:

- ``world, AD``: in the world frame, H and g of Z by automatic differentiation of eq. 5 as
  written (1/2 sum m (Xdd - F/m)^2; its branches for massless coordinates fixed to the
  robot's masses, as the library's loop does);
- ``world``: H = diag(m), g = -F, Z's terms written out (``gaussopt.model.kkt.gauss_quadratic``);
- ``platform, AD`` and ``platform``: the same at the platform-frame state
  (``gaussopt.model.bodies.platform_frame_state``): Tb constant, c without rotation,
  Tb' H Tb a function of the parameters alone;
- ``library``: ``Model.step_rolling`` (the platform frame, H and g written out, the 2 x 2
  system solved by its inverse, which the stages share), also without ``casadi.cse`` and
  without the energies (dE = 0) to show what those cost;
- ``KKT``: the library's general step ``Model.step`` at no wheel stuck and no slip (the
  joints eliminated, then the closed-form solve of the 5 + 3 + 2 KKT system, and the
  projection in the kinetic-energy metric).

Each is the body of a compiled loop as the simulator's (energies carried, the constants in
one vector, ``casadi.cse``), mapaccum over 1000 steps, called through ``Function.buffer``
from a rolling state; CPU time per step in interleaved rounds, best and median, and the
ratios to the floor measured in the same rounds: best over best, and the median of the
rounds' own ratios.

    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_step_variants.py [--rounds 9]
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

import casadi as ca
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
try:
    import gaussopt  # noqa: F401 (the one on the path: another checkout's to compare)
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(1, str(HERE.parent / "src"))

import bench_step as bs  # noqa: E402
from gaussopt.model.bodies import (  # noqa: E402
    NQ, NX, applied_forces, masses, model_symbols, null_space_kinematics, param_dict, platform_frame_state,
)
from gaussopt.model.graph import gauss_Z  # noqa: E402
from gaussopt.model.integrator import rk4  # noqa: E402

try:
    from gaussopt.model.loop import with_constants_apart  # noqa: E402
except ImportError:  # a library without it
    with_constants_apart = None
from gaussopt.problem import load_problem, resolve_problem  # noqa: E402
from gaussopt.simulation.simulator import Simulator  # noqa: E402

STEPS = 1000


def _solve_cramer(A, b):
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return ca.vertcat((A[1, 1] * b[0] - A[0, 1] * b[1]) / det, (A[0, 0] * b[1] - A[1, 0] * b[0]) / det)


def _literal_Z_data(xx, p, N, s, p_val):
    """H, g of eq. 5 as written, by automatic differentiation, its massless-coordinate
    branches fixed to the robot's masses p_val."""
    P = param_dict(p)
    Md = masses(P)
    Md_val = np.array(ca.Function("m", [p], [Md])(p_val)).ravel()
    F = applied_forces(xx[0:NQ], xx[NQ : 2 * NQ], xx[2 * NQ :], P, N, ca.DM.zeros(2), s)
    Xdd = ca.SX.sym("Xdd", Md.numel())
    terms = []
    for j in range(Md.numel()):
        if F[j].is_zero():
            terms.append(Md[j] * Xdd[j] ** 2)
        elif Md_val[j] > 0:
            terms.append(Md[j] * (Xdd[j] - F[j] / Md[j]) ** 2)
        else:
            terms.append(-2 * F[j] * Xdd[j])
    Z = 0.5 * ca.sum1(ca.vertcat(*terms))
    H, g = ca.hessian(Z, Xdd)
    return ca.densify(H), ca.substitute(g, Xdd, ca.DM.zeros(Md.numel()))


def variant_step(model, p_val, platform: bool, ad: bool):
    """The fast path's step written as described in the module docstring: (x, xr, U, p,
    grid, heights, s, h, dU) -> (x_next, xr_next, dE), flat road, no payload."""
    S = model_symbols(False)
    null_kin = null_space_kinematics(S)
    x, xr, U, p, s = S.x, ca.SX.sym("xr", 3), S.U, S.p, S.s
    grid, heights = ca.SX.sym("grid", model.road_points), ca.SX.sym("heights", model.road_points)
    h, dU = ca.SX.sym("h"), ca.SX.sym("dU", 2)
    P = S.P
    z2, z3, z6 = ca.DM.zeros(2), ca.DM.zeros(3), ca.DM.zeros(6)

    def rates(xx, rr, uu):
        qq, qqd, cc = xx[0:NQ], xx[NQ : 2 * NQ], xx[2 * NQ :]
        N, fb = model.loads(xx, rr, p, grid, heights, z6)[0:2]
        V = ca.cos(xx[2]) * xx[NQ] + ca.sin(xx[2]) * xx[NQ + 1]
        xq = platform_frame_state(xx) if platform else xx
        if ad:
            H, g = _literal_Z_data(xq, p, N, s, p_val)
        else:
            H, g = model.qp_slip(xq, p, N, z2, s, z3, ca.DM.ones(3), z6)[0:2]
        Tb, c = null_kin(xq[0:NQ], qqd[3:5], p, z6)[0:2]
        wd = _solve_cramer(ca.mtimes([Tb.T, H, Tb]), -ca.mtimes(Tb.T, ca.mtimes(H, c) + g))
        Tq, cq = null_kin(qq, qqd[3:5], p, z6)[2:4]
        didt = (uu - P["R"] * cc - P["n"] * P["c"] * qqd[3:5]) / P["L"]
        zr = ca.vertcat(rr[1], fb / (P["m1"] + P["mp"]), V)
        pw = model.power_slip(xx, uu, p, N, z2, s, z3, ca.DM.ones(3), z6)
        return ca.vertcat(qqd, ca.mtimes(Tq, wd) + cq, didt), zr, pw

    Um, Ue = U + 0.5 * h * dU, U + h * dU
    xn, xrn, dE = rk4(lambda xs, u: rates(*xs, u), (x, xr), h, (U, Um, Ue))
    Tn = null_kin(xn[0:NQ], xn[NQ + 3 : NQ + 5], p, z6)[2]
    xn = ca.vertcat(xn[0:NQ], ca.mtimes(Tn, xn[NQ + 3 : NQ + 5]), xn[2 * NQ :])
    return ca.Function("variant", [x, xr, U, p, grid, heights, s, h, dU], [xn, xrn, dE],
                       list(bs.CHUNK_IN), ["x_next", "xr_next", "dE"])


def library_step(model, energy=True, kkt=False):
    """Model.step_rolling (or Model.step at sigma = slip = 0) with the inputs of variant_step."""
    fn = model.step if kkt else model.step_rolling
    sym = {k: ca.SX.sym(k, fn.size1_in(k)) for k in bs.CHUNK_IN}
    xn, xrn, dE = fn(sym["x"], sym["xr"], sym["U"], sym["p"], sym["grid"], sym["heights"], ca.DM.zeros(2),
                     sym["s"], ca.DM.zeros(3), ca.DM.ones(3), sym["h"], sym["dU"], ca.DM.zeros(18))
    if not energy:
        dE = ca.DM.zeros(dE.shape)
    return ca.Function("library", [sym[k] for k in bs.CHUNK_IN], [xn, xrn, dE], list(bs.CHUNK_IN),
                       ["x_next", "xr_next", "dE"])


def loop_body(step, cse=True):
    """``step`` as the body of the simulator's compiled loop: (x, xr, E, U, dU, c) ->
    (x_next, xr_next, E_next), c = (p, grid, heights, s, h)."""
    n_p, n = step.size1_in("p"), step.size1_in("grid")
    x, xr, E = ca.SX.sym("x", NX), ca.SX.sym("xr", 3), ca.SX.sym("E", step.size1_out(2))
    U, dU = ca.SX.sym("U", 2), ca.SX.sym("dU", 2)
    c = ca.SX.sym("c", n_p + 2 * n + 3)
    p, grid, heights = c[0:n_p], c[n_p : n_p + n], c[n_p + n : n_p + 2 * n]
    s, h = c[n_p + 2 * n : n_p + 2 * n + 2], c[n_p + 2 * n + 2]
    xn, xrn, dE = step(x, xr, U, p, grid, heights, s, h, dU)
    outs = [xn, xrn, E + dE]
    return ca.Function("body", [x, xr, E, U, dU, c], ca.cse(outs) if cse else outs,
                       ["x", "xr", "E", "U", "dU", "c"], ["x_next", "xr_next", "E_next"])


def states_after(body, args, n, carried=3):
    """x, xr, E (and the body's other outputs) after each of n steps (rows: entries;
    columns: steps), by CasADi's VM."""
    chunk = body.mapaccum("c", n, list(range(carried)), list(range(carried)))
    out = chunk(*[args[k] for k in chunk.name_in()])
    return np.vstack([np.array(v) for v in out])


HOISTED = "  library with the constants' own subexpressions once per c"


def hoisted_body(body):
    """``body`` (a :func:`loop_body`) with the subexpressions of its constant vector c alone
    taken out (``gaussopt.model.loop.with_constants_apart``, as ``hoisted_loop`` does for
    the simulator's loop): (body with c extended by k, c -> k)."""
    ins = body.sx_in()
    c = ins[body.index_in("c")]
    ck, outs, parts = with_constants_apart(body.call(ins), c)
    ins_k = [v if nm != "c" else ck for nm, v in zip(body.name_in(), ins)]
    return (ca.Function("hoisted", ins_k, outs, body.name_in(), body.name_out()), ca.Function("k", [c], [parts]))


def simulator_loops(model, p):
    """The simulator's flat loop bodies, with and without the row vector, as it compiles
    them (``hoisted_loop`` where the library has it, else ``loop_step``): label -> (body,
    the constants Function of its extended c or None)."""
    try:
        from gaussopt.model.loop import hoisted_loop, loop_step
    except ImportError:
        try:
            from gaussopt.model.loop import loop_step
        except ImportError:
            return {}
        hoisted_loop = None
    out = {}
    for rows, label in ((True, "simulator's loop with the row vector"), (False, "simulator's lean loop (peaks)")):
        if hoisted_loop is not None:
            out[label] = hoisted_loop(model, p, rows=rows)
        else:
            out[label] = (loop_step(model, p, rows=rows), None)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=9, help="interleaved timing rounds (best and median)")
    ap.add_argument("--quick", action="store_true", help="64 steps per call, 5 rounds (a smoke test)")
    args = ap.parse_args(argv)
    n = 64 if args.quick else STEPS
    rounds = 5 if args.quick else max(args.rounds, 5)
    problem = load_problem(resolve_problem("seed_turn"))
    sim = Simulator(problem.robot)
    m, p = sim.model, sim.p
    variants = {
        "KKT: model.step, joints eliminated, closed-form KKT solve": library_step(m, kkt=True),
        "world frame, H and g by AD of eq. 5": variant_step(m, p, platform=False, ad=True),
        "world frame, H and g written out": variant_step(m, p, platform=False, ad=False),
        "platform frame, H and g by AD of eq. 5": variant_step(m, p, platform=True, ad=True),
        "platform frame, H and g written out": variant_step(m, p, platform=True, ad=False),
        "library: platform frame, H, g written out, shared 2x2 inverse": library_step(m),
    }
    bodies = {k: loop_body(f) for k, f in variants.items()}
    lib = "library: platform frame, H, g written out, shared 2x2 inverse"
    bodies["  library without casadi.cse"] = loop_body(variants[lib], cse=False)
    bodies["  library without the energies (dE = 0)"] = loop_body(library_step(m, energy=False))
    extended = {}  # label -> the constants Function of a body whose c is extended by it
    if with_constants_apart is not None:
        bodies[HOISTED], extended[HOISTED] = hoisted_body(bodies[lib])
    loops = simulator_loops(m, p)
    bodies.update({k: v[0] for k, v in loops.items()})
    extended.update({k: v[1] for k, v in loops.items() if v[1] is not None})
    kw = bs._point(sim, n)
    U = np.full((2, n), 12.0)
    U[1, n // 3 :] = 6.0
    run = {**kw, "E": np.zeros(6), "U": U, "dU": np.zeros((2, n))}
    ref = states_after(bodies[lib], run, n)
    scale = np.maximum(np.abs(ref).max(axis=1), 1e-300)
    fl = bs.Eq14.casadi_rk4()
    calls = {"eq. 14 RK4 closed form (floor)": (bs.Buffered(bs.compile_chunk(fl, n, "variants_floor", (0,))[0]),
                                                [np.zeros(9), np.full((2, n), 12.0), bs.Eq14(sim.robot).p,
                                                 np.ones(2), bs.DT], fl.n_instructions(), None)}
    for i, (label, body) in enumerate(bodies.items()):
        carried = (0, 1, 2, 3) if "acc" in body.name_in() else (0, 1, 2)
        fn = bs.compile_chunk(body, n, f"variants_{i}", carried)[0]
        kw_i = dict(kw, E=np.zeros(6), acc=np.array([0.0, 0.0] + [-1.0] * 10 + [-1.0]))
        if label in extended:  # c followed by the constants computed from it
            kw_i["c"] = np.concatenate([kw["c"], np.array(extended[label](kw["c"])).ravel()])
        run_i = dict(run, **{k: kw_i[k] for k in ("c", "acc")})
        rows_compared = slice(0, NX + 3) if "energies" in label else slice(None)  # x, xr (and E)
        got = states_after(body, run_i, n, len(carried))[: ref.shape[0]]
        diff = float((np.abs(got - ref).max(axis=1) / scale)[rows_compared].max())
        calls[label] = (bs.Buffered(fn), [kw_i[k] for k in fn.name_in()], body.n_instructions(), diff)
    times = {k: [] for k in calls}
    for _ in range(rounds):
        for label, (call, a, _, _) in calls.items():
            times[label].append(bs._cpu_cost(call, a) / n)
    floor = next(iter(calls))
    fb = min(times[floor])
    ni = calls[floor][2]
    rows = []
    for label, (_, _, ins, diff) in calls.items():
        b, med = min(times[label]), float(np.median(times[label]))
        mr = float(np.median(np.array(times[label]) / np.array(times[floor])))  # the rounds' own ratios
        rows.append([label, ins, ins / ni, b * 1e6, med * 1e6, b / fb, mr,
                     "-" if diff is None else f"{diff:.1e}"])
    bs.print_table(f"The step's formulations against the floor ({n} steps per call, CPU time, {rounds} rounds)",
                   ["variant", "instructions", "x floor", "best us/step", "median us/step", "best x floor",
                    "median x floor", f"states vs library ({n} steps)"],
                   rows, ["g", "g", "ratio", "s", "s", "ratio", "ratio", "g"],
                   note="states vs library: max over the states, the road state and the energies (x and xr\n"
                        "alone for the row without energies) of |a - b| / max |b| over the steps; the KKT\n"
                        "step projects onto eq. 2 in another metric.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
