#!/usr/bin/env python
"""Speed and peers (issue 6): gaussopt's step QP beside MuJoCo, SciPy and the closed-form floor.

Sections (``--sections``, default all):

- ``step``      steps per second on the seed_turn robot, RK4, dt = 1 ms, 5 s and 60 s runs
                (60 s repeats the seed's 5 s voltage pattern): gaussopt ``Simulator.run``,
                MuJoCo (``mj_step`` loop and ``mujoco.rollout``; RK4, Euler, implicitfast),
                eq. 14 by ``scipy.integrate.solve_ivp`` (LSODA, RK45 at rtol 1e-8) and as a
                compiled CasADi RK4 (the floor). Ratios are against gaussopt in the same run; "cost x
                floor" is the floor's rate over the row's (the issue's target: <= 3 for Simulator.run).
- ``floor``     the issue's bar for the step, like with like: the library's step function
                without the row vector of the reactions against the compiled eq. 14 RK4,
                instructions and interleaved timed calls (best and median), ratios to the
                floor (target <= 2). The profile section prints the same table.
- ``accuracy``  for the 5 s seed runs, the largest deviation of V, Omega and heading from eq. 14
                integrated by DOP853 at rtol 1e-12; MuJoCo's slip velocities.
- ``profile``   where ``Simulator.run`` spends its time: compiled chunk calls, Python
                bookkeeping, the friction-event slow path, reactions; instruction counts;
                chunk size; a null-space step QP and a vectorised run loop written here as
                prototypes of what the library could do.
- ``optimizer`` figure-eight solve time and iterations for N = 25 ... 800 per scheme (needs
                ``gaussopt.optimal``).
- ``ensemble``  a pointer: ``scripts/bench_ensemble.py`` measures the 1000 rough-road runs.
- ``startup``   ``gaussopt simulate seed_turn`` as a whole process, cold and warm compile
                cache, and its breakdown: import, graph build, compile, stepping, writing.

All methods in the step and accuracy tables simulate the same physics: the seed robot with
rolling friction delta = 0 (MuJoCo has no eq. 16 stick/breakaway); gaussopt is also timed on the
shipped problem as it is (delta = 1 mm). Timings are the best of ``--repeats`` runs, warm (every
model built and compiled before the clock starts), taken round robin over the rows so that a
change of the machine's load hits every row alike. Rows marked ``proto:`` run code written in this
script (a null-space solve of the same step QP, a vectorised run loop, ``Function.buffer`` calls):
measurements of what the library could gain, not the library.

Run from the repository root::

    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_step.py            # full, ~3 min
    OMP_NUM_THREADS=1 PYTHONPATH=src python scripts/bench_step.py --quick    # tiny sizes
    ... --json bench.json                                                    # dump the numbers

MuJoCo is optional (``pip install .[bench]``); without it its rows are skipped.
"""

from __future__ import annotations

import argparse
import cProfile
import importlib
import importlib.util
import json
import math
import os
import platform
import pstats
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
try:
    import gaussopt  # noqa: F401
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(0, str(HERE.parent / "src"))
    import gaussopt  # noqa: F401

import casadi as ca

import mjcf
from gaussopt.problem import InitialState, VoltageSchedule, load_problem, resolve_problem
from gaussopt.simulation.simulator import Simulator, initial_vector

DT = 1e-3
SECTIONS = ("step", "floor", "accuracy", "profile", "optimizer", "ensemble", "startup")
SEED_PERIOD = 5.0
"""The seed schedule (12/12 V for 2 s, then 12/6 V for 3 s) is repeated with this period."""
SCIPY_RTOL, SCIPY_ATOL = 1e-8, 1e-10
EXACT_RTOL, EXACT_ATOL = 1e-12, 1e-12
FLOOR_CHUNK = 1000
"""Steps per call of the compiled eq. 14 floor."""


class NotAvailable(RuntimeError):
    """A row or section that cannot run with the installed packages or library version."""


# =============================================================================================
# The problem
# =============================================================================================


def seed_schedule(duration: float, base: VoltageSchedule) -> VoltageSchedule:
    """The seed's voltage knots repeated every SEED_PERIOD seconds up to ``duration``."""
    times, u1, u2 = [], [], []
    t0 = 0.0
    while t0 < duration - 1e-12:
        for t, a, b in zip(base.times, base.U1, base.U2):
            if t0 + t < duration - 1e-12:
                times.append(t0 + t)
                u1.append(a)
                u2.append(b)
        t0 += SEED_PERIOD
    return VoltageSchedule(times=tuple(times), U1=tuple(u1), U2=tuple(u2), hold=base.hold)


def voltage_grid(schedule: VoltageSchedule, t: np.ndarray) -> np.ndarray:
    """schedule.at for a whole grid at once (n, 2)."""
    times = np.asarray(schedule.times, dtype=float)
    U = np.column_stack([schedule.U1, schedule.U2]).astype(float)
    if schedule.hold == "linear":
        return np.column_stack([np.interp(t, times, U[:, 0]), np.interp(t, times, U[:, 1])])
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, None)
    return U[k]


def slope_grid(schedule: VoltageSchedule, t: np.ndarray) -> np.ndarray:
    """schedule.slope for a whole grid (n, 2) [V/s]."""
    if schedule.hold != "linear":
        return np.zeros((len(t), 2))
    times = np.asarray(schedule.times, dtype=float)
    U = np.column_stack([schedule.U1, schedule.U2]).astype(float)
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, None)
    slope = np.zeros((len(times), 2))
    slope[:-1] = np.diff(U, axis=0) / np.diff(times)[:, None]
    return slope[k]


class Context:
    """Everything built once: the problem, gaussopt simulators, the eq. 14 coefficients."""

    def __init__(self, args):
        self.args = args
        self.problem = load_problem(resolve_problem("seed_turn"))
        self.robot_seed = self.problem.robot
        self.robot = replace(self.robot_seed, rolling_friction=0.0)
        t0 = time.perf_counter()
        self.sim = Simulator(self.robot)  # builds and compiles (or loads) the step chunk
        self.setup_s = time.perf_counter() - t0
        self.sim_seed = Simulator(self.robot_seed, model=self.sim.model, qp=self.sim.qp)
        self.model = self.sim.model
        self.eq14 = Eq14(self.robot)
        self._exact: dict = {}

    def schedule(self, duration):
        return seed_schedule(duration, self.problem.voltages)

    def prototypes(self):
        """Run loops written here as prototypes of library changes, label -> (FastLoop, note).
        Built and compiled once."""
        if getattr(self, "_protos", None) is None:
            gs = importlib.import_module("gaussopt.simulation.steploop")
            big = self.args.proto_chunk
            self._protos, self.proto_compile_s = {}, {}
            specs = [("lib", gs.CHUNK, False, {}), ("lib", big, True, {}), ("ns", big, True, {}),
                     ("ns", big, True, {"road": False})]
            for kind, n, buffered, opts in specs:
                try:
                    step = rolling_step(self.model) if kind == "lib" else nullspace_step(self.model, **opts)
                    fn, cs = compile_chunk(step, n, "bench_lib_step" if kind == "lib" else "bench_ns_step")
                except NotAvailable as exc:
                    print(f"   (prototype {kind}/{n} not available: {exc})")
                    continue
                what = "library model.step" if kind == "lib" else (
                    "null-space step QP" + (", flat road" if opts.get("road") is False else ""))
                how = "vectorised loop" + (" + buffer calls" if buffered else "")
                label = f"proto: {what}, {how}, chunk {n}"
                self.proto_compile_s[label] = cs
                call = Buffered(fn) if buffered else fn
                self._protos[label] = (FastLoop(self.sim, call, n), "scripts/ only")
                if kind == "ns" and not opts:
                    self._protos[f"proto: {what}, {how}, seed delta=1mm"] = (
                        FastLoop(self.sim_seed, call, n), "slow path: Simulator.advance")
        return self._protos

    def grid(self, duration):
        n = int(round(duration / DT))
        return np.arange(n + 1) * DT

    def exact(self, duration):
        """Eq. 14 by DOP853 at rtol 1e-12 on the 1 ms grid: (n + 1, 9)."""
        if duration not in self._exact:
            self._exact[duration] = self.eq14.integrate_scipy(
                self.schedule(duration), self.grid(duration), "DOP853", EXACT_RTOL, EXACT_ATOL)[0]
        return self._exact[duration]


def timed(fn, repeats):
    """Best wall time of ``repeats`` calls, and the last result."""
    best, out = math.inf, None
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


# =============================================================================================
# Eq. 14, closed form: NumPy right-hand side (SciPy) and a compiled CasADi RK4 (the floor)
# =============================================================================================


