"""Motor-voltage optimisation by direct collocation, and the replay that checks it.

The way through::

    >>> from gaussopt import load_problem
    >>> from gaussopt.optimal import Optimizer
    >>> opt = Optimizer(load_problem("figure_eight"))   # the NLP and IPOPT, built once
    >>> result = opt.solve()                            # OptimizeResult: status, arrays, replay
    >>> result.success
    True

:class:`Optimizer` builds a :class:`gaussopt.optimal.transcription.Transcription` of the
problem (the dynamics are the step QP's closed-form KKT solve,
:attr:`gaussopt.model.graph.Model.accel`) and an IPOPT solver; :meth:`Optimizer.solve` makes
the first guess, solves (twice by default: first with a wider friction sign, see
:data:`WARM_START_IPOPT`) and replays the optimised voltages in the exact simulator
(:class:`gaussopt.simulation.simulator.Simulator`, dt = 1 ms, stick and breakaway included)
from the same initial state.

The first guess is a kinematic inverse of the target: the speed, yaw rate and their rates
along the target (:meth:`gaussopt.optimal.targets.Target.reference`); the currents that give
those accelerations and the voltages that give those currents are solved from the same
reduced dynamics (they are affine in the currents and in the voltages). It is dynamically
consistent up to the discretisation, which is what lets IPOPT converge in a few
iterations. ``guess: simulation`` instead simulates these feedforward voltages open loop
and starts from the simulated states.

With a linear hold the first voltage knot is fixed to the value that keeps the currents
steady at t = 0 (di/dt = 0 from the initial state); any other value would start a 5 ms
current transient that the collocation cannot represent. The caster load is static in
this model (m1 g a / b > 0 whenever a < b, which the loader checks), so it needs no
constraint. The keys of the ``target`` and ``optimize`` sections are in the README.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any, Callable

import casadi as ca
import numpy as np

from ..model.graph import Model, build_model
from ..output.folders import read_warm_start
from ..problem.files import load_problem
from ..problem.specs import OptimizeSettings, Problem, VoltageSchedule
from ..simulation.reactions import reaction_columns
from ..simulation.result import PLOT_ROWS, RowKeeper, SimulationResult
from ..simulation.simulator import Simulator
from .dynamics import PROGRESS, STATE_NAMES, build_reduced_dynamics
from .schemes import make_scheme
from .transcription import Scaling, Transcription
from .progress import IpoptProgress
from .result import OptimizeResult, Replay
from .targets import Target

DEFAULT_IPOPT: dict[str, Any] = {
    "linear_solver": "mumps",
    "mumps_permuting_scaling": 0,
    "mumps_pivot_order": 2,
    "mu_strategy": "adaptive",
    "nlp_scaling_method": "none",
    "tol": 1e-6,
    "acceptable_tol": 1e-4,
    "max_iter": 500,
    "print_level": 0,
    "sb": "yes",
}
"""IPOPT options (chosen and measured in ``scripts/bench_optimize.py``):

- ``linear_solver mumps``: the one bundled with CasADi;
- ``mumps_permuting_scaling 0``: no MC64 permutation in MUMPS's analysis. Its automatic
  choice makes the analysis superlinear in N (figure eight, N = 800: 1.17 s of a 2.8 s
  solve, against 0.18 s without); the KKT matrices here need no such permutation, and the
  optima do not change (turning MUMPS's scaling off as well, ``mumps_scaling 0``, moves the
  free-timing example to another local optimum, 0.5 % worse);
- ``mu_strategy adaptive``: the barrier parameter follows the progress (fewer iterations
  than the monotone default from a good first guess);
- ``nlp_scaling_method none``: the transcription is scaled by hand; IPOPT's gradient-based
  scaling would rescale the rows from the first iterate's gradients;
- ``tol 1e-6``: the collocation equations (scaled to order one) then hold to about 1e-6 of
  their scales, far below the discretisation error (the replay deviation does not change
  from 1e-6 to 1e-8, and the figure-eight needs 6 iterations instead of 18: the last ones
  only polish the creeping start and stop, where the smooth friction sign is steep).
  The convergence-order tests use 1e-12.
"""

WARM_START_IPOPT: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "mu_strategy": "monotone",
    "mu_init": 1e-9,
    "warm_start_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
}
"""IPOPT options of the second stage of the friction-smoothing continuation (on top of
the others), which starts from the first stage's solution and multipliers: a barrier
parameter already at its end value, and no push of the start away from the bounds.

Why a continuation (measured in ``scripts/bench_optimize.py``): at eps = 0.01 rad/s the
friction sign tanh(phi'/eps) is steep where the robot starts and stops, the Hessian is
indefinite there, and the iterations grow with N as the mesh resolves the layer (figure
eight: 5 at N = 25, 13 at N = 400). At 10 eps they stay at 4 to 6 for every N, and the
warm solve at eps then takes 2 to 7 (13 at N = 50), so the solve time is linear in N. It also takes the shipped
free-timing and lane-change problems from 58 and 44 iterations to 19 and 18. The
second stage needs these options: from the same solution with IPOPT's adaptive barrier it
takes 10 to 20 iterations (the barrier restarts at mu = 0.1 and leaves the solution)."""

STOPPED_STATUSES = ("User_Requested_Stop", "NonIpopt_Exception_Thrown", "KeyboardInterrupt")
"""IPOPT's return statuses of a solve that a stop request (or an exception raised by a
signal inside it) ended."""

REPLAY_DT = 1e-3
"""Time step of the replay in the exact simulator [s]."""
REPLAY_KEPT_ROWS = 200_000
"""A replay of at most this many rows (200 s at 1 ms) keeps them all; a longer one is
streamed (:meth:`Optimizer.replay`): about 0.45 kB a row, so 90 MB at most."""
REPLAY_BLOCK_ROWS = 8192
"""Rows per block of a streamed replay."""


class OptimizeError(RuntimeError):
    """The optimiser could not be set up or run (not an IPOPT failure, which is reported in
    the result)."""


def settings_of(problem: Problem) -> OptimizeSettings:
    """The problem's ``optimize`` section, or the defaults."""
    return problem.optimize or OptimizeSettings()


