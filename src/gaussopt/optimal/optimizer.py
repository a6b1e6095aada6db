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

The parts: the first guess and the warm start in :mod:`gaussopt.optimal.guess` (a
kinematic inverse of the target), the solve here, the decoding of the solution (the grid,
the objective's terms, the violations) in :mod:`gaussopt.optimal.decode`, the replay and
the grid's reactions in :mod:`gaussopt.optimal.replay`.

With a linear hold the first voltage knot is fixed to the value that keeps the currents
steady at t = 0 (di/dt = 0 from the initial state); any other value would start a 5 ms
current transient that the collocation cannot represent. The caster load is static in
this model (m1 g a / b > 0 whenever a < b, which the loader checks), so it needs no
constraint. The keys of the ``target`` and ``optimize`` sections are in the README.
"""

from __future__ import annotations

import os
import time
from typing import Any, Callable

import numpy as np

from ..model.graph import Model, build_model
from ..output.folders import read_warm_start
from ..problem.files import load_problem
from ..problem.specs import OptimizeSettings, Problem
from ..simulation.simulator import Simulator
from .decode import OptimizerDecode
from .dynamics import STATE_NAMES, build_reduced_dynamics
from .guess import OptimizerGuess
from .progress import IpoptProgress
from .replay import REPLAY_DT, grid_reactions, replay
from .result import OptimizeError, OptimizeResult, Replay
from .schemes import make_scheme
from .targets import Target
from .transcription import Scaling, Transcription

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

def settings_of(problem: Problem) -> OptimizeSettings:
    """The problem's ``optimize`` section, or the defaults."""
    return problem.optimize or OptimizeSettings()


class Optimizer(OptimizerGuess, OptimizerDecode):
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
        """The exact simulator of the problem's robot on the optimiser's model, made on first use
        (the replay runs the optimal voltages in it)."""
        if self._simulator is None:
            self._simulator = Simulator(self.robot, model=self.model)
        return self._simulator

    def replay(self, result: OptimizeResult, dt: float = REPLAY_DT,
               should_stop: Callable[[], bool] | None = None) -> Replay:
        """The optimised voltages run in the exact simulator (:func:`gaussopt.optimal.replay.
        replay`)."""
        return replay(self.simulator, self.problem, result, dt, should_stop)

    def grid_reactions(self, result: OptimizeResult) -> dict[str, np.ndarray]:
        """The reactions at the rows of the collocation grid
        (:func:`gaussopt.optimal.replay.grid_reactions`)."""
        return grid_reactions(self.simulator, self.dyn, result, self.settings.friction_smoothing)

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