class Eq14:
    """Eq. 14 with m, J from the bodies (README "How it works") and (l/r) in the friction term of
    the Omega equation. State y = (x, y, psi, phi1, phi2, V, Omega, i1, i2)."""

    def __init__(self, robot):
        pl, w, mo = robot.platform, robot.wheels, robot.motors
        self.m, self.J = robot.m, robot.J
        self.m1, self.a, self.l, self.r = pl.mass, pl.com_offset, w.half_track, w.radius
        self.n, self.c, self.R, self.L = mo.gear_ratio, mo.constant, mo.resistance, mo.inductance
        self.mu_n, self.mu_b, self.delta = robot.resistance_linear, robot.resistance_angular, robot.rolling_friction
        self.N = np.array(robot.static_loads()[:2])
        # p for the CasADi version: (m, J, m1 a, l, r, n c, R, L, mu_n, mu_b, delta N1, delta N2)
        self.p = np.array([self.m, self.J, self.m1 * self.a, self.l, self.r, self.n * self.c, self.R, self.L,
                           self.mu_n, self.mu_b, self.delta * self.N[0], self.delta * self.N[1]])

    def rhs(self, t, y, U1, U2):
        _, _, psi, _, _, V, Om, i1, i2 = y
        nc, r, l = self.n * self.c, self.r, self.l
        w1, w2 = (V + l * Om) / r, (V - l * Om) / r
        Vd = (nc / r * (i1 + i2) - self.mu_n * V + self.m1 * self.a * Om * Om) / self.m
        Od = (nc * l / r * (i1 - i2) - self.mu_b * Om - self.m1 * self.a * V * Om) / self.J
        return np.array([V * math.cos(psi), V * math.sin(psi), Om, w1, w2, Vd, Od,
                         (U1 - self.R * i1 - nc * w1) / self.L, (U2 - self.R * i2 - nc * w2) / self.L])

    def integrate_scipy(self, schedule, t, method, rtol, atol):
        """solve_ivp piecewise between the voltage switches (zero-order hold), evaluated on the
        grid t. Returns (Y (n, 9), number of right-hand-side evaluations)."""
        from scipy.integrate import solve_ivp

        if self.delta != 0.0:
            raise ValueError("the SciPy eq. 14 has no stick/breakaway: use delta = 0")
        edges = [*schedule.times, float(t[-1])]
        y0 = np.zeros(9)
        Y = np.empty((len(t), 9))
        Y[0] = y0
        nfev = 0
        for k in range(len(schedule.times)):
            t0, t1 = edges[k], edges[k + 1]
            if t1 <= t0:
                continue
            sel = np.flatnonzero((t > t0 + 1e-12) & (t <= t1 + 1e-12))
            sol = solve_ivp(self.rhs, (t0, t1), y0, method=method, rtol=rtol, atol=atol,
                            t_eval=t[sel], args=(schedule.U1[k], schedule.U2[k]))
            if not sol.success:
                raise RuntimeError(f"solve_ivp {method}: {sol.message}")
            Y[sel] = sol.y.T
            y0 = Y[sel[-1]] if len(sel) and abs(t[sel[-1]] - t1) < 1e-12 else sol.y[:, -1]
            nfev += sol.nfev
        return Y, nfev

    @staticmethod
    def casadi_rk4():
        """One RK4 step of eq. 14 as a casadi Function (y (9,), U (2,), p (12,), s (2,), h) -> y.
        The rolling friction -delta N_k s_k of a rolling wheel is kept as an input (s), as in
        gaussopt's fast path, so that the floor does the same work per step."""
        y = ca.SX.sym("y", 9)
        U = ca.SX.sym("U", 2)
        p = ca.SX.sym("p", 12)
        s = ca.SX.sym("s", 2)
        h = ca.SX.sym("h")
        m, J, m1a, l, r, nc, R, L, mu_n, mu_b, b1, b2 = (p[k] for k in range(12))

        def f(yy):
            psi, V, Om, i1, i2 = yy[2], yy[5], yy[6], yy[7], yy[8]
            w1, w2 = (V + l * Om) / r, (V - l * Om) / r
            M1, M2 = -b1 * s[0], -b2 * s[1]
            Vd = (nc / r * (i1 + i2) - mu_n * V + (M1 + M2) / r + m1a * Om * Om) / m
            Od = (nc * l / r * (i1 - i2) - mu_b * Om + l / r * (M1 - M2) - m1a * V * Om) / J
            return ca.vertcat(V * ca.cos(psi), V * ca.sin(psi), Om, w1, w2, Vd, Od,
                              (U[0] - R * i1 - nc * w1) / L, (U[1] - R * i2 - nc * w2) / L)

        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        return ca.Function("eq14_rk4", [y, U, p, s, h], [y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)],
                           ["y", "U", "p", "s", "h"], ["y_next"])


def compile_chunk(step: ca.Function, n: int, name: str, carried=(0, 1)) -> tuple[ca.Function, float]:
    """``step`` mapped over n steps with mapaccum (inputs/outputs ``carried`` accumulated) and
    compiled with gaussopt's on-disk cache. Returns the compiled Function and the seconds it
    took (C compile, or load from the cache)."""
    from gaussopt.model.compiled import compiled

    t0 = time.perf_counter()
    chunk = step.mapaccum(f"{name}_chunk", n, list(carried), list(carried))
    fn = compiled([chunk], f"{name}_{n}")[chunk.name()]
    return fn, time.perf_counter() - t0


class Buffered:
    """Call a casadi Function through ``Function.buffer()``: inputs and outputs live in NumPy
    arrays that CasADi reads and writes in place, so a call costs well under a microsecond
    instead of the ~20-70 us of a normal Python call (argument conversion to DM and back, which
    for a chunk's 12 x n outputs also goes element by element). Inputs given with one column are
    broadcast over the Function's columns (as a normal call of a mapped Function does).
    Returns the outputs as (rows, cols) views, valid until the next call."""

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self.buf, self.trigger = fn.buffer()
        self.shape_in = [(fn.size1_in(i), fn.size2_in(i)) for i in range(fn.n_in())]
        self.shape_out = [(fn.size1_out(j), fn.size2_out(j)) for j in range(fn.n_out())]
        if any(fn.nnz_in(i) != a * b for i, (a, b) in enumerate(self.shape_in)) or \
                any(fn.nnz_out(j) != a * b for j, (a, b) in enumerate(self.shape_out)):
            raise ValueError(f"{fn.name()}: Buffered needs dense inputs and outputs")
        self.ins = [np.zeros(a * b) for a, b in self.shape_in]
        self.outs = [np.zeros(a * b) for a, b in self.shape_out]
        for i, a in enumerate(self.ins):
            self.buf.set_arg(i, memoryview(a))
        for j, o in enumerate(self.outs):
            self.buf.set_res(j, memoryview(o))
        self.views_in = [a.reshape(c, r).T for a, (r, c) in zip(self.ins, self.shape_in)]  # column-major
        self.views_out = [o.reshape(c, r).T for o, (r, c) in zip(self.outs, self.shape_out)]

    def __call__(self, *args):
        for view, v in zip(self.views_in, args):
            v = np.asarray(v, dtype=float)
            view[...] = v.reshape(-1, 1) if v.ndim == 1 else v
        self.trigger()
        return self.views_out


def chunk_loop(call, x0, Ugrid, chunk: int):
    """Drive a compiled chunk over a run from Python with vectorised bookkeeping.
    ``call(x, U (2, chunk)) -> X (nx, chunk)``; returns X (n + 1, nx)."""
    nsteps = len(Ugrid) - 1
    X = np.empty((nsteps + 1, len(x0)))
    X[0] = x0
    x = x0
    k = 0
    while k < nsteps:
        m = min(chunk, nsteps - k)
        U = Ugrid[k : k + chunk]
        if len(U) < chunk:
            U = np.vstack([U, np.repeat(U[-1:], chunk - len(U), axis=0)])
        Xc = np.asarray(call(x, U.T))
        X[k + 1 : k + 1 + m] = Xc[:, :m].T
        x = Xc[:, m - 1].copy()
        k += m
    return X


class Floor:
    """The compiled closed-form eq. 14 RK4 (mapaccum over FLOOR_CHUNK steps)."""

    def __init__(self, ctx, chunk=FLOOR_CHUNK):
        self.ctx, self.chunk_n = ctx, chunk
        self.step = Eq14.casadi_rk4()
        fn, self.compile_s = compile_chunk(self.step, chunk, "bench_eq14_rk4", carried=(0,))
        self.fn = Buffered(fn)
        self.p = ctx.eq14.p
        self.s = np.ones(2)

    def run(self, duration):
        t = self.ctx.grid(duration)
        Ug = voltage_grid(self.ctx.schedule(duration), t)
        return chunk_loop(lambda x, U: self.fn(x, U, self.p, self.s, DT)[0], np.zeros(9), Ug, self.chunk_n)


# =============================================================================================
# Prototype: the step QP solved by null-space elimination, and a vectorised run loop
# =============================================================================================


CHUNK_IN = ("x", "xr", "U", "p", "grid", "heights", "s", "h", "dU")
"""Inputs of the fast-path steps written here: the library's step with sigma = 0 (no wheel
stuck) and no slip, s the rolling wheels' spin signs. Outputs (x_next, xr_next, dE)."""