class Optimizer:
    """Build once for a problem (and optional overrides of its ``optimize`` section), then
    :meth:`solve`.

    Parameters
    ----------
    problem : Problem
        With a ``target``; ``optimize`` is optional (defaults).
    model : Model, optional
        Reuse a built model.
    overrides : dict, optional
        Fields of :class:`OptimizeSettings` to replace (``intervals``, ``scheme``, ...).
    ipopt : dict, optional
        IPOPT options that replace :data:`DEFAULT_IPOPT` entries (and the file's).
    expand, map_mode : transcription options (see :class:`Transcription`).
    progress : callable, optional
        Called with one line of text per IPOPT iteration.
    should_stop : callable, optional
        Polled at every IPOPT iteration, between the solves and during the replay; when it
        returns True the optimisation stops (see :meth:`solve`).
    scaled, at_origin : bool
        For the benchmark only: ``scaled=False`` uses SI decision variables and unscaled
        rows; ``at_origin=False`` evaluates ``accel`` at the true pose.
    """

    def __init__(self, problem: Problem, model: Model | None = None, overrides: dict | None = None,
                 ipopt: dict | None = None, expand: bool = False, map_mode: str = "serial",
                 progress: Callable[[str], None] | None = None, scaled: bool = True,
                 at_origin: bool = True, should_stop: Callable[[], bool] | None = None):
        t0 = time.perf_counter()
        target = Target(problem.target) if problem.target is not None else None
        if target is None:
            raise OptimizeError(f"{problem.source}: target: missing: `optimize` needs a target section")
        self.problem, self.target = problem, target
        st = settings_of(problem)
        if overrides:
            fields = dict(st.__dict__)
            fields.update(overrides)
            if fields["scheme"] == "hermite_simpson":
                fields["degree"] = 3
            st = OptimizeSettings(**fields)
        self.settings = st
        self.robot = problem.robot
        self.model = model if model is not None else build_model()
        self.scheme = make_scheme(st.scheme, st.degree)
        self.dyn = build_reduced_dynamics(self.model, self.robot, at_origin=at_origin)
        N = st.intervals
        extent = max(1.0, float(np.abs(target.sample_path(np.linspace(0, 1, 201))).max()))
        nz = 8 if target.free else 7
        zs = np.array([extent, extent, 1.0, 1.0, 1.0, 0.5 * st.current_bound, 0.5 * st.current_bound, 1.0][:nz])
        T0 = target.nominal_duration()
        us = np.array([0.5 * st.voltage_bound, 0.5 * st.voltage_bound, 1.0 / T0][: 3 if target.free else 2])
        self.scaling = Scaling(z=zs, u=us, T=T0, tau_e=self.robot.electrical_time_constant)
        if not scaled:  # for the benchmark: SI variables, unscaled rows
            self.scaling = Scaling(z=np.ones(nz), u=np.ones(us.size), T=1.0, tau_e=None)
        n1, n2, _ = self.robot.static_loads()
        self.lateral_limit = None if st.lateral_friction is None else st.lateral_friction * (n1 + n2)
        self.tr = Transcription(
            self.dyn, self.scheme, N, hold=st.voltage_hold, free=target.free, scaling=self.scaling,
            path=target.path if target.free else None, lateral_bound=self.lateral_limit,
            expand=expand, map_mode=map_mode,
        )
        opts = dict(DEFAULT_IPOPT)
        opts.update({"tol": st.tolerance, "max_iter": st.max_iterations})
        opts.update(st.ipopt)
        opts.update(ipopt or {})
        self.ipopt_options = opts
        nlp_opts: dict[str, Any] = {"ipopt": opts, "print_time": False, "error_on_fail": False}
        self.should_stop = should_stop
        self._progress = None
        if progress is not None or should_stop is not None:  # the callback is also the stop
            lay = self.tr.layout
            self._progress = IpoptProgress(lay.nw, lay.rows * lay.N, self.tr.npar, progress, should_stop)
            nlp_opts["iteration_callback"] = self._progress
        try:
            self.solver = self.tr.solver(nlp_opts)
            self.warm_solver = None
            if self.continuation_start() is not None:
                self.warm_solver = self.tr.solver({**nlp_opts, "ipopt": {**opts, **WARM_START_IPOPT}})
        except RuntimeError as exc:
            raise OptimizeError(f"{problem.source}: optimize.ipopt: the solver rejected the options "
                                f"({' '.join(str(exc).split())[:200]})") from None
        self.setup_time_s = time.perf_counter() - t0
        self._simulator: Simulator | None = None

    # ---- helpers -----------------------------------------------------------------------
    @property
    def simulator(self) -> Simulator:
        if self._simulator is None:
            self._simulator = Simulator(self.robot, model=self.model)
        return self._simulator

    def _point_times(self, T: float) -> np.ndarray:
        """(npts, N) times of the interval points [s]."""
        N = self.settings.intervals
        h = T / N
        return (np.arange(N)[None, :] + self.scheme.tau[:, None]) * h

    def _knot_times(self, T: float) -> np.ndarray:
        N = self.settings.intervals
        n = N + 1 if self.settings.voltage_hold == "linear" else N
        return np.arange(n) * (T / N)

    def _inverse(self):
        """Functions of the kinematic inverse: (z, (Vdot, Omegadot)) -> i and
        (z, di/dt) -> U, from the reduced dynamics (affine in i and in U)."""
        if not hasattr(self, "_inv"):
            z = ca.SX.sym("z", 7)
            acc = ca.SX.sym("acc", 2)
            U = ca.SX.sym("U", 2)
            eps = self.settings.friction_smoothing
            f = self.dyn.f(z, U, eps)
            Bi = ca.jacobian(f[3:5], z[5:7])
            zi0 = ca.vertcat(z[:5], 0, 0)
            i = ca.solve(Bi, acc - self.dyn.f(zi0, U, eps)[3:5])
            i = ca.substitute(i, U, ca.DM.zeros(2))
            Bu = ca.jacobian(f[5:7], U)
            u = ca.solve(Bu, acc - self.dyn.f(z, ca.DM.zeros(2), eps)[5:7])
            self._inv = (ca.Function("inv_i", [z, acc], [i]), ca.Function("inv_U", [z, acc], [u]))
        return self._inv

    def _feedforward(self, t: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference reduced states (7, n) and feedforward voltages (2, n) at times t."""
        inv_i, inv_U = self._inverse()
        delta = 1e-4 * T

        def states(tt):
            ref = self.target.reference(tt, T if self.target.free else None)
            z = np.vstack([ref["x"], ref["y"], ref["psi"], ref["V"], ref["Omega"], 0 * tt, 0 * tt])
            acc = np.vstack([ref["Vdot"], ref["Omegadot"]])
            n = tt.size
            z[5:7] = np.array(inv_i.map(n)(z, acc))
            return z, ref

        z, _ = states(t)
        zp, _ = states(np.clip(t + delta, 0.0, T))
        zm, _ = states(np.clip(t - delta, 0.0, T))
        span = np.clip(t + delta, 0.0, T) - np.clip(t - delta, 0.0, T)
        didt = (zp[5:7] - zm[5:7]) / span
        U = np.array(inv_U.map(t.size)(z, didt))
        return z, U

    def initial_guess(self, T: float | None = None) -> np.ndarray:
        """The scaled decision vector of the first guess (see the module docstring)."""
        st = self.settings
        T = self.target.nominal_duration() if T is None else T
        tp = self._point_times(T)
        N = st.intervals
        tk = self._knot_times(T)
        zpts, _ = self._feedforward(tp.T.ravel(), T)
        zend, _ = self._feedforward(np.array([T]), T)
        _, Uk = self._feedforward(tk, T)
        Uk = np.clip(Uk, -st.voltage_bound, st.voltage_bound)
        if st.voltage_hold == "zero_order":
            # the knot value that holds over the interval: the feedforward at its middle
            _, Uk = self._feedforward(tk + 0.5 * T / N, T)
            Uk = np.clip(Uk, -st.voltage_bound, st.voltage_bound)
        npts = self.scheme.npts
        Zp = zpts.reshape(7, N, npts)  # (7, N, npts) from the (N*npts,) ordering
        if self.target.free:
            law = self.target.time_law(T)
            s, sd, _, _ = law(tp.T.ravel())
            Zp = np.concatenate([Zp, s.reshape(1, N, npts)], axis=0)
            zend = np.vstack([zend, [[1.0]]])
            Uk = np.vstack([Uk, law(tk)[1][None, :]])
        init = self._initial_z()
        Zp[:, 0, 0] = init
        if st.guess == "simulation":
            Zp, zend = self._simulated_states(Uk, T, Zp, zend)
        elif st.guess == "zero":  # for the benchmark: the initial state everywhere, U = 0
            Zp[:] = init[:, None, None]
            zend = init[:, None].copy()
            Uk = np.zeros_like(Uk)
        return self._pack(Zp, zend, Uk, T)

    def _pack(self, Zp, zend, Uk, T):
        """Scaled w from the physical point states (nz, N, npts), the end state, knots."""
        lay, sc, S = self.tr.layout, self.scaling, self.scheme
        nz = lay.nz
        zs = sc.z[:, None]
        Zs = np.column_stack([Zp[:, :, 0], zend[:, 0]]) / zs
        if S.name == "hermite_simpson":
            Zi = Zp[:, :, 1] / zs
        else:
            # column k of Zi stacks the interior point states z_k1, z_k2, ... (point-major)
            Zi = (Zp[:, :, 1:] / zs[:, :, None]).transpose(2, 0, 1).reshape(nz * (S.npts - 1), -1)
        Ut = Uk / sc.u[:, None]
        return lay.join(Zs, Zi, Ut, T / sc.T if self.target.free else None)

    def _initial_z(self) -> np.ndarray:
        ini = self.problem.initial
        z = np.array([ini.x, ini.y, ini.psi, ini.V, ini.Omega, ini.i1, ini.i2])
        return np.append(z, 0.0) if self.target.free else z

    def _simulated_states(self, Uk, T, Zp, zend):
        sched = VoltageSchedule(tuple(self._knot_times(T)), tuple(Uk[0]), tuple(Uk[1]), hold=self.settings.voltage_hold)
        res = self.simulator.run(self.problem.initial, sched, T, REPLAY_DT)
        if not res.success:
            return Zp, zend
        c = res.columns()
        tp = self._point_times(T)
        out = Zp.copy()
        for k, name in enumerate(STATE_NAMES):
            out[k] = np.interp(tp, c["t"], c[name]).T
        zend = zend.copy()
        for k, name in enumerate(STATE_NAMES):
            zend[k, 0] = c[name][-1]
        return out, zend

    def guess_from_run(self, run: dict[str, Any]) -> np.ndarray:
        """A warm start from a previous run (:func:`read_warm_start`): its trajectory
        interpolated onto this grid, or, without one, the simulation of its voltages."""
        knots, hold = run["knots"], run["hold"]
        traj = run.get("trajectory")
        T = self.target.nominal_duration()
        if self.target.free and traj is not None:
            T = float(traj["t"][-1])
        sched = VoltageSchedule(tuple(knots["t"]), tuple(knots["U1"]), tuple(knots["U2"]), hold=hold)
        tk = self._knot_times(T)
        if self.settings.voltage_hold == "zero_order":
            tk = tk + 0.5 * T / self.settings.intervals
        Uk = np.array([sched.at(t) for t in tk]).T
        tp = self._point_times(T)
        N, npts = self.settings.intervals, self.scheme.npts
        nz = self.tr.layout.nz
        Zp = np.zeros((nz, N, npts))
        zend = np.zeros((nz, 1))
        if traj is not None and all(n in traj for n in STATE_NAMES) and (not self.target.free or "s" in traj):
            names = list(STATE_NAMES) + ([PROGRESS] if self.target.free else [])
            for k, n in enumerate(names):
                Zp[k] = np.interp(tp, traj["t"], traj[n]).T
                zend[k, 0] = np.interp(T, traj["t"], traj[n])
            if self.target.free:
                ds = np.gradient(traj["s"], traj["t"])
                Uk = np.vstack([Uk, np.interp(self._knot_times(T), traj["t"], ds)])
        else:
            if self.target.free:
                raise OptimizeError("a warm start of a free-timing problem needs the trajectory.csv (with its s column)")
            Zp, zend = self._simulated_states(Uk, T, Zp, zend)
        Zp[:, 0, 0] = self._initial_z()
        return self._pack(Zp, zend, Uk, T)

    def consistent_start_voltage(self) -> np.ndarray:
        """U(0) (2,) [V] with di/dt = 0 at t = 0 from the initial state: R i + n c phi'.

        With a linear hold the first knot is fixed to it. Any other value starts an
        L/R = 5 ms current transient at t = 0 that no collocation polynomial on an
        interval of a tenth of a second can represent (the replay would see it)."""
        z = self._initial_z()[:7]
        inv_U = self._inverse()[1]
        return np.array(inv_U(z, np.zeros(2))).ravel()

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lbx, ubx) of the scaled decision vector."""
        st, lay, sc, N = self.settings, self.tr.layout, self.scaling, self.settings.intervals
        nz = lay.nz
        inf = np.inf
        zlo = np.full(nz, -inf)
        zhi = np.full(nz, inf)
        zlo[5:7], zhi[5:7] = -st.current_bound, st.current_bound
        if self.target.free:
            zlo[7], zhi[7] = 0.0, 1.0
        ulo = np.array([-st.voltage_bound, -st.voltage_bound] + ([0.0] if self.target.free else []))
        uhi = np.array([st.voltage_bound, st.voltage_bound] + ([inf] if self.target.free else []))
        Zs_lo = np.tile((zlo / sc.z)[:, None], (1, N + 1))
        Zs_hi = np.tile((zhi / sc.z)[:, None], (1, N + 1))
        init = self._initial_z() / sc.z
        Zs_lo[:, 0] = Zs_hi[:, 0] = init
        for name, value in st.final.items():
            k = STATE_NAMES.index(name)
            Zs_lo[k, N] = Zs_hi[k, N] = value / sc.z[k]
        if self.target.free:
            Zs_lo[7, N] = Zs_hi[7, N] = 1.0
            # free timing ends at the end of the path unless the file says otherwise
            end = self.target.sample_path(np.array([1.0]))[0]
            for k, name in enumerate(("x", "y")):
                if name not in st.final:
                    Zs_lo[k, N] = Zs_hi[k, N] = end[k] / sc.z[k]
        Zi_lo = np.tile(np.tile(zlo / sc.z, lay.nint)[:, None], (1, N))
        Zi_hi = np.tile(np.tile(zhi / sc.z, lay.nint)[:, None], (1, N))
        nk = lay.nknots
        U_lo = np.tile((ulo / sc.u)[:, None], (1, nk))
        U_hi = np.tile((uhi / sc.u)[:, None], (1, nk))
        if st.voltage_hold == "linear":
            # a consistent start: di/dt = 0 at t = 0 (see consistent_start_voltage)
            U0 = self.consistent_start_voltage()
            U_lo[:2, 0] = U_hi[:2, 0] = U0 / sc.u[:2]
        Tlo = Thi = None
        if self.target.free:
            lo, hi = self.target.duration_bounds()
            Tlo, Thi = lo / sc.T, hi / sc.T
        return lay.join(Zs_lo, Zi_lo, U_lo, Tlo), lay.join(Zs_hi, Zi_hi, U_hi, Thi)

    def parameters(self, eps: float | None = None) -> np.ndarray:
        """The NLP parameters: the weights, the friction-sign width (default: the setting's
        ``friction_smoothing``), then (fixed timing) T and the target positions at the
        interval points (scaled)."""
        st = self.settings
        w = st.weights
        eps = st.friction_smoothing if eps is None else eps
        head = [w.tracking, w.effort, w.energy, w.effective_final_time(self.target.free), eps]
        if self.target.free:
            return np.array(head)
        T = self.target.nominal_duration()
        tp = self._point_times(T)  # (npts, N)
        P = self.target.position(tp.T.ravel()).T / self.scaling.z[:2, None]  # (2, N*npts)
        return np.concatenate([head, [T], P.T.ravel()])

    # ---- solve -------------------------------------------------------------------------
    def continuation_start(self) -> float | None:
        """The friction-sign width [rad/s] of the first solve of the continuation, or None
        for a single solve (see :data:`WARM_START_IPOPT`)."""
        st = self.settings
        start = st.friction_smoothing_start
        start = 10.0 * st.friction_smoothing if start is None else start
        return start if start > st.friction_smoothing else None

    def solve(self, w0: np.ndarray | None = None, replay: bool = True) -> OptimizeResult:
        """Solve from the first guess (or ``w0``, a scaled decision vector, e.g. a previous
        result's ``w``), then replay in the exact simulator.

        With a continuation (:meth:`continuation_start`) the NLP is solved first with the
        wider friction sign, then at ``friction_smoothing`` from that solution and its
        multipliers. If the first stage fails, the second is a plain solve from ``w0``; if
        the warm-started stage fails, it is solved again plainly from the first stage's
        solution. ``result.stages`` lists every solve.

        When ``should_stop`` (see :class:`Optimizer`) becomes true, IPOPT is asked to stop
        at its next iteration and no further solve starts; the result then holds the last
        iterate, with ``interrupted`` set, ``status == "interrupted"`` and no replay (a
        replay under way is stopped too, and the result is marked the same way)."""
        stop = self.should_stop if self.should_stop is not None else (lambda: False)
        t0 = time.perf_counter()
        if w0 is None:
            w0 = self.initial_guess()
        t_guess = time.perf_counter() - t0
        lbx, ubx = self.bounds()
        w0 = np.clip(w0, lbx, ubx)
        lbg, ubg = self.tr.g_bounds()
        par = self.parameters()
        if self._progress is not None:
            self._progress.lbg, self._progress.ubg = lbg, ubg
            self._progress.k = 0
            self._progress.t0 = time.perf_counter()
        bounds = {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        stages: list[dict[str, Any]] = []

        def run(solver, eps, how, **start):
            if self._progress is not None:
                self._progress.k = 0  # IPOPT's own iteration numbers, per solve
                self._progress.stopped = False
                self._progress.last_x = None
                if eps0 is not None and self._progress.write is not None:
                    self._progress.write(f"  stage {len(stages) + 1}: friction sign width {eps:g} rad/s, start: {how}")
            try:
                sol = solver(**bounds, **start, p=self.parameters(eps))
                stats = solver.stats()
            except RuntimeError:
                # a second signal raised where CasADi passes the error on instead of ending
                # the solve: keep the last iterate the callback saw (or the start)
                if not stop() or self._progress is None:
                    raise
                last = self._progress.last_x
                sol = {"x": last if last is not None else start["x0"]}
                stats = {"return_status": "KeyboardInterrupt", "success": False,
                         "iter_count": max(self._progress.k - 1, 0)}
            ok = bool(stats.get("success", False))
            status = str(stats.get("return_status"))
            stage = {"friction_smoothing": eps, "start": how, "status": status,
                     "iterations": int(stats.get("iter_count", 0))}
            # stopped by the callback, or by a second signal that raised inside IPOPT or the
            # callback (CasADi catches it: NonIpopt_Exception_Thrown, User_Requested_Stop)
            if (self._progress is not None and self._progress.stopped) or (
                    not ok and status in STOPPED_STATUSES and stop()):
                stage["status"], stage["ipopt_status"] = "interrupted", status
            stages.append(stage)
            return sol, stats, ok

        t1, c1 = time.perf_counter(), time.process_time()
        eps, eps0 = self.settings.friction_smoothing, self.continuation_start()
        sol = stats = None
        if eps0 is not None:
            sol, stats, ok = run(self.solver, eps0, "guess", x0=w0)
            if not stop():
                if ok:
                    first = sol
                    sol, stats, ok = run(self.warm_solver, eps, "warm (primal and dual)", x0=first["x"],
                                         lam_x0=first["lam_x"], lam_g0=first["lam_g"])
                    if not ok and not stop():
                        sol = None
                        w0 = np.array(first["x"]).ravel()
                else:
                    sol = None
        if sol is None:  # no stop was asked for (a stop keeps the last iterate)
            sol, stats, _ = run(self.solver, eps, "guess" if not stages else "plain", x0=w0)
        interrupted = stop()
        solve_time, solve_cpu = time.perf_counter() - t1, time.process_time() - c1
        stats = dict(stats)
        stats["iter_count"] = sum(s["iterations"] for s in stages)
        w = np.array(sol["x"]).ravel()
        result = self._result(w, par, stats, solve_time, lbg, ubg, lbx, ubx)
        result.stages = stages
        result.timings = {"setup": self.setup_time_s, "guess": t_guess, "solve": solve_time, "solve_cpu": solve_cpu}
        result.reactions = self.grid_reactions(result)
        if replay and not interrupted:
            t2 = time.perf_counter()
            result.replay = self.replay(result, should_stop=stop)
            result.timings["replay"] = time.perf_counter() - t2
            interrupted = result.replay.interrupted
        if interrupted:
            result.mark_interrupted()
        return result

    def _unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Physical (point states (nz, N, npts), interval-start states (nz, N + 1), knots
        (nu, nknots), T) of a scaled decision vector: the inverse of :meth:`_pack`."""
        lay, sc, S, N = self.tr.layout, self.scaling, self.scheme, self.settings.intervals
        Zs, Zi, Uk, Tv = lay.split(w)
        T = float(Tv * sc.T) if self.target.free else self.target.nominal_duration()
        Zs = Zs * sc.z[:, None]
        Uk = Uk * sc.u[:, None]
        if S.name == "hermite_simpson":
            Zp = np.stack([Zs[:, :N], Zi * sc.z[:, None], Zs[:, 1:]], axis=2)
        else:
            Zi3 = Zi.reshape(S.npts - 1, lay.nz, N)
            Zp = np.concatenate([Zs[:, :N, None], (Zi3 * sc.z[None, :, None]).transpose(1, 2, 0)], axis=2)
        return Zp, Zs, Uk, T

    def _result(self, w, par, stats, solve_time, lbg, ubg, lbx, ubx) -> OptimizeResult:
        st, S, N = self.settings, self.scheme, self.settings.intervals
        Zp, Zs, Uk, T = self._unpack(w)
        h = T / N
        # point states (nz, N, npts)
        tp = (np.arange(N)[:, None] + S.tau[None, :]) * h  # (N, npts)
        # voltages at the points
        if st.voltage_hold == "linear":
            Ua, Ub = Uk[:, :N], Uk[:, 1:]
            Up = Ua[:, :, None] + S.tau[None, None, :] * (Ub - Ua)[:, :, None]
        else:
            Up = np.repeat(Uk[:, :, None], S.npts, axis=2)
        # wheel angles by quadrature of the collocation polynomial
        l, r = self.robot.wheels.half_track, self.robot.wheels.radius
        V, Om = Zp[3], Zp[4]
        phid = np.stack([(V + l * Om) / r, (V - l * Om) / r])  # (2, N, npts)
        ini = self.problem.initial
        phi = np.zeros((2, N, S.npts))
        start = np.array([ini.phi1, ini.phi2])
        phi_end = np.zeros((2,))
        for k in range(N):
            phi[:, k, :] = start[:, None] + h * phid[:, k, :] @ S.Lint.T
            start = start + h * phid[:, k, :] @ S.B
        phi_end = start
        # rows: all points with tau < 1, then the final state
        keep = S.tau < 1.0
        t = np.append(tp[:, keep].ravel(), T)

        def rows(A, end):
            return np.append(A[:, keep].ravel(), end)

        z_end = Zs[:, N]
        grid = {"t": t}
        for k, name in enumerate(STATE_NAMES):
            grid[name] = rows(Zp[k], z_end[k])
        grid["phi1"] = rows(phi[0], phi_end[0])
        grid["phi2"] = rows(phi[1], phi_end[1])
        U_end = Uk[:, -1]
        grid["U1"] = rows(Up[0], U_end[0])
        grid["U2"] = rows(Up[1], U_end[1])
        grid["phi1dot"] = (grid["V"] + l * grid["Omega"]) / r
        grid["phi2dot"] = (grid["V"] - l * grid["Omega"]) / r
        if self.target.free:
            s_pts = np.append(Zp[7][:, keep].ravel(), z_end[7])
            grid["s"] = s_pts
            ref = self.target.sample_path(np.clip(s_pts, 0.0, 1.0))
        else:
            ref = self.target.position(t)
        grid["x_ref"], grid["y_ref"] = ref[:, 0], ref[:, 1]
        # quadrature weights of the rows (the time integral of a row quantity)
        qw = np.zeros((N, S.npts))
        qw[:] = h * S.B[None, :]
        qw_rows = qw[:, keep].ravel()
        end_w = 0.0
        if not keep[-1]:  # the tau = 1 point belongs to the next interval start
            add = h * S.B[-1]
            qw_rows = qw_rows.reshape(N, -1)
            qw_rows[1:, 0] += add
            end_w = add
            qw_rows = qw_rows.ravel()
        grid["quad_weight"] = np.append(qw_rows, end_w)
        knots = {"t": np.arange(Uk.shape[1]) * h, "U1": Uk[0].copy(), "U2": Uk[1].copy()}
        # objective terms and constraint violations
        g = np.array(self.tr.eval_g(w, par)).ravel()
        viol_g = np.maximum(lbg - g, 0.0) + np.maximum(g - ubg, 0.0)
        viol_x = np.maximum(lbx - w, 0.0) + np.maximum(w - ubx, 0.0)
        max_v = float(max(viol_g.max(initial=0.0), viol_x.max(initial=0.0)))
        most: dict[str, Any] = {}
        if viol_g.size and viol_g.max() >= viol_x.max(initial=0.0):
            i = int(np.argmax(viol_g))
            grp, k, comp = self.tr.row_names()[i]
            fac, units = self.tr.row_scale(h)
            most = {"group": grp, "interval": k, "component": comp, "violation": float(viol_g[i]),
                    "violation_si": float(viol_g[i] * fac[i]), "unit": units[i], "t_s": float(k * h)}
        elif viol_x.size:
            most = {"group": "variable bound", "index": int(np.argmax(viol_x)), "violation": float(viol_x.max())}
        wts = par[:4]
        terms = {
            "tracking": float(wts[0] * np.sum(grid["quad_weight"] * ((grid["x"] - grid["x_ref"]) ** 2 + (grid["y"] - grid["y_ref"]) ** 2))),
            "effort": float(wts[1] * np.sum(grid["quad_weight"] * (grid["U1"] ** 2 + grid["U2"] ** 2))),
            "energy": float(wts[2] * np.sum(grid["quad_weight"] * (grid["U1"] * grid["i1"] + grid["U2"] * grid["i2"]))),
            "final_time": float(wts[3] * T),
        }
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False)) or status == "Solved_To_Acceptable_Level"
        lat = lat_t = None
        if self.lateral_limit is not None:
            idx = list(S.collocated)
            zc = Zp[:7][:, :, idx].reshape(7, -1)
            uc = Up[:2, :, idx].reshape(2, -1)  # (free timing: row 2 is the progress rate)
            lat = np.array(self.dyn.lateral.map(zc.shape[1])(zc, uc, st.friction_smoothing)).ravel()
            lat_t = tp[:, idx].ravel()
        res = OptimizeResult(
            name=self.problem.name, success=success, status=status,
            iterations=int(stats.get("iter_count", -1)), solve_time_s=solve_time,
            setup_time_s=self.setup_time_s, objective=float(self.tr.eval_f(w, par)[0]),
            objective_terms=terms, grid=grid, knots=knots, hold=st.voltage_hold, duration=T,
            settings=st, scheme=S.name, degree=S.degree, intervals=N, w=w, max_violation=max_v,
            most_violated=most, lateral=lat, lateral_t=lat_t, lateral_limit=self.lateral_limit,
            ipopt_options=dict(self.ipopt_options), source=self.problem.source,
            problem=self.problem.raw, ipopt_status=status,
            target=self.target.describe(), target_path=self.target.sample_path(np.linspace(0.0, 1.0, 2001)),
        )
        if not success:
            res.hint = failure_hint(status, most, st)
        return res

    # ---- replay ------------------------------------------------------------------------
    def replay(self, result: OptimizeResult, dt: float = REPLAY_DT,
               should_stop: Callable[[], bool] | None = None) -> Replay:
        """Run the optimised voltages in the exact simulator from the same initial state and
        compare with the collocation trajectory on its grid (``should_stop`` is polled
        between the steps).

        A replay of at most :data:`REPLAY_KEPT_ROWS` rows keeps them all
        (:attr:`Replay.simulation`); a longer one is streamed in blocks, keeping only the
        rows around the grid's instants (the deviations are the same numbers: the same
        rows enter the same interpolation) and at most :data:`PLOT_ROWS` evenly spaced rows
        for the figures (:attr:`Replay.columns`), so that its memory does not grow with
        the duration."""
        t0 = time.perf_counter()
        g = result.grid
        run = dict(name=self.problem.name, should_stop=should_stop)
        steps = math.ceil(result.duration / dt - 1e-9)
        if steps + 1 <= REPLAY_KEPT_ROWS:
            res = self.simulator.run(self.problem.initial, result.schedule(), result.duration, dt, **run)
            c = sampled = res.columns()
        else:
            keeper, brackets = RowKeeper(math.ceil((steps + 1) / PLOT_ROWS)), _GridBrackets(g["t"])

            def add(block: SimulationResult) -> None:
                cols = block.columns()
                keeper.add(cols)
                brackets.add(cols)

            res = self.simulator.run(self.problem.initial, result.schedule(), result.duration, dt,
                                     on_block=add, block_rows=REPLAY_BLOCK_ROWS, **run)
            c, sampled = keeper.columns(), brackets.columns()
        interrupted = res.status == "interrupted"
        kept = res if steps + 1 <= REPLAY_KEPT_ROWS else None
        if len(sampled.get("t", [])) < 2 or sampled["t"][-1] < g["t"][-1] - 1e-9:
            return Replay(False, res.message or "replay incomplete", math.inf, math.inf, c,
                          np.array([]), np.array([]), time.perf_counter() - t0, kept, interrupted)
        xs, ys, ps = _hermite_sample(sampled, g["t"])
        dp = np.hypot(xs - g["x"], ys - g["y"])
        dpsi = np.abs(ps - g["psi"])
        return Replay(res.success, res.message, float(dp.max()), float(dpsi.max()), c, dp, dpsi,
                      time.perf_counter() - t0, kept, interrupted)


    # ---- reactions on the grid ------------------------------------------------------------
    def grid_reactions(self, result: OptimizeResult) -> dict[str, np.ndarray]:
        """The constraint reactions (eq. 18-19), loads and powers at the rows of the
        collocation grid, from the model's report Function at the collocation states.

        Each row's state is the reduced state (x, y, psi, V, Omega, i1, i2) and the wheel
        angles mapped to the simulator's state by eq. 4 (:attr:`ReducedDynamics.full_state`),
        with the voltages at that point and the friction sign the optimiser uses,
        tanh(phi_k' / eps) (eps = ``friction_smoothing``; no wheel is held). The columns are
        those of a simulation's ``reactions.csv`` (:func:`gaussopt.simulation.reactions.
        reaction_columns`) less the ones that only a time-stepped run has: ``stuck1``,
        ``stuck2`` and the energies integrated from t = 0 (``E_el``, ``E_cu``, ``E_road``,
        ``E_fric``, ``E_slip``; ``E_kin`` and ``E_mag`` are functions of the state and kept).

        Returns
        -------
        dict of (n,) arrays, n = ``len(result.grid["t"])``.
        """
        g = result.grid
        n = int(g["t"].size)
        z = np.vstack([g[k] for k in STATE_NAMES])  # (7, n)
        phi = np.vstack([g["phi1"], g["phi2"]])  # (2, n)
        x = np.array(self.dyn.full_state.map(n)(z, phi)).T  # (n, 12)
        sim = self.simulator
        block = SimulationResult(
            name=self.problem.name, t=np.asarray(g["t"], dtype=float), x=x,
            U=np.column_stack([g["U1"], g["U2"]]), stuck=np.zeros((n, 2), dtype=bool),
            sign=np.tanh(x[:, 8:10] / self.settings.friction_smoothing),
            energy=np.full((n, 6), math.nan), xr=np.zeros((n, 3)), slip=np.zeros((n, 3), dtype=bool),
            slip_sign=np.zeros((n, 3)), params=np.tile(sim.p, (n, 1)),
        )
        cols = reaction_columns(sim, block)
        return {k: v for k, v in cols.items() if k not in GRID_REACTIONS_LEFT_OUT}


GRID_REACTIONS_LEFT_OUT = ("stuck1", "stuck2", "E_el", "E_cu", "E_road", "E_fric", "E_slip")
"""Columns of a simulation's ``reactions.csv`` that the collocation grid's has not (see
:meth:`Optimizer.grid_reactions`)."""


class _GridBrackets:
    """The rows of a streamed run that :func:`_hermite_sample` reads for the instants ``t``
    (sorted): for each instant, the last row at or before it and the next one (and the
    run's last two rows), kept as the blocks come. Sampling these rows gives the numbers
    that sampling every row gives: each instant finds the same two rows around it."""

    def __init__(self, t: np.ndarray):
        self.t = np.asarray(t, dtype=float)
        self.parts: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        """(row numbers in the run, the rows) kept so far."""
        self.tail: dict[str, np.ndarray] | None = None
        """The last two rows so far (an instant's bracket may straddle two blocks)."""
        self.seen = 0
        """Rows seen so far."""

    def add(self, cols: dict[str, np.ndarray]) -> None:
        n = len(cols["t"])
        if not n:
            return
        first = self.seen  # the run's row number of cols' first row
        if self.tail is not None:
            first -= len(self.tail["t"])
            cols = {k: np.concatenate([self.tail[k], v]) for k, v in cols.items()}
        self.seen += n
        ts = cols["t"]
        inside = self.t[(self.t >= ts[0]) & (self.t < ts[-1])]
        k = np.searchsorted(ts, inside, side="right") - 1
        keep = np.union1d(k, k + 1)
        if len(keep):
            self.parts.append((first + keep, {name: v[keep] for name, v in cols.items()}))
        self.tail = {name: v[-2:] for name, v in cols.items()}
        self.tail_rows = first + np.arange(len(ts))[-2:]

    def columns(self) -> dict[str, np.ndarray]:
        """The kept rows, in order, each once, with the run's last two rows."""
        parts = self.parts + ([(self.tail_rows, self.tail)] if self.tail is not None else [])
        if not parts:
            return {}
        rows = np.concatenate([r for r, _ in parts])
        _, once = np.unique(rows, return_index=True)  # sorted by row number
        return {k: np.concatenate([p[k] for _, p in parts])[once] for k in parts[0][1]}


def _hermite_sample(c: dict[str, np.ndarray], t: np.ndarray):
    """x, y, psi of a simulation sampled at the times t by cubic Hermite interpolation with
    the simulated velocities (error O(dt^4), far below the replay tolerances)."""
    ts = c["t"]
    k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.size - 2)
    h = ts[k + 1] - ts[k]
    u = (t - ts[k]) / h
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    out = []
    vx = c["V"] * np.cos(c["psi"])
    vy = c["V"] * np.sin(c["psi"])
    for val, der in ((c["x"], vx), (c["y"], vy), (c["psi"], c["Omega"])):
        out.append(h00 * val[k] + h10 * h * der[k] + h01 * val[k + 1] + h11 * h * der[k + 1])
    return out


def failure_hint(status: str, most: dict[str, Any], st: OptimizeSettings) -> str:
    """A one-line hint for an IPOPT failure."""
    grp = most.get("group", "")
    if "lateral" in grp:
        return ("the no-skid limit cannot be met along the target: raise lateral_friction, "
                "or slow the target down (longer duration, wider turns)")
    if grp.startswith("collocation") or grp == "continuity":
        comp = most.get("component", "")
        if comp in ("i1", "i2"):
            return (f"the current dynamics cannot be met near t = {most.get('t_s', 0):.3g} s: the "
                    f"voltage ({st.voltage_bound:g} V) or current ({st.current_bound:g} A) bound "
                    "may be too tight for the target; raise them or slow the target down")
        return ("the dynamics cannot be met with the bounds: raise voltage_bound/current_bound, "
                "lengthen the duration, drop final-state constraints, or use more intervals")
    if status == "Maximum_Iterations_Exceeded":
        return "raise optimize.max_iterations, or warm-start from this result (--warm-start)"
    if "Infeasible" in status:
        return ("the constraints admit no solution: check the initial state against the target's "
                "start, the final-state constraints and the bounds")
    return "check the bounds and the target; try more intervals or a warm start"


def optimize(problem: Problem | str | os.PathLike, *, overrides: dict | None = None,
             warm_start: str | os.PathLike | None = None,
             progress: Callable[[str], None] | None = None,
             should_stop: Callable[[], bool] | None = None) -> OptimizeResult:
    """The voltages that make the robot follow the problem's target: build the
    :class:`Optimizer`, solve, replay in the exact simulator.

    Parameters
    ----------
    problem : Problem, or a problem file or the name of a shipped problem
        With a ``target`` section (``optimize`` is optional).
    overrides : dict, optional
        Fields of :class:`gaussopt.problem.specs.OptimizeSettings` to replace.
    warm_start : path, optional
        A previous optimisation's folder to start from.
    progress : callable, optional
        Called with a line of text per IPOPT iteration.
    should_stop : callable, optional
        Polled at every IPOPT iteration; True stops the optimisation (the result is then
        the last iterate, marked interrupted).

    Returns
    -------
    OptimizeResult
        ``success`` and ``status`` are IPOPT's; :meth:`OptimizeResult.save` writes the
        folder that ``gaussopt optimize --out`` writes.
    """
    if not isinstance(problem, Problem):
        problem = load_problem(problem)
    opt = Optimizer(problem, overrides=overrides, progress=progress, should_stop=should_stop)
    w0 = opt.guess_from_run(read_warm_start(warm_start)) if warm_start is not None else None
    return opt.solve(w0=w0)