def nullspace_step(model, cse: bool = True, road: bool = True, energy: bool = True, projection: bool = True):
    """The step of ``model.step`` on its fast path (no wheel stuck, no slip), with the step QP
    solved in the null space of its constraints instead of by a symbolic 10 x 10 KKT solve.

    Same Z, same bodies, same road: H and g (the masses and the applied forces) come from
    ``model.qp``, the normal loads and the suspension force from ``model.loads`` at every
    stage, the bodies' positions from ``gaussopt.model.body_positions``. The motions that the
    joints and eq. 2 allow are Xd = Jb(q) T(q) w with w = (phi1', phi2') and T the 5 x 2 map of
    eq. 4 (w -> qdot), so Xdd = Tb w' + c with Tb = Jb T (11 x 2) and the drift
    c = d(Tb w)/dq qdot. Minimising Z over w' is a 2 x 2 solve, (Tb' H Tb) w' = -Tb' (H c + g);
    the multipliers (reactions) are not needed to step, and follow from the KKT Function at
    the output rows. The projection onto eq. 2 in the kinetic-energy metric is
    qd' = T (T' M T)^-1 T' M qd. ``cse``: casadi.cse over the whole step. ``road``, ``energy``,
    ``projection`` False drop the road loads (static N), the energy quadrature (dE = 0) and the
    projection: only to measure what each costs.
    Returns a Function with inputs CHUNK_IN, or raises NotAvailable.
    """
    from gaussopt.model.graph import body_positions
    from gaussopt.problem.robot import PARAM_NAMES

    try:
        from gaussopt.problem.robot import static_loads
    except ImportError as exc:
        raise NotAvailable("gaussopt.problem.robot.static_loads missing (an older gaussopt)") from exc
    x = ca.SX.sym("x", 12)
    xr = ca.SX.sym("xr", 3)
    U = ca.SX.sym("U", 2)
    p = ca.SX.sym("p", len(PARAM_NAMES))
    rp = getattr(model, "road_points", None)
    if rp is None:
        raise NotAvailable("this model has no road table (an older gaussopt)")
    grid = ca.SX.sym("grid", rp)
    heights = ca.SX.sym("heights", rp)
    s = ca.SX.sym("s", 2)
    h = ca.SX.sym("h")
    dU = ca.SX.sym("dU", 2)
    sig0 = ca.DM.zeros(2)
    P = {name: p[k] for k, name in enumerate(PARAM_NAMES)}
    # Functions called by input name: inputs a later model version adds get CasADi's default (0)
    def loads(xx, rr):
        o = model.loads(x=xx, xr=rr, p=p, grid=grid, heights=heights)
        return o["N"], o["F_b"]

    def qp_Hg(xx, N):
        o = model.qp(x=xx, p=p, N=N, sigma=sig0, s=s)
        return o["H"], o["g"]

    def power(xx, uu, N):
        return model.power(x=xx, U=uu, p=p, N=N, sigma=sig0, s=s)["P"]

    def mass_matrix(q):
        return model.mass_matrix(q=q, p=p)["Mbar"]

    try:
        N0 = loads(x, xr)[0]
        qp_Hg(x, N0)
        power(x, U, N0)
        mass_matrix(x[0:5])
        body_positions(x[0:5], P)
    except Exception as exc:  # another model version
        raise NotAvailable(f"model Functions changed ({str(exc).splitlines()[-1][:80]})") from exc

    # kinematics of the allowed motions, as a Function of (q, w, p)
    qs, w = ca.SX.sym("q", 5), ca.SX.sym("w", 2)
    psi, l, r = qs[2], P["l"], P["r"]
    T = ca.horzcat(*[ca.vertcat(0.5 * r * ca.cos(psi), 0.5 * r * ca.sin(psi), sg * 0.5 * r / l, e1, e2)
                     for sg, e1, e2 in ((1, 1, 0), (-1, 0, 1))])
    qdot = ca.mtimes(T, w)
    Xd = ca.mtimes(ca.jacobian(body_positions(qs, P), qs), qdot)
    Tb = ca.jacobian(Xd, w)
    c = ca.mtimes(ca.jacobian(Xd, qs), qdot)
    cq = ca.mtimes(ca.jacobian(qdot, qs), qdot)
    kin = ca.Function("kin", [qs, w, p], [Tb, c, T, cq])

    def solve2(A, b):
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        return ca.vertcat((A[1, 1] * b[0] - A[0, 1] * b[1]) / det, (A[0, 0] * b[1] - A[1, 0] * b[0]) / det)

    N_static = ca.vertcat(*static_loads([P[k] for k in PARAM_NAMES])[:2]) if not road else None

    def rates(xx, rr, uu):
        q, qd, cur = xx[0:5], xx[5:10], xx[10:12]
        N, Fb = loads(xx, rr) if road else (N_static, 0.0)
        H, g = qp_Hg(xx, N)
        Tb_, c_, T_, cq_ = kin(q, qd[3:5], p)
        wd = solve2(ca.mtimes([Tb_.T, H, Tb_]), -ca.mtimes(Tb_.T, ca.mtimes(H, c_) + g))
        qdd = ca.mtimes(T_, wd) + cq_
        didt = (uu - P["R"] * cur - P["n"] * P["c"] * qd[3:5]) / P["L"]  # eq. 14, rows 3-4
        V = ca.cos(q[2]) * qd[0] + ca.sin(q[2]) * qd[1]
        pw = power(xx, uu, N) if energy else ca.DM.zeros(model.power.size1_out(0))
        return ca.vertcat(qd, qdd, didt), ca.vertcat(rr[1], Fb / P["m1"], V), pw

    def project(xx):
        q, qd = xx[0:5], xx[5:10]
        T_ = kin(q, qd[3:5], p)[2]
        MT = ca.mtimes(mass_matrix(q), T_)
        return ca.vertcat(q, ca.mtimes(T_, solve2(ca.mtimes(T_.T, MT), ca.mtimes(MT.T, qd))), xx[10:12])

    Um, Ue = U + 0.5 * h * dU, U + h * dU
    k1, r1, p1 = rates(x, xr, U)
    k2, r2, p2 = rates(x + 0.5 * h * k1, xr + 0.5 * h * r1, Um)
    k3, r3, p3 = rates(x + 0.5 * h * k2, xr + 0.5 * h * r2, Um)
    k4, r4, p4 = rates(x + h * k3, xr + h * r3, Ue)
    xn = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    xn = project(xn) if projection else xn
    xrn = xr + h / 6 * (r1 + 2 * r2 + 2 * r3 + r4)
    dE = h / 6 * (p1 + 2 * p2 + 2 * p3 + p4)
    if cse:
        xn, xrn, dE = ca.cse([xn, xrn, dE])
    return ca.Function("ns_step", [x, xr, U, p, grid, heights, s, h, dU], [xn, xrn, dE], list(CHUNK_IN),
                       ["x_next", "xr_next", "dE"])


def rolling_step(model):
    """model.step restricted to its fast path, with inputs CHUNK_IN and outputs
    (x_next, xr_next, dE): sigma = 0, no slip (the inputs this script does not know must not
    exist, else NotAvailable)."""
    rp = getattr(model, "road_points", None)
    if rp is None:
        raise NotAvailable("this model has no road table (an older gaussopt)")
    sym = {"x": ca.SX.sym("x", 12), "xr": ca.SX.sym("xr", 3), "U": ca.SX.sym("U", 2),
           "p": ca.SX.sym("p", model.step.size1_in("p")), "grid": ca.SX.sym("grid", rp),
           "heights": ca.SX.sym("heights", rp), "s": ca.SX.sym("s", 2), "h": ca.SX.sym("h"),
           "dU": ca.SX.sym("dU", 2)}
    out = model.step(**_step_kwargs(model, **sym))
    return ca.Function("lib_step", [sym[k] for k in CHUNK_IN], [out["x_next"], out["xr_next"], out["dE"]],
                       list(CHUNK_IN), ["x_next", "xr_next", "dE"])


def _step_kwargs(model, **given):
    """Keyword inputs of model.step: ``given``, the neutral friction state, and CasADi's default
    (0) for any input this script does not know (printed once)."""
    names = model.step.name_in()
    kw = {"sigma": np.zeros(2), "slip": np.zeros(3), "vs": np.ones(3)}
    kw.update(given)
    if any(k not in model.step.name_out() for k in ("x_next", "xr_next", "dE")):
        raise NotAvailable(f"model.step changed: outputs {model.step.name_out()}")
    unknown = [n for n in names if n not in kw]
    if unknown and not _WARNED_INPUTS.intersection(unknown):
        _WARNED_INPUTS.update(unknown)
        print(f"   (model.step inputs {unknown} left at 0 by this script)")
    return {k: v for k, v in kw.items() if k in names}


_WARNED_INPUTS: set = set()


def model_step_rolling(model, **given):
    """model.step on its fast path at a numeric point: (x_next, xr_next, dE)."""
    out = model.step(**_step_kwargs(model, **given))
    return tuple(np.array(out[k]).ravel() for k in ("x_next", "xr_next", "dE"))


def accepted(x, Xc, s, has_friction):
    """As gaussopt.simulation.simulator.Simulator._accepted: leading steps that are finite and in which no
    rolling wheel's spin rate reaches zero."""
    bad = ~np.all(np.isfinite(Xc), axis=0)
    if has_friction:
        prev = np.column_stack([x[8:10], Xc[8:10, :-1]])
        bad |= ((s[:, None] * Xc[8:10] <= 0.0) & (Xc[8:10] != prev)).any(axis=0)
    idx = np.flatnonzero(bad)
    return int(idx[0]) if len(idx) else Xc.shape[1]


class FastLoop:
    """A run loop with the bookkeeping of Simulator.run vectorised: voltages for the whole grid
    at once, chunk results copied by slices, energies by cumsum. Steps that need the slow path
    (a wheel stuck, a switch inside the step, a friction event) go to Simulator.advance, as in
    the library. ``chunk_fn`` takes CHUNK_IN (U, dU as (2, chunk)) and returns (X, XR, dE).
    Flat road, no wheel slip, no load change (what the benchmark runs)."""

    def __init__(self, sim, chunk_fn, chunk):
        self.sim, self.fn, self.chunk = sim, chunk_fn, chunk
        self.slow_steps = 0
        self.calls = 0

    def run(self, initial, schedule, duration, dt=DT):
        sim = self.sim
        if getattr(sim, "slip_model", False):
            raise NotAvailable("the prototype loop has no wheel slip")
        nsteps = int(round(duration / dt))
        t = np.arange(nsteps + 1) * dt
        tol = 1e-9 * dt
        nudge = 0.0 if schedule.hold == "linear" else tol
        Ug = voltage_grid(schedule, t + nudge)
        dUg = slope_grid(schedule, t + tol)
        X = np.empty((nsteps + 1, 12))
        XR = np.zeros((nsteps + 1, 3))
        E = None
        x = initial_vector(initial, sim.robot)
        xr = np.zeros(3)
        mode = (np.array([0.0, 0.0, 1.0, 1.0, 1.0]),
                np.concatenate([np.where(x[8:10] >= 0, 1.0, -1.0), np.ones(3)]))
        try:
            mode = sim.decide(x, xr, mode)
        except TypeError as exc:
            raise NotAvailable(f"Simulator.decide changed ({exc})") from exc
        X[0] = x
        breaks = np.array(schedule.breakpoints(), dtype=float)
        split = np.zeros(nsteps + 1, dtype=bool)
        for tb in breaks:
            j = int(math.floor(tb / dt))
            if 0 <= j < nsteps and t[j] + tol < tb < t[j + 1] - tol:
                split[j] = True
        events: list = []
        self.slow_steps = self.calls = 0
        n, k = self.chunk, 0
        while k < nsteps:
            s = mode[1][:2]
            if not np.any(mode[0][:2] > 0) and not split[k]:
                m = min(n, nsteps - k)
                nxt = np.flatnonzero(split[k : k + m])
                m = int(nxt[0]) if len(nxt) else m
                U, dU = Ug[k : k + n], dUg[k : k + n]
                if len(U) < n:
                    pad = n - len(U)
                    U = np.vstack([U, np.repeat(U[-1:], pad, axis=0)])
                    dU = np.vstack([dU, np.repeat(dU[-1:], pad, axis=0)])
                Xc, XRc, dEc = self.fn(x, xr, U.T, sim.p, sim.grid, sim.heights, s, dt, dU.T)
                Xc, XRc, dEc = np.asarray(Xc), np.asarray(XRc), np.asarray(dEc)
                self.calls += 1
                if E is None:
                    E = np.zeros((nsteps + 1, dEc.shape[0]))
                ok = accepted(x, Xc[:, :m], s, sim.has_friction)
                if ok:
                    X[k + 1 : k + 1 + ok] = Xc[:, :ok].T
                    XR[k + 1 : k + 1 + ok] = XRc[:, :ok].T
                    E[k + 1 : k + 1 + ok] = E[k] + np.cumsum(dEc[:, :ok].T, axis=0)
                    x, xr = Xc[:, ok - 1].copy(), XRc[:, ok - 1].copy()
                    k += ok
                if ok == m:
                    continue
            # the slow path, as in Simulator.run
            self.slow_steps += 1
            t0, t1 = t[k], t[k + 1]
            inner = breaks[(breaks > t0 + tol) & (breaks < t1 - tol)]
            cuts = [t0, *inner.tolist(), t1]
            dE_sum = 0.0
            for a, b in zip(cuts[:-1], cuts[1:]):
                Ua = (np.array(schedule.at(a + nudge), dtype=float), np.array(schedule.slope(a + tol), dtype=float))
                try:
                    x, xr, mode, dE = sim.advance(x, xr, Ua, b - a, mode, a, events)
                except TypeError as exc:
                    raise NotAvailable(f"Simulator.advance changed ({exc})") from exc
                dE_sum = dE_sum + dE
            if E is None:
                E = np.zeros((nsteps + 1, len(np.atleast_1d(dE_sum))))
            X[k + 1], XR[k + 1] = x, xr
            E[k + 1] = E[k] + dE_sum
            k += 1
        return t, X, E


# =============================================================================================
# Tables
# =============================================================================================


def fmt(v, kind="g"):
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    if kind == "rate":
        return f"{v:,.0f}"
    if kind == "ratio":
        return f"{v:.3g}x"
    if kind == "e":
        return f"{v:.2e}"
    if kind == "s":
        return f"{v:.3f}"
    return f"{v:.4g}"


def print_table(title, headers, rows, kinds=None, note=None):
    kinds = kinds or ["g"] * len(headers)
    cells = [[fmt(v, k) for v, k in zip(r, kinds)] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) if cells else len(h) for i, h in enumerate(headers)]
    print(f"\n## {title}")
    if note:
        for line in note.strip().splitlines():
            print(f"   {line}")
    line = "  ".join(h.ljust(w) if i == 0 else h.rjust(w) for i, (h, w) in enumerate(zip(headers, widths)))
    print(line)
    print("-" * len(line))
    for c in cells:
        print("  ".join(v.ljust(w) if i == 0 else v.rjust(w) for i, (v, w) in enumerate(zip(c, widths))))


def machine_info():
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {}
    for mod in ("casadi", "numpy", "scipy", "mujoco"):
        try:
            versions[mod] = __import__(mod).__version__
        except Exception:
            versions[mod] = None
    cc = shutil.which(os.environ.get("CC") or "cc") or shutil.which("gcc")
    ccv = None
    if cc:
        try:
            ccv = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=10).stdout.splitlines()[0]
        except Exception:
            pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "cc": ccv, "versions": versions,
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}


# =============================================================================================
# 1. Step rate
# =============================================================================================


def mujoco_variants():
    """(label, build kwargs) of the MuJoCo models timed: the fair model (sphere wheels) with each
    integrator; MuJoCo's dcmotor actuator where it exists (>= 3.7), else torque motors whose
    current the Python loop integrates (no rollout then)."""
    motor = "dcmotor" if mjcf.has_dcmotor() else "external"
    return [(f"MuJoCo {i}", dict(integrator=i, motor=motor)) for i in mjcf.INTEGRATORS]


def section_step(ctx, durations, repeats, results):
    rows_all = []
    floor = Floor(ctx)
    mj = {}
    if mjcf.available():
        settle = 0.1 if ctx.args.quick else 0.5
        for label, kw in mujoco_variants():
            mj[label] = mjcf.MujocoRobot.build(ctx.robot, settle_time=settle, **kw)
    protos = ctx.prototypes()
    for duration in durations:
        nsteps = int(round(duration / DT))
        sched = ctx.schedule(duration)
        t = ctx.grid(duration)
        Ug = voltage_grid(sched, t)
        rep = repeats if duration <= 5.0 else max(1, repeats - 2)
        init = InitialState()
        res = ctx.sim.run(init, sched, duration, DT)
        if not res.success:
            raise RuntimeError(f"gaussopt run failed: {res.message}")
        nev = len(ctx.sim_seed.run(init, sched, duration, DT).events)
        cases = [("gaussopt Simulator.run", lambda: ctx.sim.run(init, sched, duration, DT), "baseline (delta = 0)", nsteps),
                 ("gaussopt Simulator.run, seed delta=1mm", lambda: ctx.sim_seed.run(init, sched, duration, DT),
                  f"{nev} friction events", nsteps)]
        cases += [(label, (lambda loop=loop: loop.run(init, sched, duration)), note, nsteps)
                  for label, (loop, note) in protos.items()]
        for label, mr in mj.items():
            cases.append((f"{label} mj_step loop", lambda mr=mr: mr.run_loop(Ug[:-1]), "Python loop, ctrl per step", nsteps))
            if mr.motor == "dcmotor":
                cases.append((f"{label} rollout", lambda mr=mr: mr.run_rollout(Ug[:-1]), "1 thread", nsteps))
                if label.endswith(("RK4", "Euler")) and (os.cpu_count() or 1) >= 2:
                    cases.append((f"{label} rollout x2", lambda mr=mr: mr.run_rollout(Ug[:-1], nthread=2, nbatch=2),
                                  "2 threads, 2 runs: aggregate", 2 * nsteps))
        for method in ("LSODA", "RK45"):
            cases.append((f"eq. 14 solve_ivp {method}",
                          lambda method=method: ctx.eq14.integrate_scipy(sched, t, method, SCIPY_RTOL, SCIPY_ATOL),
                          f"rtol {SCIPY_RTOL:g}, atol {SCIPY_ATOL:g}, t_eval 1 ms", nsteps))
        cases.append(("eq. 14 CasADi RK4 compiled (floor)", lambda: floor.run(duration), f"mapaccum {floor.chunk_n}, C", nsteps))
        # round robin: every repeat times every case once, so that a change of the machine's load
        # during the run hits all rows alike; the best of the repeats is kept
        best = {label: math.inf for label, *_ in cases}
        if duration == durations[0]:  # first calls (imports, caches) are not timed
            for _, fn, _, _ in cases:
                fn()
        for _ in range(rep):
            for label, fn, _, _ in cases:
                t0 = time.perf_counter()
                fn()
                best[label] = min(best[label], time.perf_counter() - t0)
        rows = [{"method": label, "duration_s": duration, "steps": steps, "wall_s": best[label],
                 "steps_per_s": steps / best[label], "note": note} for label, _, note, steps in cases]
        if not mj:
            rows.append({"method": "MuJoCo", "duration_s": duration, "steps": nsteps, "wall_s": None,
                         "steps_per_s": None, "note": "skipped (--no-mujoco)" if ctx.args.no_mujoco
                         else "not installed (pip install .[bench])"})
        base = rows[0]["steps_per_s"]
        floor_rate = next(r["steps_per_s"] for r in rows if r["method"].endswith("(floor)"))
        for r in rows:
            r["ratio_to_gaussopt"] = r["steps_per_s"] / base if r["steps_per_s"] else None
            r["cost_x_floor"] = floor_rate / r["steps_per_s"] if r["steps_per_s"] else None
        print_table(
            f"Step rate, seed_turn robot, RK4 dt = 1 ms, {duration:g} s ({nsteps} steps)",
            ["method", "steps/s", "x gaussopt", "cost x floor", "wall s", "note"],
            [[r["method"], r["steps_per_s"], r["ratio_to_gaussopt"], r["cost_x_floor"], r["wall_s"], r["note"]]
             for r in rows],
            ["g", "rate", "ratio", "ratio", "s", "g"],
        )
        rows_all.extend(rows)
        _targets(rows, duration)
    if mj:
        print("   MuJoCo model: " + mjcf.describe("sphere", next(iter(mj.values())).motor))
    results["step"] = {"rows": rows_all, "floor_compile_s": floor.compile_s, "gaussopt_setup_s": ctx.setup_s}


def _targets(rows, duration):
    """The issue's targets: >= 4x MuJoCo's rollout, <= 3x the compiled closed-form step."""
    by = {r["method"]: r["steps_per_s"] for r in rows}
    fl = by.get("eq. 14 CasADi RK4 compiled (floor)")
    rolls = {k: v for k, v in by.items() if k.startswith("MuJoCo") and k.endswith("rollout") and v}
    best_roll = max(rolls.items(), key=lambda kv: kv[1]) if rolls else None
    ns = [k for k in by if k.startswith("proto: null-space") and "chunk" in k and by[k]]
    for who in ["gaussopt Simulator.run", "gaussopt Simulator.run, seed delta=1mm", *ns]:
        g = by.get(who)
        if not g:
            continue
        parts = []
        if best_roll:
            parts.append(f"{g / best_roll[1]:.2f}x the fastest MuJoCo rollout ({best_roll[0][7:]}; target >= 4)")
        if fl:
            parts.append(f"cost per step {fl / g:.2f}x the floor's (target <= 3: {'met' if fl / g <= 3 else 'not met'})")
        if who.endswith("delta=1mm"):
            parts.append("friction events on the slow path; MuJoCo and the floor have none")
        print(f"   targets, {duration:g} s, {who}: " + "; ".join(parts))


# =============================================================================================
# 2. Accuracy
# =============================================================================================


def section_accuracy(ctx, results):
    duration = 5.0 if not ctx.args.quick else ctx.args.durations[0]
    t = ctx.grid(duration)
    sched = ctx.schedule(duration)
    Y = ctx.exact(duration)  # (n+1, 9): x, y, psi, phi1, phi2, V, Omega, i1, i2
    ref = {"psi": Y[:, 2], "V": Y[:, 5], "Omega": Y[:, 6]}
    rows = []

    def add(method, V, Om, psi, lat=None, lon=None, note="", sl=slice(None)):
        dV = float(np.max(np.abs(V - ref["V"][sl])))
        rows.append({"method": method, "dV": dV, "dV_rel": dV / float(np.max(np.abs(ref["V"]))),
                     "dOmega": float(np.max(np.abs(Om - ref["Omega"][sl]))),
                     "dpsi": float(np.max(np.abs(psi - ref["psi"][sl]))), "lat_slip": lat, "long_slip": lon,
                     "note": note})

    res = ctx.sim.run(InitialState(), sched, duration, DT)
    c = res.columns()
    resid = np.array(ctx.model.constraint_residual.map(len(res.t))(res.x.T, np.tile(ctx.sim.p[:, None], (1, len(res.t)))))
    add("gaussopt Simulator.run", c["V"], c["Omega"], c["psi"], float(np.abs(resid).max()), None,
        "|A(q) qdot| for the slip columns")
    for label, (loop, _) in ctx.prototypes().items():
        if "seed" in label:
            continue
        _, X, _ = loop.run(InitialState(), sched, duration)
        psi = X[:, 2]
        add(label, X[:, 5] * np.cos(psi) + X[:, 6] * np.sin(psi), X[:, 7], psi,
            note=f"max |x - gaussopt| = {np.abs(X - res.x).max():.1e}")
    Yf = Floor(ctx).run(duration)
    add("eq. 14 CasADi RK4 (floor)", Yf[:, 5], Yf[:, 6], Yf[:, 2])
    for method in ("LSODA", "RK45"):
        Ys, nfev = ctx.eq14.integrate_scipy(sched, t, method, SCIPY_RTOL, SCIPY_ATOL)
        add(f"eq. 14 solve_ivp {method}", Ys[:, 5], Ys[:, 6], Ys[:, 2], note=f"{nfev} rhs evaluations")
    if mjcf.available():
        Ug = voltage_grid(sched, t)[:-1]
        settle = 0.1 if ctx.args.quick else 0.5
        variants = [(label, kw, "sphere") for label, kw in mujoco_variants()]
        variants += [("MuJoCo RK4, cylinder wheels", dict(integrator="RK4", wheels="cylinder",
                      motor=variants[0][1]["motor"]), "cylinder")]
        r = ctx.robot.wheels.radius
        for label, kw, kind in variants:
            mr = mjcf.MujocoRobot.build(ctx.robot, settle_time=settle, **kw)
            pl = mjcf.planar(mr.run_loop(Ug))
            pl["psi"] = pl["psi"] - mjcf.planar(mr.qposvel(mr.settled[None, :]))["psi"][0]
            lon = np.abs(pl["V"] - 0.5 * r * (pl["phi1dot"] + pl["phi2dot"])).max()
            add(label, pl["V"], pl["Omega"], pl["psi"], float(np.abs(pl["v_lat"]).max()), float(lon),
                "fair model" if kind == "sphere" else "rim scrub: not the fair model", sl=slice(1, None))
        print_table(
            f"Accuracy, {duration:g} s seed runs, dt = 1 ms, against eq. 14 by DOP853 (rtol {EXACT_RTOL:g})",
            ["method", "max|dV| m/s", "rel", "max|dOmega| rad/s", "max|dpsi| rad", "lat slip m/s", "long slip m/s", "note"],
            [[q["method"], q["dV"], q["dV_rel"], q["dOmega"], q["dpsi"], q["lat_slip"], q["long_slip"], q["note"]] for q in rows],
            ["g", "e", "e", "e", "e", "e", "e", "g"],
            note="All with rolling friction delta = 0. MuJoCo: " + mjcf.describe("sphere", variants[0][1]["motor"])
                 + ";\nits slip: largest lateral velocity of A and |V - r (phi1' + phi2')/2|.",
        )
    else:
        print_table(f"Accuracy, {duration:g} s seed runs (MuJoCo {'skipped' if ctx.args.no_mujoco else 'not installed'})",
                    ["method", "max|dV| m/s", "rel", "max|dOmega| rad/s", "max|dpsi| rad", "note"],
                    [[q["method"], q["dV"], q["dV_rel"], q["dOmega"], q["dpsi"], q["note"]] for q in rows],
                    ["g", "e", "e", "e", "e", "g"])
    results["accuracy"] = {"duration_s": duration, "rows": rows}


# =============================================================================================
# 3. Where Simulator.run spends its time
# =============================================================================================


class _TimedSchedule:
    """A VoltageSchedule whose at/slope calls are counted and timed."""

    def __init__(self, sched):
        self._s, self.calls, self.wall = sched, 0, 0.0

    def __getattr__(self, name):  # times, U1, U2, hold, ...
        return getattr(self._s, name)

    def at(self, t):
        t0 = time.perf_counter()
        out = self._s.at(t)
        self.wall += time.perf_counter() - t0
        self.calls += 1
        return out

    def slope(self, t):
        t0 = time.perf_counter()
        out = self._s.slope(t)
        self.wall += time.perf_counter() - t0
        self.calls += 1
        return out

    def breakpoints(self):
        return self._s.breakpoints()


def _set_chunk(n: int) -> None:
    """CHUNK in every module of the simulation stage that reads it."""
    for name in ("steploop", "simulator", "runloop", "stepping"):
        if importlib.util.find_spec(f"gaussopt.simulation.{name}") is not None:
            importlib.import_module(f"gaussopt.simulation.{name}").CHUNK = n


def instrumented_run(sim, sched, duration):
    """Simulator.run with its chunk calls, slow-path steps and schedule lookups timed."""
    stats = {"chunk_calls": 0, "chunk_s": 0.0, "advance_calls": 0, "advance_s": 0.0}
    chunk, advance = sim._chunk, sim.advance
    name = "run" if hasattr(chunk, "run") else "call"  # the compiled loop's entry (older: call)
    call = getattr(chunk, name)

    def timed_call(*a):
        t0 = time.perf_counter()
        out = call(*a)
        stats["chunk_s"] += time.perf_counter() - t0
        stats["chunk_calls"] += 1
        return out

    def tadvance(*a, **k):
        t0 = time.perf_counter()
        out = advance(*a, **k)
        stats["advance_s"] += time.perf_counter() - t0
        stats["advance_calls"] += 1
        return out

    ts = _TimedSchedule(sched)
    setattr(chunk, name, timed_call)
    # the event path's steps: a run's state's (its own module), else the simulator's
    stepping = importlib.util.find_spec("gaussopt.simulation.stepping")
    owner = importlib.import_module("gaussopt.simulation.stepping").RunState if stepping else sim
    advance = owner.advance
    if stepping:
        def tadvance(self, *a, **k):  # noqa: F811 - the method's form
            t0 = time.perf_counter()
            out = advance(self, *a, **k)
            stats["advance_s"] += time.perf_counter() - t0
            stats["advance_calls"] += 1
            return out
    owner.advance = tadvance
    try:
        t0 = time.perf_counter()
        res = sim.run(InitialState(), ts, duration, DT)
        stats["total_s"] = time.perf_counter() - t0
    finally:
        delattr(chunk, name)  # back to the bound methods
        if stepping:
            owner.advance = advance
        else:
            del sim.advance
    stats["schedule_calls"], stats["schedule_s"] = ts.calls, ts.wall
    return stats, res


def bare_loop_step(model, p):
    """The library's compiled step body (``gaussopt.model.loop.loop_step`` at the robot's
    parameters) without the row vector of the reactions: the step alone, as the floor is.
    Returns (bare step, step with the row)."""
    from gaussopt.model.loop import loop_step

    full = loop_step(model, p)
    keep = [k for k in full.name_out() if k != "row"]
    outs = dict(zip(full.name_out(), full.call(full.sx_in())))
    bare = ca.Function("bare_step", full.sx_in(), [outs[k] for k in keep], full.name_in(), keep)
    return bare, full


def _cpu_cost(fn, args, seconds=0.05):
    """CPU time (user + sys of this process) of one call of ``fn(*args)`` [s], the mean over
    calls for about ``seconds`` (steadier than wall time on a shared machine)."""
    fn(*args)
    t0 = time.process_time()
    fn(*args)
    once = max(time.process_time() - t0, 1e-7)
    reps = max(3, int(seconds / once))
    t0 = time.process_time()
    for _ in range(reps):
        fn(*args)
    return (time.process_time() - t0) / reps


def step_against_floor(ctx, out):
    """The issue's bar for the step, like with like: the library's step function without the
    row vector against the closed-form eq. 14 RK4, both compiled as mapaccum chunks and
    called through Function.buffer, timed by CPU time in interleaved rounds (best and median
    of at least 5) from the same rolling state. Prints the ratios and returns them: best
    over best, and the median of the rounds' own ratios (each round's step against that
    round's floor)."""
    n = 1000 if not ctx.args.quick else 64
    rounds = max(ctx.args.repeats, 5)
    kw = _point(ctx.sim, n)
    fl = Eq14.casadi_rk4()
    cases = {"eq. 14 RK4 closed form (floor)": (fl, (0,), [np.zeros(9), np.full((2, n), 12.0), ctx.eq14.p,
                                                            np.ones(2), DT])}
    try:
        bare, full = bare_loop_step(ctx.model, ctx.sim.p)
    except ImportError as exc:
        raise NotAvailable(f"gaussopt.model.loop.loop_step missing ({exc})") from exc
    for label, f in (("library step, no row (loop_step without the row)", bare),
                     ("library loop_step with the row vector", full)):
        cases[label] = (f, (0, 1, 2), None)
    calls = {}
    for label, (f, carried, args) in cases.items():
        fn, _ = compile_chunk(f, n, f"bench_bar_{len(calls)}", carried=carried)
        calls[label] = (Buffered(fn), args if args is not None else [kw[k] for k in fn.name_in()])
    times = {label: [] for label in cases}
    for _ in range(rounds):  # interleaved: a change of the machine's load hits every row alike
        for label, (call, args) in calls.items():
            times[label].append(_cpu_cost(call, args) / n)
    floor_label = next(iter(cases))
    fb = min(times[floor_label])
    n_floor = fl.n_instructions()
    rows, rec = [], []
    for label, (f, _, _) in cases.items():
        b, m = min(times[label]), float(np.median(times[label]))
        # the median of the rounds' own ratios: each round's step against the same round's floor
        mr = float(np.median(np.array(times[label]) / np.array(times[floor_label])))
        rows.append([label, f.n_instructions(), f.n_instructions() / n_floor, b * 1e6, m * 1e6, b / fb, mr])
        rec.append({"function": label, "instructions": f.n_instructions(), "instructions_x_floor":
                    f.n_instructions() / n_floor, "best_us": b * 1e6, "median_us": m * 1e6, "best_x_floor": b / fb,
                    "median_x_floor": mr})
    print_table(f"The step against the closed-form floor (mapaccum {n}, Function.buffer, CPU time, {rounds} "
                "interleaved rounds)",
                ["function", "instructions", "x floor", "best us/step", "median us/step", "best x floor",
                 "median x floor"], rows, ["g", "g", "ratio", "s", "s", "ratio", "ratio"])
    b = rec[1]
    print(f"   target: the step (no row) <= 2x the floor: time {b['best_x_floor']:.2f}x best, "
          f"{b['median_x_floor']:.2f}x median; instructions {b['instructions_x_floor']:.2f}x -> "
          f"{'met' if b['median_x_floor'] <= 2 else 'not met'} (by the median time)")
    out["step_vs_floor"] = rec
    return rec


def section_profile(ctx, results):
    gs = importlib.import_module("gaussopt.simulation.steploop")
    gsim = importlib.import_module("gaussopt.simulation.simulator")  # reads CHUNK too

    out = {}
    duration = ctx.args.durations[0]
    sched = ctx.schedule(duration)
    nsteps = int(round(duration / DT))
    ctx.sim.run(InitialState(), sched, duration, DT)
    rows = []
    for label, sim in (("delta = 0", ctx.sim), ("seed, delta = 1 mm", ctx.sim_seed)):
        best = None
        for _ in range(max(ctx.args.repeats, 1)):
            st, res = instrumented_run(sim, sched, duration)
            if best is None or st["total_s"] < best["total_s"]:
                best = st
        st = best
        other = st["total_s"] - st["chunk_s"] - st["advance_s"]
        rows.append([label, st["total_s"], st["chunk_calls"], st["chunk_s"], st["advance_calls"], st["advance_s"],
                     st["schedule_calls"], st["schedule_s"], other])
        out[label] = st
    from gaussopt.simulation.reactions import reaction_columns

    res = ctx.sim_seed.run(InitialState(), sched, duration, DT)
    out["reactions_s"], rc = timed(lambda: reaction_columns(ctx.sim_seed, res), ctx.args.repeats)
    print_table(
        f"Where Simulator.run spends its time ({duration:g} s, {nsteps} steps, CHUNK = {gs.CHUNK})",
        ["run", "total s", "chunk calls", "chunk s", "slow steps", "slow s", "U lookups", "lookup s", "Python s"],
        rows, ["g", "s", "g", "s", "g", "s", "g", "s", "s"],
        note="chunk: the compiled loop's calls (Function.buffer, written into the rows); slow: Simulator.advance\n"
             "(friction events, conic QP, root finding); U lookups: schedule.at/slope from the loop;\n"
             f"Python: the rest of run(). reaction_columns on the same run: {out['reactions_s']:.3f} s "
             "(CasADi virtual machine, map over all rows).",
    )
    # the profile of run() itself
    prof = cProfile.Profile()
    prof.enable()
    ctx.sim_seed.run(InitialState(), sched, duration, DT)
    prof.disable()
    st = pstats.Stats(prof)
    top = sorted(st.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:8]
    print("   cProfile of run() (seed), top by own time:")
    out["cprofile"] = []
    for (fname, line, func), (cc, nc, tt, ct, _) in top:
        where = f"{Path(fname).name}:{line}({func})"
        print(f"     {tt:7.4f} s own  {ct:7.4f} s cum  {nc:7d} calls  {where}")
        out["cprofile"].append({"where": where, "own_s": tt, "cum_s": ct, "calls": nc})

    step_against_floor(ctx, out)

    # instruction counts and compiled cost per step
    m = ctx.model
    ins = []
    for name in ("step", "accel", "kkt", "project", "power", "loads"):
        f = getattr(m, name, None)
        if f is not None:
            ins.append([f"model.{name} (one call)", f.n_instructions(), None, None])
    n = 1000 if not ctx.args.quick else 64
    kw = _point(ctx.sim, n)
    variants = [("library model.step, fast path (sigma = 0, no slip)", lambda: rolling_step(m))]
    variants += [(f"null-space step QP{lab}", (lambda o=o: nullspace_step(m, **o))) for lab, o in (
        ("", {}), (", no cse", {"cse": False}), (", flat road (static loads)", {"road": False}),
        (", no energy quadrature", {"energy": False}), (", no projection", {"projection": False}),
        (", flat road, no energy, no projection", {"road": False, "energy": False, "projection": False}))]
    if ctx.args.quick:  # fewer C compiles for a smoke test
        variants = variants[:2]
    costs = {}
    for label, make in variants:
        try:
            st = make()
            fn, _ = compile_chunk(st, n, "bench_var_step")
            costs[label] = _call_cost(Buffered(fn), [kw[k] for k in CHUNK_IN]) / n
            ins.append([label, st.n_instructions(), costs[label] * 1e6, None])
        except NotAvailable as exc:
            print(f"   ({label} not available: {exc})")
    try:  # the library's own loop body, as Simulator.run compiles it for this robot
        from gaussopt.model.loop import loop_step

        st = loop_step(m, ctx.sim.p)
        fn, _ = compile_chunk(st, n, "bench_loop_step", carried=(0, 1, 2))
        costs["library loop_step"] = _call_cost(Buffered(fn), [kw[k] for k in fn.name_in()]) / n
        ins.append(["library loop_step (Simulator.run's compiled step, energies carried)", st.n_instructions(),
                    costs["library loop_step"] * 1e6, None])
    except ImportError:
        print("   (gaussopt.model.loop.loop_step not available: an older gaussopt)")
    fl = Eq14.casadi_rk4()
    fn, _ = compile_chunk(fl, n, "bench_eq14_rk4", carried=(0,))
    floor = _call_cost(Buffered(fn), [np.zeros(9), np.full((2, n), 12.0), ctx.eq14.p, np.ones(2), DT]) / n
    ins.append(["eq. 14 RK4 step (floor)", fl.n_instructions(), floor * 1e6, None])
    for row in ins:
        if row[2] is not None:
            row[3] = row[2] * 1e-6 / floor
    try:
        # agreement of the prototype with model.step at random rolling states
        ns = nullspace_step(m)
        rng = np.random.default_rng(1)
        worst = 0.0
        sim = ctx.sim_seed
        for _ in range(50):
            x = rng.normal(size=12)
            V, Om, l, r = rng.normal(), rng.normal(), ctx.robot.wheels.half_track, ctx.robot.wheels.radius
            x[5:10] = [V * math.cos(x[2]), V * math.sin(x[2]), Om, (V + l * Om) / r, (V - l * Om) / r]
            U, s = 12 * rng.normal(size=2), np.sign(rng.normal(size=2))
            kw1 = dict(x=x, xr=np.zeros(3), U=U, p=sim.p, grid=sim.grid, heights=sim.heights, s=s, h=DT, dU=np.zeros(2))
            a = np.concatenate([np.array(v).ravel() for v in ns(*[kw1[k] for k in CHUNK_IN])])
            b = np.concatenate(model_step_rolling(m, **kw1))
            worst = max(worst, float(np.abs(a - b).max() / np.abs(b).max()))
        out["prototype_vs_model_step_rel"] = worst
    except NotAvailable as exc:
        print(f"   (null-space prototype not available: {exc})")
    print_table(f"Per-step cost of the compiled step (mapaccum {n}, called through Function.buffer)",
                ["function", "instructions", "us/step", "x floor"], ins, ["g", "g", "g", "ratio"],
                note="instructions: casadi Function.n_instructions of one step; us/step: wall time of one\n"
                     "chunk call / steps, from a rolling state (V = 0.5 m/s, 12 V).")
    if "prototype_vs_model_step_rel" in out:
        print(f"   null-space step vs model.step, 50 random rolling states: max difference "
              f"{out['prototype_vs_model_step_rel']:.1e} of the largest entry (x, xr, dE)")
    out["step_cost"] = [{"function": r[0], "instructions": r[1], "us_per_step": r[2], "x_floor": r[3]} for r in ins]

    # compiled cost per step and per call, by chunk size
    rows = []
    # chunk sizes from the short loop's length up (a chunk is never shorter than it)
    chunks = (128, 256, 1024) if not ctx.args.quick else (128, 256)
    chunks = tuple(n for n in chunks if n >= gs.SHORT)
    saved = gs.CHUNK
    out["chunks"] = []
    try:
        for n in chunks:
            _set_chunk(n)
            gs._CHUNKS.clear()
            t0 = time.perf_counter()
            sim = Simulator(ctx.robot, model=ctx.model, qp=ctx.sim.qp)
            comp = time.perf_counter() - t0
            w, _ = timed(lambda: sim.run(InitialState(), sched, duration, DT), ctx.args.repeats)
            kw = _point(sim, n)
            constants = getattr(sim._chunk, "constants", None)  # a hoisted loop reads c and its constants
            if constants is not None:
                kw["c"] = np.concatenate([kw["c"], np.asarray(constants(kw["c"])).ravel()])
            lib_fn = getattr(sim._chunk, "fn", sim._chunk)  # the Function behind the buffered caller
            lib_args = [kw[k] for k in lib_fn.name_in()]
            row = {"chunk": n, "compile_or_load_s": comp, "run_steps_per_s": nsteps / w,
                   "lib_call_us": _call_cost(lib_fn, lib_args) * 1e6,
                   "lib_step_us_buffered": _call_cost(Buffered(lib_fn), lib_args) / n * 1e6}
            try:
                nsf, _ = compile_chunk(nullspace_step(ctx.model), n, "bench_ns_step")
                nsb = Buffered(nsf)
                row["ns_step_us_buffered"] = _call_cost(nsb, [kw[k] for k in CHUNK_IN]) / n * 1e6
                w2, _ = timed(lambda: FastLoop(ctx.sim, nsb, n).run(InitialState(), sched, duration), ctx.args.repeats)
                row["ns_loop_steps_per_s"] = nsteps / w2
            except NotAvailable:
                pass
            out["chunks"].append(row)
            rows.append([n, comp, row["run_steps_per_s"], row["lib_call_us"], row["lib_step_us_buffered"],
                         row.get("ns_step_us_buffered"), row.get("ns_loop_steps_per_s")])
    finally:
        _set_chunk(saved)
        gs._CHUNKS.clear()
        Simulator(ctx.robot, model=ctx.model, qp=ctx.sim.qp)  # restore the cached chunk
    one = compile_chunk(rolling_step(ctx.model), 1, "bench_lib_step")[0]
    kw = _point(ctx.sim, 1)
    a1 = [kw[k] for k in CHUNK_IN]
    out["call_overhead_us"] = {"normal": _call_cost(one, a1) * 1e6, "buffer": _call_cost(Buffered(one), a1) * 1e6}
    print_table(
        f"Chunk size (gaussopt.simulation CHUNK monkeypatched; {duration:g} s, delta = 0)",
        ["CHUNK", "compile/load s", "Simulator.run steps/s", "library call us", "library us/step",
         "null-space us/step", "proto loop steps/s"],
        rows, ["g", "s", "rate", "g", "g", "g", "rate"],
        note="library call: one normal call of the library's compiled chunk from Python (NumPy -> DM ->\n"
             "NumPy); us/step: compiled cost per step, called through Function.buffer() as Simulator.run does (no\n"
             "conversion); proto loop: the null-space step in the vectorised loop with buffer calls.\n"
             f"A 1-step call of model.step: {out['call_overhead_us']['normal']:.1f} us as a normal call, "
             f"{out['call_overhead_us']['buffer']:.2f} us through Function.buffer().",
    )
    _output_side(ctx, res, rc, out)
    results["profile"] = out


def _output_side(ctx, res, rc, out):
    """Where the writing stage's time goes: one of the model's maps evaluated by CasADi's
    virtual machine and compiled, and the library's CSV writer against repr cells (shortest
    round-trip)."""
    import dataclasses

    from gaussopt.model.compiled import compiled
    from gaussopt.output.tables import write_csv

    m = ctx.model
    names = [f.name for f in dataclasses.fields(m) if isinstance(getattr(m, f.name), ca.Function) and f.name != "step"]
    t0 = time.perf_counter()
    fns = compiled([getattr(m, n) for n in names], "bench_reactions")
    comp = time.perf_counter() - t0
    # one of its maps, evaluated three ways: where the time of reaction_columns goes
    n = len(res.t)
    X, P = np.ascontiguousarray(res.x.T), np.tile(ctx.sim_seed.p[:, None], (1, n))
    Nn = np.tile(ctx.sim_seed.N[:, None], (1, n))
    sig, sg = res.stuck.T.astype(float), np.ascontiguousarray(res.sign.T, dtype=float)
    args = (X, P, Nn, sig, sg)
    w_map, kmap = timed(lambda: m.kkt.map(n), ctx.args.repeats)
    w_vm, _ = timed(lambda: [np.array(v) for v in kmap(*args)], ctx.args.repeats)
    cmap = fns[m.kkt.name()].map(n)
    w_cb, _ = timed(lambda: Buffered(cmap)(*args), ctx.args.repeats)
    rows = [["reaction_columns (the library: compiled report maps)", out["reactions_s"],
             f"compile/load of the model's Functions here {comp:.2f} s once"],
            ["model.kkt.map(n): building the map", w_map, "once per map"],
            ["  model.kkt over all rows: VM call + np.array(DM)", w_vm, "DM -> NumPy goes element by element"],
            ["  model.kkt over all rows: compiled, Function.buffer", w_cb, "no DM, no VM"]]
    with tempfile.TemporaryDirectory() as tmp:
        for label, cols in (("trajectory.csv", res.columns()), ("reactions.csv", rc)):
            w1, _ = timed(lambda: write_csv(Path(tmp) / label, cols), ctx.args.repeats)
            w2, _ = timed(lambda: _repr_csv(Path(tmp) / ("r_" + label), cols), ctx.args.repeats)
            same = _csv_same(Path(tmp) / label, Path(tmp) / ("r_" + label))
            rows.append([f"write {label}, the library's write_csv", w1, ""])
            rows.append([f"write {label}, repr cells", w2, "same doubles on read-back" if same else "DIFFERENT"])
    print_table(f"Output side ({len(res.t)} rows)", ["what", "s", "note"], rows, ["g", "s", "g"])
    out["output_side"] = [{"what": r[0], "s": r[1], "note": r[2]} for r in rows]


def _repr_csv(path, columns):
    """CSV with float cells as repr(float): the shortest string that reads back to the same
    double (Python >= 3.1), written in one join."""
    names = list(columns)
    cols = [np.asarray(columns[k]) for k in names]
    table = np.column_stack([c.astype(float) if c.dtype.kind == "f" else c.astype(np.int64) for c in cols]).tolist() \
        if all(c.dtype.kind == "f" for c in cols) else list(zip(*[c.tolist() for c in cols]))
    body = "\n".join(",".join(map(repr, row)) for row in table)
    Path(path).write_text(",".join(names) + "\n" + body + "\n")


def _csv_same(a, b):
    A = np.loadtxt(a, delimiter=",", skiprows=1)
    B = np.loadtxt(b, delimiter=",", skiprows=1)
    return A.shape == B.shape and bool(np.all((A == B) | (np.isnan(A) & np.isnan(B))))


def _point(sim, n):
    """Named inputs for one call of a chunk of n steps from a rolling state (V = 0.5 m/s)."""
    return {"x": initial_vector(InitialState(V=0.5), sim.robot), "xr": np.zeros(3), "U": np.full((2, n), 12.0),
            "p": sim.p, "grid": sim.grid, "heights": sim.heights, "sigma": np.zeros(2), "s": np.ones(2),
            "slip": np.zeros(3), "vs": np.ones(3), "h": DT, "dU": np.zeros((2, n)), "rp3": np.zeros((18, n)),
            # the library's loop (gaussopt.model.loop.loop_step): energies carried, constants in one vector
            "E": np.zeros(6), "c": np.concatenate([sim.p, sim.grid, sim.heights, np.ones(2), [DT]])}


def _call_cost(fn, args, batches=5):
    """Best mean wall time of one call of ``fn(*args)`` [s]."""
    fn(*args)
    t0 = time.perf_counter()
    fn(*args)
    once = time.perf_counter() - t0
    reps = max(3, int(0.05 / max(once, 1e-7)))
    best = math.inf
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn(*args)
        best = min(best, (time.perf_counter() - t0) / reps)
    return best


# =============================================================================================
# 4. Optimiser scaling and ensembles (hooks)
# =============================================================================================


def section_optimizer(ctx, results):
    """Figure-eight solve time and iterations for N = 25 ... 800 per collocation scheme, through
    ``gaussopt.optimal.Optimizer(problem, overrides={"intervals": N, "scheme": ...}).solve()``
    (no replay). ``scripts/bench_optimize.py``, where present, is the optimiser's own, fuller
    benchmark (IPOPT options, scaling)."""
    title = "Optimiser scaling, figure-eight (IPOPT; solve = the solver call, setup = NLP build)"
    try:
        go = importlib.import_module("gaussopt.optimal.optimizer")
        Optimizer = go.Optimizer
        schemes = tuple(getattr(importlib.import_module("gaussopt.problem.specs"), "SCHEMES",
                                ("legendre", "radau", "hermite_simpson")))
        problem = load_problem(resolve_problem("figure_eight"))
    except Exception as exc:  # ImportError, a half-written module, no figure_eight problem
        print(f"\n## Optimiser scaling\n   optimiser not available ({type(exc).__name__}: {exc})")
        results["optimizer"] = {"available": False, "reason": str(exc)}
        return
    Ns = (25, 50) if ctx.args.quick else tuple(int(n) for n in ctx.args.optimizer_N.split(","))
    rows, out = [], []
    for scheme in schemes:
        for N in Ns:
            rec = {"scheme": scheme, "N": N}
            try:
                t0 = time.perf_counter()
                opt = Optimizer(problem, overrides={"intervals": N, "scheme": scheme})
                rec["setup_s"] = time.perf_counter() - t0
                sol = opt.solve(replay=False)
                rec.update(solve_s=float(sol.solve_time_s), iterations=int(sol.iterations),
                           success=bool(sol.success), status=str(sol.status))
            except Exception as exc:
                rec["error"] = f"{type(exc).__name__}: {exc}"[:100]
            out.append(rec)
            per_it = rec["solve_s"] / max(rec["iterations"], 1) if "solve_s" in rec else None
            rows.append([scheme, N, rec.get("setup_s"), rec.get("solve_s"), rec.get("iterations"), per_it,
                         rec.get("status", rec.get("error", ""))])
    print_table(title, ["scheme", "N", "setup s", "solve s", "iterations", "s/iteration", "status"], rows,
                ["g", "g", "s", "s", "g", "e", "g"])
    results["optimizer"] = {"available": True, "rows": out}


def section_ensemble(ctx, results):
    """Placeholder: the ensemble benchmark (1000 rough-road runs of 5 s against one worker) is
    ``scripts/bench_ensemble.py`` where the ensemble runner exists."""
    other = HERE / "bench_ensemble.py"
    try:
        importlib.import_module("gaussopt.simulation.ensemble")
        have = True
    except Exception:
        have = False
    print("\n## Ensembles (1000 rough-road runs of 5 s, against one worker)")
    if have and other.exists():
        print(f"   not measured here: run scripts/{other.name} (its own table)")
    else:
        print("   not available (needs gaussopt.simulation.ensemble and scripts/bench_ensemble.py)")
    results["ensemble"] = {"available": False, "see": other.name if other.exists() else None}


# =============================================================================================
# 5. Start-up
# =============================================================================================

_WORKER = r"""
import json, os, sys, time, tempfile
from pathlib import Path
T = {}
t0 = time.perf_counter()
import numpy
T["import numpy"] = time.perf_counter() - t0
t0 = time.perf_counter()
import casadi
T["import casadi"] = time.perf_counter() - t0
t0 = time.perf_counter()
import gaussopt.cli, gaussopt.simulation, gaussopt.output.tables, gaussopt.problem
T["import gaussopt (cli, simulation, output)"] = time.perf_counter() - t0
from gaussopt.problem import load_problem, resolve_problem
from gaussopt.simulation.simulator import Simulator
from gaussopt.simulation.result import summary
from gaussopt.model.graph import build_model
from gaussopt.model.qp import GaussQP
from gaussopt.output.json_file import write_json
from gaussopt.output.tables import write_csv
from gaussopt.simulation.reactions import reaction_columns, energy_balance
t0 = time.perf_counter()
pr = load_problem(resolve_problem("seed_turn"))
T["load problem"] = time.perf_counter() - t0
t0 = time.perf_counter()
model = build_model()
T["graph build (build_model)"] = time.perf_counter() - t0
t0 = time.perf_counter()
qp = GaussQP(model)
T["conic QP (GaussQP)"] = time.perf_counter() - t0
t0 = time.perf_counter()
sim = Simulator(pr.robot, model=model, qp=qp)
T["compile or load step chunk"] = time.perf_counter() - t0
t0 = time.perf_counter()
res = sim.run(pr.initial, pr.voltages, pr.simulation.duration, pr.simulation.dt, name=pr.name)
T["stepping (run)"] = time.perf_counter() - t0
out = Path(sys.argv[1])
t0 = time.perf_counter()
write_csv(out / "trajectory.csv", res.columns())
T["write trajectory.csv"] = time.perf_counter() - t0
t0 = time.perf_counter()
rc = reaction_columns(sim, res)
T["reactions (reaction_columns)"] = time.perf_counter() - t0
t0 = time.perf_counter()
write_csv(out / "reactions.csv", rc)
T["write reactions.csv"] = time.perf_counter() - t0
t0 = time.perf_counter()
info = summary(pr, res, sim)
info["energy_balance"] = energy_balance(rc)
write_json(out / "summary.json", info)
T["summary + write_json"] = time.perf_counter() - t0
print(json.dumps(T))
"""


def _child_env(cache):
    env = dict(os.environ)
    env["GAUSSOPT_CACHE_DIR"] = str(cache)
    env.setdefault("OMP_NUM_THREADS", "1")
    src = str(Path(gaussopt.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join([src, *filter(None, [env.get("PYTHONPATH")])])
    return env


def _wall(cmd, env, cwd):
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=600)
    w = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:4])} ... failed ({proc.returncode}): {proc.stderr.strip()[-300:]}")
    return w, proc.stdout


def section_startup(ctx, results):
    repeats = max(ctx.args.repeats, 1)
    out = {}
    with tempfile.TemporaryDirectory(prefix="gaussopt-bench-") as tmp:
        tmp = Path(tmp)
        cache = tmp / "cache"
        run_dir = tmp / "run"
        env = _child_env(cache)
        cmd = [sys.executable, "-m", "gaussopt", "simulate", "seed_turn", "--out", str(run_dir), "--no-plots"]
        base, _ = _wall([sys.executable, "-c", "pass"], env, tmp)
        cold, _ = _wall(cmd, env, tmp)
        warm = min(_wall(cmd, env, tmp)[0] for _ in range(repeats))
        out.update(python_bare_s=base, simulate_cold_s=cold, simulate_warm_s=warm)
        # breakdown: a fresh process, cold and warm
        bd = {}
        for label in ("cold", "warm"):
            c2 = tmp / "cache2"
            if label == "cold":
                shutil.rmtree(c2, ignore_errors=True)
            w, text = _wall([sys.executable, "-c", _WORKER, str(run_dir)], _child_env(c2), tmp)
            bd[label] = json.loads(text.strip().splitlines()[-1])
            bd[label]["(process total)"] = w
        out["breakdown"] = bd
        summary = json.loads((run_dir / "summary.json").read_text())
        out["cli_timings_s"] = summary.get("timings_s")
    keys = list(bd["cold"].keys())
    print_table(
        "Start-up: `gaussopt simulate seed_turn --no-plots` as a whole process",
        ["", "wall s"],
        [["python -c pass", base], ["simulate, cold cache (C compile)", cold], [f"simulate, warm cache (best of {repeats})", warm]],
        ["g", "s"],
    )
    print(f"   target: warm < 1 s -> {'met' if warm < 1.0 else 'NOT met'} ({warm:.2f} s)")
    print_table("Start-up breakdown (a fresh process running the CLI's steps one by one)", ["stage", "cold s", "warm s"],
                [[k, bd["cold"][k], bd["warm"].get(k)] for k in keys], ["g", "s", "s"])
    results["startup"] = out


# =============================================================================================


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="tiny sizes (a smoke test): 0.2 s and 0.5 s runs, 1 repeat")
    ap.add_argument("--json", metavar="OUT", help="write all numbers to this JSON file")
    ap.add_argument("--sections", default=",".join(SECTIONS), help=f"comma-separated subset of {','.join(SECTIONS)}")
    ap.add_argument("--repeats", type=int, default=None, help="timing repeats (best of); default 5 (3 for runs over 5 s), 1 with --quick")
    ap.add_argument("--durations", default=None, help="comma-separated run lengths [s]; default 5,60 (0.2,0.5 with --quick)")
    ap.add_argument("--proto-chunk", type=int, default=1000, help="chunk size of the null-space prototype loop")
    ap.add_argument("--no-mujoco", action="store_true", help="skip MuJoCo even if installed")
    ap.add_argument("--optimizer-N", default="25,50,100,200,400,800", help="intervals for the optimiser table")
    args = ap.parse_args(argv)
    args.repeats = args.repeats or (1 if args.quick else 5)
    args.durations = [float(d) for d in (args.durations or ("0.2,0.5" if args.quick else "5,60")).split(",")]
    if args.quick:
        args.proto_chunk = min(args.proto_chunk, 64)
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        ap.error(f"unknown sections {bad}; choose from {SECTIONS}")
    if args.no_mujoco:
        mjcf.mujoco = None

    info = machine_info()
    print("# gaussopt benchmarks (scripts/bench_step.py" + (" --quick" if args.quick else "") + ")")
    print(f"   machine: {info['cpu']}, {info['cores']} cores; Python {info['python']}; "
          + ", ".join(f"{k} {v}" for k, v in info["versions"].items() if v) + f"; {info['cc'] or 'no C compiler'}")
    print(f"   OMP_NUM_THREADS={info['omp_num_threads']}; gaussopt from {Path(gaussopt.__file__).parent}")
    results = {"machine": info, "args": {k: v for k, v in vars(args).items()}}
    t0 = time.perf_counter()
    ctx = Context(args)
    failed: list[str] = []
    print(f"   setup: Simulator built and compiled/loaded in {ctx.setup_s:.2f} s")
    for name in sections:
        try:
            if name == "step":
                section_step(ctx, args.durations, args.repeats, results)
            elif name == "floor":
                results["floor"] = {"step_vs_floor": step_against_floor(ctx, {})}
            elif name == "accuracy":
                section_accuracy(ctx, results)
            elif name == "profile":
                section_profile(ctx, results)
            elif name == "optimizer":
                section_optimizer(ctx, results)
            elif name == "ensemble":
                section_ensemble(ctx, results)
            elif name == "startup":
                section_startup(ctx, results)
        except NotAvailable as exc:
            print(f"\n## {name}\n   not available: {exc}")
            results[name] = {"available": False, "reason": str(exc)}
        except Exception as exc:  # one broken section (e.g. a library mid-change) does not stop the rest
            print(f"\n## {name}\n   FAILED: {type(exc).__name__}: {str(exc).strip()[-400:]}")
            results[name] = {"available": False, "error": f"{type(exc).__name__}: {exc}"}
            failed.append(name)
    results["total_wall_s"] = time.perf_counter() - t0
    results["failed_sections"] = failed
    print(f"\n(total {results['total_wall_s']:.1f} s)")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=float))
        print(f"wrote {args.json}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
